"""Bulk CDR decoding: a channel's payloads to columns with numpy, no object per message.

The per-message path decodes each payload into a Python object (mcap-ros2-support) and
flattens it (:mod:`lfdpipe.io.signals`); for every message type the tasks read
(:data:`BULK_TYPES`) this module reads one channel's payloads of a chunk at once,
straight from the chunk's bytes (:class:`RawCdr`: offsets, no copy). Every payload gets
a cursor; a field is read for all of them in one gather (``buf[body + cursor +
arange(size)]`` viewed as the field's dtype), with XCDR1 alignment relative to each
payload's body, strings and sequences through their length prefixes, sequences of
structures (TFMessage's transforms) one element index at a time. The columns are those
the flatteners write, in their order, with the same values (tested cell by cell against
the per-message path on every sample log and on a log of every type's edge cases).

Only little-endian plain CDR (encapsulation ``00 01``) is read in bulk; a batch with any
other encapsulation, a payload shorter than its fields, a string that is not UTF-8 or
joint names that differ between messages raises :class:`BulkError`, and the caller
decodes that batch message by message.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa

from lfdpipe.io.signals import SONAR_RING, IngestContext, SonarGeometry

__all__ = ["BULK_TYPES", "BulkError", "RawCdr", "decode_bulk", "standard_layout"]

Cols = dict[str, Any]


class BulkError(ValueError):
    """A batch the bulk reader does not read (the caller falls back per message)."""


@dataclass(frozen=True)
class RawCdr:
    """Undecoded CDR payloads of one channel, for the bulk reader, with its decoder.

    Payload ``i`` is ``data[start[i]:stop[i]]`` (a chunk's records, not copied), logged at
    ``log_ns[i]``; ``decode`` is the channel's per-message decoder, for the fallback.
    """

    data: bytes
    start: npt.NDArray[np.int64]
    stop: npt.NDArray[np.int64]
    log_ns: npt.NDArray[np.int64]
    decode: Callable[[bytes], Any]

    @classmethod
    def of(cls, payloads: list[bytes], log_ns: list[int], decode: Callable[[bytes], Any]) -> RawCdr:
        """Return the payloads of a list, joined into one buffer."""
        lens = np.fromiter(map(len, payloads), dtype=np.int64, count=len(payloads))
        stop = np.cumsum(lens)
        start = stop - lens
        return cls(b"".join(payloads), start, stop, np.asarray(log_ns, dtype=np.int64), decode)

    def __len__(self) -> int:
        return int(self.start.size)

    def payloads(self) -> list[bytes]:
        """Return the payloads, one bytes object each (for the per-message fallback)."""
        d = self.data
        return [d[a:b] for a, b in zip(self.start.tolist(), self.stop.tolist(), strict=True)]

    def split(self, max_bytes: int) -> list[RawCdr]:
        """Return consecutive parts of at most ``max_bytes`` of payload (one message at least)."""
        ends = np.cumsum(self.stop - self.start)
        if not ends.size or ends[-1] <= max_bytes:
            return [self]
        cuts = [0]
        while cuts[-1] < ends.size:
            base = ends[cuts[-1] - 1] if cuts[-1] else 0
            nxt = int(np.searchsorted(ends, base + max_bytes, side="right"))
            cuts.append(max(nxt, cuts[-1] + 1))
        return [
            RawCdr(self.data, self.start[a:b], self.stop[a:b], self.log_ns[a:b], self.decode)
            for a, b in zip(cuts[:-1], cuts[1:], strict=True)
        ]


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


@dataclass(frozen=True)
class Strings:
    """One string per payload: ``values[codes[i]]``."""

    codes: npt.NDArray[np.int64]
    values: list[str]

    def column(self, repeat: npt.NDArray[np.int64] | int | None = None) -> pa.Array:
        """Return the strings as an Arrow string column, each repeated ``repeat`` times."""
        codes = self.codes if repeat is None else np.repeat(self.codes, repeat)
        return pa.array(self.values, pa.string()).take(pa.array(codes))


class _Cursor:
    """Read the same field of many CDR payloads at once."""

    def __init__(self, raw: RawCdr) -> None:
        self.buf = np.frombuffer(raw.data, dtype=np.uint8)
        first, self.end = raw.start, raw.stop
        if np.any(self.end - first < 4):
            raise BulkError("payload shorter than its encapsulation header")
        if np.any(self.buf[first + 1] != 1) or np.any(self.buf[first]):
            raise BulkError("not little-endian plain CDR")
        self.body = first + 4  # alignment is relative to the body, after encapsulation
        self.pos = np.zeros(len(raw), dtype=np.int64)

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

    def skip(self, dtype: type, count: int) -> None:
        """Step over ``count`` values of ``dtype`` per payload (bounds checked, not read)."""
        size = np.dtype(dtype).itemsize
        self.pos = -(-self.pos // size) * size
        if np.any(self.body + self.pos + size * count > self.end):
            raise BulkError("payload shorter than its fields")
        self.pos += size * count

    def string(self) -> Strings:
        """Return one string per payload (length prefix with its NUL, then the bytes).

        The strings of one length are compared as fixed-size byte rows, so each distinct
        string is decoded once (a log repeats a handful of frame ids).
        """
        n = self.take(np.uint32)[:, 0].astype(np.int64)
        at = self.body + self.pos
        if np.any(n < 1) or np.any(at + n > self.end):
            raise BulkError("bad string length")
        codes = np.zeros(n.size, dtype=np.int64)
        values: list[str] = []
        for k in np.unique(n).tolist():
            rows = np.flatnonzero(n == k)
            if k == 1:
                distinct, which = [b""], np.zeros(rows.size, dtype=np.int64)
            else:
                text = np.ascontiguousarray(self.buf[at[rows, None] + np.arange(k - 1)])
                found, which = np.unique(text.view(f"V{k - 1}")[:, 0], return_inverse=True)
                distinct = [v.tobytes() for v in found]
            try:
                decoded = [b.decode() for b in distinct]
            except UnicodeDecodeError:
                raise BulkError("string not UTF-8") from None
            codes[rows] = which.ravel() + len(values)
            values += decoded
        self.pos += n
        return Strings(codes, values)

    def sequence(self, dtype: type, width: int) -> tuple[np.ndarray, np.ndarray]:
        """Return (count per payload, the elements (total, width)) of a primitive sequence."""
        counts = self.take(np.uint32)[:, 0].astype(np.int64)
        size = np.dtype(dtype).itemsize
        # an empty sequence has no element to align (fast-cdr, mcap-ros2 and rosbags agree)
        self.pos = np.where(counts > 0, -(-self.pos // size) * size, self.pos)
        nbytes = counts * size * width
        at = self.body + self.pos
        if np.any(at + nbytes > self.end):
            raise BulkError("sequence longer than its payload")
        total = int(nbytes.sum())
        starts = np.repeat(at - _starts(nbytes), nbytes)
        idx = starts + np.arange(total)
        flat = self.buf[idx].view(np.dtype(dtype).newbyteorder("<")).reshape(-1, width)
        self.pos += nbytes
        return counts, flat

    def subset(self, rows: npt.NDArray[np.int64]) -> _Cursor:
        """Return a cursor over the payloads ``rows`` only (positions copied)."""
        sub = object.__new__(_Cursor)
        sub.buf, sub.body, sub.end = self.buf, self.body[rows], self.end[rows]
        sub.pos = self.pos[rows]
        return sub

    def elements(self, read: Callable[[_Cursor], Cols]) -> tuple[np.ndarray, list[Cols]]:
        """Read a sequence of structures, ``read`` once per element index.

        Element j is read on the payloads that have more than j elements. Returns the
        count per payload and, for each j, ``read``'s columns over those payloads.
        """
        counts = self.take(np.uint32)[:, 0].astype(np.int64)
        parts = []
        for j in range(int(counts.max(initial=0))):
            rows = np.flatnonzero(counts > j)
            sub = self.subset(rows)
            parts.append(read(sub))
            self.pos[rows] = sub.pos
        return counts, parts


def _element_major(counts: np.ndarray, parts: list[Cols]) -> tuple[np.ndarray, Cols]:
    """Return (payload of each row, the columns) of ``elements``' parts, in payload order.

    Payload 0's elements come first, in their order, then payload 1's...
    """
    rows = [np.flatnonzero(counts > j) for j in range(len(parts))]  # as elements read them
    payload = np.concatenate(rows or [np.zeros(0, np.int64)])
    element = np.repeat(np.arange(len(rows)), [r.size for r in rows])
    order = np.lexsort((element, payload))
    cols: Cols = {}
    for key in parts[0] if parts else ():
        vals = [p[key] for p in parts]
        if isinstance(vals[0], Strings):
            codes: list[np.ndarray] = []
            values: list[str] = []
            for v in vals:
                codes.append(v.codes + len(values))
                values += v.values
            cols[key] = Strings(np.concatenate(codes)[order], values)
        else:
            cols[key] = np.concatenate(vals)[order]
    return payload[order], cols


def _stamp(c: _Cursor) -> Cols:
    """Read a std_msgs/Header: its stamp (ns) and frame id."""
    sec = c.take(np.int32)[:, 0].astype(np.int64)
    nsec = c.take(np.uint32)[:, 0].astype(np.int64)
    return {"t_header_ns": sec * 1_000_000_000 + nsec, "frame_id": c.string()}


def _header(c: _Cursor, t: np.ndarray) -> Cols:
    return {"t_ns": t, **_stamp(c)}


def _unstamped(t: np.ndarray) -> Cols:
    """Return a headerless message's leading columns: the log time twice, no frame."""
    return {"t_ns": t, "t_header_ns": t, "frame_id": Strings(np.zeros(len(t), np.int64), [""])}


def _starts(counts: np.ndarray) -> np.ndarray:
    """Return where each payload's elements begin in the elements of all of them."""
    return np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)


