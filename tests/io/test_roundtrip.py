"""Round trips: logs written by mcap-ros2-support and rosbags, read back by lfd ingest.

Every supported message type goes through every container (MCAP via mcap-ros2-support,
rosbag2 with MCAP and sqlite3 storage via rosbags, ROS 1 bag via rosbags, MCAP with
JSON messages), and the ingested tables are compared field for field.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from mcap.writer import Writer as McapWriter
from mcap_ros2.writer import Writer as Ros2Writer
from rosbags.rosbag1 import Writer as Bag1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Bag2Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from lfdpipe.io.info import info_from_path
from lfdpipe.io.ros2write import message_from_dict
from lfdpipe.stages.ingest import ingest
from lfdpipe.tasks import load_config
from tests.conftest import SKIM_SKILL

T0 = 1_767_225_600_000_000_000
N = 5


def stamp(i: int) -> dict[str, int]:
    t = T0 + i * 100_000_000
    return {"sec": t // 10**9, "nanosec": t % 10**9}


def header(i: int, frame: str = "base_link") -> dict[str, Any]:
    return {"stamp": stamp(i), "frame_id": frame}


def pose_stamped(i: int) -> dict[str, Any]:
    return {
        "header": header(i, "world"),
        "pose": {
            "position": {"x": 0.1 * i, "y": -0.2, "z": 0.3 + i},
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(0.1 * i), "w": math.cos(0.1 * i)},
        },
    }


# signal -> (topic, ROS 2 type, message builder, expected columns of row i)
CASES: dict[str, tuple[str, str, Any, Any]] = {
    "ee_pose": (
        "/ee_pose",
        "geometry_msgs/msg/PoseStamped",
        pose_stamped,
        lambda i: {
            "pose.position.x": 0.1 * i,
            "pose.position.z": 0.3 + i,
            "pose.orientation.w": math.cos(0.1 * i),
            "pose.orientation.z": math.sin(0.1 * i),
            "frame_id": "world",
        },
    ),
    "odom": (
        "/odom",
        "nav_msgs/msg/Odometry",
        lambda i: {
            "header": header(i, "odom"),
            "child_frame_id": "base_link",
            "pose": {"pose": {"position": {"x": float(i)}, "orientation": {"w": 1.0}}},
            "twist": {"twist": {"linear": {"x": 1.5}, "angular": {"z": 0.12}}},
        },
        lambda i: {
            "pose.position.x": float(i),
            "pose.orientation.w": 1.0,
            "twist.linear.x": 1.5,
            "twist.angular.z": 0.12,
            "child_frame_id": "base_link",
        },
    ),
    "cmd_vel": (
        "/cmd_vel",
        "geometry_msgs/msg/Twist",
        lambda i: {"linear": {"x": 1.5 * (i % 2)}, "angular": {"z": -0.122}},
        lambda i: {"linear.x": 1.5 * (i % 2), "angular.z": -0.122},
    ),
    "joints": (
        "/joint_states",
        "sensor_msgs/msg/JointState",
        lambda i: {
            "header": header(i, ""),
            "name": ["a1", "a2"],
            "position": [0.1 * i, -0.1 * i],
            "velocity": [1.0, 2.0],
        },
        lambda i: {"position.a1": 0.1 * i, "position.a2": -0.1 * i, "velocity.a2": 2.0},
    ),
    "note": (
        "/teleop/annotation",
        "std_msgs/msg/String",
        lambda i: {"data": json.dumps({"subtask": f"T{1 + i % 3}"})},
        lambda i: {"data": json.dumps({"subtask": f"T{1 + i % 3}"})},
    ),
    "tf_static": (
        "/tf_static",
        "tf2_msgs/msg/TFMessage",
        lambda i: {
            "transforms": [
                {
                    "header": header(i, "world"),
                    "child_frame_id": "tp1_entry",
                    "transform": {"translation": {"x": 0.55, "y": -0.2}, "rotation": {"w": 1.0}},
                }
            ]
        },
        lambda i: {"translation.x": 0.55, "rotation.w": 1.0, "child_frame_id": "tp1_entry"},
    ),
    "range": (
        "/sonar_0",
        "sensor_msgs/msg/Range",
        lambda i: {
            "header": header(i, "sonar_0"),
            "radiation_type": 0,
            "field_of_view": 0.26,
            "min_range": 0.1,
            "max_range": 5.0,
            # REP 117: +inf = nothing in range, -inf = too close
            "range": [1.25, math.inf, -math.inf, 7.0, 0.5][i],
        },
        lambda i: {
            "range_m": [1.25, math.nan, math.nan, math.nan, 0.5][i],
            "valid": [True, False, False, False, True][i],
        },
    ),
}


def scan_msg(i: int) -> dict[str, Any]:
    return {
        "header": header(i, "laser"),
        "angle_min": -0.5,
        "angle_increment": 0.5,
        "range_min": 0.1,
        "range_max": 10.0,
        "ranges": [1.0, math.inf, 2.0],
        "intensities": [],
    }


def config_for(tmp_path: Path, signals: list[str]) -> Path:
    topics = "\n".join(f'{s} = "{CASES[s][0]}"' for s in signals)
    text = (
        'task = "frameskill"\nrun_dir = "run"\n[ingest]\nworkers = 1\n'
        f'[ingest.topics]\n{topics}\nscan = "/scan"\n' + SKIM_SKILL
    )
    p = tmp_path / "rt.toml"
    p.write_text(text)
    return p


def check(run: Path, episode: str, signals: list[str], float32: set[str] = frozenset()) -> None:  # type: ignore[assignment]
    for s in signals:
        table = pd.read_parquet(run / "01_ingest" / episode / f"{s}.parquet")
        assert len(table) == N, s
        for i in range(N):
            for col, want in CASES[s][3](i).items():
                got = table[col].iloc[i]
                if isinstance(want, float):
                    tol = 1e-6 if s in float32 else 1e-12
                    assert (math.isnan(want) and math.isnan(got)) or got == pytest.approx(
                        want, abs=tol
                    ), (s, col, i)
                else:
                    assert got == want, (s, col, i)
        if s not in ("cmd_vel", "note"):  # no header: the header time is the log time
            assert list(table["t_header_ns"]) == [T0 + i * 100_000_000 for i in range(N)]
    scan = pd.read_parquet(run / "01_ingest" / episode / "scan.parquet")
    assert len(scan) == 3 * N
    assert list(scan["valid"][:3]) == [True, False, True]
    assert np.allclose(scan["angle_rad"][:3], [-0.5, 0.0, 0.5])


SIGNALS = list(CASES)


def assert_inspect_counts(path: Path) -> None:
    """`lfd inspect` reads this container too, and counts N messages on every topic."""
    info = info_from_path(path)
    assert {t.topic: t.count for t in info.topics} == {
        **{CASES[s][0]: N for s in CASES},
        "/scan": N,
    }
    assert info.duration_s == pytest.approx((N - 1) * 0.1)


def test_mcap_ros2_support_roundtrip(tmp_path: Path) -> None:
    ts = get_typestore(Stores.ROS2_HUMBLE)
    log = tmp_path / "logs" / "a.mcap"
    log.parent.mkdir()
    with log.open("wb") as f:
        w = Ros2Writer(f)
        schemas = {}
        for i in range(N):
            for topic, typ, build, _ in CASES.values():
                if typ not in schemas:
                    schemas[typ] = w.register_msgdef(typ, ts.generate_msgdef(typ, ros_version=2)[0])
                w.write_message(topic, schemas[typ], build(i), log_time=T0 + i * 100_000_000 + 1000)
            if "sensor_msgs/msg/LaserScan" not in schemas:
                typ = "sensor_msgs/msg/LaserScan"
                schemas[typ] = w.register_msgdef(typ, ts.generate_msgdef(typ, ros_version=2)[0])
            w.write_message(
                "/scan",
                schemas["sensor_msgs/msg/LaserScan"],
                scan_msg(i),
                log_time=T0 + i * 100_000_000 + 1000,
            )
        w.finish()
    assert_inspect_counts(log)
    cfg = load_config(config_for(tmp_path, SIGNALS))
    res = ingest(cfg, tmp_path / "run", tmp_path / "logs")
    assert not res.warnings
    check(tmp_path / "run", "a", SIGNALS, float32={"range"})


def write_rosbags(path: Path, writer: Any, ts: Any, ros1: bool = False) -> None:
    conns = {}
    for i in range(N):
        items = [(s, *CASES[s][:3]) for s in CASES] + [
            ("scan", "/scan", "sensor_msgs/msg/LaserScan", scan_msg)
        ]
        for _, topic, typ, build in items:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, typ, typestore=ts)
            msg = message_from_dict(ts, typ, build(i))
            raw = ts.serialize_ros1(msg, typ) if ros1 else ts.serialize_cdr(msg, typ)
            writer.write(conns[topic], T0 + i * 100_000_000 + 1000, raw)


@pytest.mark.parametrize(
    "storage", [StoragePlugin.MCAP, StoragePlugin.SQLITE3], ids=["mcap", "sqlite3"]
)
def test_rosbag2_roundtrip(tmp_path: Path, storage: StoragePlugin) -> None:
    ts = get_typestore(Stores.ROS2_HUMBLE)
    bag = tmp_path / "logs" / "bag2"
    bag.parent.mkdir()
    with Bag2Writer(bag, version=9, storage_plugin=storage) as w:
        write_rosbags(bag, w, ts)
    assert_inspect_counts(bag)
    cfg = load_config(config_for(tmp_path, SIGNALS))
    res = ingest(cfg, tmp_path / "run", tmp_path / "logs")
    assert [e["episode_id"] for e in res.episodes] == ["bag2"]
    assert not [w for w in res.warnings if "announces" in w]
    check(tmp_path / "run", "bag2", SIGNALS, float32={"range"})


def test_ros1_bag_roundtrip(tmp_path: Path) -> None:
    ts = get_typestore(Stores.ROS1_NOETIC)
    # the noetic store lacks tf2_msgs; a ROS 1 recorder would embed its definition
    ts.register(
        get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage")
    )
    bag = tmp_path / "logs" / "old.bag"
    bag.parent.mkdir()
    with Bag1Writer(bag) as w:
        conns = {}
        for i in range(N):
            items = [(s, *CASES[s][:3]) for s in CASES] + [
                ("scan", "/scan", "sensor_msgs/msg/LaserScan", scan_msg)
            ]
            for _, topic, typ, build in items:
                typ1 = typ  # rosbags names ROS 1 types like ROS 2 ones
                if topic not in conns:
                    conns[topic] = w.add_connection(topic, typ1, typestore=ts)
                data = build(i)
                if "header" in data:
                    data["header"].setdefault("seq", i)
                for tf in data.get("transforms", []):
                    tf["header"].setdefault("seq", i)
                msg = message_from_dict(ts, typ1, data)
                w.write(conns[topic], T0 + i * 100_000_000 + 1000, ts.serialize_ros1(msg, typ1))
    assert_inspect_counts(bag)
    cfg = load_config(config_for(tmp_path, SIGNALS))
    ingest(cfg, tmp_path / "run", tmp_path / "logs")
    check(tmp_path / "run", "old", SIGNALS, float32={"range"})


def test_json_mcap_roundtrip(tmp_path: Path) -> None:
    log = tmp_path / "logs" / "j.mcap"
    log.parent.mkdir()
    with log.open("wb") as f:
        w = McapWriter(f)
        w.start(profile="", library="test")
        pose_schema = w.register_schema(
            "geometry_msgs/msg/PoseStamped", "jsonschema", b'{"type":"object"}'
        )
        pose = w.register_channel("/ee_pose", "json", pose_schema)
        free = w.register_channel("/cmd_vel", "json", 0)  # schemaless
        for i in range(N):
            t = T0 + i * 100_000_000 + 1000
            w.add_message(
                pose, log_time=t, publish_time=t, data=json.dumps(pose_stamped(i)).encode()
            )
            cmd = {"linear": {"x": 1.5 * (i % 2)}, "angular": {"z": -0.122}}
            w.add_message(free, log_time=t, publish_time=t, data=json.dumps(cmd).encode())
        w.finish()
    p = tmp_path / "j.toml"
    p.write_text(
        'task = "frameskill"\n[ingest]\nworkers = 1\n'
        '[ingest.topics]\nee_pose = "/ee_pose"\ncmd_vel = "/cmd_vel"\n' + SKIM_SKILL
    )
    cfg = load_config(p)
    ingest(cfg, tmp_path / "run", tmp_path / "logs")
    run = tmp_path / "run"
    pose_t = pd.read_parquet(run / "01_ingest" / "j" / "ee_pose.parquet")
    for i in range(N):
        for col, want in CASES["ee_pose"][3](i).items():
            assert pose_t[col].iloc[i] == (pytest.approx(want) if isinstance(want, float) else want)
    cmd_t = pd.read_parquet(run / "01_ingest" / "j" / "cmd_vel.parquet")
    assert list(cmd_t["linear.x"]) == [1.5 * (i % 2) for i in range(N)]


#: a reactive config's sensor, actions and sector; ingest itself reads any task's topics
_REACTIVE = (
    'task = "reactive"\n[sensor]\nbeams = 181\n[actions]\nvocabulary = ["go", "turn"]\n'
    "[extract.sectors.front]\n"
)


def test_jazzy_range_decodes_with_its_own_schema(tmp_path: Path) -> None:
    """Jazzy added Range.variance: the embedded schema, not a Humble store, decodes it."""
    ts = get_typestore(Stores.ROS2_JAZZY)
    log = tmp_path / "logs" / "jazzy.mcap"
    log.parent.mkdir()
    with log.open("wb") as f:
        w = Ros2Writer(f)
        typ = "sensor_msgs/msg/Range"
        sch = w.register_msgdef(typ, ts.generate_msgdef(typ, ros_version=2)[0])
        for i in range(N):
            msg = CASES["range"][2](i) | {"variance": 0.01}
            w.write_message("/sonar_0", sch, msg, log_time=T0 + i * 100_000_000)
        w.finish()
    p = tmp_path / "jz.toml"
    p.write_text(_REACTIVE + '[ingest]\nworkers = 1\n[ingest.topics]\nrange = "/sonar_0"\n')
    ingest(load_config(p), tmp_path / "run", tmp_path / "logs")
    table = pd.read_parquet(tmp_path / "run" / "01_ingest" / "jazzy" / "range.parquet")
    assert list(table["valid"]) == [True, False, False, False, True]
    assert table["range_m"].iloc[0] == pytest.approx(1.25)


def test_csv_table(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    logs.mkdir()
    t = np.arange(20) * 1.0
    pd.DataFrame(
        {"time": t, "front": t + 1, "left": 2.0, "right": 3.0, "v": 1.5, "w": 0.0, "act": "forward"}
    ).to_csv(logs / "drive.csv", index=False)
    p = tmp_path / "c.toml"
    p.write_text(
        _REACTIVE + "[ingest]\nworkers = 1\n"
        '[ingest.csv]\ntime = "time"\ntime_unit = "s"\nlabel = "act"\n'
        '[ingest.csv.signals]\nfd = "front"\nld = "left"\nrd = "right"\nlsp = "v"\nasp = "w"\n'
    )
    ingest(load_config(p), tmp_path / "run", logs)
    info = info_from_path(logs / "drive.csv")
    assert info.topics[0].count == 20 and info.duration_s == pytest.approx(19.0)
    table = pd.read_parquet(tmp_path / "run" / "01_ingest" / "drive" / "table.parquet")
    assert list(table["t_ns"]) == [int(x * 1e9) for x in t]
    assert list(table["fd"]) == list(t + 1)
    note = pd.read_parquet(tmp_path / "run" / "01_ingest" / "drive" / "annotation.parquet")
    assert set(note["data"]) == {"forward"}
