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

These are the family's scene runs (:mod:`lfdpipe.tasks.frameskill.scenes`): with
``reproduce.training`` the skill runs in each demonstration's own frames too, and with
``replay`` the demonstrations are replayed there through the same executor as the
manual baseline instead; ``dynamics = "physics"`` executes under the simulator's motors
(:class:`~lfdpipe.sim.arm.PhysicsWorld`) rather than setting the joints.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NotRequired, cast

import numpy as np
import pandas as pd

from lfdpipe._progress import amount, announce
from lfdpipe.errors import InputError
from lfdpipe.io.path_mcap import write_path_mcap
from lfdpipe.io.rollouts import EPOCH_NS, EVENT_COLUMNS, covariance_columns, write_tables
from lfdpipe.io.urdf import resolve_urdf
from lfdpipe.report.metrics import ReproduceMetrics
from lfdpipe.report.scenarios import GroupCounts, ScenarioRecord, summarise
from lfdpipe.schemas import episode_names, read_table
from lfdpipe.sim._bullet import bullet_client, set_physics
from lfdpipe.sim.arm import ArmScene, KinematicWorld, PhysicsWorld, Placement
from lfdpipe.sim.arm_exec import Rollout, Trajectory, execute
from lfdpipe.sim.retime import SubtaskTiming
from lfdpipe.tasks.base import ReproduceContext
from lfdpipe.tasks.frameskill.config import WORLD, FrameSkillConfig
from lfdpipe.tasks.frameskill.cycles import Cycle
from lfdpipe.tasks.frameskill.fit import FrameSkillMeta, frameskill_meta
from lfdpipe.tasks.frameskill.runtime import FrameSkillPolicy, placement_joint_path
from lfdpipe.tasks.frameskill.scenes import (
    Cycles,
    CycleTiming,
    Run,
    Scene,
    SceneCell,
    ScenePlans,
    drive,
    scene_cycles,
    training_scenes,
)
from lfdpipe.tasks.frameskill.scoring import distance_to_demo, run_score
from lfdpipe.tasks.frameskill.segment import target_position
from lfdpipe.tasks.frameskill.sweep import run_record
from lfdpipe.tasks.frameskill.synth import arm_scene, sample_frame_poses

if TYPE_CHECKING:  # annotations only (Python 3.13's typing has it)
    from typing_extensions import ReadOnly

__all__ = [
    "reproduce_frameskill", "TABLETOP_RUNS", "unseen_scenes",
    "FrameSkillScenario", "FrameSkillGroup", "FrameSkillTiming",
    "FrameSkillMetrics", "frameskill_metrics",
]  # fmt: skip

#: control ticks (one IK solve each) from which reproduce says how many it will run
LARGE_TICKS = 50_000


class FrameSkillScenario(ScenarioRecord):
    """A frame-skill run: the common record and each sub-task's end error (m)."""

    end_error_m: dict[str, float]
    frames: dict[str, list[float]]
    #: autonomous runs: the peak joint speed over its velocity limit (0 with no limit) and
    #: the executed tool's distance from the commanded one (max, mean); in a training
    #: scene, the mean distance to its demonstration at equal phase
    joint_speed_use: NotRequired[float]
    tracking_m: NotRequired[dict[str, float]]
    distance_to_demo_m: NotRequired[float | None]
    #: timing = "time_optimal": per sub-task, the demonstrated, retimed and bound times (s)
    timing: NotRequired[dict[str, SubtaskTiming]]


class FrameSkillGroup(GroupCounts):
    """A summary group of frame-skill runs: the counts and the mean end error per sub-task."""

    end_error_m_mean: dict[str, float]
    end_error_m_max: float
    time_s_mean: float
    tracking_max_m: NotRequired[float]


#: ``metrics.json`` ``timing`` (a limit sweep ran): the family's record.
FrameSkillTiming = CycleTiming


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


def _execute(run: Run[FrameSkillConfig, None]) -> tuple[FrameSkillScenario, Rollout]:
    """Execute the run's cycle on the arm in its placement behind the monitor; score it.

    ``reproduce.dynamics``: the joints set where commanded, or tracked by the motors under
    physics (:class:`~lfdpipe.sim.arm.PhysicsWorld`).
    """
    cfg, r = run.ctx, run.ctx.reproduce
    with bullet_client() as cid:
        arm = ArmScene(*arm_scene(cfg, cid, run.scene.pose), r.position_gain)
        world: KinematicWorld | PhysicsWorld = KinematicWorld(arm)
        if r.dynamics == "physics":
            set_physics(cid, r.time_step_s, r.solver_iterations)
            world = PhysicsWorld(arm, r.time_step_s)
        ro = execute(world, run.cycle.traj, r.control(cfg.extract.rate_hz))
    return _score(run, ro), ro


