"""Flattening decoded messages into columns, one registered flattener per message type.

Every row starts with ``t_ns`` (log time), ``t_header_ns`` (header stamp, or the log
time when the message has no header) and ``frame_id``; the message's fields follow,
flattened with dots (``pose.position.x``). Quaternions leave as wxyz columns
(``orientation.w`` first) - lfdpipe's convention, ROS sends xyzw.

Sonar (``sensor_msgs/msg/PointCloud`` from ROSARIA) becomes one row per transducer and
scan: ROSARIA skips a transducer without an echo, so point k is not transducer k;
points are matched to transducers by geometry - the transducer whose axis the point
lies on, within ``tolerance`` - and a transducer with no point gets ``range_m = NaN``
and ``valid = False``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, TypeVar, cast

import numpy as np
import numpy.typing as npt

from lfdpipe.errors import InputError
from lfdpipe.plugins import load_target, registered

__all__ = [
    "SonarGeometry", "IngestContext", "SONAR_RING", "Columns", "Flattener", "FLATTENERS",
    "FLATTENER_GROUP", "flattener_for", "base_row",
]  # fmt: skip


T = TypeVar("T")

#: points matched to transducers at once (bounds the points x transducers arrays, ~1 MB each)
_ECHO_SLICE = 8192


@dataclass(frozen=True)
class IngestContext:
    """What the signal flatteners need beyond the messages, by name (a task's ``ingest_context``).

    Built in: ``sonar_ring``, the :class:`SonarGeometry` that matches a
    ``sensor_msgs/PointCloud``'s echoes to transducers (the reactive family's
    ``pointcloud`` sensor). A package's flattener reads an entry of its own, which its
    task puts here.
    """

    values: Mapping[str, object] = field(default_factory=dict)

    def get(self, name: str, kind: type[T]) -> T | None:
        """Return entry ``name`` (None when absent).

        Raises
        ------
        TypeError
            When the entry is there but not a ``kind`` (a task gave the wrong object).
        """
        value = self.values.get(name)
        if value is None:
            return None
        if not isinstance(value, kind):
            raise TypeError(f"ingest context {name!r}: expected {kind.__name__}, got {value!r}")
        return value


#: The sonar ring's entry of an :class:`IngestContext`.
SONAR_RING = "sonar_ring"


@dataclass(frozen=True)
class SonarGeometry:
    """Transducer positions (m, robot frame) and headings (rad), ARIA order."""

    x: tuple[float, ...]
    y: tuple[float, ...]
    angle: tuple[float, ...]
    tolerance_rad: float

    def echoes(
        self, xs: npt.NDArray[np.float64], ys: npt.NDArray[np.float64],
        scan: npt.NDArray[np.int64], n_scans: int,
    ) -> tuple[npt.NDArray[np.float64], ...]:  # fmt: skip
        """Match sonar points to transducers; return (range, x, y), each (n_scans, n).

        ``xs, ys`` are the points (robot frame) and ``scan`` the scan each belongs to. A
        point belongs to the transducer whose axis it lies on, within ``tolerance_rad``;
        a transducer reports at most one echo per scan, the first point matched; one
        without a point is NaN.
        """
        n = self.arrays[0].size
        rng = np.full((n_scans, n), np.nan)
        px = np.full((n_scans, n), np.nan)
        py = np.full((n_scans, n), np.nan)
        if xs.size:
            k = np.empty(xs.size, dtype=np.int64)
            ok = np.empty(xs.size, dtype=bool)
            a_k = np.empty(xs.size)
            for lo in range(0, xs.size, _ECHO_SLICE):  # bounded (points x transducers) arrays
                hi = min(lo + _ECHO_SLICE, xs.size)
                k[lo:hi], ok[lo:hi], a_k[lo:hi] = self._nearest_axis(xs[lo:hi], ys[lo:hi])
            _, first = np.unique(scan[ok] * n + k[ok], return_index=True)
            src = np.flatnonzero(ok)[first]
            rows, ks = scan[src], k[src]
            rng[rows, ks] = a_k[src]
            px[rows, ks] = xs[src]
            py[rows, ks] = ys[src]
        return rng, px, py

    def _nearest_axis(
        self, xs: npt.NDArray[np.float64], ys: npt.NDArray[np.float64]
    ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.bool_], npt.NDArray[np.float64]]:
        """Return each point's nearest transducer axis, within tolerance or not, and along.

        ``along`` is the point's distance along that axis.
        """
        sx, sy, dx, dy, _ = self.arrays
        ex = np.subtract.outer(xs, sx)  # (n_points, n_transducers)
        ey = np.subtract.outer(ys, sy)
        along = ex * dx
        along += ey * dy
        perp = ex * dy
        perp -= ey * dx
        np.abs(perp, out=perp)
        # the nearest axis in bearing: for along > 0 the bearing arctan(perp / along) grows
        # with perp / along, so the ratio is compared (no arctan per pair) and the bearing
        # computed for the chosen transducer only
        ratio = np.maximum(along, 1e-9)
        np.divide(perp, ratio, out=ratio)
        ratio[along <= 0] = np.inf
        k = np.argmin(ratio, axis=1)
        i = np.arange(xs.size)
        a_k = along[i, k]
        bearing = np.where(a_k > 0, np.arctan2(perp[i, k], np.maximum(a_k, 1e-9)), np.inf)
        return k, bearing <= self.tolerance_rad, a_k

    @cached_property
    def arrays(self) -> tuple[npt.NDArray[np.float64], ...]:
        """(x, y, cos angle, sin angle, angle) as arrays, computed once."""
        a = np.asarray(self.angle, dtype=np.float64)
        return (
            np.asarray(self.x, dtype=np.float64),
            np.asarray(self.y, dtype=np.float64),
            np.cos(a),
            np.sin(a),
            a,
        )


@dataclass
class Columns:
    """Column buffers of one signal of one episode."""

    data: dict[str, list[Any]] = field(default_factory=dict)
    rows: int = 0
    _keys: tuple[str, ...] = ()
    _cols: list[list[Any]] = field(default_factory=list)

    def add(self, row: dict[str, Any]) -> None:
        """Append one row; a column first seen late is back-filled with None."""
        if tuple(row) == self._keys:  # the common case: the same columns as before
            for same, v in zip(self._cols, row.values(), strict=True):
                same.append(v)
            self.rows += 1
            return
        for k, v in row.items():
            col = self.data.get(k)
            if col is None:
                col = self.data[k] = [None] * self.rows
            col.append(v)
        self.rows += 1
        for col in self.data.values():
            if len(col) < self.rows:
                col.append(None)
        self._keys = tuple(self.data)
        self._cols = list(self.data.values())

    def extend(self, base: dict[str, Any], columns: dict[str, list[Any]]) -> None:
        """Append ``len`` rows at once: ``base`` values repeated, ``columns`` as given."""
        m = len(next(iter(columns.values())))
        keys = (*base, *columns)
        if keys != self._keys:
            if self.rows:
                for k in keys:
                    if k not in self.data:
                        self.data[k] = [None] * self.rows
            else:
                self.data = {k: [] for k in keys}
            self._keys = tuple(self.data)
            self._cols = list(self.data.values())
        for k, v in base.items():
            self.data[k].extend([v] * m)
        for k, vals in columns.items():
            self.data[k].extend(vals)
        self.rows += m
        for col in self.data.values():
            if len(col) < self.rows:
                col.extend([None] * (self.rows - len(col)))


def _stamp_ns(msg: Any, log_ns: int) -> tuple[int, str]:
    header = getattr(msg, "header", None)
    if header is None:
        return log_ns, ""
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec), str(header.frame_id)


def base_row(msg: Any, log_ns: int) -> dict[str, Any]:
    """Return the columns every row starts with: log time, header stamp, frame id."""
    t_h, frame = _stamp_ns(msg, log_ns)
    return {"t_ns": log_ns, "t_header_ns": t_h, "frame_id": frame}


_base = base_row


def _xyz(prefix: str, v: Any) -> dict[str, float]:
    return {f"{prefix}.x": float(v.x), f"{prefix}.y": float(v.y), f"{prefix}.z": float(v.z)}


def _wxyz(prefix: str, q: Any) -> dict[str, float]:
    return {
        f"{prefix}.w": float(q.w),
        f"{prefix}.x": float(q.x),
        f"{prefix}.y": float(q.y),
        f"{prefix}.z": float(q.z),
    }


Flattener = Callable[[Any, int, Columns, IngestContext], None]


def _pose_stamped(msg: Any, t: int, out: Columns, _: IngestContext) -> None:
    row = _base(msg, t)
    row |= _xyz("pose.position", msg.pose.position) | _wxyz(
        "pose.orientation", msg.pose.orientation
    )
    out.add(row)


def _odometry(msg: Any, t: int, out: Columns, _: IngestContext) -> None:
    row = _base(msg, t) | {"child_frame_id": str(msg.child_frame_id)}
    row |= _xyz("pose.position", msg.pose.pose.position)
    row |= _wxyz("pose.orientation", msg.pose.pose.orientation)
    row |= _xyz("twist.linear", msg.twist.twist.linear) | _xyz(
        "twist.angular", msg.twist.twist.angular
    )
    out.add(row)


def _twist(msg: Any, t: int, out: Columns, _: IngestContext) -> None:
    out.add(_base(msg, t) | _xyz("linear", msg.linear) | _xyz("angular", msg.angular))


def _tf(msg: Any, t: int, out: Columns, _: IngestContext) -> None:
    for tf in msg.transforms:
        row = _base(tf, t) | {"child_frame_id": str(tf.child_frame_id)}
        row |= _xyz("translation", tf.transform.translation)
        row |= _wxyz("rotation", tf.transform.rotation)
        out.add(row)


def _joint_state(msg: Any, t: int, out: Columns, _: IngestContext) -> None:
    row = _base(msg, t)
    pos, vel = list(msg.position), list(msg.velocity)
    for i, name in enumerate(msg.name):
        row[f"position.{name}"] = float(pos[i]) if i < len(pos) else math.nan
        row[f"velocity.{name}"] = float(vel[i]) if i < len(vel) else math.nan
    out.add(row)


def _string(msg: Any, t: int, out: Columns, _: IngestContext) -> None:
    out.add(_base(msg, t) | {"data": str(msg.data)})


def _point_cloud(msg: Any, t: int, out: Columns, ctx: IngestContext) -> None:
    geo = ctx.get(SONAR_RING, SonarGeometry)
    base = _base(msg, t)
    pts = msg.points
    xs = np.fromiter((p.x for p in pts), dtype=np.float64, count=len(pts))
    ys = np.fromiter((p.y for p in pts), dtype=np.float64, count=len(pts))
    if geo is None:
        out.extend(
            base, {"point_index": list(range(len(pts))), "x_m": xs.tolist(), "y_m": ys.tolist()}
        )
        return
    sa = geo.arrays[4]
    n = sa.size
    rng, px, py = (a[0] for a in geo.echoes(xs, ys, np.zeros(xs.size, dtype=np.int64), 1))
    out.extend(
        base,
        {
            "sensor_index": list(range(n)),
            "angle_rad": sa.tolist(),
            "range_m": rng.tolist(),
            "valid": (~np.isnan(rng)).tolist(),
            "x_m": px.tolist(),
            "y_m": py.tolist(),
        },
    )


def _valid_range(r: float, lo: float, hi: float) -> bool:
    # REP 117: -inf (too close), +inf (nothing seen), NaN and out-of-limits are invalid
    return math.isfinite(r) and lo <= r <= hi


def _range(msg: Any, t: int, out: Columns, _: IngestContext) -> None:
    r, lo, hi = float(msg.range), float(msg.min_range), float(msg.max_range)
    ok = _valid_range(r, lo, hi)
    out.add(
        _base(msg, t)
        | {
            "range_m": r if ok else math.nan,
            "valid": ok,
            "raw_range_m": r,
            "min_range_m": lo,
            "max_range_m": hi,
            "field_of_view_rad": float(msg.field_of_view),
            "radiation_type": int(msg.radiation_type),
        }
    )


def _laser_scan(msg: Any, t: int, out: Columns, _: IngestContext) -> None:
    base = _base(msg, t)
    a0, da = float(msg.angle_min), float(msg.angle_increment)
    lo, hi = float(msg.range_min), float(msg.range_max)
    intens = list(msg.intensities)
    for i, r in enumerate(msg.ranges):
        r = float(r)
        ok = _valid_range(r, lo, hi)
        out.add(
            base
            | {
                "beam_index": i,
                "angle_rad": a0 + i * da,
                "range_m": r if ok else math.nan,
                "valid": ok,
                "intensity": float(intens[i]) if i < len(intens) else math.nan,
            }
        )


def _flatten_tree(prefix: str, obj: Any, row: dict[str, Any]) -> None:
    if isinstance(obj, dict):
        for k, v in obj.items():
            _flatten_tree(f"{prefix}.{k}" if prefix else str(k), v, row)
    elif isinstance(obj, list | tuple):
        for i, v in enumerate(obj):
            _flatten_tree(f"{prefix}.{i}", v, row)
    elif isinstance(obj, bool | int | float | str) or obj is None:
        row[prefix] = obj


def _generic(msg: Any, t: int, out: Columns, _: IngestContext) -> None:
    """Any JSON message: every scalar leaf becomes a dotted column."""
    row: dict[str, Any] = {"t_ns": t, "t_header_ns": t, "frame_id": ""}
    _flatten_tree("", msg, row)
    header = row.pop("header.stamp.sec", None), row.pop("header.stamp.nanosec", None)
    if header[0] is not None and header[1] is not None:
        row["t_header_ns"] = int(header[0]) * 1_000_000_000 + int(header[1])
    if "header.frame_id" in row:
        row["frame_id"] = str(row.pop("header.frame_id"))
    out.add(row)


FLATTENERS: dict[str, Flattener] = {
    "sensor_msgs/msg/Range": _range,
    "sensor_msgs/msg/LaserScan": _laser_scan,
    "geometry_msgs/msg/PoseStamped": _pose_stamped,
    "nav_msgs/msg/Odometry": _odometry,
    "geometry_msgs/msg/Twist": _twist,
    "tf2_msgs/msg/TFMessage": _tf,
    "sensor_msgs/msg/JointState": _joint_state,
    "std_msgs/msg/String": _string,
    "sensor_msgs/msg/PointCloud": _point_cloud,
}


def _ros2_name(msgtype: str) -> str:
    # ROS 1 names (sensor_msgs/Range) map onto the ROS 2 ones (sensor_msgs/msg/Range)
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else msgtype


#: The entry-point group a package adds a message type's flattener through: the entry
#: point's name is the ROS 2 type (``vendor_msgs/msg/SonarArray``), its value a
#: :data:`Flattener` (``mypkg.sonar:flatten``).
FLATTENER_GROUP = "lfdpipe.flatteners"


@functools.cache
def _plugin_flattener(name: str) -> Flattener | None:
    """Return a package's flattener of ``name`` (None when none is registered)."""
    target = registered({}, FLATTENER_GROUP).get(name)
    if target is None:
        return None
    try:
        found = load_target(target)
    except (ImportError, AttributeError) as exc:
        raise InputError(
            f"message type {name}: cannot load its flattener {target} ({exc})"
        ) from None
    if not callable(found):
        raise InputError(f"message type {name}: its flattener {target} is not a function")
    return cast(Flattener, found)


def flattener_for(msgtype: str, generic: bool = False) -> Flattener | None:
    """Return the flattener for a message type (ROS 1 or ROS 2 name).

    Built in: :data:`FLATTENERS`; a package's through :data:`FLATTENER_GROUP`. With
    ``generic`` (JSON messages), an unknown type gets the dotted-leaf flattener.
    """
    name = _ros2_name(msgtype)
    flat = FLATTENERS.get(name) or _plugin_flattener(name)
    if flat is None and generic:
        return _generic
    return flat
