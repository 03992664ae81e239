"""``lfd run`` and ``lfd status``: every stage in order, and which outputs are stale and why.

The stages are nodes (:data:`NODES`): each has a name, a plan (its folder, inputs and
config) and a runner; ``run`` and ``status`` are loops over them, skipping the stages
the task does not support (``n/a``). A stage is *up to date* when its manifest records
exactly the inputs (sha256 of every file), config and code it would run with now;
*stale* otherwise, with the reasons (the input files that changed, appeared or
disappeared, the config keys whose values differ, a code change); *missing* without a
manifest. A stage downstream of one that is not up to date is stale by inheritance: its
inputs are about to change. ``fit`` has no folder manifest: it is up to date when a
stored model version carries the fingerprint (training data, config, code) it would be
fitted with.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lfdpipe.config import Config
from lfdpipe.errors import InputError, LfdError
from lfdpipe.io.artefacts import damaged_versions, find_version
from lfdpipe.stages import extract, improve, ingest, report, reproduce, segment
from lfdpipe.stages._lock import run_folder_lock
from lfdpipe.stages._manifest import MANIFEST, code_fingerprint, output_problems
from lfdpipe.stages._runner import StagePlan
from lfdpipe.stages.fit import fit, fit_fingerprint, training_path
from lfdpipe.tasks import ALL_STAGES, get_task

__all__ = ["STAGES", "NODES", "StageNode", "StageStatus", "status", "run", "stage_warnings"]

STAGES = ALL_STAGES


@dataclass
class StageStatus:
    """One stage's state: ``up to date``, ``stale``, ``missing`` or ``n/a``, and why."""

    stage: str
    state: str
    reasons: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {"stage": self.stage, "state": self.state, "reasons": self.reasons}


@dataclass(frozen=True)
class StageNode:
    """One stage as ``lfd run`` and ``lfd status`` see it.

    ``status(cfg, run_dir, input_path)`` says whether it is up to date;
    ``run(cfg, run_dir, input_path, force)`` runs it (skipping itself when up to date)
    and says whether it ran.
    """

    name: str
    status: Callable[[Config, Path, Path | None], StageStatus]
    run: Callable[[Config, Path, Path | None, bool], bool]


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out |= _flatten(v, f"{prefix}.{k}" if prefix else str(k))
        return out
    return {prefix: d}


def _diff(plan: StagePlan) -> StageStatus:
    stage, folder = plan.stage, plan.folder
    try:
        old = json.loads((folder / MANIFEST).read_text())
    except (OSError, ValueError):
        return StageStatus(stage, "missing", [f"no {folder.name}/{MANIFEST}"])
    reasons = []
    old_in = {r["path"]: r for r in old.get("inputs", [])}
    new_in = {r["path"]: r for r in plan.inputs}
    for p in sorted(set(old_in) | set(new_in)):
        if p not in new_in:
            reasons.append(f"input gone: {p}")
        elif p not in old_in:
            reasons.append(f"new input: {p}")
        elif old_in[p] != new_in[p]:
            reasons.append(f"input changed: {p}")
    a, b = _flatten(old.get("config", {})), _flatten(plan.config)
    for k in sorted(set(a) | set(b)):
        if a.get(k) != b.get(k):
            reasons.append(f"config {k}: {a.get(k)!r} -> {b.get(k)!r}")
    if old.get("code") != code_fingerprint():
        reasons.append("lfdpipe code changed")
    reasons += output_problems(folder, old.get("outputs", []))
    return StageStatus(stage, "stale" if reasons else "up to date", reasons)


def _fit_status(cfg: Config, run_dir: Path, _input: Path | None) -> StageStatus:
    feats = training_path(run_dir)
    if not feats.exists():
        return StageStatus("fit", "missing", ["no segmented features"])
    _, _, fingerprint = fit_fingerprint(cfg, feats)
    found = find_version(run_dir / "models", cfg.fit.name, fingerprint)
    if found is not None:
        return StageStatus("fit", "up to date", [f"model {cfg.fit.name}@v{found:04d}"])
    broken = damaged_versions(run_dir / "models", cfg.fit.name, fingerprint)
    if broken:
        return StageStatus("fit", "stale", [*broken, "lfd run fits a new version"])
    if not (run_dir / "models" / cfg.fit.name).exists():
        return StageStatus("fit", "missing", [f"no model {cfg.fit.name}"])
    return StageStatus(
        "fit", "stale", ["no stored version was fitted on these features and config"]
    )


def _ingest_status(cfg: Config, run_dir: Path, input_path: Path | None) -> StageStatus:
    try:
        return _diff(ingest.plan(cfg, run_dir, input_path))
    except LfdError as exc:
        return StageStatus("ingest", "stale", [str(exc)])


