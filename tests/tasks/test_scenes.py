"""The frame-skill family's scene runs: which runs a cell's scenes get, their seeds, reuse.

``lfdpipe.tasks.frameskill.scenes.drive`` with a cell whose execution only records what
it was given (the runs go through the real executor config, one local worker): the
order of the runs, their seeds, the manual baseline only in the first ``manual_scenes``
scenes, and the sweep's runs scored as they are instead of run again.
"""

from __future__ import annotations

import numpy as np

from lfdpipe.sections import ExecutorConfig
from lfdpipe.sim.arm_exec import Trajectory
from lfdpipe.tasks.frameskill.cycles import Cycle
from lfdpipe.tasks.frameskill.scenes import Run, Scene, SceneCell, ScenePlans, drive

Rec = dict[str, object]


def _cycle(n: int) -> Cycle:
    return Cycle(Trajectory(np.zeros((n, 3)), np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)), ["a"] * n))


def _path(ctx: str, scene: Scene[None], plan: Cycle) -> tuple[np.ndarray, np.ndarray]:
    raise AssertionError("drive finds no joint paths")


def _execute(run: Run[str, None]) -> tuple[Rec, int]:
    return _score(run, len(run.cycle.traj.pos)), len(run.cycle.traj.pos)


def _score(run: Run[str, None], ro: int) -> Rec:
    return {"name": run.scene.name, "mode": run.mode, "ablation": run.ablation,
            "seed": run.seed, "ticks": ro, "ctx": run.ctx}  # fmt: skip


CELL = SceneCell(_path, _execute, _score)


def test_each_scene_gets_its_cycles_then_its_replay_numbered_in_order() -> None:
    pose = {"world": np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])}
    scenes: list[Scene[None]] = [
        Scene("demo_000", "training", pose, 0), Scene("demo_001", "training", pose, 1),
        Scene("demo_002", "training", pose, 2), Scene("unseen_00", "generalisation", pose),
    ]  # fmt: skip
    cycles = {(sc.name, None): _cycle(10) for sc in scenes}
    cycles[("unseen_00", "world_frame")] = _cycle(12)
    sp = ScenePlans("the cell's", scenes, cycles, "arm.urdf", 50.0)
    done = {"demo_001": (99, _cycle(10))}  # the sweep ran it: 99 ticks, not 10
    runs = drive(sp, CELL, cycles, ExecutorConfig(workers=1), lambda sc: _cycle(7), 2, done)
    got = [(r["name"], r["mode"], r["ablation"], r["seed"], r["ticks"]) for _, r, _ in runs]
    assert got == [
        ("demo_000", "autonomous", None, 1, 10), ("demo_000", "manual", None, 2, 7),
        ("demo_001", "autonomous", None, 3, 99), ("demo_001", "manual", None, 4, 7),
        # the third training scene replays nothing (manual_scenes = 2): its seed is kept
        ("demo_002", "autonomous", None, 5, 10),
        ("unseen_00", "autonomous", None, 7, 10), ("unseen_00", "autonomous", "world_frame", 8, 12),
    ]  # fmt: skip
    assert all(r["ctx"] == "the cell's" for _, r, _ in runs)
    # without a replay: the cycles alone, and nothing reused
    runs = drive(sp, CELL, cycles, ExecutorConfig(workers=1))
    assert [(r["mode"], r["seed"], r["ticks"]) for _, r, _ in runs][:2] == [
        ("autonomous", 1, 10), ("autonomous", 2, 10),
    ]  # fmt: skip
