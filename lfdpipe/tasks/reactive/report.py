"""The reactive report: the policy against its baselines, the closed loop, the figures."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from lfdpipe.tasks.base import Figure, HeadlineRow, ReportInputs
from lfdpipe.tasks.reactive.config import ReactiveConfig

__all__ = ["reactive_headline", "reactive_figures"]


def reactive_headline(metrics: dict[str, Any]) -> list[HeadlineRow]:
    """Rows of numbers this run measured (no seed document for a user's own robot)."""
    rows: list[HeadlineRow] = []
    fit = metrics.get("fit", {})
    if fit:
        per = fit.get("metrics", {}).get("samples_per_action", {})
        rows.append(
            (
                "training decisions per action",
                ", ".join(f"{a} {n}" for a, n in per.items()),
                "-",
                f"{len(fit.get('training', {}).get('episodes', []))} episodes",
            )
        )
    ev = metrics.get("reproduce", {}).get("evaluation")
    if ev:
        p, k, f = ev["policy"], ev["knn"], ev["random_forest"]
        rec = [
            f"{a} {v['recall']:.2f}" for a, v in p["per_action"].items() if v["recall"] is not None
        ]
        rows.append(
            (
                "leave-one-episode-out action accuracy: policy vs k-NN vs RandomForest",
                f"{p['accuracy']:.3f} vs {k['accuracy']:.3f} vs {f['accuracy']:.3f}",
                "-",
                f"{ev['folds']} folds, {ev['samples']} decisions; policy recall per action: "
                + ", ".join(rec),
            )
        )
        if "accuracy_vs_truth" in p:
            rows.append(
                (
                    "held-out policy decisions vs the scoring-only ground truth",
                    f"{p['accuracy_vs_truth']:.3f}",
                    "-",
                    "the annotation is never learned from",
                )
            )
    cl = metrics.get("reproduce", {}).get("closed_loop")
    if cl:
        t = cl["time_s_mean"]
        demo = cl["demonstration_time_s_mean"]
        rows.append(
            (
                "closed loop: routes completed, collisions",
                f"{cl['successes']} of {cl['scenes']}, {cl['collisions']}",
                "-",
                (f"mean time {t:.1f} s (demonstrations {demo:.1f} s); " if t and demo else "")
                + f"closest approach to a wall {cl['min_clearance_m']:.2f} m",
            )
        )
    return rows


def reactive_figures(cfg: ReactiveConfig, data: ReportInputs, figdir: Path) -> list[Figure]:
    """Draw the features by action, the evaluation and the driven paths."""
    from lfdpipe.report import figures as F
    from lfdpipe.sim.world2d import segments_of

    out: list[Figure] = []
    actions = list(cfg.actions.actions)
    if data.features is not None and data.model is not None:
        inputs = list(data.model[1].get("inputs", []))
        if inputs:
            name = "features_by_action.png"
            out.append(
                (name, F.fig_reactive_features(data.features, inputs, actions, figdir / name))
            )
    rep = data.reproduce or {}
    if "evaluation" in rep:
        name = "evaluation.png"
        out.append((name, F.fig_reactive_evaluation(rep["evaluation"], actions, figdir / name)))
    if "closed_loop" in rep and data.rollouts is not None and len(data.rollouts):
        name = "closed_loop.png"
        segs = segments_of(cfg.scene.walls, cfg.scene.boxes)
        cap = F.fig_reactive_paths(
            segs,
            list(cfg.scene.waypoints),
            data.rollouts,
            rep["closed_loop"]["runs"],
            figdir / name,
        )
        out.append((name, cap))
    return out
