"""Tunnel supervisor loop: drive every scene, correct where the robot goes wrong, update.

Each round every scene (the training scenes of ``lfd reproduce``) is driven by the
current model and judged (:func:`~lfdpipe.tasks.tunnel.reproduce.judge_run`). For up to
``corrections_per_round`` failed scenes the run is repeated - identically, same seed -
with the simulated supervisor of ``lfd synth`` watching
(:class:`~lfdpipe.sim.teleop_tunnel.Supervisor`). It follows the route in its head from
the true pose and notes where the robot's action differs from its own
(:func:`takeover_time`: at the route step the robot got wrong, or later, once it lasts
``takeover_after_s``; before it, ``takeover_late_s``). The run is repeated once more,
identically, and the supervisor takes over where that disagreement began and drives for
``correction_s`` (to its next action change). The whole run is written as a raw ROSARIA
MCAP log - the robot's part (only actions the supervisor agreed with) and the
supervisor's, marked in ``/teleop/annotation`` (``mode``, ``takeover``) - so the flag is
computed from the start of the route. Without ``--model`` the loop starts from a model
fitted on ``improve.initial_input`` only - the paper's "610 samples to initialise". The
rounds are the ``improve`` stage's (:func:`lfdpipe.stages.improve.supervise`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from lfdpipe.executor import map_ordered
from lfdpipe.io.ros2write import Ros2McapWriter
from lfdpipe.sim._bullet import bullet_client
from lfdpipe.sim.teleop_tunnel import EPOCH_NS, Supervisor, TunnelLog
from lfdpipe.sim.tunnel import TunnelWorld
from lfdpipe.tasks.base import Correction, ImproveContext, Outcome
from lfdpipe.tasks.reactive.speeds import mean_log_likelihood
from lfdpipe.tasks.reactive.watch import first_wrong, takeover_time
from lfdpipe.tasks.rounds import IMPROVE_DIR
from lfdpipe.tasks.tunnel.config import TunnelConfig, TunnelScene
from lfdpipe.tasks.tunnel.drive import DriveResult, RunSettings, Supervision, TunnelPolicy, drive
from lfdpipe.tasks.tunnel.fit import TUNNEL_FEATURES
from lfdpipe.tasks.tunnel.reproduce import TunnelRun, judge_run, start_pose, tunnel_scenes

__all__ = ["TunnelLoop", "takeover_time"]


@dataclass(frozen=True)
class _Round:
    """What every round of one loop drives with: scenes, route, time limit, folders."""

    cfg: TunnelConfig
    scenes: list[TunnelRun]
    longest: float
    route: list[str]
    root: Path
    models: Path


@dataclass(frozen=True)
class _LogTo:
    """Where a correction run is logged: the file, the stamps' noise, the log's t = 0."""

    path: Path
    rng: np.random.Generator
    t0_ns: int = EPOCH_NS


def _drive_scene(
    cfg: TunnelConfig,
    scene: TunnelScene,
    seed: int,
    policy: TunnelPolicy,
    meta: dict[str, Any],
    longest: float,
    watch: Supervision | None = None,
    log_to: _LogTo | None = None,
) -> tuple[DriveResult, tuple[float, float, float]]:
    """One run of a scene exactly as ``lfd reproduce`` drives it (same seed, same start).

    Returns the :class:`~lfdpipe.tasks.tunnel.drive.DriveResult` and the start pose.
    """
    rep = cfg.reproduce
    rng = np.random.default_rng(seed)
    start = start_pose(scene, rng, cfg)
    run_as = RunSettings(
        meta["route"][-1], int(meta["route_end_flag"]), rep.max_duration_factor * longest,
        start, cfg.operator.wheel_slip,
    )  # fmt: skip
    with bullet_client() as cid:
        world = TunnelWorld(cid, scene)
        if log_to is None:
            return drive(world, policy, cfg.extract, rep, run_as, rng, watch), start
        tmp = log_to.path.with_name(f".{log_to.path.name}.tmp")
        with Ros2McapWriter(tmp) as out:
            log = TunnelLog(out, log_to.rng, log_to.t0_ns, cfg.operator.stamp_jitter_s)
            res = drive(world, policy, cfg.extract, rep, run_as, rng, watch, log)
        tmp.replace(log_to.path)
    return res, start


def _judge_scenes(rd: _Round, policy: TunnelPolicy, meta: dict[str, Any]) -> list[Outcome]:
    """Drive every scene with the policy (on the executor); return each one's outcome."""
    jobs = [_Judge(rd.cfg, sc.name, sc.tunnel, sc.seed, policy, meta, rd.longest, rd.route)
            for sc in rd.scenes]  # fmt: skip
    return map_ordered(_judge_one, jobs, rd.cfg.executor, "scenes")


@dataclass(frozen=True)
class _Judge:
    """One scene driven by the round's policy (pickled to a worker)."""

    cfg: TunnelConfig
    name: str
    tunnel: TunnelScene
    seed: int
    policy: TunnelPolicy
    meta: dict[str, Any]
    longest: float
    route: list[str]


