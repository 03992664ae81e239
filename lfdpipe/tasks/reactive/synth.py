"""A simulated operator driving a differential-drive robot by wall following, logged as ROS 2.

The world is the reactive config's ``[scene]`` in its simulator
(:mod:`lfdpipe.sim.worlds`); the robot carries the ``[sensor]`` (a 2-D laser scanner:
``sensor_msgs/LaserScan``). Operator model (``[operator]``): at every scan it judges the
scan it saw ``reaction_delay_s`` ago - the nearest echo within ``front_deg`` of straight
ahead, and the nearest within 10 deg of its ``side`` - and picks one of four actions:
turn away from the wall when the front is closer than ``turn_front_m``; else veer
towards the wall or away from it when more than ``band_m`` off ``wall_distance_m``; else
keep going. Each action drives its ``[actions.commands]`` entry; the robot follows with
a first-order lag and wheel slip.

Topics: ``/scan`` (sensor_msgs/msg/LaserScan, ``inf`` = no echo, REP 117), ``/cmd_vel``
(geometry_msgs/msg/Twist), ``/odom`` (nav_msgs/msg/Odometry, the true pose), ``/tf``,
``/teleop/action`` (std_msgs/msg/String: the action the operator chose - the label to
learn from) and ``/teleop/annotation`` (std_msgs/msg/String, JSON: the action the same
rule picks from the true, undelayed scan - ground truth for scoring only).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lfdpipe.errors import InputError
from lfdpipe.io.rollouts import EPOCH_NS
from lfdpipe.io.ros2write import Ros2McapWriter
from lfdpipe.sim.diffdrive import DiffDrive
from lfdpipe.sim.rangesim import RangeSensorSim
from lfdpipe.sim.rosout import StampedLog
from lfdpipe.sim.world2d import RouteProgress
from lfdpipe.sim.worlds import RangeWorld, open_world
from lfdpipe.tasks.reactive.config import ReactiveConfig, Sensor, sensor_kind

__all__ = [
    "robot_at", "record_reactive_demo", "ReactiveDemoStats", "world_of", "sensor_sim", "TOPICS",
]  # fmt: skip

#: (topic, type, rate, content) of a recorded log.
TOPICS = (
    ("/scan", "sensor_msgs/msg/LaserScan", "scan rate", "2-D laser scan, robot frame"),
    ("/cmd_vel", "geometry_msgs/msg/Twist", "scan rate", "the operator's commands"),
    ("/odom", "nav_msgs/msg/Odometry", "scan rate", "the robot's pose"),
    ("/tf", "tf2_msgs/msg/TFMessage", "scan rate", "odom -> base_link"),
    ("/teleop/action", "std_msgs/msg/String", "scan rate", "the action the operator chose"),
    ("/teleop/annotation", "std_msgs/msg/String", "scan rate", "ground truth (JSON)"),
)


def world_of(cfg: ReactiveConfig) -> RangeWorld:
    """Return the world of a config's ``[scene]`` in its simulator (close it when done)."""
    sc = cfg.scene
    return open_world(sc.simulator, sc.geometry.walls, sc.geometry.boxes, sc.robot_radius_m)


def robot_at(cfg: ReactiveConfig, x: float, y: float, yaw: float) -> DiffDrive:
    """Return the robot of ``[scene]`` at a pose (yaw in rad), standing still."""
    sc = cfg.scene
    return DiffDrive(x, y, yaw, acc_mps2=sc.accel_mps2, ang_acc_dps2=sc.turn_accel_dps2)


def sensor_sim(cfg: ReactiveConfig) -> RangeSensorSim:
    """Return the simulated ``[sensor]`` with the imperfections ``[scene]`` gives it.

    Beams start at the sensor's ``positions_m`` when it lists them (a ring of
    transducers), otherwise at the robot's centre.
    """
    sen, sc = cfg.sensor, cfg.scene
    offsets = sen.positions_m if sensor_kind(sen.kind).per_heading == "positions_m" else ()
    return RangeSensorSim(
        sen.headings, sen.max_range_m, offsets, sc.beam_cone_deg, sc.min_range_m,
        sc.range_noise_m, sc.range_noise_rel, sc.dropout,
    )  # fmt: skip


@dataclass(frozen=True)
class ReactiveDemoStats:
    """What one recorded demonstration holds."""

    duration_s: float
    messages: dict[str, int]
    collisions: int
    actions: dict[str, int]
    lap: bool


def _scan_msg(sensor: Sensor, ranges: np.ndarray, dt: float) -> dict[str, Any]:
    """Build a LaserScan of ``ranges`` (NaN: no echo, sent as inf per REP 117)."""
    return {
        "header": {"frame_id": "base_laser"},
        "angle_min": math.radians(sensor.angle_min_deg),
        "angle_max": math.radians(sensor.angle_max_deg),
        "angle_increment": math.radians(
            (sensor.angle_max_deg - sensor.angle_min_deg) / (sensor.beams - 1)
        ),
        "scan_time": dt,
        "range_min": 0.05,
        "range_max": sensor.max_range_m,
        "ranges": np.where(np.isnan(ranges), np.inf, ranges).astype(np.float32),
    }


