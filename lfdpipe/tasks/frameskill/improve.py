"""The frame-skill family's part of the supervisor loop: the tabletop cell's.

Each round every scene - the first ``improve.scenes`` unseen placements of ``lfd
reproduce`` (0: every one), drawn as it draws them - is reproduced as ``lfd reproduce``
reproduces it (TP-GMR per sub-task, its timing, the executor behind the safety monitor)
and judged by its rule: every sub-task ends within ``reproduce.tolerance_m`` of its
target, without a collision. In a failed scene the supervisor - the config's
demonstrator, the one ``lfd synth`` records with - takes over at the first sub-task the
robot did not finish: the first that ended off its target or was never reached, or an
earlier one whose segmentation rule does not fire on the robot's own path (a correction
is cut into its sub-tasks as any demonstration is). The robot's path up to there and the
demonstrator's from where the arm stands, through the last sub-task, are one raw log
(:func:`~lfdpipe.tasks.frameskill.synth.record_frameskill_demo`: ``mode`` and
``takeover`` in ``/teleop/annotation``), ingested like any demonstration. The rounds are
the ``improve`` stage's (:func:`lfdpipe.stages.improve.supervise`).

The weak start (``improve.weak_start_demos``) is recorded by the same demonstrator with
the frames of ``improve.weak_start_fixed`` held at the middle of their range.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lfdpipe.executor import map_ordered
from lfdpipe.io.artefacts import ModelMeta
from lfdpipe.io.urdf import resolve_urdf
from lfdpipe.sim.arm_exec import Rollout
from lfdpipe.tasks.base import Correction, ImproveContext, Outcome
from lfdpipe.tasks.frameskill.config import FrameSkillConfig
from lfdpipe.tasks.frameskill.cycles import Cycle
from lfdpipe.tasks.frameskill.features import tool_speed
from lfdpipe.tasks.frameskill.fit import frameskill_log_likelihood, frameskill_meta
from lfdpipe.tasks.frameskill.reproduce import TABLETOP_RUNS, FrameSkillScenario, unseen_scenes
from lfdpipe.tasks.frameskill.runtime import FrameSkillPolicy
from lfdpipe.tasks.frameskill.scenes import Cycles, Run, Scene, ScenePlans, drive, scene_cycles
from lfdpipe.tasks.frameskill.segment import path_ends
from lfdpipe.tasks.frameskill.synth import RobotPart, record_frameskill_demo
from lfdpipe.tasks.rounds import IMPROVE_DIR

__all__ = ["TabletopLoop", "weak_start_config", "record_weak_start", "takeover"]


def weak_start_config(cfg: FrameSkillConfig) -> FrameSkillConfig:
    """Return ``cfg`` with the frames of ``improve.weak_start_fixed`` held at one pose."""
    frames = dict(cfg.scene.frames)
    for name in cfg.improve.weak_start_fixed:
        frames[name] = frames[name].middle()
    return dataclasses.replace(cfg, scene=dataclasses.replace(cfg.scene, frames=frames))


def _record(job: tuple[FrameSkillConfig, int, Path]) -> Path:
    cfg, seed, path = job
    tmp = path.with_name(f".{path.name}.tmp")
    record_frameskill_demo(cfg, seed, 0, tmp)
    tmp.replace(path)
    return path


def record_weak_start(cfg: FrameSkillConfig, out: Path) -> list[Path]:
    """Record the weak start into ``out``: ``improve.weak_start_demos`` demonstrations.

    Seeds ``synth.seed + i``, as ``lfd synth``'s; the frames of ``weak_start_fixed`` stay
    at the middle of their range.
    """
    rec = weak_start_config(cfg)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [
        (rec, cfg.synth.seed + i, out / f"demo_{i:03d}.mcap")
        for i in range(cfg.improve.weak_start_demos)
    ]
    return list(map_ordered(_record, jobs, cfg.executor, "weak start"))


def takeover(cfg: FrameSkillConfig, scene: Scene[None], ro: Rollout, failed: str) -> RobotPart:
    """Return the robot's part of a correction: its path up to the sub-task taken over.

    ``failed`` is the first sub-task the robot did not finish; the supervisor takes over
    at its start - or at an earlier sub-task whose segmentation rule would not fire in
    the correction's log: on the robot's path followed by the supervisor's rest of
    ``operator.rest_s`` where it takes over, at the extract rate, with the speed the
    features give.
    """
    names = list(cfg.skill.subtasks)
    labels = np.asarray(ro.label, dtype=object)
    rate = cfg.extract.rate_hz
    hold = max(1, round(cfg.operator.rest_s * rate))
    for k in range(names.index(failed), 0, -1):
        kept = np.flatnonzero(np.isin(labels, names[:k]))
        if not kept.size:
            continue
        n = int(kept[-1]) + 1
        xyz = np.vstack([ro.executed[:n], np.repeat(ro.executed[n - 1 : n], hold, axis=0)])
        speed = tool_speed(np.arange(len(xyz)) / rate, xyz, rate)
        if len(path_ends(cfg.skill, xyz, speed, scene.pose)) >= k:
            return RobotPart(ro.executed[:n].copy(), [str(x) for x in ro.label[:n]], rate, names[k])
    return RobotPart(np.zeros((0, 3)), [], rate, names[0])


def _outcome(cfg: FrameSkillConfig, run: Run[FrameSkillConfig, None], rec: FrameSkillScenario,
             ro: Rollout) -> tuple[Outcome, str | None]:  # fmt: skip
    """Return a scene's outcome and the first sub-task the robot did not finish."""
    tol = cfg.reproduce.tolerance_m
    errors = rec["end_error_m"]
    failed = next((s for s in cfg.skill.subtasks if s not in errors or errors[s] > tol), None)
    stop = next((e for e in ro.events if e.get("kind") == "collision_stop"), None)
    why = None
    if stop is not None:
        failed = str(stop.get("subtask") or failed)
        why = f"collision with the {stop.get('obstacle')} in {failed}"
    elif failed is not None and failed in errors:
        why = f"{failed} ended {errors[failed]:.4f} m from its target (tolerance_m {tol:g})"
    elif failed is not None:
        why = f"stopped before {failed}"
    elif not rec["success"]:  # stopped by the monitor with every end in tolerance
        failed = str(ro.label[-1]) if ro.label else next(iter(cfg.skill.subtasks))
        why = f"stopped in {failed}"
    end = ro.executed[-1]
    out: Outcome = {
        "scene": run.scene.name, "seed": run.seed, "success": bool(rec["success"]),
        "failure": why, "subtask": None if rec["success"] else failed, "end_error_m": errors,
        "frames": rec["frames"],
        "ended_at": None if rec["success"] else {
            "x": round(float(end[0]), 4), "y": round(float(end[1]), 4),
            "z": round(float(end[2]), 4), "t_s": round(float(ro.t[-1]), 2),
        },
    }  # fmt: skip
    return out, None if rec["success"] else failed


