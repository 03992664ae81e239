"""Skim scoring (thesis §5.1): time per sub-task, bath disturbance, dross efficiency, summary.

A scenario record holds, per run, the family's scores (:mod:`lfdpipe.tasks.frameskill.scoring`:
time per sub-task and in all - thesis Fig. 5.3 - tracking, collisions and deviation
warnings, the peak joint speed), success (all three sub-tasks without a collision
stop), the bath disturbance during T2 (tool height minus the zinc level: std, peak,
oscillations = sign changes of the detrended height per second; Fig. 5.2) and, for
training scenes, the mean distance to the scene's own demonstration at equal phase
(Fig. 5.1).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, NotRequired, TypedDict, cast

import numpy as np

from lfdpipe.report.metrics import ReproduceMetrics
from lfdpipe.report.scenarios import GroupCounts, ScenarioRecord, summarise
from lfdpipe.sim.retime import SubtaskTiming
from lfdpipe.sim.skim_exec import SkimRollout
from lfdpipe.tasks.frameskill.scenes import CycleTiming
from lfdpipe.tasks.frameskill.scoring import distance_to_demo, run_score
from lfdpipe.tasks.skim.config import SKIM_SUBTASKS, SkimConfig

if TYPE_CHECKING:  # annotations only (Python 3.13's typing has it)
    from typing_extensions import ReadOnly

__all__ = [
    "SkimScenario",
    "Operation",
    "Dross",
    "Replay",
    "SkimGroup",
    "SkimTiming",
    "SkimMetrics",
    "skim_metrics",
    "disturbance",
    "efficiency",
    "operations",
    "score_run",
    "summary",
]


class Operation(TypedDict):
    """One raking (T2) or scooping (T3) operation of a budget run (s from its start)."""

    kind: str
    start_s: float
    end_s: float


class DrossTimeline(TypedDict):
    """The balls in the bucket and spilled over a budget run, sampled."""

    t_s: list[float]
    in_bucket: list[int]
    spilled: list[int]


class Dross(TypedDict):
    """The dross removal of one budget run: the balls, the operations, their timeline."""

    budget_s: float
    executed_s: float
    stopped: bool
    balls_in_bucket: int
    balls_spilled: int
    raking_operations: int
    scooping_operations: int
    operations: list[Operation]
    timeline: DrossTimeline


class Replay(TypedDict):
    """A manual record's demonstration repeated open loop over the budget."""

    efficiency_pct: float
    dross: Dross


class SkimScenario(ScenarioRecord, total=False):
    """A skim scenario record: the common keys, the raking disturbance, the dross."""

    disturbance: dict[str, float]
    distance_to_demo_m: float | None
    frames: dict[str, list[float]]
    efficiency_pct: float
    dross: Dross
    #: manual records: the demonstration repeated open loop over the budget
    replay: Replay
    tracking_m: dict[str, float]
    joint_speed_use: float
    #: timing = "time_optimal": per sub-task, the retimed, demonstrated and bound times (s)
    timing: dict[str, SubtaskTiming]


class SkimGroup(GroupCounts):
    """A summary group of skim runs: the counts, tracking, time per sub-task, the raking."""

    deviation_warnings: int
    tracking_max_m: float
    joint_speed_use_max: float
    time_s_mean: dict[str, float]
    t2_height_std_m_mean: float


#: ``metrics.json`` ``timing``: the family's record, with the pace of demonstrated timing.
SkimTiming = CycleTiming


class SkimMetrics(ReproduceMetrics):
    """The skim's ``05_reproduce/metrics.json``: the timing, every scene run, their summary."""

    speed_factor: float | None
    timing: SkimTiming
    scenarios: ReadOnly[NotRequired[Sequence[SkimScenario]]]
    summary: ReadOnly[NotRequired[Mapping[str, SkimGroup]]]


def skim_metrics(doc: ReproduceMetrics | None) -> SkimMetrics | None:
    """Return a skim run's reproduce document as the skim's (None: not reproduced).

    The report reads a run with the task that wrote it (a run folder holds one task's
    outputs), so the document is the skim's.
    """
    return cast("SkimMetrics | None", doc)


