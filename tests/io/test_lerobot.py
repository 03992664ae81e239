"""LeRobot v3 datasets: ``lfd export lerobot`` loads in the real lerobot, and reads back.

The load test (marker ``lerobot``) runs lerobot in its own environment (``.venv-lerobot``:
torch, gigabytes); ``make test-lerobot`` builds it and names its Python in
``LFD_LEROBOT_PYTHON``, and ``make test`` does not collect it. The round trip ingests the
reach sample run's export with ``configs/reach-lerobot.toml`` and compares the features
with the run's own.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from lfdpipe.cli import app
from lfdpipe.errors import InputError
from lfdpipe.io.lerobot import LeRobotFeatures, dataset_episodes, export_dataset, read_episode
from tests.conftest import CONFIGS, DATASETS, ROOT

LOADER = Path(__file__).with_name("lerobot_load.py")


def _lerobot_python() -> Path:
    named = os.environ.get("LFD_LEROBOT_PYTHON")
    if named:
        path = Path(named)
        assert path.is_file(), f"LFD_LEROBOT_PYTHON={named}: no such interpreter"
        return path
    default = ROOT / ".venv-lerobot" / "bin" / "python"
    assert default.is_file(), f"{default}: no lerobot environment (make test-lerobot builds it)"
    return default


def _export(runner, config: str, run: Path, out: Path) -> dict:
    args = [
        "export",
        "lerobot",
        str(CONFIGS / config),
        "--run-dir",
        str(run),
    ]
    res = runner.invoke(app, [*args, "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


@pytest.fixture(scope="module")
def exports(tunnel_run: Path, reach_run: Path, tmp_path_factory) -> dict[str, Path]:
    from typer.testing import CliRunner

    root = tmp_path_factory.mktemp("lerobot")
    runner = CliRunner()
    _export(runner, "tunnel.toml", tunnel_run, root / "tunnel")
    _export(runner, "reach.toml", reach_run, root / "reach")
    return {"tunnel": root / "tunnel", "reach": root / "reach"}


@pytest.mark.lerobot
def test_the_real_lerobot_loads_the_exports(exports, tunnel_run, reach_run):
    py = _lerobot_python()
    cmd = [str(py), str(LOADER), str(exports["tunnel"]), str(exports["reach"])]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    seen = json.loads(res.stdout.strip().splitlines()[-1])
    cases = {
        "tunnel": (tunnel_run, ["front", "left", "right", "flag"], ["lsp", "asp"], 1),
        "reach": (reach_run, ["x", "y", "z", "qw", "qx", "qy", "qz"], None, 50),
    }
    for name, (run, state_cols, action_cols, fps) in cases.items():
        got = seen[str(exports[name])]
        seg = pd.read_parquet(run / "03_segment" / "features.parquet")
        assert got["episodes"] == seg["episode_index"].nunique()
        assert got["frames"] == len(seg)
        assert got["fps"] == fps
        assert got["shapes"]["observation.state"] == [len(state_cols)]
        for f in got["picked"]:
            row = seg.iloc[f["index"]]
            assert f["episode_index"] == row["episode_index"]
            assert f["frame_index"] == row["frame_index"]
            assert f["task"] == row["segment"]
            assert f["timestamp"] == pytest.approx(row["timestamp"], abs=1e-4)
            np.testing.assert_allclose(f["state"], row[state_cols].to_numpy(float), rtol=1e-6)
            if action_cols:
                np.testing.assert_allclose(
                    f["action"], row[action_cols].to_numpy(float), rtol=1e-6, atol=1e-7
                )
    # reach: the action is the next frame's pose (the last frame repeats its own)
    reach = seen[str(exports["reach"])]["picked"]
    seg = pd.read_parquet(reach_run / "03_segment" / "features.parquet")
    pose = ["x", "y", "z", "qw", "qx", "qy", "qz"]
    first = reach[0]
    np.testing.assert_allclose(first["action"], seg.iloc[1][pose].to_numpy(float), rtol=1e-6)
    np.testing.assert_allclose(reach[-1]["action"], seg.iloc[-1][pose].to_numpy(float), rtol=1e-6)


def test_the_export_has_the_v3_layout(exports, tunnel_run):
    root = exports["tunnel"]
    info = json.loads((root / "meta" / "info.json").read_text())
    keys = ("codebase_version", "robot_type", "total_episodes", "total_frames", "total_tasks",
            "chunks_size", "fps", "splits", "data_path", "features")  # fmt: skip
    assert set(keys) <= set(info)
    assert info["codebase_version"] == "v3.0"
    assert info["splits"] == {"train": f"0:{info['total_episodes']}"}
    index = {"timestamp", "frame_index", "episode_index", "index", "task_index"}
    assert set(info["features"]) == {"observation.state", "action"} | index
    data = pq.read_table(root / "data" / "chunk-000" / "file-000.parquet")
    assert data.schema.field("observation.state").type == pa.list_(pa.float32(), 4)
    assert data.schema.field("timestamp").type == pa.float32()
    assert data.column("index").to_pylist() == list(range(info["total_frames"]))
    eps = pq.read_table(root / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    rows = eps.to_pylist()
    assert [r["episode_index"] for r in rows] == list(range(info["total_episodes"]))
    ends = [0] + [r["dataset_to_index"] for r in rows]
    assert [r["dataset_from_index"] for r in rows] == ends[:-1]
    assert all(r["length"] == r["dataset_to_index"] - r["dataset_from_index"] for r in rows)
    seg = pd.read_parquet(tunnel_run / "03_segment" / "features.parquet")
    names = info["features"]["observation.state"]["names"]
    assert names == ["front", "left", "right", "flag"]  # the sectors, then the flag
    front = seg[seg["episode_index"] == 0]["front"].to_numpy()
    assert rows[0]["stats/observation.state/max"][0] == pytest.approx(front.max(), rel=1e-6)
    stats = json.loads((root / "meta" / "stats.json").read_text())
    assert stats["action"]["count"] == [info["total_frames"]]
    assert set(stats["action"]) == {"min", "max", "mean", "std", "count",
                                    "q01", "q10", "q50", "q90", "q99"}  # fmt: skip
    tasks = pd.read_parquet(root / "meta" / "tasks.parquet")
    assert sorted(tasks.index) == sorted(seg["segment"].unique())
    assert tasks["task_index"].tolist() == list(range(len(tasks)))


def test_an_export_is_never_overwritten(exports, tunnel_run, runner):
    before = {p: p.stat().st_mtime_ns for p in exports["tunnel"].rglob("*")}
    args = ["export", "lerobot", str(CONFIGS / "tunnel.toml"), "--run-dir", str(tunnel_run)]
    res = runner.invoke(app, [*args, "--out", str(exports["tunnel"])])
    assert res.exit_code == 1
    assert "exists" in res.output and "never overwritten" in res.output
    assert {p: p.stat().st_mtime_ns for p in exports["tunnel"].rglob("*")} == before
    assert not [p for p in exports["tunnel"].parent.iterdir() if p.name.startswith(".")]


def test_a_run_not_segmented_is_refused(tmp_path, runner):
    args = ["export", "lerobot", str(CONFIGS / "reach.toml"), "--run-dir", str(tmp_path)]
    res = runner.invoke(app, [*args, "--out", str(tmp_path / "out")])
    assert res.exit_code == 1
    assert "03_segment/features.parquet: no such file (run lfd segment first)" in res.output
    assert not (tmp_path / "out").exists()


def _table(n_eps: int = 5, n: int = 300) -> pd.DataFrame:
    rng = np.random.default_rng(0)
    rows = []
    for e in range(n_eps):
        for i in range(n + e):
            rows.append({"episode_index": e, "frame_index": i, "timestamp": i / 10,
                         "a": rng.normal(), "b": rng.normal(), "u": float(i),
                         "segment": "first" if i < n // 2 else "second"})  # fmt: skip
    return pd.DataFrame(rows)


def test_episodes_roll_over_data_files_and_read_back(tmp_path):
    table = _table()
    spec = LeRobotFeatures("test", ("a", "b"), ("u",))
    info = export_dataset(table, spec, 10, tmp_path / "ds", file_size_mb=0.02)
    files = sorted((tmp_path / "ds" / "data").rglob("*.parquet"))
    assert len(files) > 1  # 0.02 MB per file: a few episodes each
    assert info["total_frames"] == len(table)
    assert dataset_episodes(tmp_path / "ds") == list(range(5))
    for e in range(5):
        got = read_episode(tmp_path / "ds", e)
        want = table[table["episode_index"] == e]
        assert len(got) == len(want)
        np.testing.assert_allclose(got["observation.state.a"], want["a"], rtol=1e-6)
        np.testing.assert_allclose(got["action.u"], want["u"])
        np.testing.assert_array_equal(got["timestamp"], want["timestamp"])  # on the fps clock
        assert got["task"].tolist() == want["segment"].tolist()


def test_a_non_finite_value_is_refused_naming_column_episode_and_frame(tmp_path):
    table = _table(2, 20)
    table.loc[25, "b"] = np.nan
    spec = LeRobotFeatures("test", ("a", "b"), ("u",))
    with pytest.raises(InputError, match=r"observation.state column 'b': 1 non-finite values "
                       r"\(first at episode_index 1, frame_index 5: nan\)"):  # fmt: skip
        export_dataset(table, spec, 10, tmp_path / "ds")
    assert list(tmp_path.iterdir()) == []  # nothing half-written


def test_reach_round_trip_export_ingest_gives_the_same_features(
    reach_run, exports, runner, tmp_path
):
    run = tmp_path / "run"
    cfg = str(CONFIGS / "reach-lerobot.toml")
    args = ["ingest", cfg, "--input", str(exports["reach"]), "--run-dir", str(run)]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["extract", cfg, "--run-dir", str(run)])
    assert res.exit_code == 0, res.output
    a = pd.read_parquet(reach_run / "02_extract" / "features.parquet")
    b = pd.read_parquet(run / "02_extract" / "features.parquet")
    assert list(a.columns) == list(b.columns)
    assert len(a) == len(b)
    for c in ("episode_index", "frame_index", "index", "timestamp"):
        np.testing.assert_array_equal(b[c], a[c], err_msg=c)
    start = a.groupby("episode_index")["t_ns"].transform("min")  # the logs' own clock
    np.testing.assert_array_equal(b["t_ns"], a["t_ns"] - start)  # the dataset's: from 0
    numeric = [c for c in a.columns if a[c].dtype.kind == "f"]
    assert {"x", "qw", "speed", "object.x", "goal.z"} <= set(numeric)
    for c in numeric:  # float32 in the dataset: 1e-7 relative
        np.testing.assert_allclose(b[c], a[c], rtol=0, atol=1e-6, err_msg=c)
    seg = pd.read_parquet(reach_run / "03_segment" / "features.parquet")
    assert b["truth"].tolist() == seg["segment"].tolist()  # the tasks: the segmentation
    pose = ["x", "y", "z", "qw", "qx", "qy", "qz"]
    fa = pd.read_parquet(reach_run / "02_extract" / "frames.parquet")
    fb = pd.read_parquet(run / "02_extract" / "frames.parquet")
    np.testing.assert_allclose(fb[pose].to_numpy(), fa[pose].to_numpy(), atol=1e-6)


def _digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def test_the_shipped_lerobot_sample_is_the_reach_runs_export(exports):
    """datasets/reach-lerobot is `make datasets`' export of the reach run, byte for byte."""
    assert _digest(DATASETS / "reach-lerobot") == _digest(exports["reach"])


