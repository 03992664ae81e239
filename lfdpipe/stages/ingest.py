"""``lfd ingest``: raw robot logs into the validated ``01_ingest/`` Parquet tables.

Inputs: a log or a folder of logs, one episode each, in sorted path order - MCAP (ROS 2
CDR with embedded ``ros2msg`` schemas, or JSON), rosbag2 folders (MCAP or sqlite3
storage), ROS 1 bags, and CSV/Parquet tables with the ``[ingest.csv]`` column map; a
LeRobot v3 dataset folder is one episode per ``episode_index``, its features flattened
into columns for the same map (:mod:`lfdpipe.io.lerobot`). Each log becomes one episode
(:mod:`lfdpipe.io.episode_log`); a bad log is an error naming the file, or with
``keep_going`` it is skipped and the CLI exits 3.

Timestamps: log time (``t_ns``) and header stamp (``t_header_ns``) are both kept; a
message repeated with the same log time and bytes is dropped, a signal whose log times
go backwards is sorted; both are counted in the manifest.

Memory stays bounded: each signal streams to its Parquet file in row groups of
``row_group_rows`` rows. Episodes are processed in parallel - a local pool of
``ingest.workers``, or a Dask cluster (``[executor]``, :mod:`lfdpipe.executor`); each
episode's outputs depend only on its own log, so the result does not depend on the
order or on where it ran.

Outputs: ``01_ingest/<episode>/<signal>.parquet`` (zstd; metadata: source path and
sha256, topic, message type, schema version, quaternion order wxyz),
``01_ingest/episodes.parquet`` and ``_manifest.json``. The folder is built under a
temporary name and swapped in, so an interrupted run leaves the previous one intact.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from lfdpipe._configload import to_plain
from lfdpipe.config import Config
from lfdpipe.documents import FolderRecord, InputRecord, Json
from lfdpipe.errors import InputError, LfdError
from lfdpipe.executor import map_ordered
from lfdpipe.io.episode_log import SCHEMA_VERSION, EpisodeJob, ingest_episode
from lfdpipe.io.lerobot import dataset_episodes
from lfdpipe.io.sources import log_kind
from lfdpipe.schemas import EPISODES, OutputSchema
from lfdpipe.stages._manifest import file_record
from lfdpipe.stages._runner import StagePlan, run_stage
from lfdpipe.tasks import get_task

__all__ = ["IngestResult", "ingest", "find_logs", "ingest_episode", "SCHEMA_VERSION", "STAGE_DIR"]

STAGE_DIR = "01_ingest"


@dataclass
class IngestResult:
    """What ``ingest`` did."""

    out: Path
    up_to_date: bool
    episodes: list[dict[str, Any]]
    skipped: list[str]
    warnings: list[str]


def find_logs(path: Path) -> list[Path]:
    """List the episodes of an input: a log itself, or every log below a folder.

    A folder holding ``metadata.yaml`` is one rosbag2 episode, one holding
    ``meta/info.json`` a LeRobot dataset (an episode per ``episode_index``); other files
    (READMEs, notes) are ignored.

    Raises
    ------
    InputError
        When the path does not exist or holds no log.
    """
    if not path.exists():
        raise InputError(f"{path}: no such file or folder")
    if not path.is_file() and not path.is_dir():  # /dev/null, a pipe, a socket
        raise InputError(f"{path}: not a log file or a folder of logs")
    if path.is_file() or log_kind(path) in ("rosbag2", "lerobot"):
        return [path]
    logs = _logs_below(path)
    if not logs:
        raise InputError(
            f"{path}: no logs in this folder (expected .mcap, .bag, .csv, .parquet files "
            "rosbag2 folders or LeRobot datasets)"
        )
    return logs


def _logs_below(folder: Path) -> list[Path]:
    """Every log below ``folder``; a sub-folder without logs (notes, plots) is passed over."""
    logs: list[Path] = []
    for child in sorted(folder.iterdir()):
        if child.name.startswith("."):
            continue
        if child.is_dir():
            whole = log_kind(child) in ("rosbag2", "lerobot")
            logs += [child] if whole else _logs_below(child)
        elif child.suffix.lower() in (".mcap", ".bag", ".csv", ".parquet"):
            logs.append(child)
    return logs


def _episode_id(path: Path, root: Path) -> str:
    rel = Path(path.name) if path == root else path.relative_to(root)
    stem = rel.with_suffix("") if rel.suffix else rel
    return str(stem).replace("/", "__")


def _episodes_of(path: Path, root: Path) -> list[tuple[str, int]]:
    """Return (episode id, part) of each episode a log holds: one, or a LeRobot dataset's."""
    if log_kind(path) != "lerobot":
        return [(_episode_id(path, root), -1)]
    base = "" if path == root else _episode_id(path, root) + "__"
    return [(f"{base}episode_{e:06d}", e) for e in dataset_episodes(path)]


