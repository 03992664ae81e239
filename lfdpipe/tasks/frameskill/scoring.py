"""What every frame-skill run is scored by: time per sub-task, tracking, the monitor's events.

The arm's executor (:mod:`lfdpipe.sim.arm_exec`) returns a rollout; these are the
numbers of it that mean the same for any arm and skill (the reach's placements and the
skim's scenes alike): the seconds spent in each sub-task and in all, the distance of
the executed tool from the commanded one (max and mean: where the arm lags, held to
its joint speed limits), the collision stops and deviation warnings, and the peak
joint speed over its limit; in a training scene, the distance to the scene's own
demonstration at equal phase (the skim thesis' Fig. 5.1).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TypedDict

import numpy as np

from lfdpipe.sim.arm_exec import Rollout

__all__ = ["RunScore", "subtask_times", "tracking", "run_score", "distance_to_demo"]


class RunScore(TypedDict):
    """The family's part of a run's scenario record."""

    collisions: int
    deviation_warnings: int
    time_s: dict[str, float]
    tracking_m: dict[str, float]
    joint_speed_use: float


def subtask_times(labels: list[str], subtasks: Sequence[str], rate_hz: float) -> dict[str, float]:
    """Return the seconds spent in each sub-task and in all (``total``), from tick labels."""
    out = {s: round(sum(1 for x in labels if x == s) / rate_hz, 3) for s in subtasks}
    out["total"] = round(len(labels) / rate_hz, 3)
    return out


def tracking(ro: Rollout) -> dict[str, float]:
    """Return the executed tool's distance (m) from the commanded one: max and mean."""
    d = np.linalg.norm(ro.executed - ro.commanded, axis=1)
    d = d[np.isfinite(d)]
    if not d.size:
        return {"max": math.nan, "mean": math.nan}
    return {"max": round(float(d.max()), 5), "mean": round(float(d.mean()), 5)}


def run_score(ro: Rollout, subtasks: Sequence[str], rate_hz: float) -> RunScore:
    """Return the family's scores of one executed run (:class:`RunScore`)."""
    return {
        "collisions": sum(1 for e in ro.events if e["kind"] == "collision_stop"),
        "deviation_warnings": sum(1 for e in ro.events if e["kind"] == "deviation_warning"),
        "time_s": subtask_times(ro.label, subtasks, rate_hz),
        "tracking_m": tracking(ro),
        "joint_speed_use": max(ro.joint_speed_use, default=0.0),
    }


def distance_to_demo(
    ro: Rollout, demo: tuple[np.ndarray, np.ndarray], subtasks: Sequence[str]
) -> float | None:
    """Return the executed tool's mean distance (m) to the demonstration at equal phase.

    ``demo``: the demonstration's sub-task per sample and its tool positions. Per
    sub-task both paths are resampled to the same number of points (200) and the
    distances averaged, then the sub-tasks' means; None when no sub-task has two points
    of each.
    """
    d = []
    for s in subtasks:
        a = ro.executed[[i for i, x in enumerate(ro.label) if x == s]]
        b = demo[1][demo[0] == s]
        if len(a) > 1 and len(b) > 1:
            u = np.linspace(0, 1, 200)
            ai = np.column_stack(
                [np.interp(u, np.linspace(0, 1, len(a)), a[:, k]) for k in range(3)]
            )
            bi = np.column_stack(
                [np.interp(u, np.linspace(0, 1, len(b)), b[:, k]) for k in range(3)]
            )
            d.append(float(np.mean(np.linalg.norm(ai - bi, axis=1))))
    return round(float(np.mean(d)), 5) if d else None
