"""lfd ingest on the sample datasets and on bad input (MCAP, ROS 2 profile)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from lfdpipe.cli import app
from lfdpipe.io.info import info_from_mcap
from lfdpipe.io.signals import Columns, flattener_for
from lfdpipe.tasks import get_task, load_config
from lfdpipe.tasks.reactive.config import ReactiveConfig, sensor_kind
from lfdpipe.tasks.reactive.synth import sensor_sim, world_of
from tests.conftest import CONFIGS, DATASETS, SKIM_SKILL

ROWS_PER_MESSAGE = {"sonar": 16, "tf_static": 3}  # a ring of 16; TP1-TP3


@pytest.mark.parametrize("task", ["tunnel", "skim"])
def test_sample_dataset_rows_match_inspect(runner: CliRunner, tmp_path: Path, task: str) -> None:
    res = runner.invoke(
        app, ["ingest", str(CONFIGS / f"{task}.toml"), "--run-dir", str(tmp_path), "--json"]
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    cfg = load_config(CONFIGS / f"{task}.toml")
    logs = sorted(cfg.ingest.input.rglob("*.mcap"))
    assert len(doc["episodes"]) == len(logs) == (10 if task == "tunnel" else 8)
    out = tmp_path / "01_ingest"
    for log in logs:
        info = {t.topic: t.count for t in info_from_mcap(log).topics}
        # an episode is named by its path below the input folder
        episode = "__".join(log.relative_to(cfg.ingest.input).with_suffix("").parts)
        for signal, topic in cfg.ingest.topics.items():
            table = pd.read_parquet(out / episode / f"{signal}.parquet")
            assert len(table) == info[topic] * ROWS_PER_MESSAGE.get(signal, 1), (log, signal)
            assert {"t_ns", "t_header_ns", "frame_id"} <= set(table.columns)
            assert table["t_ns"].is_monotonic_increasing
    episodes = pd.read_parquet(out / "episodes.parquet")
    assert list(episodes["episode_index"]) == list(range(len(logs)))
    manifest = json.loads((out / "_manifest.json").read_text())
    assert {o["path"] for o in manifest["outputs"]} >= {"episodes.parquet"}
    # quaternions leave ingest as wxyz
    if task == "skim":
        pose = pd.read_parquet(out / "demo_000" / "ee_pose.parquet")
        q = pose[
            ["pose.orientation.w", "pose.orientation.x", "pose.orientation.y", "pose.orientation.z"]
        ]
        assert np.allclose(np.linalg.norm(q.to_numpy(), axis=1), 1.0, atol=1e-6)
    # a rerun is a no-op, --force reruns
    res = runner.invoke(
        app, ["ingest", str(CONFIGS / f"{task}.toml"), "--run-dir", str(tmp_path), "--json"]
    )
    assert json.loads(res.stdout)["up_to_date"] is True
    res = runner.invoke(
        app,
        ["ingest", str(CONFIGS / f"{task}.toml"), "--run-dir", str(tmp_path), "--json", "--force"],
    )
    assert json.loads(res.stdout)["up_to_date"] is False


def test_sonar_points_matched_to_transducers_by_geometry() -> None:
    """The tunnel's PointCloud, simulated as the sample logs were, comes back per transducer."""
    cfg = load_config(CONFIGS / "tunnel.toml")
    assert isinstance(cfg, ReactiveConfig)
    ring = get_task(cfg.task).ingest_context(cfg)  # the ring's geometry from [sensor]
    flat = flattener_for("sensor_msgs/msg/PointCloud")
    message = sensor_kind("pointcloud").message
    assert flat is not None and message is not None
    beams, rng = sensor_sim(cfg), np.random.default_rng(3)
    header = SimpleNamespace(stamp=SimpleNamespace(sec=1, nanosec=0), frame_id="base_link")
    heard = 0
    with world_of(cfg) as world:
        for x, y, yaw in [(5.0, 0.3, 0.1), (19.5, 0.0, 0.8), (20.0, 14.0, 1.57), (3.0, -0.5, 3.1)]:
            ranges = beams.measure(beams.true_ranges(world, x, y, yaw), rng)
            _, msg = message(cfg.sensor, ranges, 0.1)
            pts = [SimpleNamespace(**pt) for pt in msg["points"]]  # type: ignore[attr-defined]
            cols = Columns()
            flat(SimpleNamespace(header=header, points=pts), 1_000_000_000, cols, ring)
            valid = np.array(cols.data["valid"])
            assert valid.tolist() == np.isfinite(ranges).tolist()
            got = np.array(cols.data["range_m"])
            assert np.allclose(got[valid], ranges[valid], atol=1e-5)
            assert np.all(np.isnan(got[~valid]))
            heard += int(valid.sum())
    assert 8 <= heard < 4 * 16  # echoes, and transducers without one


