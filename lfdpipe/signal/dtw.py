"""Dynamic time warping onto a reference (thesis §3.2.4: time alignment for GMR).

The warping path comes from ``dtaidistance`` (C implementation; ~5 ms for two
1000-sample 3-D series here, 4x faster than dtw-python or numpy). Note from our field
notes: its C ``warping_path`` uses the squared Euclidean inner distance whatever
``inner_dist`` says - harmless for the path, but the distance it reports is squared.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["warping_path", "phase_from_path", "aligned_phase"]


def warping_path(series: npt.ArrayLike, reference: npt.ArrayLike) -> npt.NDArray[np.int64]:
    """DTW path between ``series`` (n, d) and ``reference`` (m, d): pairs (i, j), shape (k, 2)."""
    from dtaidistance import dtw, dtw_ndim

    s = np.ascontiguousarray(series, dtype=np.float64)
    r = np.ascontiguousarray(reference, dtype=np.float64)
    if s.ndim == 2 and s.shape[1] == 1:
        s, r = s[:, 0].copy(), r[:, 0].copy()
    # use_c: the default is a Python loop, ~400x slower (13.7 s vs 33 ms at 2000 x 1900)
    if s.ndim == 1:
        path = dtw.warping_path(s, r, use_c=True)
    else:
        path = dtw_ndim.warping_path(s, r, use_c=True)
    return np.asarray(path, dtype=np.int64)


def phase_from_path(path: npt.ArrayLike, n: int, m: int) -> npt.NDArray[np.float64]:
    """Phase in [0, 1] of each of the ``n`` samples: its mean matched reference index / (m - 1)."""
    p = np.asarray(path, dtype=np.int64)
    total = np.bincount(p[:, 0], weights=p[:, 1], minlength=n)
    count = np.bincount(p[:, 0], minlength=n)
    ref = total / np.maximum(count, 1)
    return np.asarray(ref / max(m - 1, 1), dtype=np.float64)


def aligned_phase(series: npt.ArrayLike, reference: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Phase of every sample of ``series`` on the time axis of ``reference`` (DTW)."""
    s = np.asarray(series, dtype=np.float64)
    r = np.asarray(reference, dtype=np.float64)
    return phase_from_path(warping_path(s, r), len(s), len(r))