def _work(job: EpisodeJob) -> dict[str, Any]:
    try:
        return ingest_episode(job)
    except LfdError as exc:
        return {"error": str(exc)}


def plan(cfg: Config, run_dir: Path, input_path: Path | None = None) -> StagePlan:
    """Return the stage folder, input records and config this stage would run with."""
    # compared resolved: a relative and an absolute path to the same logs are one input
    src = (input_path or cfg.ingest.input).resolve()
    logs = find_logs(src)
    inputs: list[InputRecord] = []
    for p in logs:
        if p.is_dir():
            files = sorted(f for f in p.rglob("*") if f.is_file())
            inputs.append(FolderRecord(path=str(p), files=[file_record(f, p) for f in files]))
        else:
            inputs.append(file_record(p))
    # how many processes read the logs is where the work runs, not what it makes
    settings = {k: v for k, v in to_plain(cfg.ingest).items() if k != "workers"}
    config: dict[str, Json] = {"task": cfg.task, "ingest": settings}
    config |= get_task(cfg.task).stage_config("ingest", cfg)
    outputs = {"episodes.parquet": OutputSchema(EPISODES)}
    return StagePlan("ingest", run_dir / STAGE_DIR, inputs, config, outputs)


def ingest(
    cfg: Config,
    run_dir: Path,
    input_path: Path | None = None,
    force: bool = False,
    keep_going: bool = False,
    on_file: Callable[[Path], None] | None = None,
) -> IngestResult:
    """Ingest every log of the input into ``<run_dir>/01_ingest``.

    Raises
    ------
    InputError
        For the first bad log (in path order), unless ``keep_going``.
    """
    src = (input_path or cfg.ingest.input).resolve()
    logs = find_logs(src)
    the_plan = plan(cfg, run_dir, input_path)

    def build(tmp: Path) -> dict[str, object]:
        context = get_task(cfg.task).ingest_context(cfg)
        jobs: list[EpisodeJob] = []
        for p, rec in zip(logs, the_plan.inputs, strict=True):
            sha = rec["sha256"] if "sha256" in rec else json.dumps(rec["files"], sort_keys=True)
            for eid, part in _episodes_of(p, src):
                i = len(jobs)
                job = EpisodeJob(cfg.ingest, cfg.task, context, p, sha, i, eid, tmp / eid, part)
                jobs.append(job)
        fields = _collect(_run_jobs(jobs, cfg, on_file), src, keep_going)
        ep_table = pa.Table.from_pylist(fields["episodes"]).replace_schema_metadata(
            {b"lfdpipe.schema_version": SCHEMA_VERSION.encode()}
        )
        pq.write_table(ep_table, tmp / "episodes.parquet", compression="zstd")
        return {"schema_version": SCHEMA_VERSION} | fields

    doc = run_stage(the_plan, build, force)
    if doc["up_to_date"]:
        return IngestResult(the_plan.folder, True, doc.get("episodes", []), [], [])
    return IngestResult(the_plan.folder, False, doc["episodes"], doc["skipped"], doc["warnings"])


def _run_jobs(
    jobs: list[EpisodeJob],
    cfg: Config,
    on_file: Callable[[Path], None] | None,
) -> list[dict[str, Any]]:
    """Ingest every log on the configured executor; results in path order."""
    results = map_ordered(_work, jobs, cfg.executor, "logs", workers=cfg.ingest.workers)
    if on_file:
        for job in jobs:
            on_file(job.path)
    return results


def _collect(results: list[dict[str, Any]], src: Path, keep_going: bool) -> dict[str, Any]:
    """Return the manifest fields of the episodes; raise the first error unless ``keep_going``."""
    episodes: list[dict[str, Any]] = []
    skipped: list[str] = []
    warnings: list[str] = []
    timestamps: dict[str, dict[str, int]] = {"reordered": {}, "duplicates": {}}
    for res in results:
        if "error" in res:
            if not keep_going:
                raise InputError(res["error"])
            skipped.append(res["error"])
            continue
        row = res["row"]
        row["episode_index"] = len(episodes)
        episodes.append(row)
        warnings += res["warnings"]
        timestamps["reordered"] |= res["reordered"]
        timestamps["duplicates"] |= res["duplicates"]
    if not episodes:
        raise InputError(f"{src}: no episode could be ingested ({len(skipped)} skipped)")
    return {
        "episodes": episodes,
        "skipped": skipped,
        "warnings": warnings,
        "timestamps": timestamps,
    }