@dataclass(frozen=True)
class _Correction:
    """One failed scene to correct (pickled to a worker, which writes its log)."""

    cfg: FrameSkillConfig
    scene: Scene[None]
    robot: RobotPart
    seed: int
    path: Path


def _correct_one(job: _Correction) -> Path:
    tmp = job.path.with_name(f".{job.path.name}.tmp")
    record_frameskill_demo(job.cfg, job.seed, 0, tmp, poses=job.scene.pose, robot=job.robot)
    tmp.replace(job.path)
    return job.path


class TabletopLoop:
    """The tabletop's part of the supervisor loop (:class:`~lfdpipe.tasks.base.SupervisorLoop`).

    The scenes are the first ``improve.scenes`` unseen placements of ``lfd reproduce``.
    """

    def __init__(self, cfg: FrameSkillConfig, ctx: ImproveContext) -> None:
        self.cfg = cfg
        self.root = ctx.out
        self.f0 = ctx.features
        scenes = unseen_scenes(cfg)
        self.scenes = scenes[: cfg.improve.scenes] if cfg.improve.scenes else scenes
        self.urdf = str(resolve_urdf(cfg.robot.urdf, cfg.source.parent))
        self._runs: dict[str, tuple[Scene[None], Rollout, str]] = {}

    def log_likelihood(self, arrays: dict[str, np.ndarray], meta: ModelMeta) -> float:
        """Return the initial data's mean log-likelihood per sample under the sub-task models."""
        return float(frameskill_log_likelihood(arrays, meta, self.f0))

    def judge(self, arrays: dict[str, np.ndarray], meta: ModelMeta) -> list[Outcome]:
        """Reproduce every scene as ``lfd reproduce`` does; return the outcomes."""
        cfg, m = self.cfg, frameskill_meta(meta)
        policy = FrameSkillPolicy(cfg, arrays, m)
        plans: Cycles = {(sc.name, None): Cycle(policy.plan(sc.pose)) for sc in self.scenes}
        sp = ScenePlans(cfg, self.scenes, plans, self.urdf, cfg.extract.rate_hz, [])
        r = dataclasses.replace(cfg.reproduce, sweep_limit="")
        cycles, _, _ = scene_cycles(r, sp, TABLETOP_RUNS, cfg.executor, lambda *_: {})
        outcomes = []
        self._runs = {}
        for run, rec, ro in drive(sp, TABLETOP_RUNS, cycles, cfg.executor):
            out, failed = _outcome(cfg, run, rec, ro)
            outcomes.append(out)
            if failed is not None:
                self._runs[run.scene.name] = (run.scene, ro, failed)
        return outcomes

    def correct(
        self, failed: list[Outcome], round_index: int
    ) -> list[tuple[Correction, Path | None]]:
        """Record the robot's part and the demonstrator's rest for each failed scene."""
        cfg = self.cfg
        jobs, records = [], []
        for k, o in enumerate(failed):
            scene, ro, sub = self._runs[o["scene"]]
            robot = takeover(cfg, scene, ro, sub)
            path = self.root / "corrections" / f"round_{round_index:02d}_{scene.name}.mcap"
            seed = cfg.improve.seed * 1000 + round_index * 10 + k
            jobs.append(_Correction(cfg, scene, robot, seed, path))
            at = robot.pos[-1] if len(robot.pos) else None
            where = {"t_s": round(len(robot.pos) / robot.rate_hz, 2)}
            if at is not None:
                where |= {"x": round(float(at[0]), 4), "y": round(float(at[1]), 4),
                          "z": round(float(at[2]), 4)}  # fmt: skip
            records.append({
                "scene": scene.name, "episode": f"{IMPROVE_DIR}/{path.relative_to(self.root)}",
                "takeover": where, "takeover_subtask": robot.takeover,
            })  # fmt: skip
        paths = map_ordered(_correct_one, jobs, cfg.executor, "corrections")
        return [(rec, p) for rec, p in zip(records, paths, strict=True)]  # type: ignore[misc]
