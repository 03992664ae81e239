"""Robot paths as a ROS 2 MCAP: what ``repro.mcap`` holds for the mobile-robot tasks."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from lfdpipe.io.ros2write import Ros2McapWriter

__all__ = ["write_path_mcap"]


def write_path_mcap(path: Path, rollouts: pd.DataFrame, epoch_ns: int) -> None:
    """Write driven and demonstrated paths of a mobile robot as one ROS 2 MCAP (Foxglove).

    Per scenario and mode: ``/<scenario>/<mode>/path`` (nav_msgs/msg/Path of the whole
    run), ``/<scenario>/<mode>/pose`` (geometry_msgs/msg/PoseStamped) and ``/tf``
    (``world`` -> ``<scenario>/<mode>/base_link``), at the rows' rate. ``rollouts``
    holds ``scenario, mode, t_s, x, y`` and optionally ``z`` (default 0) and ``yaw``
    (default 0) - m, rad, world frame.
    """

    def stamp(t: float) -> dict[str, int]:
        ns = epoch_ns + int(round(t * 1e9))
        return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}

    with Ros2McapWriter(path) as out:
        for (sname, mode), g in rollouts.groupby(["scenario", "mode"], sort=True):
            base = f"/{sname}/{mode}"
            poses = []
            zs = g["z"] if "z" in g.columns else [0.0] * len(g)
            yaws = g["yaw"] if "yaw" in g.columns else [0.0] * len(g)
            for t, x, y, z, yaw in zip(g["t_s"], g["x"], g["y"], zs, yaws, strict=True):
                q = {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}
                msg = {
                    "header": {"stamp": stamp(float(t)), "frame_id": "world"},
                    "pose": {
                        "position": {"x": float(x), "y": float(y), "z": float(z)},
                        "orientation": q,
                    },
                }
                ns = epoch_ns + round(float(t) * 1e9)
                out.write(f"{base}/pose", "geometry_msgs/msg/PoseStamped", msg, ns)
                tf = {
                    "header": {"stamp": stamp(float(t)), "frame_id": "world"},
                    "child_frame_id": f"{sname}/{mode}/base_link",
                    "transform": {
                        "translation": {"x": float(x), "y": float(y), "z": float(z)},
                        "rotation": q,
                    },
                }
                out.write("/tf", "tf2_msgs/msg/TFMessage", {"transforms": [tf]}, ns)
                poses.append(msg)
            if poses:
                t_end = float(g["t_s"].iloc[-1])
                out.write(
                    f"{base}/path",
                    "nav_msgs/msg/Path",
                    {"header": {"stamp": stamp(t_end), "frame_id": "world"}, "poses": poses},
                    epoch_ns + round(t_end * 1e9),
                )
