"""Bulk CDR decoding writes the same signals as decoding message by message.

Every sample dataset is ingested twice, with ``ingest.bulk_decode`` on and off, and every
Parquet file compared cell by cell (and column by column in type); a log whose payloads
are big-endian CDR falls back to the per-message decoder with the same result.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from mcap.writer import Writer

from lfdpipe.io.cdr_bulk import BulkError, RawCdr, decode_bulk
from lfdpipe.io.signals import IngestContext
from lfdpipe.stages.ingest import ingest
from lfdpipe.tasks import load_config
from tests.conftest import CONFIGS, DATASETS

T0 = 1_767_225_600_000_000_000


def _ingest_both(config: str, data: Path, tmp: Path) -> tuple[Path, Path]:
    out = []
    for bulk in ("true", "false"):
        cfg = load_config(CONFIGS / f"{config}.toml", [f"ingest.bulk_decode={bulk}"])
        run = tmp / f"bulk-{bulk}"
        ingest(cfg, run, data)
        out.append(run / "01_ingest")
    return out[0], out[1]


def _same_tables(a: Path, b: Path) -> int:
    files = sorted(p.relative_to(a) for p in a.rglob("*.parquet"))
    assert files == sorted(p.relative_to(b) for p in b.rglob("*.parquet"))
    for f in files:
        ta, tb = pq.read_table(a / f), pq.read_table(b / f)
        assert ta.schema == tb.schema, f
        pd.testing.assert_frame_equal(ta.to_pandas(), tb.to_pandas(), check_exact=True)
    return len(files)


@pytest.mark.parametrize(
    ("config", "folder"),
    [("tunnel", "tunnel/initial"), ("skim", "skim/initial"), ("corridor", "corridor/initial"),
     ("reach", "reach/initial")],
    ids=["tunnel", "skim", "corridor", "reach"],
)  # fmt: skip
def test_bulk_and_per_message_ingest_write_the_same_cells(
    config: str, folder: str, tmp_path: Path
) -> None:
    bulk, per_message = _ingest_both(config, DATASETS / folder, tmp_path)
    assert _same_tables(bulk, per_message) > 0


def _pose_log(path: Path, little_endian: bool, n: int = 50) -> None:
    """PoseStamped on /ee_pose, written with the mcap writer and rosbags' serializer."""
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    name = "geometry_msgs/msg/PoseStamped"
    P = ts.types[name]
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        sid = w.register_schema(name, "ros2msg", ts.generate_msgdef(name)[0].encode())
        ch = w.register_channel("/ee_pose", "cdr", sid)
        for i in range(n):
            t = T0 + i * 10_000_000
            stamp = ts.types["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
            hdr = ts.types["std_msgs/msg/Header"](stamp=stamp, frame_id="world" * (i % 3))
            pose = ts.types["geometry_msgs/msg/Pose"](
                position=ts.types["geometry_msgs/msg/Point"](x=i * 1e-3, y=0.5, z=-0.25),
                orientation=ts.types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.6, w=0.8),
            )
            raw = ts.serialize_cdr(P(header=hdr, pose=pose), name, little_endian=little_endian)
            w.add_message(ch, log_time=t, publish_time=t, data=bytes(raw))
        w.finish()


def test_big_endian_payloads_fall_back_to_the_per_message_decoder(tmp_path: Path) -> None:
    for endian, little in (("le", True), ("be", False)):
        data = tmp_path / endian
        data.mkdir()
        _pose_log(data / "demo_000.mcap", little)
    sets = ["ingest.required=[]"]
    cfg = load_config(CONFIGS / "reach.toml", [*sets, 'ingest.topics={pose = "/ee_pose"}'])
    for endian in ("le", "be"):
        ingest(cfg, tmp_path / f"run-{endian}", tmp_path / endian)
    le = pd.read_parquet(tmp_path / "run-le" / "01_ingest" / "demo_000" / "pose.parquet")
    be = pd.read_parquet(tmp_path / "run-be" / "01_ingest" / "demo_000" / "pose.parquet")
    pd.testing.assert_frame_equal(le, be, check_exact=True)
    assert le["frame_id"].tolist()[:3] == ["", "world", "worldworld"]
    assert np.allclose(le["pose.orientation.w"], 0.8) and le["t_header_ns"].iloc[1] == T0 + 10**7


def test_a_payload_shorter_than_its_fields_is_not_read_in_bulk() -> None:
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    name = "geometry_msgs/msg/Twist"
    v = ts.types["geometry_msgs/msg/Vector3"](x=1.0, y=2.0, z=3.0)
    raw = bytes(ts.serialize_cdr(ts.types[name](linear=v, angular=v), name))
    cols = decode_bulk(name, RawCdr.of([raw, raw], [1, 2], bytes), IngestContext())
    assert cols["angular.z"].tolist() == [3.0, 3.0]
    with pytest.raises(BulkError):
        decode_bulk(name, RawCdr.of([raw, raw[:-8]], [1, 2], bytes), IngestContext())


def test_raw_payloads_split_by_bytes_in_order() -> None:
    payloads = [bytes([i]) * (i + 1) for i in range(10)]  # 1 + 2 + ... + 10 = 55 bytes
    raw = RawCdr.of(payloads, list(range(10)), bytes)
    parts = raw.split(12)
    assert [p.payloads() for p in parts] == [
        payloads[0:4],
        payloads[4:6],
        payloads[6:7],
        payloads[7:8],
        payloads[8:9],
        payloads[9:10],
    ]
    assert sum(len(p) for p in parts) == 10 and raw.split(55) == [raw]
    assert np.concatenate([p.log_ns for p in parts]).tolist() == list(range(10))


