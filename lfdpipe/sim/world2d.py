"""A 2-D world of wall segments for the reactive family: ray casts, clearance, a lap counter.

The scene of ``[scene]`` (walls as segments, boxes as rectangles) becomes one array of
segments; :meth:`World2D.ranges` casts the range sensor's beams from a pose (numpy,
every beam against every segment at once), :meth:`World2D.clearance` is the distance
from a point to the nearest wall (a collision when below the robot's radius), and
:class:`RouteProgress` tells when a run has passed its waypoints in order. Pure numpy:
the closed loop and ``lfd synth`` run the same world without a physics engine, since a
differential-drive robot among walls needs only kinematics.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from types import TracebackType

import numpy as np
import numpy.typing as npt

__all__ = ["World2D", "RouteProgress", "segments_of", "path_distance", "PathIndex"]

Array = npt.NDArray[np.float64]


def path_distance(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Distance (m) from each 2-D point (n, 2) to the polyline ``path`` (m, 2)."""
    p = np.asarray(points, dtype=np.float64)[:, None, :]
    a = np.asarray(path[:-1], dtype=np.float64)[None, :, :]
    b = np.asarray(path[1:], dtype=np.float64)[None, :, :]
    return np.asarray(_segment_distance(p, a, b).min(axis=1))


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points ``p`` to segments ``a``-``b``, broadcast over the leading axes.

    :func:`path_distance` and :class:`PathIndex` both compute with it, each pair alike, so
    a minimum over some pairs is the minimum over all of them, to the bit.
    """
    ab = b - a
    L2 = np.maximum((ab**2).sum(axis=-1), 1e-12)
    u = np.clip(((p - a) * ab).sum(axis=-1) / L2, 0.0, 1.0)
    return np.asarray(np.linalg.norm(p - (a + u[..., None] * ab), axis=-1))


class PathIndex:
    """The distance from points to the nearest of several polylines, without trying every one.

    ``nearest(points)`` equals ``min(path_distance(points, path) for path in paths)`` bit
    for bit: a KD-tree over the segments' midpoints bounds each point's distance by its
    nearest midpoint's (a midpoint lies on its segment), and only the segments whose
    midpoint lies within that bound plus the longest half segment can be nearer.
    """

    def __init__(self, paths: Sequence[np.ndarray]) -> None:
        from scipy.spatial import cKDTree

        polylines = [np.asarray(q, dtype=np.float64) for q in paths if len(q) > 1]
        empty = [np.empty((0, 2))]
        self._a = np.concatenate([q[:-1] for q in polylines] + empty).reshape(-1, 2)
        self._b = np.concatenate([q[1:] for q in polylines] + empty).reshape(-1, 2)
        mid = (self._a + self._b) / 2
        self._half = float(np.linalg.norm(self._b - self._a, axis=1).max()) / 2 if len(mid) else 0.0
        self._tree = cKDTree(mid) if len(mid) else None

    def nearest(self, points: npt.ArrayLike) -> np.ndarray:
        """Distance (m) from each 2-D point (n, 2) to the nearest segment of any path."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if self._tree is None or not len(p):
            return np.full(len(p), np.inf)
        bound, _ = self._tree.query(p)
        near = self._tree.query_ball_point(p, bound * (1 + 1e-9) + self._half + 1e-9)
        counts = np.fromiter((len(c) for c in near), dtype=np.intp, count=len(p))
        seg = np.concatenate([np.asarray(c, dtype=np.intp) for c in near])
        pt = np.repeat(np.arange(len(p)), counts)
        d = _segment_distance(p[pt], self._a[seg], self._b[seg])
        out = np.full(len(p), np.inf)
        np.minimum.at(out, pt, d)
        return out


def segments_of(walls: Sequence[Sequence[float]], boxes: Sequence[Sequence[float]]) -> Array:
    """All wall segments, shape (n, 4) as ``[x0, y0, x1, y1]``: walls, then box edges."""
    segs = [tuple(map(float, w)) for w in walls]
    for cx, cy, w, h in boxes:
        x0, x1, y0, y1 = cx - w / 2, cx + w / 2, cy - h / 2, cy + h / 2
        segs += [(x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)]
    return np.asarray(segs, dtype=np.float64).reshape(-1, 4)


