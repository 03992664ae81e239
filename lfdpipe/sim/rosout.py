"""Writing simulated robot topics: header stamps with jitter, transport delay, odometry.

:class:`StampedLog` is what every simulated operator writes through: each message gets
a header stamp jittered by N(0, ``jitter_s``) and a log time 1-4 ms after it (the
transport), the same draws in the same order for every task, so a seed fixes the bytes.
:meth:`StampedLog.odometry` writes a planar pose as ``nav_msgs/Odometry`` plus the
``odom -> base_link`` transform on ``/tf``. Pure: no simulator import.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from lfdpipe.io.ros2write import Ros2McapWriter

__all__ = ["StampedLog", "stamp_msg", "yaw_quaternion"]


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
        self, out: Ros2McapWriter, rng: np.random.Generator, t0_ns: int, jitter_s: float
    ) -> None:
        self.out, self.rng, self.t0_ns, self.jitter_s = out, rng, t0_ns, jitter_s
        self.counts: dict[str, int] = {}

    def emit(self, topic: str, typename: str, msg: dict[str, Any], t: float) -> None:
        """Stamp (with jitter) and write one message at simulated time ``t``."""
        stamp = self.t0_ns + int(round((t + self.rng.normal(0.0, self.jitter_s)) * 1e9))
        log_ns = stamp + int(self.rng.uniform(1e6, 4e6))
        if "header" in msg:
            msg["header"]["stamp"] = stamp_msg(stamp)
        for tf in msg.get("transforms", ()):
            tf["header"]["stamp"] = stamp_msg(stamp)
        self.out.write(topic, typename, msg, log_ns)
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
