"""Invalid range readings: how many, and the longest stretch without one, per transducer.

A dead sensor reads as open space (a transducer that never echoes is "max range" in
the decision window), so it must be counted, not averaged away: per transducer the
share of scans without a valid reading and the longest stretch (s) without one.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["invalid_stats", "reading_counts", "constant_longest_s"]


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


def reading_counts(raw: npt.ArrayLike, max_range: float) -> dict[str, np.ndarray]:
    """Per beam, how many raw readings were negative, not finite (+-inf) or beyond the limit.

    NaN (no reading at all) is none of them: the source's own "no echo".
    """
    r = np.asarray(raw, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        return {
            "negative": (r < 0).sum(axis=0),
            "non_finite": np.isinf(r).sum(axis=0),
            "beyond_limit": (np.isfinite(r) & (r > max_range)).sum(axis=0),
        }


def constant_longest_s(t_ns: npt.ArrayLike, ranges: npt.ArrayLike) -> np.ndarray:
    """Per beam, the longest time (s) its valid readings stayed at exactly one value.

    A real range sensor's noise moves every reading; one that repeats the same value for
    long is stuck (a dead column in a table, a frozen driver).
    """
    t = np.asarray(t_ns, dtype=np.int64)
    r = np.asarray(ranges, dtype=np.float64)
    out = np.zeros(r.shape[1])
    for k in range(r.shape[1]):
        ok = np.flatnonzero(~np.isnan(r[:, k]))
        if ok.size < 2:
            continue
        v, tk = r[ok, k], t[ok]
        change = np.flatnonzero(v[1:] != v[:-1]) + 1
        starts = np.r_[0, change]
        ends = np.r_[change - 1, len(v) - 1]
        out[k] = float((tk[ends] - tk[starts]).max()) / 1e9
    return out
