"""``lfd view``: the run as a Rerun recording, read back with the SDK (headless).

The recordings need the Rerun SDK, which ``make setup`` does not install (530 MB): those
tests are marked ``viewer`` and run by ``make test-viewer``, which installs it; without
it they fail. The envelope's maths and the missing-SDK message run in ``make test``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from lfdpipe.cli import app
from lfdpipe.report.view import envelope, write_view


def _read_back(path: Path) -> dict[str, dict]:
    """Entity -> rows per timeline kind, and the record batches (arrow) logged to it."""
    from rerun.chunk import RrdReader

    out: dict[str, dict] = {}
    for chunk in RrdReader(path).stream():
        e = out.setdefault(chunk.entity_path, {"timed": 0, "static": 0, "batches": []})
        e["static" if chunk.is_static else "timed"] += chunk.num_rows
        e["batches"].append(chunk.to_record_batch())
    return out


def _column(entity: dict, name: str) -> list:
    values = []
    for b in entity["batches"]:
        if name in b.schema.names:
            values += b.column(name).to_pylist()
    return values


@pytest.fixture(scope="module")
def tunnel_view(tunnel_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("view") / "tunnel.rrd"
    doc = write_view(tunnel_run, out)
    return doc, _read_back(out)


@pytest.mark.viewer
def test_tunnel_view_holds_demos_sonar_routes_and_events(tunnel_run, tunnel_view):
    doc, seen = tunnel_view
    assert {e.lstrip("/") for e in seen} >= set(doc["entities"]) - {"/"}
    feats = pd.read_parquet(tunnel_run / "03_segment" / "features.parquet")
    eps = pd.read_parquet(tunnel_run / "01_ingest" / "episodes.parquet")
    for e, eid in zip(eps["episode_index"], eps["episode_id"], strict=True):
        n = int((feats["episode_index"] == e).sum())
        assert seen[f"/demos/{eid}/tool"]["timed"] == n  # the robot at every decision
        assert seen[f"/demos/{eid}/path"]["static"] == 1
        assert seen[f"/demos/{eid}/features/front"]["timed"] == n
        scans = pd.read_parquet(tunnel_run / "01_ingest" / eid / "sonar.parquet")
        valid = scans[scans["valid"]]
        assert seen[f"/demos/{eid}/sonar"]["timed"] == valid["t_ns"].nunique()  # a row per scan
    roll = pd.read_parquet(tunnel_run / "05_reproduce" / "rollouts.parquet")
    one = roll[(roll["mode"] == "autonomous") & (roll["scenario"] == "start_00")]
    assert seen["/reproduce/autonomous/start_00/tool"]["timed"] == len(one)
    events = pd.read_parquet(tunnel_run / "05_reproduce" / "events.parquet")
    assert len(events)  # the no-flag ablation times out: there is something to show
    for (mode, scene), part in events.groupby(["mode", "scenario"]):  # mode names the ablation
        logged = seen[f"/reproduce/{mode}/{scene}/events"]
        texts = [str(t[0] if isinstance(t, list) else t) for t in _column(logged, "TextLog:text")]
        assert len(texts) == len(part)
        assert all(t.startswith(k) for t, k in zip(texts, part["kind"], strict=True))


@pytest.mark.viewer
def test_reach_view_has_frames_and_the_covariance_envelope(reach_run, tmp_path):
    out = tmp_path / "reach.rrd"
    write_view(reach_run, out)
    seen = _read_back(out)
    metrics = json.loads((reach_run / "05_reproduce" / "metrics.json").read_text())
    scene = next(s for s in metrics["scenarios"] if s["mode"] == "autonomous")
    base = f"/reproduce/autonomous/{scene['name']}"
    xyz = _column(seen[f"{base}/frames/object"], "Transform3D:translation")
    np.testing.assert_allclose(np.ravel(xyz[0]), scene["frames"]["object"][:3], atol=1e-6)
    roll = pd.read_parquet(reach_run / "05_reproduce" / "rollouts.parquet")
    one = roll[roll["ablation"].isna() & (roll["scenario"] == scene["name"])]
    one = one[one["mode"] == "autonomous"]
    cov0 = np.array([[one.iloc[0][f"cov_{a}{b}" if a <= b else f"cov_{b}{a}"] for b in "xyz"]
                     for a in "xyz"])  # fmt: skip
    half = np.array(_column(seen[f"{base}/envelope"], "Ellipsoids3D:half_sizes")[0])
    np.testing.assert_allclose(np.sort(half[0]), np.sort(2 * np.sqrt(np.linalg.eigvalsh(cov0))))
    centres = np.array(_column(seen[f"{base}/envelope"], "Ellipsoids3D:centers")[0])
    np.testing.assert_allclose(centres[0], one.iloc[0][["gx", "gy", "gz"]].to_numpy(float))
    # one ellipsoid per 0.25 s of the reproduction (12 ticks of 20 ms: 0.24 s)
    assert len(centres) == -(-len(one) // 12)
    # the world-frame baseline of the same placement is a run of its own
    world = roll[(roll["ablation"] == "world_frame") & (roll["scenario"] == scene["name"])]
    assert seen[f"/reproduce/autonomous_world_frame/{scene['name']}/tool"]["timed"] == len(world)
    eps = pd.read_parquet(reach_run / "01_ingest" / "episodes.parquet")
    assert f"/demos/{eps['episode_id'][0]}/frames/goal" in seen


def _rotation(q_xyzw: list[float]) -> np.ndarray:
    x, y, z, w = q_xyzw
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


def test_envelope_ellipsoids_rebuild_the_covariance():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(20, 3, 3))
    cov = A @ A.transpose(0, 2, 1) + 1e-3 * np.eye(3)
    half, quats = envelope(cov)
    for c, h, q in zip(cov, half, quats, strict=True):
        R = _rotation(q)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R @ np.diag((h / 2) ** 2) @ R.T, c, rtol=1e-7, atol=1e-9)


@pytest.mark.viewer
def test_lfd_view_cli_writes_the_recording_and_refuses_a_non_run(reach_run, tmp_path, runner):
    out = tmp_path / "v.rrd"
    res = runner.invoke(app, ["view", str(reach_run), "--out", str(out), "--no-open", "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["task"] == "frameskill" and Path(doc["out"]) == out and out.stat().st_size > 0
    res = runner.invoke(app, ["view", str(tmp_path), "--no-open"])
    assert res.exit_code == 1
    assert (
        res.output.strip()
        == f"lfd: error: {tmp_path}: not a run folder (no 01_ingest/_manifest.json)"
    )
    assert [p.name for p in tmp_path.iterdir()] == ["v.rrd"]  # nothing half-written


def test_without_the_sdk_lfd_view_names_the_extra(reach_run, tmp_path, runner, monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun raises ImportError
    out = tmp_path / "v.rrd"
    res = runner.invoke(app, ["view", str(reach_run), "--out", str(out), "--no-open"])
    assert res.exit_code == 1
    assert res.output.strip() == (
        "lfd: error: lfd view needs rerun-sdk (pip install 'lfdpipe[viewer]'; "
        "in this repository: make setup-viewer)"
    )
    assert not out.exists()
