"""Information extraction for the tunnel task: sonar ring -> fd, ld, rd and the ``flag``.

Decisions (paper: 1 Hz) use the mean of the last ``window`` readings (paper: 10) of
each transducer; a transducer with no echo in the window reads ``max_range`` (nothing
within range). ``fd``, ``ld`` and ``rd`` are the smallest averaged range among the
transducers whose heading lies in the front, left and right sector.

The flag (a causal context; paper §II.B: "generated according to changes in fd, ld and
rd ... a state leads to only one action") is a small state machine over the route that
advances only on the event expected next, detected from the distances alone:

- 0 -> 1 *stopped*: ``still_n`` consecutive *still* decisions - no distance moved by
  ``steady_m`` or more while an obstacle is close ahead (``fd < close_m``; a robot
  driving down a straight drift sees steady sides too, but never a steady close front)
  and, where ``still_side_m`` is set, both sides are closer than that (a dead end: a
  robot turning at a narrow junction can face its corner for two steady decisions);
- 1 -> 2 *waited*: ``dwell_n`` consecutive still decisions (the inspection is over);
- 2 -> 3 *turned back*: the front opens (``fd > open_m``) - the U-turn faces the drift;
- 3 -> 4 *dead end again*: the front closes in with both sides close (``fd < close_m``,
  ``ld, rd < side_m``) - the start wall, not the junction, where one side is open.

On the paper's route: 0 going out (forward, left turn at the junction, forward), 1
stopped before the muck pile, 2 its U-turn, 3 coming back (forward, right turn at the
junction, forward), 4 the U-turn at the start. The left and the right turn at the
junction, the stop and the two U-turns no longer share a state. Because each event is
only looked for in the state before it, a spurious crossing elsewhere changes nothing
(a plain count of every front open/close crossing reached 0.974 k-NN accuracy on the
batch it was tuned on but 0.75 on the held-out batch: one extra crossing shifts every
later value). The rule never reads time, commands or annotations, and
:func:`flag_step` is the one implementation used offline (extract) and online
(reproduce), decision by decision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

__all__ = [
    "FlagParams",
    "OnlineIE",
    "FlagState",
    "flag_step",
    "flags_from_distances",
    "ring_average",
    "sector_distances",
    "sector_masks",
]

Array = npt.NDArray[np.float64]


class FlagSettings(Protocol):
    """What a config section must hold to set the flag rule (the tunnel's ``[extract]``)."""

    @property
    def flag_close_m(self) -> float: ...  # noqa: D102
    @property
    def flag_steady_m(self) -> float: ...  # noqa: D102
    @property
    def flag_still_n(self) -> int: ...  # noqa: D102
    @property
    def flag_dwell_n(self) -> int: ...  # noqa: D102
    @property
    def flag_open_m(self) -> float: ...  # noqa: D102
    @property
    def flag_side_m(self) -> float: ...  # noqa: D102
    @property
    def flag_still_side_m(self) -> float: ...  # noqa: D102


@dataclass(frozen=True)
class FlagParams:
    """Thresholds of the flag rule (metres; ``still_n``, ``dwell_n`` in decisions)."""

    close_m: float = 1.7
    steady_m: float = 0.06
    still_n: int = 2
    dwell_n: int = 9
    open_m: float = 3.0
    side_m: float = 1.8
    still_side_m: float = math.inf

    @classmethod
    def from_config(cls, e: FlagSettings) -> FlagParams:
        """Build the thresholds from an ``[extract]`` section (``flag_close_m`` ...).

        ``flag_still_side_m = 0`` leaves the sides out of a still decision.
        """
        return cls(
            e.flag_close_m, e.flag_steady_m, e.flag_still_n, e.flag_dwell_n, e.flag_open_m,
            e.flag_side_m, e.flag_still_side_m or math.inf,
        )  # fmt: skip


@dataclass(frozen=True)
class FlagState:
    """What the rule remembers between decisions."""

    flag: int = 0
    still_run: int = 0
    last: tuple[float, float, float] | None = None


def flag_step(state: FlagState, fd: float, ld: float, rd: float, p: FlagParams) -> FlagState:
    """Advance the flag rule by one decision with the new distances (m)."""
    run = 0
    if state.last is not None and fd < p.close_m and max(ld, rd) < p.still_side_m:
        change = max(abs(fd - state.last[0]), abs(ld - state.last[1]), abs(rd - state.last[2]))
        if change < p.steady_m:
            run = state.still_run + 1
    flag = state.flag
    if flag <= 1 and run >= p.dwell_n:
        flag = 2
    elif flag == 0 and run >= p.still_n:
        flag = 1
    elif flag == 2 and fd > p.open_m:
        flag = 3
    elif flag == 3 and fd < p.close_m and ld < p.side_m and rd < p.side_m:
        flag = 4
    return FlagState(flag, run, (fd, ld, rd))


def flags_from_distances(d: npt.ArrayLike, p: FlagParams) -> npt.NDArray[np.int64]:
    """Compute the flags of a whole episode, shape (n,), from ``d`` of shape (n, 3).

    Runs :func:`flag_step` decision by decision, exactly as the online policy does.
    """
    arr = np.asarray(d, dtype=np.float64)
    out = np.empty(arr.shape[0], dtype=np.int64)
    st = FlagState()
    for k, (fd, ld, rd) in enumerate(arr):
        st = flag_step(st, float(fd), float(ld), float(rd), p)
        out[k] = st.flag
    return out


def ring_average(window: npt.ArrayLike, max_range: float, no_echo: str = "skip") -> Array:
    """Mean range per transducer over a window of scans.

    Parameters
    ----------
    window : array-like of shape (n_scans, n_transducers)
        Ranges in m, NaN where a transducer returned no echo.
    max_range : float
        Value of a transducer with no echo in the whole window.
    no_echo : {"skip", "range_limit"}
        A no-echo reading is left out of the mean (``skip``: near the range limit the
        mean is then of the echoes that came back, biased low), or counted as
        ``max_range`` (``range_limit``: nothing came back within the range).

    Returns
    -------
    ndarray of shape (n_transducers,)
    """
    w = np.asarray(window, dtype=np.float64)
    if no_echo == "range_limit":
        return np.asarray(np.where(np.isnan(w), max_range, w).mean(axis=0), dtype=np.float64)
    valid = ~np.isnan(w)
    n = valid.sum(axis=0)
    total = np.where(valid, w, 0.0).sum(axis=0)
    return np.where(n > 0, total / np.maximum(n, 1), max_range)


def sector_masks(
    angles_deg: npt.ArrayLike, sectors: dict[str, tuple[float, float]]
) -> dict[str, npt.NDArray[np.bool_]]:
    """Which transducers (by heading, degrees) fall in each named sector [lo, hi]."""
    a = np.asarray(angles_deg, dtype=np.float64)
    masks = {}
    for name, (lo, hi) in sectors.items():
        m = (a >= lo) & (a <= hi)
        if not m.any():
            raise ValueError(f"sector {name!r} [{lo}, {hi}] deg holds no transducer")
        masks[name] = m
    return masks


def sector_distances(avg: Array, masks: dict[str, npt.NDArray[np.bool_]]) -> Array:
    """Nearest averaged range in the front, left and right sectors: (fd, ld, rd)."""
    return np.array([avg[masks[s]].min() for s in ("front", "left", "right")])


class OnlineIE:
    """The tunnel features computed scan by scan, as a robot does in closed loop.

    :meth:`push` takes each sonar scan (range per transducer, NaN = no echo) as it
    arrives; :meth:`decide` averages the last ``window`` scans, takes the sector minima
    and advances the flag by one decision. ``lfd extract`` runs this same object over a
    logged episode, so offline and online features are the same computation.
    """

    def __init__(
        self,
        window: int,
        max_range: float,
        masks: dict[str, npt.NDArray[np.bool_]],
        params: FlagParams,
        no_echo: str = "skip",
    ) -> None:
        self.window = window
        self.max_range = max_range
        self.no_echo = no_echo
        self.masks = masks
        self.params = params
        self._scans: list[Array] = []
        self.state = FlagState()

    def push(self, ranges: npt.ArrayLike) -> None:
        """Add one scan, shape (n_transducers,)."""
        self._scans.append(np.asarray(ranges, dtype=np.float64))
        if len(self._scans) > self.window:
            del self._scans[0]

    @property
    def ready(self) -> bool:
        """Whether a full window of scans has arrived."""
        return len(self._scans) == self.window

    def distances(self) -> tuple[float, float, float]:
        """Return (fd, ld, rd) from the current window, leaving the flag as it is."""
        if not self._scans:
            raise ValueError("no sonar scan yet")
        avg = ring_average(np.stack(self._scans), self.max_range, self.no_echo)
        d = sector_distances(avg, self.masks)
        fd, ld, rd = (float(v) for v in d)
        return fd, ld, rd

    def decide(self) -> tuple[float, float, float, int]:
        """Return (fd, ld, rd, flag) for a decision now, advancing the flag by one step."""
        fd, ld, rd = self.distances()
        return fd, ld, rd, self.step_flag(fd, ld, rd)

    def step_flag(self, fd: float, ld: float, rd: float) -> int:
        """Advance the flag by one decision with the given distances (m); return it."""
        self.state = flag_step(self.state, fd, ld, rd, self.params)
        return self.state.flag
