"""Bulk CDR decoding: a channel's payloads to columns with numpy, no object per message.

The per-message path decodes each payload into a Python object (mcap-ros2-support) and
flattens it (:mod:`lfdpipe.io.signals`); for the message types the tasks read at volume
this module reads a batch of payloads at once. Every payload gets a cursor; a field is
read for all of them in one gather (``buf[start + cursor + arange(size)]`` viewed as the
field's dtype), with XCDR1 alignment relative to each payload's body, strings and
sequences through their length prefixes. The columns are those the flatteners write,
in their order, with the same values (tested cell by cell against the per-message path
on every sample log).

Only little-endian plain CDR (encapsulation ``00 01``) is read in bulk; a batch with any
other encapsulation, or a payload shorter than its fields, raises :class:`BulkError` and
the caller decodes that batch message by message.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
import numpy.typing as npt

from lfdpipe.io.signals import SonarGeometry

__all__ = ["BULK_TYPES", "BulkError", "RawCdr", "decode_bulk", "standard_layout"]

Cols = dict[str, Any]


class BulkError(ValueError):
    """A batch the bulk reader does not read (the caller falls back per message)."""


@dataclass(frozen=True)
class RawCdr:
    """A message left undecoded for the bulk reader, with its channel's decoder."""

    data: bytes
    decode: Callable[[bytes], Any]


@lru_cache(maxsize=64)
def standard_layout(name: str, definition: str) -> bool:
    """Whether a schema's definition has the standard ROS 2 layout of its type.

    A log may carry a custom message under a standard name; only the standard layout
    (every nested type's fields as in rosbags' ROS 2 type store) is read in bulk.
    """
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    if name not in BULK_TYPES:
        return False
    try:
        types = get_types_from_msg(definition, name)
    except Exception:  # noqa: BLE001 - an unparsable schema is the per-message path's to report
        return False
    std = get_typestore(Stores.ROS2_HUMBLE).fielddefs
    return all(std.get(k) == v for k, v in types.items())


