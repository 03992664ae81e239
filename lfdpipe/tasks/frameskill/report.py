"""The frame-skill report: the model's figures, TP-GMM against the world frame on placements."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, NotRequired, TypedDict

import numpy as np
import pandas as pd

from lfdpipe.report.document import of, plural
from lfdpipe.report.metrics import RunMetrics
from lfdpipe.sim.retime import SubtaskTiming
from lfdpipe.tasks.base import Figure, HeadlineRow, ReportInputs
from lfdpipe.tasks.frameskill.config import FrameSkillConfig
from lfdpipe.tasks.frameskill.fit import FrameSkillMeta, frameskill_meta
from lfdpipe.tasks.frameskill.frames import (
    frame_poses,
    frame_transforms,
    read_frames,
    subtask_model,
)
from lfdpipe.tasks.frameskill.reproduce import (
    FrameSkillGroup,
    FrameSkillMetrics,
    FrameSkillScenario,
    frameskill_metrics,
)
from lfdpipe.tasks.rounds import loop_row

__all__ = [
    "frameskill_headline", "frameskill_figures", "model_figures", "timing_rows", "sweep_comment",
    "timing_comment", "cycle_row",
]  # fmt: skip


def _errors(s: FrameSkillGroup) -> str:
    return ", ".join(f"{k} {v * 1000:.1f}" for k, v in s["end_error_m_mean"].items())


#: how the report names a constraint of the retimer (:data:`lfdpipe.sim.retime.CONSTRAINTS`)
_CONSTRAINT_NAMES = {
    "joint_speed": "joint speed",
    "joint_accel": "joint acceleration",
    "tool_speed": "tool speed",
    "tool_horizontal_speed": "horizontal tool speed",
    "tool_accel": "tool acceleration",
    "tool_turn": "tool turning",
}


class Timed(TypedDict):
    """A scenario record of a retimed run (``timing = "time_optimal"``), any cell's."""

    timing: NotRequired[dict[str, SubtaskTiming]]


def timing_rows(runs: Sequence[Timed], what: str = "the joint limits") -> list[HeadlineRow]:
    """Return the retimed cycle against the demonstrated timing and the bound, and what binds.

    ``runs``: scenario records with a ``timing`` (``timing = "time_optimal"``); ``what``
    names the limits the cycle was retimed under.
    """
    timed = [r["timing"] for r in runs if "timing" in r]
    if not timed:
        return []
    subs = list(timed[0])

    def mean(key: Literal["demonstrated", "retimed", "time_optimal_bound"]) -> float:
        return float(np.mean([sum(t[s][key] for s in subs) for t in timed]))

    totals = [sum(t[s]["retimed"] for s in subs) for t in timed]
    per = ", ".join(
        f"{s} {np.mean([t[s]['retimed'] for t in timed]):.2f}/"
        f"{np.mean([t[s]['time_optimal_bound'] for t in timed]):.2f}"
        for s in subs
    )
    rows: list[HeadlineRow] = [
        (
            f"cycle time, the learned path retimed under {what} (TP-GMM runs)",
            f"{mean('retimed'):.2f} s mean ({min(totals):.2f}-{max(totals):.2f} s) against "
            f"the demonstrations' {mean('demonstrated'):.2f} s",
            "-",
            f"time-optimal bound at the full limits {mean('time_optimal_bound'):.2f} s; per "
            f"sub-task (s, retimed/bound): {per}",
        )
    ]
    if all("active" in t[s] for t in timed for s in subs):
        rows.append(_bound_row(timed, subs))
    return rows


