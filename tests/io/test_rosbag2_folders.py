"""rosbag2 folders as other recorders leave them: QoS text, counts and services.

The bags are written with rosbags' writer (sqlite3 storage), then their ``metadata.yaml``
edited the way rosbag2's own test bags differ from their databases.
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pandas as pd
from typer.testing import CliRunner

from lfdpipe.cli import app
from tests.conftest import CONFIGS

T0 = 1_767_225_600_000_000_000
#: the QoS text rosbag2 (Humble) writes into metadata.yaml; the database holds ''
QOS = (
    "- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n  deadline:\n"
    "    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n"
    "  avoid_ros_namespace_conventions: false"
)


def _bag(folder: Path, n: int = 5, service_calls: int = 0) -> None:
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    event = "example_interfaces/srv/AddTwoInts_Event"
    # a service's event type, registered under its srv name (the parser files it under msg)
    (fields,) = get_types_from_msg("int64 a\nint64 b", event).values()
    ts.register({event: fields})
    with Writer(folder, version=8) as w:
        conn = w.add_connection(
            "/teleop/action", "std_msgs/msg/String", typestore=ts, offered_qos_profiles=""
        )
        for i in range(n):
            msg = ts.types["std_msgs/msg/String"](data="forward")
            w.write(conn, T0 + i * 10**8, ts.serialize_cdr(msg, "std_msgs/msg/String"))
        if service_calls:
            srv = w.add_connection("/add_two_ints/_service_event", event, typestore=ts)
            for i in range(service_calls):
                raw = ts.serialize_cdr(ts.types[event](a=i, b=1), event)
                w.write(srv, T0 + i * 10**8 + 1, raw)
    if service_calls:
        # the event type's definition left out, as a bag recorded without it (rosbags parses
        # a srv-named definition under msg/ and could not open the bag otherwise)
        db = sqlite3.connect(folder / f"{folder.name}.db3")
        with db:
            db.execute("DELETE FROM message_definitions WHERE topic_type = ?", (event,))
        db.close()


def _edit_metadata(folder: Path, qos: str | None = None, count: int | None = None) -> None:
    from ruamel.yaml import YAML

    yaml = YAML()
    meta = yaml.load((folder / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    for t in info["topics_with_message_count"]:
        if qos is not None:
            t["topic_metadata"]["offered_qos_profiles"] = qos
        if count is not None and t["topic_metadata"]["name"] == "/teleop/action":
            t["message_count"] = count
    with (folder / "metadata.yaml").open("w") as f:
        yaml.dump(meta, f)


def _ingest(runner: CliRunner, data: Path, run: Path):
    sets = ["ingest.required=[]", 'ingest.topics={action = "/teleop/action"}']
    args = ["ingest", str(CONFIGS / "corridor.toml"), "--input", str(data), "--run-dir", str(run)]
    return runner.invoke(app, [*args, *(a for s in sets for a in ("--set", s))])


def test_a_bag_whose_metadata_qos_differs_from_its_database_is_read(
    tmp_path: Path, runner: CliRunner
) -> None:
    data = tmp_path / "logs"
    _bag(data / "talker")
    _edit_metadata(data / "talker", qos=QOS)
    res = runner.invoke(app, ["inspect", str(data / "talker"), "--json"])
    assert res.exit_code == 0, res.output
    info = json.loads(res.stdout)
    assert info["messages"] == 5 and info["count_mismatches"] == []
    res = _ingest(runner, data, tmp_path / "run")
    assert res.exit_code == 0, res.output
    labels = pd.read_parquet(tmp_path / "run" / "01_ingest" / "talker" / "action.parquet")
    assert len(labels) == 5 and set(labels["data"]) == {"forward"}


def test_counts_that_differ_from_metadata_yaml_are_reported(
    tmp_path: Path, runner: CliRunner
) -> None:
    data = tmp_path / "logs"
    _bag(data / "bag")
    _edit_metadata(data / "bag", count=7)
    res = runner.invoke(app, ["inspect", str(data / "bag")])
    assert res.exit_code == 0, res.output
    assert "/teleop/action: 5 messages read, metadata.yaml announces 7" in res.stdout
    res = _ingest(runner, data, tmp_path / "run")
    assert res.exit_code == 0, res.output
    manifest = json.loads((tmp_path / "run" / "01_ingest" / "_manifest.json").read_text())
    assert any(
        "topic /teleop/action: read 5 messages, metadata.yaml announces 7" in w
        for w in manifest["warnings"]
    )


def test_service_event_topics_are_listed_as_services(tmp_path: Path, runner: CliRunner) -> None:
    _bag(tmp_path / "bag", service_calls=3)
    res = runner.invoke(app, ["inspect", str(tmp_path / "bag")])
    assert res.exit_code == 0, res.output
    topics, services = res.stdout.split(" topic ")[1].split(" service ")
    assert "/teleop/action" in topics and "_service_event" not in topics
    assert "/add_two_ints " in services and "AddTwoInts_Event" in services
    topic = json.loads(runner.invoke(app, ["inspect", str(tmp_path / "bag"), "--json"]).stdout)
    assert {t["topic"]: t["service"] for t in topic["topics"]} == {
        "/teleop/action": False,
        "/add_two_ints/_service_event": True,
    }