def _stamped(cols: Cols) -> Cols:
    """Return ``cols`` with its string columns as Arrow columns."""
    return {k: v.column() if isinstance(v, Strings) else v for k, v in cols.items()}


def _put(cols: Cols, prefix: str, values: np.ndarray, axes: str) -> None:
    for i, a in enumerate(axes):
        cols[f"{prefix}.{a}"] = values[:, i].astype(np.float64)


def _pose(cols: Cols, c: _Cursor, prefix: str) -> None:
    p = c.take(np.float64, 3)
    q = c.take(np.float64, 4)  # x, y, z, w on the wire; wxyz columns
    _put(cols, f"{prefix}.position", p, "xyz")
    _put(cols, f"{prefix}.orientation", q[:, [3, 0, 1, 2]], "wxyz")


def _pose_stamped(c: _Cursor, t: np.ndarray, _: IngestContext) -> Cols:
    cols = _header(c, t)
    _pose(cols, c, "pose")
    return _stamped(cols)


def _twist(c: _Cursor, t: np.ndarray, _: IngestContext) -> Cols:
    cols = _unstamped(t)
    _put(cols, "linear", c.take(np.float64, 3), "xyz")
    _put(cols, "angular", c.take(np.float64, 3), "xyz")
    return _stamped(cols)


