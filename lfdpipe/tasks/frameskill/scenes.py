"""The scenes a frame skill is reproduced in, and the runs in each: every cell's reproduce.

A scene is one placement of the task frames: a training scene is a demonstration's own
(its frames from ``frames.parquet``), an unseen one is drawn by the cell. In each scene
the skill's cycle - its plan for the scene's frames, per ablation (the tabletop's
world-frame GMR), retimed along the arm's joint path there with the swept limit chosen
in the training scenes (:mod:`.cycles`) - is executed behind the monitor (mode
``autonomous``); in a training scene the demonstration can be replayed through the same
executor as the manual baseline (mode ``manual``). A cell says how (:class:`SceneCell`:
its plan, joint path, replay and execution); :func:`scene_cycles` times every cycle and
runs the sweep, :func:`drive` executes every run on the executor and hands back the
sweep's runs at the value chosen instead of running them again.

Seeds: every run of a scene is numbered in order (its autonomous runs, then its manual
one), from 1 over the scenes driven; the sweep's ``k``-th layout of the ``i``-th
training scene is seeded ``2 i + 1 + 1000 k``: its autonomous run's seed where each
training scene has one autonomous and one manual run (the dross bath's, whose balls
the seed lays out).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Generic, TypedDict, TypeVar

import numpy as np
import numpy.typing as npt
import pandas as pd

from lfdpipe.executor import ExecutorConfig, map_ordered
from lfdpipe.tasks.frameskill.cycles import (
    Cycle,
    Retiming,
    SweepRun,
    retime_cycle,
    retimings,
    sweep_cycles,
)
from lfdpipe.tasks.frameskill.frames import frame_poses
from lfdpipe.tasks.frameskill.sweep import Watch, limits_record, with_limit

if TYPE_CHECKING:
    from lfdpipe.tasks.frameskill.config import ArmControl

__all__ = [
    "Scene", "Run", "SceneCell", "Cycles", "CycleTiming", "training_scenes", "ScenePlans",
    "scene_cycles", "drive", "LAYOUT_SEED_STEP",
]  # fmt: skip

Array = npt.NDArray[np.float64]
F = TypeVar("F")
C = TypeVar("C")
R = TypeVar("R")
S = TypeVar("S")

#: Seed offset of a training scene's further dross layouts in the sweep (``sweep_seeds``).
LAYOUT_SEED_STEP = 1000


@dataclass(frozen=True)
class Scene(Generic[F]):
    """One placement of the task frames: name, kind, frame poses (wxyz), the cell's view.

    ``episode``: the demonstration whose frames these are (a training scene), else None,
    and ``demo`` its path (each sample's sub-task, its tool position); ``frames``: the
    cell's own form of the poses (the dross bath's ``TaskFrames``).
    """

    name: str
    kind: str
    pose: dict[str, Array]
    episode: int | None = None
    frames: F | None = None
    demo: tuple[npt.NDArray[np.object_], Array] | None = None


def training_scenes(
    frames: pd.DataFrame, limit: int, name: str, view: Callable[[pd.DataFrame], Any] | None = None,
    features: pd.DataFrame | None = None,
) -> list[Scene[Any]]:  # fmt: skip
    """Return a training scene per demonstration (the first ``limit``; 0: every one).

    ``name`` formats the episode index (``"training_{:02d}"``); ``view`` gives the cell's
    form of a demonstration's ``frames.parquet`` rows; with the segmented ``features``
    each scene holds its demonstration's path.
    """
    episodes = sorted(frames["episode_index"].unique())
    out: list[Scene[Any]] = []
    for e in episodes[:limit] if limit else episodes:
        rows = frames[frames["episode_index"] == e]
        tf = view(rows) if view is not None else None
        demo = None
        if features is not None:
            g = features[features["episode_index"] == e]
            demo = (g["segment"].to_numpy(dtype=object), g[["x", "y", "z"]].to_numpy())
        out.append(Scene(name.format(int(e)), "training", frame_poses(rows), int(e), tf, demo))
    return out


@dataclass(frozen=True)
class Run(Generic[C, F]):
    """One execution in a scene (pickled to a worker): the cell's context and the cycle."""

    ctx: C
    scene: Scene[F]
    mode: str
    ablation: str | None
    cycle: Cycle
    seed: int


