"""Smoothers, registered by name, each with a causal variant for online use.

- ``average``: the paper's mean of the last N readings (causal by construction; the
  zero-phase variant centres the window).
- ``savgol``: Savitzky-Golay polynomial fit; the causal variant evaluates the fit at the
  newest sample of each trailing window.
- ``butter``: Butterworth low-pass; zero-phase ``filtfilt`` offline, ``lfilter`` online.

All take ``x`` of shape (n_samples,) or (n_samples, n_features), smooth along axis 0,
ignore nothing (NaNs propagate: fill gaps first) and return float64 arrays of the same
shape. A causal smoother's output at sample k depends on samples <= k only.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["SMOOTHERS", "smooth", "check_window", "min_samples"]

Array = npt.NDArray[np.float64]


def check_window(n_samples: int, window: int, name: str) -> None:
    """Raise ValueError when a signal is too short for a smoothing window."""
    if n_samples < window:
        raise ValueError(f"{name} needs at least {window} samples, got {n_samples}")


def _average(x: Array, causal: bool, window: int = 10, **_: Any) -> Array:
    c = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), x]), axis=0)
    out = np.empty_like(x)
    n = x.shape[0]
    idx = np.arange(n)
    if causal:
        lo = np.maximum(idx - window + 1, 0)
        hi = idx + 1
    else:
        half = window // 2
        lo = np.maximum(idx - half, 0)
        hi = np.minimum(idx - half + window, n)
    out[:] = (c[hi] - c[lo]) / (hi - lo)[:, None]
    return out


def _savgol(x: Array, causal: bool, window: int = 11, order: int = 3, **_: Any) -> Array:
    # scipy.signal takes about a second to import: only a smoother that uses it loads it
    from scipy import signal as sps

    if not causal:
        return np.asarray(sps.savgol_filter(x, window, order, axis=0, mode="interp"))
    # the fit over the trailing window evaluated at its newest sample
    coeffs = sps.savgol_coeffs(window, order, pos=window - 1, use="dot")
    out = np.empty_like(x)
    for k in range(x.shape[0]):
        if k + 1 < window:
            out[k] = x[: k + 1].mean(axis=0)
        else:
            out[k] = coeffs @ x[k + 1 - window : k + 1]
    return out


def _butter(
    x: Array, causal: bool, cutoff_hz: float = 2.0, order: int = 4, rate_hz: float = 100.0, **_: Any
) -> Array:
    from scipy import signal as sps

    sos = sps.butter(order, cutoff_hz, btype="low", fs=rate_hz, output="sos")
    if causal:
        zi = sps.sosfilt_zi(sos)[:, :, None] * x[0][None, None, :]
        return np.asarray(sps.sosfilt(sos, x, axis=0, zi=zi)[0])
    return np.asarray(sps.sosfiltfilt(sos, x, axis=0))


SMOOTHERS: dict[str, Callable[..., Array]] = {
    "average": _average,
    "savgol": _savgol,
    "butter": _butter,
}


def min_samples(name: str, params: dict[str, Any]) -> int:
    """Fewest samples a smoother needs."""
    if name == "butter":
        return 3 * (2 * int(params.get("order", 4)) + 1)
    return int(params.get("window", 10 if name == "average" else 11))


def smooth(x: npt.ArrayLike, name: str, causal: bool = False, **params: Any) -> Array:
    """Smooth ``x`` along axis 0 with the registered smoother ``name``.

    Parameters
    ----------
    x : array-like of shape (n_samples,) or (n_samples, n_features)
    name : str
        ``average``, ``savgol`` or ``butter``.
    causal : bool
        Use the online variant (output k depends on samples <= k only).
    **params
        The smoother's parameters (``window``, ``order``, ``cutoff_hz``, ``rate_hz``).

    Returns
    -------
    ndarray of float64, same shape as ``x``

    Raises
    ------
    ValueError
        For an unknown smoother or a signal shorter than the smoother needs.
    """
    if name not in SMOOTHERS:
        raise ValueError(f"unknown smoother {name!r}; known: {', '.join(SMOOTHERS)}")
    arr = np.asarray(x, dtype=np.float64)
    flat = arr.ndim == 1
    x2 = arr[:, None] if flat else arr
    check_window(x2.shape[0], min_samples(name, params), f"smoother {name!r}")
    out = SMOOTHERS[name](x2, causal, **params)
    return out[:, 0] if flat else out
