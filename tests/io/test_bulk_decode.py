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

from lfdpipe.config import load_config
from lfdpipe.io.cdr_bulk import BulkError, decode_bulk
from lfdpipe.stages.ingest import ingest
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
    cols = decode_bulk(name, [raw, raw], [1, 2], None)
    assert cols["angular.z"].tolist() == [3.0, 3.0]
    with pytest.raises(BulkError):
        decode_bulk(name, [raw, raw[:-8]], [1, 2], None)