def sweep_comment(sweep: dict[str, Any], layouts: str = "dross layouts") -> str:
    """Say what the limit sweep chose, over which values and scenes, and what stopped it.

    ``layouts``: what a scene's repetitions vary (``scenes.layouts`` > 1).
    """
    rows = sweep["sweep"]
    grid = ", ".join(f"{r['value']:g}" for r in rows)
    stop = sweep.get("stopped_by")
    why = f"; {stop['value']:g} failed on {', '.join(stop['failed_on'])}" if stop else ""
    used = sweep["scenes"]
    swept, total = used["swept"], used["training"]
    where = f"{swept} of {total}" if swept < total else f"{total}"
    where += f" training {plural(total, 'scene')}"
    if used["layouts"] > 1:
        where += f", {used['layouts']} {layouts} each"
    if sweep.get("search") == "until_failure":
        where += ", ascending up to the first failing value"
    chosen = f"{sweep['limit']} = {sweep['chosen']:g}"
    return f"{chosen} chosen by the sweep ({grid} in {where}){why}"


def timing_comment(timing: Mapping[str, Any] | None, retimed: bool) -> str:
    """Say how the cycle was timed: retimed under the limits (and the sweep), or a setting.

    ``timing``: ``metrics.json``'s (its ``speed_factor``, its ``sweep``); ``retimed``:
    whether the runs were retimed (``timing = "time_optimal"``).
    """
    if not retimed:
        sf = (timing or {}).get("speed_factor")
        return (
            f"executed at reproduce.speed_factor {sf:g}x the demonstrations' mean speed, a "
            "setting: the time follows from it"
            if sf is not None
            else "each sub-task as long as its demonstrations"
        )
    note = "the learned path retimed time-optimally (TOPP-RA) under the joint and tool limits"
    sweep = (timing or {}).get("sweep")
    return f"{note}; {sweep_comment(sweep)}" if sweep else note


def cycle_row(
    t_auto: float, t_man: float, n_auto: int, n_man: int, subtasks: Sequence[str], timing: str
) -> HeadlineRow:
    """Return the training scenes' time per cycle: the skill against the demonstrations.

    ``t_auto``, ``t_man``: the mean time of the autonomous runs and of the demonstrations
    replayed, in ``n_auto`` and ``n_man`` training scenes; ``timing`` says how the cycle
    was timed (:func:`timing_comment`).
    """
    fewer = (
        f"; manual: the demonstrations of {n_man} of the {n_auto} training scenes replayed "
        "(reproduce.manual_scenes)"
        if n_man < n_auto
        else ""
    )
    return (
        f"time per cycle {'+'.join(subtasks)}, autonomous vs manual",
        f"{t_auto:.1f} s vs {t_man:.1f} s",
        "-",
        f"{timing}; ratio {t_auto / t_man:.2f}{fewer}",
    )


def _sweep_row(rep: FrameSkillMetrics) -> list[HeadlineRow]:
    """Return the limit sweep's row: the value chosen, the cycle time at each value."""
    sweep = rep.get("timing", {}).get("sweep")
    if sweep is None:
        return []
    times = ", ".join(f"{r['value']:g}: {r['time_s_mean']:.2f} s" for r in sweep["sweep"])
    return [
        (
            f"the limit sweep of {sweep['limit']} (the demonstrations' placements)",
            f"{sweep['chosen']:g} chosen",
            "-",
            f"{sweep_comment(sweep)}; mean time per value: {times}",
        )
    ]


def _bound_row(timed: list[dict[str, SubtaskTiming]], subs: list[str]) -> HeadlineRow:
    """Return which constraint bounds each sub-task's retimed time, and each limit's peak use."""
    active = []
    for s in subs:
        share = {c: float(np.mean([t[s]["active"][c] for t in timed])) for c in _CONSTRAINT_NAMES}
        top = max(share, key=lambda c: share[c])
        active.append(f"{s} {_CONSTRAINT_NAMES[top]} {share[top]:.0%}")
    ratio = [
        sum(t[s]["retimed"] for s in subs) / sum(t[s]["bound_all"] for s in subs) for t in timed
    ]
    peak = {
        c: max(t[s]["peak_use"][c] for t in timed for s in subs)
        for c in ("joint_speed", "joint_accel")
    }
    return (
        "what bounds the retimed cycle: the constraint active the longest per sub-task",
        "; ".join(active),
        "-",
        f"retimed / time-optimal bound under every limit at full: {min(ratio):.3f}-"
        f"{max(ratio):.3f}; planned peak joint speed {peak['joint_speed']:.0%} and "
        f"acceleration {peak['joint_accel']:.0%} of a limit",
    )


