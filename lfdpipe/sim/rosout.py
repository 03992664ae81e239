"""Writing simulated robot topics: header stamps with jitter, transport delay, odometry.

:class:`StampedLog` is what every simulated operator writes through: each message gets
a header stamp jittered by N(0, ``jitter_s``) and a log time ``delay_ns`` after it (the
transport, uniform: 1-4 ms by default), the same draws in the same order for every
task, so a seed fixes the bytes (without an ``rng``: the stamp is the simulated time
and the log time the stamp). :meth:`StampedLog.odometry` writes a planar pose as
``nav_msgs/Odometry`` plus the ``odom -> base_link`` transform on ``/tf``;
:class:`ArmLog` an arm's tool pose, joints, task frames and annotations. Pure: no
simulator import.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from lfdpipe.io.ros2write import Ros2McapWriter

__all__ = ["StampedLog", "ArmLog", "stamp_msg", "yaw_quaternion"]


def stamp_msg(t_ns: int) -> dict[str, int]:
    """Build a builtin_interfaces/msg/Time from nanoseconds."""
    return {"sec": t_ns // 1_000_000_000, "nanosec": t_ns % 1_000_000_000}


def yaw_quaternion(yaw: float) -> dict[str, float]:
    """Return a geometry_msgs/Quaternion (ROS field names) rotating ``yaw`` rad about z."""
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}


class StampedLog:
    """Messages written to an MCAP log with stamp jitter and transport delay.

    ``rng`` draws the jitter and delay; ``t0_ns`` is the log time of t = 0; ``counts``
    holds the messages written per topic.
    """

    def __init__(
        self, out: Ros2McapWriter, rng: np.random.Generator | None, t0_ns: int, jitter_s: float,
        delay_ns: tuple[float, float] = (1e6, 4e6),
    ) -> None:  # fmt: skip
        self.out, self.rng, self.t0_ns, self.jitter_s = out, rng, t0_ns, jitter_s
        self.delay_ns = delay_ns
        self.counts: dict[str, int] = {}

    def emit(
        self, topic: str, typename: str, msg: dict[str, Any], t: float, latched: bool = False
    ) -> None:
        """Stamp (with jitter) and write one message at simulated time ``t``."""
        if self.rng is None:
            stamp = log_ns = self.t0_ns + int(round(t * 1e9))
        else:
            stamp = self.t0_ns + int(round((t + self.rng.normal(0.0, self.jitter_s)) * 1e9))
            log_ns = stamp + int(self.rng.uniform(*self.delay_ns))
        if "header" in msg:
            msg["header"]["stamp"] = stamp_msg(stamp)
        for tf in msg.get("transforms", ()):
            tf["header"]["stamp"] = stamp_msg(stamp)
        self.out.write(topic, typename, msg, log_ns, latched=latched)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def odometry(
        self, topic: str, t: float, x: float, y: float, yaw: float, v: float, w: float
    ) -> None:
        """Write a planar pose on ``topic`` (Odometry) and the odom -> base_link /tf."""
        pose = {"position": {"x": x, "y": y}, "orientation": yaw_quaternion(yaw)}
        self.emit(
            topic,
            "nav_msgs/msg/Odometry",
            {
                "header": {"frame_id": "odom"},
                "child_frame_id": "base_link",
                "pose": {"pose": pose},
                "twist": {"twist": {"linear": {"x": v}, "angular": {"z": w}}},
            },
            t,
        )
        tf = {
            "header": {"frame_id": "odom"},
            "child_frame_id": "base_link",
            "transform": {"translation": {"x": x, "y": y}, "rotation": yaw_quaternion(yaw)},
        }
        self.emit("/tf", "tf2_msgs/msg/TFMessage", {"transforms": [tf]}, t)


class ArmLog(StampedLog):
    """An arm's log: its tool pose, its joints, the task frames and the annotations.

    Topics: ``/ee_pose`` (geometry_msgs/msg/PoseStamped), ``/joint_states``
    (sensor_msgs/msg/JointState), ``/tf_static`` (tf2_msgs/msg/TFMessage, latched:
    ``parent`` -> each task frame) and ``/teleop/annotation`` (std_msgs/msg/String,
    JSON): the frame-skill family's demonstrations and the skim's.
    """

    def frames(
        self, frames: Mapping[str, tuple[Sequence[float], Mapping[str, float]]],
        parent: str = "world",
    ) -> None:  # fmt: skip
        """Write each frame's (position, rotation: x y z w by name) on ``/tf_static`` at t = 0."""
        tfs = [
            {
                "header": {"frame_id": parent},
                "child_frame_id": name,
                "transform": {"translation": dict(zip("xyz", p, strict=True)), "rotation": dict(q)},
            }
            for name, (p, q) in frames.items()
        ]
        self.emit("/tf_static", "tf2_msgs/msg/TFMessage", {"transforms": tfs}, 0.0, latched=True)

    def pose(
        self, t: float, pos: Sequence[float] | npt.NDArray[np.float64], q_xyzw: Sequence[float]
    ) -> None:
        """Write the tool centre point's pose (world) at ``t``."""
        x, y, z, w = q_xyzw
        pose = {"position": dict(zip("xyz", pos, strict=True)),
                "orientation": {"x": x, "y": y, "z": z, "w": w}}  # fmt: skip
        msg = {"header": {"frame_id": "world"}, "pose": pose}
        self.emit("/ee_pose", "geometry_msgs/msg/PoseStamped", msg, t)

    def joints(
        self, t: float, names: list[str], position: Sequence[float],
        velocity: Sequence[float] | None = None,
    ) -> None:  # fmt: skip
        """Write the joints' positions (and velocities) at ``t``."""
        msg: dict[str, Any] = {"header": {"frame_id": ""}, "name": names, "position": position}
        if velocity is not None:
            msg["velocity"] = velocity
        self.emit("/joint_states", "sensor_msgs/msg/JointState", msg, t)

    def note(self, t: float, fields: Mapping[str, Any]) -> None:
        """Write an annotation (JSON: the sub-task, who drives), for scoring only."""
        self.emit("/teleop/annotation", "std_msgs/msg/String", {"data": json.dumps(fields)}, t)
