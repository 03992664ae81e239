"""The frame-skill family's report figures: the executed paths and the placement errors.

Drawn with :mod:`lfdpipe.report.figures` (Agg, byte-identical PNGs); each returns its
caption.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from lfdpipe.report.figures import (
    SMALL,
    save,
)

__all__ = ["fig_frameskill_paths", "fig_frameskill_errors"]


def fig_frameskill_paths(rollouts: pd.DataFrame, runs: list[dict[str, Any]], path: Path) -> str:
    """Top view of the first unseen placements: TP-GMM and world-frame tool paths."""
    names = sorted({r["name"] for r in runs if r["mode"] == "autonomous"})[:4]
    fig, axes = plt.subplots(1, max(1, len(names)), figsize=(2.6 * max(1, len(names)), 4.6))
    axes = np.atleast_1d(axes)
    lim_x = (float(rollouts["x"].min()) - 0.05, float(rollouts["x"].max()) + 0.05)
    lim_y = (float(rollouts["y"].min()) - 0.05, float(rollouts["y"].max()) + 0.05)
    for ax, name in zip(axes, names, strict=False):
        ax.set(xlim=lim_x, ylim=lim_y)
        g = rollouts[rollouts["scenario"] == name]
        for abl, colour, label in (
            (None, "#4c72b0", "TP-GMM"),
            ("world_frame", "#c44e52", "world GMR"),
        ):
            h = g[g["ablation"].isna()] if abl is None else g[g["ablation"] == abl]
            ax.plot(h["x"], h["y"], color=colour, lw=1.0, label=label)
        rec = next(r for r in runs if r["name"] == name and "ablation" not in r)
        for fname, pose in rec["frames"].items():
            ax.plot(pose[0], pose[1], "k+", ms=9)
            ax.annotate(
                fname, (pose[0], pose[1]), fontsize=SMALL, xytext=(3, 3),
                textcoords="offset points",
            )  # fmt: skip
        ax.set(aspect="equal", adjustable="box", title=name, xlabel="x (m)")
    axes[0].set_ylabel("y (m)")
    axes[0].legend(fontsize=SMALL)
    fig.tight_layout()
    save(fig, path)
    return (
        "Tool paths seen from above for unseen placements of the task frames (+): TP-GMM "
        "follows the frames, the world-frame GMR goes where the frames were on average."
    )


def fig_frameskill_errors(summary: dict[str, Any], tolerance: float, path: Path) -> str:
    """Mean end error of every sub-task: TP-GMM, world-frame GMR, the demonstrations."""
    groups = [
        ("generalisation_autonomous", "TP-GMM (unseen)", "#4c72b0"),
        ("generalisation_autonomous_world_frame", "world GMR (unseen)", "#c44e52"),
        ("training_manual", "demonstrations", "#8c8c8c"),
    ]
    present = [(k, lab, c) for k, lab, c in groups if k in summary]
    subs = list(summary[present[0][0]]["end_error_m_mean"]) if present else []
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    width = 0.8 / max(1, len(present))
    for i, (k, lab, c) in enumerate(present):
        vals = [summary[k]["end_error_m_mean"][s] * 1000 for s in subs]
        ax.bar(np.arange(len(subs)) + i * width, vals, width, color=c, label=lab)
    ax.axhline(
        tolerance * 1000, color="black", ls=":", lw=1, label=f"tolerance {tolerance * 1000:g} mm"
    )
    ax.set_xticks(np.arange(len(subs)) + width * (len(present) - 1) / 2, subs)
    ax.set(ylabel="distance to target at the end (mm)", yscale="log", title="sub-task end errors")
    ax.legend(fontsize=SMALL)
    fig.tight_layout()
    save(fig, path)
    return "Mean distance of each sub-task's end to its target frame (log scale), per model."