def _judge_one(job: _Judge) -> Outcome:
    """Drive one scene; return its outcome (success, failure, the wrong step, the end)."""
    res, start = _drive_scene(job.cfg, job.tunnel, job.seed, job.policy, job.meta, job.longest)
    acts, _, _, ok, why = judge_run(res.rows, res.ended, job.tunnel, job.route, start, job.cfg)
    step = first_wrong(acts, job.route)
    return {
        "scene": job.name,
        "seed": job.seed,
        "success": ok,
        "failure": why,
        "wrong_step": None if ok else step,
        "ended_at": None
        if ok
        else {
            "x": round(res.rows["x"][-1], 3),
            "y": round(res.rows["y"][-1], 3),
            "t_s": res.duration_s,
        },
    }


@dataclass(frozen=True)
class _Correction:
    """One failed scene to correct (pickled to a worker, which writes its log)."""

    rd: _Round
    outcome: Outcome
    round: int
    k: int
    policy: TunnelPolicy
    meta: dict[str, Any]


def _correct_one(job: _Correction) -> tuple[Correction, Path | None]:
    return _correct(job.rd, job.outcome, job.round, job.k, job.policy, job.meta)


def _correct(
    rd: _Round, o: Outcome, r: int, k: int, policy: TunnelPolicy, meta: dict[str, Any]
) -> tuple[Correction, Path | None]:
    """Record the supervisor's correction of one failed scene: its record and the log written."""
    cfg, imp = rd.cfg, rd.cfg.improve
    scene = next(s.tunnel for s in rd.scenes if s.name == o["scene"])
    path = rd.root / "corrections" / f"round_{r:02d}_{o['scene']}.mcap"
    sup_seed = imp.seed * 1000 + r * 10 + k
    t0_ns = EPOCH_NS + (imp.seed * 100 + r * 10 + k) * 3_600_000_000_000
    # 1. the same run, the supervisor watching: where does the robot go wrong?
    shadow, _ = _drive_scene(
        cfg, scene, o["seed"], policy, meta, rd.longest,
        Supervision(Supervisor(scene, cfg.operator, np.random.default_rng(sup_seed))),
    )  # fmt: skip
    t_d = takeover_time(
        shadow.disagreements, shadow.duration_s, o["wrong_step"], imp.takeover_after_s,
        imp.takeover_late_s,
    )  # fmt: skip
    res = None
    if t_d is not None:
        # 2. again, identically, and the supervisor takes over where it began
        sup = Supervisor(scene, cfg.operator, np.random.default_rng(sup_seed))
        res, _ = _drive_scene(
            cfg, scene, o["seed"], policy, meta, rd.longest,
            Supervision(sup, t_d, imp.correction_s),
            _LogTo(path, np.random.default_rng(sup_seed + 1), t0_ns),
        )  # fmt: skip
    if res is None or res.takeover is None:
        path.unlink(missing_ok=True)
        return {"scene": o["scene"], "episode": None, "note": "no takeover"}, None
    t_to, x_to, y_to, _ = res.takeover
    return {
        "scene": o["scene"],
        "episode": f"{IMPROVE_DIR}/{path.relative_to(rd.root)}",
        "takeover": {"t_s": t_to, "x": round(x_to, 3), "y": round(y_to, 3)},
        "supervised_s": round(res.duration_s - t_to, 2),
    }, path


class TunnelLoop:
    """The tunnel's part of the supervisor loop (:class:`~lfdpipe.tasks.base.SupervisorLoop`).

    The scenes are the training scenes of ``lfd reproduce`` (``improve.scenes``, or one
    per initial log, and ``improve.generalisation_scenes``), the time limit from the
    longest initial demonstration, the route the starting model's.
    """

    def __init__(self, cfg: TunnelConfig, ctx: ImproveContext) -> None:
        imp = cfg.improve
        self.cfg = cfg
        self.X0 = ctx.features[TUNNEL_FEATURES].to_numpy(dtype=np.float64)
        scenes = tunnel_scenes(
            replace(
                cfg,
                reproduce=replace(cfg.reproduce, generalisation_scenes=imp.generalisation_scenes),
            ),
            imp.scenes or len(ctx.initial),
        )
        longest = float(ctx.features.groupby("episode_index")["timestamp"].max().max())
        route = list(ctx.meta["route"])
        self.rd = _Round(cfg, scenes, longest, route, ctx.out, ctx.run_dir / "models")
        self._driven: tuple[TunnelPolicy, dict[str, Any]] | None = None

    def log_likelihood(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> float:
        """Return the initial data's mean log-likelihood per sample under the joint GMM."""
        return float(mean_log_likelihood(arrays, self.X0))

    def judge(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> list[Outcome]:
        """Drive every scene with the model's policy; return the outcomes."""
        policy = TunnelPolicy.from_model(arrays, meta)
        self._driven = (policy, meta)
        return _judge_scenes(self.rd, policy, meta)

    def correct(
        self, failed: list[Outcome], round_index: int
    ) -> list[tuple[Correction, Path | None]]:
        """Record the supervisor's takeover in each failed scene of the last judgement."""
        if self._driven is None:
            raise RuntimeError("correct() before judge()")
        policy, meta = self._driven
        jobs = [_Correction(self.rd, o, round_index, k, policy, meta) for k, o in enumerate(failed)]
        return list(map_ordered(_correct_one, jobs, self.cfg.executor, "corrections"))