def _ran(doc: dict[str, Any]) -> bool:
    return not doc["up_to_date"]


NODES: tuple[StageNode, ...] = (
    StageNode(
        "ingest",
        _ingest_status,
        lambda c, r, i, f: not ingest.ingest(c, r, i, force=f).up_to_date,
    ),
    StageNode(
        "extract",
        lambda c, r, i: _diff(extract.plan(c, r)),
        lambda c, r, i, f: _ran(extract.extract(c, r, force=f)),
    ),
    StageNode(
        "segment",
        lambda c, r, i: _diff(segment.plan(c, r)),
        lambda c, r, i, f: _ran(segment.segment(c, r, force=f)),
    ),
    StageNode("fit", _fit_status, lambda c, r, i, f: bool(fit(c, r)["created"])),
    StageNode(
        "reproduce",
        lambda c, r, i: _diff(reproduce.plan(c, r)),
        lambda c, r, i, f: _ran(reproduce.reproduce(c, r, force=f)),
    ),
    StageNode(
        "improve",
        # a person's correction batches, once taken, stay in the loop
        lambda c, r, i: _diff(improve.plan(c, r, corrections=improve.taken_corrections(r))),
        lambda c, r, i, f: _ran(
            improve.improve(c, r, force=f, corrections=improve.taken_corrections(r))
        ),
    ),
    StageNode(
        "report",
        lambda c, r, i: _diff(report.plan(c, r)),
        lambda c, r, i, f: _ran(report.report(c, r, force=f)),
    ),
)


def status(cfg: Config, run_dir: Path, input_path: Path | None = None) -> list[StageStatus]:
    """Return the state of every stage, in order, for ``cfg`` in ``run_dir``."""
    task = get_task(cfg.task)
    out = [
        node.status(cfg, run_dir, input_path)
        if task.supports(node.name, cfg)
        else StageStatus(node.name, "n/a", [f"task {cfg.task} has no {node.name} stage"])
        for node in NODES
    ]
    # downstream of a stage that is not up to date, inputs are about to change
    prev = out[0]
    for i in range(1, len(out)):
        if prev.state != "up to date" and out[i].state == "up to date":
            out[i] = StageStatus(out[i].stage, "stale", [f"upstream {prev.stage} is {prev.state}"])
        if out[i].state != "n/a":
            prev = out[i]
    return out


#: The folder of each stage that has one (fit stores versions under models/).
STAGE_DIRS = {
    "ingest": "01_ingest", "extract": "02_extract", "segment": "03_segment",
    "reproduce": "05_reproduce", "improve": "07_improve", "report": "06_report",
}  # fmt: skip


def stage_warnings(run_dir: Path, stage: str) -> list[str]:
    """Return the warnings a stage's manifest records (a truncated log, a count mismatch)."""
    folder = STAGE_DIRS.get(stage)
    if folder is None:
        return []
    try:
        doc = json.loads((run_dir / folder / MANIFEST).read_text())
    except (OSError, ValueError):
        return []
    return [str(w) for w in doc.get("warnings", [])]


def run(
    cfg: Config,
    run_dir: Path,
    force: bool = False,
    from_stage: str | None = None,
    input_path: Path | None = None,
    on_stage: Callable[[str], None] | None = None,
    strict: bool = False,
) -> list[dict[str, Any]]:
    """Run every stage the task supports, in order; each skips itself when up to date.

    ``from_stage`` forces that stage and every later one. Returns, per stage, whether
    it ran or was up to date and the warnings its manifest records (also when it was up
    to date: they still describe the data). With ``strict`` a stage with warnings stops
    the run before the next stage.

    Raises
    ------
    InputError
        With ``strict``, naming the stage and its first warning.
    """
    if from_stage is not None and from_stage not in STAGES:
        raise LfdError(f"--from {from_stage!r}: expected one of {', '.join(STAGES)}")
    task = get_task(cfg.task)
    start = STAGES.index(from_stage) if from_stage else len(STAGES)
    results: list[dict[str, Any]] = []
    with run_folder_lock(run_dir):  # one writer for the whole run, not stage by stage
        for i, node in enumerate(NODES):
            if not task.supports(node.name, cfg):
                continue
            if on_stage:
                on_stage(node.name)
            ran = node.run(cfg, run_dir, input_path, force or i >= start)
            warnings = stage_warnings(run_dir, node.name)
            results.append({"stage": node.name, "ran": ran, "warnings": warnings})
            if strict and warnings:
                raise InputError(
                    f"{node.name}: {len(warnings)} warning(s) and --strict: {warnings[0]}"
                )
    return results
