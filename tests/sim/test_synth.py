"""lfd synth: logs open with both real readers, look like the task, and are reproducible."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from typer.testing import CliRunner

from lfdpipe.cli import app
from lfdpipe.stages.synth import SynthJob, plan_jobs, run_job
from lfdpipe.tasks import load_config
from lfdpipe.tasks.tunnel.route import ROUTE
from tests.conftest import CONFIGS, DATASETS

TUNNEL = sorted((DATASETS / "tunnel").glob("*/*.mcap"))
SKIM = sorted((DATASETS / "skim").glob("*/*.mcap"))


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_sample_datasets_present_and_small() -> None:
    assert len(list((DATASETS / "tunnel" / "initial").glob("*.mcap"))) >= 4
    assert len(list((DATASETS / "skim" / "initial").glob("*.mcap"))) >= 8
    assert list((DATASETS / "tunnel" / "update").glob("*.mcap"))
    assert len(list((DATASETS / "corridor" / "initial").glob("*.mcap"))) >= 8
    assert len(list((DATASETS / "reach" / "initial").glob("*.mcap"))) >= 8
    # lfd improve's weak start ships with the data (recorded in every run, it cost 60 CPU-s)
    assert len(list((DATASETS / "skim" / "weak_start").glob("*.mcap"))) == 5
    # every clone carries them: about 5 MB a dataset at most, skim's three batches 9 MB
    for name in ("tunnel", "skim", "corridor", "reach"):
        size = sum(p.stat().st_size for p in (DATASETS / name).rglob("*") if p.is_file())
        assert size < (9 if name == "skim" else 6) * 1024 * 1024, name


@pytest.mark.parametrize("path", [TUNNEL[0], SKIM[0]], ids=["tunnel", "skim"])
def test_both_readers_decode_every_message(path: Path) -> None:
    counts_mcap: dict[str, int] = {}
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for schema, channel, _, decoded in reader.iter_decoded_messages():
            assert schema is not None and schema.encoding == "ros2msg"
            assert channel.message_encoding == "cdr"
            assert "offered_qos_profiles" in channel.metadata
            assert decoded is not None
            counts_mcap[channel.topic] = counts_mcap.get(channel.topic, 0) + 1
    counts_rb: dict[str, int] = {}
    with AnyReader([path]) as r:
        for conn, _, raw in r.messages():
            r.deserialize(raw, conn.msgtype)
            counts_rb[conn.topic] = counts_rb.get(conn.topic, 0) + 1
    assert counts_mcap == counts_rb


def test_inspect_reports_topics_and_rates(runner: CliRunner) -> None:
    res = runner.invoke(app, ["inspect", str(TUNNEL[0]), "--json"])
    assert res.exit_code == 0, res.output
    topics = {t["topic"]: t for t in json.loads(res.stdout)["topics"]}
    assert topics["/RosAria/sonar"]["type"] == "sensor_msgs/msg/PointCloud"
    assert topics["/RosAria/sonar"]["rate_hz"] == pytest.approx(10.0, rel=0.01)
    assert topics["/RosAria/pose"]["type"] == "nav_msgs/msg/Odometry"
    assert topics["/RosAria/cmd_vel"]["type"] == "geometry_msgs/msg/Twist"
    assert "/tf" in topics and "/teleop/annotation" in topics
    res = runner.invoke(app, ["inspect", str(SKIM[0]), "--json"])
    topics = {t["topic"]: t for t in json.loads(res.stdout)["topics"]}
    assert topics["/ee_pose"]["type"] == "geometry_msgs/msg/PoseStamped"
    assert topics["/ee_pose"]["rate_hz"] == pytest.approx(100.0, rel=0.01)
    assert topics["/tf_static"]["count"] == 1
    assert topics["/joint_states"]["type"] == "sensor_msgs/msg/JointState"


def read(path: Path, topics: set[str]) -> dict[str, list[tuple[int, object]]]:
    out: dict[str, list[tuple[int, object]]] = {t: [] for t in topics}
    with AnyReader([path]) as r:
        conns = [c for c in r.connections if c.topic in topics]
        for conn, t, raw in r.messages(connections=conns):
            out[conn.topic].append((t, r.deserialize(raw, conn.msgtype)))
    return out


@pytest.mark.parametrize("path", TUNNEL, ids=[p.name for p in TUNNEL])
def test_tunnel_loops_follow_the_route(path: Path) -> None:
    msgs = read(path, {"/teleop/annotation", "/RosAria/cmd_vel"})
    seq: list[str] = []
    for _, m in msgs["/teleop/annotation"]:
        name = json.loads(m.data)["action"]  # type: ignore[attr-defined]
        if not seq or seq[-1] != name:
            seq.append(name)
    assert seq == [name for _, name, _ in ROUTE]  # the nine steps, the last U-turn too
    # the paper's speeds: forward ~1.5 m/s with ~0 deg/s, turns ~7 deg/s with 0 m/s
    lin = np.array([m.linear.x for _, m in msgs["/RosAria/cmd_vel"]])  # type: ignore[attr-defined]
    ang = np.degrees([m.angular.z for _, m in msgs["/RosAria/cmd_vel"]])  # type: ignore[attr-defined]
    fwd = lin > 0.1
    assert np.median(lin[fwd]) == pytest.approx(1.5, rel=0.1)
    assert np.median(np.abs(ang[fwd])) < 1.0
    turning = np.abs(ang) > 3.0
    assert np.all(lin[turning] == 0.0)
    assert np.median(np.abs(ang[turning])) == pytest.approx(7.0, rel=0.1)


def test_tunnel_loop_never_touches_a_wall(tmp_path: Path) -> None:
    cfg = load_config(CONFIGS / "tunnel.toml")
    res = run_job(cfg, SynthJob("tunnel", "initial", 0, 1, tmp_path / "l.mcap"))
    assert res.collisions == 0  # the robot's circle never reached a wall
    assert res.detail["lap"] is True
    assert set(res.detail["actions"]) == {name for _, name, _ in ROUTE}  # type: ignore[arg-type]
    # the initial batch gives at least 600 one-second decision samples (paper: 610)
    durations = []
    for p in sorted((DATASETS / "tunnel" / "initial").glob("*.mcap")):
        with AnyReader([p]) as r:
            durations.append((r.end_time - r.start_time) / 1e9)
    assert sum(math.floor(d) for d in durations) >= 600


@pytest.mark.parametrize("path", SKIM, ids=[f"{p.parent.name}/{p.name}" for p in SKIM])
def test_skim_demo_passes_tp1_tp2_tp3_with_the_tool_at_the_zinc_only_in_t2(path: Path) -> None:
    cfg = load_config(CONFIGS / "skim.toml")
    zinc = cfg.scene.zinc_level_m
    msgs = read(path, {"/ee_pose", "/teleop/annotation", "/tf_static"})
    frames = {
        tf.child_frame_id: np.array(
            [tf.transform.translation.x, tf.transform.translation.y, tf.transform.translation.z]
        )
        for _, m in msgs["/tf_static"]
        for tf in m.transforms  # type: ignore[attr-defined]
    }
    assert set(frames) == {"tp1_entry", "tp2_exit", "tp3_bucket"}
    notes = [(t, json.loads(m.data)["subtask"]) for t, m in msgs["/teleop/annotation"]]  # type: ignore[attr-defined]
    order = [s for i, (_, s) in enumerate(notes) if i == 0 or notes[i - 1][1] != s]
    assert order == ["T1", "T2", "T3", "end"]
    times = np.array([t for t, _ in notes])
    labels = [s for _, s in notes]
    xyz = np.array(
        [[m.pose.position.x, m.pose.position.y, m.pose.position.z] for _, m in msgs["/ee_pose"]]
    )  # type: ignore[attr-defined]
    t_pose = np.array([t for t, _ in msgs["/ee_pose"]])
    lab = np.array(
        [labels[max(0, int(np.searchsorted(times, t, side="right")) - 1)] for t in t_pose]
    )
    z = xyz[:, 2]
    assert np.all(np.abs(z[lab == "T2"] - zinc) < 0.02)
    for other in ("T1", "T3"):
        assert np.mean(np.abs(z[lab == other] - zinc) < 0.02) < 0.25
    assert np.min(np.linalg.norm(xyz[lab == "T1"] - frames["tp1_entry"], axis=1)) < 0.02
    assert np.min(np.linalg.norm(xyz[lab == "T2"] - frames["tp2_exit"], axis=1)) < 0.02
    assert np.min(np.linalg.norm(xyz[lab == "T3"] - frames["tp3_bucket"], axis=1)) < 0.1


@pytest.mark.long
def test_regeneration_is_byte_identical_and_seeds_matter(tmp_path: Path) -> None:
    """`make datasets` then `git status` shows no change: rerun one file of each."""
    for task, stem in (("tunnel", "loop"), ("skim", "demo")):
        cfg = load_config(CONFIGS / f"{task}.toml")
        job = plan_jobs(cfg, tmp_path / task)[0]
        res = run_job(cfg, job)
        shipped = DATASETS / task / "initial" / f"{stem}_000.mcap"
        assert res.sha256 == sha(shipped), f"{task}: regenerated log differs from {shipped}"
        if task == "skim":
            assert res.collisions == 0
    cfg = load_config(CONFIGS / "tunnel.toml")
    other = run_job(cfg, SynthJob("tunnel", "initial", 1, 2, tmp_path / "s2.mcap"))
    assert other.sha256 != sha(DATASETS / "tunnel" / "initial" / "loop_000.mcap")
    assert other.sha256 == sha(DATASETS / "tunnel" / "initial" / "loop_001.mcap")


def test_readme_lists_every_file_with_its_hash() -> None:
    for task in ("tunnel", "skim"):
        text = (DATASETS / task / "README.md").read_text()
        assert f"lfd synth configs/{task}.toml --out datasets/{task}" in text
        for p in sorted((DATASETS / task).glob("*/*.mcap")):
            assert f"`{p.parent.name}/{p.name}`" in text
            assert sha(p)[:16] in text


def test_cli_synth_small_run(runner: CliRunner, tmp_path: Path) -> None:
    res = runner.invoke(
        app,
        [
            "synth",
            "tunnel",
            "--demos",
            "1",
            "--out",
            str(tmp_path),
            "--json",
            "--workers",
            "1",
        ],
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    # --demos 1 is one demonstration: no update batch unless --update-demos asks for one
    assert len(doc["demonstrations"]) == 1
    assert sorted(p.name for p in tmp_path.rglob("*.mcap")) == ["loop_000.mcap"]
    assert (tmp_path / "initial" / "loop_000.mcap").exists()
    assert not list(tmp_path.rglob("*.tmp*"))
    # the README's command reproduces the data: it names the options used
    readme = (tmp_path / "README.md").read_text()
    assert f"--out {tmp_path} --demos 1 --update-demos 0" in readme
    res = runner.invoke(
        app, ["synth", "tunnel", "--set", "scene.width_m=0.1", "--out", str(tmp_path)]
    )
    assert res.exit_code == 1
    assert "scene.width_m" in res.stderr
