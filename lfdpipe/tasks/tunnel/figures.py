"""The tunnel's report figures: the flag's effect, the demonstrated and the driven routes.

Drawn with :mod:`lfdpipe.report.figures` (Agg, byte-identical PNGs); each returns its
caption.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle

from lfdpipe.report.figures import (
    ACTION_COLOURS,
    SMALL,
    save,
)

__all__ = ["fig_flag_ambiguity", "fig_tunnel_routes", "fig_tunnel_driven"]


def fig_flag_ambiguity(feats: pd.DataFrame, path: Path) -> str:
    """Paper Figs. 2-3: |distance vector| vs angular speed, without and with the flag."""
    d = np.linalg.norm(feats[["fd", "ld", "rd"]].to_numpy(), axis=1)
    asp = np.degrees(feats["asp"].to_numpy())
    truth = feats["truth"].to_numpy(dtype=object)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for a in ACTION_COLOURS:
        m = truth == a
        if m.any():
            ax[0].scatter(d[m], asp[m], s=9, color=ACTION_COLOURS[a], label=a)
            ax[1].scatter(
                d[m] + 6.0 * feats["flag"].to_numpy()[m], asp[m], s=9, color=ACTION_COLOURS[a]
            )
    ax[0].set(
        title="without IE: |[fd, ld, rd]|",
        xlabel="distance vector norm (m)",
        ylabel="angular speed (deg/s)",
    )
    ax[1].set(title="with IE: flag groups (|d| + 6 m x flag)", xlabel="|d| offset by flag (m)")
    ax[0].legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    save(fig, path)
    return (
        "Distance-vector norm against the commanded angular speed at each 1 Hz decision, "
        "coloured by the demonstrated action. Left: the same state leads to left turns, "
        "right turns and U-turns. Right: split by the flag, each group holds one turning "
        "direction (the paper's Fig. 2 vs Fig. 3)."
    )


def fig_tunnel_routes(feats: pd.DataFrame, path: Path) -> str:
    """Paper Figs. 5-6: top view of the demonstrated routes, coloured by action."""
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    for _, g in feats.groupby("episode_index"):
        ax.plot(g["odom_x"], g["odom_y"], color="0.8", lw=0.8, zorder=1)
    truth = feats["truth"].to_numpy(dtype=object)
    for a in ("forward", "turn_left", "stop", "u_turn", "turn_right"):
        m = truth == a
        ax.scatter(
            feats["odom_x"][m], feats["odom_y"][m], s=6, color=ACTION_COLOURS[a], label=a, zorder=2
        )
    ax.set(
        xlabel="x (m, odometry)",
        ylabel="y (m)",
        title="demonstrated routes (odometry)",
        aspect="equal",
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    save(fig, path)
    return (
        "Odometry of every demonstrated loop, one dot per decision coloured by action: out "
        "along the main drift, left at the junction, stop and U-turn before the muck pile, "
        "back, right at the junction, U-turn at the start. Odometry drifts with wheel slip."
    )


def _tunnel_outline(ax: Any, scene: dict[str, float]) -> None:
    L, B, W = scene["main_length_m"], scene["branch_length_m"], scene["width_m"]
    w2 = W / 2
    kw = {"color": "0.35", "lw": 1.0}
    ax.plot([0, 0], [-w2, w2], **kw)  # start wall
    ax.plot([0, L - w2], [w2, w2], **kw)
    ax.plot([L - w2, L - w2], [w2, B], **kw)
    ax.plot([L + w2, L + w2], [w2, B], **kw)
    ax.plot([L + w2, L + w2 + scene.get("stub_length_m", 3.0)], [w2, w2], **kw)
    ax.plot([0, L + w2 + scene.get("stub_length_m", 3.0)], [-w2, -w2], **kw)
    ax.add_patch(Rectangle((L - w2, B), W, 0.6, color="#7f6a55"))  # muck pile face


def fig_tunnel_driven(
    rollouts: pd.DataFrame, records: list[dict[str, Any]], stub_m: float, path: Path
) -> str:
    """Paper Fig. 6: the driven routes of every scene, with the no-flag ablation."""
    scenes = [r for r in records if r["mode"] == "autonomous" and "ablation" not in r]
    n = len(scenes)
    cols = min(4, max(1, n))
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.3 * cols, 3.0 * rows), squeeze=False)
    abl = {r["name"]: r for r in records if r.get("ablation") == "no_flag"}
    for ax, rec in zip(axes.ravel(), scenes, strict=False):
        name = rec["name"]
        _tunnel_outline(ax, rec["scene"] | {"stub_length_m": stub_m})
        if rec["kind"] == "training":
            g = rollouts[(rollouts["scenario"] == name) & (rollouts["mode"] == "manual")]
            ax.plot(g["x"], g["y"], color="0.75", lw=0.8)
        g = rollouts[(rollouts["scenario"] == name) & (rollouts["mode"] == "autonomous_no_flag")]
        if len(g):
            ax.plot(g["x"], g["y"], color="#c44e52", lw=0.8, ls="--", alpha=0.8)
        g = rollouts[(rollouts["scenario"] == name) & (rollouts["mode"] == "autonomous")]
        for a, c in ACTION_COLOURS.items():
            m = (g["action"] == a).to_numpy()
            if m.any():
                ax.scatter(g["x"][m], g["y"][m], s=2, color=c, zorder=3)
        ok = "route completed" if rec["success"] else f"failed: {rec['failure']}"
        nf = abl.get(name)
        nf_txt = "" if nf is None else ("; no flag: ok" if nf["success"] else "; no flag: fails")
        ax.set_title(f"{name}\n{ok}{nf_txt}", fontsize=SMALL)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=SMALL)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    axes[-1, 0].set_xlabel("x (m)", fontsize=SMALL)
    axes[-1, 0].set_ylabel("y (m)", fontsize=SMALL)
    handles = [
        Line2D([], [], color=c, marker="o", ls="", label=a)
        for a, c in ACTION_COLOURS.items() if not a.startswith("T")
    ] + [
        Line2D([], [], color="#c44e52", ls="--", label="no flag"),
        Line2D([], [], color="0.75", label="demonstration"),
    ]  # fmt: skip
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=SMALL)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    save(fig, path)
    nf_runs = [abl[r["name"]] for r in scenes if r["name"] in abl]
    done = sum(r["success"] for r in scenes)
    text = (
        f"Driven routes (top view, equal scale) of every scene: {done} of {n} completed by the "
        "learned policy, its path coloured by the action in force, the demonstrations grey "
        "(training scenes). Unseen tunnels have other lengths and widths."
    )
    if nf_runs:
        text += (
            f" The model fitted without the flag (dashed red) completes "
            f"{sum(r['success'] for r in nf_runs)} of {len(nf_runs)} (paper Fig. 1)."
        )
    return text
