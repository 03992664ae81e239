"""Writing ROS 2 MCAP logs as ``ros2 bag record`` does: CDR messages, ``ros2msg`` schemas.

Message definitions come from the rosbags type store (never hand-written), messages
are serialized with rosbags' CDR serializer and written with the ``mcap`` writer, and
every channel carries the ``offered_qos_profiles`` metadata real rosbag2 files carry
(transient-local durability for latched topics such as ``/tf_static``).
"""

from __future__ import annotations

from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from mcap.writer import CompressionType, Writer
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

__all__ = ["Ros2McapWriter", "message_from_dict", "typestore_for"]

_NUMPY_OF_ROS = {
    "bool": np.bool_,
    "byte": np.uint8,
    "char": np.uint8,
    "int8": np.int8,
    "uint8": np.uint8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
    "float32": np.float32,
    "float64": np.float64,
}

_QOS_TEMPLATE = (
    "- history: 3\n  depth: 0\n  reliability: 1\n  durability: {durability}\n"
    "  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n"
    "  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n"
    "  liveliness: 1\n  liveliness_lease_duration:\n    sec: 2147483647\n"
    "    nsec: 4294967295\n  avoid_ros_namespace_conventions: false"
)

_STORES = {"humble": Stores.ROS2_HUMBLE, "jazzy": Stores.ROS2_JAZZY}


def typestore_for(distro: str) -> Typestore:
    """Return the rosbags type store of a ROS 2 distribution (``humble``, ``jazzy``)."""
    return get_typestore(_STORES[distro])


def message_from_dict(ts: Typestore, typename: str, data: dict[str, Any]) -> Any:
    """Build a rosbags message object of ``typename`` from nested plain data.

    Missing fields take ROS defaults (zero, empty string, empty sequence, zero array).
    """
    _, fields = ts.fielddefs[typename]
    kwargs: dict[str, Any] = {}
    for name, (kind, spec) in fields:
        kwargs[name] = _value(ts, kind.value, spec, data.get(name))
    return ts.types[typename](**kwargs)


def _value(ts: Typestore, kind: int, spec: Any, value: Any) -> Any:
    # Nodetype: 1 BASE, 2 NAME, 3 ARRAY (fixed), 4 SEQUENCE
    if kind == 1:
        base = spec[0]
        if base == "string":
            return "" if value is None else str(value)
        if base == "bool":
            return bool(value)
        if base.startswith("float"):
            return 0.0 if value is None else float(value)
        return 0 if value is None else int(value)
    if kind == 2:
        return message_from_dict(ts, spec, value or {})
    (sub_kind, sub_spec), length = spec
    sub = sub_kind.value
    if sub == 1 and sub_spec[0] in _NUMPY_OF_ROS:
        arr: Any = np.asarray([] if value is None else value, dtype=_NUMPY_OF_ROS[sub_spec[0]])
        if kind == 3 and arr.size == 0:
            arr = np.zeros(length, dtype=_NUMPY_OF_ROS[sub_spec[0]])
        return arr
    items = [] if value is None else list(value)
    return [_value(ts, sub, sub_spec, v) for v in items]


class Ros2McapWriter:
    """An MCAP file in the ROS 2 profile.

    Parameters
    ----------
    path : Path
        Output file (written in place; callers write to a temporary name and rename).
    distro : str
        ROS 2 distribution whose message definitions are embedded.
    chunk_size : int
        Uncompressed chunk size in bytes.
    """

    def __init__(self, path: Path, distro: str = "humble", chunk_size: int = 1 << 20) -> None:
        self.ts = typestore_for(distro)
        self._f = path.open("wb")
        self._w = Writer(self._f, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._w.start(profile="ros2", library="lfdpipe synth (rosbags typestore + mcap)")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[str, int] = {}

    def _channel(self, topic: str, typename: str, latched: bool) -> int:
        cid = self._channels.get(topic)
        if cid is not None:
            return cid
        sid = self._schemas.get(typename)
        if sid is None:
            text, _ = self.ts.generate_msgdef(typename, ros_version=2)
            sid = self._w.register_schema(typename, "ros2msg", text.encode())
            self._schemas[typename] = sid
        qos = _QOS_TEMPLATE.format(durability=1 if latched else 2)
        cid = self._w.register_channel(topic, "cdr", sid, metadata={"offered_qos_profiles": qos})
        self._channels[topic] = cid
        return cid

    def write(
        self,
        topic: str,
        typename: str,
        data: dict[str, Any],
        log_time_ns: int,
        *,
        latched: bool = False,
    ) -> None:
        """Serialize ``data`` as ``typename`` and append it to ``topic`` at ``log_time_ns``."""
        msg = message_from_dict(self.ts, typename, data)
        self.write_message(topic, typename, msg, log_time_ns, latched=latched)

    def write_message(
        self, topic: str, typename: str, msg: Any, log_time_ns: int, *, latched: bool = False
    ) -> None:
        """Append a message object of the type store (``self.ts.types[typename]``)."""
        cid = self._channel(topic, typename, latched)
        raw = bytes(self.ts.serialize_cdr(msg, typename))
        seq = self._seq.get(topic, 0)
        self._seq[topic] = seq + 1
        self._w.add_message(
            cid, log_time=log_time_ns, publish_time=log_time_ns, data=raw, sequence=seq
        )

    def close(self) -> None:
        """Write the summary and footer and close the file."""
        self._w.finish()  # type: ignore[no-untyped-call]
        self._f.close()

    def __enter__(self) -> Ros2McapWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self._f.close()
