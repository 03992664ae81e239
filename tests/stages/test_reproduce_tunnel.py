"""lfd reproduce for the tunnel: online = offline features, the collision stop, route judging."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from lfdpipe.cli import app
from lfdpipe.io.artefacts import load_model
from lfdpipe.schemas import read_table
from lfdpipe.signal.tunnel_ie import OnlineIE, sector_masks
from lfdpipe.sim._bullet import bullet_client
from lfdpipe.sim.tunnel import TunnelWorld
from lfdpipe.tasks import load_config
from lfdpipe.tasks.tunnel.drive import RunSettings, TunnelPolicy, drive, junction_creep
from lfdpipe.tasks.tunnel.features import flag_params
from lfdpipe.tasks.tunnel.reproduce import judge_route, judge_run, path_distance, start_pose
from tests.conftest import TUNNEL_TASK, copy_run

ROUTE = [
    "forward", "turn_left", "forward", "stop", "u_turn", "forward", "turn_right", "forward",
    "u_turn",
]  # fmt: skip


@pytest.fixture(scope="module")
def run(tunnel_run: Path) -> Path:
    """The session's tunnel run (read only here)."""
    return tunnel_run


def test_online_features_equal_the_offline_ones_bit_for_bit(run: Path) -> None:
    cfg = load_config(TUNNEL_TASK)
    e = cfg.extract
    feats = read_table(run / "02_extract" / "features.parquet").to_pandas()
    ep = sorted((run / "01_ingest").glob("*/sonar.parquet"))[0]
    sonar = read_table(ep).to_pandas()
    ring = sonar.pivot_table(index="t_ns", columns="sensor_index", values="range_m", dropna=False)
    ring = ring.reindex(columns=range(16))
    t_scan = ring.index.to_numpy()
    scans = ring.to_numpy(dtype=np.float64)
    offline = feats[feats["episode_index"] == 0]
    masks = sector_masks(
        cfg.scene.sonar_angles_deg, {"front": e.front_deg, "left": e.left_deg, "right": e.right_deg}
    )
    # the robot's loop: a scan arrives, and at each decision time the features are read
    ie = OnlineIE(e.sonar_window, e.sonar_max_range_m, masks, flag_params(cfg))
    got = []
    k = 0
    for t_dec in offline["t_ns"].to_numpy():
        while k < len(t_scan) and t_scan[k] <= t_dec:
            ie.push(scans[k])
            k += 1
        got.append(ie.decide())
    got_arr = np.array(got)
    want = offline[["fd", "ld", "rd", "flag"]].to_numpy(dtype=np.float64)
    assert got_arr.shape == want.shape and len(want) > 100
    assert np.array_equal(got_arr, want)  # bit for bit, flag included
    assert set(offline["flag"]) == {0, 1, 2, 3, 4}


def test_a_robot_driven_into_a_wall_stops_with_a_collision_event(run: Path) -> None:
    cfg = load_config(TUNNEL_TASK)
    arrays, meta = load_model(run / "models", "tunnel-gmm")
    learned = TunnelPolicy.from_model(arrays, meta)
    # a scripted driver: the learned model, allowed nothing but forward, no reflexes
    fwd = np.array([a == "forward" for a in learned.actions])
    policy = replace(learned, allowed_first=fwd, allowed_next=np.tile(fwd, (len(fwd), 1)))
    rep = replace(cfg.reproduce, limiter_slow_m=0.0, lane_gain_dps_per_m=0.0)
    with bullet_client() as cid:
        world = TunnelWorld(cid, cfg.scene)
        # facing the right wall at 60 deg, 1.5 m from it: forward drives into it
        run_as = RunSettings("u_turn", 4, 60.0, (5.0, 0.0, -math.radians(60)))
        res = drive(world, policy, cfg.extract, rep, run_as, np.random.default_rng(0))
        assert res.ended == "collision" and res.collided
        stops = [e for e in res.events if e["kind"] == "collision_stop"]
        assert len(stops) == 1 and "handed back" in stops[0]["note"]
        # it stopped at the wall, not through it: the last pose barely touches
        x, y, yaw = res.rows["x"][-1], res.rows["y"][-1], res.rows["yaw"][-1]
        assert world.clearance(x, y, yaw, horizon=0.5) > -0.05
        assert y > -cfg.scene.width_m / 2


