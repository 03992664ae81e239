"""What a log holds: topics, types, counts, rates and time span (``lfd inspect``).

An MCAP file with a complete summary section is answered from it: the counts from its
Statistics, each topic's first and last log time from the message indexes of the chunks
that can hold them (no chunk is decompressed). Without a summary (a truncated file, an
unindexed writer), or when asked to verify, counts and spans come from one sequential
pass over the messages with their CRCs checked, so a file cut by a crashing recorder is
reported up to its break and a damaged one is called damaged.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lfdpipe.errors import InputError
from lfdpipe.io.mcapstream import McapStream
from lfdpipe.io.tables import TIME_FACTORS, find_time_column, infer_time_unit
from lfdpipe.sections import CsvColumns

__all__ = ["TopicInfo", "LogInfo", "info_from_mcap", "info_from_mcap_summary", "info_from_path"]


@dataclass
class TopicInfo:
    """One topic of a log."""

    topic: str
    msgtype: str
    encoding: str
    count: int = 0
    start_ns: int = 0
    end_ns: int = 0

    @property
    def is_service(self) -> bool:
        """Whether this is a service's event topic (``ros2 bag info`` lists those apart)."""
        return self.topic.endswith("/_service_event") and "/srv/" in self.msgtype

    @property
    def rate_hz(self) -> float:
        """Mean message rate over the topic's own span (0 for fewer than 2 messages)."""
        span = (self.end_ns - self.start_ns) / 1e9
        return (self.count - 1) / span if self.count > 1 and span > 0 else 0.0


