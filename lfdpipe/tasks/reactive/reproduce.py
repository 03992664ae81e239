"""Reactive reproduce: the leave-one-episode-out evaluation, and the closed loop with a scene.

Writes ``metrics.json`` (``evaluation``: the policy against k-NN and a RandomForest on
the same features and folds; with a scene: ``scenarios``, every start pose of
``[scene]`` driven by the fitted policy (mode ``autonomous``) and every demonstration's
logged path scored by the same rules (mode ``manual``), and their ``summary``),
``rollouts.parquet`` (every tick of every run, the demonstrations at the decision rate),
``events.parquet`` (collision stops and timeouts) and ``repro.mcap`` (the paths, for
Foxglove).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NotRequired, cast

import numpy as np
import pandas as pd

from lfdpipe._progress import amount, announce
from lfdpipe.documents import ModelName
from lfdpipe.io.path_mcap import write_path_mcap
from lfdpipe.io.rollouts import EPOCH_NS, EVENT_COLUMNS, write_tables
from lfdpipe.report.metrics import ReproduceMetrics
from lfdpipe.report.scenarios import GroupCounts, summarise
from lfdpipe.schemas import episode_names, read_table
from lfdpipe.sim.world2d import PathIndex
from lfdpipe.tasks.base import ReproduceContext
from lfdpipe.tasks.reactive.config import ReactiveConfig, driver_variant
from lfdpipe.tasks.reactive.drive import (
    BandRecord,
    ReactiveScenario,
    drive_scenes,
    drive_sweep,
    score_demonstrations,
)
from lfdpipe.tasks.reactive.evaluate import Evaluation, leave_one_episode_out
from lfdpipe.tasks.reactive.fit import (
    fit_reactive,
    inputs_of,
    reactive_meta,
    selection_grid,
    training_arrays,
)
from lfdpipe.tasks.reactive.select import InputKey, nested_predictions
from lfdpipe.tasks.reactive.windows import model_config

if TYPE_CHECKING:  # annotations only (Python 3.13's typing has it)
    from typing_extensions import ReadOnly

__all__ = ["reproduce_reactive", "ReactiveGroup", "ReactiveMetrics", "reactive_metrics"]

#: closed-loop steps (at most) from which reproduce says how many it may drive
LARGE_STEPS = 1e6
_ROLLOUT_COLUMNS = ["scenario", "mode", "t_s", "x", "y", "yaw", "action", "clearance_m"]


class ReactiveGroup(GroupCounts):
    """A summary group of reactive runs: the counts, the time of the completed ones."""

    time_s_mean: float | None
    min_clearance_m: float
    failures: list[str]
    path_error_m_mean: NotRequired[float]


class ReactiveMetrics(ReproduceMetrics):
    """The reactive family's ``05_reproduce/metrics.json``: the evaluation, the closed loop.

    ``sweep``: the unseen worlds per band of ``reproduce.sweep``.
    """

    evaluation: Evaluation
    scenarios: ReadOnly[NotRequired[Sequence[ReactiveScenario]]]
    summary: ReadOnly[NotRequired[Mapping[str, ReactiveGroup]]]
    sweep: NotRequired[list[BandRecord]]


def reactive_metrics(doc: ReproduceMetrics | None) -> ReactiveMetrics | None:
    """Return a reactive run's reproduce document as the family's (None: not reproduced).

    The report reads a run with the task that wrote it (a run folder holds one task's
    outputs), so the document is the family's.
    """
    return cast("ReactiveMetrics | None", doc)


def _group(counts: GroupCounts, rs: list[ReactiveScenario]) -> ReactiveGroup:
    ok = [r["time_s"]["total"] for r in rs if r["success"]]
    pe = [r["path_error_m"] for r in rs if "path_error_m" in r]
    group: ReactiveGroup = {
        "scenes": counts["scenes"],
        "successes": counts["successes"],
        "success_rate": counts["success_rate"],
        "collisions": counts["collisions"],
        "time_s_mean": round(float(np.mean(ok)), 3) if ok else None,
        "min_clearance_m": min(r["min_clearance_m"] for r in rs),
        "failures": sorted(r["name"] for r in rs if not r["success"]),
    }
    if pe:
        group["path_error_m_mean"] = round(float(np.mean(pe)), 4)
    return group


def _path_errors(
    records: list[ReactiveScenario], rollouts: pd.DataFrame, paths: dict[str, pd.DataFrame]
) -> None:
    """Add each training run's ``path_error_m``: its mean distance to the nearest demonstration.

    Per driven pose the distance (m) to the nearest demonstrated path (the odometry of
    every episode), averaged over the run.
    """
    demos = [g[["x", "y"]].to_numpy(dtype=np.float64) for g in paths.values() if len(g) > 1]
    if not demos or rollouts.empty:
        return
    index = PathIndex(demos)
    for r in records:
        if r["kind"] != "training" or r["mode"] != "autonomous":
            continue
        mode = "autonomous" + (f"_{r['ablation']}" if r.get("ablation") else "")
        run = rollouts[(rollouts["scenario"] == r["name"]) & (rollouts["mode"] == mode)]
        xy = run[["x", "y"]].to_numpy(dtype=np.float64)
        if len(xy):
            r["path_error_m"] = round(float(index.nearest(xy).mean()), 4)


def _segments(run_dir: Path) -> pd.DataFrame | None:
    """``03_segment/segments.parquet``, or None before lfd segment ran."""
    path = run_dir / "03_segment" / "segments.parquet"
    return read_table(path).to_pandas() if path.exists() else None


def demonstrated_actions(
    run_dir: Path, segments: pd.DataFrame | None
) -> dict[str, list[tuple[str, float]]]:
    """Each episode's segments in order, (label, start s)."""
    if segments is None:
        return {}
    ids = episode_names(run_dir)
    segs = segments.sort_values(["episode_index", "segment_index"])
    return {
        ids.get(int(str(key)), str(key)): list(
            zip(g["label"].astype(str), g["start_s"].astype(float), strict=True)
        )
        for key, g in segs.groupby("episode_index", sort=True)
    }


