"""lfd extract and lfd segment on the sample datasets, and their errors."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from lfdpipe.cli import app
from lfdpipe.errors import InputError
from lfdpipe.stages.extract import extract
from lfdpipe.tasks import load_config
from tests.conftest import CONFIGS


@pytest.fixture(scope="module")
def runs(tunnel_run: Path, skim_fitted: Path) -> dict[str, Path]:
    """The session's sample runs (read only here: extract and segment are up to date)."""
    return {"tunnel": tunnel_run, "skim": skim_fitted}


def invoke(runner: CliRunner, *args: str) -> dict:
    res = runner.invoke(app, [*args, "--json"])
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


@pytest.mark.parametrize("task", ["tunnel", "skim"])
def test_segmentation_matches_the_annotation(
    runner: CliRunner, runs: dict[str, Path], task: str
) -> None:
    cfg = str(CONFIGS / f"{task}.toml")
    run = str(runs[task])
    invoke(runner, "extract", cfg, "--run-dir", run)
    doc = invoke(runner, "segment", cfg, "--run-dir", run)
    summary = doc["metrics"]["summary"]
    assert summary["agreement_min"] >= 0.98
    assert summary["max_boundary_error_s"] <= 0.2
    episodes = doc["metrics"]["episodes"]
    assert all(e["boundaries"] == e["true_boundaries"] for e in episodes.values())
    segs = pd.read_parquet(runs[task] / "03_segment" / "segments.parquet")
    feats = pd.read_parquet(runs[task] / "03_segment" / "features.parquet")
    for _, g in segs.groupby("episode_index"):
        if task == "tunnel":
            assert list(g["action_index"]) == list(range(1, 10))
            assert list(g["label"]) == [
                "forward", "turn_left", "forward", "stop", "u_turn",
                "forward", "turn_right", "forward", "u_turn",
            ]  # fmt: skip
        else:
            assert list(g["label"]) == ["T1", "T2", "T3"]
            assert list(g["start_frame"])[1:] == list(g["end_frame"])[:-1]
    if task == "skim":
        assert feats["phase"].between(0, 1).all()
        assert all(
            (np.diff(g["phase"]) >= 0).all() for _, g in feats.groupby(["episode_index", "segment"])
        )
    # a rerun is skipped
    assert invoke(runner, "segment", cfg, "--run-dir", run)["up_to_date"] is True


def test_flag_makes_the_tunnel_mapping_much_less_ambiguous(
    runner: CliRunner, runs: dict[str, Path]
) -> None:
    doc = invoke(runner, "extract", str(CONFIGS / "tunnel.toml"), "--run-dir", str(runs["tunnel"]))
    amb = doc["metrics"]["ambiguity"]
    without, with_ = amb["without_flag"], amb["with_flag"]
    assert with_["knn_accuracy"] >= without["knn_accuracy"] + 0.05
    assert with_["conditional_entropy_bits"] < 0.6 * without["conditional_entropy_bits"]
    # the errors left sit at action changes: within an action the flag does better, and the
    # distances' own past (what any causal flag could read) fixes most of the rest
    assert with_["knn_accuracy_within_action"] > with_["knn_accuracy"]
    assert sum(with_["errors_by_decisions_since_change"].values()) == with_["errors"]
    hist = amb["with_flag_history"]
    assert hist["knn_accuracy_within_action"] > with_["knn_accuracy_within_action"]
    assert hist["errors"] < with_["errors"]
    # ... and what is left sits mostly at an action change or the decision after it
    by_since = hist["errors_by_decisions_since_change"]
    assert by_since["0"] + by_since["1"] >= hist["errors"] / 2
    feats = pd.read_parquet(runs["tunnel"] / "02_extract" / "features.parquet")
    truth = feats["truth"].to_numpy(dtype=object)
    # the left turn (going out) and the right turn (coming back) never share a flag
    assert set(feats["flag"][truth == "turn_left"]) == {0}
    assert set(feats["flag"][truth == "turn_right"]) == {3}
    assert {"front", "left", "right", "lsp", "asp", "flag"} <= set(feats.columns)