def make_input(tmp_path: Path, n: int = 2) -> Path:
    src = tmp_path / "logs"
    src.mkdir()
    for p in sorted((DATASETS / "tunnel" / "initial").glob("*.mcap"))[:n]:
        shutil.copy(p, src / p.name)
    return src


def test_bad_file_fails_one_line_and_keeps_earlier_outputs(
    runner: CliRunner, tmp_path: Path
) -> None:
    src = make_input(tmp_path)
    cfg = str(CONFIGS / "tunnel.toml")
    run = tmp_path / "run"
    assert (
        runner.invoke(app, ["ingest", cfg, "--input", str(src), "--run-dir", str(run)]).exit_code
        == 0
    )
    before = (run / "01_ingest" / "_manifest.json").read_text()
    (src / "zz_broken.mcap").write_bytes(b"this is not a log")
    res = runner.invoke(app, ["ingest", cfg, "--input", str(src), "--run-dir", str(run)])
    assert res.exit_code == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "zz_broken.mcap: not an MCAP file" in lines[0]
    assert (run / "01_ingest" / "_manifest.json").read_text() == before
    assert not list(run.glob(".01_ingest*"))
    res = runner.invoke(
        app, ["ingest", cfg, "--input", str(src), "--run-dir", str(run), "--keep-going", "--json"]
    )
    assert res.exit_code == 3
    doc = json.loads(res.stdout)
    assert len(doc["episodes"]) == 2 and len(doc["skipped"]) == 1
    assert "zz_broken.mcap" in res.stderr


def test_missing_topic_and_empty_file(runner: CliRunner, tmp_path: Path) -> None:
    src = make_input(tmp_path, 1)
    cfg = str(CONFIGS / "tunnel.toml")
    res = runner.invoke(
        app,
        [
            "ingest",
            cfg,
            "--input",
            str(src),
            "--run-dir",
            str(tmp_path / "r"),
            "--set",
            "ingest.topics.sonar=/nope",
        ],
    )
    assert res.exit_code == 1
    assert "missing required signal sonar on /nope" in res.stderr
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    res = runner.invoke(
        app, ["ingest", cfg, "--input", str(empty), "--run-dir", str(tmp_path / "r")]
    )
    assert res.exit_code == 1 and "empty file" in res.stderr
    assert not (tmp_path / "r" / "01_ingest").exists()


def test_truncated_log_recovers_messages_before_the_break(
    runner: CliRunner, tmp_path: Path
) -> None:
    log = sorted((DATASETS / "tunnel" / "initial").glob("*.mcap"))[0]
    data = log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    res = runner.invoke(
        app,
        [
            "ingest",
            str(CONFIGS / "tunnel.toml"),
            "--input",
            str(cut),
            "--run-dir",
            str(tmp_path),
            "--json",
        ],
    )
    assert res.exit_code == 0, res.output
    assert "truncated log" in res.stderr and "recovered" in res.stderr
    sonar = pd.read_parquet(tmp_path / "01_ingest" / "cut" / "sonar.parquet")
    full = {t.topic: t.count for t in info_from_mcap(log).topics}["/RosAria/sonar"]
    assert 0.3 * full * 16 < len(sonar) < full * 16