def test_route_success_is_judged_on_hand_built_sequences() -> None:
    ok = judge_route(ROUTE, ROUTE, "done", 1.4, 0.8, 3.5, 2.5)
    assert ok == (True, None)
    no_stop = [a for a in ROUTE if a != "stop"]
    good, why = judge_route(no_stop, ROUTE, "done", None, 0.8, 3.5, 2.5)
    assert not good and why == "action 4: expected stop, got u_turn"
    wrong_turn = ROUTE.copy()
    wrong_turn[6] = "turn_left"
    good, why = judge_route(wrong_turn, ROUTE, "done", 1.4, 0.8, 3.5, 2.5)
    assert not good and why == "action 7: expected turn_right, got turn_left"
    assert judge_route(ROUTE[:5], ROUTE, "collision", None, 9.0, 3.5, 2.5) == (False, "collision")
    assert judge_route(ROUTE[:5], ROUTE, "timeout", None, 9.0, 3.5, 2.5) == (False, "timeout")
    good, why = judge_route(ROUTE[:8], ROUTE, "done", 1.4, 0.8, 3.5, 2.5)
    assert not good and why is not None and why.startswith("missing actions from 9")
    good, why = judge_route(ROUTE, ROUTE, "done", 5.0, 0.8, 3.5, 2.5)
    assert not good and why is not None and "from the muck pile" in why
    good, why = judge_route(ROUTE, ROUTE, "done", 1.4, 4.0, 3.5, 2.5)
    assert not good and why is not None and "from the start" in why


def test_path_distance_to_a_polyline() -> None:
    line = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 5.0]])
    pts = np.array([[5.0, 1.0], [12.0, 2.0], [-3.0, -4.0], [10.0, 5.0]])
    assert np.allclose(path_distance(pts, line), [1.0, 2.0, 5.0, 0.0])


@pytest.mark.slow
def test_reduced_tunnel_reproduction_on_the_sample_datasets(
    runner: CliRunner, run: Path, tmp_path: Path
) -> None:
    cfg = str(TUNNEL_TASK)
    run = copy_run(run, tmp_path / "run")
    reduced = ["reproduce.training_scenes=2", "reproduce.generalisation_scenes=1",
               "reproduce.variants=[]", "reproduce.comparison_scenes=1"]  # fmt: skip
    args = [a for kv in reduced for a in ("--set", kv)]
    res = runner.invoke(app, ["reproduce", cfg, "--run-dir", str(run), "--json", *args])
    assert res.exit_code == 0, res.output
    m = json.loads(res.stdout)
    assert m.pop("up_to_date") is False and m["route"] == ROUTE
    auto = [s for s in m["scenarios"] if s["mode"] == "autonomous" and "ablation" not in s]
    ablation = [s for s in m["scenarios"] if s.get("ablation") == "no_flag"]
    manual = [s for s in m["scenarios"] if s["mode"] == "manual"]
    assert len(auto) == 3 and len(manual) == 10
    # the comparison drives the first scene of each kind only (reproduce.comparison_scenes)
    assert [s["name"] for s in ablation] == ["training_00", "generalisation_00"]
    train = [s for s in auto if s["kind"] == "training"]
    # the first two training scenes complete the route (measured: 10 of 10 with full settings)
    assert all(s["success"] and s["collisions"] == 0 for s in train), train
    assert all(s["actions"] == ROUTE and s["path_error_m"] < 0.3 for s in train)
    # the paper's point: without the flag the same data does not give a working policy
    assert not any(s["success"] for s in ablation)
    # ... and the summary says where those runs first left the route
    dev = m["summary"]["training_autonomous_no_flag"]["deviations"]
    assert dev and all(d.startswith(("action ", "missing ", "extra ")) for d in dev)
    assert m["summary"]["training_autonomous"]["deviations"] == []
    assert all(s["success"] for s in manual)
    out = run / "05_reproduce"
    roll = pd.read_parquet(out / "rollouts.parquet")
    assert {"scenario", "mode", "t_s", "x", "y", "yaw", "action", "flag", "gmr_lsp"} <= set(
        roll.columns
    )
    assert set(roll["mode"]) == {"autonomous", "autonomous_no_flag", "manual"}
    from lfdpipe.io.info import info_from_mcap

    topics = {t.topic: t for t in info_from_mcap(out / "repro.mcap").topics}
    paths = [t for name, t in topics.items() if name.endswith("/path")]
    n = len(auto) + len(ablation) + len(manual)  # a path per run
    assert len(paths) == n and all(t.msgtype == "nav_msgs/msg/Path" for t in paths)
    assert topics["/tf"].msgtype == "tf2_msgs/msg/TFMessage"
    # deterministic: a forced rerun writes the same metrics and rollouts
    before = (out / "metrics.json").read_bytes(), (out / "rollouts.parquet").read_bytes()
    res = runner.invoke(app, ["reproduce", cfg, "--run-dir", str(run), "--force", *args])
    assert res.exit_code == 0, res.output
    assert ((out / "metrics.json").read_bytes(), (out / "rollouts.parquet").read_bytes()) == before


