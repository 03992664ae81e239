"""Frame-skill segmentation: the sub-tasks in config order, each cut by its rule.

``reach``: a sub-task ends at the first sample after its start where the tool is within
``distance_m`` of its target (the target frame's origin moved by ``offset_m`` in that
frame) and slower than ``rest_mps``; the next one starts there. The last sub-task runs
to the end of the episode's motion (its last sample faster than ``rest_mps``, plus the
rest that follows is cut off). ``phase`` is the time within the sub-task over its
duration, in [0, 1]. The annotation is compared with the result, never used for it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from lfdpipe.errors import InputError
from lfdpipe.segment.agreement import agreement
from lfdpipe.signal.geometry import matrix_from_quaternion
from lfdpipe.tasks.base import Segmentation
from lfdpipe.tasks.frameskill.config import FrameSkillConfig

__all__ = ["segment_frameskill", "target_position"]


def target_position(pose: np.ndarray, offset: tuple[float, float, float]) -> np.ndarray:
    """World position of a target: the frame's origin moved by ``offset`` in the frame."""
    R = matrix_from_quaternion(pose[3:][None])[0]
    return np.asarray(pose[:3] + R @ np.asarray(offset, dtype=np.float64), dtype=np.float64)


def _ends(
    cfg: FrameSkillConfig, g: pd.DataFrame, poses: dict[str, np.ndarray], eid: str
) -> list[int]:
    xyz = g[["x", "y", "z"]].to_numpy(dtype=np.float64)
    speed = g["speed"].to_numpy(dtype=np.float64)
    start = 0
    ends = []
    for name, sub in cfg.skill.subtasks.items():
        goal = target_position(poses[sub.target], sub.offset_m)
        d = np.linalg.norm(xyz[start:] - goal, axis=1)
        hit = np.flatnonzero((d <= sub.distance_m) & (speed[start:] < sub.rest_mps))
        if not hit.size:
            raise InputError(
                f"episode {eid}: sub-task {name!r} never reaches {sub.target!r} within "
                f"{sub.distance_m} m at rest (closest {d.min():.4f} m)"
            )
        end = start + int(hit[0])
        if end <= start:  # already there: the sub-task has no motion of its own
            raise InputError(f"episode {eid}: sub-task {name!r} starts at its target")
        ends.append(end)
        start = end
    return ends


def segment_frameskill(
    cfg: FrameSkillConfig, features: pd.DataFrame, frames: pd.DataFrame, episode_ids: dict[int, str]
) -> Segmentation:
    """Cut every episode into the configured sub-tasks; add each sample's ``phase``."""
    n = len(features)
    labels = np.full(n, None, dtype=object)
    action_index = np.zeros(n, dtype=np.int64)
    phase = np.full(n, np.nan)
    segments: list[dict[str, Any]] = []
    per_episode: dict[str, Any] = {}
    names = list(cfg.skill.subtasks)
    for key, rows in features.groupby("episode_index", sort=True).indices.items():
        ei = int(str(key))
        eid = episode_ids.get(ei, str(ei))
        g = features.iloc[rows]
        fr = frames[frames["episode_index"] == ei].set_index("prefix")
        poses = {
            str(p): fr.loc[p, ["x", "y", "z", "qw", "qx", "qy", "qz"]].to_numpy(dtype=np.float64)
            for p in fr.index
        }
        ends = _ends(cfg, g, poses, eid)
        t = g["timestamp"].to_numpy(dtype=np.float64)
        start = 0
        lab = np.full(len(g), None, dtype=object)
        for j, (name, end) in enumerate(zip(names, ends, strict=True)):
            lab[start : end + 1] = name
            action_index[rows[start : end + 1]] = j + 1
            span = t[end] - t[start]
            phase[rows[start : end + 1]] = (t[start : end + 1] - t[start]) / span
            segments.append(
                {"episode_index": ei, "segment_index": j, "label": name, "action_index": j + 1,
                 "start_frame": int(g["frame_index"].iloc[start]),
                 "end_frame": int(g["frame_index"].iloc[end]) + 1,
                 "start_s": float(t[start]), "end_s": float(t[end]), "method": "subtasks"}
            )  # fmt: skip
            start = end + 1
        # after the last sub-task: the rest at its target, labelled with it
        lab[start:] = names[-1]
        action_index[rows[start:]] = len(names)
        phase[rows[start:]] = 1.0
        labels[rows] = lab
        mine = segments[-len(names) :]
        ep: dict[str, Any] = {
            "subtask_s": {s["label"]: round(s["end_s"] - s["start_s"], 3) for s in mine}
        }
        truth = g["truth"].to_numpy(dtype=object)
        if not pd.isna(truth).all():
            ep |= agreement(lab, truth, t)
        per_episode[eid] = ep
    return Segmentation(segments, labels, action_index, {"phase": phase}, per_episode)