def test_crc_corrupted_chunk_is_refused(runner: CliRunner, tmp_path: Path) -> None:
    src = make_input(tmp_path, 1)
    log = next(src.glob("*.mcap"))
    from mcap.reader import make_reader

    with log.open("rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[1]  # type: ignore[union-attr]
    data = bytearray(log.read_bytes())
    mid = chunk.chunk_start_offset + chunk.chunk_length // 2  # inside the compressed records
    data[mid : mid + 8] = bytes(b ^ 0xFF for b in data[mid : mid + 8])
    log.write_bytes(bytes(data))
    res = runner.invoke(
        app,
        [
            "ingest",
            str(CONFIGS / "tunnel.toml"),
            "--input",
            str(src),
            "--run-dir",
            str(tmp_path / "r"),
        ],
    )
    assert res.exit_code == 1
    line = res.stderr.strip().splitlines()
    assert len(line) == 1 and "corrupt log" in line[0] and log.name in line[0]
    assert not (tmp_path / "r" / "01_ingest").exists()


def test_unknown_encoding_channel_is_skipped_not_fatal(runner: CliRunner, tmp_path: Path) -> None:
    from mcap.writer import Writer

    from lfdpipe.io.ros2write import message_from_dict, typestore_for

    ts = typestore_for("humble")
    logs = tmp_path / "logs"
    logs.mkdir()
    with (logs / "a.mcap").open("wb") as f:
        mw = Writer(f)
        mw.start(profile="ros2", library="test")
        typ = "geometry_msgs/msg/PoseStamped"
        pose_s = mw.register_schema(
            typ, "ros2msg", ts.generate_msgdef(typ, ros_version=2)[0].encode()
        )
        pose_c = mw.register_channel("/ee_pose", "cdr", pose_s)
        # joint states as protobuf, which lfdpipe does not decode
        pb_s = mw.register_schema("pkg.Joints", "protobuf", b"\x00")
        pb_c = mw.register_channel("/joint_states", "protobuf", pb_s)
        for i in range(3):
            t = 1_767_225_600_000_000_000 + i * 10**8
            raw = ts.serialize_cdr(
                message_from_dict(ts, typ, {"pose": {"orientation": {"w": 1.0}}}), typ
            )
            mw.add_message(pose_c, log_time=t, publish_time=t, data=bytes(raw))
            mw.add_message(pb_c, log_time=t, publish_time=t, data=b"\x01\x02")
        mw.finish()
    cfg = tmp_path / "c.toml"
    cfg.write_text(
        'task = "frameskill"\n[ingest]\nworkers = 1\nrequired = ["ee_pose"]\n'
        '[ingest.topics]\nee_pose = "/ee_pose"\njoint_states = "/joint_states"\n' + SKIM_SKILL
    )
    res = runner.invoke(
        app, ["ingest", str(cfg), "--input", str(logs), "--run-dir", str(tmp_path / "r")]
    )
    assert res.exit_code == 0, res.output
    assert "topic /joint_states: unsupported message encoding 'protobuf'" in res.stderr
    pose = pd.read_parquet(tmp_path / "r" / "01_ingest" / "a" / "ee_pose.parquet")
    assert len(pose) == 3
    assert not (tmp_path / "r" / "01_ingest" / "a" / "joint_states.parquet").exists()


def test_out_of_order_and_duplicate_messages_are_sorted_and_counted(tmp_path: Path) -> None:
    from mcap.writer import Writer

    from lfdpipe.io.ros2write import message_from_dict, typestore_for
    from lfdpipe.stages.ingest import ingest

    ts = typestore_for("humble")
    typ = "geometry_msgs/msg/PoseStamped"
    logs = tmp_path / "logs"
    logs.mkdir()
    order = [0, 1, 3, 2, 4, 4, 5]  # 3/2 swapped (a late message), 4 recorded twice
    with (logs / "jitter.mcap").open("wb") as f:
        mw = Writer(f)
        mw.start(profile="ros2", library="test")
        sid = mw.register_schema(typ, "ros2msg", ts.generate_msgdef(typ, ros_version=2)[0].encode())
        cid = mw.register_channel("/ee_pose", "cdr", sid)
        for i in order:
            t = 1_767_225_600_000_000_000 + i * 10**7
            msg = {
                "header": {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}},
                "pose": {"position": {"x": float(i)}},
            }
            raw = bytes(ts.serialize_cdr(message_from_dict(ts, typ, msg), typ))
            mw.add_message(cid, log_time=t, publish_time=t, data=raw)
        mw.finish()
    cfg_path = tmp_path / "c.toml"
    cfg_path.write_text(
        'task = "frameskill"\n[ingest]\nworkers = 1\n[ingest.topics]\nee_pose = "/ee_pose"\n'
        + SKIM_SKILL
    )
    res = ingest(load_config(cfg_path), tmp_path / "run", logs)
    table = pd.read_parquet(tmp_path / "run" / "01_ingest" / "jitter" / "ee_pose.parquet")
    assert list(table["pose.position.x"]) == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    manifest = json.loads((res.out / "_manifest.json").read_text())
    assert manifest["timestamps"]["reordered"]["jitter/ee_pose"] == 1
    assert manifest["timestamps"]["duplicates"]["jitter/ee_pose"] == 1


