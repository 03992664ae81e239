"""The skim safety monitor: a collision stops execution, a deviation warns and goes on."""

from __future__ import annotations

import numpy as np

from lfdpipe.config import load_config
from lfdpipe.sim.skim import sample_frames
from lfdpipe.sim.skim_exec import Trajectory, execute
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