def _score(run: Run[FrameSkillConfig, None], ro: Rollout) -> FrameSkillScenario:
    """Return a run's record: every sub-task's end error, success, the family's scores."""
    cfg, poses = run.ctx, run.scene.pose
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
    score = run_score(ro, list(cfg.skill.subtasks), cfg.extract.rate_hz)
    rec: FrameSkillScenario = {
        "name": run.scene.name, "kind": run.scene.kind, "mode": run.mode, "success": ok,
        "collisions": score["collisions"], "deviation_warnings": score["deviation_warnings"],
        "time_s": score["time_s"], "end_error_m": errors,
        "tracking_m": score["tracking_m"], "joint_speed_use": score["joint_speed_use"],
        "frames": {k: [round(float(v), 5) for v in p] for k, p in poses.items() if k != WORLD},
    }  # fmt: skip
    if run.scene.demo is not None and run.mode == "autonomous":
        subs = list(cfg.skill.subtasks)
        rec["distance_to_demo_m"] = distance_to_demo(ro, run.scene.demo, subs)
    if run.cycle.timing:
        rec["timing"] = run.cycle.timing
    if run.ablation:
        rec["ablation"] = run.ablation
    return rec


def _replay(feats: pd.DataFrame) -> Callable[[Scene[None]], Cycle]:
    """Return the replay of a training scene's demonstration: its logged tool poses."""

    def replay(sc: Scene[None]) -> Cycle:
        g = feats[feats["episode_index"] == sc.episode]
        quat = g[["qx", "qy", "qz", "qw"]].to_numpy(dtype=np.float64)
        labels = [str(x) for x in g["segment"]]
        return Cycle(Trajectory(g[["x", "y", "z"]].to_numpy(dtype=np.float64), quat, labels))

    return replay


#: The tabletop's part of the family's scene runs.
TABLETOP_RUNS = SceneCell(placement_joint_path, _execute, _score)


def _rows(ro: Rollout) -> pd.DataFrame:
    """Return a run's rollout table: the executed and commanded tool, the GMR envelope."""
    return pd.DataFrame(
        {
            "t_s": [round(float(t), 6) for t in ro.t], "subtask": ro.label,
            **{a: ro.executed[:, i] for i, a in enumerate("xyz")},
            **{f"g{a}": ro.commanded[:, i] for i, a in enumerate("xyz")},
            "mahalanobis": ro.mahalanobis, **covariance_columns(ro.cov, len(ro.t)),
        }
    )  # fmt: skip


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


def unseen_scenes(cfg: FrameSkillConfig) -> list[Scene[None]]:
    """Return the unseen placements: ``reproduce.placements`` drawn with ``reproduce.seed``."""
    rng = np.random.default_rng(cfg.reproduce.seed)
    return [
        Scene(f"unseen_{i:02d}", "generalisation", sample_frame_poses(cfg, rng))
        for i in range(cfg.reproduce.placements)
    ]


