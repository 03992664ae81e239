"""``lfd report``: the run's figures and numbers in one readable place, ``06_report/``.

``report.md`` (renders on GitHub, figures linked), ``report.html`` (one file, figures
embedded as data URIs, no external resource), ``figures/*.png`` (byte-identical on
rerun) and ``metrics.json`` (every number the report shows). The summary table puts our
numbers next to the seed documents' headline figures (the task's ``headline`` hook);
the figures are the task's (``figures`` hook) and the supervisor loop's learning curve;
then every scene run, the safety events, the task's own tables (``tables`` hook) and
the provenance: lfdpipe's version, commit and code fingerprint, the package versions,
the config as resolved and the sha256 of every ingested log
(:mod:`lfdpipe.report.document`).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pandas as pd

from lfdpipe._configload import to_plain
from lfdpipe.config import Config
from lfdpipe.errors import InputError
from lfdpipe.io.artefacts import load_model, model_json
from lfdpipe.report.document import Document, event_table, provenance, rounds_table, scene_table
from lfdpipe.report.metrics import FitDoc, RunMetrics
from lfdpipe.schemas import read_table
from lfdpipe.sections import PLACEMENT_SECTIONS
from lfdpipe.stages._manifest import MANIFEST, code_fingerprint, file_record
from lfdpipe.stages._runner import StagePlan, run_stage
from lfdpipe.stages.act import shadow_tables
from lfdpipe.stages.fit import config_model
from lfdpipe.tasks import Figure, HeadlineRow, ReportInputs, get_task

__all__ = ["report", "plan", "STAGE_DIR"]

STAGE_DIR = "06_report"
_SOURCES = ("01_ingest", "02_extract", "03_segment", "05_reproduce", "07_improve", "08_act")


def plan(cfg: Config, run_dir: Path) -> StagePlan:
    """Return the stage folder, input records and config this stage would run with."""
    inputs = [
        file_record(run_dir / s / MANIFEST, run_dir)
        for s in _SOURCES
        if (run_dir / s / MANIFEST).exists()
    ]
    model = _model_json(cfg, run_dir)
    if model is not None:
        inputs.append(file_record(model, run_dir))
    config = {"task": cfg.task, **get_task(cfg.task).stage_config("report", cfg)}
    return StagePlan("report", run_dir / STAGE_DIR, inputs, config)


def _with_claims(rows: list[HeadlineRow], claims: Mapping[str, str]) -> list[HeadlineRow]:
    """Put each claim beside its row; a claim no row measured, as not measured."""
    out = [(q, ours, claims.get(q, seed), note) for q, ours, seed, note in rows]
    done = {q for q, _, _, _ in rows}
    out += [
        (q, "not measured", c, "no row of this run measures it ([report] claims)")
        for q, c in claims.items()
        if q not in done
    ]
    return out


def _segmentation_row(metrics: RunMetrics) -> list[HeadlineRow]:
    seg = metrics.get("segment", {}).get("summary")
    if seg is None or seg["agreement_min"] is None:  # no annotation to score against
        return []
    return [
        (
            "segmentation vs annotation",
            f">= {seg['agreement_min']:.3f} of samples, boundaries within "
            f"{seg['max_boundary_error_s']} s",
            "-",
            "rules on the signals only; the annotation is used to score",
        )
    ]


def _collect(cfg: Config, run_dir: Path) -> RunMetrics:
    """Every number the report shows, from the stages' manifests and results."""
    metrics: RunMetrics = {"task": cfg.task}
    ing = _manifest(run_dir, "01_ingest")
    metrics["datasets"] = [
        {"path": r.get("path"), "sha256": r.get("sha256")} for r in ing.get("inputs", [])
    ]
    metrics["extract"] = _manifest(run_dir, "02_extract").get("metrics", {})
    metrics["segment"] = _manifest(run_dir, "03_segment").get("metrics", {})
    model = _model_json(cfg, run_dir)
    if model is not None:
        mj = json.loads(model.read_text())
        metrics["model"] = {"name": mj["name"], "version": mj["version"]}
        fit: FitDoc = {"metrics": mj.get("metrics", {}), "training": mj.get("training", {})}
        if "settings" in mj:
            fit["settings"] = mj["settings"]
        if "selection" in mj:
            fit["selection"] = mj["selection"]
        metrics["fit"] = fit
    rp = run_dir / "05_reproduce" / "metrics.json"
    if rp.exists():
        metrics["reproduce"] = json.loads(rp.read_text())
    ri = run_dir / "07_improve" / "rounds.json"
    if ri.exists():
        metrics["improve"] = json.loads(ri.read_text())
    return metrics


