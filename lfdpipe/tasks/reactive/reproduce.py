"""Reactive reproduce: the leave-one-episode-out evaluation, and the closed loop with a scene.

Writes ``metrics.json`` (``evaluation``: the policy against k-NN and a RandomForest on
the same features and folds; ``closed_loop``: every start pose of ``[scene]`` driven by
the fitted policy, when a scene is given), ``rollouts.parquet`` (every tick of every
run) and ``events.parquet`` (collision stops and timeouts).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from lfdpipe.io.rollouts import EVENT_COLUMNS, write_tables
from lfdpipe.tasks.base import ReproduceContext
from lfdpipe.tasks.reactive.config import ReactiveConfig
from lfdpipe.tasks.reactive.drive import drive_scenes
from lfdpipe.tasks.reactive.evaluate import leave_one_episode_out
from lfdpipe.tasks.reactive.fit import training_arrays

__all__ = ["reproduce_reactive"]

_ROLLOUT_COLUMNS = ["scenario", "mode", "t_s", "x", "y", "yaw", "action", "clearance_m"]


def _closed_loop(records: list[dict[str, Any]], demo_s: list[float]) -> dict[str, Any]:
    ok = [r for r in records if r["success"]]
    return {
        "scenes": len(records),
        "successes": len(ok),
        "success_rate": round(len(ok) / len(records), 4) if records else None,
        "collisions": sum(r["status"] == "collision" for r in records),
        "time_s_mean": round(float(np.mean([r["time_s"] for r in ok])), 3) if ok else None,
        "demonstration_time_s_mean": round(float(np.mean(demo_s)), 3) if demo_s else None,
        "min_clearance_m": min((r["min_clearance_m"] for r in records), default=None),
        "runs": records,
    }


def reproduce_reactive(
    cfg: ReactiveConfig, ctx: ReproduceContext
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Evaluate the policy offline and, with a scene, in closed loop; write the tables."""
    feats = ctx.features
    X, y = training_arrays(cfg, feats)
    vocab = tuple(ctx.meta["actions"])
    f, r = cfg.fit, cfg.reproduce
    ev = leave_one_episode_out(
        X, y, feats["episode_index"].to_numpy(), vocab,
        k_max=f.k_max, reg_covar=f.reg_covar, seed=f.seed,
        knn_k=r.knn_k, forest_trees=r.forest_trees,
    )  # fmt: skip
    pred = ev.pop("predictions")
    truth = feats["truth"].to_numpy(dtype=object)
    has_truth = ~pd.isna(truth)
    if has_truth.any():
        names = np.array(vocab, dtype=object)[pred]
        ev["policy"]["accuracy_vs_truth"] = round(
            float(np.mean(names[has_truth] == truth[has_truth])), 4
        )
    metrics: dict[str, Any] = {
        "task": cfg.task,
        "model": {"name": ctx.model_name, "version": ctx.meta["version"]},
        "evaluation": ev,
    }
    rollouts = pd.DataFrame(columns=_ROLLOUT_COLUMNS)
    events = pd.DataFrame(columns=EVENT_COLUMNS)
    if cfg.scene.given and r.closed_loop:
        records, rollouts, ev_rows = drive_scenes(cfg, ctx.arrays, vocab)
        demo_s = feats.groupby("episode_index")["timestamp"].max().tolist()
        metrics["closed_loop"] = _closed_loop(records, demo_s)
        if len(ev_rows):
            events = ev_rows.reindex(columns=EVENT_COLUMNS)
            for col in ("ablation", "subtask", "obstacle", "note"):
                events[col] = events[col].astype(object).where(events[col].notna(), None)
        rollouts = rollouts.reindex(columns=_ROLLOUT_COLUMNS)
    rollouts = rollouts.astype({"scenario": str, "mode": str, "t_s": np.float64})
    write_tables(ctx.out, rollouts, events, metrics)
    accuracy = {m: ev[m]["accuracy"] for m in ("policy", "knn", "random_forest")}
    return metrics, {"model": metrics["model"], "loeo_accuracy": accuracy}
