"""Frame-skill segmentation: the sub-tasks in config order, each cut by its rule.

Rules (a registry, :data:`RULE_FUNCTIONS`): ``reach`` - a sub-task ends at the first
sample after its start where the tool is within ``distance_m`` of its target (the
target frame's origin moved by ``offset_m`` in that frame) and slower than
``rest_mps``; ``rest`` - at the first rest after moving; ``height`` - where the tool's
height in the target frame leaves ``band_m`` after being inside it. The next sub-task
starts there. The last sub-task runs
to the end of the episode's motion (its last sample faster than ``rest_mps``, plus the
rest that follows is cut off). ``phase`` is the time within the sub-task over its
duration, in [0, 1]. The annotation is compared with the result, never used for it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from lfdpipe.errors import InputError
from lfdpipe.segment.agreement import agreement
from lfdpipe.signal.geometry import matrix_from_quaternion
from lfdpipe.tasks.base import Segmentation
from lfdpipe.tasks.frameskill.config import FrameSkillConfig, Subtask

__all__ = ["segment_frameskill", "target_position", "RULE_FUNCTIONS"]


def target_position(pose: np.ndarray, offset: tuple[float, float, float]) -> np.ndarray:
    """World position of a target: the frame's origin moved by ``offset`` in the frame."""
    R = matrix_from_quaternion(pose[3:][None])[0]
    return np.asarray(pose[:3] + R @ np.asarray(offset, dtype=np.float64), dtype=np.float64)


@dataclass(frozen=True)
class _Span:
    """What a rule sees of one sub-task: the samples from its start on."""

    xyz: np.ndarray  # (n, 3) tool position, world
    speed: np.ndarray  # (n,)
    target: np.ndarray  # (3,) the target's world position
    height: np.ndarray  # (n,) the tool's height in the target frame


def _reach(s: _Span, sub: Subtask) -> int | None:
    d = np.linalg.norm(s.xyz - s.target, axis=1)
    hit = np.flatnonzero((d <= sub.distance_m) & (s.speed < sub.rest_mps))
    if hit.size:
        return int(hit[0])
    # a recording that stops at the target while the tool still moves: its last sample
    # is the end of the reach
    return len(d) - 1 if len(d) and d[-1] <= sub.distance_m else None


def _rest(s: _Span, sub: Subtask) -> int | None:
    moving = np.flatnonzero(s.speed > 2 * sub.rest_mps)
    if not moving.size:
        return None
    hit = np.flatnonzero(s.speed[moving[0] :] < sub.rest_mps)
    return int(moving[0] + hit[0]) if hit.size else None


def _height(s: _Span, sub: Subtask) -> int | None:
    lo, hi = sub.band_m
    inside = (s.height >= lo) & (s.height <= hi)
    first = np.flatnonzero(inside)
    if not first.size:
        return None
    out = np.flatnonzero(~inside[first[0] :])
    return int(first[0] + out[0]) if out.size else None


#: Segmentation rules by name (``subtasks.<name>.rule``): the end of a sub-task, relative
#: to its start, or None when the rule never fires.
RULE_FUNCTIONS: dict[str, Callable[[_Span, Subtask], int | None]] = {
    "reach": _reach,
    "rest": _rest,
    "height": _height,
}


def _ends(
    cfg: FrameSkillConfig, g: pd.DataFrame, poses: dict[str, np.ndarray], eid: str
) -> list[int]:
    xyz = g[["x", "y", "z"]].to_numpy(dtype=np.float64)
    speed = g["speed"].to_numpy(dtype=np.float64)
    start = 0
    ends = []
    for name, sub in cfg.skill.subtasks.items():
        goal = target_position(poses[sub.target], sub.offset_m)
        if start >= len(g) - 1:
            raise InputError(
                f"episode {eid}: sub-task {name!r}: the episode ends before it begins (the "
                "sub-tasks before it took every sample)"
            )
        span = _Span(xyz[start:], speed[start:], goal, g[f"{sub.target}.z"].to_numpy()[start:])
        rel = RULE_FUNCTIONS[sub.rule](span, sub)
        if rel is None:
            d = np.linalg.norm(span.xyz - goal, axis=1)
            raise InputError(
                f"episode {eid}: sub-task {name!r}: rule {sub.rule!r} never fires (target "
                f"{sub.target!r}: closest {d.min():.6g} m, distance_m {sub.distance_m:g}, "
                f"rest_mps {sub.rest_mps:g})"
            )
        if rel == 0:  # already there: the sub-task has no motion of its own
            raise InputError(f"episode {eid}: sub-task {name!r} ends where it starts")
        ends.append(start + rel)
        start += rel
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