def _odometry(c: _Cursor, t: np.ndarray, _: IngestContext) -> Cols:
    cols = _header(c, t)
    cols["child_frame_id"] = c.string()
    _pose(cols, c, "pose")
    c.skip(np.float64, 36)  # pose covariance
    _put(cols, "twist.linear", c.take(np.float64, 3), "xyz")
    _put(cols, "twist.angular", c.take(np.float64, 3), "xyz")
    return _stamped(cols)


def _point_cloud(c: _Cursor, t: np.ndarray, ctx: IngestContext) -> Cols:
    geo = ctx.get(SONAR_RING, SonarGeometry)
    head = _header(c, t)
    counts, pts = c.sequence(np.float32, 3)  # the channels that follow are not read
    xs, ys = pts[:, 0].astype(np.float64), pts[:, 1].astype(np.float64)
    scan = np.repeat(np.arange(len(t)), counts)
    if geo is None:
        first = _starts(counts)
        return {
            "t_ns": np.repeat(t, counts),
            "t_header_ns": np.repeat(head["t_header_ns"], counts),
            "frame_id": head["frame_id"].column(counts),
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
        "frame_id": head["frame_id"].column(n),
        "sensor_index": np.tile(np.arange(n, dtype=np.int64), m),
        "angle_rad": np.tile(sa, m),
        "range_m": rng.ravel(),
        "valid": ~np.isnan(rng.ravel()),
        "x_m": px.ravel(),
        "y_m": py.ravel(),
    }


def _string_msg(c: _Cursor, t: np.ndarray, _: IngestContext) -> Cols:
    return _stamped({**_unstamped(t), "data": c.string()})


