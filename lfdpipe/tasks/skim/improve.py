"""Skim supervisor loop: the weak start never saw the bucket move; the supervisor corrects.

The weak start is ``fixed_bucket_demos`` demonstrations recorded with the bucket
(``fixed_layout``: every frame) at its nominal pose; the scenes are the initial
demonstrations' frames with the bucket (TP3) moved by each of ``improve.bucket_moves_m``.
A scene succeeds when T1-T3 complete without a collision stop and T3 ends with the
scoop's front edge, where the dross rolls off, over the bucket: horizontally within its
inner half-width, less ``reach_margin_m``, of TP3. For a failed scene the robot's T1 is
recorded as a raw log and the supervisor (the ``lfd synth`` operator) takes over at TP1
and rakes and scoops (T2, T3; ``"mode"`` in ``/teleop/annotation``): the robot's own
cycle does not come to rest at TP1/TP2 as the demonstrations do, so a log of its raking
would not segment. Updates
refit TP-GMM on all the data (``improve.warm_start = false``): warm-started EM kept a
fixed cell's millimetre-tight components.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from lfdpipe.executor import map_ordered
from lfdpipe.io.artefacts import ModelMeta
from lfdpipe.schemas import read_table
from lfdpipe.sim.skim import scoop_front
from lfdpipe.sim.skim_exec import Trajectory, execute
from lfdpipe.sim.teleop_skim import record_skim_demo
from lfdpipe.tasks.base import Correction, ImproveContext, Outcome
from lfdpipe.tasks.frameskill.fit import FrameSkillMeta, frameskill_log_likelihood, frameskill_meta
from lfdpipe.tasks.rounds import IMPROVE_DIR
from lfdpipe.tasks.skim.config import SkimConfig, SkimScene
from lfdpipe.tasks.skim.reproduce import (
    BathScene,
    Scene,
    bath_frames,
    cycle_trajectory,
    reproduction_physics,
    scene_frames,
    subtask_durations,
)
from lfdpipe.tasks.skim.synth import skim_fixed_bucket_demos

__all__ = ["SkimLoop", "skim_initial_logs"]


@dataclass(frozen=True)
class _Setup:
    """What every round drives with: the scenes, sub-task durations, the reach."""

    cfg: SkimConfig
    scenes: list[tuple[BathScene, int]]
    durations: dict[str, float]
    reach: float


def skim_initial_logs(cfg: SkimConfig, out: Path) -> list[Path]:
    """Return the loop's initial logs: the weak start recorded into ``out``, or given."""
    imp = cfg.improve
    if imp.fixed_bucket_demos > 0:
        # the weak start: demonstrations whose bucket never moves, recorded here and
        # kept with the run
        return skim_fixed_bucket_demos(
            cfg, out / "initial", imp.fixed_bucket_demos, cfg.synth.seed,
            cfg.ingest.workers, imp.fixed_layout,
        )  # fmt: skip
    return sorted(Path(imp.initial_input).rglob("*.mcap"))


def _setup(cfg: SkimConfig, r0: Path) -> _Setup:
    """Build the moved-bucket scenes from the initial demonstrations' frames."""
    imp = cfg.improve
    frames = read_table(r0 / "02_extract" / "frames.parquet").to_pandas()
    segs = read_table(r0 / "03_segment" / "segments.parquet").to_pandas()
    durations = subtask_durations(segs)
    episodes = sorted(frames["episode_index"].unique())
    scenes = []
    for i, move in enumerate(imp.bucket_moves_m):
        pose, tf = scene_frames(frames[frames["episode_index"] == episodes[i % len(episodes)]])
        tp3 = (float(tf.tp3[0] + move[0]), float(tf.tp3[1] + move[1]), float(tf.tp3[2] + move[2]))
        tf = replace(tf, tp3=tp3)
        pose = dict(pose) | {"tp3": np.r_[tp3, pose["tp3"][3:]]}
        scenes.append((Scene(f"moved_bucket_{i:02d}", "moved_bucket", pose, frames=tf), 3000 + i))
    # over the bucket: within its inner half-width, less a margin for the scoop's lip
    reach = min(cfg.scene.bucket_size[:2]) / 2 - imp.reach_margin_m
    return _Setup(cfg, scenes, durations, reach)


def _judge(
    su: _Setup, arrays: dict[str, np.ndarray], meta: FrameSkillMeta
) -> tuple[list[Outcome], dict[str, Trajectory]]:
    """Run every scene's learned cycle; return the outcomes and the trajectories."""
    cfg = su.cfg
    physics = reproduction_physics(cfg)
    trajs, jobs = {}, []
    for sc, seed in su.scenes:
        traj = cycle_trajectory(arrays, meta, sc.pose, bath_frames(sc), su.durations, cfg)
        trajs[sc.name] = traj
        jobs.append(_Judge(cfg, physics, sc, seed, traj, su.reach))
    return map_ordered(_judge_one, jobs, cfg.executor, "scenes"), trajs


