"""Information extraction for the tunnel task: sonar ring -> fd, ld, rd and the ``flag``.

Decisions (paper: 1 Hz) use the mean of the last ``window`` readings (paper: 10) of
each transducer; a transducer with no echo in the window reads ``max_range`` (nothing
within range). ``fd``, ``ld`` and ``rd`` are the smallest averaged range among the
transducers whose heading lies in the front, left and right sector.

The flag (a causal context; paper §II.B: "generated according to changes in fd, ld and
rd ... a state leads to only one action") counts the dead-end events of the route,
detected from the distances alone:

- a *blocking* event: the front closes in while both sides stay close (``fd <
  block_m`` and ``ld, rd < side_m``) after the front had been clear (``fd > clear_m``,
  hysteresis) - the robot reached the muck pile or the start wall;
- a *dwell* event: while blocked, the distances have stayed steady (every frame-to-frame
  change below ``steady_m``) for ``dwell_n`` consecutive decisions - the robot has
  waited at the dead end; at most one per blocking.

``flag`` is the number of events so far in the episode: on the paper's route it is 0
going out (forward, left turn, forward), 1 while stopped before the muck pile, 2 coming
back (U-turn, forward, right turn, forward) and 3 at the start wall (U-turn) - so the
left turn at the junction (flag 0) and the right turn (flag 2), the stop (1) and the two
U-turns (2, 3) no longer share a state. It never reads time, commands or annotations,
and :func:`flag_step` is the one implementation used offline (extract) and online
(reproduce), decision by decision.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = [
    "FlagParams",
    "FlagState",
    "flag_step",
    "flags_from_distances",
    "ring_average",
    "sector_distances",
    "sector_masks",
]

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class FlagParams:
    """Thresholds of the flag rule (metres; ``dwell_n`` in decisions)."""

    close_m: float = 2.2
    open_m: float = 2.8
    steady_m: float = 0.08
    dwell_n: int = 7


@dataclass(frozen=True)
class FlagState:
    """What the rule remembers between decisions."""

    flag: int = 0
    closed: bool = False
    steady_run: int = 0
    dwelled: bool = False
    last: tuple[float, float, float] | None = None


def flag_step(state: FlagState, fd: float, ld: float, rd: float, p: FlagParams) -> FlagState:
    """Advance the flag rule by one decision with the new distances (m)."""
    flag, closed, run, dwelled = state.flag, state.closed, state.steady_run, state.dwelled
    if not closed and fd < p.close_m:
        closed, flag, run, dwelled = True, flag + 1, 0, False
    elif closed and fd > p.open_m:
        closed, flag, run = False, flag + 1, 0
    elif closed and not dwelled and state.last is not None:
        change = max(abs(fd - state.last[0]), abs(ld - state.last[1]), abs(rd - state.last[2]))
        run = run + 1 if change < p.steady_m else 0
        if run >= p.dwell_n:
            flag, dwelled = flag + 1, True
    return FlagState(flag, closed, run, dwelled, (fd, ld, rd))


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


def ring_average(window: npt.ArrayLike, max_range: float) -> Array:
    """Mean range per transducer over a window of scans, NaN (no echo) ignored.

    Parameters
    ----------
    window : array-like of shape (n_scans, n_transducers)
        Ranges in m, NaN where a transducer returned no echo.
    max_range : float
        Value of a transducer with no echo in the whole window.

    Returns
    -------
    ndarray of shape (n_transducers,)
    """
    w = np.asarray(window, dtype=np.float64)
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