def _in_limits(r: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """REP 117 validity, as the per-message flattener: finite and within the limits."""
    with np.errstate(invalid="ignore"):
        ok: np.ndarray = np.isfinite(r) & (lo <= r) & (r <= hi)
    return ok


def _range(c: _Cursor, t: np.ndarray, _: IngestContext) -> Cols:
    cols = _header(c, t)
    kind = c.take(np.uint8)[:, 0].astype(np.int64)
    fov, lo, hi, r = (c.take(np.float32)[:, 0].astype(np.float64) for _ in range(4))
    ok = _in_limits(r, lo, hi)
    cols |= {
        "range_m": np.where(ok, r, np.nan), "valid": ok, "raw_range_m": r, "min_range_m": lo,
        "max_range_m": hi, "field_of_view_rad": fov, "radiation_type": kind,
    }  # fmt: skip
    return _stamped(cols)


def _laser_scan(c: _Cursor, t: np.ndarray, _: IngestContext) -> Cols:
    head = _header(c, t)
    a0, _a1, da, _dt, _scan, lo, hi = c.take(np.float32, 7).astype(np.float64).T
    n, ranges = c.sequence(np.float32, 1)
    m, intens = c.sequence(np.float32, 1)
    scan = np.repeat(np.arange(len(t)), n)
    beam = np.arange(int(n.sum())) - np.repeat(_starts(n), n)
    r = ranges[:, 0].astype(np.float64)
    ok = _in_limits(r, lo[scan], hi[scan])
    # intensity i of a scan, where it has one
    has = beam < m[scan]
    at = np.repeat(_starts(m), n) + beam
    intensity = np.full(r.size, np.nan)
    intensity[has] = intens[at[has], 0].astype(np.float64)
    return {
        "t_ns": t[scan], "t_header_ns": head["t_header_ns"][scan],
        "frame_id": head["frame_id"].column(n), "beam_index": beam,
        "angle_rad": a0[scan] + beam * da[scan], "range_m": np.where(ok, r, np.nan),
        "valid": ok, "intensity": intensity,
    }  # fmt: skip


def _transform_stamped(c: _Cursor) -> Cols:
    cols = _stamp(c)
    cols["child_frame_id"] = c.string()
    _put(cols, "translation", c.take(np.float64, 3), "xyz")
    _put(cols, "rotation", c.take(np.float64, 4)[:, [3, 0, 1, 2]], "wxyz")
    return cols


def _tf(c: _Cursor, t: np.ndarray, _: IngestContext) -> Cols:
    counts, parts = c.elements(_transform_stamped)
    payload, cols = _element_major(counts, parts)
    if not parts:
        return {}
    return _stamped({"t_ns": t[payload], **cols})


def _joint_state(c: _Cursor, t: np.ndarray, _: IngestContext) -> Cols:
    cols = _header(c, t)
    counts, parts = c.elements(lambda sub: {"name": sub.string()})
    k = int(counts.max(initial=0))
    names = [p["name"].values for p in parts]
    # one column per joint: read in bulk only while every message names the same joints
    if np.any(counts != k) or any(len(v) != 1 for v in names) or len({v[0] for v in names}) < k:
        raise BulkError("joint names differ between messages")
    vectors = []
    for _field in ("position", "velocity"):
        n, flat = c.sequence(np.float64, 1)
        v = np.full((len(t), k), np.nan)
        first = _starts(n)
        for j in range(k):  # element j of each message that has it
            rows = np.flatnonzero(n > j)
            v[rows, j] = flat[first[rows] + j, 0]
        vectors.append(v)
    c.sequence(np.float64, 1)  # effort, not kept (read for its bounds)
    for j, (name,) in enumerate(names):
        cols[f"position.{name}"] = vectors[0][:, j]
        cols[f"velocity.{name}"] = vectors[1][:, j]
    return _stamped(cols)


BulkDecoder = Callable[[_Cursor, np.ndarray, IngestContext], Cols]

#: message types read in bulk, and their readers
BULK_TYPES: dict[str, BulkDecoder] = {
    "geometry_msgs/msg/PoseStamped": _pose_stamped,
    "geometry_msgs/msg/Twist": _twist,
    "nav_msgs/msg/Odometry": _odometry,
    "sensor_msgs/msg/PointCloud": _point_cloud,
    "sensor_msgs/msg/LaserScan": _laser_scan,
    "sensor_msgs/msg/Range": _range,
    "sensor_msgs/msg/JointState": _joint_state,
    "tf2_msgs/msg/TFMessage": _tf,
    "std_msgs/msg/String": _string_msg,
}


def decode_bulk(msgtype: str, raw: RawCdr, ctx: IngestContext) -> Cols:
    """Return the flattened columns of a batch of CDR payloads of one type.

    Raises
    ------
    BulkError
        When a payload is not little-endian plain CDR or is shorter than its fields.
    """
    return BULK_TYPES[msgtype](_Cursor(raw), raw.log_ns, ctx)