def _mixed_log(path: Path) -> None:
    """Range, LaserScan, JointState, TFMessage and String in small chunks, with the edge
    cases of each: REP 117 specials, ragged and empty arrays, a change of joint order
    (those chunks fall back per message), a varying number of transforms, empty and
    non-ASCII strings."""
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    specials = [1.5, float("inf"), float("-inf"), float("nan"), 0.01, 9.0]
    with path.open("wb") as f:
        w = Writer(f, chunk_size=1500)
        w.start(profile="ros2", library="test")
        channels = {}
        for topic, name in [
            ("/range", "sensor_msgs/msg/Range"), ("/scan", "sensor_msgs/msg/LaserScan"),
            ("/joints", "sensor_msgs/msg/JointState"), ("/tf", "tf2_msgs/msg/TFMessage"),
            ("/text", "std_msgs/msg/String"),
        ]:  # fmt: skip
            sid = w.register_schema(name, "ros2msg", ts.generate_msgdef(name)[0].encode())
            channels[topic] = (w.register_channel(topic, "cdr", sid), name)
        for i in range(60):
            t = T0 + i * 10_000_000
            stamp = T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
            hdr = T["std_msgs/msg/Header"](stamp=stamp, frame_id="base" * (i % 2))
            f32 = np.float32
            msgs = {
                "/range": T["sensor_msgs/msg/Range"](
                    header=hdr,
                    radiation_type=i % 2,
                    field_of_view=0.3,
                    min_range=0.02,
                    max_range=5.0,
                    range=specials[i % len(specials)],
                ),
                "/scan": T["sensor_msgs/msg/LaserScan"](
                    header=hdr,
                    angle_min=-0.5,
                    angle_max=0.5,
                    angle_increment=0.1 + i * 1e-3,
                    time_increment=0.0,
                    scan_time=0.1,
                    range_min=0.1,
                    range_max=8.0,
                    ranges=np.array(specials[: i % 5], dtype=f32),
                    intensities=np.arange((i * 7) % 4, dtype=f32),
                ),
                "/joints": T["sensor_msgs/msg/JointState"](
                    header=hdr,
                    name=["j1", "j2"] if i < 40 else ["j2", "j1"],
                    position=np.array([i, -i], dtype=np.float64)[: 2 - (i % 3 == 0)],
                    velocity=np.array([0.5] * (i % 3), dtype=np.float64),
                    effort=np.zeros(0),
                ),
                "/tf": T["tf2_msgs/msg/TFMessage"](
                    transforms=[
                        T["geometry_msgs/msg/TransformStamped"](
                            header=hdr,
                            child_frame_id=f"link{k}" * (k + 1),
                            transform=T["geometry_msgs/msg/Transform"](
                                translation=T["geometry_msgs/msg/Vector3"](x=i, y=k, z=0.5),
                                rotation=T["geometry_msgs/msg/Quaternion"](
                                    x=0.0, y=0.0, z=0.6, w=0.8
                                ),
                            ),
                        )
                        for k in range(i % 4)
                    ]
                ),
                "/text": T["std_msgs/msg/String"](
                    data=["", "go", "zinc bath é", '{"a": 1}'][i % 4]
                ),
            }
            for topic, msg in msgs.items():
                ch, name = channels[topic]
                raw = bytes(ts.serialize_cdr(msg, name))
                w.add_message(ch, log_time=t, publish_time=t, data=raw)
        w.finish()


def test_every_bulk_type_writes_what_the_per_message_path_writes(tmp_path: Path) -> None:
    data = tmp_path / "logs"
    data.mkdir()
    _mixed_log(data / "demo_000.mcap")
    topics = (
        'ingest.topics={range = "/range", scan = "/scan", joints = "/joints", tf = "/tf", '
        'text = "/text"}'
    )
    runs = []
    for bulk in ("true", "false"):
        cfg = load_config(
            CONFIGS / "reach.toml", ["ingest.required=[]", topics, f"ingest.bulk_decode={bulk}"]
        )
        ingest(cfg, tmp_path / bulk, data)
        runs.append(tmp_path / bulk / "01_ingest")
    assert _same_tables(*runs) == 6  # the five signals and episodes.parquet
    ep = runs[0] / "demo_000"
    rng = pd.read_parquet(ep / "range.parquet")
    assert rng["valid"].sum() == 10 and np.isnan(rng["range_m"][~rng["valid"]]).all()
    scan = pd.read_parquet(ep / "scan.parquet")
    assert len(scan) == sum(i % 5 for i in range(60)) and scan["intensity"].isna().any()
    tf = pd.read_parquet(ep / "tf.parquet")
    assert len(tf) == sum(i % 4 for i in range(60)) and set(tf["child_frame_id"]) == {
        "link0", "link1link1", "link2link2link2"
    }  # fmt: skip
    joints = pd.read_parquet(ep / "joints.parquet")
    assert list(joints.columns[3:]) == ["position.j1", "velocity.j1", "position.j2", "velocity.j2"]
    assert joints["position.j1"].iloc[46] == -46 and np.isnan(joints["velocity.j2"].iloc[0])
    assert pd.read_parquet(ep / "text.parquet")["data"].tolist()[:4] == [
        "",
        "go",
        "zinc bath é",
        '{"a": 1}',
    ]