def demonstrated_paths(run_dir: Path, features: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """Each episode's logged path (``t_s, x, y, yaw``): its odometry at the logged rate.

    From ``01_ingest/<episode>/pose.parquet`` (``[ingest.topics] pose``); an episode
    without one falls back to the decision rows' ``odom_*``, and without either it has
    no path.
    """
    ids = episode_names(run_dir)
    out: dict[str, pd.DataFrame] = {}
    for key, g in features.groupby("episode_index", sort=True):
        name = ids.get(int(str(key)), str(key))
        pose_path = run_dir / "01_ingest" / name / "pose.parquet"
        if pose_path.exists():
            p = read_table(pose_path).to_pandas()
            if {"pose.position.x", "pose.orientation.w"} <= set(p.columns) and len(p) > 1:
                q = p["pose.orientation.z"].to_numpy(), p["pose.orientation.w"].to_numpy()
                out[name] = pd.DataFrame(
                    {"t_s": (p["t_ns"] - p["t_ns"].iloc[0]) / 1e9, "x": p["pose.position.x"],
                     "y": p["pose.position.y"], "yaw": 2 * np.arctan2(*q)}
                )  # fmt: skip
                continue
        path = g[["timestamp", "odom_x", "odom_y", "odom_yaw"]].dropna()
        if len(path) > 1:
            out[name] = pd.DataFrame(
                {"t_s": path["timestamp"], "x": path["odom_x"], "y": path["odom_y"],
                 "yaw": path["odom_yaw"]}
            ).reset_index(drop=True)  # fmt: skip
    return out


def _with_variants(
    cfg: ReactiveConfig,
    model_cfg: ReactiveConfig,
    ctx: ReproduceContext,
    vocab: tuple[str, ...],
    records: list[ReactiveScenario],
    rollouts: pd.DataFrame,
    events: pd.DataFrame,
    segments: pd.DataFrame | None,
) -> tuple[list[ReactiveScenario], pd.DataFrame, pd.DataFrame]:
    """Drive every start again with each driver variant and the policy without the flag.

    ``reproduce.variants`` is the driver ablation; ``reproduce.no_flag`` drives the
    policy fitted on the same features without the context flag. Their records carry
    ``ablation`` (the variant's name, or ``no_flag``), their rollouts and events the mode
    ``autonomous_<name>``; the same seeds, so a variant that removes a part the shipped
    policy never used drives exactly the same runs. The variants drive with the model's
    inputs (``model_cfg``); the policy without the flag chooses its own from ``cfg``.
    """
    out_r, out_roll, out_ev = list(records), [rollouts], [events]
    few = cfg.reproduce.comparison_scenes
    meta = reactive_meta(ctx.meta)
    runs = [
        (name, drive_scenes(
            dataclasses.replace(model_cfg, reproduce=driver_variant(cfg.reproduce, name)),
            ctx.arrays, vocab, meta.get("side_width"), few, name,
        ))
        for name in cfg.reproduce.variants
    ]  # fmt: skip
    if cfg.reproduce.no_flag:
        runs.append(("no_flag", _drive_without_flag(cfg, ctx, vocab, segments)))
    for name, (recs, roll, ev) in runs:
        for r in recs:
            r["ablation"] = name
        mode = f"autonomous_{name}"
        out_r += recs
        out_roll.append(roll.assign(mode=mode) if len(roll) else roll)
        if len(ev):
            out_ev.append(ev.assign(mode=mode, ablation=name))
    kept = [e for e in out_ev if len(e)]
    events_all = pd.concat(kept, ignore_index=True) if kept else events
    return out_r, pd.concat(out_roll, ignore_index=True), events_all


def _drive_without_flag(
    cfg: ReactiveConfig,
    ctx: ReproduceContext,
    vocab: tuple[str, ...],
    segments: pd.DataFrame | None,
) -> tuple[list[ReactiveScenario], pd.DataFrame, pd.DataFrame]:
    """Fit the policy on the same features and segments without the flag; drive it."""
    ncfg = dataclasses.replace(
        cfg,
        extract=dataclasses.replace(cfg.extract, flag="none"),
        reproduce=dataclasses.replace(cfg.reproduce, variants=(), no_flag=False),
    )
    arrays, meta = fit_reactive(ncfg, ctx.features, segments, None, ctx.run_dir)
    few = cfg.reproduce.comparison_scenes
    ncfg = model_config(ncfg, meta.get("settings"))
    return drive_scenes(ncfg, arrays, vocab, meta.get("side_width"), few, "no_flag")


def _evaluate(
    cfg: ReactiveConfig, model_cfg: ReactiveConfig, ctx: ReproduceContext, vocab: tuple[str, ...]
) -> Evaluation:
    """Score the policy and the baselines leave-one-episode-out (with fit.select, nested).

    With a grid of several inputs (windows, contexts) every one is scored on the same
    decisions, and the baselines see the model's inputs (``model_cfg``'s).
    """
    feats, meta = ctx.features, reactive_meta(ctx.meta)
    X, y = training_arrays(cfg, feats)
    f, r = cfg.fit, cfg.reproduce
    if feats["episode_index"].nunique() < 2:
        return {"note": "one episode: no leave-one-episode-out evaluation"}
    scored = feats  # the decisions the evaluation scores
    episodes = feats["episode_index"].to_numpy()
    nested = f.select and len(np.unique(episodes)) >= 3
    settings = meta.get("settings") or {"k_max": f.k_max, "reg_covar": f.reg_covar}
    grid = selection_grid(cfg)
    xs: Mapping[InputKey, np.ndarray] | np.ndarray = X
    mine = (model_cfg.extract.window, model_cfg.fit.context)
    if f.select and (len(grid.inputs) > 1 or grid.inputs[0] != mine):
        xs, y, episodes, scored = inputs_of(cfg, ctx.run_dir, (*grid.inputs, mine), feats)
        X = xs[mine]
    ev, pred = leave_one_episode_out(
        X, y, episodes, vocab,
        k_max=int(settings["k_max"]), reg_covar=float(settings["reg_covar"]), seed=f.seed,
        knn_k=r.knn_k, forest_trees=r.forest_trees,
        policy=nested_predictions(xs, y, episodes, grid, cfg.executor) if nested else None,
    )  # fmt: skip
    if f.select and not nested:
        ev["policy"]["note"] = (
            "fit.select: two episodes leave none to choose on once one is held out; "
            "scored with the fitted settings (chosen on both)"
        )
    truth = scored["truth"].to_numpy(dtype=object)
    has_truth = ~pd.isna(truth)
    if has_truth.any():
        names = np.array(vocab, dtype=object)[pred]
        agree = names[has_truth] == truth[has_truth]
        ev["policy"]["accuracy_vs_truth"] = round(float(np.mean(agree)), 4)
    return ev


def reproduce_reactive(
    cfg: ReactiveConfig, ctx: ReproduceContext
) -> tuple[ReactiveMetrics, dict[str, object]]:
    """Evaluate the policy offline and, with a scene, in closed loop; write the tables."""
    feats, meta = ctx.features, reactive_meta(ctx.meta)
    vocab = tuple(meta["actions"])
    r = cfg.reproduce
    model_cfg = model_config(cfg, meta.get("settings"))
    ev = _evaluate(cfg, model_cfg, ctx, vocab)
    model: ModelName = {"name": ctx.model_name, "version": meta["version"]}
    metrics: ReactiveMetrics = {"task": cfg.task, "model": model, "evaluation": ev}
    rollouts = pd.DataFrame(columns=_ROLLOUT_COLUMNS)
    events = pd.DataFrame(columns=EVENT_COLUMNS)
    if cfg.scene.given and r.closed_loop:
        sc = cfg.scene
        steps = len(sc.geometry.starts) * sc.time_limit_s * sc.scan_rate_hz
        if steps >= LARGE_STEPS:
            announce(
                f"reproduce: {len(sc.geometry.starts)} starts of up to {sc.time_limit_s:g} s at "
                f"{sc.scan_rate_hz:g} Hz = up to {amount(steps)} control steps "
                "(scene.time_limit_s, scene.scan_rate_hz)"
            )
        width = meta.get("side_width")
        records, rollouts, ev_rows = drive_scenes(model_cfg, ctx.arrays, vocab, width)
        segments = _segments(ctx.run_dir) if r.no_flag or r.route else None
        records, rollouts, ev_rows = _with_variants(
            cfg, model_cfg, ctx, vocab, records, rollouts, ev_rows, segments
        )
        paths = demonstrated_paths(ctx.run_dir, feats)
        _path_errors(records, rollouts, paths)
        manual, demo_rows = score_demonstrations(
            cfg, paths, demonstrated_actions(ctx.run_dir, segments)
        )
        records += manual
        rollouts = pd.concat([rollouts, demo_rows], ignore_index=True)
        metrics = {
            "task": cfg.task, "model": model, "evaluation": ev, "scenarios": records,
            "summary": summarise(records, _group),
        }  # fmt: skip
        if r.sweep_scenes:
            metrics["sweep"] = drive_sweep(model_cfg, ctx.arrays, vocab, width)
        if len(ev_rows):
            events = ev_rows.reindex(columns=EVENT_COLUMNS)
            for col in ("ablation", "subtask", "obstacle", "note"):
                events[col] = events[col].astype(object).where(events[col].notna(), None)
        rollouts = rollouts.reindex(columns=_ROLLOUT_COLUMNS)
    rollouts = rollouts.astype({"scenario": str, "mode": str, "t_s": np.float64})
    write_tables(ctx.out, rollouts, events, metrics)
    if len(rollouts):
        write_path_mcap(ctx.out / "repro.mcap", rollouts, EPOCH_NS)
    accuracy = {m: ev[m]["accuracy"] for m in ("policy", "knn", "random_forest") if m in ev}
    return metrics, {"model": metrics["model"], "loeo_accuracy": accuracy}