@dataclass
class LogInfo:
    """A log's summary, as ``ros2 bag info`` would print it."""

    path: str
    format: str
    profile: str
    library: str
    topics: list[TopicInfo] = field(default_factory=list)
    truncated: bool = False
    error: str = ""
    #: the read broke inside a complete file (a damaged chunk), not at a recorder's cut
    damaged: bool = False
    #: (topic, read, announced) where the counts differ from the summary's Statistics
    count_mismatches: list[tuple[str, int, int]] = field(default_factory=list)
    #: where the counts come from: "messages" (every one read) or "summary" (the index)
    source: str = "messages"

    @property
    def messages(self) -> int:
        """Total message count."""
        return sum(t.count for t in self.topics)

    @property
    def start_ns(self) -> int:
        """Log time of the first message (0 when empty)."""
        starts = [t.start_ns for t in self.topics if t.count]
        return min(starts) if starts else 0

    @property
    def end_ns(self) -> int:
        """Log time of the last message (0 when empty)."""
        ends = [t.end_ns for t in self.topics if t.count]
        return max(ends) if ends else 0

    @property
    def duration_s(self) -> float:
        """Span from the first to the last message in seconds."""
        return (self.end_ns - self.start_ns) / 1e9

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (for ``--json``)."""
        return {
            "path": self.path,
            "format": self.format,
            "profile": self.profile,
            "library": self.library,
            "truncated": self.truncated and not self.damaged,
            "damaged": self.damaged,
            "error": self.error,
            "source": self.source,
            "count_mismatches": [
                {"topic": t, "read": r, "announced": a} for t, r, a in self.count_mismatches
            ],
            "messages": self.messages,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "duration_s": round(self.duration_s, 6),
            "topics": [
                {
                    "topic": t.topic,
                    "type": t.msgtype,
                    "encoding": t.encoding,
                    "count": t.count,
                    "rate_hz": round(t.rate_hz, 4),
                    "service": t.is_service,
                    "start_ns": t.start_ns,
                    "end_ns": t.end_ns,
                }
                for t in self.topics
            ],
        }


def info_from_mcap(path: Path) -> LogInfo:
    """Summarise an MCAP file.

    Parameters
    ----------
    path : Path
        The ``.mcap`` file.

    Returns
    -------
    LogInfo
        Topics, types, counts and time span; ``truncated`` is set when the file ends
        before its footer (a recorder that crashed): the counts are then those of the
        messages recovered before the break; ``damaged`` when the read broke inside a
        complete file (a bad chunk: ingest refuses it); ``count_mismatches`` where the
        counts differ from the summary's (a duplicated or damaged chunk).

    Raises
    ------
    InputError
        When the file does not start with the MCAP magic or cannot be read at all.
    """
    stream = McapStream(path)
    topics: dict[int, TopicInfo] = {}
    for block in stream.blocks():  # per chunk: each channel's count and time span at once
        order = np.argsort(block.channel_id, kind="stable")
        ids, first, counts = np.unique(
            block.channel_id[order], return_index=True, return_counts=True
        )
        times = block.log_time[order]
        lo, hi = np.minimum.reduceat(times, first), np.maximum.reduceat(times, first)
        for j in np.argsort(order[first]).tolist():  # channels in order of appearance
            cid, n, a, b = int(ids[j]), int(counts[j]), int(lo[j]), int(hi[j])
            t = topics.get(cid)
            if t is None:
                channel = stream.channels[cid]
                sch = stream.schema_of(channel)
                t = topics[cid] = TopicInfo(
                    channel.topic, sch.name if sch else "", channel.message_encoding
                )
                t.start_ns, t.end_ns = a, b
            t.start_ns = min(t.start_ns, a)
            t.end_ns = max(t.end_ns, b)
            t.count += n
    for cid, channel in stream.channels.items():
        if cid not in topics:
            sch = stream.schema_of(channel)
            topics[cid] = TopicInfo(
                channel.topic, sch.name if sch else "", channel.message_encoding
            )
    return LogInfo(
        path=str(path),
        format="mcap",
        profile=stream.profile,
        library=stream.library,
        topics=sorted(topics.values(), key=lambda t: t.topic),
        truncated=stream.truncated,
        error=stream.error,
        damaged=stream.corrupt,
        count_mismatches=stream.count_mismatches(),
    )


def _index_times(f: Any, offset: int) -> list[int]:
    """Log times in the MessageIndex record at ``offset`` (empty when it is not one)."""
    from mcap.data_stream import ReadDataStream
    from mcap.opcode import Opcode
    from mcap.records import MessageIndex

    f.seek(offset)
    head = f.read(9)
    if len(head) != 9 or head[0] != Opcode.MESSAGE_INDEX:
        raise ValueError(f"no message index at {offset}")
    return [int(t) for t, _ in MessageIndex.read(ReadDataStream(f)).records]


def _channel_span(
    f: Any, chunks: list[Any], cid: int, cache: dict[tuple[int, int], list[int]]
) -> tuple[int, int]:
    """Return channel ``cid``'s first and last log time, reading as few indexes as can."""

    def times(i: int) -> list[int]:
        if (i, cid) not in cache:
            cache[i, cid] = _index_times(f, chunks[i].message_index_offsets[cid])
        return cache[i, cid]

    have = [i for i, c in enumerate(chunks) if cid in c.message_index_offsets]
    first, last = None, None
    for i in sorted(have, key=lambda i: chunks[i].message_start_time):
        if first is not None and chunks[i].message_start_time >= first:
            break
        if ts := times(i):
            first = min(ts) if first is None else min(first, min(ts))
    for i in sorted(have, key=lambda i: -chunks[i].message_end_time):
        if last is not None and chunks[i].message_end_time <= last:
            break
        if ts := times(i):
            last = max(ts) if last is None else max(last, max(ts))
    if first is None or last is None:
        raise ValueError(f"channel {cid} has no indexed messages")
    return first, last


