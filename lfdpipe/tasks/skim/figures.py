"""The skim's report figures: raking height, sub-task times, pace, dross, scenes.

Drawn with :mod:`lfdpipe.report.figures` (Agg, byte-identical PNGs); each returns its
caption.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle

from lfdpipe.report.figures import (
    ACTION_COLOURS,
    SMALL,
    save,
)
from lfdpipe.tasks.frameskill.figures import fig_subtask_times as family_times
from lfdpipe.tasks.frameskill.figures import fig_sweep as family_sweep
from lfdpipe.tasks.skim.config import SKIM_SUBTASKS, DrossBathScene
from lfdpipe.tasks.skim.scoring import Dross, SkimGroup, SkimScenario

__all__ = [
    "fig_dross",
    "fig_skim_scenes",
    "fig_raking_height",
    "fig_subtask_times",
    "fig_sweep",
]


class _Scored(NamedTuple):
    """One scored budget run of a scene: how it was run, its efficiency and dross."""

    name: str
    mode: str
    efficiency_pct: float
    dross: Dross


def _dross_timeline(ax: Axes, rec: _Scored, per_ball: float, penalty: float) -> None:
    d = rec.dross
    tl = d["timeline"]
    eff = np.array(tl["in_bucket"]) * per_ball - np.array(tl["spilled"]) * penalty
    for op in d["operations"]:
        colour = ACTION_COLOURS["T2" if op["kind"] == "raking" else "T3"]
        ax.axvspan(op["start_s"], op["end_s"], color=colour, alpha=0.15, lw=0)
    ax.step(tl["t_s"], eff, where="post", color="k", lw=1.4, label="efficiency (%)")
    ax.step(tl["t_s"], tl["in_bucket"], where="post", color="#4c72b0", lw=0.9,
            label="balls in the bucket")  # fmt: skip
    ax.step(tl["t_s"], tl["spilled"], where="post", color="#c44e52", lw=0.9,
            label="balls spilled")  # fmt: skip
    ax.set(
        xlim=(0, d["budget_s"]),
        xlabel="time in the budget (s)",
        ylabel="efficiency (%), balls",
        title=f"{rec.name} {rec.mode}: {rec.efficiency_pct:.0f} %, "
        f"{d['raking_operations']} raking and {d['scooping_operations']} scooping "
        "operations",
    )
    ax.title.set_fontsize(9)
    ax.legend(fontsize=SMALL, loc="upper left")


def fig_dross(records: Sequence[SkimScenario], per_ball: float, penalty: float, path: Path) -> str:
    """Thesis Figs. 5.4-5.5: dross removed in the 100 s budget, every scene and one timeline."""
    scored = [r for r in records if "dross" in r and r["dross"]["timeline"]]
    runs = [_Scored(r["name"], r["mode"], r["efficiency_pct"], r["dross"]) for r in scored]
    first = runs[0].name
    shown = [r for r in runs if r.name == first]
    runs += [
        _Scored(r["name"], "replayed", p["efficiency_pct"], p["dross"])
        for r in scored if (p := r.get("replay"))
    ]  # fmt: skip
    fig = plt.figure(figsize=(11, 2.8 + 2.4 * len(shown)))
    grid = fig.add_gridspec(len(shown), 2, width_ratios=(1.1, 1.0))
    bars = fig.add_subplot(grid[:, 0])
    names = sorted({r.name for r in runs})
    modes = [m for m in ("autonomous", "manual", "replayed") if any(r.mode == m for r in runs)]
    width = 0.8 / len(modes)
    colours = {"autonomous": "#c44e52", "manual": "0.35", "replayed": "0.75"}
    for i, mode in enumerate(modes):
        val = {r.name: r.efficiency_pct for r in runs if r.mode == mode}
        ys = [val.get(n, np.nan) for n in names]
        mean = float(np.nanmean(ys))
        bars.barh(np.arange(len(names)) + i * width, ys, width, color=colours[mode],
                  label=f"{mode} (mean {mean:.0f} %)")  # fmt: skip
    marks = ((68.0, "thesis autonomous 68 %", ":"), (90.0, "target manual 90 %", "--"),
             (100.0, "thesis manual 100 %", ":"))  # fmt: skip
    for x, label, ls in marks:
        bars.axvline(x, color="k", ls=ls, lw=1)
        bars.text(x, 0.3, label, transform=bars.get_xaxis_transform(), fontsize=SMALL,
                  ha="right", va="bottom", rotation=90)  # fmt: skip
    bars.axvline(0, color="k", lw=0.6)
    bars.set_yticks(np.arange(len(names)) + width * (len(modes) - 1) / 2, names, fontsize=SMALL)
    bars.invert_yaxis()
    bars.set(xlabel="dross removal efficiency in the budget (%)", title="every scene")
    bars.legend(fontsize=SMALL, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3)
    for k, rec in enumerate(shown):
        _dross_timeline(fig.add_subplot(grid[k, 1]), rec, per_ball, penalty)
    fig.tight_layout()
    save(fig, path)
    return (
        f"Dross removal over the 100 s budget of repeated T1-T3 cycles (thesis Figs. "
        f"5.4-5.5), left in each of the {len(names)} scored scenes (the learned cycle "
        "repeated; where the scene has a demonstration, the simulated operator in closed "
        "loop - manual - and the demonstration repeated open loop; dotted the thesis' 68 % "
        "and 100 %, dashed the operator's 90 % target), right over time in "
        f"{first}: the efficiency ({per_ball:.3f} % per ball in the bucket, -{penalty:g} % "
        "per spilled ball, black), the balls in the bucket and spilled, with the raking (T2, "
        "orange) and scooping (T3, red) operations shaded."
    )


def fig_skim_scenes(
    rollouts: pd.DataFrame, records: Sequence[SkimScenario], scene: DrossBathScene, path: Path
) -> str:
    """Every scene's reproduction from above with its task frames (small multiples)."""
    auto = [r for r in records if r["mode"] == "autonomous"]
    cols = min(4, len(auto))
    rows = math.ceil(len(auto) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.0 * cols, 2.9 * rows), squeeze=False)
    cx, cy = scene.bath_center
    sx, sy = scene.bath_size[0] / 2, scene.bath_size[1] / 2
    for ax, rec in zip(axes.ravel(), auto, strict=False):
        ax.add_patch(Rectangle((cx - sx, cy - sy), 2 * sx, 2 * sy, fill=False, color="0.5"))
        g = rollouts[(rollouts["scenario"] == rec["name"]) & (rollouts["mode"] == "autonomous")]
        for sub_task in ("T1", "T2", "T3"):
            m = (g["subtask"] == sub_task).to_numpy()
            ax.plot(g["exe_x"][m], g["exe_y"][m], color=ACTION_COLOURS[sub_task], lw=1.2)
        frames = list(rec.get("frames", {}).items())
        for k, (_, v) in enumerate(frames):
            ax.plot(v[0], v[1], "x^s"[k % 3], color="k", ms=6, mfc="none")
            ax.annotate(f"TP{k + 1}", (v[0], v[1]), fontsize=SMALL, xytext=(3, 3),
                        textcoords="offset points")  # fmt: skip
        ax.set_title(f"{rec['name']}\n{_skim_outcome(rec, g, frames)}", fontsize=SMALL)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=SMALL)
    for ax in axes.ravel()[len(auto) :]:
        ax.axis("off")
    axes[-1, 0].set(xlabel="x (m)", ylabel="y (m)")
    handles = [Line2D([], [], color=ACTION_COLOURS[t], label=t) for t in ("T1", "T2", "T3")]
    fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=SMALL)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    save(fig, path)
    done = sum(r["success"] for r in auto)
    return (
        f"Top view (equal scale) of every autonomous reproduction, {done} of {len(auto)} "
        "successful: training scenes (each demonstration's frames) and unseen ones (frames "
        "drawn from the scene's ranges), T1 green, T2 orange, T3 red, the task frames TP1, "
        "TP2, TP3 and the bath outline; each title gives how far the executed tool ended "
        "from the last frame (the bucket)."
    )


