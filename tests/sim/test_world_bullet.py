"""The reactive family's PyBullet world answers as the exact 2-D geometry does.

Real PyBullet (DIRECT) against :class:`World2D` on the corridor's scene: the beams of its
121-beam laser from 2,000 random poses in the free space, and the clearance there.
Tolerances: the walls are 0.1 mm thick boxes, so a beam meets a face up to 0.05 mm early,
more at grazing incidence; a beam that grazes a corner may pass it in one and hit it in
the other (the few beams beyond 5 cm below).
"""

from __future__ import annotations

import numpy as np
import pytest

from lfdpipe.sim.world_bullet import BulletWorld
from lfdpipe.sim.worlds import SIMULATORS, open_world
from lfdpipe.tasks import load_config
from tests.conftest import CONFIGS


@pytest.fixture(scope="module")
def corridor():  # type: ignore[no-untyped-def]
    cfg = load_config(CONFIGS / "corridor.toml")
    sc = cfg.scene
    with (
        open_world("world2d", sc.walls, sc.boxes, sc.robot_radius_m) as exact,
        open_world("pybullet", sc.walls, sc.boxes, sc.robot_radius_m) as bullet,
    ):
        yield cfg, exact, bullet


def _free_poses(n: int) -> np.ndarray:
    """Poses in the corridor around the block (x 0..12, y 0..8, block 2..10 x 2..6)."""
    rng = np.random.default_rng(7)
    out = []
    while len(out) < n:
        x, y = rng.uniform(0.05, 11.95), rng.uniform(0.05, 7.95)
        if not (1.95 <= x <= 10.05 and 1.95 <= y <= 6.05):
            out.append((x, y, rng.uniform(-np.pi, np.pi)))
    return np.asarray(out)


def test_beams_and_clearance_agree_with_the_exact_geometry(corridor) -> None:  # type: ignore[no-untyped-def]
    cfg, exact, bullet = corridor
    heads = np.radians(np.asarray(cfg.sensor.headings))
    diff, silent, clear = [], 0, []
    for x, y, yaw in _free_poses(2000):
        a = exact.ranges(x, y, yaw, heads, cfg.sensor.max_range_m)
        b = bullet.ranges(x, y, yaw, heads, cfg.sensor.max_range_m)
        silent += int((np.isnan(a) != np.isnan(b)).sum())
        both = ~np.isnan(a) & ~np.isnan(b)
        diff.append(b[both] - a[both])
        clear.append(bullet.clearance(x, y) - exact.clearance(x, y))
    d = np.abs(np.concatenate(diff))
    assert d.size > 200_000
    assert np.median(d) < 1e-4 and np.percentile(d, 99) < 5e-3
    assert (d > 0.05).mean() < 1e-4  # corner grazes only
    # an echo in one and none in the other: a corner grazed, or a wall at the range limit
    assert silent < 1e-4 * d.size
    assert np.abs(clear).max() < 1e-3


def test_a_beam_into_open_space_reads_no_echo_and_a_touching_robot_is_inside_its_radius() -> None:
    with BulletWorld([[0.0, 0.0, 4.0, 0.0]], [[2.0, 3.0, 1.0, 1.0]], 0.25) as w:
        r = w.ranges(2.0, 1.0, 0.0, np.radians([90.0, -90.0, 0.0]), 8.0)
        assert r[0] == pytest.approx(1.5, abs=1e-3)  # the box's near face, y = 2.5
        assert r[1] == pytest.approx(1.0, abs=1e-3)  # the wall, y = 0
        assert np.isnan(r[2])  # along +x nothing within 8 m
        assert np.isnan(w.ranges(2.0, 1.0, 0.0, np.radians([90.0]), 1.0)[0])  # beyond range
        assert w.clearance(2.0, 1.0) == pytest.approx(1.0, abs=1e-3)
        assert w.clearance(2.0, 0.1) < 0.25  # the cylinder overlaps the wall
        assert w.clearance(2.0, 3.0) < 0.0  # inside the box: a penetration


def test_the_simulator_names_are_the_configs_choices() -> None:
    assert SIMULATORS == ("world2d", "pybullet")
    with pytest.raises(ValueError, match="simulator 'gazebo' is not one of world2d, pybullet"):
        open_world("gazebo", [[0, 0, 1, 0]], [], 0.2)
    with pytest.raises(ValueError, match="needs walls or boxes"):
        BulletWorld([], [], 0.2)