class _Cursor:
    """Read the same field of many CDR payloads at once."""

    def __init__(self, payloads: list[bytes]) -> None:
        lens = np.fromiter(map(len, payloads), dtype=np.int64, count=len(payloads))
        self.buf = np.frombuffer(b"".join(payloads), dtype=np.uint8)
        first = np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.int64)
        if np.any(lens < 4) or np.any(self.buf[first + 1] != 1) or np.any(self.buf[first]):
            raise BulkError("not little-endian plain CDR")
        self.body = first + 4  # alignment is relative to the body, after encapsulation
        self.end = first + lens
        self.pos = np.zeros(len(payloads), dtype=np.int64)

    def _gather(self, size: int) -> npt.NDArray[np.uint8]:
        at = self.body + self.pos
        if np.any(at + size > self.end):
            raise BulkError("payload shorter than its fields")
        out: npt.NDArray[np.uint8] = self.buf[at[:, None] + np.arange(size)]
        self.pos += size
        return out

    def take(self, dtype: type, count: int = 1) -> np.ndarray:
        """Return ``count`` values of ``dtype`` per payload, shape (n, count)."""
        size = np.dtype(dtype).itemsize
        self.pos = -(-self.pos // size) * size
        return self._gather(size * count).view(np.dtype(dtype).newbyteorder("<"))

    def string(self) -> list[str]:
        """Return one string per payload (length prefix with its NUL, then the bytes)."""
        n = self.take(np.uint32)[:, 0].astype(np.int64)
        at = self.body + self.pos
        if np.any(n < 1) or np.any(at + n > self.end):
            raise BulkError("bad string length")
        raw = self.buf.tobytes()
        seen: dict[bytes, str] = {}
        out = []
        for a, k in zip(at.tolist(), n.tolist(), strict=True):
            b = raw[a : a + k - 1]
            s = seen.get(b)
            if s is None:
                s = seen[b] = b.decode()
            out.append(s)
        self.pos += n
        return out

    def sequence(self, dtype: type, width: int) -> tuple[np.ndarray, np.ndarray]:
        """Return (count per payload, the elements (total, width)) of a primitive sequence."""
        counts = self.take(np.uint32)[:, 0].astype(np.int64)
        size = np.dtype(dtype).itemsize
        self.pos = -(-self.pos // size) * size
        nbytes = counts * size * width
        at = self.body + self.pos
        if np.any(at + nbytes > self.end):
            raise BulkError("sequence longer than its payload")
        total = int(nbytes.sum())
        starts = np.repeat(at - np.concatenate([[0], np.cumsum(nbytes)[:-1]]), nbytes)
        idx = starts + np.arange(total)
        flat = self.buf[idx].view(np.dtype(dtype).newbyteorder("<")).reshape(-1, width)
        self.pos += nbytes
        return counts, flat


def _header(c: _Cursor, t: np.ndarray) -> Cols:
    sec = c.take(np.int32)[:, 0].astype(np.int64)
    nsec = c.take(np.uint32)[:, 0].astype(np.int64)
    return {"t_ns": t, "t_header_ns": sec * 1_000_000_000 + nsec, "frame_id": c.string()}


def _put(cols: Cols, prefix: str, values: np.ndarray, axes: str) -> None:
    for i, a in enumerate(axes):
        cols[f"{prefix}.{a}"] = values[:, i].astype(np.float64)


def _pose(cols: Cols, c: _Cursor, prefix: str) -> None:
    p = c.take(np.float64, 3)
    q = c.take(np.float64, 4)  # x, y, z, w on the wire; wxyz columns
    _put(cols, f"{prefix}.position", p, "xyz")
    _put(cols, f"{prefix}.orientation", q[:, [3, 0, 1, 2]], "wxyz")


def _pose_stamped(c: _Cursor, t: np.ndarray, _: SonarGeometry | None) -> Cols:
    cols = _header(c, t)
    _pose(cols, c, "pose")
    return cols


def _twist(c: _Cursor, t: np.ndarray, _: SonarGeometry | None) -> Cols:
    cols: Cols = {"t_ns": t, "t_header_ns": t, "frame_id": [""] * len(t)}
    _put(cols, "linear", c.take(np.float64, 3), "xyz")
    _put(cols, "angular", c.take(np.float64, 3), "xyz")
    return cols


def _odometry(c: _Cursor, t: np.ndarray, _: SonarGeometry | None) -> Cols:
    cols = _header(c, t)
    cols["child_frame_id"] = c.string()
    _pose(cols, c, "pose")
    c.take(np.float64, 36)  # pose covariance
    _put(cols, "twist.linear", c.take(np.float64, 3), "xyz")
    _put(cols, "twist.angular", c.take(np.float64, 3), "xyz")
    return cols


def _point_cloud(c: _Cursor, t: np.ndarray, geo: SonarGeometry | None) -> Cols:
    head = _header(c, t)
    counts, pts = c.sequence(np.float32, 3)  # the channels that follow are not read
    xs, ys = pts[:, 0].astype(np.float64), pts[:, 1].astype(np.float64)
    scan = np.repeat(np.arange(len(t)), counts)
    if geo is None:
        first = np.concatenate([[0], np.cumsum(counts)[:-1]])
        return {
            "t_ns": np.repeat(t, counts),
            "t_header_ns": np.repeat(head["t_header_ns"], counts),
            "frame_id": np.repeat(np.array(head["frame_id"], dtype=object), counts).tolist(),
            "point_index": np.arange(len(xs)) - np.repeat(first, counts),
            "x_m": xs,
            "y_m": ys,
        }
    sa = geo.arrays[4]
    n = sa.size
    rng, px, py = geo.echoes(xs, ys, scan, len(t))  # as the per-message flattener
    m = len(t)
    return {
        "t_ns": np.repeat(t, n),
        "t_header_ns": np.repeat(head["t_header_ns"], n),
        "frame_id": np.repeat(np.array(head["frame_id"], dtype=object), n).tolist(),
        "sensor_index": np.tile(np.arange(n, dtype=np.int64), m),
        "angle_rad": np.tile(sa, m),
        "range_m": rng.ravel(),
        "valid": ~np.isnan(rng.ravel()),
        "x_m": px.ravel(),
        "y_m": py.ravel(),
    }


BulkDecoder = Callable[[_Cursor, np.ndarray, "SonarGeometry | None"], Cols]

#: message types read in bulk, and their readers
BULK_TYPES: dict[str, BulkDecoder] = {
    "geometry_msgs/msg/PoseStamped": _pose_stamped,
    "geometry_msgs/msg/Twist": _twist,
    "nav_msgs/msg/Odometry": _odometry,
    "sensor_msgs/msg/PointCloud": _point_cloud,
}


def decode_bulk(
    msgtype: str, payloads: list[bytes], log_ns: list[int], geo: SonarGeometry | None
) -> Cols:
    """Return the flattened columns of a batch of CDR payloads of one type.

    Raises
    ------
    BulkError
        When a payload is not little-endian plain CDR or is shorter than its fields.
    """
    t = np.asarray(log_ns, dtype=np.int64)
    return BULK_TYPES[msgtype](_Cursor(payloads), t, geo)