def _scenes(
    cfg: FrameSkillConfig, ctx: ReproduceContext, meta: FrameSkillMeta
) -> ScenePlans[FrameSkillConfig, None]:
    """Return the scenes to drive and their plans (and the sweep's scenes).

    The unseen placements (``reproduce.seed``) with TP-GMM and, ``world_baseline``, the
    world-frame GMR; with ``training`` the demonstrations' scenes first (TP-GMM). The
    sweep runs in the demonstrations' scenes, driven or not.
    """
    r = cfg.reproduce
    unseen = unseen_scenes(cfg)
    ablations = [None, "world_frame"] if r.world_baseline else [None]
    policy = FrameSkillPolicy(cfg, ctx.arrays, meta)  # what lfdpipe.policy gives the robot
    plans: Cycles = {
        (sc.name, a): Cycle(policy.plan(sc.pose, a is not None)) for sc in unseen for a in ablations
    }
    demos: list[Scene[None]] = []
    if r.sweep_limit or r.training:  # (replay needs training)
        frames = read_table(ctx.run_dir / "02_extract" / "frames.parquet").to_pandas()
        demos = training_scenes(frames, 0, "demo_{:03d}", None, ctx.features)
    driven = demos[: r.training_scenes] if r.training_scenes else demos
    scenes = [*driven, *unseen] if r.training else unseen
    # TP-GMM in the scenes driven, else in those the sweep runs in (it sweeps in the
    # driven ones when there are training scenes)
    swept = demos[: r.sweep_scenes] if r.sweep_scenes else demos
    for sc in driven if r.training else swept if r.sweep_limit else []:
        plans[(sc.name, None)] = Cycle(policy.plan(sc.pose))
    urdf = str(resolve_urdf(cfg.robot.urdf, cfg.source.parent))
    sweep_in = None if r.training else demos
    return ScenePlans(cfg, scenes, plans, urdf, cfg.extract.rate_hz, sweep_in)


def reproduce_frameskill(
    cfg: FrameSkillConfig, ctx: ReproduceContext
) -> tuple[FrameSkillMetrics, dict[str, object]]:
    """Reproduce every unseen placement with TP-GMM and with the world-frame model.

    The family's scene runs (:mod:`lfdpipe.tasks.frameskill.scenes`) in unseen
    placements (and, ``reproduce.training``, first in the demonstrations' own frames);
    with ``reproduce.sweep_limit`` the swept tool limit is measured in the
    demonstrations' scenes and every run made at the value chosen. The demonstrations
    are replayed through the executor in their scenes (``replay``), or their logged
    ends scored by the same rule.
    """
    check_reach(cfg, ctx.features, ctx.run_dir, ctx.arrays["orientation"])
    r, meta = cfg.reproduce, frameskill_meta(ctx.meta)
    sp = _scenes(cfg, ctx, meta)
    n_runs = sum(1 for name, _ in sp.plans if name in {sc.name for sc in sp.scenes})
    ticks = n_runs * float(np.sum(ctx.arrays["durations"])) * cfg.extract.rate_hz
    if ticks >= LARGE_TICKS:
        announce(
            f"reproduce: {n_runs} runs at {cfg.extract.rate_hz:g} Hz (extract.rate_hz) = "
            f"{amount(ticks)} IK steps"
        )
    cycles, timed, swept = scene_cycles(
        r, sp, TABLETOP_RUNS, cfg.executor, lambda _, rec, __: run_record(rec)
    )
    replay = _replay(ctx.features) if r.replay else None
    runs = drive(sp, TABLETOP_RUNS, cycles, cfg.executor, replay, r.manual_scenes, swept)
    records: list[FrameSkillScenario] = [rec for _, rec, _ in runs]
    rows: list[pd.DataFrame] = []
    events: list[dict[str, Any]] = []
    for job, _, ro in runs:
        tag: dict[str, Any] = {
            "scenario": job.scene.name,
            "mode": job.mode,
            "ablation": job.ablation,
        }
        table = _rows(ro)
        rows.append(table.assign(**tag)[[*tag, *table.columns]])
        events += [tag | dict(e) for e in ro.events]
    if not r.replay:
        records += _manual(cfg, ctx.run_dir, ctx.features)
    metrics: FrameSkillMetrics = {
        "task": cfg.task,
        "model": {"name": ctx.model_name, "version": meta["version"]},
        "tolerance_m": r.tolerance_m,
        "summary": summarise(records, _group),
        "scenarios": records,
    }
    if r.sweep_limit:
        metrics["timing"] = timed
    ev_df = pd.DataFrame(events).reindex(columns=EVENT_COLUMNS)
    for col in ("ablation", "subtask", "obstacle", "note"):
        ev_df[col] = ev_df[col].astype(object).where(ev_df[col].notna(), None)
    roll = pd.concat(rows, ignore_index=True)
    write_tables(ctx.out, roll, ev_df, metrics)
    paths = roll.assign(mode=np.where(roll["ablation"].notna(), "world_frame", roll["mode"]))
    frames_at = {sc.name: {k: p for k, p in sc.pose.items() if k != WORLD} for sc in sp.scenes}
    write_path_mcap(ctx.out / "repro.mcap", paths, EPOCH_NS, frames_at)
    return metrics, {"model": metrics["model"]}
