"""The differential-drive base: its lag, its acceleration limits and its braking."""

from __future__ import annotations

import math

import pytest

from lfdpipe.sim.diffdrive import DiffDrive


def test_a_ramped_base_reaches_the_command_at_its_acceleration_limits() -> None:
    base = DiffDrive(0.0, 0.0, 0.0, acc_mps2=1.5, ang_acc_dps2=60.0)
    assert base.ramped
    speeds, rates = [], []
    for _ in range(15):
        base.step(1.5, math.radians(7.0), 0.1, (1.0, 1.0))
        speeds.append(base.v)
        rates.append(math.degrees(base.w))
    # 0.15 m/s more each 0.1 s: 1.5 m/s after 1.0 s, then held
    assert speeds[:10] == pytest.approx([0.15 * (k + 1) for k in range(10)])
    assert speeds[10:] == pytest.approx([1.5] * 5)
    # 6 deg/s more each 0.1 s: the 7 deg/s turn after two steps
    assert rates[:3] == pytest.approx([6.0, 7.0, 7.0])
    # it stops from 1.5 m/s in 1 s, at its limit
    assert (base.braking_s(), base.brake_mps2()) == pytest.approx((1.0, 1.5))


def test_a_lagging_base_follows_its_time_constant() -> None:
    base = DiffDrive(0.0, 0.0, 0.0)
    assert not base.ramped
    for _ in range(2):
        base.step(1.0, 0.0, 0.1, (1.0, 1.0))
    # after one time constant (0.2 s): 1 - 1/e of the command
    assert base.v == pytest.approx(1.0 - math.exp(-1.0))
    # the braking that stops as soon as the lag does: v / (2 tau)
    assert base.brake_mps2() == pytest.approx(base.v / 0.4)


def test_the_base_moves_along_its_heading_and_slips_as_told() -> None:
    base = DiffDrive(1.0, 2.0, math.pi / 2, v=1.0, acc_mps2=1.0, ang_acc_dps2=1.0)
    base.step(1.0, 0.0, 0.5, (0.9, 1.0))  # the wheels give 90 % of the command
    assert base.v == pytest.approx(0.9)
    assert (base.x, base.y) == pytest.approx((1.0, 2.45))
