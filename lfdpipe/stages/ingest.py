"""``lfd ingest``: raw robot logs into the validated ``01_ingest/`` Parquet tables.

Inputs: a log or a folder of logs, one episode each, in sorted path order - MCAP (ROS 2
CDR with embedded ``ros2msg`` schemas, or JSON), rosbag2 folders (MCAP or sqlite3
storage), ROS 1 bags, and CSV/Parquet tables with the ``[ingest.csv]`` column map.
Each channel is decoded with the definition its log carries; an undecodable channel is
reported and skipped. ``[ingest.topics]`` maps topics to signals; an episode missing a
``required`` signal, an empty or unreadable log is an error naming the file
(``keep_going`` skips it and the CLI exits 3). A truncated log (recorder crash) yields
every message before the break, with a warning.

Timestamps: log time (``t_ns``) and header stamp (``t_header_ns``) are both kept; a
message repeated with the same log time and bytes is dropped, a signal whose log times
go backwards is sorted; both are counted in the manifest.

Memory stays bounded: each signal streams to its Parquet file in row groups of
``row_group_rows`` rows. Files are processed in parallel (``workers``); each episode's
outputs depend only on its own log, so the result does not depend on the order.

Outputs: ``01_ingest/<episode>/<signal>.parquet`` (zstd; metadata: source path and
sha256, topic, message type, schema version, quaternion order wxyz),
``01_ingest/episodes.parquet`` and ``_manifest.json``. The folder is built under a
temporary name and swapped in, so an interrupted run leaves the previous one intact.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from lfdpipe._configload import to_plain
from lfdpipe.config import Config
from lfdpipe.errors import InputError, LfdError
from lfdpipe.io.parquet import SignalWriter
from lfdpipe.io.signals import flattener_for
from lfdpipe.io.sources import log_kind, open_source, rosbag2_expected_count
from lfdpipe.io.tables import iter_table_chunks
from lfdpipe.stages._manifest import file_record
from lfdpipe.stages._runner import StagePlan, run_stage
from lfdpipe.tasks import get_task

__all__ = ["IngestResult", "ingest", "find_logs", "ingest_episode", "SCHEMA_VERSION", "STAGE_DIR"]

SCHEMA_VERSION = "1"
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

    A folder holding ``metadata.yaml`` is one rosbag2 episode; other files (READMEs,
    notes) are ignored.

    Raises
    ------
    InputError
        When the path does not exist or holds no log.
    """
    if not path.exists():
        raise InputError(f"{path}: no such file or folder")
    if path.is_file() or log_kind(path) == "rosbag2":
        return [path]
    logs: list[Path] = []
    for child in sorted(path.iterdir()):
        if child.name.startswith("."):
            continue
        if child.is_dir():
            logs += find_logs(child) if log_kind(child) != "rosbag2" else [child]
        elif child.suffix.lower() in (".mcap", ".bag", ".csv", ".parquet"):
            logs.append(child)
    if not logs:
        raise InputError(
            f"{path}: no logs in this folder (expected .mcap, .bag, .csv, .parquet files "
            "or rosbag2 folders)"
        )
    return logs


def _meta(path: Path, sha: str, topic: str, msgtype: str) -> dict[str, str]:
    return {
        "lfdpipe.schema_version": SCHEMA_VERSION,
        "lfdpipe.source": str(path),
        "lfdpipe.source_sha256": sha,
        "lfdpipe.topic": topic,
        "lfdpipe.msgtype": msgtype,
        "lfdpipe.quaternion_order": "wxyz",
    }


def _ingest_table(cfg: Config, path: Path, sha: str, ep_dir: Path) -> dict[str, SignalWriter]:
    rows = cfg.ingest.row_group_rows
    writers: dict[str, SignalWriter] = {}
    for table, note in iter_table_chunks(path, cfg.ingest.csv, rows):
        for signal, cols in (("table", table), ("annotation", note)):
            if cols is None:
                continue
            w = writers.get(signal)
            if w is None:
                w = writers[signal] = SignalWriter(
                    ep_dir / f"{signal}.parquet", _meta(path, sha, "", "table"), rows
                )
            w.buffer.data, w.buffer.rows = dict(cols), len(cols["t_ns"])
            w.flush()
    if not writers:
        raise InputError(f"{path}: empty table (no rows)")
    return writers


def _ingest_log(
    cfg: Config, path: Path, sha: str, ep_dir: Path, warnings: list[str]
) -> tuple[dict[str, SignalWriter], dict[str, int], dict[str, int]]:
    src = open_source(path)
    by_topic = {topic: signal for signal, topic in cfg.ingest.topics.items()}
    geo = get_task(cfg.task).ingest_context(cfg)
    writers: dict[str, SignalWriter] = {}
    flat_of: dict[str, Any] = {}
    counts: dict[str, int] = {}
    for topic, msgtype, t, msg in src.messages(set(by_topic)):
        signal = by_topic[topic]
        w = writers.get(signal)
        if w is None:
            flat = flattener_for(msgtype, generic=src.kind == "mcap" and isinstance(msg, dict))
            if flat is None:
                if topic not in flat_of:
                    warnings.append(
                        f"{path}: topic {topic}: message type {msgtype} is not supported; skipped"
                    )
                    flat_of[topic] = None
                continue
            flat_of[topic] = flat
            w = writers[signal] = SignalWriter(
                ep_dir / f"{signal}.parquet",
                _meta(path, sha, topic, msgtype),
                cfg.ingest.row_group_rows,
            )
        flat_of[topic](msg, t, w.buffer, geo)
        w.maybe_flush()
        counts[signal] = counts.get(signal, 0) + 1
    warnings += src.warnings
    if src.truncated:
        warnings.append(
            f"{path}: truncated log ({src.error}); recovered {src.n_messages} messages "
            "before the break"
        )
    if src.kind == "rosbag2":
        expected = rosbag2_expected_count(path)
        if expected and src.n_messages != expected:
            warnings.append(
                f"{path}: read {src.n_messages} messages, metadata.yaml announces {expected}"
            )
    if src.n_messages == 0:
        raise InputError(f"{path}: empty log (no messages)")
    missing = [s for s in cfg.ingest.required if s not in counts]
    if missing:
        want = ", ".join(f"{s} on {cfg.ingest.topics.get(s, '?')}" for s in missing)
        raise InputError(f"{path}: missing required signal {want}")
    dups = {by_topic[t]: n for t, n in src.duplicates.items() if t in by_topic}
    return writers, counts, dups


