"""Frame-skill reproduce: TP-GMR for unseen frame placements, executed on the arm by IK.

``reproduce.placements`` new placements are drawn from ``[scene.frames]`` (seed
``reproduce.seed``, not a demonstration's). For each, every sub-task in order: the
product of its TP-GMM over its frames' poses (Calinon's tutorial, eq. 3.12), GMR over
the phase on a grid of its median demonstrated duration at the extract rate - or, with
``timing = "time_optimal"``, that path retimed by TOPP-RA under the joints' velocity and
acceleration limits (:mod:`lfdpipe.sim.retime`) - and the tool moved along it by the one
arm executor (:mod:`lfdpipe.sim.arm_exec`), holding the demonstrated orientation: each
joint's step held to its velocity limit, behind the safety monitor. An arm link other
than the tool's touching the table or a ``[scene.boxes]`` obstacle stops the run
(``collision_stop``); the executed position more than ``deviation_limit`` (Mahalanobis,
GMR covariance) off the learned one raises a ``deviation_warning`` once per excursion
(where IK, or the joints' speed, cannot follow). Success: every sub-task ends within
``tolerance_m`` of its target, no collision. The same placements are run with the
world-frame model (ablation ``world_frame``: plain GMR in robot coordinates), and the
demonstrations' own sub-task ends are scored by the same rule (mode ``manual``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, NotRequired, TypedDict, cast

import numpy as np
import pandas as pd

from lfdpipe._progress import amount, announce
from lfdpipe.errors import InputError
from lfdpipe.executor import map_ordered
from lfdpipe.io.path_mcap import write_path_mcap
from lfdpipe.io.rollouts import EPOCH_NS, EVENT_COLUMNS, Event, covariance_columns, write_tables
from lfdpipe.report.metrics import ReproduceMetrics
from lfdpipe.report.scenarios import GroupCounts, ScenarioRecord, summarise
from lfdpipe.schemas import episode_names, read_table
from lfdpipe.sim._bullet import bullet_client
from lfdpipe.sim.arm import KinematicWorld, Placement
from lfdpipe.sim.arm_exec import Trajectory, execute
from lfdpipe.sim.retime import SubtaskTiming, ToolLimits, joint_path
from lfdpipe.tasks.base import ReproduceContext
from lfdpipe.tasks.frameskill.config import WORLD, FrameSkillConfig
from lfdpipe.tasks.frameskill.cycles import (
    Cycle,
    Retiming,
    SweepRun,
    retime_cycle,
    retimings,
    sweep_cycles,
)
from lfdpipe.tasks.frameskill.fit import FrameSkillMeta, frameskill_meta
from lfdpipe.tasks.frameskill.plan import plan_skill
from lfdpipe.tasks.frameskill.scoring import run_score
from lfdpipe.tasks.frameskill.segment import target_position
from lfdpipe.tasks.frameskill.sweep import limits_record, run_record, with_limit
from lfdpipe.tasks.frameskill.synth import arm_scene, sample_frame_poses

if TYPE_CHECKING:  # annotations only (Python 3.13's typing has it)
    from typing_extensions import ReadOnly

__all__ = [
    "reproduce_frameskill", "FrameSkillScenario", "FrameSkillGroup", "FrameSkillTiming",
    "FrameSkillMetrics", "frameskill_metrics",
]  # fmt: skip

#: control ticks (one IK solve each) from which reproduce says how many it will run
LARGE_TICKS = 50_000


class FrameSkillScenario(ScenarioRecord):
    """A frame-skill run: the common record and each sub-task's end error (m)."""

    end_error_m: dict[str, float]
    frames: dict[str, list[float]]
    #: autonomous runs: the peak joint speed over its velocity limit (0 with no limit) and
    #: the executed tool's distance from the commanded one (max, mean)
    joint_speed_use: NotRequired[float]
    tracking_m: NotRequired[dict[str, float]]
    #: timing = "time_optimal": per sub-task, the demonstrated, retimed and bound times (s)
    timing: NotRequired[dict[str, SubtaskTiming]]


class FrameSkillGroup(GroupCounts):
    """A summary group of frame-skill runs: the counts and the mean end error per sub-task."""

    end_error_m_mean: dict[str, float]
    end_error_m_max: float
    time_s_mean: float
    tracking_max_m: NotRequired[float]


