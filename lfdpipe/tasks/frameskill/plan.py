"""The learned skill for one scene: TP-GMR of every sub-task in order, for its frames' poses.

Each sub-task's TP-GMM is conditioned on the scene's frame poses (the product of its
frames' Gaussians, Calinon's tutorial eq. 3.12) and GMR gives the tool position and its
covariance at ``n`` input values (phase 0..1, or time over the sub-task's duration). The
tool's tilt is the model's frame-invariant output when it learned one (``[fit] tilt``),
else 0; its yaw turns from the sub-task's first frame's yaw to its last's as the
demonstrations did (``<sub>.yaw_progress``). With ``blend`` each sub-task starts where
the one before ended, its offset fading out as slowly as the skill's own steps allow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lfdpipe.signal.geometry import wrap_angle
from lfdpipe.tasks.frameskill.config import WORLD
from lfdpipe.tasks.frameskill.fit import FrameSkillMeta
from lfdpipe.tasks.frameskill.frames import frame_transforms, frame_yaw, subtask_model

__all__ = ["SkillPlan", "plan_skill", "blend_parts", "largest_step"]


@dataclass(frozen=True)
class SkillPlan:
    """What a scene's skill asks of the tool: one row per control tick."""

    pos: np.ndarray  # (n, 3) tool positions, world
    cov: np.ndarray  # (n, 3, 3) their GMR covariance
    yaw: np.ndarray  # (n,) rad
    tilt: np.ndarray  # (n,) rad
    labels: list[str]  # (n,) the sub-task of each tick
    ticks: list[int]  # ticks per sub-task, in order


def _yaw_path(
    arrays: dict[str, np.ndarray], s: str, pose: dict[str, np.ndarray], names: list[str],
    x: np.ndarray,
) -> np.ndarray:  # fmt: skip
    """Return the tool's yaw over a sub-task: from its first frame's yaw to its last's.

    At the input values ``x`` it has turned the demonstrated fraction of the way (the
    model's ``<sub-task>.yaw_progress`` over ``relevance_grid``; linear for a model
    without it). The skim's T3 turns from TP2 to TP3 as the operator does, mostly while
    carrying: held at TP2's yaw to the bucket, the iiwa's wrist runs into its limit and
    the tool ends up to 17 cm off the dump point.
    """
    y0 = frame_yaw(pose[names[0]])
    turn = wrap_angle(frame_yaw(pose[names[-1]]) - y0)
    key = f"{s}.yaw_progress"
    if key in arrays:
        u = np.interp(x, arrays["relevance_grid"], arrays[key])
    else:
        u = (x - x[0]) / max(float(x[-1] - x[0]), 1e-12)
    return np.asarray(y0 + u * turn)


def plan_skill(
    arrays: dict[str, np.ndarray], meta: FrameSkillMeta, pose: dict[str, np.ndarray],
    durations: list[float], rate_hz: float, *, pace: float = 1.0, world_only: bool = False,
    blend: bool = False,
) -> SkillPlan:  # fmt: skip
    """Return the skill's TP-GMR for one scene, every sub-task of ``meta`` in order.

    Sub-task ``k`` lasts ``durations[k] / pace`` seconds at ``rate_hz`` (at least 2
    ticks). ``world_only``: the world-frame comparison models (``world:<sub>``) instead.
    """
    parts_p, parts_c, yaw, tilt, labels, ticks = [], [], [], [], [], []
    extra = len(meta.get("extra", []))
    for k, (s, sub) in enumerate(meta["subtasks"].items()):
        names = [WORLD] if world_only else list(sub["frames"])
        model = subtask_model(arrays, f"{WORLD}:{s}" if world_only else s)
        n = max(2, int(round(float(durations[k]) / pace * rate_hz)))
        A, b = frame_transforms(pose, names, extra)
        by_phase = meta.get("input", "phase") == "phase"
        x = np.linspace(0.0, 1.0, n) if by_phase else np.linspace(0, durations[k], n)
        mean, cov = model.reproduce(A, b, x)
        parts_p.append(mean[:, :3])
        parts_c.append(cov[:, :3, :3])
        tilt.append(mean[:, 3] if extra else np.zeros(n))
        yaw.append(_yaw_path(arrays, s, pose, names, x))
        labels += [s] * n
        ticks.append(n)
    if blend:
        parts_p = blend_parts(parts_p)
    return SkillPlan(
        np.vstack(parts_p), np.vstack(parts_c), np.concatenate(yaw), np.concatenate(tilt),
        labels, ticks,
    )  # fmt: skip


def largest_step(parts: list[np.ndarray]) -> float:
    """Return the largest step between consecutive positions inside any of ``parts``."""
    steps = [np.linalg.norm(np.diff(p, axis=0), axis=1) for p in parts if len(p) > 1]
    return max((float(s.max()) for s in steps if s.size), default=0.0)


def _fade(n: int, m: int) -> np.ndarray:
    """Return a smoothstep from 1 to 0 over the first ``m`` of ``n`` samples (then 0)."""
    u = np.clip(np.arange(n) / max(m - 1, 1), 0.0, 1.0)
    return np.asarray(1.0 - u * u * (3.0 - 2.0 * u))


def _fade_length(start: np.ndarray, part: np.ndarray, limit: float) -> int:
    """Return how many samples ``part``'s offset to ``start`` must fade over.

    The smallest ``m`` (doubling from 8, at most the part's length) for which no step
    from ``start`` through the faded part is larger than ``limit``.
    """
    gap = start - part[0]
    m = 8
    while True:
        m_eff = min(m, len(part))
        blended = part + _fade(len(part), m_eff)[:, None] * gap[None, :]
        joined = np.vstack([start[None, :], blended])
        worst = float(np.linalg.norm(np.diff(joined, axis=0), axis=1).max())
        if worst <= limit or m_eff == len(part):
            return m_eff
        m *= 2


def blend_parts(parts: list[np.ndarray]) -> list[np.ndarray]:
    """Join consecutive position parts (n_k, 3) without a jump at their boundaries.

    Each part after the first starts where the one before ended: the gap is added to its
    first samples and fades out with a smoothstep over ``m`` samples, ``m`` the smallest
    (doubling from 8, at most the part's length) for which no step of the blended part is
    larger than the largest step inside any part - the skill's own speed.
    """
    limit = largest_step(parts)
    out = [parts[0]]
    for part in parts[1:]:
        m = _fade_length(out[-1][-1], part, limit)
        out.append(part + _fade(len(part), m)[:, None] * (out[-1][-1] - part[0])[None, :])
    return out