def info_from_mcap_summary(path: Path) -> LogInfo | None:
    """Summarise an MCAP file from its summary section; None when it cannot answer.

    It answers when the file has a footer, a summary with Statistics, and chunk indexes
    with message indexes for every channel that has messages; anything else (a truncated
    or unindexed file, an index that does not read) returns None, for the full pass.
    """
    from mcap.reader import make_reader

    try:
        with path.open("rb") as f:
            reader = make_reader(f)
            header = reader.get_header()
            summary = reader.get_summary()
            stats = summary.statistics if summary else None
            if summary is None or stats is None:
                return None
            counts = stats.channel_message_counts
            if sum(counts.values()) != stats.message_count:
                return None
            chunks = [c for c in summary.chunk_indexes if c.message_index_offsets]
            cache: dict[tuple[int, int], list[int]] = {}
            topics: list[TopicInfo] = []
            for cid, channel in summary.channels.items():
                sch = summary.schemas.get(channel.schema_id)
                t = TopicInfo(channel.topic, sch.name if sch else "", channel.message_encoding)
                t.count = int(counts.get(cid, 0))
                if t.count:
                    t.start_ns, t.end_ns = _channel_span(f, chunks, cid, cache)
                topics.append(t)
    except Exception:  # noqa: BLE001 - any summary we cannot use means: read the messages
        return None
    return LogInfo(
        path=str(path),
        format="mcap",
        profile=header.profile,
        library=header.library,
        topics=sorted(topics, key=lambda t: t.topic),
        source="summary",
    )


def _info_from_rosbags(path: Path, fmt: str, paths: list[Path] | None = None) -> LogInfo:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    try:
        store = get_typestore(Stores.ROS2_HUMBLE)
        with AnyReader(paths or [path], default_typestore=store) as reader:
            topics: dict[str, TopicInfo] = {}
            for c in reader.connections:
                topics.setdefault(
                    c.topic, TopicInfo(c.topic, c.msgtype, "cdr" if fmt != "ros1" else "ros1")
                )
            for conn, t, _ in reader.messages():
                ti = topics[conn.topic]
                if ti.count == 0:
                    ti.start_ns = ti.end_ns = t
                ti.start_ns, ti.end_ns = min(ti.start_ns, t), max(ti.end_ns, t)
                ti.count += 1
    except Exception as exc:  # rosbags raises its own reader errors
        raise InputError(f"{path}: cannot read {fmt} log ({exc})") from None
    return LogInfo(str(path), fmt, "", "rosbags", sorted(topics.values(), key=lambda t: t.topic))


def _info_from_rosbag2(path: Path, verify: bool = False) -> LogInfo:
    from lfdpipe.io.sources import read_metadata, rosbag2_read_paths

    storage, files, _ = read_metadata(path)
    info = (
        _info_from_rosbags(path, "rosbag2", rosbag2_read_paths(path))
        if storage != "mcap"
        else _info_from_rosbag2_mcap(path, files, verify)
    )
    info.count_mismatches += _metadata_mismatches(path, info)
    return info


def _metadata_mismatches(path: Path, info: LogInfo) -> list[tuple[str, int, int]]:
    """(topic, read, announced) where a folder's ``metadata.yaml`` counts differ."""
    from lfdpipe.io.sources import rosbag2_topic_counts

    read = {t.topic: t.count for t in info.topics}
    announced = rosbag2_topic_counts(path)
    return [
        (topic, read.get(topic, 0), n)
        for topic, n in sorted(announced.items())
        if read.get(topic, 0) != n and not info.truncated
    ]


def _info_from_rosbag2_mcap(path: Path, files: list[Path], verify: bool) -> LogInfo:
    parts = [_mcap_info(f, verify) for f in files]
    merged: dict[str, TopicInfo] = {}
    for part in parts:
        for t in part.topics:
            m = merged.setdefault(t.topic, TopicInfo(t.topic, t.msgtype, t.encoding))
            if t.count:
                m.start_ns = t.start_ns if not m.count else min(m.start_ns, t.start_ns)
                m.end_ns = max(m.end_ns, t.end_ns)
                m.count += t.count
    info = LogInfo(str(path), "rosbag2 (mcap)", "ros2", parts[0].library if parts else "")
    info.topics = sorted(merged.values(), key=lambda t: t.topic)
    info.truncated = any(p.truncated for p in parts)
    info.error = "; ".join(p.error for p in parts if p.error)
    info.source = "summary" if parts and all(p.source == "summary" for p in parts) else "messages"
    return info


def _mcap_info(path: Path, verify: bool) -> LogInfo:
    return (None if verify else info_from_mcap_summary(path)) or info_from_mcap(path)


