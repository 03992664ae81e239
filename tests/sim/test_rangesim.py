"""The simulated range sensor: cones, transducer positions, ring-down, noise, dropouts.

Geometry is checked against closed forms in a straight corridor (World2D and PyBullet),
the statistics against their stated rates over thousands of readings, and the plain
sensor against what the closed loop drew before it had a sensor model, draw for draw.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from lfdpipe.sim.rangesim import RangeSensorSim
from lfdpipe.sim.world2d import World2D
from lfdpipe.sim.worlds import open_world

# a corridor 3 m wide along +x, 40 m long, closed at x = 0 and x = 40
WALLS = [
    [0.0, -1.5, 40.0, -1.5], [0.0, 1.5, 40.0, 1.5], [0.0, -1.5, 0.0, 1.5], [40.0, -1.5, 40.0, 1.5],
]  # fmt: skip


def _world() -> World2D:
    return World2D(WALLS)


def test_a_plain_sensor_draws_what_the_closed_loop_always_drew() -> None:
    heads = tuple(np.linspace(-120.0, 120.0, 31))
    sim = RangeSensorSim(heads, 8.0, noise_m=0.01)
    assert sim.plain
    world = _world()
    got = sim.read(world, 10.0, 0.3, 0.2, np.random.default_rng(5))
    r = world.ranges(10.0, 0.3, 0.2, np.radians(np.asarray(heads)), 8.0)
    want = r + np.random.default_rng(5).normal(0.0, 0.01, r.shape)
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("simulator", ["world2d", "pybullet"])
def test_a_cone_hears_the_side_walls_a_ray_down_the_corridor_misses(simulator: str) -> None:
    with open_world(simulator, WALLS, [], 0.2) as world:
        ray = RangeSensorSim((0.0,), 10.0).true_ranges(world, 10.0, 0.0, 0.0)
        cone = RangeSensorSim((0.0,), 10.0, cone_half_deg=15.0).true_ranges(world, 10.0, 0.0, 0.0)
    assert np.isnan(ray[0])  # the end wall is 30 m away
    # the cone's edge meets a side wall at 1.5 / sin(15 deg) = 5.80 m; Bullet's ray meets
    # the wall's thin box at grazing incidence within 5 mm of it (measured 3 mm short)
    tol = 1e-9 if simulator == "world2d" else 5e-3
    assert cone[0] == pytest.approx(1.5 / math.sin(math.radians(15.0)), abs=tol)


def test_each_beam_starts_at_its_transducer() -> None:
    # two transducers 0.2 m ahead and 0.1 m to the left of the centre, facing +x and +y
    sim = RangeSensorSim((0.0, 90.0), 50.0, offsets_m=((0.2, 0.0), (0.0, 0.1)))
    r = sim.true_ranges(_world(), 35.0, 0.0, 0.0)
    np.testing.assert_allclose(r, [40.0 - 35.2, 1.5 - 0.1], atol=1e-9)
    # turned to face -x: the first looks at the wall at x = 0 from 0.2 m nearer it, the
    # second, 0.1 m towards -y now, at the wall at y = -1.5
    r = sim.true_ranges(_world(), 5.0, 0.0, math.pi)
    np.testing.assert_allclose(r, [5.0 - 0.2, 1.5 - 0.1], atol=1e-9)


def test_ring_down_and_dropouts_lose_readings_at_their_rates() -> None:
    heads = tuple(float(a) for a in np.linspace(-180.0, 170.0, 36))
    near = RangeSensorSim((90.0,), 5.0, min_range_m=0.1)
    # 0.05 m from the left wall: inside the ring-down
    assert np.isnan(near.read(_world(), 10.0, 1.45, 0.0, np.random.default_rng(0))[0])
    assert near.read(_world(), 10.0, 1.2, 0.0, np.random.default_rng(0))[0] == 0.30000000000000004
    drop = RangeSensorSim(heads, 5.0, dropout=0.2)
    rng = np.random.default_rng(1)
    ideal = RangeSensorSim(heads, 5.0).true_ranges(_world(), 10.0, 0.0, 0.0)
    reads = np.array([drop.read(_world(), 10.0, 0.0, 0.0, rng) for _ in range(500)])
    echoes = np.isfinite(ideal)
    lost = np.isnan(reads[:, echoes]).mean()
    # 500 x 34 readings with an echo: the binomial's std is 0.003
    assert lost == pytest.approx(0.2, abs=0.015)
    assert np.isnan(reads[:, ~echoes]).all()  # no echo stays no echo


def test_the_noise_grows_with_the_range_as_stated() -> None:
    sim = RangeSensorSim((0.0, 90.0), 50.0, noise_m=0.01, noise_rel=0.02)
    rng = np.random.default_rng(2)
    reads = np.array([sim.read(_world(), 10.0, 0.0, 0.0, rng) for _ in range(4000)])
    true = np.array([30.0, 1.5])
    np.testing.assert_allclose(reads.mean(axis=0), true, atol=0.03)
    # std 0.01 + 0.02 r: 0.61 m at 30 m, 0.04 m at 1.5 m (sampling error ~1.1 %)
    np.testing.assert_allclose(reads.std(axis=0), 0.01 + 0.02 * true, rtol=0.05)


def test_offsets_must_match_the_beams() -> None:
    with pytest.raises(ValueError, match="offsets_m has 1 entries for 2 beams"):
        RangeSensorSim((0.0, 90.0), 5.0, offsets_m=((0.0, 0.0),))
