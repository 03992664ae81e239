"""A frame skill's cycle in each scene: its plan retimed along the arm's joint path there.

Every cell's reproduce times its runs here. ``timing = "time_optimal"``: each scene's
learned path is retimed by TOPP-RA (:func:`~lfdpipe.sim.retime.retime`) under the
joints' limits (:meth:`~lfdpipe.tasks.frameskill.config.ArmControl.joint_limits`) and
each sub-task's tool limits, along the joint path IK finds for it in that scene
(:func:`~lfdpipe.sim.retime.joint_path`, in the cell's world). The joint path is found
once per scene (:class:`Retiming` keeps it) and the plan retimed on it at every limit
the sweep measures (:func:`sweep_cycles`): the swept limit's value is chosen in the
scenes of the demonstrations by running the cell's own executions, and the runs made
at the value chosen are handed back, so a cell need not run them again.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Generic, TypeVar

import numpy as np
import numpy.typing as npt

from lfdpipe.executor import ExecutorConfig, map_ordered
from lfdpipe.sim.arm_exec import Trajectory
from lfdpipe.sim.retime import SubtaskTiming, ToolLimits, retime
from lfdpipe.tasks.frameskill.sweep import Watch, sweep_limit, with_limit

if TYPE_CHECKING:
    from lfdpipe.tasks.frameskill.config import ArmControl

__all__ = ["Cycle", "Retiming", "retimings", "retime_cycle", "SweepRun", "sweep_cycles"]

Array = npt.NDArray[np.float64]
J = TypeVar("J")
R = TypeVar("R")


@dataclass(frozen=True)
class Cycle:
    """A scene's cycle: the trajectory to execute and, retimed, per sub-task its times.

    ``extra``: the plan's further channels (a scoop's yaw and tilt) read at the new times.
    """

    traj: Trajectory
    timing: dict[str, SubtaskTiming] | None = None
    extra: dict[str, Array] = field(default_factory=dict)


@dataclass(frozen=True)
class Retiming:
    """One scene's plan to retime along its joint path, under these limits (to a worker).

    ``q``: the joints the retimer sees (the first ``len(acc)``); ``vel``, ``acc``: their
    velocity and acceleration limits; ``fraction`` of each is used; the new timing is
    sampled at ``rate_hz``.
    """

    plan: Trajectory
    q: Array
    vel: Array
    acc: Array
    limits: dict[str, ToolLimits]
    fraction: float
    rate_hz: float
    extra: dict[str, Array] = field(default_factory=dict)

    def at(self, limit: str, value: float) -> Retiming:
        """Return this retiming with the tool limit ``limit`` (``<sub-task>.<key>``) set."""
        return replace(self, limits=with_limit(self.limits, limit, value))


def retimings(
    r: ArmControl, plans: Sequence[Trajectory], paths: Sequence[tuple[Array, Array]], urdf: str,
    rate_hz: float, extras: Sequence[dict[str, Array]] | None = None,
) -> list[Retiming]:  # fmt: skip
    """Return each plan's retiming under the config's limits, on its joint path.

    ``paths``: per plan, the joint path IK found for it in its scene and the URDF's
    velocity limits (used where ``joint_speed_limits_dps`` is empty); ``extras``: per
    plan, channels to read at the new times.
    """
    out = []
    for k, (plan, (q, urdf_vel)) in enumerate(zip(plans, paths, strict=True)):
        vel, acc = r.joint_limits(q, urdf_vel, urdf)
        extra = extras[k] if extras is not None else {}
        out.append(
            Retiming(plan, q[:, : len(acc)], vel, acc, r.tool(), r.limit_fraction, rate_hz, extra)
        )
    return out


def retime_cycle(job: Retiming) -> Cycle:
    """Retime one plan by TOPP-RA; return the cycle, its times and its extra channels."""
    rt = retime(
        job.plan, job.q, job.vel, job.acc, job.fraction, job.rate_hz, job.limits,
        job.extra or None,
    )  # fmt: skip
    return Cycle(rt.traj, rt.times, rt.extra)


@dataclass(frozen=True)
class SweepRun(Generic[J, R]):
    """One run of the sweep: a scene's retiming at one value and the cell's execution of it.

    ``execute(job, cycle)`` runs the retimed cycle in the cell's scene and returns its
    scenario record and rollout; a module-level function, so the run goes to a worker.
    """

    retiming: Retiming
    job: J
    execute: Callable[[J, Cycle], tuple[Any, R]]


def _sweep_one(run: SweepRun[J, R]) -> tuple[Any, R, Cycle]:
    """Retime the cycle at the run's limits and execute it in the cell's scene."""
    cycle = retime_cycle(run.retiming)
    rec, ro = run.execute(run.job, cycle)
    return rec, ro, cycle


def sweep_cycles(
    r: ArmControl, runs: Sequence[SweepRun[J, R]], executor: ExecutorConfig,
    record: Callable[[int, Any, R], dict[str, Any]], scenes: dict[str, int],
    watches: Sequence[Watch] = (),
) -> tuple[dict[str, Any], list[tuple[R, Cycle]]]:  # fmt: skip
    """Measure ``r.sweep_limit`` over ``sweep_values`` in ``runs``; return the document.

    Each of ``runs`` is retimed at each value measured and executed (``r.sweep_search``:
    every value, or ascending up to the first that fails: :func:`sweep_limit`);
    ``record(i, rec, rollout)`` is what the sweep keeps of run ``i`` (a
    :func:`~lfdpipe.tasks.frameskill.sweep.run_record` with the cell's watched numbers).
    Returns the sweep's document and, for every run in order, its rollout and cycle at
    the value chosen.
    """
    results: dict[float, list[tuple[R, Cycle]]] = {}

    def measure(todo: list[tuple[float, int]]) -> list[dict[str, Any]]:
        jobs = [replace(runs[i], retiming=runs[i].retiming.at(r.sweep_limit, v)) for v, i in todo]
        done = map_ordered(_sweep_one, jobs, executor, "sweep runs")
        for (v, _), (_, ro, cycle) in zip(todo, done, strict=True):
            results.setdefault(float(v), []).append((ro, cycle))
        return [record(i, rec, ro) for (rec, ro, _), (_, i) in zip(done, todo, strict=True)]

    out = sweep_limit(r, len(runs), measure, executor.workers, scenes, watches)
    return out, results.get(float(out["chosen"]), [])
