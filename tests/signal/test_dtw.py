from __future__ import annotations

import numpy as np
import pytest

from lfdpipe.signal.dtw import aligned_phase, phase_from_path, warping_path


@pytest.mark.parametrize("power", [0.6, 1.0, 1.6])
def test_dtw_recovers_a_time_warp(power: float) -> None:
    u = np.linspace(0.0, 1.0, 400)
    ref = np.column_stack([np.sin(3 * u), np.cos(2 * u) * u, u**2])
    g = np.linspace(0.0, 1.0, 300) ** power  # the warp: sample i of the copy is at g(i)
    copy = np.column_stack([np.sin(3 * g), np.cos(2 * g) * g, g**2])
    phase = aligned_phase(copy, ref)
    assert np.max(np.abs(phase - g)) < 0.02
    assert np.all(np.diff(phase) >= 0)


def test_path_and_phase_shapes() -> None:
    a = np.arange(10.0)
    p = warping_path(a, a)
    assert p.shape == (10, 2) and np.array_equal(p[:, 0], p[:, 1])
    assert np.allclose(phase_from_path(p, 10, 10), np.linspace(0, 1, 10))
