from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lfdpipe.signal.smooth import SMOOTHERS, smooth

PARAMS = {
    "average": {"window": 10},
    "savgol": {"window": 11, "order": 3},
    "butter": {"cutoff_hz": 2.0, "order": 4, "rate_hz": 100.0},
}


@settings(max_examples=30, deadline=None)
@given(
    value=st.floats(-1e3, 1e3, allow_nan=False),
    n=st.integers(40, 300),
    name=st.sampled_from(sorted(SMOOTHERS)),
    causal=st.booleans(),
)
def test_constant_stays_constant(value: float, n: int, name: str, causal: bool) -> None:
    out = smooth(np.full(n, value), name, causal=causal, **PARAMS[name])
    assert np.allclose(out, value, atol=1e-9 * max(1.0, abs(value)))


@pytest.mark.parametrize("name", sorted(SMOOTHERS))
@settings(max_examples=20, deadline=None)
@given(k=st.integers(0, 199), bump=st.floats(0.1, 100.0))
def test_causal_smoother_never_reads_the_future(name: str, k: int, bump: float) -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(200, 2))
    y = x.copy()
    y[k] += bump
    a = smooth(x, name, causal=True, **PARAMS[name])
    b = smooth(y, name, causal=True, **PARAMS[name])
    assert np.array_equal(a[:k], b[:k])
    assert not np.allclose(a[k:], b[k:])


def test_zero_phase_keeps_a_slow_sine_in_place() -> None:
    t = np.arange(0, 10, 0.01)
    clean = np.sin(2 * np.pi * 0.2 * t)
    x = clean + 0.05 * np.random.default_rng(1).normal(size=t.size)
    for name in ("savgol", "butter"):
        y = smooth(x, name, **PARAMS[name])
        lags = range(-20, 21)
        best = max(lags, key=lambda k: float(np.dot(np.roll(y, k)[50:-50], clean[50:-50])))
        assert best == 0  # no phase shift
        assert np.max(np.abs(y - clean)[50:-50]) < 0.1


def test_too_short_and_unknown() -> None:
    with pytest.raises(ValueError, match="needs at least 10 samples, got 5"):
        smooth(np.zeros(5), "average", window=10)
    with pytest.raises(ValueError, match="unknown smoother 'median'"):
        smooth(np.zeros(50), "median")