def _info_from_table(path: Path, time_col: str | None = None, time_factor: float = 1e9) -> LogInfo:
    import pandas as pd

    try:
        df = pd.read_parquet(path) if path.suffix.lower() == ".parquet" else pd.read_csv(path)
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: cannot read table ({exc})") from None
    fmt = path.suffix.lower().lstrip(".")
    ti = TopicInfo("(table)", f"{len(df.columns)} columns: {', '.join(map(str, df.columns))}", fmt)
    ti.count = len(df)
    error = ""
    if time_col is None:
        try:
            time_col = find_time_column(df, str(path))
            rows = pd.to_numeric(df[time_col], errors="coerce").to_numpy(dtype=float)
            where = f"{path}: time column {time_col!r}"
            unit = infer_time_unit(rows, where)[0] if len(df) > 1 else "s"
            time_factor = TIME_FACTORS[unit]
        except InputError as exc:
            error = str(exc).removeprefix(f"{path}: ")
    elif time_col not in df.columns:
        raise InputError(f"{path}: no time column {time_col!r} (the config's [ingest.csv] time)")
    if time_col is not None and len(df):
        t = pd.to_numeric(df[time_col], errors="coerce")
        ti.start_ns, ti.end_ns = int(t.min() * time_factor), int(t.max() * time_factor)
    info = LogInfo(str(path), fmt, "", "", [ti])
    info.error = error
    return info


def _info_from_lerobot(path: Path) -> LogInfo:
    """Summarise a LeRobot dataset: a topic per feature, with the columns ingest maps."""
    from lfdpipe.io.lerobot import INDEX_FEATURES, dataset_episodes, dataset_info, flat_columns

    info = dataset_info(path)
    episodes = dataset_episodes(path)
    frames = int(info.get("total_frames", 0))
    out = LogInfo(
        str(path), f"lerobot {info['codebase_version']}",
        f"{len(episodes)} episodes at {info['fps']} fps", str(info.get("robot_type") or ""),
    )  # fmt: skip
    for key, feature in info["features"].items():
        if key in INDEX_FEATURES:
            continue
        cols = flat_columns(key, feature)
        shown = ", ".join(cols) if cols else "not read (not a numeric vector)"
        ti = TopicInfo(key, f"{feature.get('dtype')} {feature.get('shape')}: {shown}", "lerobot")
        ti.count = frames
        ti.end_ns = round(frames / float(info["fps"]) * 1e9)  # the episodes' recorded time
        out.topics.append(ti)
    return out


def info_from_path(path: Path, csv: CsvColumns | None = None, verify: bool = False) -> LogInfo:
    """Summarise any log lfdpipe reads: MCAP, rosbag2, ROS 1 bag, CSV/Parquet, LeRobot.

    A table's time column is ``csv.time`` (a config's ``[ingest.csv]``) when given,
    else the one :func:`~lfdpipe.io.tables.find_time_column` finds, in the unit its
    rows' period gives (:func:`~lfdpipe.io.tables.infer_time_unit`). An MCAP file is
    answered from its summary section when it has a usable one, unless ``verify`` (read
    every message).

    Raises
    ------
    InputError
        When the path does not exist or is not a log of a supported format.
    """
    from lfdpipe.io.sources import log_kind

    if not path.exists():
        raise InputError(f"{path}: no such file or folder")
    kind = log_kind(path)
    if kind == "mcap":
        return _mcap_info(path, verify)
    if kind == "rosbag2":
        return _info_from_rosbag2(path, verify)
    if kind == "ros1":
        return _info_from_rosbags(path, "ros1")
    if kind == "lerobot":
        return _info_from_lerobot(path)
    if kind == "table":
        if csv is None:
            return _info_from_table(path)
        return _info_from_table(path, csv.time, TIME_FACTORS[csv.time_unit])
    if path.is_dir():
        raise InputError(
            f"{path}: not a log (a folder without metadata.yaml or LeRobot's meta/info.json)"
        )
    raise InputError(
        f"{path}: not a log (expected .mcap, a rosbag2 folder, a ROS 1 .bag, .csv or .parquet)"
    )
