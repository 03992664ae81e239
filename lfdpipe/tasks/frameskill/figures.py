"""The frame-skill family's report figures: frame relevance, the reproduction, paths, errors.

Drawn with :mod:`lfdpipe.report.figures` (Agg, byte-identical PNGs); each returns its
caption.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from lfdpipe.report.figures import ACTION_COLOURS, FRAME_COLOURS, SMALL, frame_colours, save
from lfdpipe.sim.retime import SubtaskTiming
from lfdpipe.tasks.frameskill.fit import FrameSkillMeta
from lfdpipe.tasks.frameskill.reproduce import FrameSkillGroup, FrameSkillScenario

__all__ = [
    "fig_sweep",
    "fig_retimed_speed",
    "fig_frameskill_paths",
    "fig_frameskill_errors",
    "fig_relevance",
    "fig_subtask_reproduction",
    "subtask_colour",
]


def subtask_colour(name: str, index: int) -> str:
    """Return a sub-task's colour: the seed's T1-T3 as in every figure, else by its place."""
    return ACTION_COLOURS.get(name, FRAME_COLOURS[index % len(FRAME_COLOURS)])


def fig_relevance(arrays: dict[str, np.ndarray], meta: FrameSkillMeta, path: Path) -> str:
    """Frame relevance over the input per sub-task (thesis §4.2), one panel each."""
    grid = arrays["relevance_grid"]
    subs = list(meta["subtasks"])
    fig, axes = plt.subplots(1, len(subs), figsize=(11 / 3 * len(subs), 3.2), sharey=True,
                             squeeze=False)  # fmt: skip
    ax = axes[0]
    colours = frame_colours([f for s in meta["subtasks"].values() for f in s["frames"]])
    pinned = []
    for c, s in enumerate(subs):
        rel = arrays.get(f"{s}.relevance")
        if rel is None:
            continue
        names = list(meta["subtasks"][s]["frames"])
        for j, name in enumerate(names):
            ax[c].plot(grid, rel[:, j], label=name, color=colours[name])
        ax[c].set(title=s, xlabel=str(meta.get("input", "phase")), ylim=(-0.02, 1.02))
        ax[c].legend(fontsize=SMALL)
        if len(names) > 1:
            pinned.append(
                f"{s} starts pinned to {names[int(np.argmax(rel[0]))]} and ends pinned to "
                f"{names[int(np.argmax(rel[-1]))]}"
            )
    ax[0].set_ylabel("relevance (normalised)")
    fig.tight_layout()
    save(fig, path)
    return (
        "Which frame constrains the movement, along each sub-task: the normalised "
        "determinant of the GMR precision in each frame (one colour per frame in every "
        "panel)." + (f" {'; '.join(pinned)}." if pinned else "")
    )


def fig_subtask_reproduction(
    demos: list[tuple[np.ndarray, np.ndarray]],
    repro: dict[str, tuple[np.ndarray, np.ndarray]],
    subtasks: list[str],
    path: Path,
) -> str:
    """Thesis Fig. 5.1: demonstrations (thin) vs reproduction (bold) with the GMR envelope.

    ``demos``: (labels (n,), positions (n, 3)) per demonstration, all in the same scene's
    frame of reference; ``repro``: sub-task -> (mean (m, 3), std (m, 3)) at phase 0..1.
    """
    n = len(subtasks)
    fig, ax = plt.subplots(3, n, figsize=(11 / 3 * n, 7), sharex=True, squeeze=False)
    for c, s in enumerate(subtasks):
        colour = subtask_colour(s, c)
        for labels, pos in demos:
            seg = pos[labels == s]
            if len(seg) > 1:
                u = np.linspace(0, 1, len(seg))
                for r in range(3):
                    ax[r, c].plot(u, seg[:, r], color="0.6", lw=0.6)
        if s in repro:
            mean, std = repro[s]
            u = np.linspace(0, 1, len(mean))
            for r in range(3):
                ax[r, c].fill_between(
                    u, mean[:, r] - 2 * std[:, r], mean[:, r] + 2 * std[:, r], color=colour,
                    alpha=0.25,
                )  # fmt: skip
                ax[r, c].plot(u, mean[:, r], color=colour, lw=2.2)
        ax[0, c].set_title(s)
        ax[2, c].set_xlabel("phase")
    for r, a in enumerate("xyz"):
        ax[r, 0].set_ylabel(f"{a} (m)")
    fig.tight_layout()
    save(fig, path)
    return (
        "Tool position per axis and sub-task against phase: the demonstrations (thin grey) "
        "and the TP-GMR reproduction for the first training scene (bold) with +/- 2 GMR "
        "standard deviations; the demonstrations' frames differ, so their spread includes "
        "the frame jitter (thesis Fig. 5.1)."
    )


def fig_frameskill_paths(
    rollouts: pd.DataFrame, runs: Sequence[FrameSkillScenario], path: Path
) -> str:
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


def fig_frameskill_errors(
    summary: Mapping[str, FrameSkillGroup], tolerance: float, path: Path
) -> str:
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


def fig_retimed_speed(
    t: np.ndarray, pos: np.ndarray, labels: list[str], limits: dict[str, dict[str, float]],
    timing: dict[str, SubtaskTiming], scene: str, path: Path,
) -> str:  # fmt: skip
    """Draw the tool's speed along one scene's retimed path, each sub-task's tool limits dashed.

    ``t``, ``pos``, ``labels``: the commanded tool path per tick; ``limits``: per sub-task
    its ``speed_mps`` and ``horizontal_speed_mps`` (``[reproduce.tool_limits]``);
    ``timing``: the scene's record of what bounded each sub-task.
    """
    dt = np.diff(t)
    step = np.diff(pos, axis=0)
    keep = dt > 0
    mid = 0.5 * (t[1:] + t[:-1])[keep]
    speed = np.linalg.norm(step, axis=1)[keep] / dt[keep]
    flat = np.linalg.norm(step[:, :2], axis=1)[keep] / dt[keep]
    lab = np.asarray(labels[1:], dtype=object)[keep]
    fig, ax = plt.subplots(figsize=(9, 3.4))
    for i, sub in enumerate(dict.fromkeys(labels)):
        m = lab == sub
        if not m.any():
            continue
        c = subtask_colour(sub, i)
        ax.plot(mid[m], speed[m], color=c, lw=1.2, label=f"{sub} tool speed")
        ax.plot(mid[m], flat[m], color=c, lw=0.8, ls=":", label=f"{sub} horizontal")
        lo, hi = float(mid[m][0]), float(mid[m][-1])
        for key, dashed in (("speed_mps", True), ("horizontal_speed_mps", False)):
            v = limits.get(sub, {}).get(key)
            if v is not None and np.isfinite(v):
                ax.hlines(v, lo, hi, colors=c, linestyles="--" if dashed else "-.", lw=1)
        share = timing[sub].get("active", {}) if sub in timing else {}
        if share:
            top = max(share, key=lambda k: share[k])
            ax.text((lo + hi) / 2, 0.04, top.replace("_", " "), ha="center", fontsize=SMALL,
                    color=c, transform=ax.get_xaxis_transform())  # fmt: skip
    ax.set_yscale("symlog", linthresh=0.01)
    ax.set(xlabel="time (s)", ylabel="tool speed (m/s)", title=f"retimed path, {scene}")
    ax.legend(fontsize=SMALL, ncol=3, loc="upper right")
    fig.tight_layout()
    save(fig, path)
    return (
        f"The tool's speed along the retimed path of {scene} (solid; dotted: horizontal), "
        "each sub-task's tool limits dashed (speed) and dash-dotted (horizontal); the "
        "label over a sub-task names the constraint active the longest there (joint "
        "limits where no tool limit is drawn)."
    )


#: A horizontal line on the sweep's cycle-time panel: y (s), colour, line style, label.
Mark = tuple[float, str, str, str]
#: A further number per value on its second panel: row key, scale, format, label.
Series = tuple[str, float, str, str]


def fig_sweep(
    sweep: dict[str, Any], path: Path, marks: list[Mark] | None = None,
    series: list[Series] | None = None, note: str = "", layouts: str = "layouts",
) -> str:  # fmt: skip
    """Cycle time and tracking against the swept limit's value (a cell adds its ``series``).

    ``marks``: reference times on the cycle-time panel; ``note`` ends the caption.
    """
    rows, limit = sweep["sweep"], sweep["limit"]
    x = np.array([r["value"] for r in rows])
    t = np.array([r["time_s_mean"] for r in rows])
    ok = np.array([r["passed"] for r in rows])
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    ax[0].plot(x, t, color="0.5", lw=1)
    ax[0].scatter(x[ok], t[ok], color="tab:green", label="passed", zorder=3)
    ax[0].scatter(x[~ok], t[~ok], color="tab:red", marker="x", label="failed", zorder=3)
    for y, colour, ls, label in marks or []:
        ax[0].axhline(y, color=colour, ls=ls, lw=1, label=label)
    ax[0].axvline(sweep["chosen"], color="k", lw=1, ls=":", label=f"chosen {sweep['chosen']:g}")
    ax[0].set(xlabel=limit, ylabel="cycle time (s)", title="cycle time", xscale="log")
    ax[0].legend(fontsize=SMALL)
    ax[1].plot(x, [r["tracking_max_m"] * 1000 for r in rows], "o-", label="tracking max (mm)")
    for key, scale, fmt, label in series or []:
        ax[1].plot(x, [r[key] * scale for r in rows], fmt, label=label)
    ax[1].axhline(sweep["tracking_max_m"] * 1000, color="tab:blue", ls="--", lw=1)
    ax[1].set(xlabel=limit, title="training scenes, one cycle each", xscale="log")
    ax[1].legend(fontsize=SMALL)
    fig.tight_layout()
    save(fig, path)
    chosen = next(r for r in rows if r["value"] == sweep["chosen"])
    stop = sweep.get("stopped_by")
    why = f"; {stop['value']:g} failed on {', '.join(stop['failed_on'])}" if stop else ""
    used = sweep.get("scenes", {})
    n = used.get("swept", len(chosen["scenes"]))
    of_all = f" of {used['training']}" if n < used.get("training", 0) else ""
    each = f", {used['layouts']} {layouts} each" if used.get("layouts", 1) > 1 else ""
    full = max(len(r["scenes"]) for r in rows)
    cut = [r for r in rows if len(r["scenes"]) < full]  # stopped at its first failure
    part = "".join(
        f" {r['value']:g} stopped where it first failed ({len(r['scenes'])} of {full} runs: its "
        "points are over those)."
        for r in cut
    )
    return (
        f"The sweep of {limit} over {n}{of_all} training scenes{each}, the cycle retimed at "
        f"each value: {sweep['chosen']:g} chosen ({chosen['time_s_mean']:.1f} s per cycle)"
        f"{why}.{part}{note}"
    )


def fig_subtask_times(
    groups: Mapping[str, Mapping[str, float]], subtasks: Sequence[str], path: Path, note: str = ""
) -> str:
    """Mean time per sub-task and per cycle of each group of runs (the skim thesis' Fig. 5.3).

    ``groups``: per summary group (``training_manual``, ``training_autonomous``, ...) the
    mean seconds of each sub-task and their ``total``; ``note`` ends the caption.
    """
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    width = 0.8 / max(1, len(groups))
    names = [*subtasks, "total"]
    for i, (k, times) in enumerate(groups.items()):
        vals = [times[s] for s in names]
        ax.bar(np.arange(len(names)) + i * width, vals, width, label=k.replace("_", " "))
    ax.set_xticks(np.arange(len(names)) + width * (len(groups) - 1) / 2)
    ax.set_xticklabels(names)
    ax.set(ylabel="time (s)", title="time per sub-task (mean over scenes)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save(fig, path)
    return f"Mean time per sub-task and per cycle{note}."
