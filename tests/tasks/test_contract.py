"""Every registered task through every stage it supports, on one tiny episode.

In the spirit of scikit-learn's ``check_estimator``: one battery of checks that any
task gets for free - each stage runs, writes outputs that keep the data contracts of
DESIGN.md, and a second ``lfd run`` finds everything up to date.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from lfdpipe.cli import app
from lfdpipe.config import load_config
from lfdpipe.io.artefacts import load_model
from lfdpipe.io.lerobot import dataset_episodes
from lfdpipe.io.sources import log_kind
from lfdpipe.schemas import SEGMENTS, read_table
from lfdpipe.stages.ingest import find_logs
from lfdpipe.tasks import get_task
from tests.conftest import CONFIGS

#: The smallest settings that still run every stage of a task (one scene, one round).
TINY = {
    "tunnel": [
        "reproduce.training_scenes=1", "reproduce.generalisation_scenes=0",
        "reproduce.ablation=false", "improve.max_rounds=1", "improve.scenes=1",
    ],
    "skim": [
        "reproduce.training_scenes=1", "reproduce.generalisation_scenes=0",
        "reproduce.budget_scenes=0", "reproduce.balls=false", "reproduce.paces=[1.0]",
        "improve.fixed_bucket_demos=0",
        "improve.max_rounds=1", "improve.corrections_per_round=1",
        "improve.bucket_moves_m=[[-0.15, 0.0, 0.0]]",
    ],
    "corridor": ["scene.starts=[[2, 0.8, 0]]"],
    "reach": ["reproduce.placements=1"],
    "reach-lerobot": ["reproduce.placements=1"],
}  # fmt: skip

#: Every shipped config (one per example of a task or family), by file stem.
SHIPPED = sorted(p.stem for p in CONFIGS.glob("*.toml"))
SCENARIO_KEYS = {"name", "kind", "mode", "success", "collisions", "deviation_warnings", "time_s"}


def _assert_finite(obj: object, where: str) -> None:
    if isinstance(obj, dict):
        for k, v in obj.items():
            _assert_finite(v, f"{where}.{k}")
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            _assert_finite(v, f"{where}[{i}]")
    elif isinstance(obj, float):
        assert math.isfinite(obj), where


@pytest.mark.slow
@pytest.mark.parametrize("stem", SHIPPED)
def test_every_stage_on_a_tiny_episode(runner: CliRunner, tmp_path: Path, stem: str) -> None:
    config = CONFIGS / f"{stem}.toml"
    name = load_config(config).task
    task = get_task(name)
    log = find_logs(load_config(config).ingest.input)[0]
    data = tmp_path / "input"
    data.mkdir()
    (data / log.name).symlink_to(log)
    sets = [*TINY.get(stem, []), f"improve.initial_input='{data}'"]
    args = ["--run-dir", str(tmp_path / "run"), *(a for s in sets for a in ("--set", s))]
    res = runner.invoke(app, ["run", str(config), "--input", str(data), "--json", *args])
    assert res.exit_code == 0, res.output
    ran = json.loads(res.stdout)["stages"]
    assert [s["stage"] for s in ran] == list(task.stages) and all(s["ran"] for s in ran)
    run = tmp_path / "run"
    cfg = load_config(config, sets)

    # ingest: one episode (a LeRobot dataset: its episodes); extract: the task's schema,
    # one clock per episode
    episodes = read_table(run / "01_ingest" / "episodes.parquet").to_pandas()
    n = len(dataset_episodes(log)) if log_kind(log) == "lerobot" else 1
    assert list(episodes["episode_index"]) == list(range(n))
    assert set(episodes["task"]) == {name}
    feats = read_table(run / "02_extract" / "features.parquet")
    want = task.features_schema
    assert feats.schema.names[: len(want)] == want.names
    assert task.features_extra or feats.schema.names == want.names
    f = feats.to_pandas()
    for _, g in f.groupby("episode_index"):
        assert (np.diff(g["timestamp"]) > 0).all()
    assert list(f["index"]) == list(range(len(f)))

    # segment: the segments tile every episode's samples; every row has its label
    segs = read_table(run / "03_segment" / "segments.parquet")
    assert segs.schema.names == SEGMENTS.names
    s = segs.to_pandas()
    seg_feats = read_table(run / "03_segment" / "features.parquet").to_pandas()
    assert seg_feats["segment"].notna().all()
    for _, g in s.groupby("episode_index"):
        assert list(g["segment_index"]) == list(range(len(g)))
        assert (g["end_s"] >= g["start_s"]).all()

    # fit: a verified artefact of finite numbers
    arrays, meta = load_model(run / "models", cfg.fit.name)
    assert meta["task"] == name and meta["training"]["samples"] == len(f)
    assert all(np.isfinite(a).all() for a in arrays.values() if a.dtype.kind == "f")

    if task.supports("reproduce"):
        m = json.loads((run / "05_reproduce" / "metrics.json").read_text())
        assert m["task"] == name and m["model"]["name"] == cfg.fit.name
        assert m["scenarios"] and all(set(r) >= SCENARIO_KEYS for r in m["scenarios"])
        assert {r["mode"] for r in m["scenarios"]} == {"autonomous", "manual"}
        for f_ in ("rollouts.parquet", "events.parquet", "repro.mcap"):
            assert (run / "05_reproduce" / f_).stat().st_size > 0
    if task.supports("improve"):
        doc = json.loads((run / "07_improve" / "rounds.json").read_text())
        assert isinstance(doc["success"], bool) and len(doc["rounds"]) == 1
        assert doc["learning_curve"][0]["scenes"] >= 1

    report = json.loads((run / "06_report" / "metrics.json").read_text())
    assert report["task"] == name and report["headline"]
    _assert_finite(report["headline"], "headline")
    assert (run / "06_report" / "report.html").stat().st_size > 0

    # a second run: everything up to date
    res = runner.invoke(app, ["status", str(config), "--input", str(data), "--check", *args])
    assert res.exit_code == 0, res.output