def test_junction_creep_moves_the_pivot_to_the_demonstrated_place(run: Path) -> None:
    cfg = load_config(TUNNEL_TASK)
    rep = cfg.reproduce
    arrays, meta = load_model(run / "models", "tunnel-gmm")
    policy = TunnelPolicy.from_model(arrays, meta)
    left, right, uturn = (policy.actions.index(a) for a in ("turn_left", "turn_right", "u_turn"))
    w = abs(float(policy.command[left][1]))
    arc = math.radians(rep.junction_arc_deg)
    # standing 0.25 m past the demonstrated pivot: creep back, and exactly that far
    opened = {1: 9.0, -1: math.nan}
    at = 9.0 + rep.junction_offset_m + 0.25
    creep = junction_creep(policy, left, rep, at, 0.0, opened)
    assert creep < 0 and math.isclose(creep / w * math.sin(arc), -0.25, rel_tol=1e-9)
    # at 1.5 m/s the braking distance counts: a decision 0.6 m early still overshoots
    creep = junction_creep(policy, left, rep, at - 0.85, 1.5, opened)
    assert creep < 0
    # early and standing: creep forward, never faster than the cap (it must read as a turn)
    creep = junction_creep(policy, left, rep, 9.1, 0.0, opened)
    assert 0 < creep <= rep.junction_creep_mps < cfg.segment.lsp_mps
    # no opening on the turn's side, an opening too far back, a U-turn, the rule off
    assert junction_creep(policy, right, rep, at, 0.0, opened) == 0.0
    assert junction_creep(policy, left, rep, 9.0 + rep.junction_window_m + 0.1, 0.0, opened) == 0
    assert junction_creep(policy, uturn, rep, at, 0.0, {1: 9.0, -1: 9.0}) == 0.0
    off = replace(rep, junction_open_m=0.0)
    assert junction_creep(policy, left, off, at, 0.0, opened) == 0.0


def test_an_unseen_tunnel_whose_decision_lands_past_the_junction(run: Path) -> None:
    """Main drift 20.8 m: the 1 Hz decision to turn comes 0.7 m past the junction centre
    (measured). Turning in place there fails the route; the junction creep pivots the
    robot back near the centre and the route completes."""
    cfg = load_config(TUNNEL_TASK)
    arrays, meta = load_model(run / "models", "tunnel-gmm")
    policy = TunnelPolicy.from_model(arrays, meta)
    scene = replace(cfg.scene, main_length_m=20.8, branch_length_m=20.25, width_m=3.04)
    route = list(meta["route"])
    pivots = {}
    for name, rep in (
        ("creep", cfg.reproduce),
        ("in_place", replace(cfg.reproduce, junction_open_m=0.0)),
    ):
        rng = np.random.default_rng(2000)
        start = start_pose(scene, rng, cfg)
        with bullet_client() as cid:
            run_as = RunSettings(
                route[-1], int(meta["route_end_flag"]), 270.0, start, cfg.operator.wheel_slip
            )
            res = drive(TunnelWorld(cid, scene), policy, cfg.extract, rep, run_as, rng)
        acts, _, _, ok, why = judge_run(res.rows, res.ended, scene, route, start, cfg)
        rows = pd.DataFrame(res.rows)
        # where the first left turn ended
        is_left = (rows["action"] == "turn_left").to_numpy()
        first = int(np.argmax(is_left))
        end = first + int(np.argmin(is_left[first:]))
        pivots[name] = (ok, why, float(rows["x"].iloc[end - 1]) - scene.main_length_m)
    ok, why, pivot = pivots["creep"]
    assert ok, why
    assert abs(pivot) < 0.5
    ok, why, pivot = pivots["in_place"]
    assert not ok and why is not None and why.startswith("action 3")
    assert pivot > 0.8