def _joint_row(runs: list[FrameSkillScenario]) -> list[HeadlineRow]:
    """Return the peak joint speed against the limits, and how many runs warned."""
    if not runs:
        return []
    warned = sum(1 for r in runs if r["deviation_warnings"])
    lag = " (held to the limits, the arm lags where the skill moves faster)" if warned else ""
    return [
        (
            "the arm's joints against their velocity limits (TP-GMM runs)",
            f"peak {max(r['joint_speed_use'] for r in runs) * 100:.0f} % of a limit",
            "-",
            f"runs with a deviation warning: {warned} of {len(runs)}{lag}",
        )
    ]


def frameskill_headline(metrics: RunMetrics) -> list[HeadlineRow]:
    """Rows of numbers this run measured."""
    rows: list[HeadlineRow] = []
    rep = frameskill_metrics(metrics.get("reproduce"))
    if rep is None:
        return rows
    summ = rep.get("summary", {})
    tp, world = (
        summ.get("generalisation_autonomous"),
        summ.get("generalisation_autonomous_world_frame"),
    )
    tol = rep["tolerance_m"]
    if tp:
        rows.append(
            (
                f"unseen placements: every sub-task within {tol * 100:g} cm, no collision (TP-GMM)",
                f"{of(tp)}, {tp['collisions']} collisions",
                "-",
                f"mean end error per sub-task (mm): {_errors(tp)}",
            )
        )
    if world:
        rows.append(
            (
                "the same placements, plain GMR in the world frame",
                f"{of(world)}, {world['collisions']} collisions",
                "-",
                f"mean end error per sub-task (mm): {_errors(world)}",
            )
        )
    runs = [
        r for r in rep.get("scenarios", [])
        if r["mode"] == "autonomous" and "ablation" not in r and "joint_speed_use" in r
    ]  # fmt: skip
    rows += timing_rows(runs) + _sweep_row(rep) + _joint_row(runs)
    auto, man = summ.get("training_autonomous"), summ.get("training_manual")
    if auto and man:
        retimed = any("timing" in r for r in runs)
        subs = list(auto["end_error_m_mean"])
        note = timing_comment(rep.get("timing"), retimed)
        rows.append(
            cycle_row(auto["time_s_mean"], man["time_s_mean"], auto["scenes"], man["scenes"],
                      subs, note)
        )  # fmt: skip
    if man:
        rows.append(
            (
                "the demonstrations, scored by the same rule",
                of(man),
                "-",
                f"mean end error per sub-task (mm): {_errors(man)}",
            )
        )
    return rows + loop_row(metrics.get("improve"), scenes="unseen placements")


def _components(arrays: dict[str, np.ndarray], meta: FrameSkillMeta, feats: pd.DataFrame,
                figdir: Path) -> Figure:  # fmt: skip
    """Draw the components of the sub-task learned in the most frames, seen from each."""
    from lfdpipe.report import figures as F  # matplotlib loads only to draw

    subs = meta["subtasks"]
    s = max(subs, key=lambda n: len(subs[n]["frames"]))  # the first of the most frames
    rows = feats[feats["segment"] == s]
    panels = []
    for j, pre in enumerate(subs[s]["frames"]):
        mu = arrays[f"{s}.means"][:, j, 1:3]
        cv = arrays[f"{s}.covariances"][:, j, 1:3, 1:3]
        data_ = rows[[f"{pre}.x", f"{pre}.y"]].to_numpy()
        panels.append((f"{s} seen from {pre}", data_, mu, cv, (f"{pre} x (m)", f"{pre} y (m)")))
    what = f"the {s} TP-GMM seen from {' and from '.join(subs[s]['frames'])}"
    return ("components.png", F.fig_components(panels, figdir / "components.png", what))


