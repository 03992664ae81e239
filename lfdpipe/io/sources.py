"""Message sources: one interface over MCAP files, rosbag2 folders and ROS 1 bags.

A source yields ``(topic, msgtype, log_time_ns, message)`` for the topics asked for,
decoding each channel with the definition the log itself carries. An undecodable
channel is reported in :attr:`Source.warnings` and skipped; the others are read.

- ``.mcap`` (ROS 2 profile with ``ros2msg`` schemas, or ``json`` messages): read with
  the sequential reader of :mod:`lfdpipe.io.mcapstream`, so truncated files yield
  everything before the break.
- rosbag2 folder (``metadata.yaml``): with MCAP storage its split files are read as
  above, in the order ``metadata.yaml`` lists them, and the message count is checked
  against ``metadata.yaml`` (rosbags' folder reader was seen to yield 0 messages from a
  version-4 folder whose MCAP held 20); with sqlite3 storage, through rosbags, one
  ``.db3`` file at a time: the database's own topics table is the truth (rosbags' folder
  reader skips a topic whose QoS text in ``metadata.yaml`` differs from the database's,
  and reads 0 of its messages; rosbag2's own test bags do this).
- ROS 1 ``.bag``: through rosbags, which parses the definitions stored in the bag.

JSON messages decode to nested dicts, exposed with attribute access so the same
flatteners serve a JSON ``geometry_msgs/msg/PoseStamped`` and a CDR one.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lfdpipe.errors import InputError
from lfdpipe.io.cdr_bulk import RawCdr, standard_layout
from lfdpipe.io.mcapstream import MCAP_MAGIC, McapStream, MessageBlock
from lfdpipe.io.ros2read import decoder_for

__all__ = [
    "Source", "open_source", "is_log", "AttrDict", "log_kind", "read_metadata",
    "rosbag2_expected_count", "rosbag2_read_paths", "rosbag2_topic_counts",
]  # fmt: skip

ROS1_MAGIC = b"#ROSBAG V2.0\n"


class AttrDict(dict[str, Any]):
    """A dict whose keys read as attributes (for JSON-encoded messages)."""

    def __getattr__(self, name: str) -> Any:
        try:
            return self[name]
        except KeyError:
            raise AttributeError(name) from None


def _attrs(obj: Any) -> Any:
    if isinstance(obj, dict):
        return AttrDict({k: _attrs(v) for k, v in obj.items()})
    if isinstance(obj, list):
        return [_attrs(v) for v in obj]
    return obj


def log_kind(path: Path) -> str:
    """Classify a path: ``mcap``, ``rosbag2``, ``ros1``, ``table``, ``lerobot`` or ``""``."""
    if path.is_dir():
        if (path / "meta" / "info.json").is_file():
            return "lerobot"
        return "rosbag2" if (path / "metadata.yaml").is_file() else ""
    suffix = path.suffix.lower()
    if suffix in (".csv", ".parquet"):
        return "table"
    try:
        with path.open("rb") as f:
            head = f.read(16)
    except OSError:
        return ""
    if head.startswith(MCAP_MAGIC) or suffix == ".mcap":
        return "mcap"
    if head.startswith(ROS1_MAGIC) or suffix == ".bag":
        return "ros1"
    return ""


def is_log(path: Path) -> bool:
    """Whether ``path`` looks like a log lfdpipe reads."""
    return bool(log_kind(path))


@dataclass
class Source:
    """Messages of one episode (one log file or rosbag2 folder)."""

    path: Path
    kind: str
    warnings: list[str] = field(default_factory=list)
    error: str = ""
    n_messages: int = 0
    #: messages in the log per topic (read, or counted by the storage for topics not asked for)
    topic_counts: dict[str, int] = field(default_factory=dict)
    #: message types an MCAP source yields undecoded (:class:`RawCdr`) for bulk decoding
    raw_types: frozenset[str] = frozenset()
    duplicates: dict[str, int] = field(default_factory=dict)
    _iter: Callable[[set[str]], Iterator[tuple[str, str, int, Any]]] | None = None

    @property
    def truncated(self) -> bool:
        """Whether reading stopped before the end of the log."""
        return bool(self.error)

    def messages(self, topics: set[str]) -> Iterator[tuple[str, str, int, Any]]:
        """Yield ``(topic, msgtype, log_time_ns, message)`` for ``topics``, in file order."""
        if self._iter is None:  # pragma: no cover - constructed by open_source only
            return iter(())
        return self._iter(topics)


def _is_repeat(
    src: Source, last: dict[str, tuple[int, bytes]], topic: str, t: int, data: bytes
) -> bool:
    """Whether this message repeats the previous one of its topic (same time, same bytes).

    Counted in ``src.duplicates``; repeats that are not adjacent are caught later, when
    an out-of-order signal is sorted.
    """
    prev = last.get(topic)
    if prev is not None and prev[0] == t and prev[1] == data:
        src.duplicates[topic] = src.duplicates.get(topic, 0) + 1
        return True
    last[topic] = (t, bytes(data))
    return False


def _drop_repeats(
    src: Source, last: dict[str, tuple[int, bytes]], topic: str, part: MessageBlock
) -> MessageBlock:
    """Return ``part`` (one topic's messages of a chunk) without :func:`_is_repeat`'s repeats.

    Only a message logged at the same time as the one before it is compared byte for byte.
    """
    t = part.log_time
    prev = last.get(topic)
    same = np.zeros(len(part), dtype=bool)
    same[1:] = t[1:] == t[:-1]
    same[0] = prev is not None and prev[0] == int(t[0])
    repeat = np.zeros(len(part), dtype=bool)
    for i in np.flatnonzero(same).tolist():
        before = part.payload(i - 1) if i else prev[1]  # type: ignore[index]
        repeat[i] = part.payload(i) == before
    last[topic] = (int(t[-1]), part.payload(len(part) - 1))
    n = int(repeat.sum())
    if not n:
        return part
    src.duplicates[topic] = src.duplicates.get(topic, 0) + n
    return part.take(np.flatnonzero(~repeat))


# a channel's decoder, message type, encoding and whether its payloads go to the bulk reader
_Entry = tuple[Any, str, str, bool]


def _channel_entry(src: Source, stream: McapStream, f: Path, channel: Any) -> _Entry:
    schema = stream.schema_of(channel)
    msgtype = schema.name if schema else ""
    try:
        dec = decoder_for(schema, channel, str(f))
    except InputError as exc:
        src.warnings.append(f"{exc}; channel skipped")
        dec = None
    raw = (
        dec is not None
        and msgtype in src.raw_types
        and channel.message_encoding == "cdr"
        and schema is not None
        and standard_layout(msgtype, schema.data.decode(errors="replace"))
    )
    return dec, msgtype, channel.message_encoding, raw


class _Entries(dict[int, _Entry]):
    """Each channel's entry, made when its first message comes (and warned about once)."""

    def __init__(self, src: Source, stream: McapStream, f: Path) -> None:
        super().__init__()
        self.src, self.stream, self.f = src, stream, f

    def __missing__(self, cid: int) -> _Entry:
        e = self[cid] = _channel_entry(self.src, self.stream, self.f, self.stream.channels[cid])
        return e


def _mcap_iter(src: Source, files: list[Path]) -> Callable[[set[str]], Iterator[Any]]:
    def run(topics: set[str]) -> Iterator[tuple[str, str, Any, Any]]:
        last: dict[str, tuple[int, bytes]] = {}
        for f in files:
            stream = McapStream(f)
            entries = _Entries(src, stream, f)
            for block in stream.blocks():
                yield from _block_messages(src, stream, f, block, topics, entries, last)
            if stream.corrupt:
                raise InputError(
                    f"{f}: corrupt log: {stream.error}; refusing damaged data "
                    "(--keep-going skips this file)"
                )
            if stream.error:
                src.error = f"{f}: {stream.error}"
                return
            for topic, got, want in stream.count_mismatches():
                src.warnings.append(
                    f"{f}: topic {topic}: read {got} messages, the MCAP summary announces "
                    f"{want} ({got - want:+d}): damaged or duplicated data"
                )

    return run


def _block_messages(
    src: Source,
    stream: McapStream,
    f: Path,
    block: MessageBlock,
    topics: set[str],
    entries: _Entries,
    last: dict[str, tuple[int, bytes]],
) -> Iterator[tuple[str, str, Any, Any]]:
    """Yield one chunk's messages of ``topics``, topic by topic, each topic in file order.

    A topic on one channel whose type is read in bulk comes out as one :class:`RawCdr`
    (its log times as an array); every other message is decoded here, one by one.
    """
    src.n_messages += len(block)
    ids, first, inverse, counts = np.unique(
        block.channel_id, return_index=True, return_inverse=True, return_counts=True
    )
    wanted: dict[str, list[int]] = {}  # topic -> its channels' places in ids
    for j in np.argsort(first, kind="stable").tolist():  # topics in order of appearance
        topic = stream.channels[int(ids[j])].topic
        src.topic_counts[topic] = src.topic_counts.get(topic, 0) + int(counts[j])
        if topic in topics:
            wanted.setdefault(topic, []).append(j)
    for topic, js in wanted.items():
        part = _drop_repeats(src, last, topic, block.take(np.flatnonzero(np.isin(inverse, js))))
        if not len(part):
            continue
        if len(js) == 1:
            dec, msgtype, _, raw = entries[int(ids[js[0]])]
            if dec is None:
                continue
            if raw and int(part.log_time.max()) < 1 << 63:  # decoded in bulk, as a whole
                times = part.log_time.astype(np.int64)
                yield topic, msgtype, times, RawCdr(part.data, part.start, part.stop, times, dec)
                continue
        times_ = part.log_time.tolist()
        for i, cid in enumerate(part.channel_id.tolist()):
            dec, msgtype, enc, _ = entries[cid]
            if dec is None:
                continue
            try:
                msg = dec(part.payload(i))
            except Exception:  # a corrupt message: report it, keep reading
                n = len(part.payload(i))
                src.warnings.append(
                    f"{f}: topic {topic}: undecodable message at {times_[i]} ns (its {n} "
                    f"bytes of {enc} do not parse as {msgtype})"
                )
                continue
            if enc == "json":
                msg = _attrs(msg)
            yield topic, msgtype, int(times_[i]), msg


def _rosbags_iter(src: Source, paths: list[Path]) -> Callable[[set[str]], Iterator[Any]]:
    def run(topics: set[str]) -> Iterator[tuple[str, str, int, Any]]:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        try:
            reader = AnyReader(paths, default_typestore=get_typestore(Stores.ROS2_HUMBLE))
            reader.open()
        except Exception as exc:  # rosbags raises its own reader errors
            raise InputError(f"{src.path}: cannot read log ({exc})") from None
        try:
            conns = [c for c in reader.connections if c.topic in topics]
            last: dict[str, tuple[int, bytes]] = {}
            # rosbags reads every connection for an empty list: none wanted, none read
            for conn, t, raw in reader.messages(connections=conns) if conns else ():
                src.n_messages += 1
                src.topic_counts[conn.topic] = src.topic_counts.get(conn.topic, 0) + 1
                if _is_repeat(src, last, conn.topic, t, raw):
                    continue
                try:
                    msg = reader.deserialize(raw, conn.msgtype)
                except Exception:
                    src.warnings.append(
                        f"{src.path}: topic {conn.topic}: undecodable message at {t} ns (its "
                        f"{len(raw)} bytes do not parse as {conn.msgtype})"
                    )
                    continue
                yield conn.topic, conn.msgtype, int(t), msg
            for c in reader.connections:
                if c.topic not in topics:
                    src.n_messages += c.msgcount
                    src.topic_counts[c.topic] = src.topic_counts.get(c.topic, 0) + c.msgcount
        finally:
            reader.close()

    return run


def _bag_info(folder: Path) -> dict[str, Any]:
    """Return the ``rosbag2_bagfile_information`` table of a folder's ``metadata.yaml``."""
    from ruamel.yaml import YAML

    try:
        info: dict[str, Any] = YAML(typ="safe").load((folder / "metadata.yaml").read_text())[
            "rosbag2_bagfile_information"
        ]
    except Exception as exc:
        raise InputError(f"{folder}/metadata.yaml: not a rosbag2 metadata file ({exc})") from None
    return info


def read_metadata(folder: Path) -> tuple[str, list[Path], int]:
    """Return a rosbag2 folder's storage, its files and the message count it announces."""
    info = _bag_info(folder)
    try:
        storage = str(info.get("storage_identifier", ""))
        files = [folder / p for p in info.get("relative_file_paths", [])]
        count = int(info.get("message_count", 0))
    except Exception as exc:
        raise InputError(f"{folder}/metadata.yaml: not a rosbag2 metadata file ({exc})") from None
    return storage, files, count


def open_source(path: Path) -> Source:
    """Open a log for reading.

    Raises
    ------
    InputError
        When the path is not a log lfdpipe reads (naming the path and what was expected).
    """
    kind = log_kind(path)
    src = Source(path, kind)
    if kind == "mcap":
        McapStream(path)  # checks the magic bytes now, with a clear error
        src._iter = _mcap_iter(src, [path])
    elif kind == "rosbag2":
        storage, files, _ = read_metadata(path)
        missing = [f for f in files if not f.exists()]
        if missing:
            raise InputError(f"{path}: metadata.yaml lists {missing[0].name}, which is missing")
        if storage == "mcap":
            src._iter = _mcap_iter(src, files)
        else:
            src._iter = _rosbags_iter(src, rosbag2_read_paths(path))
    elif kind == "ros1":
        with path.open("rb") as f:
            if not f.read(len(ROS1_MAGIC)) == ROS1_MAGIC:
                raise InputError(f"{path}: not a ROS 1 bag (expected '#ROSBAG V2.0')")
        src._iter = _rosbags_iter(src, [path])
    else:
        raise InputError(
            f"{path}: not a log (expected .mcap, a rosbag2 folder, a ROS 1 .bag, .csv or .parquet)"
        )
    return src


def rosbag2_read_paths(folder: Path) -> list[Path]:
    """Return what rosbags should open for a sqlite3 rosbag2 folder.

    Its uncompressed ``.db3`` files, each opened as a database of its own (the topics in
    the database, whatever QoS text ``metadata.yaml`` holds); the folder itself when its
    files are compressed (rosbags' folder reader decompresses them).
    """
    _, files, _ = read_metadata(folder)
    info = _bag_info(folder)
    compressed = str(info.get("compression_mode", "") or "").lower() not in ("", "none")
    if files and not compressed and all(f.suffix == ".db3" for f in files):
        return files
    return [folder]


def rosbag2_topic_counts(folder: Path) -> dict[str, int]:
    """Message count per topic that a rosbag2 folder's ``metadata.yaml`` announces."""
    info = _bag_info(folder)
    counts: dict[str, int] = {}
    for t in info.get("topics_with_message_count") or []:
        name = str(t["topic_metadata"]["name"])
        counts[name] = counts.get(name, 0) + int(t.get("message_count", 0))
    return counts


def rosbag2_expected_count(path: Path) -> int:
    """Message count that a rosbag2 folder's ``metadata.yaml`` announces."""
    return read_metadata(path)[2]
