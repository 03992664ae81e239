"""Invalid range readings: how many, and the longest stretch without one, per transducer.

A dead sensor reads as open space (a transducer that never echoes is "max range" in
the decision window), so it must be counted, not averaged away: per transducer the
share of scans without a valid reading and the longest stretch (s) without one.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["invalid_stats"]


def invalid_stats(t_ns: npt.ArrayLike, ranges: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Per transducer: the share of invalid readings and the longest invalid stretch (s).

    Parameters
    ----------
    t_ns : array-like of shape (n_scans,)
    ranges : array-like of shape (n_scans, n_transducers)
        NaN where a transducer gave no valid reading.

    Returns
    -------
    share : ndarray of shape (n_transducers,)
    longest_s : ndarray of shape (n_transducers,)
        From the last valid reading before a stretch (or the first scan) to the next
        valid one (or the last scan).
    """
    t = np.asarray(t_ns, dtype=np.int64)
    bad = np.isnan(np.asarray(ranges, dtype=np.float64))
    share = bad.mean(axis=0) if len(t) else np.zeros(bad.shape[1])
    longest = np.zeros(bad.shape[1])
    for k in range(bad.shape[1]):
        ok = np.flatnonzero(~bad[:, k])
        if not ok.size:
            longest[k] = (t[-1] - t[0]) / 1e9 if len(t) else 0.0
            continue
        edges = np.r_[t[0], t[ok], t[-1]]
        longest[k] = float(np.diff(edges).max()) / 1e9
    return share, longest
