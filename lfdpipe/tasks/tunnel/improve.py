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
fitted on ``improve.initial_input`` only - the paper's "610 samples to initialise".
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lfdpipe.errors import InputError
from lfdpipe.executor import map_ordered
from lfdpipe.io.artefacts import load_model, parse_ref
from lfdpipe.io.ros2write import Ros2McapWriter
from lfdpipe.schemas import read_table
from lfdpipe.sim._bullet import bullet_client
from lfdpipe.sim.teleop_tunnel import EPOCH_NS, Supervisor, TunnelLog
from lfdpipe.sim.tunnel import TunnelWorld
from lfdpipe.tasks.base import ImproveContext
from lfdpipe.tasks.rounds import (
    IMPROVE_DIR,
    RoundEntry,
    add_update,
    round_dir,
    round_entry,
    rounds_doc,
    update_model,
    write_json,
)
from lfdpipe.tasks.tunnel.config import TunnelConfig, TunnelScene
from lfdpipe.tasks.tunnel.drive import DriveResult, RunSettings, Supervision, TunnelPolicy, drive
from lfdpipe.tasks.tunnel.fit import TUNNEL_FEATURES, mean_log_likelihood
from lfdpipe.tasks.tunnel.reproduce import TunnelRun, judge_run, start_pose, tunnel_scenes

__all__ = ["improve_tunnel", "takeover_time"]


@dataclass(frozen=True)
class _Round:
    """What every round of one loop drives with: scenes, route, time limit, folders."""

    cfg: TunnelConfig
    scenes: list[TunnelRun]
    longest: float
    route: list[str]
    root: Path
    models: Path


def takeover_time(
    disagreements: list[dict[str, Any]],
    end_s: float,
    wrong_step: int | None,
    after_s: float,
    late_s: float,
) -> float | None:
    """When the supervisor takes over: the start of the first disagreement that matters.

    A disagreement at the route step the robot got wrong (or later) matters once it
    lasts ``after_s``; one before it only once it lasts ``late_s`` (the robot's timing
    differs from the supervisor's by up to a decision or two without harm). Taking over
    at its start keeps every robot action in the log one the supervisor agreed with.
    """
    for d in disagreements:
        dur = (d["end_s"] if d["end_s"] is not None else end_s) - d["start_s"]
        at_fault = wrong_step is None or d["step"] >= wrong_step
        if dur >= (after_s if at_fault else late_s) - 1e-9:
            return float(d["start_s"])
    return None


def _first_wrong(acts: list[str], route: list[str]) -> int:
    for i, (a, b) in enumerate(zip(acts, route, strict=False)):
        if a != b:
            return i
    return min(len(acts), len(route) - 1)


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


def _judge_scenes(rd: _Round, policy: TunnelPolicy, meta: dict[str, Any]) -> list[dict[str, Any]]:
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


def _judge_one(job: _Judge) -> dict[str, Any]:
    """Drive one scene; return its outcome (success, failure, the wrong step, the end)."""
    res, start = _drive_scene(job.cfg, job.tunnel, job.seed, job.policy, job.meta, job.longest)
    acts, _, _, ok, why = judge_run(res.rows, res.ended, job.tunnel, job.route, start, job.cfg)
    step = _first_wrong(acts, job.route)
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
    outcome: dict[str, Any]
    round: int
    k: int
    policy: TunnelPolicy
    meta: dict[str, Any]


def _correct_one(job: _Correction) -> tuple[dict[str, Any], Path | None]:
    return _correct(job.rd, job.outcome, job.round, job.k, job.policy, job.meta)


def _correct(
    rd: _Round, o: dict[str, Any], r: int, k: int, policy: TunnelPolicy, meta: dict[str, Any]
) -> tuple[dict[str, Any], Path | None]:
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


def _start(
    cfg_i: TunnelConfig, ctx: ImproveContext, initial: list[Path]
) -> tuple[str, pd.DataFrame, dict[str, Any]]:
    """Round 0: the initial data prepared and the starting model (given or fitted)."""
    models = ctx.run_dir / "models"
    r0 = round_dir(ctx.out / "rounds" / "round_00", models)
    feats0 = read_table(ctx.stages.prepare(cfg_i, r0, initial)).to_pandas()
    if ctx.model:
        sname, sver = parse_ref(ctx.model)
        _, meta = load_model(models, sname, sver)
        return f"{sname}@{meta['version']}", feats0, meta
    doc = ctx.stages.fit(cfg_i, r0)
    _, meta = load_model(models, cfg_i.fit.name, doc["version"])
    return f"{cfg_i.fit.name}@{doc['version']}", feats0, meta


def improve_tunnel(cfg: TunnelConfig, ctx: ImproveContext) -> dict[str, Any]:
    """Run the rounds, built in ``ctx.out``; return the ``rounds.json`` document."""
    imp = cfg.improve
    cfg_i = replace(cfg, fit=replace(cfg.fit, name=f"{cfg.fit.name}-improve"))
    models = ctx.run_dir / "models"
    models.mkdir(parents=True, exist_ok=True)
    initial = sorted(Path(imp.initial_input).rglob("*.mcap"))
    if not initial:
        raise InputError(f"{imp.initial_input}: no .mcap logs for the initial model")
    version_ref, feats0, meta = _start(cfg_i, ctx, initial)
    X0 = feats0[TUNNEL_FEATURES].to_numpy(dtype=np.float64)
    ll0 = mean_log_likelihood(load_model(models, *parse_ref(version_ref))[0], X0)
    scenes = tunnel_scenes(
        replace(
            cfg, reproduce=replace(cfg.reproduce, generalisation_scenes=imp.generalisation_scenes)
        ),
        imp.scenes or len(initial),
    )
    longest = float(feats0.groupby("episode_index")["timestamp"].max().max())
    rd = _Round(cfg, scenes, longest, list(meta["route"]), ctx.out, models)
    corrections: list[Path] = []
    rounds: list[RoundEntry] = []
    success = False
    for r in range(1, ctx.max_rounds + 1):
        arrays, meta = load_model(models, *parse_ref(version_ref))
        policy = TunnelPolicy.from_model(arrays, meta)
        entry = round_entry(r, version_ref, _judge_scenes(rd, policy, meta), ctx.progress)
        if entry["success"]:
            rounds.append(entry)
            success = True
            break
        failed = [o for o in entry["outcomes"] if not o["success"]][: imp.corrections_per_round]
        jobs = [_Correction(rd, o, r, k, policy, meta) for k, o in enumerate(failed)]
        for record, path in map_ordered(_correct_one, jobs, cfg.executor, "corrections"):
            entry["corrections"].append(record)
            if path is not None:
                corrections.append(path)
        if not any(c.get("episode") for c in entry["corrections"]):
            rounds.append(entry | {"note": "no correction could be recorded"})
            break
        # the update: the demonstrations and every correction so far
        version_ref, fields = update_model(
            ctx.stages, cfg_i, ctx.out / "rounds" / f"round_{r:02d}", models,
            initial + corrections,
            version_ref, len(X0), ll0, lambda a, m: mean_log_likelihood(a, X0),
        )  # fmt: skip
        add_update(entry, fields)
        rounds.append(entry)
        write_json(ctx.out / "rounds.json", rounds_doc(cfg, rounds, ll0, len(X0), success))
    return rounds_doc(cfg, rounds, ll0, len(X0), success)
