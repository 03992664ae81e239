"""One raw log (MCAP, rosbag2, ROS 1 bag, CSV/Parquet table) into one episode's signal tables.

Each channel is decoded with the definition its log carries; an undecodable channel is
reported and skipped. ``[ingest.topics]`` maps topics to signals; an episode missing a
``required`` signal, an empty or unreadable log is an error naming the file. A
truncated log (recorder crash) yields every message before the break, with a warning.
Each signal streams to its Parquet file in row groups of ``row_group_rows`` rows, so
memory stays bounded.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lfdpipe.errors import InputError
from lfdpipe.io.cdr_bulk import BULK_TYPES, BulkError, RawCdr, decode_bulk
from lfdpipe.io.parquet import SignalWriter
from lfdpipe.io.signals import IngestContext, flattener_for
from lfdpipe.io.sources import (
    Source,
    log_kind,
    open_source,
    rosbag2_expected_count,
    rosbag2_topic_counts,
)
from lfdpipe.io.tables import iter_lerobot_chunks, iter_table_chunks
from lfdpipe.sections import IngestConfig

__all__ = ["EpisodeJob", "ingest_episode", "SCHEMA_VERSION"]

SCHEMA_VERSION = "1"


@dataclass(frozen=True)
class EpisodeJob:
    """One log to ingest: the settings, the task's decoding context and where to write.

    ``context`` is what the task's signal flatteners need
    (:class:`~lfdpipe.io.signals.IngestContext`: a sonar ring's geometry). ``part`` is
    the ``episode_index`` of a LeRobot dataset's episode (one dataset holds many), -1
    for a log that is one episode.
    """

    ingest: IngestConfig
    task: str
    context: IngestContext
    path: Path
    sha: str
    index: int
    episode_id: str
    ep_dir: Path
    part: int = -1


def _meta(path: Path, sha: str, topic: str, msgtype: str) -> dict[str, str]:
    return {
        "lfdpipe.schema_version": SCHEMA_VERSION,
        "lfdpipe.source": str(path),
        "lfdpipe.source_sha256": sha,
        "lfdpipe.topic": topic,
        "lfdpipe.msgtype": msgtype,
        "lfdpipe.quaternion_order": "wxyz",
    }


def _ingest_table(
    ing: IngestConfig, path: Path, sha: str, ep_dir: Path, part: int
) -> dict[str, SignalWriter]:
    rows = ing.row_group_rows
    writers: dict[str, SignalWriter] = {}
    if part >= 0:  # one episode of a LeRobot dataset
        chunks = iter_lerobot_chunks(path, part, ing.csv, rows)
        topic, kind = f"episode_index={part}", "lerobot"
    else:
        chunks, topic, kind = iter_table_chunks(path, ing.csv, rows), "", "table"
    for chunk in chunks:
        for signal, cols in chunk.items():
            w = writers.get(signal)
            if w is None:
                w = writers[signal] = SignalWriter(
                    ep_dir / f"{signal}.parquet", _meta(path, sha, topic, kind), rows
                )
            w.buffer.data, w.buffer.rows = dict(cols), len(cols["t_ns"])
            w.flush()
    if not writers:
        raise InputError(f"{path}: empty table (no rows)")
    return writers


#: payload bytes decoded at once in bulk (a chunk's larger share is split; bounds the
#: gathers, which take several times the payload)
BULK_BYTES = 4 << 20


def _write_bulk(
    raw: RawCdr, msgtype: str, flat: Any, writer: SignalWriter, context: IngestContext
) -> None:
    """Decode one topic's payloads of a chunk in bulk (:mod:`lfdpipe.io.cdr_bulk`) and write them.

    A part the bulk reader does not read (not plain little-endian CDR) is decoded
    message by message, with the same result.
    """
    for part in raw.split(BULK_BYTES):
        try:
            cols = decode_bulk(msgtype, part, context)
        except BulkError:
            for data, t in zip(part.payloads(), part.log_ns.tolist(), strict=True):
                flat(part.decode(data), t, writer.buffer, context)
                writer.maybe_flush()
        else:
            writer.write_columns(cols)


def _metadata_count_warnings(path: Path, src: Source) -> list[str]:
    """Return a warning per topic whose count read differs from ``metadata.yaml``'s."""
    announced = rosbag2_topic_counts(path)
    if not announced:  # an old metadata.yaml without per-topic counts: the total only
        expected = rosbag2_expected_count(path)
        if expected and src.n_messages != expected:
            return [f"{path}: read {src.n_messages} messages, metadata.yaml announces {expected}"]
        return []
    return [
        f"{path}: topic {topic}: read {src.topic_counts.get(topic, 0)} messages, "
        f"metadata.yaml announces {n}"
        for topic, n in sorted(announced.items())
        if src.topic_counts.get(topic, 0) != n
    ]


def _ingest_log(
    ing: IngestConfig,
    context: IngestContext,
    path: Path,
    sha: str,
    ep_dir: Path,
    warnings: list[str],
) -> tuple[dict[str, SignalWriter], dict[str, int], dict[str, int]]:
    src = open_source(path)
    src.raw_types = frozenset(BULK_TYPES) if ing.bulk_decode else frozenset()
    by_topic = {topic: signal for signal, topic in ing.topics.items()}
    writers: dict[str, SignalWriter] = {}
    flat_of: dict[str, Any] = {}
    types_of: dict[str, str] = {}
    counts: dict[str, int] = {}
    for topic, msgtype, t, msg in src.messages(set(by_topic)):
        signal = by_topic.get(topic)
        if signal is None:  # a reader that ignored the filter: not ours to read
            continue
        w = writers.get(signal)
        if w is None:
            flat = flattener_for(msgtype, generic=src.kind == "mcap" and isinstance(msg, dict))
            types_of[topic] = msgtype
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
                ing.row_group_rows,
            )
        if isinstance(msg, RawCdr):  # a chunk's messages of this topic, undecoded
            counts[signal] = counts.get(signal, 0) + len(msg)
            _write_bulk(msg, msgtype, flat_of[topic], w, context)
            continue
        counts[signal] = counts.get(signal, 0) + 1
        flat_of[topic](msg, t, w.buffer, context)
        w.maybe_flush()
    warnings += src.warnings
    if src.truncated:
        warnings.append(
            f"{path}: truncated log ({src.error}); recovered {src.n_messages} messages "
            "before the break"
        )
    if src.kind == "rosbag2" and not src.truncated:
        warnings += _metadata_count_warnings(path, src)
    if src.n_messages == 0:
        raise InputError(f"{path}: empty log (no messages)")
    missing = [s for s in ing.required if s not in counts]
    if missing:
        s = missing[0]
        topic = ing.topics.get(s, "?")
        if flat_of.get(topic, 0) is None:  # present, but of a type lfdpipe cannot read
            raise InputError(
                f"{path}: required signal {s}: topic {topic} is of type {types_of[topic]}, "
                "which lfdpipe does not read (see lfd inspect; map another topic in "
                "[ingest.topics])"
            )
        want = ", ".join(f"{s} on {ing.topics.get(s, '?')}" for s in missing)
        raise InputError(f"{path}: missing required signal {want}")
    dups = {by_topic[t]: n for t, n in src.duplicates.items() if t in by_topic}
    return writers, counts, dups


