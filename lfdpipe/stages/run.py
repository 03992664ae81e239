"""``lfd run`` and ``lfd status``: every stage in order, and which outputs are stale and why.

A stage is *up to date* when its manifest records exactly the inputs (sha256 of every
file), config and code it would run with now; *stale* otherwise, with the reasons (the
input files that changed, appeared or disappeared, the config keys whose values
differ, a code change); *missing* without a manifest. A stage downstream of one that
is not up to date is stale by inheritance: its inputs are about to change. ``fit`` has
no folder manifest: it is up to date when a stored model version carries the
fingerprint (training data, config, code) it would be fitted with.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lfdpipe.config import Config
from lfdpipe.errors import LfdError
from lfdpipe.stages._manifest import MANIFEST, code_fingerprint

__all__ = ["STAGES", "StageStatus", "status", "run"]

STAGES = ("ingest", "extract", "segment", "fit", "reproduce", "improve", "report")


@dataclass
class StageStatus:
    """One stage's state: ``up to date``, ``stale`` or ``missing``, and why."""

    stage: str
    state: str
    reasons: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {"stage": self.stage, "state": self.state, "reasons": self.reasons}


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out |= _flatten(v, f"{prefix}.{k}" if prefix else str(k))
        return out
    return {prefix: d}


def _diff(
    stage: str, folder: Path, inputs: list[dict[str, Any]], config: dict[str, Any]
) -> StageStatus:
    try:
        old = json.loads((folder / MANIFEST).read_text())
    except (OSError, ValueError):
        return StageStatus(stage, "missing", [f"no {folder.name}/{MANIFEST}"])
    reasons = []
    old_in = {r["path"]: r for r in old.get("inputs", [])}
    new_in = {r["path"]: r for r in inputs}
    for p in sorted(set(old_in) | set(new_in)):
        if p not in new_in:
            reasons.append(f"input gone: {p}")
        elif p not in old_in:
            reasons.append(f"new input: {p}")
        elif old_in[p] != new_in[p]:
            reasons.append(f"input changed: {p}")
    a, b = _flatten(old.get("config", {})), _flatten(config)
    for k in sorted(set(a) | set(b)):
        if a.get(k) != b.get(k):
            reasons.append(f"config {k}: {a.get(k)!r} -> {b.get(k)!r}")
    if old.get("code") != code_fingerprint():
        reasons.append("lfdpipe code changed")
    missing = [o["path"] for o in old.get("outputs", []) if not (folder / o["path"]).is_file()]
    reasons += [f"output missing: {p}" for p in missing]
    return StageStatus(stage, "stale" if reasons else "up to date", reasons)


def _fit_status(cfg: Config, run_dir: Path) -> StageStatus:
    from lfdpipe.stages.fit import fit_fingerprint

    feats = run_dir / "03_segment" / "features.parquet"
    if not feats.exists():
        return StageStatus("fit", "missing", ["no segmented features"])
    _, _, fingerprint = fit_fingerprint(cfg, feats)
    root = run_dir / "models" / cfg.fit.name
    for mj in sorted(root.glob("v*/model.json")):
        try:
            if json.loads(mj.read_text()).get("fingerprint") == fingerprint:
                return StageStatus("fit", "up to date", [f"model {cfg.fit.name}@{mj.parent.name}"])
        except (OSError, ValueError):
            continue
    if not root.exists():
        return StageStatus("fit", "missing", [f"no model {cfg.fit.name}"])
    return StageStatus(
        "fit", "stale", ["no stored version was fitted on these features and config"]
    )


def status(cfg: Config, run_dir: Path, input_path: Path | None = None) -> list[StageStatus]:
    """Return the state of every stage, in order, for ``cfg`` in ``run_dir``."""
    from lfdpipe.stages import extract, ingest, segment

    out: list[StageStatus] = []
    try:
        out.append(_diff("ingest", *ingest.plan(cfg, run_dir, input_path)))
    except LfdError as exc:
        out.append(StageStatus("ingest", "stale", [str(exc)]))
    for name, mod in (("extract", extract), ("segment", segment)):
        out.append(_diff(name, *mod.plan(cfg, run_dir)))
    out.append(_fit_status(cfg, run_dir))
    from lfdpipe.stages import reproduce

    out.append(_diff("reproduce", *reproduce.plan(cfg, run_dir)))
    from lfdpipe.stages import improve

    out.append(_diff("improve", *improve.plan(cfg, run_dir)))
    from lfdpipe.stages import report

    out.append(_diff("report", *report.plan(cfg, run_dir)))
    # downstream of a stage that is not up to date, inputs are about to change
    prev = out[0]
    for i in range(1, len(out)):
        if prev.state != "up to date" and out[i].state == "up to date":
            out[i] = StageStatus(out[i].stage, "stale", [f"upstream {prev.stage} is {prev.state}"])
        if out[i].state != "n/a":
            prev = out[i]
    return out


def run(
    cfg: Config,
    run_dir: Path,
    force: bool = False,
    from_stage: str | None = None,
    input_path: Path | None = None,
    on_stage: Callable[[str], None] | None = None,
) -> list[dict[str, Any]]:
    """Run every stage in order; each skips itself when up to date (unless forced).

    ``from_stage`` forces that stage and every later one. Returns, per stage, whether
    it ran or was up to date.
    """
    from lfdpipe.stages.extract import extract
    from lfdpipe.stages.fit import fit
    from lfdpipe.stages.ingest import ingest
    from lfdpipe.stages.segment import segment

    if from_stage is not None and from_stage not in STAGES:
        raise LfdError(f"--from {from_stage!r}: expected one of {', '.join(STAGES)}")
    start = STAGES.index(from_stage) if from_stage else len(STAGES)
    results: list[dict[str, Any]] = []
    for i, stage in enumerate(STAGES):
        forced = force or i >= start
        if on_stage:
            on_stage(stage)
        if stage == "ingest":
            res = ingest(cfg, run_dir, input_path, force=forced)
            ran = not res.up_to_date
        elif stage == "extract":
            ran = not extract(cfg, run_dir, force=forced)["up_to_date"]
        elif stage == "segment":
            ran = not segment(cfg, run_dir, force=forced)["up_to_date"]
        elif stage == "fit":
            doc = fit(cfg, run_dir)
            ran = bool(doc["created"])
        elif stage == "report":
            from lfdpipe.stages.report import report

            ran = not report(cfg, run_dir, force=forced)["up_to_date"]
        elif stage == "improve":
            from lfdpipe.stages.improve import improve

            ran = not improve(cfg, run_dir, force=forced)["up_to_date"]
        else:
            from lfdpipe.stages.reproduce import reproduce

            ran = not reproduce(cfg, run_dir, force=forced)["up_to_date"]
        results.append({"stage": stage, "ran": ran})
    return results
