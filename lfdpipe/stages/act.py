"""``lfd act``: shadow mode - a model's policy run along new logs as if it drove, not acting.

The logs (any format ``lfd ingest`` reads) are ingested into the stage's scratch folder
and each episode goes through the model's policy runtime (:mod:`lfdpipe.policy`, the
object the closed loop drives with) at the robot's own pace; the family's hook puts
every decision beside what the operator did (:meth:`~lfdpipe.tasks.Task.shadow`).
Writes ``08_act/decisions.parquet`` (one row per decision), ``shadow.json`` (the
agreement per action or sub-task and where the two part) and ``shadow.md`` (the report
section ``lfd report`` adds). This is how a team checks a model on fresh logs before it
moves a robot.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from lfdpipe._configload import to_plain
from lfdpipe.config import section_names
from lfdpipe.errors import ArtefactError, InputError
from lfdpipe.io.artefacts import load_model, model_json, parse_ref
from lfdpipe.io.episode import EpisodeSignals
from lfdpipe.report.document import Table, table_markdown
from lfdpipe.sections import PLACEMENT_SECTIONS, Config
from lfdpipe.stages import ingest as ingest_stage
from lfdpipe.stages._manifest import file_record
from lfdpipe.stages._runner import StagePlan, run_stage
from lfdpipe.stages.fit import config_model
from lfdpipe.tasks import get_task

__all__ = ["act", "plan", "shadow_tables", "STAGE_DIR", "SHADOW", "SECTION"]

STAGE_DIR = "08_act"
SHADOW = "shadow.json"
SECTION = "shadow.md"


def _model(cfg: Config, run_dir: Path, model: str | None) -> tuple[str, int, Path]:
    """Return the model the stage runs (``--model``, else the config's fit) and its json."""
    if model:
        name, version = parse_ref(model)
    else:
        name, version = config_model(cfg, run_dir)
    found = model_json(run_dir / "models", name, version)
    if found is None:
        what = f"{name}@{version}" if version else name
        raise ArtefactError(f"{run_dir / 'models'}: no model {what} (see lfd models list)")
    return name, int(found.parent.name.lstrip("v")), found


def shadow_tables_of(tables: list[dict[str, Any]]) -> list[Table]:
    """Return ``shadow.json``'s tables as report tables."""
    return [
        Table(t["title"], tuple(t["header"]), [tuple(r) for r in t["rows"]], t["note"])
        for t in tables
    ]


def shadow_tables(run_dir: Path) -> list[Table]:
    """Return the report section of the run's last ``lfd act`` (none if it has not run)."""
    try:
        doc = json.loads((run_dir / STAGE_DIR / SHADOW).read_text())
        return shadow_tables_of(doc["tables"])
    except (OSError, ValueError, KeyError, TypeError):
        return []


def plan(cfg: Config, run_dir: Path, model: str | None, input_path: Path) -> StagePlan:
    """Return the stage folder, input records and config this stage would run with."""
    return _plan(cfg, run_dir, _model(cfg, run_dir, model), input_path)


def _plan(cfg: Config, run_dir: Path, model: tuple[str, int, Path], input_path: Path) -> StagePlan:
    name, version, found = model
    logs = ingest_stage.plan(cfg, run_dir / STAGE_DIR / "_logs", input_path)
    inputs = [file_record(found, run_dir), *logs.inputs]
    config: dict[str, Any] = {"task": cfg.task, "model": f"{name}@{version}"}
    # what the policy and the reading of the logs depend on: every section but where
    # the work runs and what the report claims
    skip = (*PLACEMENT_SECTIONS, "report")
    config |= {s: to_plain(getattr(cfg, s)) for s in section_names(type(cfg)) if s not in skip}
    return StagePlan("act", run_dir / STAGE_DIR, inputs, config)


def act(
    cfg: Config,
    run_dir: Path,
    input_path: Path,
    model: str | None = None,
    force: bool = False,
) -> dict[str, Any]:
    """Run the model's policy along the logs of ``input_path``; write ``08_act/``.

    Returns ``shadow.json``: the model, the logs and the family's agreement summary.

    Raises
    ------
    InputError
        For a log ingest cannot read, or one the policy cannot take (a scan of another
        layout, a missing frame).
    ArtefactError
        No such model, or one whose digests do not verify.
    """
    if not input_path.exists():
        raise InputError(f"{input_path}: no such file or folder (lfd act --input: the logs)")
    found = _model(cfg, run_dir, model)  # once: finding the config's fit hashes its data
    the_plan = _plan(cfg, run_dir, found, input_path)
    name, version, _ = found
    task = get_task(cfg.task)

    def build(tmp: Path) -> dict[str, object]:
        scratch = tmp / "_logs"
        ingest_stage.ingest(cfg, scratch, input_path)
        folder = scratch / ingest_stage.STAGE_DIR
        ids = pq.read_table(folder / "episodes.parquet", columns=["episode_id"]).column(0)
        episodes = [EpisodeSignals(str(e), folder / str(e)) for e in ids.to_pylist()]
        arrays, meta = load_model(run_dir / "models", name, version)
        shadow = task.shadow(cfg, arrays, meta, episodes)
        shutil.rmtree(scratch)
        table = pa.Table.from_pandas(shadow.rows, preserve_index=False)
        pq.write_table(table, tmp / "decisions.parquet", compression="zstd")
        where = f"Shadow mode, {name} v{version:04d} along {input_path.name}"
        tables = [
            {"title": f"{where}: {t.title}", "header": list(t.header),
             "rows": [list(r) for r in t.rows], "note": t.note}
            for t in shadow.tables
        ]  # fmt: skip
        doc = {
            "task": cfg.task, "model": {"name": name, "version": version},
            "input": str(input_path.resolve()), "logs": [e.episode_id for e in episodes],
            **shadow.summary, "tables": tables,
        }  # fmt: skip
        (tmp / SHADOW).write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
        section = [line for t in shadow_tables_of(tables) for line in table_markdown(t)]
        (tmp / SECTION).write_text("\n".join(section))
        return {"model": {"name": name, "version": version}}

    return run_stage(the_plan, build, force, result=SHADOW)
