"""lfd reproduce (skim): metrics by hand, and a reduced run on the sample datasets."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from lfdpipe.cli import app
from lfdpipe.tasks.frameskill.scoring import subtask_times
from lfdpipe.tasks.skim.scoring import disturbance, efficiency
from tests.conftest import CONFIGS, copy_run


def test_metrics_of_a_hand_built_rollout() -> None:
    labels = ["T1"] * 150 + ["T2"] * 300 + ["T3"] * 50
    assert subtask_times(labels, ("T1", "T2", "T3"), 100.0) == {
        "T1": 1.5, "T2": 3.0, "T3": 0.5, "total": 5.0
    }  # fmt: skip
    t = np.arange(400) / 100.0
    z = 0.22 + 0.002 * np.sin(2 * np.pi * 2.0 * t)  # 2 Hz wobble of 2 mm about the level
    d = disturbance(z, 0.22, 100.0)
    assert d["std_m"] == pytest.approx(0.002 / np.sqrt(2), rel=0.02)
    assert d["peak_m"] == pytest.approx(0.002, rel=0.01)
    assert d["oscillations_per_s"] == pytest.approx(2.0, rel=0.1)
    # thesis: 21 of 30 balls with one spilled -> 21 x 3.333 - 2 = 68 %
    assert efficiency(21, 1, 100 / 30, 2.0) == pytest.approx(68.0, abs=0.01)


@pytest.mark.slow
def test_reduced_reproduction_on_the_sample_datasets(
    runner: CliRunner, skim_fitted: Path, tmp_path: Path
) -> None:
    cfg = str(CONFIGS / "skim.toml")
    run = str(copy_run(skim_fitted, tmp_path / "run"))
    reduced = [
        "--set", "reproduce.training_scenes=2", "--set", "reproduce.generalisation_scenes=1",
        "--set", "reproduce.budget_scenes=0", "--set", "reproduce.balls=false",
        "--set", "reproduce.sweep_values=[15.0, 60.0]", "--set", "reproduce.sweep_seeds=2",
        "--set", "reproduce.manual_scenes=1", "--set", 'reproduce.sweep_search="every"',
        "--set", "reproduce.sweep_height_std_max_m=0.0",
    ]  # fmt: skip
    res = runner.invoke(app, ["reproduce", cfg, "--run-dir", run, "--json", *reduced])
    assert res.exit_code == 0, res.output
    m = json.loads(res.stdout)
    assert m.pop("up_to_date") is False
    assert m["model"] == {"name": "skim-tpgmm", "version": 1}
    auto = [s for s in m["scenarios"] if s["mode"] == "autonomous"]
    manual = [s for s in m["scenarios"] if s["mode"] == "manual"]
    assert {s["kind"] for s in auto} == {"training", "generalisation"} and len(auto) == 3
    assert [s["name"] for s in manual] == ["training_00"]  # reproduce.manual_scenes
    for s in auto:
        assert s["success"] and s["collisions"] == 0
        assert set(s["time_s"]) == {"T1", "T2", "T3", "total"}
        # reachable and continuous: within 2 cm of the commanded path, joints within limits
        assert s["tracking_m"]["max"] <= 0.02 and s["joint_speed_use"] <= 1.05
        if s["kind"] == "training":
            assert s["deviation_warnings"] == 0
    # retimed: each scene its own time, within its bound under every limit, none exceeded
    timing = m["timing"]
    assert timing["source"] == "time_optimal" and m["speed_factor"] is None
    for s in auto:
        for sub, t in s["timing"].items():
            assert t["bound_all"] <= t["retimed"] <= 1.1 * t["bound_all"] + 0.02, (s["name"], sub)
            assert t["time_optimal_bound"] <= t["bound_all"] + 1e-3
            assert all(v <= 1.0 + 1e-3 for v in t["peak_use"].values()), t["peak_use"]
            assert 0.0 < sum(t["active"].values()) <= 1.0 + 1e-3  # the time riding a bound
        assert s["timing"]["T2"]["active"]["tool_horizontal_speed"] > 0.9  # the raking bound
    assert len({s["time_s"]["total"] for s in auto}) == len(auto)
    # the sweep: T3's turning rate at two values in both training scenes, two dross
    # layouts each (the first seeded as the scene's own autonomous run), chosen by its rule
    sweep = timing["sweep"]
    assert sweep["limit"] == "T3.turn_dps"
    assert [r["value"] for r in sweep["sweep"]] == [15.0, 60.0]
    for r in sweep["sweep"]:
        assert [(x["name"], x["seed"]) for x in r["scenes"]] == [
            ("training_00", 1), ("training_00", 1001), ("training_01", 3), ("training_01", 1003)
        ]  # fmt: skip
        assert r["passed"] == (r["failed_on"] == [])
    slow, fast = sweep["sweep"]
    assert sweep["chosen"] == (60.0 if slow["passed"] and fast["passed"] else 15.0)
    assert timing["tool_limits"]["T3"]["turn_dps"] == sweep["chosen"]
    # the sweep's times are the executed rollouts': the dump's tilt 4 times as fast
    assert fast["time_s_mean"] < slow["time_s_mean"] - 2.0
    # the runs use the chosen value: their time is the sweep's at that value
    chosen = next(r for r in sweep["sweep"] if r["value"] == sweep["chosen"])
    t_auto = m["summary"]["training_autonomous"]["time_s_mean"]["total"]
    assert t_auto == pytest.approx(chosen["time_s_mean"], abs=0.01)
    assert t_auto <= 0.83 * sum(auto[0]["timing"][k]["demonstrated"] for k in ("T1", "T2", "T3"))
    assert all(s["distance_to_demo_m"] < 0.1 for s in auto if s["kind"] == "training")
    out = tmp_path / "run" / "05_reproduce"
    roll = pd.read_parquet(out / "rollouts.parquet")
    expected = {"scenario", "mode", "t_s", "subtask", "cmd_x", "exe_z", "mahalanobis"}
    assert expected <= set(roll.columns)
    # the commanded cycle has no jump where one sub-task hands over to the next: each
    # starts and ends at rest
    for _, g in roll[roll["mode"] == "autonomous"].groupby("scenario"):
        step = np.linalg.norm(np.diff(g[["cmd_x", "cmd_y", "cmd_z"]].to_numpy(), axis=0), axis=1)
        lab = g["subtask"].to_numpy()
        at = np.flatnonzero(lab[1:] != lab[:-1])
        assert len(at) == 2 and step[at].max() < 1e-3
        # each sub-task within its tool limits ([reproduce.tool_limits], at 100 Hz): TOPP-RA
        # holds them at its gridpoints, a tick apart; between two, where the stroke comes
        # out of its settle at T2's start, one tick runs up to 12 % over
        assert step[lab[1:] == "T1"].max() <= 0.25 / 100 * 1.02
        flat = np.linalg.norm(np.diff(g[["cmd_x", "cmd_y"]].to_numpy(), axis=0), axis=1)
        assert flat[lab[1:] == "T2"].max() <= 0.015 / 100 * 1.2
        assert np.percentile(flat[lab[1:] == "T2"], 99) <= 0.015 / 100 * 1.01
    assert json.loads((out / "metrics.json").read_text()) == m
    from lfdpipe.io.info import info_from_mcap

    topics = {t.topic: t for t in info_from_mcap(out / "repro.mcap").topics}
    assert topics["/tf_static"].count == 1
    paths = [t for name, t in topics.items() if name.endswith("/path")]
    assert len(paths) == 4 and all(t.msgtype == "nav_msgs/msg/Path" for t in paths)
    # unchanged inputs, config and code: skipped
    res = runner.invoke(app, ["reproduce", cfg, "--run-dir", run, "--json", *reduced])
    assert json.loads(res.stdout)["up_to_date"] is True


def test_the_budget_is_enforced_and_operations_counted() -> None:
    from lfdpipe.sim.skim_exec import Trajectory
    from lfdpipe.tasks.skim.reproduce import budget_trajectory
    from lfdpipe.tasks.skim.scoring import operations

    rate = 100.0
    labels = ["T1"] * 1000 + ["T2"] * 1500 + ["T3"] * 1700  # a 42 s cycle
    n = len(labels)
    one = Trajectory(np.zeros((n, 3)), np.zeros(n), np.zeros(n), labels)
    rep = budget_trajectory(one, 100.0, rate)
    # exactly 100 s of ticks: two whole cycles and 16 s of a third (T1 and 6 s of T2)
    assert len(rep.pos) == len(rep.label) == len(rep.yaw) == 10_000
    ops = operations(rep.label, rate)
    assert [o["kind"] for o in ops] == ["raking", "scooping", "raking", "scooping", "raking"]
    assert ops[0] == {"kind": "raking", "start_s": 10.0, "end_s": 25.0}
    assert ops[-1] == {"kind": "raking", "start_s": 94.0, "end_s": 100.0}  # cut by the budget


def test_repeated_cycles_go_back_no_faster_than_the_cycle_moves() -> None:
    from lfdpipe.sim.skim_exec import Trajectory
    from lfdpipe.tasks.skim.reproduce import budget_trajectory

    # a cycle from home over to the bucket, turning the scoop by 95 deg on the way
    u = np.linspace(0.0, 1.0, 3000)
    t = u * u * (3 - 2 * u)
    home, bucket = np.r_[0.3, -0.34, 0.55], np.r_[0.24, 0.54, 0.47]
    pos = home + t[:, None] * (bucket - home)
    yaw, tilt = np.radians(-5 + 95 * t), np.zeros_like(t)
    one = Trajectory(pos, yaw, tilt, ["T1"] * 1000 + ["T2"] * 1000 + ["T3"] * 1000)
    rep = budget_trajectory(one, 100.0, 100.0)
    assert len(rep.pos) == len(rep.label) == len(rep.yaw) == 10_000
    step = np.linalg.norm(np.diff(rep.pos, axis=0), axis=1)
    inside = np.linalg.norm(np.diff(pos, axis=0), axis=1).max()
    assert step.max() <= inside + 1e-12  # no jump back to home (85 cm unjoined)
    assert np.abs(np.diff(rep.yaw)).max() < np.radians(1.0)  # nor a 95 deg turn in a tick
    # the way back (labelled T1) then the whole cycle again, from home
    back = np.flatnonzero(np.array(rep.label[3000:]) == "T2")[0] - 1000
    # minimum jerk peaks at 1.875x its mean speed: as long as the cycle's largest step needs
    assert back == np.ceil(1.875 * np.linalg.norm(bucket - home) / inside)
    assert np.array_equal(rep.pos[3000 + back : 6000 + back], pos)
    assert rep.label[3000 : 3000 + back] == ["T1"] * back


def test_blended_parts_join_without_a_jump_and_end_where_they_did() -> None:
    from lfdpipe.tasks.frameskill.plan import blend_parts

    # moves that slow down where they end and start, as the demonstrations' sub-tasks do
    u = np.linspace(0.0, 1.0, 400)[:, None]
    t = u * u * (3 - 2 * u)
    a = np.hstack([0.2 * t, 0 * t, 0 * t])
    b = np.hstack([0.2 + 0.2 * t, 0.02 + 0 * t, 0.01 + 0 * t])  # starts 22 mm off
    out = blend_parts([a, b])
    steps = np.linalg.norm(np.diff(np.vstack(out), axis=0), axis=1)
    inside = np.linalg.norm(np.diff(b, axis=0), axis=1).max()
    assert steps.max() <= inside + 1e-12  # as slow as the parts' own steps
    assert np.allclose(out[1][0], a[-1]) and np.allclose(out[1][-1], b[-1])
    assert np.array_equal(out[0], a)


def _row(
    value: float, warnings: int = 0, spilled: int = 0, ok: int = 2, track: float = 0.01,
    height: float = 0.001,
) -> dict[str, Any]:  # fmt: skip
    scenes = [{"name": f"training_0{i}"} for i in range(2)]
    return {
        "value": value, "successes": ok, "deviation_warnings": warnings, "balls_spilled": spilled,
        "tracking_max_m": track, "t2_height_std_m_mean": height, "scenes": scenes,
    }  # fmt: skip


def test_the_limit_is_the_largest_of_an_unbroken_run_of_passes_from_the_smallest() -> None:
    from lfdpipe.tasks.frameskill.sweep import choose_limit as choose
    from lfdpipe.tasks.skim.reproduce import dross_watches

    def choose_limit(rows: list[dict[str, Any]], track: float, height: float = 0.0) -> Any:
        return choose(rows, track, dross_watches(height))

    rows = [_row(3.0, 0, 0), _row(0.5, 1, 2), _row(1.0, 1, 2), _row(2.0, 1, 3)]
    got = choose_limit(rows, 0.02)
    # 2.0 spills more than the reference (0.5) did, so 3.0 (which passes alone) is not reached
    assert got["chosen"] == 1.0 and got["reference_passed"] is True
    assert got["stopped_by"] == {"value": 2.0, "failed_on": ["3 spilled"]}
    assert [r["value"] for r in got["sweep"]] == [0.5, 1.0, 2.0, 3.0]
    assert [r["passed"] for r in got["sweep"]] == [True, True, False, True]
    # more warnings, a failed scene, tracking beyond the limit, a rougher rake: each fails
    got = choose_limit([_row(1.0), _row(1.2, warnings=1)], 0.02)
    assert got["chosen"] == 1.0 and got["stopped_by"]["failed_on"] == ["1 deviation warning"]
    got = choose_limit([_row(1.0), _row(1.2, ok=1), _row(1.5, track=0.03)], 0.02)
    assert got["sweep"][1]["failed_on"] == ["1 unsuccessful"]
    assert got["sweep"][2]["failed_on"] == ["tracking 30.0 mm"]
    got = choose_limit([_row(1.0), _row(2.0, height=0.0011)], 0.02, 0.00102)
    assert got["chosen"] == 1.0 and got["stopped_by"]["failed_on"] == ["T2 height std 1.10 mm"]
    assert choose_limit([_row(1.0), _row(2.0, height=0.0011)], 0.02)["chosen"] == 2.0
    # the reference failing itself: it stays, and the record says so
    got = choose_limit([_row(1.0, ok=1), _row(2.0)], 0.02)
    assert got["chosen"] == 1.0 and got["reference_passed"] is False
    assert got["stopped_by"] is None


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.lists(
            st.tuples(
                st.booleans(),
                st.integers(0, 2),
                st.integers(0, 2),
                st.booleans(),
                st.floats(0.0008, 0.0012),
            ),  # fmt: skip
            min_size=4,
            max_size=4,
        ),  # fmt: skip
        min_size=5,
        max_size=5,
    ),  # fmt: skip
    st.integers(1, 3),
    st.sampled_from([0.0, 0.001]),
)
def test_the_search_until_a_failure_chooses_the_limit_of_the_whole_sweep(
    table, chunk, height
) -> None:
    """Any outcome of 4 runs at each of 5 values: the same choice, from fewer runs."""
    from lfdpipe.tasks.frameskill.sweep import choose_limit, search_limits
    from lfdpipe.tasks.skim.reproduce import dross_watches

    watches = dross_watches(height)
    values = [0.5, 1.0, 2.0, 4.0, 8.0]
    ran: list[tuple[float, int]] = []

    def measure(todo: list[tuple[float, int]]) -> list[dict]:
        ran.extend(todo)
        out = []
        for v, i in todo:
            ok, warn, spill, far, std = table[values.index(v)][i]
            run = {"name": f"training_{i:02d}", "success": ok, "deviation_warnings": warn,
                   "balls_spilled": spill, "tracking_max_m": 0.03 if far else 0.01,
                   "time_s": 50.0 / v, "joint_speed_use": 0.3, "t2_height_std_m": std,
                   "balls_in_bucket": 5}  # fmt: skip
            out.append(run)
        return out

    rows = search_limits(values, 4, measure, 0.02, "every", 1, watches)
    every = choose_limit(rows, 0.02, watches)
    assert len(ran) == 20
    ran.clear()
    rows = search_limits(values, 4, measure, 0.02, "until_failure", chunk, watches)
    quick = choose_limit(rows, 0.02, watches)
    assert quick["chosen"] == every["chosen"]
    assert quick["reference_passed"] == every["reference_passed"]
    assert 4 <= len(ran) <= 20
    assert len(set(ran)) == len(ran)  # no run twice
    # the rows measured in full are the whole sweep's rows
    whole = {r["value"]: r for r in every["sweep"]}
    for r in quick["sweep"]:
        if len(r["scenes"]) == 4:
            assert r["passed"] == whole[r["value"]]["passed"]
        else:  # stopped at its first failing chunk: it fails over every run too
            assert not r["passed"] and not whole[r["value"]]["passed"]