@dataclass(frozen=True)
class SceneCell(Generic[C, F, S, R]):
    """How a cell runs its scenes: module-level functions, so the work goes to workers.

    ``joint_path(ctx, scene, plan)``: the joints IK finds along the plan in the scene and
    the URDF's velocity limits (the retimer's input); ``execute(run)``: the run's record
    and rollout; ``score(run, rollout)``: the record of a rollout already executed (the
    sweep's, at the value chosen).
    """

    joint_path: Callable[[C, Scene[F], Cycle], tuple[Array, Array]]
    execute: Callable[[Run[C, F]], tuple[S, R]]
    score: Callable[[Run[C, F], R], S]


@dataclass(frozen=True)
class _PathJob(Generic[C, F]):
    joint_path: Callable[[C, Scene[F], Cycle], tuple[Array, Array]]
    ctx: C
    scene: Scene[F]
    plan: Cycle


def _path_one(job: _PathJob[C, F]) -> tuple[Array, Array]:
    return job.joint_path(job.ctx, job.scene, job.plan)


@dataclass(frozen=True)
class ScenePlans(Generic[C, F]):
    """The cycles to time: the scenes driven, per (scene name, ablation) its plan.

    ``training``: the scenes the sweep runs in (default: the training scenes among
    ``scenes``), their plans (ablation None) among ``plans``; ``urdf`` names the arm in
    messages, ``rate_hz`` is the control rate the cycles are sampled at.
    """

    ctx: C
    scenes: list[Scene[F]]
    plans: dict[tuple[str, str | None], Cycle]
    urdf: str
    rate_hz: float
    training: list[Scene[F]] | None = None

    def sweep_scenes(self) -> list[Scene[F]]:
        """Return the scenes the sweep may run in."""
        if self.training is not None:
            return self.training
        return [sc for sc in self.scenes if sc.kind == "training"]


def _sweep_runs(
    r: ArmControl, sp: ScenePlans[C, F], cell: SceneCell[C, F, S, R],
    retimes: dict[tuple[str, str | None], Retiming], layouts: int,
) -> list[SweepRun[Run[C, F], R]]:  # fmt: skip
    """Return the sweep's runs: the first ``sweep_scenes`` training scenes, ``layouts`` each."""
    training = sp.sweep_scenes()
    runs = []
    for i, sc in enumerate(training[: r.sweep_scenes] if r.sweep_scenes else training):
        rt = retimes[(sc.name, None)]
        for k in range(layouts):
            seed = 2 * i + 1 + k * LAYOUT_SEED_STEP
            job = Run(sp.ctx, sc, "autonomous", None, Cycle(rt.plan, None, rt.extra), seed)
            runs.append(SweepRun(rt, job, _SweepExecute(cell.execute)))
    return runs


@dataclass(frozen=True)
class _SweepExecute(Generic[C, F, S, R]):
    """The cell's execution of a run at the cycle the sweep retimed (pickles by reference)."""

    execute: Callable[[Run[C, F]], tuple[S, R]]

    def __call__(self, run: Run[C, F], cycle: Cycle) -> tuple[S, R]:
        return self.execute(replace(run, cycle=cycle))


Cycles = dict[tuple[str, str | None], Cycle]


class CycleTiming(TypedDict, total=False):
    """``metrics.json`` ``timing``: how the cycles were timed.

    ``source = "demonstrated"``: as planned (a cell adds its ``speed_factor``);
    ``"time_optimal"``: retimed under the tool limits used (``tool_limits``), the swept
    one chosen by the limit sweep (``sweep``: :func:`~.sweep.choose_limit`'s document
    with the limit, the scenes and the search; its rows carry the numbers a cell watches
    under the cell's own keys; None without a sweep).
    """

    source: str
    speed_factor: float
    tool_limits: dict[str, dict[str, float]]
    sweep: dict[str, Any] | None


