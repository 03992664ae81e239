"""The skim executor: a collision stops, a deviation warns, joints keep their speed limits."""

from __future__ import annotations

import numpy as np
import pytest

from lfdpipe.errors import InputError
from lfdpipe.sim._bullet import bullet_client
from lfdpipe.sim.arm_exec import Control
from lfdpipe.sim.skim import SkimWorld, sample_frames
from lfdpipe.sim.skim_exec import SkimRollout, Trajectory, execute
from lfdpipe.tasks import load_config
from tests.conftest import CONFIGS


def line(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)[:, None]
    return a * (1 - s) + b * s


def test_driving_into_the_bath_wall_stops_with_an_event() -> None:
    cfg = load_config(CONFIGS / "skim.toml")
    frames = sample_frames(cfg.scene, np.random.default_rng(0))
    cx, cy = cfg.scene.bath_center
    start = np.array([cx, cy, cfg.scene.zinc_level_m + 0.15])
    # straight down and then sideways through the +y wall at the zinc level
    wall_y = cy + cfg.scene.bath_size[1] / 2 + 0.05
    pos = np.vstack([
        line(start, np.r_[cx, cy, cfg.scene.zinc_level_m], 150),
        line(np.r_[cx, cy, cfg.scene.zinc_level_m], np.r_[cx, wall_y, cfg.scene.zinc_level_m], 400),
    ])  # fmt: skip
    n = len(pos)
    traj = Trajectory(pos, np.zeros(n), np.zeros(n), ["T2"] * n)
    r = execute(cfg.scene, frames, traj, np.random.default_rng(1), balls=False)
    assert r.stopped
    stop = [e for e in r.events if e["kind"] == "collision_stop"]
    assert len(stop) == 1 and stop[0]["obstacle"] == "bath_wall"
    assert len(r.t) < n  # it did not go on after the stop
    # the tool stopped at the wall, not through it
    assert r.executed[-1, 1] < wall_y


def test_deviation_from_the_gmr_mean_warns_and_continues() -> None:
    cfg = load_config(CONFIGS / "skim.toml")
    frames = sample_frames(cfg.scene, np.random.default_rng(0))
    cx, cy = cfg.scene.bath_center
    z = cfg.scene.zinc_level_m + 0.12
    mean = line(np.r_[cx, cy - 0.1, z], np.r_[cx, cy + 0.1, z], 300)
    n = len(mean)
    cov = np.tile(np.eye(3) * 0.005**2, (n, 1, 1))  # 5 mm standard deviation
    pushed = mean.copy()
    pushed[100:200, 2] += 0.05  # the arm is pushed 5 cm off the GMR mean for a stretch
    traj = Trajectory(pushed, np.zeros(n), np.zeros(n), ["T2"] * n, cov, mean)
    r = execute(cfg.scene, frames, traj, np.random.default_rng(2), balls=False)
    assert not r.stopped and len(r.t) == n  # a warning does not stop execution
    warnings = [e for e in r.events if e["kind"] == "deviation_warning"]
    assert len(warnings) == 1  # once per excursion
    assert 1.0 < warnings[0]["t_s"] < 1.3 and warnings[0]["distance_m"] > 0.01
    assert r.mahalanobis[150] > 4 and r.mahalanobis[50] < 4
    # following the mean itself: no warning
    calm = execute(
        cfg.scene,
        frames,
        Trajectory(mean, np.zeros(n), np.zeros(n), ["T2"] * n, cov),
        np.random.default_rng(2),
        balls=False,
    )
    assert calm.events == []


KUKA_DPS = (85.0, 85.0, 100.0, 75.0, 130.0, 135.0, 135.0)


def test_joints_are_held_to_their_velocity_limits() -> None:
    cfg = load_config(CONFIGS / "skim.toml")
    frames = sample_frames(cfg.scene, np.random.default_rng(0))
    cx, cy = cfg.scene.bath_center
    z = cfg.scene.zinc_level_m + 0.15
    a, b = np.r_[cx, cy - 0.15, z], np.r_[cx, cy + 0.15, z]
    # hold, then 0.3 m in 0.2 s (1.5 m/s: the demonstrations peak near 0.5 m/s), then hold
    pos = np.vstack([line(a, a, 50), line(a, b, 20), line(b, b, 160)])
    n = len(pos)
    traj = Trajectory(pos, np.zeros(n), np.zeros(n), ["T2"] * n)

    def run(dps: tuple[float, ...]) -> SkimRollout:
        control = Control(joint_speed_limits=tuple(np.radians(dps)))
        return execute(cfg.scene, frames, traj, np.random.default_rng(1), control, balls=False)

    held = run(KUKA_DPS)
    free = run(tuple(10 * v for v in KUKA_DPS))
    # unlimited, the move needs more than the iiwa's joints give; held, they stay within
    assert max(10 * u for u in free.joint_speed_use) > 1.2
    assert max(held.joint_speed_use) <= 1.05
    assert held.joint_speed_limits == [round(float(np.radians(v)), 6) for v in KUKA_DPS]
    # so the held arm lags behind the command, and catches up once it holds still
    lag = np.linalg.norm(held.executed - held.commanded, axis=1)
    lag_free = np.linalg.norm(free.executed - free.commanded, axis=1)
    assert lag[50:120].max() > lag_free[50:120].max() + 0.02
    assert lag[-1] < 0.005 and lag_free[-1] < 0.005


def test_a_limit_per_joint_is_checked() -> None:
    cfg = load_config(CONFIGS / "skim.toml")
    frames = sample_frames(cfg.scene, np.random.default_rng(0))
    pos = np.tile(np.r_[0.5, 0.0, 0.4], (5, 1))
    traj = Trajectory(pos, np.zeros(5), np.zeros(5), ["T1"] * 5)
    with pytest.raises(InputError, match=r"joint_speed_limits_dps: expected 7 positive limits"):
        one_limit = Control(joint_speed_limits=(1.0,))
        execute(cfg.scene, frames, traj, np.random.default_rng(1), one_limit)


def test_the_start_posture_keeps_the_wrist_off_its_limit() -> None:
    cfg = load_config(CONFIGS / "skim.toml")
    frames = sample_frames(cfg.scene, np.random.default_rng(502))
    home = np.r_[0.295, -0.337, 0.552]  # where the learned T1 of that scene starts
    with bullet_client(False) as cid:
        world = SkimWorld(cid, cfg.scene, frames, np.random.default_rng(0), balls=False)
        world.set_joints(world.joint_targets(home, frames.yaw1))  # one solve from rest
        one = float(np.linalg.norm(world.tcp_pose()[0] - home))
        q = np.asarray(world.start_joints(home, frames.yaw1))
        best = float(np.linalg.norm(world.tcp_pose()[0] - home))
        margin = np.minimum(q - world.robot.lower, world.robot.upper - q)
    assert one > 0.01  # one solve from rest ends with the wrist at its limit, off the pose
    assert best < 0.005 and np.degrees(margin.min()) > 10.0
