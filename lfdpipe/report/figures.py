"""The report's shared figures: matplotlib (Agg), saved byte-identically.

Each function draws one figure from tables and arrays and returns the caption that says
what to see. The figures every task may draw live here (BIC, segmentation, GMM
components, frame relevance, the learning curve) with the helpers (``save``, the
colours); a task's own figures live with it (``lfdpipe/tasks/<task>/figures.py``).
PNGs are saved with ``metadata={"Software": None}`` and a fixed dpi, so a rerun on the
same inputs writes the same bytes.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from lfdpipe.report.metrics import RoundsDoc  # noqa: E402

__all__ = [
    "save",
    "fig_learning_curve",
    "fig_bic",
    "fig_segmentation",
    "fig_components",
]

ACTION_COLOURS = {
    "forward": "#4c72b0",
    "turn_left": "#55a868",
    "stop": "#8c8c8c",
    "u_turn": "#c44e52",
    "turn_right": "#dd8452",
    "T1": "#55a868",
    "T2": "#dd8452",
    "T3": "#c44e52",
}


#: the smallest font of any figure (small multiples included), points
SMALL = 8
#: one colour per task frame, the same in every panel and figure
FRAME_COLOURS = ("#4c72b0", "#dd8452", "#55a868", "#8172b2", "#937860", "#da8bc3")


def frame_colours(names: list[str]) -> dict[str, str]:
    """Return a colour per frame name, fixed by the sorted names (the same in every panel)."""
    return {n: FRAME_COLOURS[i % len(FRAME_COLOURS)] for i, n in enumerate(sorted(set(names)))}


def save(fig: Any, path: Path) -> None:
    """Write a PNG whose bytes depend only on the figure (no timestamps, no version)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100, metadata={"Software": None})
    plt.close(fig)


def fig_learning_curve(doc: RoundsDoc, path: Path) -> str:
    """Plot the supervisor loop: scenes completed, interventions and samples per round."""
    lc = doc["learning_curve"]
    r = np.array([e["round"] for e in lc])
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9, 3.4))
    ax.bar(r - 0.2, [e["successes"] for e in lc], 0.4, color="#55a868", label="scenes completed")
    ax.bar(r + 0.2, [e["interventions"] for e in lc], 0.4, color="#c44e52", label="interventions")
    ax.axhline(lc[0]["scenes"], color="0.5", lw=0.8, ls=":")
    ax.set(xlabel="round", ylabel="count", title="task success and interventions per round")
    ax.set_xticks(r)
    ax.legend(fontsize=SMALL)
    # the samples behind the model driven in each round: the initial batch, then each update
    used = [doc["initial_samples"]] + [e["samples"] for e in lc[:-1]]
    pts = [(e["round"], n, e["model"]) for e, n in zip(lc, used, strict=True) if n]
    if pts:
        bx.plot([p[0] for p in pts], [p[1] for p in pts], "o-", color="#4c72b0")
        for a, n, m in pts:
            bx.annotate(m.split("@")[-1].join(("v", "")), (a, n), fontsize=SMALL, xytext=(4, -10),
                        textcoords="offset points")  # fmt: skip
    bx.set(xlabel="round", ylabel="training samples of the model driven",
           title="data and model versions")  # fmt: skip
    bx.set_xticks(r)
    fig.tight_layout()
    save(fig, path)
    return (
        "lfd improve: per round, the scenes the current model completes (green, of the dotted "
        "total) and the supervisor's interventions (red); right, the training samples of the "
        "model version driven in that round (each update adds the corrections). The loop "
        "starts from the initial batch only and stops when every scene is completed."
    )


def fig_bic(curve: dict[str, float], best: int, what: str, path: Path) -> str:
    """BIC against the number of GMM components (``curve``: K -> BIC), ``best`` marked."""
    ks = sorted(int(k) for k in curve)
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    ax.plot(ks, [curve[str(k)] for k in ks], "o-")
    ax.axvline(best, color="C3", ls="--", label=f"chosen K = {best}")
    ax.set(xlabel="components K", ylabel="BIC (lower is better)", title=f"{what}: BIC vs K")
    ax.legend()
    fig.tight_layout()
    save(fig, path)
    return f"BIC of the {what} for each K tried; the lowest (K = {best}) is kept."