def ingest_episode(job: EpisodeJob) -> dict[str, Any]:
    """Ingest one log into ``job.ep_dir``; return its episodes row, outputs and counts.

    Raises
    ------
    InputError
        For a log that cannot be read or lacks a required signal; ``ep_dir`` is removed.
    """
    ing, path, sha, ep_dir = job.ingest, job.path, job.sha, job.ep_dir
    # a retried episode (its worker died mid-write) starts from nothing
    shutil.rmtree(ep_dir, ignore_errors=True)
    ep_dir.mkdir(parents=True)
    warnings: list[str] = []
    writers: dict[str, SignalWriter] = {}
    try:
        if job.part >= 0 or log_kind(path) == "table":
            writers = _ingest_table(ing, path, sha, ep_dir, job.part)
            counts = {s: w.rows + w.buffer.rows for s, w in writers.items()}
            dups: dict[str, int] = {}
        else:
            writers, counts, dups = _ingest_log(ing, job.context, path, sha, ep_dir, warnings)
        row: dict[str, Any] = {
            "episode_index": job.index,
            "episode_id": job.episode_id,
            "task": job.task,
            "source": str(path.resolve()),  # the log itself, not a link to it
            "source_sha256": sha,
        }
        if not writers:
            raise InputError(
                f"{path}: no signal of [ingest.topics] could be read (topics "
                f"{', '.join(sorted(ing.topics.values())) or 'none'}; see the warnings)"
            )
        reordered: dict[str, int] = {}
        spans = []
        for w in writers.values():
            w.flush()  # every row seen: the clock check below covers the whole log
        t0 = min((w.t_min for w in writers.values() if w.t_min is not None), default=0)
        for signal in sorted(writers):
            w = writers[signal]
            if w.back_ns > ing.max_time_back_s * 1e9:
                raise InputError(
                    f"{path}: signal {signal}: log time jumps back {w.back_ns / 1e9:.2f} s at "
                    f"t = {(w.back_at_ns - t0) / 1e9:.2f} s, more than ingest.max_time_back_s = "
                    f"{ing.max_time_back_s:g}: a clock jump (fix the recorder's clock, or raise "
                    "the tolerance)"
                )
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
        "reordered": {f"{job.episode_id}/{k}": v for k, v in reordered.items()},
        "duplicates": {f"{job.episode_id}/{k}": v for k, v in dups.items()},
    }
