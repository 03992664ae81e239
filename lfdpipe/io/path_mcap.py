"""Robot and tool paths as a ROS 2 MCAP: what ``repro.mcap`` holds for every family."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lfdpipe.io.ros2write import Ros2McapWriter

__all__ = ["write_path_mcap"]


def write_path_mcap(
    path: Path,
    rollouts: pd.DataFrame,
    epoch_ns: int,
    frames: Mapping[str, Mapping[str, Sequence[float] | np.ndarray]] | None = None,
    every: int = 1,
) -> None:
    """Write driven, reproduced and demonstrated paths as one ROS 2 MCAP (Foxglove, Rerun).

    Per scenario and mode: ``/<scenario>/<mode>/path`` (nav_msgs/msg/Path of the whole
    run), ``/<scenario>/<mode>/pose`` (geometry_msgs/msg/PoseStamped) and ``/tf``
    (``world`` -> ``<scenario>/<mode>/base_link``), at every ``every``-th row. ``rollouts``
    holds ``scenario, mode, t_s, x, y`` and optionally ``z`` (default 0) and ``yaw``
    (default 0) - m, rad, world frame; rows whose ``x`` is not finite (ticks a stopped
    run never executed) are left out. ``frames``: per scenario, task frame poses
    (``[x, y, z, qw, qx, qy, qz]``) written once, latched, on ``/tf_static`` as
    ``world`` -> ``<scenario>/<frame>``.

    The messages are built as the type store's own objects (each pose once, shared by
    its ``/pose`` message and the path): a run's tens of thousands of messages cost a
    fifth of what building each from nested plain data does.
    """
    with Ros2McapWriter(path) as out:
        T = out.ts.types
        Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
        Point, Vector3 = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Vector3"]
        Quaternion, Pose = T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Pose"]
        PoseStamped = T["geometry_msgs/msg/PoseStamped"]
        Transform = T["geometry_msgs/msg/Transform"]
        TransformStamped = T["geometry_msgs/msg/TransformStamped"]
        TFMessage, PathMsg = T["tf2_msgs/msg/TFMessage"], T["nav_msgs/msg/Path"]

        def header(t_s: float) -> Any:
            ns = epoch_ns + int(round(t_s * 1e9))
            return Header(Time(ns // 1_000_000_000, ns % 1_000_000_000), "world")

        if frames is not None:
            tfs = []
            for scenario, placed in frames.items():
                for name, p in placed.items():
                    x, y, z, qw, qx, qy, qz = (float(v) for v in p)
                    at = Transform(Vector3(x, y, z), Quaternion(qx, qy, qz, qw))
                    tfs.append(TransformStamped(header(0.0), f"{scenario}/{name}", at))
            out.write_message(
                "/tf_static", "tf2_msgs/msg/TFMessage", TFMessage(tfs), epoch_ns, latched=True
            )
        for (sname, mode), g in rollouts.groupby(["scenario", "mode"], sort=True):
            g = g.iloc[::every]
            g = g[np.isfinite(g["x"].to_numpy(dtype=np.float64))]
            base = f"/{sname}/{mode}"
            child = f"{sname}/{mode}/base_link"
            poses = []
            zs = g["z"] if "z" in g.columns else [0.0] * len(g)
            yaws = g["yaw"] if "yaw" in g.columns else [0.0] * len(g)
            for t_s, x, y, z, yaw in zip(g["t_s"], g["x"], g["y"], zs, yaws, strict=True):
                t_s, x, y, z, yaw = float(t_s), float(x), float(y), float(z), float(yaw)
                q = Quaternion(0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
                msg = PoseStamped(header(t_s), Pose(Point(x, y, z), q))
                ns = epoch_ns + round(t_s * 1e9)
                out.write_message(f"{base}/pose", "geometry_msgs/msg/PoseStamped", msg, ns)
                tf = TransformStamped(header(t_s), child, Transform(Vector3(x, y, z), q))
                out.write_message("/tf", "tf2_msgs/msg/TFMessage", TFMessage([tf]), ns)
                poses.append(msg)
            if poses:
                t_end = float(g["t_s"].iloc[-1])
                out.write_message(
                    f"{base}/path",
                    "nav_msgs/msg/Path",
                    PathMsg(header(t_end), poses),
                    epoch_ns + round(t_end * 1e9),
                )