def disturbance(z: np.ndarray, zinc: float, rate_hz: float) -> dict[str, float]:
    """Tool height against the zinc level during raking: std, peak, oscillations per s.

    Oscillations: cycles per second of the height about its 0.5 s moving average (the
    thesis' "frequency of variation"), counted where the average is defined.
    """
    if z.size < 3:
        return {"std_m": math.nan, "peak_m": math.nan, "oscillations_per_s": math.nan}
    dev = z - zinc
    w = max(3, int(round(0.5 * rate_hz)) | 1)
    if dev.size > w:
        h = w // 2
        trend = np.convolve(dev, np.ones(w) / w, mode="valid")
        wobble = dev[h : h + trend.size] - trend
    else:
        wobble = dev - dev.mean()
    crossings = int(np.count_nonzero(np.diff(np.sign(wobble)) != 0))
    return {
        "std_m": round(float(np.std(dev)), 5),
        "peak_m": round(float(np.max(np.abs(dev))), 5),
        "oscillations_per_s": round(crossings / 2 / (wobble.size / rate_hz), 3),
    }


def efficiency(in_bucket: int, spilled: int, per_ball: float, penalty: float) -> float:
    """Dross removal efficiency in percent (thesis §5.1.4)."""
    return round(in_bucket * per_ball - spilled * penalty, 2)


def operations(labels: list[str], rate_hz: float) -> list[Operation]:
    """Raking (T2) and scooping (T3) operations as runs of ticks: kind, start_s, end_s.

    A run cut off by the end of the budget still counts (it was started).
    """
    kinds = {"T2": "raking", "T3": "scooping"}
    out: list[Operation] = []
    start = 0
    for i in range(1, len(labels) + 1):
        if i == len(labels) or labels[i] != labels[start]:
            if labels[start] in kinds:
                out.append(
                    {
                        "kind": kinds[labels[start]],
                        "start_s": round(start / rate_hz, 2),
                        "end_s": round(i / rate_hz, 2),
                    }
                )
            start = i
    return out


def score_run(
    name: str,
    kind: str,
    mode: str,
    ro: SkimRollout,
    cfg: SkimConfig,
    demo: tuple[np.ndarray, np.ndarray] | None,
) -> SkimScenario:
    """Return one run's scenario record; ``demo`` = (labels, positions) of its demonstration."""
    rate = cfg.reproduce.rate_hz
    labels = ro.label
    z = ro.executed[[i for i, s in enumerate(labels) if s == "T2"], 2] if labels else np.array([])
    score = run_score(ro, SKIM_SUBTASKS, rate)
    rec: SkimScenario = {
        "name": name,
        "kind": kind,
        "mode": mode,
        "success": (not ro.stopped) and all(s in labels for s in SKIM_SUBTASKS),
        "collisions": score["collisions"],
        "deviation_warnings": score["deviation_warnings"],
        "time_s": score["time_s"],
        "disturbance": disturbance(np.asarray(z), cfg.scene.zinc_level_m, rate),
        "tracking_m": score["tracking_m"],
        "joint_speed_use": score["joint_speed_use"],
    }
    if demo is not None and len(ro.executed):
        rec["distance_to_demo_m"] = distance_to_demo(ro, demo, SKIM_SUBTASKS)
    return rec


def summary(records: list[SkimScenario]) -> dict[str, SkimGroup]:
    """Return the per kind and mode means of the scenario records (``metrics.json``)."""
    return summarise(records, _group)


def _group(counts: GroupCounts, rs: list[SkimScenario]) -> SkimGroup:
    """Deviation warnings, tracking, time per sub-task and the raking disturbance of a group."""
    return {
        "scenes": counts["scenes"],
        "successes": counts["successes"],
        "success_rate": counts["success_rate"],
        "collisions": counts["collisions"],
        "deviation_warnings": sum(r["deviation_warnings"] for r in rs),
        "tracking_max_m": round(max(r["tracking_m"]["max"] for r in rs), 5),
        "joint_speed_use_max": round(max(r["joint_speed_use"] for r in rs), 4),
        "time_s_mean": {
            k: round(float(np.mean([r["time_s"][k] for r in rs])), 2)
            for k in ("T1", "T2", "T3", "total")
        },
        "t2_height_std_m_mean": round(
            float(np.nanmean([r["disturbance"]["std_m"] for r in rs])), 5
        ),
    }