class _Rule:
    """The operator's choice from one scan (ranges in m, NaN = no echo)."""

    def __init__(self, cfg: ReactiveConfig, headings_deg: np.ndarray) -> None:
        op = cfg.operator
        self.op = op
        side = -90.0 if op.side == "right" else 90.0
        self.front = np.abs(headings_deg) <= op.front_deg
        self.side = np.abs(headings_deg - side) <= 10.0
        if not self.front.any() or not self.side.any():
            raise InputError("[operator] the sensor has no beam ahead or to the side")
        self.max_range = cfg.sensor.max_range_m

    def __call__(self, r: np.ndarray) -> str:
        full = np.where(np.isnan(r), self.max_range, r)
        front, side = float(full[self.front].min()), float(full[self.side].min())
        keep, toward, away, turn = self.op.actions
        if front < self.op.turn_front_m:
            return turn
        if side > self.op.wall_distance_m + self.op.band_m:
            return toward
        if side < self.op.wall_distance_m - self.op.band_m:
            return away
        return keep


def check_synth(cfg: ReactiveConfig) -> None:
    """Raise InputError unless the config can be simulated (a laser, a scene, commands)."""
    if cfg.sensor.kind != "laserscan":
        raise InputError(
            f"lfd synth simulates a laserscan sensor, [sensor] kind is {cfg.sensor.kind!r}"
        )
    if not cfg.scene.given:
        raise InputError("lfd synth needs a [scene] with walls or boxes, starts and waypoints")
    missing = [a for a in cfg.operator.actions if a not in cfg.actions.commands]
    if missing:
        raise InputError(f"[operator] action {missing[0]!r} has no [actions.commands] entry")


def record_reactive_demo(
    cfg: ReactiveConfig, seed: int, index: int, path: Path
) -> ReactiveDemoStats:
    """Drive one lap from start pose ``index`` (jittered) and write it to ``path``."""
    check_synth(cfg)
    with world_of(cfg) as world:
        return _record(world, cfg, seed, index, path)


def _record(
    world: RangeWorld, cfg: ReactiveConfig, seed: int, index: int, path: Path
) -> ReactiveDemoStats:
    sc, op, sen = cfg.scene, cfg.operator, cfg.sensor
    rng = np.random.default_rng(seed)
    heads = np.asarray(sen.headings, dtype=np.float64)
    beams = sensor_sim(cfg)
    rule = _Rule(cfg, heads)
    x0, y0, yaw0 = sc.geometry.starts[index % len(sc.geometry.starts)]
    robot = robot_at(
        cfg,
        x0 + rng.normal(0, op.start_jitter_m),
        y0 + rng.normal(0, op.start_jitter_m),
        math.radians(yaw0 + rng.normal(0, op.start_jitter_deg)),
    )
    route = RouteProgress(sc.geometry.waypoints, sc.close_loop, robot.x, robot.y)
    dt = 1.0 / sc.scan_rate_hz
    delay = int(round(rng.uniform(*op.reaction_delay_s) * sc.scan_rate_hz))
    seen: list[np.ndarray] = []
    actions: dict[str, int] = {}
    collisions = 0
    n_steps = int(sc.time_limit_s * sc.scan_rate_hz)
    with Ros2McapWriter(path) as out:
        log = StampedLog(out, rng, EPOCH_NS, op.stamp_jitter_s)
        step = 0
        for step in range(n_steps):
            t = step * dt
            done = route.update(robot.x, robot.y)
            true = beams.true_ranges(world, robot.x, robot.y, robot.yaw)
            meas = beams.measure(true, rng)
            seen.append(meas)
            action = rule(seen[max(0, len(seen) - 1 - delay)])
            truth = rule(true)
            actions[action] = actions.get(action, 0) + 1
            lin, ang_deg = cfg.actions.commands[action]
            ang = math.radians(ang_deg)
            log.emit("/scan", "sensor_msgs/msg/LaserScan", _scan_msg(sen, meas, dt), t)
            twist = {"linear": {"x": lin}, "angular": {"z": ang}}
            log.emit("/cmd_vel", "geometry_msgs/msg/Twist", twist, t)
            log.emit("/teleop/action", "std_msgs/msg/String", {"data": action}, t)
            note = {"action": truth, "x": round(robot.x, 4), "y": round(robot.y, 4)}
            log.emit("/teleop/annotation", "std_msgs/msg/String", {"data": json.dumps(note)}, t)
            log.odometry("/odom", t, robot.x, robot.y, robot.yaw, robot.v, robot.w)
            slip = (1 + rng.normal(0, op.wheel_slip), 1 + rng.normal(0, op.wheel_slip))
            if done:  # the lap's last pose is logged, then the operator stops
                break
            robot.step(lin, ang, dt, slip)
            if world.clearance(robot.x, robot.y) < sc.robot_radius_m:
                collisions += 1
                break
    return ReactiveDemoStats((step + 1) * dt, log.counts, collisions, actions, route.done)
