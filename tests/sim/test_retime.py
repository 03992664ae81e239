"""TOPP-RA retiming: the analytic time-optimal profile, limits held at every tick."""

from __future__ import annotations

import numpy as np
import pytest

from lfdpipe.sim.arm_exec import Trajectory
from lfdpipe.sim.retime import retime

RATE = 100.0


def _optimal(d: float, v: float, a: float) -> float:
    """The time-optimal rest-to-rest time over ``d``: a triangle, else a trapezoid."""
    return 2 * np.sqrt(d / a) if np.sqrt(a * d) <= v else d / v + v / a


def _line(d: float, n: int = 200, label: str = "move") -> tuple[Trajectory, np.ndarray]:
    """A joint moving ``d`` rad along a straight joint path, its tool 1 m per rad along x."""
    s = np.linspace(0.0, 1.0, n)
    q = np.column_stack([d * s, np.zeros(n)])
    pos = np.column_stack([q[:, 0], np.zeros(n), np.zeros(n)])
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    return Trajectory(pos, quat, [label] * n, np.tile(np.eye(3) * 1e-4, (n, 1, 1))), q


@pytest.mark.parametrize(
    ("d", "vmax", "amax", "optimal"),
    [
        (1.0, 2.0, 1.0, 2.0),  # acceleration-bound: a triangle, T = 2 sqrt(d / a)
        (4.0, 1.0, 2.0, 4.5),  # velocity-bound: a trapezoid, T = d / v + v / a
    ],
)
def test_a_straight_joint_move_takes_the_analytic_time_optimal_time(
    d: float, vmax: float, amax: float, optimal: float
) -> None:
    traj, q = _line(d)
    vel, acc = np.array([vmax, vmax]), np.array([amax, amax])
    full = retime(traj, q, vel, acc, 1.0, RATE)
    t = full.times["move"]
    assert t["time_optimal_bound"] == pytest.approx(optimal, rel=0.01)
    assert t["retimed"] == pytest.approx(optimal, abs=2.5 / RATE)  # sampled at the rate
    assert t["demonstrated"] == pytest.approx(len(q) / RATE)
    assert _optimal(d, vmax, amax) == pytest.approx(optimal)
    # at 80 % of the limits: the profile of the lower limits, no tick beyond them
    slow = retime(traj, q, vel, acc, 0.8, RATE)
    want = _optimal(d, 0.8 * vmax, 0.8 * amax)
    assert slow.times["move"]["retimed"] == pytest.approx(want, abs=2.5 / RATE)
    assert slow.times["move"]["time_optimal_bound"] == pytest.approx(optimal, rel=0.01)
    x = slow.traj.pos[:, 0]  # = the joint, 1 m per rad
    v = np.diff(x) * RATE
    a = np.diff(v) * RATE
    assert np.abs(v).max() <= 0.8 * vmax * 1.01
    assert np.abs(a).max() <= 0.8 * amax * 1.05
    assert np.abs(v).max() >= 0.8 * min(vmax, np.sqrt(amax * d)) * 0.95  # and uses them
    # from rest to rest, along the same path, the covariance carried along
    assert x[0] == 0.0 and x[-1] == pytest.approx(d) and np.all(np.diff(x) >= -1e-12)
    assert slow.traj.cov is not None and slow.traj.cov.shape == (len(x), 3, 3)
    assert set(slow.traj.label) == {"move"}


def test_each_sub_task_is_retimed_from_rest_to_rest_and_rests_are_dropped() -> None:
    a, qa = _line(1.0, label="first")
    b, qb = _line(1.0, label="second")
    still = 50  # the demonstrations rested between the two moves
    pos = np.vstack([a.pos, np.repeat(a.pos[-1:], still, axis=0), b.pos + a.pos[-1]])
    q = np.vstack([qa, np.repeat(qa[-1:], still, axis=0), qb + qa[-1]])
    labels = ["first"] * (len(qa) + still) + ["second"] * len(qb)
    traj = Trajectory(pos, np.tile([0.0, 0.0, 0.0, 1.0], (len(pos), 1)), labels)
    out = retime(traj, q, np.array([2.0, 2.0]), np.array([1.0, 1.0]), 1.0, RATE)
    assert out.times["first"]["demonstrated"] == pytest.approx((len(qa) + still) / RATE)
    for name in ("first", "second"):  # each the analytic 2 s: the rest takes no time
        assert out.times[name]["retimed"] == pytest.approx(2.0, abs=2.5 / RATE)
    x = out.traj.pos[:, 0]
    lab = np.asarray(out.traj.label)
    end = np.flatnonzero(lab == "first")[-1]
    assert x[end] == pytest.approx(1.0) and x[-1] == pytest.approx(2.0)
    assert abs(x[end] - x[end - 1]) < 1e-3  # at rest where the sub-tasks meet
    assert out.traj.cov is None