class World2D:
    """Wall segments and the geometry queries a range sensor and a robot need."""

    def __init__(self, segments: npt.ArrayLike) -> None:
        self.segments = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
        s = self.segments
        self._a = s[:, :2]
        self._e = s[:, 2:] - s[:, :2]

    def ranges(
        self,
        x: float,
        y: float,
        yaw: float,
        headings_rad: npt.ArrayLike,
        max_range: float,
        offsets: npt.ArrayLike | None = None,
    ) -> Array:
        """Distance along every beam to the first wall, NaN beyond ``max_range``.

        Parameters
        ----------
        headings_rad : array-like of shape (n_beams,)
            Beam headings in the robot frame.
        offsets : array-like of shape (n_beams, 2), optional
            Beam origins in the robot frame (transducer positions); default the centre.

        Returns
        -------
        ndarray of shape (n_beams,)
        """
        h = np.asarray(headings_rad, dtype=np.float64) + yaw
        d = np.stack([np.cos(h), np.sin(h)], axis=1)  # (B, 2)
        c, s_ = math.cos(yaw), math.sin(yaw)
        o = np.zeros((len(h), 2)) if offsets is None else np.asarray(offsets, dtype=np.float64)
        p = np.stack([x + c * o[:, 0] - s_ * o[:, 1], y + s_ * o[:, 0] + c * o[:, 1]], axis=1)
        # p + t d = a + u e  ->  solve for t (along the beam) and u (along the segment)
        w = self._a[None, :, :] - p[:, None, :]  # (B, S, 2)
        e = self._e[None, :, :]
        dd = d[:, None, :]
        den = dd[..., 0] * e[..., 1] - dd[..., 1] * e[..., 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (w[..., 0] * e[..., 1] - w[..., 1] * e[..., 0]) / den
            u = (w[..., 0] * dd[..., 1] - w[..., 1] * dd[..., 0]) / den
        hit = (np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
        t = np.where(hit, t, np.inf).min(axis=1)
        return np.where(t <= max_range, t, np.nan)

    def clearance(self, x: float, y: float) -> float:
        """Distance from (x, y) to the nearest wall segment."""
        p = np.array([x, y])
        ee = np.einsum("sd,sd->s", self._e, self._e)
        u = np.clip(np.einsum("sd,sd->s", p - self._a, self._e) / np.maximum(ee, 1e-12), 0, 1)
        q = self._a + u[:, None] * self._e
        return float(np.sqrt(((q - p) ** 2).sum(axis=1)).min())

    def close(self) -> None:
        """Nothing to release (the PyBullet world holds a client)."""

    def __enter__(self) -> World2D:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class RouteProgress:
    """Waypoints passed in order from the first one reached; done after a lap or at the goal.

    With ``close_loop`` the run is done once every waypoint was passed in cyclic order
    and the robot is back within the first waypoint's radius of where it started;
    otherwise once it is inside the last waypoint.
    """

    def __init__(self, waypoints: Sequence[Sequence[float]], close_loop: bool, x: float, y: float):
        self.w = np.asarray(waypoints, dtype=np.float64).reshape(-1, 3)
        self.close_loop = close_loop
        self.home = (x, y)
        self.next: int | None = None
        self.passed = 0
        self.done = False

    def update(self, x: float, y: float) -> bool:
        """Advance with the robot at (x, y); return whether the run is done."""
        if self.done:
            return True
        inside = np.flatnonzero(np.hypot(self.w[:, 0] - x, self.w[:, 1] - y) <= self.w[:, 2])
        n = len(self.w)
        for i in inside:
            if self.next is None or i == self.next:
                self.passed += 1
                self.next = (int(i) + 1) % n
        if not self.close_loop:
            self.done = bool((inside == n - 1).any())
        elif self.passed >= n:
            r = float(self.w[:, 2].min())
            self.done = math.hypot(x - self.home[0], y - self.home[1]) <= r
        return self.done
