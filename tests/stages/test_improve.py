"""lfd improve on the tunnel: the supervisor takes over where the robot goes wrong, the loop
converges (the skim loop: test_improve_skim.py)."""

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
from lfdpipe.io.ros2write import Ros2McapWriter
from lfdpipe.sim._bullet import bullet_client
from lfdpipe.sim.teleop_tunnel import EPOCH_NS, Supervisor, TunnelLog
from lfdpipe.sim.tunnel import TunnelWorld
from lfdpipe.stages.extract import extract
from lfdpipe.stages.fit import fit
from lfdpipe.stages.ingest import ingest
from lfdpipe.stages.segment import segment
from lfdpipe.tasks import load_config
from lfdpipe.tasks.tunnel.drive import RunSettings, Supervision, TunnelPolicy, drive
from lfdpipe.tasks.tunnel.improve import takeover_time
from tests.conftest import DATASETS, TUNNEL_TASK, copy_run

CFG = str(TUNNEL_TASK)


@pytest.fixture(scope="module")
def loop(tunnel_run: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The sample run's supervisor loop (lfd improve as configured), a copy to work on."""
    return copy_run(tunnel_run, tmp_path_factory.mktemp("improve") / "run")


def test_the_supervisor_takes_over_where_the_robot_goes_wrong(tmp_path: Path) -> None:
    cfg = load_config(TUNNEL_TASK)
    run = tmp_path / "fit"
    ingest(cfg, run, DATASETS / "tunnel" / "initial")
    extract(cfg, run)
    segment(cfg, run)
    fit(cfg, run)
    learned = TunnelPolicy.from_model(*load_model(run / "models", "tunnel-gmm"))
    # a robot that never turns: it drives past the junction where the route turns left
    fwd = np.array([a == "forward" for a in learned.actions])
    policy = replace(learned, allowed_first=fwd, allowed_next=np.tile(fwd, (len(fwd), 1)))
    log_path = tmp_path / "correction.mcap"
    _, meta = load_model(run / "models", "tunnel-gmm")
    args = (policy, cfg.extract, cfg.reproduce)
    # 1. the supervisor watches: the robot drives on where the route turns left
    with bullet_client() as cid:
        world = TunnelWorld(cid, cfg.scene)
        run_as = RunSettings("u_turn", 4, 200.0, world.start_pose, 0.0)
        watch = Supervision(Supervisor(cfg.scene, cfg.operator, np.random.default_rng(4)))
        shadow = drive(world, *args, run_as, np.random.default_rng(3), watch)
    first = shadow.disagreements[0]
    assert (first["robot"], first["supervisor"], first["step"]) == ("forward", "turn_left", 1)
    t_d = takeover_time(shadow.disagreements, shadow.duration_s, 1, 0.3, 2.0)
    assert t_d == first["start_s"]
    # 2. the same run again: the supervisor takes over where the disagreement began
    with bullet_client() as cid, Ros2McapWriter(log_path) as out:
        world = TunnelWorld(cid, cfg.scene)
        watch = Supervision(
            Supervisor(cfg.scene, cfg.operator, np.random.default_rng(4)), t_d, 20.0
        )
        log = TunnelLog(out, np.random.default_rng(5), EPOCH_NS, 0.002)
        res = drive(world, *args, run_as, np.random.default_rng(3), watch, log)
    assert res.ended == "corrected" and res.takeover is not None
    t_to, x_to, y_to, _ = res.takeover
    assert t_to == pytest.approx(t_d, abs=0.11)
    # the identical run up to the takeover: the same path as the watched one
    k = int(np.searchsorted(shadow.rows["t_s"], t_to))
    assert np.allclose(res.rows["x"][:k], shadow.rows["x"][:k])
    # the supervisor turns at the junction centre (x = 20): it took over right there
    assert abs(x_to - cfg.scene.main_length_m) < 1.0 and abs(y_to) < 0.5
    events = [e for e in res.events if e["kind"] == "intervention"]
    assert len(events) == 1 and "supervisor turn_left" in events[0]["note"]
    # the correction is a raw log like a demonstration: it goes through ingest
    rd = tmp_path / "corr"
    ingest(cfg, rd, log_path)
    ep = next((rd / "01_ingest").glob("*/annotation.parquet")).parent
    notes = [json.loads(d) for d in pd.read_parquet(ep / "annotation.parquet")["data"]]
    sup = [n for n in notes if n["mode"] == "supervisor"]
    assert sup and sup[0]["takeover"] is True
    assert math.hypot(sup[0]["x"] - x_to, sup[0]["y"] - y_to) <= cfg.improve.takeover_distance_m
    assert {n["mode"] for n in notes} == {"robot", "supervisor"}
    cmd = pd.read_parquet(ep / "cmd_vel.parquet")
    t = (cmd["t_ns"] - cmd["t_ns"].iloc[0]).to_numpy() / 1e9
    after = cmd[t > t_to + 1.5]
    # the supervisor's command after the takeover: stop and turn left at 7 deg/s
    assert (np.degrees(after["angular.z"].iloc[:50]) > 5.0).mean() > 0.8
    extract(cfg, rd)  # the features and the flag computed from the route's start


def test_the_loop_reaches_a_successful_run_with_lineage(loop: Path) -> None:
    doc = json.loads((loop / "07_improve" / "rounds.json").read_text())
    assert doc["success"] is True
    rounds = doc["rounds"]
    assert 2 <= len(rounds) <= 4  # the weak start fails somewhere, the loop fixes it
    assert not rounds[0]["success"] and rounds[-1]["success"]
    for prev, cur in zip(rounds[:-1], rounds[1:], strict=True):
        assert prev["new_model"] == cur["model"]  # each round drives the previous update
    models = loop / "models"
    for e in rounds[:-1]:
        assert e["corrections"] and all((loop / c["episode"]).is_file() for c in e["corrections"])
        name, ver = e["new_model"].split("@")
        _, meta = load_model(models, name, int(ver))
        pname, pver = e["model"].split("@")
        assert meta["parent"] == {"name": pname, "version": int(pver)}
        assert e["samples_added"] > 0 and e["samples"] == meta["training"]["samples"]
        # an update never loses the earlier data's fit
        ll = e["initial_data_ll"]
        assert ll["ok"] and ll["after"] >= ll["before"] - 0.5
    samples = [e["samples"] for e in rounds[:-1]]
    assert samples == sorted(samples) and samples[0] > doc["initial_samples"]
    # the last round: every scene completed without an intervention
    assert rounds[-1]["successes"] == rounds[-1]["scenes"] and not rounds[-1]["corrections"]


def test_rounds_are_deterministic_and_skipped_when_up_to_date(loop: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    res = runner.invoke(app, ["improve", CFG, "--run-dir", str(loop), "--json"])
    assert res.exit_code == 0 and json.loads(res.stdout)["up_to_date"] is True
    again = tmp_path / "again"
    res = runner.invoke(app, ["improve", CFG, "--run-dir", str(again)])
    assert res.exit_code == 0, res.output
    a, b = loop / "07_improve", again / "07_improve"
    assert (a / "rounds.json").read_bytes() == (b / "rounds.json").read_bytes()
    logs = sorted(p.name for p in (a / "corrections").glob("*.mcap"))
    assert logs and logs == sorted(p.name for p in (b / "corrections").glob("*.mcap"))
    for name in logs:
        assert (a / "corrections" / name).read_bytes() == (b / "corrections" / name).read_bytes()


def test_takeover_time_ignores_timing_differences_before_the_failed_step() -> None:
    def d(start: float, end: float | None, step: int) -> dict[str, object]:
        return {"start_s": start, "end_s": end, "step": step, "robot": "a", "supervisor": "b"}

    timing = [d(10.0, 11.0, 1), d(30.0, 30.2, 4)]  # 1 s early, then 0.2 s at the failed step
    assert takeover_time(timing, 100.0, 4, 0.3, 2.0) is None
    assert takeover_time([*timing, d(50.0, None, 4)], 100.0, 4, 0.3, 2.0) == 50.0  # to the end
    assert takeover_time([d(10.0, 13.0, 1), d(50.0, 51.0, 4)], 100.0, 4, 0.3, 2.0) == 10.0
    assert takeover_time([d(10.0, 10.5, 1)], 100.0, None, 0.3, 2.0) == 10.0  # any step