def model_figures(data: ReportInputs, figdir: Path) -> list[Figure]:
    """Draw the segmentation, frame relevance, components, the first scene's reproduction."""
    from lfdpipe.report import figures as F  # matplotlib loads only to draw
    from lfdpipe.tasks.frameskill import figures as TF

    feats = data.features
    if feats is None:
        return []
    out: list[Figure] = [
        ("segmentation.png", F.fig_segmentation(feats, "timestamp", figdir / "segmentation.png"))
    ]
    if data.model is None:
        return out
    arrays, meta = data.model[0], frameskill_meta(data.model[1])
    if "relevance_grid" in arrays:  # stored since the family's fit has frame relevance
        out.append(("relevance.png", TF.fig_relevance(arrays, meta, figdir / "relevance.png")))
    out.append(_components(arrays, meta, feats, figdir))
    frames = read_frames(data.run_dir)
    pose = frame_poses(frames[frames["episode_index"] == frames["episode_index"].min()])
    repro = {}
    for s, sub in meta["subtasks"].items():
        A, b = frame_transforms(pose, sub["frames"], len(meta.get("extra", [])))
        mean, cov = subtask_model(arrays, s).reproduce(A, b, np.linspace(0, 1, 200))
        std = np.sqrt(np.diagonal(cov, axis1=1, axis2=2))
        repro[s] = (mean[:, :3], std[:, :3])
    demos = [
        (g["segment"].to_numpy(dtype=object), g[["x", "y", "z"]].to_numpy())
        for _, g in feats.groupby("episode_index")
    ]
    path = figdir / "reproduction.png"
    out.append(
        (
            "reproduction.png",
            TF.fig_subtask_reproduction(demos, repro, list(meta["subtasks"]), path),
        )
    )
    return out


def frameskill_figures(cfg: FrameSkillConfig, data: ReportInputs, figdir: Path) -> list[Figure]:
    """Draw the model's figures, the placements' tool paths for both models, end errors."""
    from lfdpipe.tasks.frameskill import figures as TF

    out: list[Figure] = model_figures(data, figdir)
    rep = frameskill_metrics(data.reproduce)
    if rep is None:
        return out
    if data.rollouts is not None and len(data.rollouts) and "scenarios" in rep:
        name = "placements.png"
        out.append((name, TF.fig_frameskill_paths(data.rollouts, rep["scenarios"], figdir / name)))
        name = "end_errors.png"
        cap = TF.fig_frameskill_errors(rep.get("summary", {}), rep["tolerance_m"], figdir / name)
        out.append((name, cap))
    sweep = rep.get("timing", {}).get("sweep")
    if sweep is not None:
        out.append(("sweep.png", TF.fig_sweep(sweep, figdir / "sweep.png")))
    groups = _subtask_times(rep.get("scenarios", []), list(cfg.skill.subtasks))
    if any(k.startswith("training_") for k in groups):  # the skill against the operator
        name = "subtask_times.png"
        out.append((name, TF.fig_subtask_times(groups, list(cfg.skill.subtasks), figdir / name)))
    return out


def _subtask_times(
    records: Sequence[FrameSkillScenario], subtasks: list[str]
) -> dict[str, dict[str, float]]:
    """Return per summary group (TP-GMM runs, the replays) each sub-task's mean time (s)."""
    groups: dict[str, list[dict[str, float]]] = {}
    for r in records:
        if "ablation" not in r and all(s in r["time_s"] for s in subtasks):
            groups.setdefault(f"{r['kind']}_{r['mode']}", []).append(r["time_s"])
    return {
        k: {s: round(float(np.mean([t[s] for t in ts])), 2) for s in [*subtasks, "total"]}
        for k, ts in groups.items()
    }