class FrameSkillTiming(TypedDict):
    """``metrics.json`` ``timing`` (a limit sweep ran): the tool limits used, the sweep's table.

    ``sweep`` is :func:`~lfdpipe.tasks.frameskill.sweep.choose_limit`'s document with
    the limit, the scenes and the search mode; its rows carry the numbers a cell watches
    under the cell's own keys.
    """

    source: str
    tool_limits: dict[str, dict[str, float]]
    sweep: dict[str, Any]


class FrameSkillMetrics(ReproduceMetrics):
    """The frame-skill family's ``05_reproduce/metrics.json``."""

    tolerance_m: float
    scenarios: ReadOnly[NotRequired[Sequence[FrameSkillScenario]]]
    summary: ReadOnly[NotRequired[Mapping[str, FrameSkillGroup]]]
    timing: NotRequired[FrameSkillTiming]


def frameskill_metrics(doc: ReproduceMetrics | None) -> FrameSkillMetrics | None:
    """Return a frame-skill run's reproduce document as the family's (None: not reproduced).

    The report reads a run with the task that wrote it (a run folder holds one task's
    outputs), so the document is the family's.
    """
    return cast("FrameSkillMetrics | None", doc)


def _plan(
    cfg: FrameSkillConfig, arrays: dict[str, np.ndarray], meta: FrameSkillMeta,
    poses: dict[str, np.ndarray], world_only: bool,
) -> Trajectory:  # fmt: skip
    """Return the skill's plan for the frames' ``poses``, the demonstrated orientation held."""
    rate = cfg.extract.rate_hz
    plan = plan_skill(arrays, meta, poses, list(arrays["durations"]), rate, world_only=world_only)
    q = arrays["orientation"]
    q_xyzw = np.array([q[1], q[2], q[3], q[0]], dtype=np.float64)
    return Trajectory(plan.pos, np.tile(q_xyzw, (len(plan.pos), 1)), list(plan.labels), plan.cov)


def _retiming(
    cfg: FrameSkillConfig, traj: Trajectory, poses: dict[str, np.ndarray],
    limits: dict[str, ToolLimits] | None = None,
) -> Retiming:  # fmt: skip
    """Return the plan's retiming along the arm's joint path in the placement (TOPP-RA).

    The joints' limits: :meth:`~lfdpipe.tasks.frameskill.config.ArmControl.joint_limits`;
    the tool's are ``limits`` (default: the config's ``tool_limits``).
    """
    with bullet_client() as cid:
        arm, obstacles = arm_scene(cfg, cid, poses)
        world = KinematicWorld(arm, obstacles)
        path = (joint_path(world, traj), world.velocity_limits)
        job = retimings(cfg.reproduce, [traj], [path], world.urdf, cfg.extract.rate_hz)[0]
    return job if limits is None else replace(job, limits=limits)


def _run(
    cfg: FrameSkillConfig, arrays: dict[str, np.ndarray], meta: FrameSkillMeta,
    poses: dict[str, np.ndarray], world_only: bool, name: str,
    limits: dict[str, ToolLimits] | None = None,
) -> tuple[FrameSkillScenario, pd.DataFrame, list[Event]]:  # fmt: skip
    """Plan, (retime) and execute the skill in one placement; score the run."""
    traj = _plan(cfg, arrays, meta, poses, world_only)
    timing = None
    if cfg.reproduce.timing == "time_optimal":
        cycle = retime_cycle(_retiming(cfg, traj, poses, limits))
        traj, timing = cycle.traj, cycle.timing
    return _execute(cfg, poses, traj, timing, world_only, name)


