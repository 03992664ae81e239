"""``lfd ingest``: raw robot logs into the validated ``01_ingest/`` Parquet tables.

One episode per log file, in sorted path order. Each channel is decoded with the schema
embedded in its file; a channel that cannot be decoded is reported and skipped. The
config maps topics to signals (``[ingest.topics]``); an episode missing a required
signal, an empty or unreadable file is an error naming the file (``keep_going`` skips
it instead). A truncated file (recorder crash) yields every message before the break,
with a warning. Timestamps: log time and header stamp are both kept; rows are sorted by
log time and exact duplicates dropped, and both are counted in the manifest.

Outputs: ``01_ingest/<episode>/<signal>.parquet`` (zstd; file metadata: source path
and sha256, topic, message type, schema version), ``01_ingest/episodes.parquet`` and
``_manifest.json``. The folder is built under a temporary name and swapped in.

Not yet read (tracked in the ingest issue): JSON-only MCAP without ROS types beyond
flat JSON objects, rosbag2 folders, ROS 1 bags, CSV tables, Range and LaserScan.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from lfdpipe import __version__
from lfdpipe._configload import to_plain
from lfdpipe.config import Config
from lfdpipe.errors import InputError
from lfdpipe.io.mcapstream import McapStream
from lfdpipe.io.ros2read import decoder_for
from lfdpipe.io.signals import Columns, Flattener, SonarGeometry, flattener_for
from lfdpipe.stages._manifest import (
    MANIFEST,
    file_record,
    git_commit,
    is_up_to_date,
    swap_in,
)

__all__ = ["IngestResult", "EpisodeResult", "ingest", "find_logs", "read_episode", "SCHEMA_VERSION"]

SCHEMA_VERSION = "1"
STAGE_DIR = "01_ingest"


@dataclass
class EpisodeResult:
    """One ingested episode."""

    episode_index: int
    episode_id: str
    source: Path
    signals: dict[str, Columns]
    topics: dict[str, tuple[str, str]]
    messages: dict[str, int]
    warnings: list[str] = field(default_factory=list)
    reordered: dict[str, int] = field(default_factory=dict)
    duplicates: dict[str, int] = field(default_factory=dict)


@dataclass
class IngestResult:
    """What ``ingest`` did."""

    out: Path
    up_to_date: bool
    episodes: list[dict[str, Any]]
    skipped: list[str]
    warnings: list[str]


def find_logs(path: Path) -> list[Path]:
    """List the log files of an input path: the file itself, or the ``.mcap`` files below it."""
    if not path.exists():
        raise InputError(f"{path}: no such file or folder")
    if path.is_file():
        return [path]
    logs = sorted(p for p in path.rglob("*.mcap") if not p.name.startswith("."))
    if not logs:
        raise InputError(f"{path}: no .mcap log files in this folder")
    return logs


def _geometry(cfg: Config) -> SonarGeometry | None:
    sc = cfg.scene
    if cfg.task != "tunnel":
        return None
    return SonarGeometry(
        tuple(sc.sonar_x_m),
        tuple(sc.sonar_y_m),
        tuple(math.radians(a) for a in sc.sonar_angles_deg),
        math.radians(cfg.ingest.sonar_angle_tolerance_deg),
    )


def read_episode(cfg: Config, path: Path, index: int, episode_id: str) -> EpisodeResult:
    """Decode one log into per-signal column buffers.

    Raises
    ------
    InputError
        For a file that is not a log, an empty log, or a missing required signal.
    """
    stream = McapStream(path)
    by_topic = {topic: signal for signal, topic in cfg.ingest.topics.items()}
    geo = _geometry(cfg)
    res = EpisodeResult(index, episode_id, path, {}, {}, {})
    decoders: dict[int, Callable[[bytes], Any] | None] = {}
    flatteners: dict[int, Flattener] = {}
    n_total = 0
    for channel, message in stream.messages():
        n_total += 1
        signal = by_topic.get(channel.topic)
        if signal is None:
            continue
        dec = decoders.get(channel.id, ...)
        if dec is ...:
            schema = stream.schema_of(channel)
            msgtype = schema.name if schema else ""
            flat = flattener_for(msgtype)
            if flat is None:
                res.warnings.append(
                    f"{path}: topic {channel.topic}: message type {msgtype or '?'} is not "
                    "supported; skipped"
                )
                dec = None
            else:
                try:
                    dec = decoder_for(schema, channel, str(path))
                except InputError as exc:
                    res.warnings.append(f"{exc}; skipped")
                    dec = None
            decoders[channel.id] = dec
            if dec is not None and flat is not None:
                flatteners[channel.id] = flat
                res.topics[signal] = (channel.topic, msgtype)
                res.signals[signal] = Columns()
        if dec is None:
            continue
        flat = flatteners[channel.id]
        try:
            msg = dec(message.data)
        except Exception as exc:  # a corrupt message: report, keep the rest
            res.warnings.append(f"{path}: topic {channel.topic}: undecodable message ({exc})")
            continue
        flat(msg, int(message.log_time), res.signals[signal], geo)
        res.messages[signal] = res.messages.get(signal, 0) + 1
    if stream.truncated:
        res.warnings.append(
            f"{path}: truncated log ({stream.error}); recovered {n_total} messages before the break"
        )
    if n_total == 0:
        raise InputError(f"{path}: empty log (no messages)")
    missing = [s for s in cfg.ingest.required if s not in res.messages]
    if missing:
        want = ", ".join(f"{s} on {cfg.ingest.topics.get(s, '?')}" for s in missing)
        raise InputError(f"{path}: missing required signal {want}")
    return res


def _table(cols: Columns) -> tuple[pa.Table, int, int]:
    """Columns -> table sorted by log time, exact duplicates dropped (counts returned)."""
    table = pa.table(cols.data)
    t = np.asarray(table.column("t_ns"))
    order = np.argsort(t, kind="stable")
    reordered = int(np.count_nonzero(np.diff(t) < 0))
    table = table.take(pa.array(order))
    # a duplicate: same log time and identical content in every column
    keys = table.to_pandas()
    dup = keys.duplicated(keep="first").to_numpy()
    if dup.any():
        table = table.filter(pa.array(~dup))
    return table, reordered, int(dup.sum())


def _write_signal(table: pa.Table, dest: Path, meta: dict[str, str], row_group: int) -> None:
    schema = table.schema.with_metadata({k.encode(): v.encode() for k, v in meta.items()})
    pq.write_table(
        table.replace_schema_metadata(schema.metadata),
        dest,
        compression="zstd",
        row_group_size=row_group,
    )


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
        For the first bad file, unless ``keep_going``.
    """
    src = input_path or cfg.ingest.input
    logs = find_logs(src)
    inputs = [file_record(p) for p in logs]
    config = {"task": cfg.task, "ingest": to_plain(cfg.ingest)}
    if cfg.task == "tunnel":
        config["sonar"] = {
            k: to_plain(getattr(cfg.scene, k))
            for k in ("sonar_x_m", "sonar_y_m", "sonar_angles_deg")
        }
    final = run_dir / STAGE_DIR
    if not force and is_up_to_date(final, inputs, config):
        old = json.loads((final / MANIFEST).read_text())
        return IngestResult(final, True, old.get("episodes", []), [], [])
    started = time.perf_counter()
    run_dir.mkdir(parents=True, exist_ok=True)
    tmp = run_dir / f".{STAGE_DIR}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    episodes: list[dict[str, Any]] = []
    skipped: list[str] = []
    warnings: list[str] = []
    outputs: list[dict[str, Any]] = []
    counts: dict[str, dict[str, int]] = {"reordered": {}, "duplicates": {}}
    try:
        for path, rec in zip(logs, inputs, strict=True):
            if on_file:
                on_file(path)
            rel = path.relative_to(src) if path != src else Path(path.name)
            episode_id = str(rel.with_suffix("")).replace("/", "__")
            try:
                ep = read_episode(cfg, path, len(episodes), episode_id)
            except InputError as exc:
                if not keep_going:
                    raise
                skipped.append(str(exc))
                continue
            warnings += ep.warnings
            ep_dir = tmp / episode_id
            ep_dir.mkdir()
            row: dict[str, Any] = {
                "episode_index": ep.episode_index,
                "episode_id": episode_id,
                "task": cfg.task,
                "source": str(path),
                "source_sha256": rec["sha256"],
            }
            t_lo, t_hi = [], []
            for signal, cols in ep.signals.items():
                table, reordered, dups = _table(cols)
                counts["reordered"][f"{episode_id}/{signal}"] = reordered
                counts["duplicates"][f"{episode_id}/{signal}"] = dups
                topic, msgtype = ep.topics[signal]
                meta = {
                    "lfdpipe.schema_version": SCHEMA_VERSION,
                    "lfdpipe.source": str(path),
                    "lfdpipe.source_sha256": rec["sha256"],
                    "lfdpipe.topic": topic,
                    "lfdpipe.msgtype": msgtype,
                    "lfdpipe.quaternion_order": "wxyz",
                }
                dest = ep_dir / f"{signal}.parquet"
                _write_signal(table, dest, meta, cfg.ingest.row_group_rows)
                out = file_record(dest, tmp) | {"rows": table.num_rows}
                outputs.append(out)
                t = np.asarray(table.column("t_ns"))
                t_lo.append(int(t.min()))
                t_hi.append(int(t.max()))
                n = ep.messages[signal]
                span = (t.max() - t.min()) / 1e9
                row[f"{signal}_messages"] = n
                row[f"{signal}_rate_hz"] = (n - 1) / span if n > 1 and span > 0 else 0.0
            row["start_ns"] = min(t_lo)
            row["end_ns"] = max(t_hi)
            row["duration_s"] = (row["end_ns"] - row["start_ns"]) / 1e9
            episodes.append(row)
        if not episodes:
            raise InputError(f"{src}: no episode could be ingested ({len(skipped)} skipped)")
        ep_table = pa.Table.from_pylist(episodes)
        pq.write_table(ep_table, tmp / "episodes.parquet", compression="zstd")
        outputs.append(file_record(tmp / "episodes.parquet", tmp) | {"rows": len(episodes)})
        manifest = {
            "stage": "ingest",
            "schema_version": SCHEMA_VERSION,
            "config": config,
            "inputs": inputs,
            "outputs": outputs,
            "episodes": episodes,
            "skipped": skipped,
            "warnings": warnings,
            "timestamps": counts,
            "lfdpipe_version": __version__,
            "git_commit": git_commit(),
            "wall_s": round(time.perf_counter() - started, 3),
        }
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
        swap_in(tmp, final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return IngestResult(final, False, episodes, skipped, warnings)
