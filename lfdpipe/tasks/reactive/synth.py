"""A simulated demonstrator driving a differential-drive robot in the scene, logged as ROS 2.

The world is the reactive config's ``[scene]`` in its simulator
(:mod:`lfdpipe.sim.worlds`); the robot carries the ``[sensor]``, simulated with the
imperfections of ``[scene]``. The demonstrator is ``[operator] kind``
(:mod:`lfdpipe.tasks.reactive.demonstrators`: the family's wall follower; a plugin's
own): at every scan it sees the robot's true pose and the reading and drives; the
robot follows its commands with a first-order lag or acceleration limits and wheel
slip. A run ends when the route of ``[scene]`` is done (or the demonstrator is), at a
collision or at ``time_limit_s``.

Topics (:class:`ReactiveLog`, names from ``[ingest.topics]``): the sensor's reading in
its kind's message (a ``sensor_msgs/LaserScan`` on ``/scan``, ``inf`` = no echo, REP
117; a ROSARIA ``sensor_msgs/PointCloud``), ``/cmd_vel`` (geometry_msgs/msg/Twist),
``/odom`` (nav_msgs/msg/Odometry, the true pose), ``/tf``, ``/teleop/action``
(std_msgs/msg/String: the action the demonstrator chose - the label to learn from) and
``/teleop/annotation`` (std_msgs/msg/String, JSON: the action its rule picks from the
true, undelayed reading - ground truth for scoring only).
"""

from __future__ import annotations

import json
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
from lfdpipe.tasks.reactive.config import Act, ReactiveConfig, demonstrator, sensor_kind