def _inputs(cfg: Config, run_dir: Path, metrics: RunMetrics) -> ReportInputs:
    seg_feats = run_dir / "03_segment" / "features.parquet"
    feats = read_table(seg_feats).to_pandas() if seg_feats.exists() else None
    model = None
    if "model" in metrics:
        m = metrics["model"]
        model = load_model(run_dir / "models", m["name"], m["version"])
    rollouts = run_dir / "05_reproduce" / "rollouts.parquet"
    roll = pd.read_parquet(rollouts) if rollouts.exists() else None
    return ReportInputs(run_dir, feats, model, roll, metrics.get("reproduce"))


def _figures(cfg: Config, run_dir: Path, metrics: RunMetrics, figdir: Path) -> list[Figure]:
    from lfdpipe.report import figures as F  # matplotlib loads only to draw

    out = get_task(cfg.task).figures(cfg, _inputs(cfg, run_dir, metrics), figdir)
    if "improve" in metrics:
        out.append(
            (
                "learning_curve.png",
                F.fig_learning_curve(metrics["improve"], figdir / "learning_curve.png"),
            )
        )
    return out


def report(cfg: Config, run_dir: Path, force: bool = False) -> dict[str, Any]:
    """Write ``06_report/`` for the run; return its metrics (with ``up_to_date``)."""
    the_plan = plan(cfg, run_dir)
    if not (run_dir / "01_ingest" / MANIFEST).exists():
        raise InputError(f"{run_dir}: nothing to report (run lfd run first)")

    def build(tmp: Path) -> dict[str, object]:
        (tmp / "figures").mkdir()
        metrics = _collect(cfg, run_dir)
        figs = _figures(cfg, run_dir, metrics, tmp / "figures")
        task = get_task(cfg.task)
        rows = _with_claims(
            task.headline(cfg, metrics) + _segmentation_row(metrics), task.claims(cfg)
        )
        metrics["headline"] = [
            {"quantity": q, "ours": ours, "seed": seed, "comment": c} for q, ours, seed, c in rows
        ]
        (tmp / "metrics.json").write_text(json.dumps(metrics, indent=2, default=str) + "\n")
        doc = _document(cfg, run_dir, metrics, rows, figs)
        (tmp / "report.md").write_text(doc.markdown(), encoding="utf-8")
        (tmp / "report.html").write_text(doc.html(tmp / "figures"), encoding="utf-8")
        return {"figures": [f for f, _ in figs]}

    return run_stage(the_plan, build, force, result="metrics.json")


def _manifest(run_dir: Path, stage: str) -> dict[str, Any]:
    try:
        doc: dict[str, Any] = json.loads((run_dir / stage / MANIFEST).read_text())
    except (OSError, ValueError):
        return {}
    return doc


def _model_json(cfg: Config, run_dir: Path) -> Path | None:
    """Return the model.json the report describes: reproduce's model, else the config's."""
    rp = run_dir / "05_reproduce" / "metrics.json"
    try:
        m = json.loads(rp.read_text())["model"]
        return model_json(run_dir / "models", str(m["name"]), int(m["version"]))
    except (OSError, ValueError, KeyError, TypeError):
        return model_json(run_dir / "models", *config_model(cfg, run_dir))


def _model_line(metrics: RunMetrics) -> str:
    m = metrics.get("model")
    return f"{m['name']}@v{m['version']:04d}" if m else "no model yet"


def _document(
    cfg: Config, run_dir: Path, metrics: RunMetrics, rows: list[HeadlineRow],
    figs: list[Figure],
) -> Document:  # fmt: skip
    """Build the report: headline, figures, scenes, events, the task's tables, provenance."""
    # the config's name says which robot; the task, which family learned it
    title = f"lfdpipe report: {cfg.source.stem} ({cfg.task})"
    doc = Document(title, _model_line(metrics), rows, figs)
    records = metrics.get("reproduce", {}).get("scenarios", [])
    if records:
        doc.tables.append(scene_table(records))
        ev = run_dir / "05_reproduce" / "events.parquet"
        doc.tables.append(event_table(pd.read_parquet(ev) if ev.exists() else None, len(records)))
    doc.tables += get_task(cfg.task).tables(cfg, metrics)
    if metrics.get("improve", {}).get("rounds"):
        doc.tables.append(rounds_table(metrics["improve"]))
    doc.tables += shadow_tables(run_dir)  # lfd act's, when it ran
    doc.provenance = provenance(code_fingerprint())
    doc.config = {k: v for k, v in to_plain(cfg).items() if k not in PLACEMENT_SECTIONS}
    doc.inputs = [(str(d["path"]), str(d["sha256"])) for d in metrics["datasets"]]
    return doc
