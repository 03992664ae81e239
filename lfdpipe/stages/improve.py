"""``lfd improve``: the supervisor loop of the paper's step 4 (tunnel; skim below).

"If the robot didn't work properly, the task would be interrupted by a supervisor.
Extra training was performed at the spot where the robot made mistakes, and new
training data was added to the previous training data" (paper §III). Each round:

1. every scene (the training scenes of ``lfd reproduce``) is driven by the current model
   and judged (:func:`~lfdpipe.stages.reproduce_tunnel.judge_route`);
2. all succeed: done. Otherwise, for up to ``corrections_per_round`` failed scenes, the
   run is repeated - identically, same seed - with the simulated supervisor of
   ``lfd synth`` watching (:class:`~lfdpipe.sim.teleop_tunnel.Supervisor`). It follows
   the route in its head from the true pose and notes where the robot's action differs
   from its own (:func:`takeover_time`: at the route step the robot got wrong, or
   later, once it lasts ``takeover_after_s``; before it, ``takeover_late_s``). The run
   is repeated once more, identically, and the supervisor takes over where that
   disagreement began and drives for ``correction_s`` (to its next action change). The
   whole run is written as a raw ROSARIA MCAP log - the robot's part (only actions the
   supervisor agreed with) and the supervisor's, marked in ``/teleop/annotation``
   (``mode``, ``takeover``) - so the flag is computed from the start of the route;
3. the demonstrations and every correction so far are ingested, extracted and segmented
   into ``rounds/round_NN/`` and the model is updated to a new version whose ``parent``
   is the previous one: EM warm-started from it (``improve.warm_start``, tunnel) or
   refitted on all the data (skim: warm-started TP-GMM kept a fixed cell's
   millimetre-tight components and did not converge, measured).

Skim (:func:`_loop_skim`): the weak start is ``fixed_bucket_demos`` demonstrations
recorded with the bucket (``fixed_layout``: every frame) at its nominal pose; the scenes
move TP3 by ``bucket_moves_m``; a scene succeeds when T3 ends over the bucket; where it
misses, the robot's T1 is logged and the supervisor rakes and scoops from TP1.

Without ``--model`` the loop starts from a model fitted on ``improve.initial_input``
only - the paper's "610 samples to initialise". Every update is checked against the
starting data: the mean log-likelihood of the initial batch under the new model may
drop by at most ``ll_drop_max`` nats per sample (recorded per round).

Output: ``07_improve/rounds.json`` (one entry per round: model version, outcome per
scene with the failure and where, the correction episodes written, samples, the new
version), ``corrections/*.mcap``, ``rounds/round_NN/`` (the stage outputs of each
update); the model versions in ``<run-dir>/models/<fit.name>-improve/``.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from lfdpipe._configload import to_plain
from lfdpipe.config import Config
from lfdpipe.errors import InputError
from lfdpipe.io.artefacts import load_model, model_json, parse_ref
from lfdpipe.schemas import read_table
from lfdpipe.stages._manifest import file_record, finish_stage, is_up_to_date

__all__ = ["improve", "plan", "takeover_time", "STAGE_DIR", "mean_log_likelihood"]

STAGE_DIR = "07_improve"
_EPOCH_NS = 1_767_225_600_000_000_000


def mean_log_likelihood(arrays: dict[str, np.ndarray], X: np.ndarray) -> float:
    """Mean log-likelihood (nats per sample) of ``X`` under a stored GMM."""
    from lfdpipe.models.gmr import log_gaussian

    chol = np.linalg.cholesky(np.asarray(arrays["covariances"], dtype=np.float64))
    ll = log_gaussian(X, np.asarray(arrays["means"], dtype=np.float64), chol)
    ll = ll + np.log(np.asarray(arrays["weights"], dtype=np.float64))[None, :]
    return float(np.mean(np.logaddexp.reduce(ll, axis=1)))


def _prepare(cfg: Config, run: Path, logs: list[Path]) -> Path:
    """Ingest, extract and segment ``logs`` into ``run``; return the segmented features."""
    from lfdpipe.stages.extract import extract
    from lfdpipe.stages.ingest import ingest
    from lfdpipe.stages.segment import segment

    data = run / "input"
    shutil.rmtree(data, ignore_errors=True)
    data.mkdir(parents=True)
    for log in logs:
        link = data / f"{log.parent.name}__{log.name}"
        # relative, so the links survive the swap of the stage folder into place
        os.symlink(os.path.relpath(log.resolve(), data.resolve()), link)
    ingest(cfg, run, data)
    extract(cfg, run)
    segment(cfg, run)
    return run / "03_segment" / "features.parquet"


def _write_json(path: Path, doc: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n")
    tmp.replace(path)


def plan(
    cfg: Config, run_dir: Path, model: str | None = None, max_rounds: int | None = None
) -> tuple[Path, list[dict[str, Any]], dict[str, Any]]:
    """Return the stage folder, input records and config this stage would run with."""
    logs = (
        []
        if cfg.improve.fixed_bucket_demos
        else sorted(Path(cfg.improve.initial_input).rglob("*.mcap"))
    )
    inputs = [file_record(p) for p in logs]
    if model:
        found = model_json(run_dir / "models", *parse_ref(model))
        if found is not None:
            inputs.append(file_record(found, run_dir))
    config = {
        "task": cfg.task,
        "model": model,
        "max_rounds": max_rounds,
        **{k: to_plain(getattr(cfg, k)) for k in _SECTIONS},
    }
    return run_dir / STAGE_DIR, inputs, config


_SECTIONS = ("improve", "reproduce", "extract", "segment", "fit", "operator", "scene", "ingest")


def improve(
    cfg: Config,
    run_dir: Path,
    model: str | None = None,
    max_rounds: int | None = None,
    force: bool = False,
    progress: Any = None,
) -> dict[str, Any]:
    """Run the supervisor loop; write ``07_improve/``; return ``rounds.json``."""
    final, inputs, config = plan(cfg, run_dir, model, max_rounds)
    if not force and is_up_to_date(final, inputs, config):
        done: dict[str, Any] = json.loads((final / "rounds.json").read_text())
        return done | {"up_to_date": True}
    imp = cfg.improve
    rounds_n = max_rounds if max_rounds is not None else imp.max_rounds
    started = time.perf_counter()
    # everything is built under a temporary name and swapped in at the end
    root = run_dir / f".{STAGE_DIR}.tmp"
    shutil.rmtree(root, ignore_errors=True)
    (root / "corrections").mkdir(parents=True)
    try:
        loop = _loop if cfg.task == "tunnel" else _loop_skim
        doc_out = loop(cfg, run_dir, root, model, rounds_n, progress)
        _write_json(root / "rounds.json", doc_out)
        finish_stage(root, final, "improve", config, inputs, started,
                     success=doc_out["success"], rounds=len(doc_out["rounds"]))  # fmt: skip
    finally:
        shutil.rmtree(root, ignore_errors=True)
    return doc_out | {"up_to_date": False}


def _loop(
    cfg: Config, run_dir: Path, root: Path, model: str | None, rounds_n: int, progress: Any
) -> dict[str, Any]:
    """Run the rounds, built in ``root``; return the ``rounds.json`` document."""
    from lfdpipe.sim.teleop_tunnel import EPOCH_NS, Supervisor
    from lfdpipe.sim.tunnel_drive import TunnelPolicy
    from lfdpipe.stages.fit import TUNNEL_FEATURES, fit
    from lfdpipe.stages.reproduce_tunnel import judge_run, tunnel_scenes

    imp = cfg.improve
    name = f"{cfg.fit.name}-improve"
    cfg_i = replace(cfg, fit=replace(cfg.fit, name=name))
    models = run_dir / "models"
    models.mkdir(parents=True, exist_ok=True)
    initial = sorted(Path(imp.initial_input).rglob("*.mcap"))
    if not initial:
        raise InputError(f"{imp.initial_input}: no .mcap logs for the initial model")
    # the starting point
    r0 = _round_dir(root / "rounds" / "round_00", models)
    feats0 = read_table(_prepare(cfg_i, r0, initial)).to_pandas()
    if model:
        sname, sver = parse_ref(model)
        arrays, meta = load_model(models, sname, sver)
        version_ref = f"{sname}@{meta['version']}"
    else:
        doc = fit(cfg_i, r0)
        version_ref = f"{name}@{doc['version']}"
        arrays, meta = load_model(models, name, doc["version"])
    X0 = feats0[TUNNEL_FEATURES].to_numpy(dtype=np.float64)
    ll0 = mean_log_likelihood(arrays, X0)
    corrections: list[Path] = []
    rounds: list[dict[str, Any]] = []
    n_scenes = imp.scenes or len(initial)
    scenes = tunnel_scenes(
        replace(
            cfg,
            reproduce=replace(cfg.reproduce, generalisation_scenes=imp.generalisation_scenes),
        ),
        n_scenes,
    )
    longest = float(feats0.groupby("episode_index")["timestamp"].max().max())
    route = list(meta["route"])
    success = False
    for r in range(1, rounds_n + 1):
        mname, mver = parse_ref(version_ref)
        arrays, meta = load_model(models, mname, mver)
        policy = TunnelPolicy.from_model(arrays, meta)
        outcomes: list[dict[str, Any]] = []
        for sname_, _kind, scene, seed in scenes:
            res, start = _drive_scene(cfg, scene, seed, policy, meta, longest)
            acts, _, _, ok, why = judge_run(res.rows, res.ended, scene, route, start, cfg)
            step = _first_wrong(acts, route)
            outcomes.append(
                {
                    "scene": sname_,
                    "seed": seed,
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
            )
        entry = _entry(r, version_ref, outcomes, progress)
        if entry["success"]:
            rounds.append(entry)
            success = True
            break
        failed = [o for o in outcomes if not o["success"]][: imp.corrections_per_round]
        for k, o in enumerate(failed):
            scene = next(s for n_, _k, s, _seed in scenes if n_ == o["scene"])
            path = root / "corrections" / f"round_{r:02d}_{o['scene']}.mcap"
            sup_seed = imp.seed * 1000 + r * 10 + k
            t0_ns = EPOCH_NS + (imp.seed * 100 + r * 10 + k) * 3_600_000_000_000
            # 1. the same run, the supervisor watching: where does the robot go wrong?
            shadow, _ = _drive_scene(
                cfg, scene, o["seed"], policy, meta, longest,
                supervisor=Supervisor(scene, cfg.operator, np.random.default_rng(sup_seed)),
            )  # fmt: skip
            t_d = takeover_time(
                shadow.disagreements, shadow.duration_s, o["wrong_step"], imp.takeover_after_s,
                imp.takeover_late_s,
            )  # fmt: skip
            res = None
            if t_d is not None:
                # 2. again, identically, and the supervisor takes over where it began
                res, _ = _drive_scene(
                    cfg, scene, o["seed"], policy, meta, longest,
                    supervisor=Supervisor(scene, cfg.operator, np.random.default_rng(sup_seed)),
                    takeover_at=t_d, log_path=path,
                    log_rng=np.random.default_rng(sup_seed + 1), t0_ns=t0_ns,
                )  # fmt: skip
            if res is None or res.takeover is None:
                path.unlink(missing_ok=True)
                entry["corrections"].append(
                    {"scene": o["scene"], "episode": None, "note": "no takeover"}
                )
                continue
            t_to, x_to, y_to, _ = res.takeover
            corrections.append(path)
            entry["corrections"].append(
                {
                    "scene": o["scene"],
                    "episode": f"{STAGE_DIR}/{path.relative_to(root)}",
                    "takeover": {"t_s": t_to, "x": round(x_to, 3), "y": round(y_to, 3)},
                    "supervised_s": round(res.duration_s - t_to, 2),
                }
            )
        if not any(c.get("episode") for c in entry["corrections"]):
            rounds.append(entry | {"note": "no correction could be recorded"})
            break
        # the update: the demonstrations and every correction so far
        version_ref, fields = _update(
            cfg_i, root / "rounds" / f"round_{r:02d}", models, initial + corrections,
            version_ref, len(X0), ll0, lambda a, m: mean_log_likelihood(a, X0),
        )  # fmt: skip
        entry |= fields
        rounds.append(entry)
        _write_json(root / "rounds.json", _doc(cfg, rounds, ll0, len(X0), success))
    return _doc(cfg, rounds, ll0, len(X0), success)


def _entry(r: int, model: str, outcomes: list[dict[str, Any]], progress: Any) -> dict[str, Any]:
    """Return a round's record before its corrections, and report progress."""
    entry: dict[str, Any] = {
        "round": r,
        "model": model,
        "scenes": len(outcomes),
        "successes": sum(o["success"] for o in outcomes),
        "success": all(o["success"] for o in outcomes),
        "outcomes": outcomes,
        "corrections": [],
    }
    if progress is not None:
        progress(f"round {r}: {entry['successes']}/{entry['scenes']} scenes with {model}")
    return entry