def _execute(
    cfg: FrameSkillConfig, poses: dict[str, np.ndarray], traj: Trajectory,
    timing: dict[str, SubtaskTiming] | None, world_only: bool, name: str,
) -> tuple[FrameSkillScenario, pd.DataFrame, list[Event]]:  # fmt: skip
    """Execute ``traj`` on the arm in the placement behind the monitor; score the run."""
    rate = cfg.extract.rate_hz
    with bullet_client() as cid:
        arm, obstacles = arm_scene(cfg, cid, poses)
        ro = execute(KinematicWorld(arm, obstacles), traj, cfg.reproduce.control(rate))
    labels = np.asarray(ro.label, dtype=object)
    errors: dict[str, float] = {}
    for sub_name, sub in cfg.skill.subtasks.items():
        ticks = np.flatnonzero(labels == sub_name)
        if not len(ticks):
            break  # stopped before it
        goal = target_position(poses[sub.target], sub.offset_m)
        errors[sub_name] = round(float(np.linalg.norm(ro.executed[ticks[-1]] - goal)), 5)
    ok = not ro.stopped and len(errors) == len(cfg.skill.subtasks)
    ok = ok and all(e <= cfg.reproduce.tolerance_m for e in errors.values())
    score = run_score(ro, list(cfg.skill.subtasks), rate)
    rec: FrameSkillScenario = {
        "name": name, "kind": "generalisation", "mode": "autonomous", "success": ok,
        "collisions": score["collisions"], "deviation_warnings": score["deviation_warnings"],
        "time_s": score["time_s"], "end_error_m": errors,
        "tracking_m": score["tracking_m"], "joint_speed_use": score["joint_speed_use"],
        "frames": {k: [round(float(v), 5) for v in p] for k, p in poses.items() if k != WORLD},
    }  # fmt: skip
    if timing:
        rec["timing"] = timing
    if world_only:
        rec["ablation"] = "world_frame"
    rows = pd.DataFrame(
        {
            "t_s": [round(float(t), 6) for t in ro.t], "subtask": ro.label,
            **{a: ro.executed[:, i] for i, a in enumerate("xyz")},
            **{f"g{a}": ro.commanded[:, i] for i, a in enumerate("xyz")},
            "mahalanobis": ro.mahalanobis, **covariance_columns(ro.cov, len(ro.t)),
        }
    )  # fmt: skip
    return rec, rows, ro.events


def _demo_poses(run_dir: Path) -> dict[int, dict[str, np.ndarray]]:
    """Return each demonstration's frame poses (prefix -> x, y, z, qw, qx, qy, qz), by episode."""
    fr = read_table(run_dir / "02_extract" / "frames.parquet").to_pandas()
    cols = ["x", "y", "z", "qw", "qx", "qy", "qz"]
    out = {}
    for ei, f in fr.groupby("episode_index", sort=True):
        f = f.set_index("prefix")
        out[int(str(ei))] = {str(p): f.loc[p, cols].to_numpy(dtype=np.float64) for p in f.index}
    return out


def _manual(cfg: FrameSkillConfig, run_dir: Any, feats: pd.DataFrame) -> list[FrameSkillScenario]:
    """Score the demonstrations' own sub-task ends by the same rule."""
    demos = _demo_poses(run_dir)
    out: list[FrameSkillScenario] = []
    for ei, g in feats.groupby("episode_index", sort=True):
        poses = demos[int(str(ei))]
        errors = {}
        for name, sub in cfg.skill.subtasks.items():
            last = g[g["segment"] == name]
            rows = last[last["phase"] < 1.0 + 1e-12]
            end = rows.iloc[-1] if len(rows) else last.iloc[-1]
            at = end[["x", "y", "z"]].to_numpy(dtype=np.float64)
            errors[name] = round(
                float(np.linalg.norm(at - target_position(poses[sub.target], sub.offset_m))), 5
            )
        out.append(
            {"name": f"demo_{int(str(ei)):03d}", "kind": "training", "mode": "manual",
             "success": all(e <= cfg.reproduce.tolerance_m for e in errors.values()),
             "collisions": 0, "deviation_warnings": 0,
             "time_s": {"total": round(float(g["timestamp"].max() - g["timestamp"].min()), 3)},
             "end_error_m": errors, "frames": {}}
        )  # fmt: skip
    return out


def _group(counts: GroupCounts, rs: list[FrameSkillScenario]) -> FrameSkillGroup:
    names = list(rs[0]["end_error_m"]) if rs else []
    group: FrameSkillGroup = {
        "scenes": counts["scenes"],
        "successes": counts["successes"],
        "success_rate": counts["success_rate"],
        "collisions": counts["collisions"],
        "end_error_m_mean": {
            n: round(float(np.mean([r["end_error_m"][n] for r in rs if n in r["end_error_m"]])), 5)
            for n in names
        },
        "end_error_m_max": round(
            max((max(r["end_error_m"].values(), default=0.0) for r in rs), default=0.0), 5
        ),
        "time_s_mean": round(float(np.mean([r["time_s"]["total"] for r in rs])), 3),
    }
    if all("tracking_m" in r for r in rs):
        group["tracking_max_m"] = round(max(r["tracking_m"]["max"] for r in rs), 5)
    return group


@dataclass(frozen=True)
class _PlacementRun:
    """One reproduction of a placement, TP-GMM or world-frame (pickled to a worker)."""

    cfg: FrameSkillConfig
    arrays: dict[str, np.ndarray]
    meta: FrameSkillMeta
    poses: dict[str, np.ndarray]
    world_only: bool
    name: str
    limits: dict[str, ToolLimits] | None = None


