"""The closed-loop driver's options (lfdpipe/sim/driving.py), alone and in the corridor.

The pure pieces against hand-computed values; then each option of the reactive family's
driver in a real closed-loop lap of ``configs/corridor.toml`` (world2d, one start pose),
against the same lap without it.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from lfdpipe.cli import app
from lfdpipe.errors import ConfigError, InputError
from lfdpipe.io.artefacts import load_model
from lfdpipe.schemas import read_table
from lfdpipe.sim.driving import (
    JunctionRule,
    SideOpening,
    WidthAdapter,
    choose_among,
    junction_creep,
    lane_reflex,
    limiter_scale,
    side_offset,
)
from lfdpipe.tasks import load_config
from lfdpipe.tasks.reactive.config import driver_variant
from lfdpipe.tasks.reactive.drive import drive_scenes
from lfdpipe.tasks.reactive.fit import fit_reactive
from tests.conftest import CONFIGS, copy_run

NEXT = np.array([[1, 1, 0], [0, 1, 1], [1, 0, 1]], dtype=bool)
FIRST = np.array([0, 1, 0], dtype=bool)


def test_the_choice_keeps_to_demonstrated_transitions() -> None:
    p = np.array([0.1, 0.2, 0.7])
    assert choose_among(p, -1, False, NEXT, FIRST) == (1, 1.0)  # only action 1 starts
    a, prob = choose_among(p, 0, False, NEXT, FIRST)  # 0 -> 2 never demonstrated
    assert a == 1 and math.isclose(prob, 0.2 / 0.3)
    assert choose_among(p, 1, False, NEXT, FIRST)[0] == 2
    # a committed action that just ended does not go on when another is allowed
    assert choose_among(np.array([0.1, 0.8, 0.1]), 1, True, NEXT, FIRST)[0] == 2
    # nothing allowed scores: the first allowed action, probability 0
    assert choose_among(np.array([0.0, 0.0, 1.0]), 0, False, NEXT, FIRST) == (0, 0.0)


def test_the_lane_reflex_steers_to_the_middle_within_its_limit() -> None:
    assert side_offset(1.0, 2.0, 2.5) == -0.5  # nearer the left wall: steer right
    assert math.isnan(side_offset(1.0, 3.0, 2.5))  # an opening on the right
    assert math.isnan(side_offset(math.inf, 1.0, 2.5))
    steady = [0.1] * 10  # 0.1 m left of the middle, not moving: gain x offset
    assert math.isclose(lane_reflex(steady, 8.0, 2.0, 6.0, 10.0), math.radians(0.8))
    # moving left at 0.1 m/s (the mean of the last 5 vs the 5 before, 0.5 s apart)
    drift = [0.05 * i / 5 for i in range(10)]
    now, rate = np.mean(drift[-5:]), (np.mean(drift[-5:]) - np.mean(drift[:5])) / 0.5
    want = math.radians(8.0) * (now + 2.0 * rate)
    assert math.isclose(lane_reflex(drift, 8.0, 2.0, 6.0, 10.0), want)
    assert lane_reflex([5.0] * 10, 8.0, 2.0, 6.0, 10.0) == math.radians(6.0)  # limited
    assert lane_reflex([0.1] * 5, 8.0, 2.0, 6.0, 10.0) == 0.0  # too few scans
    assert lane_reflex([0.1] * 9 + [math.nan], 8.0, 2.0, 6.0, 10.0) == 0.0


def test_the_limiter_ramps_from_full_speed_to_a_stop() -> None:
    assert limiter_scale(3.0, 2.5, 0.8) == 1.0
    assert limiter_scale(0.5, 2.5, 0.8) == 0.0
    assert math.isclose(limiter_scale(1.65, 2.5, 0.8), 0.5)
    assert limiter_scale(math.inf, 2.5, 0.8) == 1.0  # nothing ahead


def _lap(corridor_run: Path, sets: list[str], arrays: dict[str, np.ndarray] | None = None):
    cfg = load_config(CONFIGS / "corridor.toml", ["scene.starts=[[2, 0.8, 0]]", *sets])
    model, _ = load_model(corridor_run / "models", cfg.fit.name)
    records, rollouts, _ = drive_scenes(cfg, arrays or model, cfg.actions.actions)
    return records[0], rollouts


def _pairs(runs: list[tuple[str, int]]) -> set[tuple[str, str]]:
    """The transitions of a rollout: (action, next action) of consecutive runs."""
    return {(a[0], b[0]) for a, b in zip(runs[:-1], runs[1:], strict=True)}


def _runs(actions: np.ndarray) -> list[tuple[str, int]]:
    """(action, steps) of every run of one action in a rollout."""
    cut = np.flatnonzero(np.r_[True, actions[1:] != actions[:-1], True])
    return [(str(actions[a]), int(b - a)) for a, b in zip(cut[:-1], cut[1:], strict=True)]


@pytest.mark.slow
def test_each_driver_option_changes_the_corridor_lap_as_it_says(corridor_run: Path) -> None:
    base, rows = _lap(corridor_run, [])
    assert base["success"] and base["collisions"] == 0
    model, _ = load_model(corridor_run / "models", "corridor-policy")
    vocab = load_config(CONFIGS / "corridor.toml").actions.actions
    runs = _runs(rows["action"].to_numpy(dtype=object))
    assert ("forward", "veer_right") in _pairs(runs)
    # transitions: forbid forward -> veer_right and the lap never makes it
    arrays = dict(model)
    arrays["action_next"] = model["action_next"].copy()
    arrays["action_next"][vocab.index("forward"), vocab.index("veer_right")] = False
    rec, rows = _lap(corridor_run, ["reproduce.transitions=true"], arrays)
    runs = _runs(rows["action"].to_numpy(dtype=object))
    assert ("forward", "veer_right") not in _pairs(runs)
    # hold: every new action lasts at least hold_fraction x its shortest segment (2 s)
    arrays = dict(model, action_min_s=np.full(len(vocab), 4.0))
    rec, rows = _lap(corridor_run, ["reproduce.hold_fraction=0.5"], arrays)
    steps = [n for _, n in _runs(rows["action"].to_numpy(dtype=object))[:-1]]
    rate = load_config(CONFIGS / "corridor.toml").scene.scan_rate_hz
    assert min(steps) >= 2.0 * rate
    assert (
        min(n for _, n in _runs(_lap(corridor_run, [])[1]["action"].to_numpy(object))) < 2.0 * rate
    )
    # commit_turns: a turn runs through its demonstrated angle before the next decision
    arrays = dict(model, action_angle=np.where(model["action_angle"] > 0, math.radians(30), 0.0))
    rec, rows = _lap(corridor_run, ["reproduce.commit_turns=true"], arrays)
    yaw = np.unwrap(rows["yaw"].to_numpy(dtype=np.float64))
    act = rows["action"].to_numpy(dtype=object)
    cut = np.flatnonzero(np.r_[True, act[1:] != act[:-1], True])
    turns = [
        (a, b)
        for a, b in zip(cut[:-1], cut[1:], strict=True)
        if act[a] != "forward" and b < len(act)
    ]
    assert turns and all(abs(yaw[b] - yaw[a]) >= math.radians(29) for a, b in turns)
    # the limiter: slower near a wall ahead, so the lap takes longer, still without contact
    rec, rows = _lap(corridor_run, ["reproduce.limiter_sector='front'"])
    assert rec["success"] and rec["collisions"] == 0
    assert rec["time_s"]["total"] > base["time_s"]["total"] + 2.0


def test_the_width_adapter_reads_a_narrower_drift_as_the_demonstrated_one() -> None:
    w = WidthAdapter(
        side_sum_m=3.0, walls_within_m=2.5, window=3, front_from_m=2.0, max_range_m=5.0
    )
    assert w.read(4.0, 0.9, 1.1, observe=False) == (4.0, 0.9, 1.1)  # nothing measured yet
    front, left, right = w.read(4.0, 0.9, 1.1, observe=True)  # a 2.0 m drift (sides' sum)
    assert w.shift == 0.5 and (left, right) == (1.4, 1.6)  # the offset from the middle kept
    assert front == 5.0  # 4.0 m x 3.0 / 2.0, capped at the sensor's range
    assert w.read(1.5, 0.9, 5.0, observe=True) == (1.5, 1.4, 5.0)  # a wall ahead, no echo
    assert w.sums == [2.0]  # the side without echo is no wall: not a width
    off = WidthAdapter(math.nan, 2.5, 3, 2.0, 5.0)
    assert not off.on and off.read(4.0, 0.9, 1.1, True) == (4.0, 0.9, 1.1)


def test_a_side_opens_after_two_open_scans_and_a_turn_creeps_to_the_demonstrated_pivot() -> None:
    side = SideOpening()
    side.scan(True, 10.0)
    assert math.isnan(side.at)  # one open scan is a flicker
    side.scan(False, 10.1)
    side.scan(True, 10.2)
    side.scan(True, 10.3)
    assert side.at == 10.0  # fewer than 5 wall scans between: the same opening
    rule = JunctionRule(2.0, 4.0, 0.75, 60.0, 0.25, 1.5)
    w = math.radians(7.0)
    # standing 0.25 m short of the pivot (opened at 10.0, pivot at 10.75): creep forward
    creep = junction_creep(math.pi / 2, w, 10.5, 0.0, {1: 10.0, -1: math.nan}, rule)
    assert creep is not None and math.isclose(creep, 0.25 * w / math.sin(math.radians(60)))
    assert junction_creep(math.pi / 2, w, 11.0, 0.0, {1: 10.0, -1: math.nan}, rule) < 0  # back
    assert junction_creep(math.pi / 2, -w, 10.5, 0.0, {1: 10.0, -1: math.nan}, rule) is None
    assert junction_creep(math.pi, w, 10.5, 0.0, {1: 10.0, -1: math.nan}, rule) is None  # U-turn
    assert junction_creep(math.pi / 2, w, 15.0, 0.0, {1: 10.0, -1: math.nan}, rule) is None
    quick = math.radians(45.0)  # 0.65 m short at 45 deg/s: 0.59 m/s, at most creep_mps
    assert junction_creep(math.pi / 2, quick, 8.0, 0.0, {1: 7.9, -1: math.nan}, rule) == 0.25


def test_the_driver_refuses_options_its_model_or_config_cannot_serve(corridor_run: Path) -> None:
    corridor = CONFIGS / "corridor.toml"
    with pytest.raises(ConfigError, match=r"reproduce\.width_window.*fit\.width_sectors"):
        load_config(corridor, ["reproduce.width_window=30"])
    with pytest.raises(ConfigError, match=r"reproduce\.junction_open_m.*commit_turns"):
        load_config(corridor, ["reproduce.junction_open_m=2.0"])
    with pytest.raises(ConfigError, match=r"reproduce\.width_front_sector.*'ahead' is not"):
        load_config(corridor, ["reproduce.width_front_sector='ahead'"])
    with pytest.raises(InputError, match=r"forward_from_gmr.*fit\.speeds_gmr = true"):
        _lap(corridor_run, ["reproduce.forward_from_gmr=true"])


@pytest.mark.slow
def test_forward_at_the_learned_speed_slows_the_lap(corridor_run: Path) -> None:
    base, _ = _lap(corridor_run, [])
    cfg = load_config(CONFIGS / "corridor.toml", ["fit.speeds_gmr=true", "fit.gmr_k=4"])
    feats = read_table(corridor_run / "03_segment" / "features.parquet").to_pandas()
    arrays, meta = fit_reactive(cfg, feats)
    assert meta["metrics"]["gmr"]["n_components"] == 4 and "gmr.means" in arrays
    sets = ["reproduce.forward_from_gmr=true", "reproduce.forward_min_mps=0.2"]
    rec, _ = _lap(corridor_run, sets, arrays)
    # the demonstrations slow down before they veer or turn: so does the robot
    assert rec["success"] and rec["time_s"]["total"] > base["time_s"]["total"] + 1.0


def test_a_variant_removes_one_part_and_refuses_one_that_is_off() -> None:
    corridor = CONFIGS / "corridor.toml"
    on = ["reproduce.commit_turns=true", "reproduce.limiter_sector='front'"]
    rep = load_config(corridor, on).reproduce
    assert driver_variant(rep, "no_limiter") == dataclasses.replace(rep, limiter_sector="")
    bare = driver_variant(rep, "bare")
    assert not bare.commit_turns and not bare.limiter_sector and bare.variants == ()
    with pytest.raises(ConfigError, match=r"reproduce\.variants.*'no_hold' removes a driver part"):
        load_config(corridor, [*on, "reproduce.variants=['no_hold']"])
    with pytest.raises(ConfigError, match=r"reproduce\.variants.*'bare' removes every"):
        load_config(corridor, ["reproduce.variants=['bare']"])
    with pytest.raises(ConfigError, match=r"reproduce\.variants.*'no_brakes': expected one of"):
        load_config(corridor, [*on, "reproduce.variants=['no_brakes']"])


@pytest.mark.slow
def test_the_driver_ablation_drives_each_variant_from_the_same_starts(
    corridor_run: Path, tmp_path: Path, runner: CliRunner
) -> None:
    """Each variant drives the same starts with the same noise: 'bare' is the plain policy."""
    run = copy_run(corridor_run, tmp_path / "run")
    one = ["scene.starts=[[2, 0.8, 0]]"]
    on = ["reproduce.commit_turns=true", "reproduce.limiter_sector='front'"]
    sets = [*one, *on, "reproduce.variants=['no_limiter', 'bare']"]
    args = [a for s in sets for a in ("--set", s)]
    for stage in ("reproduce", "report"):
        res = runner.invoke(
            app, [stage, str(CONFIGS / "corridor.toml"), "--run-dir", str(run), *args]
        )
        assert res.exit_code == 0, res.output
    m = json.loads((run / "05_reproduce" / "metrics.json").read_text())
    by = {r.get("ablation", ""): r for r in m["scenarios"] if r["mode"] == "autonomous"}
    assert set(by) == {"", "no_limiter", "bare"}
    plain, _ = _lap(corridor_run, [])
    # the same run (reproduce adds its distance to the demonstrated paths)
    assert {k: v for k, v in by["bare"].items() if k not in ("ablation", "path_error_m")} == plain
    assert 0.0 < by["bare"]["path_error_m"] < 0.2
    limited, _ = _lap(corridor_run, [on[1]])  # no_limiter leaves the committed turns only
    committed, _ = _lap(corridor_run, [on[0]])
    assert by["no_limiter"]["time_s"] == committed["time_s"] != limited["time_s"]
    roll = pd.read_parquet(run / "05_reproduce" / "rollouts.parquet")
    assert set(roll["mode"]) == {"autonomous", "autonomous_no_limiter", "autonomous_bare", "manual"}
    report = (run / "06_report" / "report.md").read_text()
    assert "## Driver ablation" in report and "| bare | 1 of 1 |" in report