def _update(
    cfg_i: Config,
    rd: Path,
    models: Path,
    logs: list[Path],
    version_ref: str,
    n0: int,
    ll0: float,
    ll_of: Any,
) -> tuple[str, dict[str, Any]]:
    """Prepare ``logs`` into ``rd``, ``fit --update`` from ``version_ref``; the round's fields.

    ``ll_of(arrays, meta)`` is the initial data's mean log-likelihood under a model.
    """
    from lfdpipe.stages.fit import fit

    _prepare(cfg_i, _round_dir(rd, models), logs)
    doc = fit(cfg_i, rd, update=version_ref, warm=cfg_i.improve.warm_start)
    name = cfg_i.fit.name
    new_arrays, new_meta = load_model(models, name, doc["version"])
    ll_after = float(ll_of(new_arrays, new_meta))
    return f"{name}@{doc['version']}", {
        "samples_added": int(doc["training"]["samples"] - n0),
        "samples": int(doc["training"]["samples"]),
        "episodes": len(doc["training"]["episodes"]),
        "new_model": f"{name}@{doc['version']}",
        "parent": doc["parent"],
        "initial_data_ll": {
            "before": round(ll0, 4),
            "after": round(ll_after, 4),
            "ok": bool(ll_after >= ll0 - cfg_i.improve.ll_drop_max),
        },
    }


