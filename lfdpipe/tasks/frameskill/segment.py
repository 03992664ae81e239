"""Frame-skill segmentation: the sub-tasks in config order, each cut by its rule.

Rules (a registry, :data:`RULE_FUNCTIONS`): ``reach`` - a sub-task ends at the first
sample after its start where the tool is within ``distance_m`` of its target (the
target frame's origin moved by ``offset_m`` in that frame) and slower than
``rest_mps``; ``rest`` - at the first rest after moving; ``height`` - where the tool's
height in the target frame leaves ``band_m`` after being inside it; ``arrive`` - just
before the tool first rests at its target (horizontally within ``distance_m``, its
height inside ``band_m``); ``leave`` - at its last rest there; ``end`` - at the end of
the episode. The next sub-task starts at the sample after. With ``[segment] cutoff_hz``
the rules see low-passed positions and their speed. The samples after the last
sub-task's end (the arm at rest at its target) carry its label and phase 1 but are no
part of its segment. A sub-task of samples ``a..b``
lasts from ``t[a]`` to ``t[b]`` plus one sample period (the next one's start).
``phase`` is the time within the sub-task over its duration, in [0, 1], or with
``[segment] phase = "dtw"`` the DTW-aligned phase. The annotation is compared with the
result, never used for it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from lfdpipe.errors import InputError
from lfdpipe.schemas import SegmentRow
from lfdpipe.segment.agreement import agreement
from lfdpipe.signal.dtw import aligned_phase
from lfdpipe.signal.geometry import matrix_from_quaternion
from lfdpipe.signal.smooth import smooth
from lfdpipe.tasks.base import Segmentation
from lfdpipe.tasks.frameskill.config import FrameSkillSegment, Skill, Subtask

__all__ = [
    "segment_frameskill", "subtask_ends", "target_position", "path_ends", "RULE_FUNCTIONS",
]  # fmt: skip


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


def _resting_at(s: _Span, sub: Subtask) -> np.ndarray:
    """Return where the tool rests at the target: near it horizontally, in the band, still."""
    lo, hi = sub.band_m
    near = np.linalg.norm(s.xyz[:, :2] - s.target[:2], axis=1) < sub.distance_m
    level = (s.height > lo) & (s.height < hi)
    return np.flatnonzero(near & level & (s.speed < sub.rest_mps))


def _arrive(s: _Span, sub: Subtask) -> int | None:
    hit = _resting_at(s, sub)
    return int(hit[0]) - 1 if hit.size else None


def _leave(s: _Span, sub: Subtask) -> int | None:
    hit = _resting_at(s, sub)
    hit = hit[hit > 0]
    return int(hit[-1]) if hit.size else None


def _end(s: _Span, sub: Subtask) -> int | None:
    return len(s.xyz) - 1


#: Segmentation rules by name (``subtasks.<name>.rule``): the last sample of a sub-task,
#: relative to its start, or None when the rule never fires.
RULE_FUNCTIONS: dict[str, Callable[[_Span, Subtask], int | None]] = {
    "reach": _reach,
    "rest": _rest,
    "height": _height,
    "arrive": _arrive,
    "leave": _leave,
    "end": _end,
}


def _tool_path(cutoff: float, rate_hz: float, g: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """Return the positions and speed the rules see (low-passed with ``cutoff_hz``)."""
    xyz = g[["x", "y", "z"]].to_numpy(dtype=np.float64)
    if not cutoff:
        return xyz, g["speed"].to_numpy(dtype=np.float64)
    t = g["timestamp"].to_numpy(dtype=np.float64)
    p = smooth(xyz, "butter", cutoff_hz=cutoff, order=4, rate_hz=rate_hz)
    return p, np.linalg.norm(np.gradient(p, t, axis=0), axis=1)


def _never(name: str, sub: Subtask, span: _Span, goal: np.ndarray, eid: str) -> InputError:
    d = np.linalg.norm(span.xyz - goal, axis=1)
    return InputError(
        f"episode {eid}: sub-task {name!r}: rule {sub.rule!r} never fires (target "
        f"{sub.target!r}: closest {d.min():.6g} m, distance_m {sub.distance_m:g}, "
        f"rest_mps {sub.rest_mps:g})"
    )


def subtask_ends(
    skill: Skill, cutoff: float, rate_hz: float, g: pd.DataFrame, poses: dict[str, np.ndarray],
    eid: str,
) -> list[int]:  # fmt: skip
    """Return the last sample of every sub-task of one episode's rows ``g``, cut by its rule.

    The tool path low-passed at ``cutoff`` Hz, the targets in the frames' ``poses``.

    Raises
    ------
    InputError
        Naming the episode ``eid`` and the sub-task whose rule never fires.
    """
    xyz, speed = _tool_path(cutoff, rate_hz, g)
    start = 0
    ends = []
    for name, sub in skill.subtasks.items():
        pose = poses[sub.target]
        goal = target_position(pose, sub.offset_m)
        if start >= len(g) - 1:
            raise InputError(
                f"episode {eid}: sub-task {name!r}: the episode ends before it begins (the "
                "sub-tasks before it took every sample)"
            )
        if cutoff:  # the height of the low-passed positions
            R = matrix_from_quaternion(pose[3:][None])[0]
            height = ((xyz[start:] - pose[:3]) @ R)[:, 2]
        else:
            height = g[f"{sub.target}.z"].to_numpy()[start:]
        # the span starts at the last sample of the sub-task before (rule index 0)
        span = _Span(xyz[start:], speed[start:], goal, height)
        rel = RULE_FUNCTIONS[sub.rule](span, sub)
        if rel is None:
            raise _never(name, sub, span, goal, eid)
        if rel <= 0:  # already there: the sub-task has no motion of its own
            raise InputError(f"episode {eid}: sub-task {name!r} ends where it starts")
        ends.append(start + rel)
        start += rel
    return ends


def path_ends(
    skill: Skill, xyz: np.ndarray, speed: np.ndarray, poses: dict[str, np.ndarray]
) -> list[int]:
    """Return where each sub-task's rule cuts a tool path, in order, until one does not fire.

    The rules as :func:`segment_frameskill` applies them to an episode, on a path given as
    positions (n, 3) and speeds (n,), the heights taken in each target frame of the
    frames' ``poses`` (wxyz): which sub-tasks a robot's own path finished the way the
    demonstrations do. The path is part of a longer one: a rule fires before its last
    sample or not at all, and a sub-task whose rule is ``end`` does not end in it.
    """
    n = len(xyz)
    start, ends = 0, []
    for sub in skill.subtasks.values():
        if start >= n - 1 or sub.rule == "end":
            break
        pose = poses[sub.target]
        R = matrix_from_quaternion(pose[3:][None])[0]
        height = ((xyz[start:] - pose[:3]) @ R)[:, 2]
        goal = target_position(pose, sub.offset_m)
        rel = RULE_FUNCTIONS[sub.rule](_Span(xyz[start:], speed[start:], goal, height), sub)
        if rel is None or rel <= 0 or start + rel >= n - 1:
            break
        ends.append(start + rel)
        start += rel
    return ends


def _dtw_phase(parts: dict[str, list[tuple[np.ndarray, np.ndarray]]], phase: np.ndarray) -> None:
    """Set every sub-task's phase by DTW onto its demonstration of median length."""
    for subtask in parts.values():
        ref = sorted(subtask, key=lambda p: len(p[0]))[len(subtask) // 2][1]
        for rows, local in subtask:
            phase[rows] = aligned_phase(local, ref)


def segment_frameskill(
    skill: Skill, seg: FrameSkillSegment, rate_hz: float, features: pd.DataFrame,
    frames: pd.DataFrame, episode_ids: dict[int, str],
) -> Segmentation:  # fmt: skip
    """Cut every episode into the sub-tasks of ``skill``; add each sample's ``phase``.

    ``rate_hz`` is the features' clock (``[extract] rate_hz``).
    """
    n = len(features)
    labels = np.full(n, None, dtype=object)
    action_index = np.zeros(n, dtype=np.int64)
    phase = np.full(n, np.nan)
    segments: list[SegmentRow] = []
    per_episode: dict[str, Any] = {}
    names = list(skill.subtasks)
    period = 1.0 / rate_hz
    parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for key, rows in features.groupby("episode_index", sort=True).indices.items():
        ei = int(str(key))
        eid = episode_ids.get(ei, str(ei))
        g = features.iloc[rows]
        fr = frames[frames["episode_index"] == ei].set_index("prefix")
        poses = {
            str(p): fr.loc[p, ["x", "y", "z", "qw", "qx", "qy", "qz"]].to_numpy(dtype=np.float64)
            for p in fr.index
        }
        ends = subtask_ends(skill, seg.cutoff_hz, rate_hz, g, poses, eid)
        t = g["timestamp"].to_numpy(dtype=np.float64)
        start = 0
        lab = np.full(len(g), None, dtype=object)
        for j, (name, end) in enumerate(zip(names, ends, strict=True)):
            lab[start : end + 1] = name
            action_index[rows[start : end + 1]] = j + 1
            span = t[end] - t[start]
            phase[rows[start : end + 1]] = (t[start : end + 1] - t[start]) / span
            first = skill.subtasks[name].frames[0]
            local = g[[f"{first}.x", f"{first}.y", f"{first}.z"]].to_numpy()[start : end + 1]
            parts.setdefault(name, []).append((np.asarray(rows[start : end + 1]), local))
            segments.append(
                {"episode_index": ei, "segment_index": j, "label": name, "action_index": j + 1,
                 "start_frame": int(g["frame_index"].iloc[start]),
                 "end_frame": int(g["frame_index"].iloc[end]) + 1,
                 "start_s": float(t[start]), "end_s": float(t[end]) + period,
                 "method": "subtasks"}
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
            ep |= agreement(lab, truth, t, ignore=seg.ignore_labels)
        per_episode[eid] = ep
    if seg.phase == "dtw":
        _dtw_phase(parts, phase)
    return Segmentation(segments, labels, action_index, {"phase": phase}, per_episode)
