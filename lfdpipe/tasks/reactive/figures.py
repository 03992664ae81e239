"""The reactive family's report figures: the evaluation, the driven paths, features by action.

Drawn with :mod:`lfdpipe.report.figures` (Agg, byte-identical PNGs); each returns its
caption.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

from lfdpipe.report.figures import (
    ACTION_COLOURS,
    SMALL,
    save,
)
from lfdpipe.tasks.reactive.drive import ReactiveScenario
from lfdpipe.tasks.reactive.evaluate import Evaluation
from lfdpipe.tasks.reactive.select import Selection

__all__ = [
    "fig_reactive_evaluation",
    "fig_reactive_paths",
    "fig_reactive_features",
    "fig_reactive_selection",
]


def _action_colours(actions: list[str]) -> dict[str, Any]:
    cmap = plt.get_cmap("tab10")
    return {a: ACTION_COLOURS.get(a, cmap(i % 10)) for i, a in enumerate(actions)}


def fig_reactive_evaluation(evaluation: Evaluation, actions: list[str], path: Path) -> str:
    """Leave-one-episode-out: accuracy of the policy and the baselines, and its confusion."""
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 4), gridspec_kw={"width_ratios": [1, 1.3]})
    methods = (evaluation["policy"], evaluation["knn"], evaluation["random_forest"])
    names = ("GMM policy", "k-NN", "RandomForest")
    acc = [m["accuracy"] or 0.0 for m in methods]
    bars = ax0.bar(list(names), acc, color=["#4c72b0", "#8c8c8c", "#8c8c8c"])
    for b, v in zip(bars, acc, strict=True):
        ax0.text(b.get_x() + b.get_width() / 2, v + 0.01, f"{v:.3f}", ha="center", fontsize=8)
    ax0.set(ylim=(0, 1.08), ylabel="accuracy (held-out episodes)",
            title=f"leave-one-episode-out, {evaluation['folds']} folds")  # fmt: skip
    conf = np.asarray(evaluation["policy"]["confusion"], dtype=np.float64)
    share = conf / np.maximum(conf.sum(axis=1, keepdims=True), 1)
    ax1.imshow(share, cmap="Blues", vmin=0, vmax=1)
    for i in range(len(actions)):
        for j in range(len(actions)):
            ax1.text(j, i, str(int(conf[i, j])), ha="center", va="center", fontsize=SMALL,
                     color="white" if share[i, j] > 0.5 else "black")  # fmt: skip
    ax1.set_xticks(range(len(actions)), actions, rotation=30, ha="right", fontsize=SMALL)
    ax1.set_yticks(range(len(actions)), actions, fontsize=SMALL)
    ax1.set(xlabel="predicted", ylabel="demonstrated", title="policy confusion (counts)")
    fig.tight_layout()
    save(fig, path)
    return (
        "Left: accuracy on held-out episodes of the fitted policy and of two scikit-learn "
        "baselines on the same features and folds. Right: the policy's confusion matrix."
    )


def fig_reactive_selection(selection: Selection, path: Path) -> str:
    """Draw ``fit.select``'s grid: held-out accuracy against k_max, a line per floor and window."""
    grid = selection["grid"]
    fig, ax = plt.subplots(figsize=(6, 3.6))
    inputs = sorted({(g["window"], g["context"]) for g in grid})
    for w, c in inputs:
        for reg in sorted({g["reg_covar"] for g in grid}):
            pts = sorted(
                (g["k_max"], g["accuracy"])
                for g in grid
                if g["reg_covar"] == reg and (g["window"], g["context"]) == (w, c)
            )
            label = f"reg_covar {reg:g}" + (f", window {w}, context {c}" if len(inputs) > 1 else "")
            ax.plot(*zip(*pts, strict=True), marker="o", label=label)
    best = selection["chosen"]
    ax.plot(best["k_max"], best["accuracy"], marker="*", markersize=14, color="black",
            linestyle="none", label="chosen")  # fmt: skip
    ax.set_xscale("log", base=2)
    ks = sorted({g["k_max"] for g in grid})
    ax.set_xticks(ks, [str(k) for k in ks])
    ax.set(xlabel="k_max (GMM components per action, at most)",
           ylabel="accuracy (held-out episodes)",
           title=f"settings by leave-one-episode-out, {selection['folds']} folds")  # fmt: skip
    ax.legend(fontsize=SMALL)
    fig.tight_layout()
    save(fig, path)
    return (
        "The policy's settings (fit.select): accuracy on held-out episodes of every k_max, "
        "covariance floor, decision window and temporal context tried; the star is the one "
        f"fitted (k_max {best['k_max']}, reg_covar {best['reg_covar']:g}, window "
        f"{best['window']} scans, context {best['context']} decisions)."
    )


