"""Resampling helpers shared by every task's features: zero-order hold and gap checks."""

from __future__ import annotations

from typing import Any

import numpy as np

from lfdpipe.errors import InputError

__all__ = ["hold_previous", "check_gaps", "planar_pose_at"]


def hold_previous(
    t_src: np.ndarray, values: np.ndarray, t_dst: np.ndarray, fill: Any
) -> np.ndarray:
    """Previous-value (zero-order hold) resampling.

    Parameters
    ----------
    t_src : ndarray of shape (n,)
        Sorted sample times.
    values : ndarray of shape (n,)
        Values at ``t_src``.
    t_dst : ndarray of shape (m,)
        Times to resample at.
    fill : object
        The value before the first sample.

    Returns
    -------
    ndarray of shape (m,)
    """
    i = np.searchsorted(t_src, t_dst, side="right") - 1
    out = np.where(i >= 0, values[np.clip(i, 0, None)], fill)
    return np.asarray(out)


def check_gaps(t_ns: np.ndarray, report_s: float, max_s: float, what: str) -> tuple[int, float]:
    """Count gaps longer than ``report_s`` and return the longest (s).

    Raises
    ------
    InputError
        Naming ``what`` when a gap is longer than ``max_s``.
    """
    d = np.diff(t_ns) / 1e9
    longest = float(d.max()) if d.size else 0.0
    if longest > max_s:
        raise InputError(f"{what} gap of {longest:.2f} s, longer than max_gap_s = {max_s}")
    return int(np.count_nonzero(d > report_s)), longest


def planar_pose_at(
    t_ns: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    qz: np.ndarray,
    qw: np.ndarray,
    t_dst: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return a mobile robot's (x, y, yaw) at ``t_dst``: positions linear, yaw on the circle.

    The yaw of a quaternion rotating about z only is ``2 atan2(qz, qw)``; it is
    interpolated through its sine and cosine, so it never sweeps the long way round.
    """
    yaw = 2 * np.arctan2(qz, qw)
    ox = np.interp(t_dst, t_ns, x)
    oy = np.interp(t_dst, t_ns, y)
    oyaw = np.arctan2(np.interp(t_dst, t_ns, np.sin(yaw)), np.interp(t_dst, t_ns, np.cos(yaw)))
    return ox, oy, oyaw