def _skim_outcome(rec: SkimScenario, g: pd.DataFrame, frames: list[tuple[str, list[float]]]) -> str:
    """Return a panel title's outcome: stopped, or how far the tool ended from the bucket."""
    if not rec["success"]:
        return "stopped"
    if not frames or g.empty:
        return "completed"
    end = g[["exe_x", "exe_y"]].to_numpy()[-1]
    gap = float(np.hypot(*(end - np.asarray(frames[-1][1][:2], dtype=float))))
    return f"ends {gap * 100:.0f} cm from TP{len(frames)}"


def fig_raking_height(rollouts: pd.DataFrame, zinc: float, path: Path) -> str:
    """Thesis Fig. 5.2: tool height against the zinc level during raking."""
    fig, ax = plt.subplots(figsize=(8, 3.6))
    for mode, colour in (("manual", "0.5"), ("autonomous", "C3")):
        g = rollouts[(rollouts["mode"] == mode) & (rollouts["subtask"] == "T2")]
        for i, (_, s) in enumerate(g.groupby("scenario")):
            t = s["t_s"].to_numpy() - s["t_s"].to_numpy()[0]
            ax.plot(
                t, (s["exe_z"] - zinc) * 1000, color=colour, lw=0.7, label=mode if i == 0 else None
            )
    ax.axhline(0, color="k", lw=0.8)
    ax.set(
        xlabel="time in T2 (s)",
        ylabel="tool height - zinc level (mm)",
        title="bath disturbance while raking",
    )
    ax.legend()
    fig.tight_layout()
    save(fig, path)
    spread = {}
    for mode in ("manual", "autonomous"):
        g = rollouts[(rollouts["mode"] == mode) & (rollouts["subtask"] == "T2")]
        if len(g):
            spread[mode] = float(g.groupby("scenario")["exe_z"].std().mean()) * 1000
    text = (
        "Tool height relative to the zinc level during raking, every scene: replayed "
        "demonstrations (grey) and autonomous TP-GMR (red)."
    )
    if len(spread) == 2:
        text += (
            f" Height std per scene, mean: {spread['autonomous']:.2f} mm autonomous vs "
            f"{spread['manual']:.2f} mm manual (thesis Fig. 5.2: autonomous smoother)."
        )
    return text