def fig_reactive_paths(
    segments: np.ndarray,
    waypoints: list[tuple[float, float, float]],
    rollouts: pd.DataFrame,
    runs: Sequence[ReactiveScenario],
    path: Path,
) -> str:
    """Draw the scene's walls, its waypoints and every closed-loop run from its start pose.

    The runs of ``reproduce.variants`` and ``no_flag``, and those in unseen worlds, are
    left out: the figure is the shipped policy in this scene.
    """
    fig, ax = plt.subplots(figsize=(7, 5.5))
    for x0, y0, x1, y1 in segments:
        ax.plot([x0, x1], [y0, y1], color="black", lw=1.5)
    for x, y, r in waypoints:
        ax.add_patch(Circle((x, y), r, fill=False, ls=":", color="#8c8c8c"))
    # the shipped policy's runs in this scene: not the ablation's (drawn in their own
    # modes), not the unseen worlds' (other walls)
    ok = {
        r["name"]: r["success"]
        for r in runs
        if r["mode"] == "autonomous" and not r.get("ablation") and r["kind"] == "training"
    }
    for (name, mode), g in rollouts.groupby(["scenario", "mode"], sort=True):
        if mode == "manual":
            ax.plot(g["x"], g["y"], color="#bbbbbb", lw=0.6, zorder=0)
            continue
        if mode != "autonomous" or str(name) not in ok:
            continue
        colour = "#4c72b0" if ok.get(str(name)) else "#c44e52"
        ax.plot(g["x"], g["y"], color=colour, lw=0.8, alpha=0.8)
        ax.plot(g["x"].iloc[0], g["y"].iloc[0], "o", color=colour, ms=3)
    n_ok = sum(ok.values())
    title = f"closed loop: {n_ok} of {len(ok)} runs complete"
    ax.set(aspect="equal", xlabel="x (m)", ylabel="y (m)", title=title)
    handles = [
        Line2D([], [], color="#4c72b0", label="completed"),
        Line2D([], [], color="#c44e52", label="failed"),
        Line2D([], [], color="#bbbbbb", label="demonstration"),
        Line2D([], [], color="#8c8c8c", ls=":", label="waypoint"),
    ]
    ax.legend(handles=handles, fontsize=SMALL, loc="best")
    fig.tight_layout()
    save(fig, path)
    return (
        "The fitted policy driving the scene from every start pose (dots), with the same "
        "online feature code as lfd extract; grey: the demonstrations' logged paths; "
        "dotted circles are the route's waypoints."
    )


def fig_reactive_features(
    feats: pd.DataFrame, inputs: list[str], actions: list[str], path: Path
) -> str:
    """Scatter two feature columns of every decision, coloured by the demonstrated action."""
    fig, ax = plt.subplots(figsize=(6, 4.5))
    colours = _action_colours(actions)
    a, b = inputs[0], inputs[1] if len(inputs) > 1 else inputs[0]
    for act in actions:
        g = feats[feats["segment"] == act]
        if len(g):
            ax.scatter(g[a], g[b], s=4, color=colours[act], label=f"{act} ({len(g)})", alpha=0.6)
    ax.set(xlabel=f"{a} (m)", ylabel=f"{b} (m)", title="decisions by demonstrated action")
    ax.legend(fontsize=SMALL, markerscale=3)
    fig.tight_layout()
    save(fig, path)
    return f"Every decision's {a} and {b}, coloured by the action the operator demonstrated."