def _run_placement(job: _PlacementRun) -> tuple[FrameSkillScenario, pd.DataFrame, list[Event]]:
    return _run(job.cfg, job.arrays, job.meta, job.poses, job.world_only, job.name, job.limits)


#: the rate (Hz) at which the reachability check follows each demonstration by IK
_REACH_CHECK_HZ = 10.0


def check_reach(cfg: FrameSkillConfig, feats: pd.DataFrame, run_dir: Path, q: np.ndarray) -> None:
    """Raise InputError at the first demonstrated tool pose the arm cannot take.

    The arm follows every demonstration by IK (the orientation ``q``, wxyz, that the
    reproduction holds, at 10 Hz, from its home joints), the skill's frame placed in
    the arm's world by ``skill.origin``: a pose the tool ends more than
    ``reproduce.tolerance_m`` from, or one where an arm link touches the table or a
    box of ``[scene.boxes]`` in the skill's frame, is out of reach - before any run is
    driven.
    """
    names = episode_names(run_dir)
    q_xyzw = [float(q[1]), float(q[2]), float(q[3]), float(q[0])]
    tol = cfg.reproduce.tolerance_m
    every = max(1, int(round(cfg.extract.rate_hz / _REACH_CHECK_HZ)))
    with bullet_client() as cid:
        arm, obstacles = arm_scene(cfg, cid)
        home = arm.joint_positions()
        for ei, g in feats.groupby("episode_index", sort=True):
            arm.set_joints(home)
            xyz = g[["x", "y", "z"]].to_numpy(dtype=np.float64)
            for k in range(0, len(g), every):
                at = arm.move_to(xyz[k], q_xyzw)
                miss = float(np.linalg.norm(at - xyz[k]))
                hit = next((n for n, body in obstacles.items() if arm.touches(body)), None)
                if miss <= tol and hit is None:
                    continue
                origin = f"skill.origin (now {list(cfg.skill.origin)})"
                if miss > tol:
                    why = f"the tool stays {miss:.3f} m from it (reproduce.tolerance_m {tol:g})"
                elif hit == "table":
                    why = "an arm link touches the table there"
                else:
                    why = f"an arm link touches [scene.boxes.{hit}] there"
                advice = (
                    f"move the box, or the skill with {origin}"
                    if miss <= tol and hit != "table"
                    else f"place the skill in the workspace with {origin}"
                )
                at_w = Placement(cfg.skill.origin).to_world(xyz[k])
                raise InputError(
                    f"episode {names.get(int(str(ei)), ei)}, sample {k}: the arm cannot reach "
                    f"the demonstrated pose at [{', '.join(f'{v:.3f}' for v in at_w)}] m of "
                    f"its world - {why}; {advice}"
                )


@dataclass(frozen=True)
class _DemoPath:
    """A demonstration's placement whose plan's joint path the sweep retimes (to a worker)."""

    cfg: FrameSkillConfig
    arrays: dict[str, np.ndarray]
    meta: FrameSkillMeta
    poses: dict[str, np.ndarray]


def _demo_retiming(job: _DemoPath) -> Retiming:
    """Return the TP-GMM plan's retiming in a demonstration's placement."""
    return _retiming(job.cfg, _plan(job.cfg, job.arrays, job.meta, job.poses, False), job.poses)


@dataclass(frozen=True)
class _SweepJob:
    """A demonstration's placement the sweep executes the retimed skill in (to a worker)."""

    cfg: FrameSkillConfig
    poses: dict[str, np.ndarray]
    name: str


def _sweep_execute(
    job: _SweepJob, cycle: Cycle
) -> tuple[FrameSkillScenario, tuple[pd.DataFrame, list[Event]]]:
    """Execute the cycle retimed at one value of the sweep; return its record (and rows)."""
    rec, rows, events = _execute(job.cfg, job.poses, cycle.traj, cycle.timing, False, job.name)
    return rec, (rows, events)


