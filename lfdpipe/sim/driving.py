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
  falling linearly to zero at ``stop_m``;
- :class:`WidthAdapter` - the side (and far front) distances read as the
  demonstrations' drift would give them, in a wider or narrower one;
- :class:`SideOpening` and :func:`junction_creep` - where a side opened on the
  odometer, and the creep during a turn's first arc that puts its pivot where the
  demonstrations pivoted past that opening.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

__all__ = [
    "choose_among",
    "side_offset",
    "lane_reflex",
    "limiter_scale",
    "WidthAdapter",
    "SideOpening",
    "JunctionRule",
    "junction_creep",
]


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


@dataclass
class WidthAdapter:
    """Distances as the demonstrations' drift would read them, in the drift the robot is in.

    Each :meth:`read` that ``observe``-s (a decision tick driving forward) with both side
    distances closer than ``walls_within_m`` adds their sum to the last ``window``; the
    median is this drift's width as the sensor reads it. Half its difference from the
    demonstrations' (``side_sum_m``, the model's) moves both side distances, which keeps
    the robot's offset from the middle; a front distance of ``front_from_m`` or more
    (the side walls at the edge of the front beams, at a range in proportion to the
    width) is scaled by the widths' ratio. A reading at the range limit stays there.
    Off with ``window = 0`` or a NaN ``side_sum_m`` (a model that does not say).
    """

    side_sum_m: float
    walls_within_m: float
    window: int
    front_from_m: float
    max_range_m: float
    sums: list[float] = field(default_factory=list)
    shift: float = 0.0  # what it adds to the side distances now (m)

    @property
    def on(self) -> bool:
        """Whether it adapts at all."""
        return self.window > 0 and math.isfinite(self.side_sum_m)

    def read(
        self, front: float, left: float, right: float, observe: bool
    ) -> tuple[float, float, float]:
        """Return (front, left, right) adapted; ``observe`` adds this reading's width."""
        if not self.on:
            return front, left, right
        if observe and left < self.walls_within_m and right < self.walls_within_m:
            self.sums.append(left + right)
            del self.sums[: -self.window]
        if not self.sums:
            return front, left, right
        here = float(np.median(self.sums))
        self.shift = (self.side_sum_m - here) / 2
        top, sh = self.max_range_m, self.shift
        left, right = (min(v + sh, top) if v < top else v for v in (left, right))
        if self.front_from_m <= front < top:
            front = min(front * self.side_sum_m / here, top)
        return front, left, right


@dataclass
class SideOpening:
    """Where (odometer, m) one side of the robot last opened; NaN until it has.

    An opening starts at the first open scan after a stretch of wall (5 scans) and counts
    once the side has read open two scans in a row: a dropout or the flicker at a corner
    neither starts nor ends one.
    """

    at: float = math.nan
    candidate: float = math.nan
    open_run: int = 0
    closed_run: int = 0

    def scan(self, is_open: bool, odo: float) -> None:
        """Take one scan of this side: whether it read open, at odometer ``odo``."""
        if is_open:
            self.closed_run = 0
            self.open_run += 1
            if math.isnan(self.candidate):
                self.candidate = odo
            if self.open_run >= 2:
                self.at = self.candidate
        else:
            self.open_run = 0
            self.closed_run += 1
            if self.closed_run >= 5:
                self.candidate = math.nan


@dataclass(frozen=True)
class JunctionRule:
    """Where the demonstrations pivot into a side opening, and how the robot may creep.

    ``open_m``: a side distance beyond this marks an opening (0 = the rule is off);
    ``window_m``: the opening must have begun at most this far back; ``offset_m``: the
    pivot goes this far past it; ``arc_deg``: the creep lasts the turn's first arc;
    ``creep_mps``: at most this fast either way; ``acc_mps2``: the robot's braking.
    """

    open_m: float
    window_m: float
    offset_m: float
    arc_deg: float
    creep_mps: float
    acc_mps2: float


def junction_creep(
    angle: float, w_cmd: float, odo: float, v: float, opened: dict[int, float], rule: JunctionRule
) -> float | None:
    """Return the creep (m/s) that puts a turn's pivot ``offset_m`` past its side's opening.

    A decision lands anywhere along the drift, and turning in place wherever it lands
    leaves the robot off the branch's centre line. Creeping at ``v_c`` while the heading
    sweeps its first ``arc`` moves the pivot by ``(v_c / w) sin(arc)`` along the old
    heading and by ``(v_c / w)(1 - cos(arc))`` sideways, so the creep that cancels the
    miss ``e`` (braking distance included) is ``-e w / sin(arc)``, the arc shortened by
    what the braking sweeps, and at most ``creep_mps`` either way.

    Parameters
    ----------
    angle, w_cmd : float
        The turn's learned angle (rad) and its commanded turn rate (rad/s, left > 0).
    odo, v : float
        The odometer (m) and the forward speed (m/s) now.
    opened : dict
        Odometer where the left (1) and right (-1) side last opened (NaN: never).

    Returns
    -------
    float or None
        None (no creep applies) for U-turns (135 deg or more), with the rule off, or
        when no opening on the turn's side began within ``window_m``.
    """
    side = 1 if w_cmd > 0 else -1
    w = abs(w_cmd)
    since = odo - opened[side]
    if (
        rule.open_m <= 0
        or w <= 0
        or angle >= math.radians(135.0)
        or not 0.0 <= since <= rule.window_m
    ):
        return None
    miss = odo + v * v / (2 * rule.acc_mps2) - (opened[side] + rule.offset_m)
    arc = max(math.radians(10.0), math.radians(rule.arc_deg) - w * v / rule.acc_mps2)
    creep = -miss * w / math.sin(arc)
    return float(max(-rule.creep_mps, min(rule.creep_mps, creep)))
