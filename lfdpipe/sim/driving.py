"""The decision-level pieces of a mobile robot's closed-loop driver, for any range sensor.

Pure functions the reactive family's driver and the tunnel's call alike:

- :func:`choose_among` - the most probable action among those the demonstrations show
  after the current one (a learned transition table), so a finished turn is never
  "continued" by a second one;
- :func:`side_offset` and :func:`lane_reflex` - a lane-keeping reflex towards the middle
  between two side walls, ``gain (e + damping de/dt)`` on the side offset ``e`` of the
  last scans, limited, silent unless both walls are near;
- :func:`limiter_scale` - a forward speed limiter (like ARIA's
  ``ArActionLimiterForwards``): full speed beyond ``slow_m`` of the nearest echo ahead,
  falling linearly to zero at ``stop_m``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

__all__ = ["choose_among", "side_offset", "lane_reflex", "limiter_scale"]


def choose_among(
    p: npt.ArrayLike,
    current: int,
    finished: bool,
    allowed_next: np.ndarray,
    allowed_first: np.ndarray,
) -> tuple[int, float]:
    """Return the most probable allowed action and its probability among the allowed.

    ``p`` (A,) scores every action (probabilities or responsibilities); allowed are the
    actions demonstrated after ``current`` (``allowed_next[current]``; -1: at the start,
    ``allowed_first``). ``finished`` (a committed action just ended) excludes going on
    with ``current`` when another is allowed. When no allowed action scores above 0, the
    first allowed one, with probability 0.
    """
    ok = allowed_first.copy() if current < 0 else allowed_next[current].copy()
    if finished and current >= 0 and ok.sum() > 1:
        ok[current] = False
    q = np.where(ok, np.asarray(p, dtype=np.float64), 0.0)
    a = int(np.argmax(q)) if q.sum() > 0 else int(np.argmax(ok))
    return a, float(q[a] / q.sum()) if q.sum() > 0 else 0.0


def side_offset(left_m: float, right_m: float, side_max_m: float) -> float:
    """Return the robot's offset from the middle, ``(left - right) / 2`` (m; left positive).

    NaN unless both side walls are closer than ``side_max_m`` (an opening or a junction
    is no lane to keep) or when a side reads nothing.
    """
    if not (math.isfinite(left_m) and math.isfinite(right_m)):
        return math.nan
    return (left_m - right_m) / 2 if max(left_m, right_m) < side_max_m else math.nan


def lane_reflex(
    offsets: Sequence[float], gain_dps_per_m: float, damping_s: float, max_dps: float,
    rate_hz: float,
) -> float:  # fmt: skip
    """Return the lane-keeping correction (rad/s) from the last side offsets (m).

    ``offsets`` are the last scans' :func:`side_offset` at ``rate_hz``: the offset now
    is the mean of the last 5, its rate of change against the 5 before; 0 with fewer
    than 6 or any NaN among the last 10.
    """
    o = np.asarray(offsets[-10:], dtype=np.float64)
    if o.size < 6 or not np.isfinite(o).all():
        return 0.0
    now, before = float(o[-5:].mean()), float(o[-10:-5].mean()) if o.size >= 10 else float(o[0])
    rate = (now - before) / (min(5, o.size - 5) / rate_hz)
    corr = math.radians(gain_dps_per_m) * (now + damping_s * rate)
    lim = math.radians(max_dps)
    return float(max(-lim, min(lim, corr)))


def limiter_scale(front_m: float, slow_m: float, stop_m: float) -> float:
    """Return the forward speed's factor in [0, 1] for the nearest echo ahead (m)."""
    return min(1.0, max(0.0, (front_m - stop_m) / (slow_m - stop_m)))