def test_a_sub_folder_without_logs_is_passed_over(tmp_path: Path) -> None:
    from lfdpipe.errors import InputError
    from lfdpipe.stages.ingest import find_logs

    src = make_input(tmp_path, 1)
    (src / "notes").mkdir()
    (src / "notes" / "README.md").write_text("how the logs were made\n")
    (src / "plots").mkdir()
    assert [p.name for p in find_logs(src)] == ["loop_000.mcap"]
    with pytest.raises(InputError, match="no logs in this folder"):
        find_logs(src / "notes")


def test_a_log_with_no_readable_mapped_signal_is_a_clear_error(
    runner: CliRunner, tmp_path: Path
) -> None:
    from mcap.writer import Writer

    logs = tmp_path / "logs"
    logs.mkdir()
    with (logs / "a.mcap").open("wb") as f:
        mw = Writer(f)
        mw.start(profile="ros2", library="test")
        pb_c = mw.register_channel(
            "/joint_states", "protobuf", mw.register_schema("J", "protobuf", b"\x00")
        )
        for i in range(3):
            t = 1_767_225_600_000_000_000 + i * 10**8
            mw.add_message(pb_c, log_time=t, publish_time=t, data=b"\x01")
        mw.finish()
    cfg = tmp_path / "c.toml"
    cfg.write_text(
        'task = "frameskill"\n[ingest]\nworkers = 1\nrequired = []\n'
        '[ingest.topics]\njoint_states = "/joint_states"\n' + SKIM_SKILL
    )
    res = runner.invoke(
        app, ["ingest", str(cfg), "--input", str(logs), "--run-dir", str(tmp_path / "r")]
    )
    assert res.exit_code == 1
    assert "internal error" not in res.stderr
    assert "a.mcap: no signal of [ingest.topics] could be read (topics /joint_states" in res.stderr
    assert not (tmp_path / "r" / "01_ingest").exists()


def test_an_input_that_is_neither_a_log_nor_a_folder_is_named(runner, tmp_path) -> None:
    from lfdpipe.cli import app
    from tests.conftest import CONFIGS

    args = ["ingest", str(CONFIGS / "corridor.toml"), "--run-dir", str(tmp_path / "run")]
    res = runner.invoke(app, [*args, "--input", "/dev/null"])
    assert res.exit_code == 1
    assert res.output.strip() == "lfd: error: /dev/null: not a log file or a folder of logs"
    assert not (tmp_path / "run" / "01_ingest").exists()