def fig_subtask_times(summary: Mapping[str, SkimGroup], path: Path) -> str:
    """Thesis Fig. 5.3: time per sub-task, manual vs autonomous (the family's figure)."""
    keys = ("training_manual", "training_autonomous", "generalisation_autonomous")
    groups = {k: summary[k]["time_s_mean"] for k in keys if k in summary}
    return family_times(
        groups, SKIM_SUBTASKS, path, " (thesis Fig. 5.3: 43 s autonomous, 52 s manual)"
    )


def fig_sweep(sweep: dict[str, Any], manual_s: float | None, path: Path) -> str:
    """Draw the family's sweep figure with the dross and the thesis' times marked."""
    marks = [
        (43.0, "tab:blue", "--", "thesis autonomous 43 s"),
        (52.0, "tab:orange", "--", "thesis manual 52 s"),
    ]
    if manual_s is not None:
        marks.append((manual_s, "tab:orange", "-", f"replayed demos {manual_s:.1f} s"))
    series = [
        ("balls_spilled", 1.0, "^-", "balls spilled (all scenes)"),
        ("t2_height_std_m_mean", 1000.0, "s-", "T2 height std (mm)"),
    ]
    return family_sweep(
        sweep, path, marks, series, " Dashed: the thesis' 43 s and 52 s.", "dross layouts"
    )
