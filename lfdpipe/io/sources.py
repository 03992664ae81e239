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

from lfdpipe.errors import InputError
from lfdpipe.io.cdr_bulk import RawCdr, standard_layout
from lfdpipe.io.mcapstream import MCAP_MAGIC, McapStream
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


def _mcap_iter(src: Source, files: list[Path]) -> Callable[[set[str]], Iterator[Any]]:
    def run(topics: set[str]) -> Iterator[tuple[str, str, int, Any]]:
        last: dict[str, tuple[int, bytes]] = {}
        for f in files:
            stream = McapStream(f)
            decoders: dict[int, Any] = {}
            for channel, message in stream.messages():
                src.n_messages += 1
                src.topic_counts[channel.topic] = src.topic_counts.get(channel.topic, 0) + 1
                if channel.topic not in topics:
                    continue
                if _is_repeat(src, last, channel.topic, message.log_time, message.data):
                    continue
                entry = decoders.get(channel.id)
                if entry is None:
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
                    entry = decoders[channel.id] = (dec, msgtype, channel.message_encoding, raw)
                dec, msgtype, enc, raw = entry
                if dec is None:
                    continue
                if raw:  # decoded with its channel's others, in bulk
                    data = bytes(message.data)
                    yield channel.topic, msgtype, int(message.log_time), RawCdr(data, dec)
                    continue
                try:
                    msg = dec(message.data)
                except Exception as exc:  # a corrupt message: report it, keep reading
                    src.warnings.append(
                        f"{f}: topic {channel.topic}: undecodable message at "
                        f"{message.log_time} ns ({type(exc).__name__})"
                    )
                    continue
                if enc == "json":
                    msg = _attrs(msg)
                yield channel.topic, msgtype, int(message.log_time), msg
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
                except Exception as exc:
                    src.warnings.append(
                        f"{src.path}: topic {conn.topic}: undecodable message ({exc})"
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
