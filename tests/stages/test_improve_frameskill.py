"""lfd improve on the frame-skill family's tabletop: the reach example's supervisor loop.

``configs/reach.toml`` starts from two demonstrations with the object and the goal at one
placement (recorded by the loop); each round reproduces the ten unseen placements of
``lfd reproduce`` and the demonstrator takes over where a run fails. The sample run
(``reach_run``, ``lfd run``) runs the loop; the correction logs are real MCAP files
recorded in PyBullet and ingested by the family like any demonstration.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from lfdpipe.schemas import read_table
from lfdpipe.sim.arm_exec import Rollout
from lfdpipe.stages.extract import extract
from lfdpipe.stages.ingest import ingest
from lfdpipe.stages.segment import segment
from lfdpipe.tasks import load_config
from lfdpipe.tasks.frameskill.improve import takeover, weak_start_config
from lfdpipe.tasks.frameskill.reproduce import unseen_scenes
from lfdpipe.tasks.frameskill.scenes import Scene
from lfdpipe.tasks.frameskill.synth import record_frameskill_demo, sample_frame_poses
from tests.conftest import CONFIGS


def _notes(run: Path) -> list[dict[str, object]]:
    ep = next((run / "01_ingest").glob("*/annotation.parquet")).parent
    return [json.loads(d) for d in pd.read_parquet(ep / "annotation.parquet")["data"]]


@pytest.mark.slow
def test_the_loop_takes_reach_from_one_placement_to_the_unseen_ones(reach_run: Path) -> None:
    doc = json.loads((reach_run / "07_improve" / "rounds.json").read_text())
    lc = doc["learning_curve"]
    # measured: 0 of 10 from the weak start, 10 of 10 after five corrections
    assert lc[0]["scenes"] == 10 and lc[0]["successes"] < lc[-1]["successes"]
    assert doc["success"] and lc[-1]["successes"] >= 9 and len(lc) <= 5
    rounds = doc["rounds"]
    first = rounds[0]
    # the weak start never saw the object move: the approach misses it by the move
    assert all(o["subtask"] == "approach" for o in first["outcomes"] if not o["success"])
    assert all(o["failure"].startswith("approach ended") for o in first["outcomes"][:3])
    for before, after in zip(rounds, rounds[1:], strict=False):
        assert after["model"] == before["new_model"]
        assert before["parent"] is not None
        assert f"{before['parent']['name']}@{before['parent']['version']}" == before["model"]
    assert doc["initial_samples"] < first["samples"]
    assert all(r["initial_data_ll"]["ok"] for r in rounds if "initial_data_ll" in r)
    logs = sorted((reach_run / "07_improve" / "corrections").glob("*.mcap"))
    assert len(logs) == sum(r["interventions"] for r in lc) > 0
    assert [c["episode"].rsplit("/", 1)[-1] for r in rounds for c in r["corrections"]] == [
        p.name for p in logs
    ]
    # the weak start: both frames at the middle of their range in every demonstration
    frames = read_table(
        reach_run / "07_improve" / "rounds" / "round_00" / "02_extract" / "frames.parquet"
    ).to_pandas()
    for _, f in frames.groupby("prefix"):
        assert np.ptp(f[["x", "y", "z"]].to_numpy(), axis=0).max() < 1e-9


@pytest.mark.slow
def test_a_correction_keeps_the_robots_finished_subtasks_and_segments_like_a_demo(
    reach_run: Path, tmp_path: Path
) -> None:
    cfg = load_config(CONFIGS / "reach.toml")
    roll = read_table(reach_run / "05_reproduce" / "rollouts.parquet").to_pandas()
    scene = unseen_scenes(cfg)[0]
    g = roll[(roll["scenario"] == scene.name) & roll["ablation"].isna()]
    xyz = g[["x", "y", "z"]].to_numpy(dtype=np.float64)
    ro = Rollout(g["t_s"].to_numpy(), xyz, xyz, [str(s) for s in g["subtask"]], np.zeros(len(g)))
    # as if the place had missed: the robot's transport came to rest at its target only
    # for an instant, which the rules (speed over 0.1 s) do not see as a rest, so the
    # supervisor takes over at the transport, keeping the robot's approach (it ends where
    # the supervisor holds the arm)
    robot = takeover(cfg, scene, ro, "place")
    assert robot.takeover == "transport"
    n = int(np.flatnonzero(g["subtask"].to_numpy() == "approach")[-1]) + 1
    assert len(robot.pos) == n and set(robot.label) == {"approach"}
    log = tmp_path / "correction.mcap"
    record_frameskill_demo(cfg, 11, 0, log, poses=scene.pose, robot=robot)
    run = tmp_path / "run"
    ingest(cfg, run, log)
    extract(cfg, run)
    segment(cfg, run)
    segs = read_table(run / "03_segment" / "segments.parquet").to_pandas()
    assert list(segs["label"]) == ["approach", "transport", "place"]
    notes = _notes(run)
    k = next(i for i, n in enumerate(notes) if n.get("takeover"))
    assert {n["mode"] for n in notes[:k]} == {"robot"}
    # it holds the arm at the approach's end, then transports and places
    assert {n["mode"] for n in notes[k:]} == {"supervisor"}
    assert [n["subtask"] for n in notes[k:]] == ["approach", "transport", "place"]
    # the robot's part of the log is where the robot's tool went: the recorder's arm
    # follows it by IK (measured: at most 1.4 mm behind while it moves)
    feats = read_table(run / "03_segment" / "features.parquet").to_pandas()
    t_take = len(robot.pos) / robot.rate_hz
    early = feats[feats["timestamp"] - feats["timestamp"].min() < t_take - 0.1]
    ref = g[g["t_s"] < t_take - 0.1]
    t_ref = ref["t_s"] - ref["t_s"].min()  # the log's clock starts at the robot's first tick
    at = np.interp(early["timestamp"] - feats["timestamp"].min(), t_ref, ref["x"])
    assert np.abs(early["x"].to_numpy() - at).max() < 2e-3


def test_a_robot_part_whose_subtask_never_came_to_rest_is_taken_over_there() -> None:
    cfg = load_config(CONFIGS / "reach.toml")
    poses = sample_frame_poses(cfg, np.random.default_rng(3))
    scene = Scene("s", "generalisation", poses)
    # the tool sweeps through the object's target without stopping and its approach ends
    # 2 cm past it
    goal = poses["object"][:3]
    t = np.arange(0.0, 2.0, 0.02)
    xyz = goal + np.outer(t - 1.0, [0.2, 0.0, 0.0])
    labels = ["approach" if s < 1.1 else "transport" for s in t]
    ro = Rollout(t, xyz, xyz, labels, np.zeros(len(t)))
    robot = takeover(cfg, scene, ro, "place")
    assert robot.takeover == "approach" and len(robot.pos) == 0


def test_the_weak_start_holds_the_named_frames_at_the_middle_of_their_range() -> None:
    cfg = load_config(CONFIGS / "reach.toml")
    rec = weak_start_config(cfg)
    for name in cfg.improve.weak_start_fixed:
        r, r0 = rec.scene.frames[name], cfg.scene.frames[name]
        mid = tuple((a + b) / 2 for a, b in zip(r0.low_m, r0.high_m, strict=True))
        assert r.low_m == r.high_m == mid
        assert r.yaw_deg[0] == r.yaw_deg[1] == sum(r0.yaw_deg) / 2
    a, b = (sample_frame_poses(rec, np.random.default_rng(s)) for s in (1, 2))
    assert all(np.array_equal(a[k], b[k]) for k in a)