def scene_cycles(
    r: ArmControl, sp: ScenePlans[C, F], cell: SceneCell[C, F, S, R], executor: ExecutorConfig,
    record: Callable[[int, S, R], dict[str, Any]], watches: Sequence[Watch] = (),
    layouts: int = 1,
) -> tuple[Cycles, CycleTiming, dict[str, tuple[R, Cycle]]]:  # fmt: skip
    """Time every plan; return the cycles, the ``timing`` record and the sweep's runs.

    ``timing = "demonstrated"``: the plans as they are. ``"time_optimal"``: each plan
    retimed under the limits along its joint path in its scene (found once, on the
    executor), the swept one (``sweep_limit``) at the value measured in the training
    scenes' runs (``layouts`` dross layouts each; ``record(seed, rec, rollout)`` is
    what the sweep keeps of a run, with the cell's ``watches``). The sweep's first
    layout's rollout and cycle at the chosen value come back by scene name.
    """
    if r.timing != "time_optimal":
        return dict(sp.plans), {"source": "demonstrated"}, {}
    driven = {sc.name for sc in sp.scenes}
    keys = [k for k in sp.plans if k[0] in driven]
    scene = {sc.name: sc for sc in [*sp.scenes, *sp.sweep_scenes()]}
    # the sweep's scenes not driven, then the scenes driven: each plan's joint path once
    need = [k for k in sp.plans if k[0] not in driven] + keys if r.sweep_limit else keys
    jobs = [_PathJob(cell.joint_path, sp.ctx, scene[k[0]], sp.plans[k]) for k in need]
    paths = map_ordered(_path_one, jobs, executor, "joint paths")
    plans = [sp.plans[k] for k in need]
    rts = retimings(
        r, [p.traj for p in plans], paths, sp.urdf, sp.rate_hz, [p.extra for p in plans]
    )
    retimes = dict(zip(need, rts, strict=True))
    limits, sweep = r.tool(), None
    swept: dict[str, tuple[R, Cycle]] = {}
    if r.sweep_limit:
        runs = _sweep_runs(r, sp, cell, retimes, layouts)
        training = len(sp.sweep_scenes())
        used = {"swept": len(runs) // layouts, "training": training, "layouts": layouts}
        sweep, chosen = sweep_cycles(
            r, runs, executor, lambda i, rec, ro: record(runs[i].job.seed, rec, ro), used, watches
        )
        limits = with_limit(limits, r.sweep_limit, sweep["chosen"])
        swept = {
            run.job.scene.name: got
            for run, got in zip(runs, chosen, strict=True)
            if run.job.seed < LAYOUT_SEED_STEP  # a scene's first layout: its autonomous run
        }
    todo = [k for k in keys if not (k[1] is None and k[0] in swept)]
    done = map_ordered(
        retime_cycle, [replace(retimes[k], limits=limits) for k in todo], executor, "retiming"
    )
    cycles = dict(zip(todo, done, strict=True))
    cycles |= {(name, None): got[1] for name, got in swept.items()}
    timing: CycleTiming = {
        "source": "time_optimal", "tool_limits": limits_record(limits), "sweep": sweep,
    }  # fmt: skip
    return {k: cycles[k] for k in keys}, timing, swept


def drive(
    sp: ScenePlans[C, F], cell: SceneCell[C, F, S, R], cycles: Cycles, executor: ExecutorConfig,
    replay: Callable[[Scene[F]], Cycle] | None = None, manual_scenes: int = 0,
    done: dict[str, tuple[R, Cycle]] | None = None,
) -> list[tuple[Run[C, F], S, R]]:  # fmt: skip
    """Execute every scene's runs; return each run, its record and its rollout, in order.

    Per scene its cycles by ablation (mode ``autonomous``) and, with ``replay``, in a
    training scene its demonstration replayed (``manual``: in the first
    ``manual_scenes`` scenes; 0: every one). ``done``: autonomous runs the sweep already
    executed at the chosen value (by scene name), scored as they are, not run again.
    """
    jobs: list[Run[C, F]] = []
    seed = 0
    for k, sc in enumerate(sp.scenes):
        runs = [("autonomous", a, c) for (name, a), c in cycles.items() if name == sc.name]
        if replay is not None and sc.episode is not None:
            runs.append(("manual", None, replay(sc)))
        for mode, ablation, cycle in runs:
            seed += 1
            if mode == "manual" and manual_scenes and k >= manual_scenes:
                continue
            jobs.append(Run(sp.ctx, sc, mode, ablation, cycle, seed))
    reuse = done or {}

    def reused(job: Run[C, F]) -> bool:
        return job.mode == "autonomous" and job.ablation is None and job.scene.name in reuse

    ran = iter(map_ordered(cell.execute, [j for j in jobs if not reused(j)], executor, "runs"))
    out: list[tuple[Run[C, F], S, R]] = []
    for job in jobs:
        if reused(job):
            ro = reuse[job.scene.name][0]
            out.append((job, cell.score(job, ro), ro))
        else:
            rec, ro = next(ran)
            out.append((job, rec, ro))
    return out