def test_a_wider_tunnel_reads_as_the_demonstrated_one(run: Path) -> None:
    """A 3.4 m drift, 0.4 m wider than every demonstration's: the robot measures it and
    moves ld and rd by half the difference, and the route completes; reading the side
    distances as measured, the same run fails (unseen 3.25-3.5 m: 24 and 0 of 24)."""
    cfg = load_config(TUNNEL_TASK)
    arrays, meta = load_model(run / "models", "tunnel-gmm")
    policy = TunnelPolicy.from_model(arrays, meta)
    scene = replace(cfg.scene, main_length_m=20.8, branch_length_m=20.25, width_m=3.4)
    route = list(meta["route"])
    sc = cfg.scene
    here = scene.width_m - abs(sc.sonar_y_m[0]) - abs(sc.sonar_y_m[7])
    results = {}
    for window in (cfg.reproduce.width_window, 0):
        rng = np.random.default_rng(2000)
        start = start_pose(scene, rng, cfg)
        rep = replace(cfg.reproduce, width_window=window)
        with bullet_client() as cid:
            run_as = RunSettings(
                route[-1], int(meta["route_end_flag"]), 270.0, start, cfg.operator.wheel_slip
            )
            res = drive(TunnelWorld(cid, scene), policy, cfg.extract, rep, run_as, rng)
        results[window] = (judge_run(res.rows, res.ended, scene, route, start, cfg), res)
    (_, _, _, ok, why), res = results[cfg.reproduce.width_window]
    assert ok, why
    shifts = np.array([d["width_shift_m"] for d in res.decisions])
    # nothing to measure before the first forward decision, from the second on within
    # 2 cm of the geometry's (the side distances' window means)
    assert shifts[0] == 0.0
    assert np.abs(shifts[1:] - (policy.side_sum_m - here) / 2).max() < 0.02
    (_, _, _, ok, why), res = results[0]
    assert not ok and all(d["width_shift_m"] == 0.0 for d in res.decisions)


def test_the_paper_policy_takes_the_action_nearest_to_gmr_speeds(run: Path) -> None:
    from lfdpipe.tasks.tunnel.variants import variant

    cfg = load_config(TUNNEL_TASK)
    arrays, meta = load_model(run / "models", "tunnel-gmm")
    shipped = TunnelPolicy.from_model(arrays, meta)
    paper, rep = variant("paper", shipped, cfg.reproduce)
    assert paper.choose == "gmr" and not paper.angle.any() and paper.allowed_next.all()
    assert (rep.hold_fraction, rep.lane_gain_dps_per_m, rep.junction_creep_mps) == (0, 0, 0)
    assert rep.limiter_slow_m <= rep.limiter_stop_m  # the limiter never engages
    feats = read_table(run / "03_segment" / "features.parquet").to_pandas()
    scale = np.abs(paper.command).max(axis=0)
    for row in feats.sample(40, random_state=0).itertuples():
        a, _, speeds, _ = paper.decide(row.fd, row.ld, row.rd, int(row.flag), -1)
        d = (((paper.command - speeds) / scale) ** 2).sum(axis=1)
        assert a == int(np.argmin(d))  # every action allowed: the nearest command
        b, *_ = shipped.decide(row.fd, row.ld, row.rd, int(row.flag), -1)
        assert 0 <= b < len(shipped.actions)


def test_policy_variants_drive_the_same_scenes_as_ablations(
    runner: CliRunner, run: Path, tmp_path: Path
) -> None:
    cfg = str(TUNNEL_TASK)
    run = copy_run(run, tmp_path / "run")
    sets = ["reproduce.training_scenes=1", "reproduce.generalisation_scenes=0",
            'reproduce.variants=["paper", "no_transition_table"]']  # fmt: skip
    args = ["reproduce", cfg, "--run-dir", str(run), "--json"]
    res = runner.invoke(app, [*args, *(a for s in sets for a in ("--set", s))])
    assert res.exit_code == 0, res.output
    m = json.loads(res.stdout)
    by = {s.get("ablation", ""): s for s in m["scenarios"] if s["mode"] == "autonomous"}
    assert set(by) == {"", "no_flag", "paper", "no_transition_table"}
    # measured with every scene: the shipped policy and no_transition_table 10 of 10,
    # the paper's policy alone 0 of 10 (docs/tunnel-policy.md)
    assert by[""]["success"] and by["no_transition_table"]["success"]
    assert not by["paper"]["success"]
    assert "training_autonomous_paper" in m["summary"]
    roll = pd.read_parquet(run / "05_reproduce" / "rollouts.parquet")
    assert {"autonomous_paper", "autonomous_no_transition_table"} <= set(roll["mode"])
    res = runner.invoke(app, ["report", cfg, "--run-dir", str(run),
                              *(a for s in sets for a in ("--set", s))])  # fmt: skip
    assert res.exit_code == 0, res.output
    md = (run / "06_report" / "report.md").read_text()
    table = md.split("## Policy ablation (closed loop)")[1].split("## ")[0]
    assert "| paper | the paper's policy" in table and "| no_transition_table |" in table


def test_an_unknown_variant_is_refused_naming_it() -> None:
    from lfdpipe.errors import ConfigError

    with pytest.raises(ConfigError, match="no variant 'no_wheels'"):
        load_config(TUNNEL_TASK, ['reproduce.variants=["no_wheels"]'])


def test_every_variant_the_config_accepts_is_built() -> None:
    from lfdpipe.tasks.tunnel.config import VARIANT_NAMES
    from lfdpipe.tasks.tunnel.variants import VARIANTS

    assert tuple(VARIANTS) == VARIANT_NAMES