def _sweep(
    cfg: FrameSkillConfig, ctx: ReproduceContext
) -> tuple[FrameSkillTiming, dict[str, ToolLimits]]:
    """Measure ``reproduce.sweep_limit`` over ``sweep_values`` in the demonstrations' placements.

    The TP-GMM skill is retimed at each value (on its joint path in each placement, found
    once) and executed in the frames of each demonstration (the first ``sweep_scenes``;
    0: every one); the family's rule (:mod:`lfdpipe.tasks.frameskill.sweep`) chooses the
    value. Returns the ``timing`` record of ``metrics.json`` (the limits used and the
    sweep's table) and the limits.
    """
    r, meta = cfg.reproduce, frameskill_meta(ctx.meta)
    demos = sorted(_demo_poses(ctx.run_dir).items())
    swept = demos[: r.sweep_scenes] if r.sweep_scenes else demos
    paths = [_DemoPath(cfg, ctx.arrays, meta, poses) for _, poses in swept]
    rts = map_ordered(_demo_retiming, paths, cfg.executor, "joint paths")
    runs = [
        SweepRun(rt, _SweepJob(cfg, poses, f"demo_{ei:03d}"), _sweep_execute)
        for rt, (ei, poses) in zip(rts, swept, strict=True)
    ]
    used = {"swept": len(swept), "training": len(demos), "layouts": 1}
    sweep, _ = sweep_cycles(r, runs, cfg.executor, lambda _, rec, __: run_record(rec), used)
    limits = with_limit(r.tool(), r.sweep_limit, sweep["chosen"])
    return {"source": "time_optimal", "tool_limits": limits_record(limits), "sweep": sweep}, limits


def reproduce_frameskill(
    cfg: FrameSkillConfig, ctx: ReproduceContext
) -> tuple[FrameSkillMetrics, dict[str, object]]:
    """Reproduce every unseen placement with TP-GMM and with the world-frame model.

    With ``reproduce.sweep_limit`` the swept tool limit is measured first in the
    demonstrations' placements (:func:`_sweep`) and the placements run at the value
    chosen.
    """
    check_reach(cfg, ctx.features, ctx.run_dir, ctx.arrays["orientation"])
    meta = frameskill_meta(ctx.meta)
    timing, limits = _sweep(cfg, ctx) if cfg.reproduce.sweep_limit else (None, None)
    rng = np.random.default_rng(cfg.reproduce.seed)
    placements = [sample_frame_poses(cfg, rng) for _ in range(cfg.reproduce.placements)]
    records: list[FrameSkillScenario] = []
    rows: list[pd.DataFrame] = []
    events: list[dict[str, Any]] = []
    modes = [False, True] if cfg.reproduce.world_baseline else [False]
    jobs = [
        _PlacementRun(cfg, ctx.arrays, meta, poses, world_only, f"unseen_{i:02d}", limits)
        for i, poses in enumerate(placements)
        for world_only in modes
    ]
    ticks = len(jobs) * float(np.sum(ctx.arrays["durations"])) * cfg.extract.rate_hz
    if ticks >= LARGE_TICKS:
        announce(
            f"reproduce: {len(jobs)} runs at {cfg.extract.rate_hz:g} Hz (extract.rate_hz) = "
            f"{amount(ticks)} IK steps"
        )
    for job, (rec, r, ev) in zip(
        jobs, map_ordered(_run_placement, jobs, cfg.executor, "runs"), strict=True
    ):
        records.append(rec)
        abl = "world_frame" if job.world_only else None
        tag: dict[str, Any] = {"scenario": job.name, "mode": "autonomous", "ablation": abl}
        rows.append(r.assign(**tag)[[*tag, *r.columns]])
        events += [tag | dict(e) for e in ev]
    records += _manual(cfg, ctx.run_dir, ctx.features)
    metrics: FrameSkillMetrics = {
        "task": cfg.task,
        "model": {"name": ctx.model_name, "version": meta["version"]},
        "tolerance_m": cfg.reproduce.tolerance_m,
        "summary": summarise(records, _group),
        "scenarios": records,
    }
    if timing is not None:
        metrics["timing"] = timing
    ev_df = pd.DataFrame(events).reindex(columns=EVENT_COLUMNS)
    for col in ("ablation", "subtask", "obstacle", "note"):
        ev_df[col] = ev_df[col].astype(object).where(ev_df[col].notna(), None)
    roll = pd.concat(rows, ignore_index=True)
    write_tables(ctx.out, roll, ev_df, metrics)
    paths = roll.assign(mode=np.where(roll["ablation"].notna(), "world_frame", roll["mode"]))
    frames = {
        job.name: {k: p for k, p in job.poses.items() if k != WORLD} for job in jobs[:: len(modes)]
    }
    write_path_mcap(ctx.out / "repro.mcap", paths, EPOCH_NS, frames)
    return metrics, {"model": metrics["model"]}