def fig_segmentation(feats: pd.DataFrame, time_col: str, path: Path) -> str:
    """Segments found from the signals against the annotation, every demonstration."""
    groups = list(feats.groupby("episode_index"))
    episodes = len(groups)
    fig, ax = plt.subplots(figsize=(10, 1.2 + 0.7 * episodes))
    labels: dict[str, int] = {}
    found = [v for v in dict.fromkeys(feats["segment"].tolist()) if isinstance(v, str)]
    others = [v for v in found if v not in ACTION_COLOURS]  # a config's own sub-tasks
    colours = ACTION_COLOURS | {
        v: FRAME_COLOURS[i % len(FRAME_COLOURS)] for i, v in enumerate(others)
    }
    for row, (_, g) in enumerate(groups):
        t = g[time_col].to_numpy()
        for off, col in ((0.18, "segment"), (-0.18, "truth")):
            vals = g[col].to_numpy(dtype=object)
            start = 0
            for i in range(1, len(vals) + 1):
                if i == len(vals) or vals[i] != vals[start]:
                    colour = colours.get(str(vals[start]), "white")
                    labels.setdefault(str(vals[start]), 1)
                    ax.barh(
                        row + off, t[i - 1] - t[start], left=t[start], height=0.32, color=colour
                    )
                    start = i
    ax.set_yticks([r + d for r in range(episodes) for d in (-0.18, 0.18)])
    ax.set_yticklabels(
        [f"ep {e} {w}" for e, _ in groups for w in ("truth", "found")], fontsize=SMALL
    )
    ax.set(
        xlabel="time (s)", title="segmentation from the signals (found) vs the annotation (truth)"
    )
    handles = [Rectangle((0, 0), 1, 1, color=colours[k]) for k in labels if k in colours]
    ax.legend(
        handles, [k for k in labels if k in colours], fontsize=SMALL, ncol=5,
        loc="lower center", bbox_to_anchor=(0.5, 1.06),
    )  # fmt: skip
    fig.tight_layout()
    save(fig, path)
    return (
        f"Every demonstration ({episodes}): the segments found from the signals above the "
        "annotated ones."
    )


def _ellipse(ax: Any, mean: np.ndarray, cov: np.ndarray, colour: str) -> None:
    """Draw the 2-sigma ellipse of a 2-D Gaussian."""
    from matplotlib.patches import Ellipse

    vals, vecs = np.linalg.eigh(cov)
    angle = float(np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1])))
    w, h = 4.0 * np.sqrt(np.maximum(vals[::-1], 0.0))
    ax.add_patch(Ellipse(tuple(mean), w, h, angle=angle, fill=False, color=colour, lw=1.5))


def fig_components(
    panels: list[tuple[str, np.ndarray, np.ndarray, np.ndarray, tuple[str, str]]], path: Path,
    what: str,
) -> str:  # fmt: skip
    """Mixture components as 2-sigma ellipses over the data, one panel per view.

    ``panels``: (title, data (n, 2), means (K, 2), covariances (K, 2, 2), axis labels);
    ``what``: the model and its views, for the caption.
    """
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 4.0), squeeze=False)
    for ax, (title, data, means, covs, (xl, yl)) in zip(axes[0], panels, strict=True):
        ax.scatter(data[:, 0], data[:, 1], s=2, color="0.7")
        for k in range(len(means)):
            _ellipse(ax, means[k], covs[k], f"C{k % 10}")
        ax.set(title=title, xlabel=xl, ylabel=yl)
    fig.tight_layout()
    save(fig, path)
    return (
        f"Mixture components (2-sigma ellipses of their marginals) over the training data: "
        f"{what} - tight where a frame pins the motion."
    )


def finite(x: float) -> str:
    """Format a number for the report (NaN as a dash)."""
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:g}"
