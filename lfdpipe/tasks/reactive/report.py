"""The reactive report: the policy against its baselines, the closed loop, the figures."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Literal, NotRequired, TypedDict, cast

from lfdpipe.io.artefacts import Training
from lfdpipe.report.document import Table, confusion_table, of
from lfdpipe.report.figures import fig_bic
from lfdpipe.report.metrics import RunMetrics
from lfdpipe.signal.ambiguity import Ambiguity
from lfdpipe.tasks.base import Figure, HeadlineRow, ReportInputs
from lfdpipe.tasks.reactive.config import ReactiveConfig
from lfdpipe.tasks.reactive.fit import ReactiveFitMetrics, Settings, reactive_meta
from lfdpipe.tasks.reactive.reproduce import (
    ReactiveGroup,
    ReactiveMetrics,
    reactive_metrics,
)
from lfdpipe.tasks.reactive.select import Selection, Setting
from lfdpipe.tasks.rounds import loop_row

__all__ = ["reactive_headline", "reactive_figures", "reactive_tables"]


class _Fit(TypedDict):
    """The report's ``fit`` part of a reactive run: the model's metrics, data and choice."""

    metrics: ReactiveFitMetrics
    training: Training
    settings: NotRequired[Settings]
    selection: NotRequired[Selection]


def _fit(metrics: RunMetrics) -> _Fit | None:
    """Return the run's ``fit`` part as a reactive model's (the run is this family's)."""
    return cast("_Fit | None", metrics.get("fit"))


def _ambiguity(metrics: RunMetrics) -> Ambiguity:
    """Return the extract manifest's ambiguity report (empty: none was measured)."""
    return cast(Ambiguity, metrics.get("extract", {}).get("ambiguity", {}))


def reactive_headline(metrics: RunMetrics) -> list[HeadlineRow]:
    """Rows of numbers this run measured (no seed document for a user's own robot)."""
    rows: list[HeadlineRow] = []
    fit = _fit(metrics)
    if fit:
        per = fit["metrics"]["samples_per_action"]
        rows.append(
            (
                "training decisions per action",
                ", ".join(f"{a} {n}" for a, n in per.items()),
                "-",
                f"{len(fit['training']['episodes'])} episodes",
            )
        )
    amb = _ambiguity(metrics)
    if "with_flag" in amb and "knn_accuracy" in amb["with_flag"]:
        w, wo = amb["with_flag"], amb["without_flag"]
        rows.append(
            (
                "action accuracy from the state (k-NN), without vs with the flag",
                f"{wo['knn_accuracy']:.3f} vs {w['knn_accuracy']:.3f} "
                f"({w['knn_accuracy_within_action']:.3f} away from action changes)",
                "-",
                f"{amb['samples']} decisions, leave one episode out; with the sectors' last "
                f"decisions too: {amb['with_flag_history']['knn_accuracy']:.3f}",
            )
        )
    rep = reactive_metrics(metrics.get("reproduce"))
    ev = rep["evaluation"] if rep is not None else None
    if ev and "policy" in ev:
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
    rows += _closed_loop_rows(rep.get("summary", {}) if rep is not None else {})
    return rows + loop_row(metrics.get("improve"))


def _closed_loop_rows(summ: Mapping[str, ReactiveGroup]) -> list[HeadlineRow]:
    """Return the closed loop's rows: the starts, unseen worlds, no-flag and paper policies."""
    rows: list[HeadlineRow] = []
    auto, man = summ.get("training_autonomous"), summ.get("training_manual")
    if auto:
        t, t_man = auto["time_s_mean"], man["time_s_mean"] if man else None
        times = f"time per route {t:.1f} s" if t is not None else "no route completed"
        if man and t_man is not None:
            times += f" (demonstrations {t_man:.1f} s, {of(man)})"
        if "path_error_m_mean" in auto:
            times += (
                f"; {auto['path_error_m_mean']:.2f} m from the nearest demonstrated path (mean)"
            )
        rows.append(
            (
                "closed loop: routes completed from the scene's start poses, collisions",
                f"{of(auto)}, {auto['collisions']}",
                "-",
                f"{times}; closest approach to a wall {auto['min_clearance_m']:.2f} m",
            )
        )
    for key, what in (
        ("generalisation_autonomous", "closed loop: unseen worlds of the layout completed"),
        ("training_autonomous_no_flag", "closed loop without the context flag: routes completed"),
        ("generalisation_autonomous_no_flag", "... and unseen worlds, without the flag"),
    ):
        s = summ.get(key)
        if s:
            rows.append(
                (what, f"{of(s)}, {s['collisions']} collisions", "-", _time(s) + _few(summ, key))
            )
    train, unseen = (
        summ.get("training_autonomous_paper"),
        summ.get("generalisation_autonomous_paper"),
    )
    if train:
        done = f"{of(train)} starts" + (f", {of(unseen)} unseen worlds" if unseen else "")
        hits = train["collisions"] + (unseen["collisions"] if unseen else 0)
        rows.append(
            (
                "closed loop, the paper's policy (GMR's speeds -> the nearest action): completed",
                f"{done}, {hits} collisions",
                "-",
                _time(train) + _few(summ, "training_autonomous_paper"),
            )
        )
    return rows


def _few(summ: Mapping[str, ReactiveGroup], key: str) -> str:
    """Say when a comparison drove fewer scenes than the shipped policy (comparison_scenes)."""
    kind = key.split("_autonomous")[0]
    s, base = summ.get(key), summ.get(f"{kind}_autonomous")
    if not s or not base or s["scenes"] >= base["scenes"]:
        return ""
    where = "starts" if kind == "training" else "unseen worlds"
    return (
        f"; the first {s['scenes']} of the {base['scenes']} {where} (reproduce.comparison_scenes)"
    )


def _time(s: ReactiveGroup) -> str:
    t = s["time_s_mean"]
    return f"time per route {t:.1f} s" if t is not None else "no route completed"


def reactive_figures(cfg: ReactiveConfig, data: ReportInputs, figdir: Path) -> list[Figure]:
    """Draw the features by action, the evaluation and the driven paths."""
    from lfdpipe.sim.world2d import segments_of
    from lfdpipe.tasks.reactive import figures as TF

    out: list[Figure] = []
    actions = list(cfg.actions.actions)
    model = reactive_meta(data.model[1]) if data.model is not None else None
    if data.features is not None and model is not None:
        inputs = list(model.get("inputs", []))
        if inputs:
            name = "features_by_action.png"
            out.append(
                (name, TF.fig_reactive_features(data.features, inputs, actions, figdir / name))
            )
    gmr = model.get("metrics", {}).get("gmr") if model is not None else None
    if gmr and gmr.get("bic_curve"):
        name = "bic.png"
        what = "speeds' GMM (GMR to lsp, asp)"
        out.append((name, fig_bic(gmr["bic_curve"], gmr["n_components"], what, figdir / name)))
    selection = model.get("selection") if model is not None else None
    if selection:
        name = "selection.png"
        out.append((name, TF.fig_reactive_selection(selection, figdir / name)))
    rep = reactive_metrics(data.reproduce)
    if rep is None:
        return out
    if "policy" in rep["evaluation"]:
        name = "evaluation.png"
        out.append((name, TF.fig_reactive_evaluation(rep["evaluation"], actions, figdir / name)))
    if "scenarios" in rep and data.rollouts is not None and len(data.rollouts):
        name = "closed_loop.png"
        segs = segments_of(cfg.scene.geometry.walls, cfg.scene.geometry.boxes)
        cap = TF.fig_reactive_paths(
            segs,
            list(cfg.scene.geometry.waypoints),
            data.rollouts,
            rep["scenarios"],
            figdir / name,
        )
        out.append((name, cap))
    return out


def _ablation_table(cfg: ReactiveConfig, rep: ReactiveMetrics) -> list[Table]:
    """Tabulate the driver ablation: the shipped driver and each variant, same starts."""
    summ = rep.get("summary", {})
    base = summ.get("training_autonomous")
    r = cfg.reproduce
    names = (*r.variants, *(("no_flag",) if r.no_flag else ()))
    if not names or not base:
        return []
    unseen = r.unseen_scenes > 0
    rows = []
    for name in ("", *names):
        suffix = f"_{name}" if name else ""
        s = summ.get(f"training_autonomous{suffix}")
        if not s:
            continue
        t = s["time_s_mean"]
        g = summ.get(f"generalisation_autonomous{suffix}")
        rows.append(
            (
                name or "shipped",
                of(s),
                *((of(g) if g else "-",) if unseen else ()),
                str(s["collisions"] + (g["collisions"] if g else 0)),
                f"{t:.1f}" if t is not None else "-",
                f"{s['min_clearance_m']:.2f}",
            )
        )
    return [
        Table(
            "Driver ablation: the shipped driver, each part removed (reproduce.variants) and "
            "the policy without the flag (reproduce.no_flag)",
            (
                "policy", "routes completed", *(("unseen worlds",) if unseen else ()),
                "collisions", "time per route (s)", "closest (m)",
            ),
            rows,
            "every variant from the same start poses with the same sensor noise",
        )
    ]  # fmt: skip


def _selection_table(metrics: RunMetrics, rep: ReactiveMetrics | None) -> list[Table]:
    """Tabulate ``fit.select``'s grid: every setting's held-out accuracy, the one chosen."""
    fit = _fit(metrics)
    sel = fit.get("selection") if fit else None
    if not sel:
        return []
    best = sel["chosen"]

    def key(s: Setting) -> tuple[int, int, int, float]:
        return (s["window"], s["context"], s["k_max"], s["reg_covar"])

    rows = [
        (
            str(g["window"]), str(g["context"]), str(g["k_max"]), f"{g['reg_covar']:g}",
            f"{g['accuracy']:.4f}", "chosen" if key(g) == key(best) else "",
        )
        for g in sel["grid"]
    ]  # fmt: skip
    per = rep["evaluation"].get("policy") if rep is not None else None
    nested = per.get("settings_per_fold") if per is not None else None
    note = (
        f"{sel['folds']} folds, {sel['samples']} decisions; window: scans averaged per "
        "decision; context: decisions back whose change is an input; ties: fewer "
        "components, larger floor, less context, shorter window"
    )
    if per is not None and nested:
        chosen = sorted({key(s) for s in nested})
        note += (
            ". lfd reproduce chose again without each held-out episode (nested): "
            + ", ".join(f"window {w} / context {c} / k_max {k} / {r:g}" for w, c, k, r in chosen)
            + f"; its accuracy {per['accuracy']:.3f} is the policy's in the rows above"
        )
    return [
        Table(
            "Settings the policy chose (fit.select): leave-one-episode-out accuracy",
            ("window", "context", "k_max", "reg_covar", "accuracy", ""),
            rows,
            note,
        )
    ]


def _sweep_table(rep: ReactiveMetrics) -> list[Table]:
    """Tabulate the band sweep: worlds completed per band, and where each failure was."""
    sweep = rep.get("sweep")
    if not sweep:
        return []
    rows = []
    for b in sweep:
        lo, hi = b["band"]
        failed = "; ".join(
            f"world {f['world']} ({', '.join(f'{k} {v:g}' for k, v in f['scene'].items())}): "
            f"{f['failure']}"
            for f in b["failed"]
        )  # fmt: skip
        band = f"{b['parameter']} {lo:g}-{hi:g}"
        rows.append(
            (band, f"{b['successes']} of {b['scenes']}", str(b["collisions"]), failed or "-")
        )
    return [
        Table(
            "Unseen worlds per band (reproduce.sweep)",
            ("band", "completed", "collisions", "failed worlds"),
            rows,
            "each band's worlds: the unseen worlds' draws with the band's parameter drawn "
            "within the band (the same other parameters in every band)",
        )
    ]


def reactive_tables(cfg: ReactiveConfig, metrics: RunMetrics) -> list[Table]:
    """Tabulate the selection, the driver ablation, the band sweep, the confusion matrices."""
    rep = reactive_metrics(metrics.get("reproduce"))
    out = _selection_table(metrics, rep)
    if rep is None:
        return out
    ev = rep["evaluation"]
    actions = list(cfg.actions.actions)
    out += _ablation_table(cfg, rep) + _sweep_table(rep)
    methods: tuple[tuple[Literal["policy", "knn", "random_forest"], str], ...] = (
        ("policy", "policy"), ("knn", "k-NN"), ("random_forest", "RandomForest"),
    )  # fmt: skip
    for key, title in methods:
        m = ev[key]["confusion"] if key in ev else None
        if not m:
            continue
        out.append(
            confusion_table(
                f"Confusion matrix, {title} (leave one episode out)", actions, m,
                f"accuracy {ev[key]['accuracy']:.3f} over {sum(map(sum, m))} held-out decisions",
                "demonstrated \\ predicted",
            )
        )  # fmt: skip
    return out
