"""The closed-loop operator of the dross budget, and the dross the learned cycle removes."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from lfdpipe.schemas import read_table
from lfdpipe.sim.arm_exec import Control
from lfdpipe.sim.skim import sample_frames
from lfdpipe.sim.skim_exec import Observation, Trajectory, execute
from lfdpipe.sim.teleop_skim import ClosedLoopOperator, rake_ends
from lfdpipe.tasks import load_config
from lfdpipe.tasks.skim.reproduce import (
    _scenes,
    budget_trajectory,
    cycle_trajectory,
    reproduction_physics,
    subtask_durations,
)
from lfdpipe.tasks.skim.scoring import efficiency
from tests.conftest import CONFIGS

CFG = load_config(CONFIGS / "skim.toml")


def test_an_operator_in_closed_loop_is_given_what_it_sees() -> None:
    frames = sample_frames(CFG.scene, np.random.default_rng(0))
    a = np.array([0.5, -0.1, 0.4])
    seen: list[Observation] = []

    def hold(p: np.ndarray, n: int) -> Trajectory:
        return Trajectory(np.tile(p, (n, 1)), np.zeros(n), np.full(n, 0.1), ["T1"] * n)

    def more(obs: Observation) -> Trajectory | None:
        seen.append(obs)
        return hold(a + [0.0, 0.05 * len(seen), 0.0], 50) if len(seen) < 3 else None

    ro = execute(reproduction_physics(CFG), frames, hold(a, 100), np.random.default_rng(1),
                 Control(), balls=True, more=more)  # fmt: skip
    assert [o.tick for o in seen] == [100, 150, 200]  # after each trajectory, then it stopped
    assert len(ro.t) == len(ro.executed) == len(ro.label) == len(ro.mahalanobis) == 200
    assert np.isfinite(ro.executed).all() and not ro.stopped
    for o in seen:
        assert np.array_equal(o.tcp, ro.executed[o.tick - 1]) and o.tilt == 0.1
        assert o.balls.shape == (30, 3) and o.in_bucket.shape == (30,) and not o.in_bucket.any()
    # it went where the appended trajectories said
    assert np.linalg.norm(ro.executed[-1] - (a + [0.0, 0.1, 0.0])) < 0.01


def test_the_operator_rakes_where_the_dross_is_and_clear_of_the_walls() -> None:
    sc = reproduction_physics(CFG)
    frames = sample_frames(sc, np.random.default_rng(500))
    op = ClosedLoopOperator(sc, CFG.operator, frames, 100.0, 100.0, np.random.default_rng(0))
    p1, p2 = np.asarray(frames.tp1[:2]), np.asarray(frames.tp2[:2])
    length = float(np.linalg.norm(p2 - p1))
    u = (p2 - p1) / length
    n = np.array([-u[1], u[0]])
    z = sc.zinc_level_m

    def balls(along: list[float], side: list[float]) -> np.ndarray:
        xy = p1 + np.outer(along, u) + np.outer(side, n)
        return np.column_stack([xy, np.full(len(along), z)])

    # dross left near TP2, 3 cm to the left: the lane starts after TP1 and moves left
    offset, reach, start = op._lane(balls([0.30, 0.34, 0.36], [0.03, 0.03, 0.02]))
    assert math.isclose(offset, 0.03, abs_tol=1e-12) and reach == 0.0
    r, depth = sc.ball_radius_m, sc.tool_size[1]
    # the back lip a ball's width behind the nearest ball
    assert math.isclose(start, 0.30 - r - depth / 2 - 2 * r, abs_tol=1e-12)
    # dross pushed past TP2 against the end wall: the rake goes on, as far as the walls allow
    offset, reach, start = op._lane(balls([length + 0.08], [0.0]))
    assert abs(offset) < 1e-12 and 0.0 < reach < 0.08 + r - depth / 2
    assert op._clear(offset, reach, start) == (True, True)
    assert not op._clear(offset, reach + 0.01, start)[1]  # 2 mm steps: the last clear one
    end = rake_ends(frames, offset, reach, start)[1]
    assert math.isclose(float((end - p1) @ u), length + reach, abs_tol=1e-12)
    # nothing floating: the operator stops
    obs = Observation(500, np.array([0.3, 0.5, 0.4]), 0.0, 0.0, np.zeros((0, 3)),
                      np.zeros(0, dtype=bool))  # fmt: skip
    op.dumped = False
    assert op(obs) is None


def test_the_operator_in_closed_loop_removes_the_dross() -> None:
    sc = reproduction_physics(CFG)
    frames = sample_frames(sc, np.random.default_rng(500))
    op = ClosedLoopOperator(sc, CFG.operator, frames, 100.0, 100.0, np.random.default_rng(4000))
    ro = execute(sc, frames, op.first(), np.random.default_rng(999),
                 CFG.reproduce.control(CFG.reproduce.rate_hz), balls=True, more=op)  # fmt: skip
    assert not ro.stopped and len(ro.t) <= 10_000  # within the 100 s budget
    pct = efficiency(ro.balls_in_bucket, ro.balls_spilled, 100 / 30, 2.0)
    assert pct >= 85.0 and ro.balls_spilled <= 1, (ro.balls_in_bucket, ro.balls_spilled)
    # it saw what the first pass left and raked there: a lane starting after TP1
    assert len(op.passes) >= 2 and op.passes[0]["start_m"] == 0.0
    assert op.passes[1]["start_m"] > 0.1


def test_the_learned_cycle_dumps_the_dross_into_the_bucket(skim_fitted: Path) -> None:
    from lfdpipe.io.artefacts import load_model

    frames = read_table(skim_fitted / "02_extract" / "frames.parquet").to_pandas()
    segs = read_table(skim_fitted / "03_segment" / "segments.parquet").to_pandas()
    arrays, meta = load_model(skim_fitted / "models", CFG.fit.name, 1)
    assert meta["extra"] == ["tilt"]  # the shipped config learns the scoop's tilt
    scene = _scenes(CFG, frames)[0]
    one = cycle_trajectory(arrays, meta, scene.pose, scene.frames, subtask_durations(segs), CFG,
                           1.0)  # fmt: skip
    # the learned dump: GMR's mean over the demonstrations' 35 deg tilts (28 deg here; at
    # unequal phases the peaks average lower), never past them
    peak = math.degrees(float(one.tilt.max()))
    assert 0.6 * CFG.operator.dump_tilt_deg <= peak <= CFG.operator.dump_tilt_deg + 1.0
    rep = budget_trajectory(one, 100.0, 100.0)
    ro = execute(reproduction_physics(CFG), scene.frames, rep, np.random.default_rng(999),
                 CFG.reproduce.control(CFG.reproduce.rate_hz), balls=True)  # fmt: skip
    pct = efficiency(ro.balls_in_bucket, ro.balls_spilled, 100 / 30, 2.0)
    # thesis: 68 % autonomous; the level scoop of the first wave left -1 % here
    assert pct >= 68.0 and ro.balls_spilled <= 1, (ro.balls_in_bucket, ro.balls_spilled)