def ingest_episode(
    cfg: Config, path: Path, sha: str, index: int, episode_id: str, ep_dir: Path
) -> dict[str, Any]:
    """Ingest one log into ``ep_dir``; return its episodes row, outputs and counts.

    Raises
    ------
    InputError
        For a log that cannot be read or lacks a required signal; ``ep_dir`` is removed.
    """
    ep_dir.mkdir(parents=True)
    warnings: list[str] = []
    writers: dict[str, SignalWriter] = {}
    try:
        if log_kind(path) == "table":
            writers = _ingest_table(cfg, path, sha, ep_dir)
            counts = {s: w.rows + w.buffer.rows for s, w in writers.items()}
            dups: dict[str, int] = {}
        else:
            writers, counts, dups = _ingest_log(cfg, path, sha, ep_dir, warnings)
        row: dict[str, Any] = {
            "episode_index": index,
            "episode_id": episode_id,
            "task": cfg.task,
            "source": str(path),
            "source_sha256": sha,
        }
        reordered: dict[str, int] = {}
        spans = []
        for signal in sorted(writers):
            w = writers[signal]
            rows, back, dropped = w.close()
            reordered[signal] = back
            dups[signal] = dups.get(signal, 0) + dropped
            spans.append(w.span)
            n = counts.get(signal, rows)
            span_s = (w.span[1] - w.span[0]) / 1e9
            row[f"{signal}_messages"] = n
            row[f"{signal}_rows"] = rows
            row[f"{signal}_rate_hz"] = (n - 1) / span_s if n > 1 and span_s > 0 else 0.0
        row["start_ns"] = min(s[0] for s in spans)
        row["end_ns"] = max(s[1] for s in spans)
        row["duration_s"] = (row["end_ns"] - row["start_ns"]) / 1e9
    except BaseException:
        for w in writers.values():
            w.abort()
        shutil.rmtree(ep_dir, ignore_errors=True)
        raise
    return {
        "row": row,
        "warnings": warnings,
        "reordered": {f"{episode_id}/{k}": v for k, v in reordered.items()},
        "duplicates": {f"{episode_id}/{k}": v for k, v in dups.items()},
    }


def _episode_id(path: Path, root: Path) -> str:
    rel = Path(path.name) if path == root else path.relative_to(root)
    stem = rel.with_suffix("") if rel.suffix else rel
    return str(stem).replace("/", "__")


def _work(args: tuple[Config, Path, str, int, str, Path]) -> dict[str, Any]:
    try:
        return ingest_episode(*args)
    except LfdError as exc:
        return {"error": str(exc)}


def plan(cfg: Config, run_dir: Path, input_path: Path | None = None) -> StagePlan:
    """Return the stage folder, input records and config this stage would run with."""
    src = input_path or cfg.ingest.input
    logs = find_logs(src)
    inputs: list[dict[str, Any]] = []
    for p in logs:
        if p.is_dir():
            files = sorted(f for f in p.rglob("*") if f.is_file())
            inputs.append({"path": str(p), "files": [file_record(f, p) for f in files]})
        else:
            inputs.append(file_record(p))
    config: dict[str, Any] = {"task": cfg.task, "ingest": to_plain(cfg.ingest)}
    config |= get_task(cfg.task).stage_config("ingest", cfg)
    return StagePlan("ingest", run_dir / STAGE_DIR, inputs, config)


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
    src = input_path or cfg.ingest.input
    logs = find_logs(src)
    the_plan = plan(cfg, run_dir, input_path)

    def build(tmp: Path) -> dict[str, Any]:
        jobs = []
        for i, (p, rec) in enumerate(zip(logs, the_plan.inputs, strict=True)):
            sha = rec.get("sha256") or json.dumps(rec["files"], sort_keys=True)
            eid = _episode_id(p, src)
            jobs.append((cfg, p, str(sha), i, eid, tmp / eid))
        fields = _collect(_run_jobs(jobs, cfg.ingest.workers, on_file), src, keep_going)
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
    jobs: list[tuple[Config, Path, str, int, str, Path]],
    workers: int,
    on_file: Callable[[Path], None] | None,
) -> list[dict[str, Any]]:
    """Ingest every log, in parallel when ``workers`` > 1; results in path order."""
    results = []
    if workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for job, res in zip(jobs, pool.map(_work, jobs), strict=True):
                if on_file:
                    on_file(job[1])
                results.append(res)
        return results
    for job in jobs:
        if on_file:
            on_file(job[1])
        results.append(_work(job))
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