def _copy_dataset(tmp_path: Path) -> Path:
    import shutil

    return Path(shutil.copytree(DATASETS / "reach-lerobot", tmp_path / "ds"))


def test_a_v2_dataset_is_refused_naming_the_version(tmp_path):
    ds = _copy_dataset(tmp_path)
    info = json.loads((ds / "meta" / "info.json").read_text())
    (ds / "meta" / "info.json").write_text(json.dumps(info | {"codebase_version": "v2.1"}))
    with pytest.raises(InputError, match=r"info.json: LeRobot dataset version v2.1, expected v3.0"):
        dataset_episodes(ds)


def test_a_missing_data_file_is_named(tmp_path):
    ds = _copy_dataset(tmp_path)
    (ds / "data" / "chunk-000" / "file-000.parquet").unlink()
    with pytest.raises(InputError, match=r"file-000.parquet: episode_index 3: cannot read"):
        read_episode(ds, 3)


def test_an_unmapped_column_names_what_the_dataset_has(tmp_path, runner):
    args = ["ingest", str(CONFIGS / "reach-lerobot.toml"), "--run-dir", str(tmp_path / "run")]
    res = runner.invoke(app, [*args, "--set", 'ingest.csv.time="stamp"'])
    assert res.exit_code == 1
    line = res.output.strip().splitlines()[-1]
    assert "episode_index 0: missing column 'stamp'" in line
    assert "'observation.state.x'" in line  # what it has
    assert not (tmp_path / "run" / "01_ingest").exists()


def test_inspect_lists_the_features_as_the_columns_ingest_maps(runner):
    res = runner.invoke(app, ["inspect", str(DATASETS / "reach-lerobot"), "--json"])
    assert res.exit_code == 0, res.output
    got = json.loads(res.stdout)
    assert got["format"] == "lerobot v3.0"
    assert got["profile"] == "8 episodes at 50 fps"
    topics = {t["topic"]: t for t in got["topics"]}
    assert set(topics) == {"observation.state", "action", "observation.environment_state"}
    assert topics["observation.state"]["count"] == 2547
    assert "observation.state.qw" in topics["observation.state"]["type"]
    assert got["duration_s"] == pytest.approx(2547 / 50)