def _doc(
    cfg: Config, rounds: list[dict[str, Any]], ll0: float, n0: int, success: bool
) -> dict[str, Any]:
    return {
        "task": cfg.task,
        "success": success,
        "rounds": rounds,
        "learning_curve": [
            {
                "round": e["round"],
                "model": e["model"],
                "successes": e["successes"],
                "scenes": e["scenes"],
                "interventions": len([c for c in e["corrections"] if c.get("episode")]),
                "samples": e.get("samples"),
            }
            for e in rounds
        ],
        "initial_data_ll": None if math.isnan(ll0) else round(ll0, 4),
        "initial_samples": n0,
    }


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


def _drive_scene(
    cfg: Config,
    scene: Any,
    seed: int,
    policy: Any,
    meta: dict[str, Any],
    longest: float,
    supervisor: Any = None,
    takeover_at: float | None = None,
    log_path: Path | None = None,
    log_rng: np.random.Generator | None = None,
    t0_ns: int = _EPOCH_NS,
) -> tuple[Any, tuple[float, float, float]]:
    """One run of a scene exactly as ``lfd reproduce`` drives it (same seed, same start).

    Returns the :class:`~lfdpipe.sim.tunnel_drive.DriveResult` and the start pose.
    """
    from lfdpipe.sim._bullet import bullet_client
    from lfdpipe.sim.teleop_tunnel import TunnelLog
    from lfdpipe.sim.tunnel import TunnelWorld
    from lfdpipe.sim.tunnel_drive import drive
    from lfdpipe.stages.reproduce_tunnel import start_pose

    imp, rep = cfg.improve, cfg.reproduce
    rng = np.random.default_rng(seed)
    start = start_pose(scene, rng, cfg)
    args = (
        policy, cfg.extract, rep, meta["route"][-1], int(meta["route_end_flag"]),
        rep.max_duration_factor * longest, rng, start, cfg.operator.wheel_slip,
    )  # fmt: skip
    with bullet_client() as cid:
        world = TunnelWorld(cid, scene)
        if log_path is None:
            res = drive(world, *args, supervisor=supervisor)
        else:
            from lfdpipe.io.ros2write import Ros2McapWriter

            if log_rng is None:
                raise ValueError("a logged run needs log_rng")
            tmp = log_path.with_name(f".{log_path.name}.tmp")
            with Ros2McapWriter(tmp) as out:
                log = TunnelLog(out, log_rng, t0_ns, cfg.operator.stamp_jitter_s)
                res = drive(
                    world, *args, supervisor=supervisor, takeover_at=takeover_at,
                    correction_s=imp.correction_s, log=log,
                )  # fmt: skip
            tmp.replace(log_path)
    return res, start


