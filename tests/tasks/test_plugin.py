"""A task from a user's own package, found through the ``lfdpipe.tasks`` entry point."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tests.conftest import ROOT

PLUGINS = ROOT / "tests" / "plugins"

CONFIG = """\
task = "tiny"
run_dir = "runs"

[ingest]
input = "logs"
required = ["table"]

[ingest.csv]
time = "t"
[ingest.csv.signals]
range = "range_m"
speed = "speed_mps"

[extract]
rate_hz = 10.0
max_gap_s = 1.0

[fit]
name = "tiny-gmm"
k = 2
"""


@pytest.fixture(scope="module")
def plugin(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, str]]:
    """An installed-looking distribution whose entry point names the tiny task."""
    root = tmp_path_factory.mktemp("plugin")
    dist = root / "site" / "tinytask-0.1.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: tinytask\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[lfdpipe.tasks]\ntiny = tinytask:TinyTask\n")
    rng = np.random.default_rng(3)
    (root / "logs").mkdir()
    for e in range(3):
        t = np.arange(0, 20, 0.05)
        speed = np.where((t > 5) & (t < 14), 1.2, 0.2) + rng.normal(0, 0.02, t.size)
        rng_m = 4.0 - 0.15 * t + rng.normal(0, 0.01, t.size)
        lines = ["t,range_m,speed_mps"] + [
            f"{a:.3f},{b:.4f},{c:.4f}" for a, b, c in zip(t, rng_m, speed, strict=True)
        ]
        (root / "logs" / f"ep_{e}.csv").write_text("\n".join(lines) + "\n")
    (root / "tiny.toml").write_text(CONFIG)
    path = os.pathsep.join([str(root / "site"), str(PLUGINS), os.environ.get("PYTHONPATH", "")])
    env = os.environ | {"PYTHONPATH": path, "TINYTASK_FIT_LOG": str(root / "fits.log")}
    return root, env


def lfd(env: dict[str, str], *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "lfdpipe", *args], env=env, capture_output=True, text=True,
        timeout=300,
    )  # fmt: skip


def test_the_entry_point_registers_the_task(plugin: tuple[Path, dict[str, str]]) -> None:
    _, env = plugin
    res = lfd(env, "tasks", "--json")
    assert res.returncode == 0, res.stderr
    tasks = {t["task"]: t for t in json.loads(res.stdout)}
    assert list(tasks)[:2] == ["reactive", "frameskill"]  # the built-in ones first
    assert tasks["tiny"]["plugin"] == "tinytask:TinyTask"
    assert tasks["tiny"]["stages"] == ["ingest", "extract", "segment", "fit", "report"]


def test_lfd_run_runs_the_plugin_task(plugin: tuple[Path, dict[str, str]]) -> None:
    root, env = plugin
    cfg = str(root / "tiny.toml")
    res = lfd(env, "run", cfg, "--json")
    assert res.returncode == 0, res.stderr
    stages = json.loads(res.stdout)["stages"]
    assert [s["stage"] for s in stages] == ["ingest", "extract", "segment", "fit", "report"]
    assert all(s["ran"] for s in stages)
    run = root / "runs"
    segs = pd.read_parquet(run / "03_segment" / "segments.parquet")
    for _, g in segs.groupby("episode_index"):  # slow, fast, slow; fast from 5 s to 14 s
        assert list(g["label"]) == ["slow", "fast", "slow"]
        assert g["start_s"].iloc[1] == pytest.approx(5.0, abs=0.11)
        assert g["start_s"].iloc[2] == pytest.approx(14.0, abs=0.11)
    model = json.loads((run / "models" / "tiny-gmm" / "v0001" / "model.json").read_text())
    assert model["kind"] == "gmm" and model["training"]["samples"] == 3 * 200
    report = json.loads((run / "06_report" / "metrics.json").read_text())
    assert report["headline"][0] == {
        "quantity": "training samples", "ours": "600", "seed": "-",
        "comment": "every sample of every episode",
    }  # fmt: skip
    # status: everything up to date, the stages without a simulator n/a
    res = lfd(env, "status", cfg, "--json", "--check")
    assert res.returncode == 0, res.stdout
    states = {s["stage"]: s["state"] for s in json.loads(res.stdout)}
    assert states == {
        "ingest": "up to date", "extract": "up to date", "segment": "up to date",
        "fit": "up to date", "reproduce": "n/a", "improve": "n/a", "report": "up to date",
    }  # fmt: skip


def test_an_unknown_task_lists_the_registered_ones(plugin: tuple[Path, dict[str, str]]) -> None:
    root, env = plugin
    bad = root / "bad.toml"
    bad.write_text('task = "tinyy"\n')
    res = lfd(env, "ingest", str(bad))
    assert res.returncode == 1
    assert res.stderr.strip() == (
        f"lfd: error: {bad}: key 'task' must be one of the registered tasks reactive, "
        "frameskill, tiny, got 'tinyy'"
    )


def test_fit_decides_from_the_fingerprint_before_fitting(
    plugin: tuple[Path, dict[str, str]],
) -> None:
    root, env = plugin
    cfg = str(root / "tiny.toml")
    assert lfd(env, "run", cfg).returncode == 0
    fits = (root / "fits.log").read_text().splitlines()
    res = lfd(env, "fit", cfg, "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert doc["created"] is False and doc["version"] == 1
    assert (root / "fits.log").read_text().splitlines() == fits  # no refit
    res = lfd(env, "fit", cfg, "--json", "--set", "fit.k=3")
    assert json.loads(res.stdout)["version"] == 2
    assert (root / "fits.log").read_text().splitlines() == [*fits, "k=3"]


def test_check_task_passes_the_plugin_and_catches_one_that_breaks_the_contract(
    plugin: tuple[Path, dict[str, str]],
) -> None:
    """lfdpipe.testing.check_task as a plugin's own test suite calls it."""
    root, env = plugin
    env = env | {"TINYTASK_FIT_LOG": str(root / "check_fits.log")}
    code = (
        "import sys; from lfdpipe.testing import check_task; "
        "r = check_task(sys.argv[1], sys.argv[2]); "
        "print(r.task, r.episodes, r.samples, ','.join(r.stages))"
    )
    cfg = str(root / "tiny.toml")

    def check(out: str, **extra: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-c", code, cfg, str(root / out)], env=env | extra,
            capture_output=True, text=True, timeout=300,
        )  # fmt: skip

    res = check("checked")
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["tiny", "3", "600", "ingest,extract,segment,fit,report"]
    res = check("broken", TINYTASK_BREAK="segment_times")
    assert res.returncode != 0
    last = res.stderr.strip().splitlines()[-1]
    assert last.startswith("lfdpipe.testing.TaskCheckError: segment: ")
    assert last.endswith("segments.parquet: expected end_s >= start_s in episode 0")