def test_skim_features_and_frames(runs: dict[str, Path]) -> None:
    cfg = load_config(CONFIGS / "skim.toml")
    extract(cfg, runs["skim"])
    feats = pd.read_parquet(runs["skim"] / "02_extract" / "features.parquet")
    frames = pd.read_parquet(runs["skim"] / "02_extract" / "frames.parquet")
    # the task frames as logged, and the robot base (the family's world frame)
    assert set(frames["frame"]) == {"tp1_entry", "tp2_exit", "tp3_bucket", "world"}
    g = feats[feats["episode_index"] == 0]
    assert np.allclose(np.diff(g["timestamp"]), 0.01)
    q = g[["qw", "qx", "qy", "qz"]].to_numpy()
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0)
    # expressed in TP1, the tool sits at TP1's origin at some point (the entry)
    assert np.min(np.linalg.norm(g[["tp1.x", "tp1.y", "tp1.z"]].to_numpy(), axis=1)) < 0.02
    # the arm followed the operator everywhere: no demonstration holds an IK flip (with
    # the bucket's yaw at -90 deg four did, the logged tool jumping at 10-12 m/s)
    assert feats.groupby("episode_index")["speed"].max().max() < 0.5


def copy_run(src: Path, dst: Path) -> Path:
    shutil.copytree(src / "01_ingest", dst / "01_ingest")
    return dst


def test_missing_task_frame_is_a_clear_error(runs: dict[str, Path], tmp_path: Path) -> None:
    run = copy_run(runs["skim"], tmp_path)
    tf = run / "01_ingest" / "demo_003" / "tf_static.parquet"
    table = pq.read_table(tf)
    keep = pa.compute.not_equal(table["child_frame_id"], "tp3_bucket")
    pq.write_table(table.filter(keep), tf)
    with pytest.raises(
        InputError,
        match=r"demo_003\.mcap: frame 'tp3': no 'tp3_bucket' transform on signal tf_static "
        r"\(\[skill\.frames\] tf_child\)",
    ):
        extract(load_config(CONFIGS / "skim.toml"), run)
    assert not (run / "02_extract").exists()


def test_too_short_and_gaps_are_clear_errors(runs: dict[str, Path], tmp_path: Path) -> None:
    run = copy_run(runs["tunnel"], tmp_path)
    sonar = run / "01_ingest" / "initial__loop_002" / "sonar.parquet"
    table = pq.read_table(sonar)
    pq.write_table(table.slice(0, 16 * 5), sonar)  # 5 scans, the window needs 10
    with pytest.raises(
        InputError, match="episode initial__loop_002: 5 scans, the decision window needs 10"
    ):
        extract(load_config(CONFIGS / "tunnel.toml"), run)
    t = table.column("t_ns").to_numpy()
    cut = (t < t[0] + 20 * 10**9) | (t > t[0] + 25 * 10**9)  # a 5 s hole
    pq.write_table(table.filter(pa.array(cut)), sonar)
    with pytest.raises(
        InputError, match=r"episode initial__loop_002: scan gap of 5\.\d+ s, longer than max_gap_s"
    ):
        extract(load_config(CONFIGS / "tunnel.toml"), run)


@pytest.mark.parametrize(
    ("columns", "value", "what"),
    [
        (["pose.position.z"], np.nan, r"\[.*nan\]"),
        (
            [f"pose.orientation.{a}" for a in "wxyz"],
            0.0,
            r"quaternion wxyz \[0\.0, 0\.0, 0\.0, 0\.0\]",
        ),
    ],
    ids=["nan-position", "zero-quaternion"],
)
def test_poses_that_are_not_poses_are_a_clear_error(
    runs: dict[str, Path], tmp_path: Path, columns: list[str], value: float, what: str
) -> None:
    run = copy_run(runs["skim"], tmp_path)
    pose = run / "01_ingest" / "demo_001" / "ee_pose.parquet"
    df = pd.read_parquet(pose)
    df.loc[100:160, columns] = value
    table = pa.Table.from_pandas(df, preserve_index=False).replace_schema_metadata(
        pq.read_schema(pose).metadata
    )
    pq.write_table(table, pose)
    with pytest.raises(
        InputError,
        match=r"demo_001\.mcap: signal ee_pose, message 100: 61 of 5159 poses are not poses "
        r"\(the first at 1\.00 s: .*" + what,
    ):
        extract(load_config(CONFIGS / "skim.toml"), run)