@dataclass(frozen=True)
class _Judge:
    """One scene's learned cycle, executed (pickled to a worker)."""

    cfg: SkimConfig
    physics: SkimScene
    scene: BathScene
    seed: int
    traj: Trajectory
    reach: float


def _judge_one(job: _Judge) -> Outcome:
    """Execute the cycle; return the outcome (success, the miss at the bucket, the end)."""
    sc, ro = job.scene, execute(
        job.physics, bath_frames(job.scene), job.traj, np.random.default_rng(job.seed),
        job.cfg.reproduce.control(job.cfg.reproduce.rate_hz), balls=False,
    )  # fmt: skip
    # where the dross leaves the scoop: the middle of its front edge, at the last yaw
    yaw = float(job.traj.yaw[len(ro.executed) - 1])
    front = ro.executed[-1, :2] + job.physics.tool_size[1] / 2 * scoop_front(yaw)
    miss = float(np.linalg.norm(front - np.asarray(bath_frames(sc).tp3[:2])))
    done = not ro.stopped and all(s in ro.label for s in ("T1", "T2", "T3"))
    ok = done and miss <= job.reach
    stop = next((e for e in ro.events if e["kind"] == "collision_stop"), None)
    hit = f"collision with the {stop['obstacle']} in {stop['subtask']}" if stop else "collision"
    why = None if ok else (hit if ro.stopped else f"missed the bucket by {miss:.3f} m")
    return {
        "scene": sc.name, "seed": job.seed, "success": ok, "failure": why,
        "miss_m": round(miss, 4),
        "ended_at": None if ok else {
            "x": round(float(ro.executed[-1, 0]), 3),
            "y": round(float(ro.executed[-1, 1]), 3),
        },
    }  # fmt: skip


@dataclass(frozen=True)
class _Correction:
    """One failed scene to correct (pickled to a worker, which writes its log)."""

    su: _Setup
    root: Path
    name: str
    traj: Trajectory
    round: int
    k: int


def _correct_one(job: _Correction) -> tuple[Correction, Path | None]:
    return _correct(job.su, job.root, job.name, job.traj, job.round, job.k)


def _correct(
    su: _Setup, root: Path, name: str, traj: Trajectory, rnd: int, k: int
) -> tuple[Correction, Path]:
    """Record the robot's T1, then the supervisor's T2 and T3, as one raw log."""
    cfg = su.cfg
    sc = next(s for s, _ in su.scenes if s.name == name)
    keep = [i for i, lab in enumerate(traj.label) if lab == "T1"]
    prefix = Trajectory(
        traj.pos[keep], traj.yaw[keep], traj.tilt[keep], [traj.label[i] for i in keep]
    )
    path = root / "corrections" / f"round_{rnd:02d}_{name}.mcap"
    tmp = path.with_name(f".{path.name}.tmp")
    record_skim_demo(
        cfg.scene, cfg.operator, cfg.improve.seed * 1000 + rnd * 10 + k, tmp,
        frames=bath_frames(sc), balls=False, prefix=prefix,
    )  # fmt: skip
    tmp.replace(path)
    end = prefix.pos[-1]
    return {
        "scene": name,
        "episode": f"{IMPROVE_DIR}/{path.relative_to(root)}",
        "takeover": {
            "t_s": round(len(keep) / cfg.reproduce.rate_hz, 2),
            "x": round(float(end[0]), 3),
            "y": round(float(end[1]), 3),
        },
    }, path


class SkimLoop:
    """The skim's part of the supervisor loop (:class:`~lfdpipe.tasks.base.SupervisorLoop`).

    The scenes are the initial demonstrations' frames with the bucket moved by each of
    ``improve.bucket_moves_m``.
    """

    def __init__(self, cfg: SkimConfig, ctx: ImproveContext) -> None:
        self.cfg = cfg
        self.root = ctx.out
        self.f0 = ctx.features
        self.su = _setup(cfg, ctx.start)
        self._trajs: dict[str, Trajectory] | None = None

    def log_likelihood(self, arrays: dict[str, np.ndarray], meta: ModelMeta) -> float:
        """Return the initial data's mean log-likelihood per sample under the sub-task models."""
        return float(frameskill_log_likelihood(arrays, meta, self.f0))

    def judge(self, arrays: dict[str, np.ndarray], meta: ModelMeta) -> list[Outcome]:
        """Execute every scene's learned cycle; return the outcomes."""
        outcomes, self._trajs = _judge(self.su, arrays, frameskill_meta(meta))
        return outcomes

    def correct(
        self, failed: list[Outcome], round_index: int
    ) -> list[tuple[Correction, Path | None]]:
        """Record the robot's T1 and the supervisor's T2 and T3 for each failed scene."""
        if self._trajs is None:
            raise RuntimeError("correct() before judge()")
        jobs = [
            _Correction(self.su, self.root, o["scene"], self._trajs[o["scene"]], round_index, k)
            for k, o in enumerate(failed)
        ]
        return list(map_ordered(_correct_one, jobs, self.cfg.executor, "corrections"))
