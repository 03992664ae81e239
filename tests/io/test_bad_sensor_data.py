"""Bad sensor data never becomes a model: clock jumps, dead transducers, a blind sensor.

The broken inputs are made in the tests: an MCAP written with the real writer, and the
sample runs' ingested signals with readings removed.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from lfdpipe.cli import app
from lfdpipe.io.ros2write import Ros2McapWriter
from tests.conftest import CONFIGS, TUNNEL_TASK, copy_run

T0 = 1_767_225_600_000_000_000


def _labels(path: Path, times_s: list[float]) -> None:
    with Ros2McapWriter(path) as w:
        for t in times_s:
            w.write(
                "/teleop/action", "std_msgs/msg/String", {"data": "forward"}, T0 + round(t * 1e9)
            )


def _ingest(runner: CliRunner, data: Path, run: Path, *sets: str):
    args = ["ingest", str(CONFIGS / "corridor.toml"), "--input", str(data), "--run-dir", str(run)]
    base = ["ingest.required=[]", 'ingest.topics={action = "/teleop/action"}', *sets]
    flags = [a for a in sets if a.startswith("--")]
    base = [s for s in base if not s.startswith("--")]
    return runner.invoke(app, [*args, *flags, *(a for s in base for a in ("--set", s))])


def test_a_clock_jump_is_an_error_naming_the_log_signal_and_time(
    tmp_path: Path, runner: CliRunner
) -> None:
    data = tmp_path / "logs"
    data.mkdir()
    times = [i / 10 for i in range(601)] + [10 + i / 10 for i in range(600)]  # -50 s at 60 s
    _labels(data / "jump.mcap", times)
    res = _ingest(runner, data, tmp_path / "run")
    assert res.exit_code == 1
    line = res.stderr.strip()
    assert "\n" not in line and "jump.mcap: signal action" in line
    assert "log time jumps back 50.00 s at t = 60.00 s" in line and "max_time_back_s = 1" in line
    assert not (tmp_path / "run" / "01_ingest").exists()
    # transport reordering within the tolerance is sorted and reported, not refused
    _labels(data / "jump.mcap", [0.0, 0.2, 0.1, 0.3, 0.5, 0.4] + [1 + i / 10 for i in range(20)])
    res = _ingest(runner, data, tmp_path / "run")
    assert res.exit_code == 0, res.output
    man = json.loads((tmp_path / "run" / "01_ingest" / "_manifest.json").read_text())
    assert man["timestamps"]["reordered"] == {"jump/action": 2}


def _break(path: Path, column: str, mask_of) -> None:
    table = pq.read_table(path)
    df = table.to_pandas()
    df.loc[mask_of(df), column] = np.nan
    if "valid" in df.columns:
        df["valid"] = df[column].notna()
    pq.write_table(
        pa.Table.from_pandas(df, preserve_index=False).replace_schema_metadata(
            table.schema.metadata
        ),
        path,
    )


@pytest.mark.slow
def test_a_dead_sonar_transducer_fails_its_episode(
    tunnel_run: Path, tmp_path: Path, runner: CliRunner
) -> None:
    run = copy_run(tunnel_run, tmp_path / "run")
    sonar = run / "01_ingest" / "initial__loop_002" / "sonar.parquet"
    t0 = pq.read_table(sonar, columns=["t_ns"]).column(0)[0].as_py()
    # transducer 7 (the right side) silent for 30 s in the middle of the loop
    _break(
        sonar,
        "range_m",
        lambda d: (d["sensor_index"] == 7) & (d["t_ns"] > t0 + 30e9) & (d["t_ns"] < t0 + 60e9),
    )
    res = runner.invoke(app, ["extract", str(TUNNEL_TASK), "--run-dir", str(run)])
    assert res.exit_code == 1
    line = res.stderr.strip()
    assert "\n" not in line and "episode initial__loop_002: sonar transducer 7 (-90 deg)" in line
    assert re.search(r"3[01]\.\d s at most", line) and "max_invalid_s = 15" in line
    # --keep-going skips the episode, lists it and exits 3
    res = runner.invoke(app, ["extract", str(TUNNEL_TASK), "--run-dir", str(run), "--keep-going"])
    assert (
        res.exit_code == 3
        and "lfd: skipped: episode initial__loop_002: sonar transducer 7" in res.stderr
    )
    man = json.loads((run / "02_extract" / "_manifest.json").read_text())
    assert len(man["skipped"]) == 1 and "initial__loop_002" not in man["metrics"]["episodes"]
    assert len(man["metrics"]["episodes"]) == 9
    # the manifest of the intact run records the counts
    stats = json.loads((tunnel_run / "02_extract" / "_manifest.json").read_text())["metrics"][
        "episodes"
    ]
    ep = stats["initial__loop_002"]
    assert len(ep["invalid_fraction"]) == 16 and max(ep["invalid_fraction"]) < 0.5
    assert 0 < ep["invalid_longest_s"] < 15


@pytest.mark.slow
def test_a_blind_laser_fails_its_episode(
    corridor_run: Path, tmp_path: Path, runner: CliRunner
) -> None:
    run = copy_run(corridor_run, tmp_path / "run")
    scan = run / "01_ingest" / "initial__run_003" / "scan.parquet"
    t0 = pq.read_table(scan, columns=["t_ns"]).column(0)[0].as_py()
    _break(scan, "range_m", lambda d: (d["t_ns"] > t0 + 20e9) & (d["t_ns"] < t0 + 26.5e9))
    res = runner.invoke(app, ["extract", str(CONFIGS / "corridor.toml"), "--run-dir", str(run)])
    assert res.exit_code == 1
    line = res.stderr.strip()
    assert "\n" not in line and "run_003.mcap" in line and "episode initial__run_003" in line
    assert re.search(r"no beam of the sensor gave a valid reading for 6\.\d s", line)


def _drop_messages(src: Path, dst: Path, drop: set[int]) -> int:
    """Copy an unchunked MCAP, leaving out the message records numbered in ``drop``."""
    import struct

    data = src.read_bytes()
    out, pos, k = bytearray(data[:8]), 8, 0
    while pos < len(data) - 8:
        op, n = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        rec = data[pos : pos + 9 + n]
        pos += 9 + n
        if op == 0x05:  # Message
            k += 1
            if k in drop:
                continue
        out += rec
    out += data[pos:]
    dst.write_bytes(bytes(out))
    return k


def test_messages_lost_inside_a_log_are_warned_with_the_counts(
    tmp_path: Path, runner: CliRunner
) -> None:
    from mcap.writer import CompressionType, Writer

    whole = tmp_path / "whole.mcap"
    with whole.open("wb") as f:
        w = Writer(f, use_chunking=False, compression=CompressionType.NONE, enable_crcs=False)
        w.start(profile="", library="test")
        sid = w.register_schema("std_msgs/msg/String", "jsonschema", b'{"type": "object"}')
        cid = w.register_channel("/teleop/action", "json", sid)
        for i in range(100):
            w.add_message(cid, T0 + i * 100_000_000, b'{"data": "forward"}', T0 + i * 100_000_000)
        w.finish()
    data = tmp_path / "logs"
    data.mkdir()
    assert _drop_messages(whole, data / "damaged.mcap", {10, 11, 12, 50}) == 100
    res = _ingest(runner, data, tmp_path / "run", "--json")
    assert res.exit_code == 0, res.output
    assert (
        "damaged.mcap: topic /teleop/action: read 96 messages, the MCAP summary announces 100 (-4)"
        in res.stderr
    )


@pytest.mark.slow
def test_a_task_frame_with_a_nan_quaternion_is_refused(
    skim_fitted: Path, tmp_path: Path, runner: CliRunner
) -> None:
    run = copy_run(skim_fitted, tmp_path / "run")
    tf = next((run / "01_ingest").glob("*/tf_static.parquet"))
    table = pq.read_table(tf)
    df = table.to_pandas()
    row = int(df.index[df["child_frame_id"] == "tp3_bucket"][0])
    df.loc[row, "rotation.x"] = np.nan
    pq.write_table(
        pa.Table.from_pandas(df, preserve_index=False).replace_schema_metadata(
            table.schema.metadata
        ),
        tf,
    )
    res = runner.invoke(app, ["extract", str(CONFIGS / "skim.toml"), "--run-dir", str(run)])
    assert res.exit_code == 1
    line = res.stderr.strip()
    assert "\n" not in line and f"episode {tf.parent.name}: signal tf_static, row {row}" in line
    assert "task frame 'tp3_bucket' is not a pose" in line and "nan" in line


def test_a_bag_with_none_of_the_topics_is_skipped_not_an_internal_error(
    tmp_path: Path, runner: CliRunner
) -> None:
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    data = tmp_path / "logs"
    data.mkdir()
    with Writer(data / "other_bag", version=8) as w:  # sqlite3 storage
        conn = w.add_connection("/chatter", "std_msgs/msg/String", typestore=ts)
        for i in range(5):
            msg = ts.types["std_msgs/msg/String"](data=f"hello {i}")
            w.write(conn, T0 + i * 10**8, ts.serialize_cdr(msg, "std_msgs/msg/String"))
    _labels(data / "good.mcap", [i / 10 for i in range(30)])
    res = _ingest(runner, data, tmp_path / "run", "--keep-going")
    assert res.exit_code == 3, res.output
    assert "other_bag: no signal of [ingest.topics] could be read" in res.stderr
    assert "internal error" not in res.stderr and (tmp_path / "run" / "01_ingest" / "good").is_dir()


def test_a_required_topic_of_an_unsupported_type_says_so(tmp_path: Path, runner: CliRunner) -> None:
    data = tmp_path / "logs"
    data.mkdir()
    with Ros2McapWriter(data / "imu.mcap") as w:
        for i in range(10):
            w.write("/teleop/action", "sensor_msgs/msg/Imu", {"header": {}}, T0 + i * 10**8)
    res = _ingest(runner, data, tmp_path / "run", 'ingest.required=["action"]')
    assert res.exit_code == 1
    line = res.stderr.strip().splitlines()[-1]
    assert "required signal action: topic /teleop/action is of type sensor_msgs/msg/Imu" in line
    assert "which lfdpipe does not read" in line
