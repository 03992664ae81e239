"""The 2-D world's distance to the demonstrated paths: the pruned search against every segment."""

from __future__ import annotations

import numpy as np
import pytest

from lfdpipe.sim.world2d import PathIndex, path_distance


def _walk(rng: np.random.Generator, n: int, step: float) -> np.ndarray:
    """A random polyline of ``n`` vertices, steps up to ``step`` m (some of them zero)."""
    steps = rng.uniform(-step, step, size=(n, 2))
    steps[rng.random(n) < 0.05] = 0.0  # a robot standing still logs the same pose again
    return np.cumsum(steps, axis=0)


@pytest.mark.parametrize("seed", range(6))
def test_the_nearest_path_is_every_paths_minimum_to_the_bit(seed: int) -> None:
    rng = np.random.default_rng(seed)
    paths = [_walk(rng, int(rng.integers(2, 400)), float(rng.uniform(0.01, 2.0))) for _ in range(7)]
    # points on, near and far from the paths (a robot lost 50 m away)
    points = np.concatenate([
        rng.uniform(-20, 20, size=(300, 2)),
        paths[0][:: max(1, len(paths[0]) // 40)] + rng.normal(0, 0.05, size=(1, 2)),
        rng.uniform(-50, 50, size=(20, 2)) + 100.0,
    ])  # fmt: skip
    want = np.min([path_distance(points, p) for p in paths], axis=0)
    got = PathIndex(paths).nearest(points)
    assert np.array_equal(got, want)


def test_a_single_pose_path_is_no_path_and_no_path_is_infinitely_far() -> None:
    line = np.array([[0.0, 0.0], [10.0, 0.0]])
    index = PathIndex([np.array([[5.0, 5.0]]), line])  # one pose: no segment
    assert np.array_equal(index.nearest(np.array([[5.0, 3.0], [-3.0, 4.0]])), [3.0, 5.0])
    assert np.isinf(PathIndex([np.array([[1.0, 1.0]])]).nearest(np.zeros((1, 2)))).all()