__all__ = [
    "robot_at", "record_reactive_demo", "ReactiveDemoStats", "ReactiveLog", "world_of",
    "sensor_sim", "TOPICS",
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


class ReactiveLog(StampedLog):
    """A run of the robot written as its raw log: the topics ``[ingest.topics]`` names.

    Per scan: the sensor's reading in its kind's message (``[sensor] signal``), the
    command (``actions.command_signal``), the action label (``actions.signal``, when
    ``actions.source = "labels"``), the annotation (``actions.truth``, JSON) and the
    pose as odometry (``pose``) with its ``/tf``. A signal without a topic is not
    written. ``lfd synth``'s demonstrations and ``lfd improve``'s corrections are
    written by it, so both hold what ingest reads.
    """

    def __init__(
        self, out: Ros2McapWriter, rng: np.random.Generator, t0_ns: int, cfg: ReactiveConfig
    ) -> None:
        super().__init__(out, rng, t0_ns, cfg.operator.stamp_jitter_s)
        kind = sensor_kind(cfg.sensor.kind)
        if kind.message is None:
            raise InputError(f"a {cfg.sensor.kind} sensor cannot be simulated ([sensor] kind)")
        self.message = kind.message
        self.sensor = cfg.sensor
        self.period_s = 1.0 / cfg.scene.scan_rate_hz
        topics, act = cfg.ingest.topics, cfg.actions
        self.topic = {
            "sensor": topics.get(cfg.sensor.signal, "/scan"),
            "cmd": topics.get(act.command_signal, "/cmd_vel"),
            "label": topics.get(act.signal, "/teleop/action") if act.source == "labels" else "",
            "note": topics.get(act.truth, "/teleop/annotation") if act.truth else "",
            "pose": topics.get("pose", "/odom"),
        }

    def scan(
        self, t: float, reading: np.ndarray, act: Act, note: dict[str, Any], robot: DiffDrive
    ) -> None:
        """Write one scan's messages: the reading, the command, the label, the note, the pose."""
        typename, msg = self.message(self.sensor, reading, self.period_s)
        self.emit(self.topic["sensor"], typename, msg, t)
        twist = {"linear": {"x": act.lin}, "angular": {"z": act.ang}}
        self.emit(self.topic["cmd"], "geometry_msgs/msg/Twist", twist, t)
        if self.topic["label"]:
            self.emit(self.topic["label"], "std_msgs/msg/String", {"data": act.action}, t)
        if self.topic["note"]:
            msg = {"data": json.dumps(note)}
            self.emit(self.topic["note"], "std_msgs/msg/String", msg, t)
        self.odometry(self.topic["pose"], t, robot.x, robot.y, robot.yaw, robot.v, robot.w)


def topic_rows(cfg: ReactiveConfig) -> tuple[tuple[str, str, str, str], ...]:
    """Return the (topic, type, rate, content) rows of the logs :class:`ReactiveLog` writes."""
    kind = sensor_kind(cfg.sensor.kind)
    if kind.message is None:
        return TOPICS
    n = len(cfg.sensor.headings)
    typename = kind.message(cfg.sensor, np.full(n, np.nan), 1.0 / cfg.scene.scan_rate_hz)[0]
    topics, act = cfg.ingest.topics, cfg.actions
    what = "2-D laser scan" if cfg.sensor.kind == "laserscan" else f"{cfg.sensor.kind} readings"
    rate = "scan rate"
    rows = [
        (topics.get(cfg.sensor.signal, "/scan"), typename, rate, f"{what}, robot frame"),
        (topics.get(act.command_signal, "/cmd_vel"), "geometry_msgs/msg/Twist", rate,
         "the operator's commands"),
        (topics.get("pose", "/odom"), "nav_msgs/msg/Odometry", rate, "the robot's pose"),
        ("/tf", "tf2_msgs/msg/TFMessage", rate, "odom -> base_link"),
    ]  # fmt: skip
    if act.source == "labels":
        rows.append((topics.get(act.signal, "/teleop/action"), "std_msgs/msg/String", rate,
                     "the action the operator chose"))  # fmt: skip
    if act.truth:
        rows.append((topics.get(act.truth, "/teleop/annotation"), "std_msgs/msg/String", rate,
                     "ground truth (JSON)"))  # fmt: skip
    return tuple(rows)


def check_synth(cfg: ReactiveConfig) -> None:
    """Raise InputError unless the config can be simulated (a sensor kind, a scene)."""
    if sensor_kind(cfg.sensor.kind).message is None:
        raise InputError(
            f"lfd synth cannot simulate a {cfg.sensor.kind} sensor ([sensor] kind): "
            "laserscan and pointcloud can be"
        )
    if not cfg.scene.given:
        raise InputError("lfd synth needs a [scene] with walls or boxes, starts and waypoints")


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
    sc, op = cfg.scene, cfg.operator
    rng = np.random.default_rng(seed)
    beams = sensor_sim(cfg)
    demo = demonstrator(op.kind)
    (x0, y0, yaw0), run = demo.begin(cfg, rng, index)
    robot = robot_at(cfg, x0, y0, yaw0)
    route = RouteProgress(sc.geometry.waypoints, sc.close_loop, robot.x, robot.y)
    dt = 1.0 / sc.scan_rate_hz
    actions: dict[str, int] = {}
    collisions = 0
    n_steps = int(sc.time_limit_s * sc.scan_rate_hz)
    with Ros2McapWriter(path) as out:
        log = ReactiveLog(out, rng, EPOCH_NS, cfg)
        step = 0
        for step in range(n_steps):
            t = step * dt
            done = route.update(robot.x, robot.y)
            true = beams.true_ranges(world, robot.x, robot.y, robot.yaw)
            meas = beams.measure(true, rng)
            act = run.act(t, robot.x, robot.y, robot.yaw, true, meas)
            actions[act.action] = actions.get(act.action, 0) + 1
            truth = act.truth if act.truth is not None else act.action
            log.scan(
                t,
                meas,
                act,
                {"action": truth, "x": round(robot.x, 4), "y": round(robot.y, 4)},
                robot,
            )
            slip = (1 + rng.normal(0, op.wheel_slip), 1 + rng.normal(0, op.wheel_slip))
            # the lap's (or the demonstrator's route's) last pose is logged, then it stops
            if run.done or (done and not demo.drives_route):
                break
            robot.step(act.lin, act.ang, dt, slip)
            if world.clearance(robot.x, robot.y) < sc.robot_radius_m:
                collisions += 1
                break
    return ReactiveDemoStats((step + 1) * dt, log.counts, collisions, actions, route.done)