def _round_dir(folder: Path, models: Path) -> Path:
    """Create a round's stage folder with the shared model store linked in."""
    folder.mkdir(parents=True)
    os.symlink(models.resolve(), folder / "models", target_is_directory=True)
    return folder


def skim_log_likelihood(arrays: dict[str, np.ndarray], meta: dict[str, Any], feats: Any) -> float:
    """Mean log-likelihood (nats per sample) of segmented skim features under a TP-GMM."""
    from lfdpipe.models.tpgmm import tpgmm_log_likelihood
    from lfdpipe.stages.fit import subtask_data

    total, n = 0.0, 0
    col = "phase" if meta.get("input") == "phase" else "t_sub"
    for s, sub_meta in meta["subtasks"].items():
        X, _ = subtask_data(feats, s, sub_meta["frames"], col, bool(meta.get("extra")))
        if len(X):
            ll, _ = tpgmm_log_likelihood(
                X, arrays[f"{s}.weights"], arrays[f"{s}.means"], arrays[f"{s}.covariances"]
            )
            total += ll * len(X)
            n += len(X)
    return total / max(n, 1)


def _loop_skim(
    cfg: Config, run_dir: Path, root: Path, model: str | None, rounds_n: int, progress: Any
) -> dict[str, Any]:
    """Skim: the weak start never saw the bucket move; the supervisor corrects where it misses.

    Scenes: the initial demonstrations' frames with the bucket (TP3) moved by each of
    ``improve.bucket_moves_m``. A scene succeeds when T1-T3 complete without a collision
    stop and the tool ends T3 over the bucket: horizontally within its inner half-width,
    less ``reach_margin_m``, of the dump point TP3. For a failed scene the robot's T1 is
    recorded as a raw log and the supervisor (the ``lfd synth`` operator) takes over at
    TP1 and rakes and scoops (T2, T3; ``"mode"`` in ``/teleop/annotation``): the robot's
    own cycle does not come to rest at TP1/TP2 as the demonstrations do, so a log of its
    raking would not segment.
    """
    from lfdpipe.sim.skim_exec import Trajectory, execute
    from lfdpipe.sim.teleop_skim import record_skim_demo
    from lfdpipe.stages.fit import fit
    from lfdpipe.stages.reproduce import _scene_frames, _trajectory

    imp, r = cfg.improve, cfg.reproduce
    name = f"{cfg.fit.name}-improve"
    cfg_i = replace(cfg, fit=replace(cfg.fit, name=name))
    models = run_dir / "models"
    models.mkdir(parents=True, exist_ok=True)
    if imp.fixed_bucket_demos > 0:
        # the weak start: demonstrations whose bucket never moves, recorded here and
        # kept with the run
        from lfdpipe.stages.synth import skim_fixed_bucket_demos

        initial = skim_fixed_bucket_demos(
            cfg, root / "initial", imp.fixed_bucket_demos, cfg.synth.seed, cfg.ingest.workers,
            imp.fixed_layout,
        )  # fmt: skip
    else:
        initial = sorted(Path(imp.initial_input).rglob("*.mcap"))
    if not initial:
        raise InputError(f"{imp.initial_input}: no .mcap logs for the initial model")
    r0 = _round_dir(root / "rounds" / "round_00", models)
    feats0 = _prepare(cfg_i, r0, initial)
    if model:
        sname, sver = parse_ref(model)
        _, meta = load_model(models, sname, sver)
        version_ref = f"{sname}@{meta['version']}"
    else:
        version_ref = f"{name}@{fit(cfg_i, r0)['version']}"
    f0 = read_table(feats0).to_pandas()
    n0 = len(f0)
    a0, m0 = load_model(models, *parse_ref(version_ref))
    ll0 = skim_log_likelihood(a0, m0, f0)
    frames = read_table(r0 / "02_extract" / "frames.parquet").to_pandas()
    segs = read_table(r0 / "03_segment" / "segments.parquet").to_pandas()
    durations = (segs["end_s"] - segs["start_s"]).groupby(segs["label"]).mean().to_dict()
    episodes = sorted(frames["episode_index"].unique())
    scenes = []
    for i, move in enumerate(imp.bucket_moves_m):
        pose, tf = _scene_frames(frames[frames["episode_index"] == episodes[i % len(episodes)]])
        tp3 = tuple(float(a + b) for a, b in zip(tf.tp3, move, strict=True))
        tf = replace(tf, tp3=tp3)
        pose = dict(pose) | {"tp3": np.r_[tp3, pose["tp3"][3:]]}
        scenes.append((f"moved_bucket_{i:02d}", pose, tf, 3000 + i))
    physics = replace(cfg.scene, time_step_s=r.time_step_s, solver_iterations=r.solver_iterations)
    # over the bucket: within its inner half-width, less a margin for the scoop's lip
    reach = min(cfg.scene.bucket_size[:2]) / 2 - imp.reach_margin_m
    corrections: list[Path] = []
    rounds: list[dict[str, Any]] = []
    success = False
    for rnd in range(1, rounds_n + 1):
        mname, mver = parse_ref(version_ref)
        arrays, meta = load_model(models, mname, mver)
        outcomes, trajs = [], {}
        for sname, pose, tf, seed in scenes:
            traj = _trajectory(arrays, meta, pose, tf, durations, cfg)
            trajs[sname] = traj
            ro = execute(
                physics, tf, traj, np.random.default_rng(seed), r.rate_hz, r.collision_margin_m,
                r.deviation_limit, False, r.deviation_min_m, False, r.ik_every,
                r.monitor_reach_m,
            )  # fmt: skip
            dump = np.asarray(tf.tp3)
            miss = float(np.linalg.norm(ro.executed[-1, :2] - dump[:2]))
            done = not ro.stopped and all(s in ro.label for s in ("T1", "T2", "T3"))
            ok = done and miss <= reach
            why = (
                None
                if ok
                else ("collision" if ro.stopped else f"missed the bucket by {miss:.3f} m")
            )
            outcomes.append(
                {
                    "scene": sname, "seed": seed, "success": ok, "failure": why,
                    "miss_m": round(miss, 4),
                    "ended_at": None if ok else {
                        "x": round(float(ro.executed[-1, 0]), 3),
                        "y": round(float(ro.executed[-1, 1]), 3),
                    },
                }
            )  # fmt: skip
        entry = _entry(rnd, version_ref, outcomes, progress)
        if entry["success"]:
            rounds.append(entry)
            success = True
            break
        failed = [o for o in outcomes if not o["success"]][: imp.corrections_per_round]
        for k, o in enumerate(failed):
            sname, pose, tf, seed = next(s for s in scenes if s[0] == o["scene"])
            traj = trajs[sname]
            keep = [i for i, lab in enumerate(traj.label) if lab == "T1"]
            prefix = Trajectory(
                traj.pos[keep], traj.yaw[keep], traj.tilt[keep], [traj.label[i] for i in keep]
            )
            path = root / "corrections" / f"round_{rnd:02d}_{sname}.mcap"
            tmp = path.with_name(f".{path.name}.tmp")
            record_skim_demo(
                cfg.scene, cfg.operator, imp.seed * 1000 + rnd * 10 + k, tmp, frames=tf,
                balls=False, prefix=prefix,
            )  # fmt: skip
            tmp.replace(path)
            corrections.append(path)
            end = prefix.pos[-1]
            entry["corrections"].append(
                {
                    "scene": sname,
                    "episode": f"{STAGE_DIR}/{path.relative_to(root)}",
                    "takeover": {
                        "t_s": round(len(keep) / r.rate_hz, 2),
                        "x": round(float(end[0]), 3),
                        "y": round(float(end[1]), 3),
                    },
                }
            )
        version_ref, fields = _update(
            cfg_i, root / "rounds" / f"round_{rnd:02d}", models, initial + corrections,
            version_ref, n0, ll0, lambda a, m: skim_log_likelihood(a, m, f0),
        )  # fmt: skip
        entry |= fields
        rounds.append(entry)
    return _doc(cfg, rounds, ll0, n0, success)
