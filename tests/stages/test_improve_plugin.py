"""The improve stage's driver runs the rounds of any task: a plugin task's supervisor loop.

``tests/plugins/tinyloop`` is a task from outside the package with a simulated operator
(range -> speed, saturating); registered through the ``lfdpipe.tasks`` entry point, its
loop is driven by ``lfd improve`` exactly as the seed tasks' are: round 0 fits the weak
start, failed scenes are corrected with raw logs the pipeline ingests, the model is
updated with its parent recorded, and ``rounds.json`` says what happened.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import ROOT

PLUGINS = ROOT / "tests" / "plugins"

CONFIG = """\
task = "tinyloop"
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
k = 3

[improve]
initial_input = "logs"
scenes_m = [1.5, 5.0]
max_rounds = 4
"""


@pytest.fixture(scope="module")
def plugin(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, str]]:
    root = tmp_path_factory.mktemp("loop")
    dist = root / "site" / "tinyloop-0.1.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: tinyloop\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[lfdpipe.tasks]\ntinyloop = tinyloop:TinyLoopTask\n")
    path = os.pathsep.join([str(root / "site"), str(PLUGINS), os.environ.get("PYTHONPATH", "")])
    env = os.environ | {"PYTHONPATH": path}
    sys.path.insert(0, str(PLUGINS))
    try:
        from tinyloop import write_log
    finally:
        sys.path.remove(str(PLUGINS))
    (root / "logs").mkdir()
    rng = np.random.default_rng(4)
    for e in range(3):  # the weak start: ranges 2 m down to 1 m only
        write_log(root / "logs" / f"ep_{e}.csv", np.linspace(2.0, 1.0, 200) + rng.normal(0, 0.01))
    (root / "tiny.toml").write_text(CONFIG)
    return root, env


def lfd(env: dict[str, str], *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "lfdpipe", *args], env=env, capture_output=True, text=True,
        timeout=300,
    )  # fmt: skip


def test_the_driver_runs_a_plugin_tasks_rounds(plugin: tuple[Path, dict[str, str]]) -> None:
    root, env = plugin
    cfg = str(root / "tiny.toml")
    res = lfd(env, "improve", cfg, "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    rounds = doc["rounds"]
    first = rounds[0]
    # the weak start knows 1-2 m: right at 1.5 m, a straight line's guess at 5 m
    assert [o["success"] for o in first["outcomes"]] == [True, False]
    assert first["outcomes"][1]["failure"].endswith("operator 1.200")
    # one correction, a raw log ingested like the demonstrations: its 200 rows at 20 Hz
    # are 100 samples at extract.rate_hz 10
    assert [c["scene"] for c in first["corrections"]] == ["range_5m"]
    log = root / "runs" / first["corrections"][0]["episode"]
    assert log.suffix == ".csv" and len(log.read_text().splitlines()) == 201
    assert first["samples_added"] == 100 and first["episodes"] == 4
    assert first["parent"]["name"] == "tiny-gmm-improve" and first["parent"]["version"] == 1
    assert first["new_model"] == "tiny-gmm-improve@2" == rounds[1]["model"]
    # the updated model ends right at every scene
    assert doc["success"] and len(rounds) == 2 and rounds[1]["successes"] == 2
    assert [p["interventions"] for p in doc["learning_curve"]] == [1, 0]
    assert doc["initial_samples"] == 3 * 200 // 2
    on_disk = json.loads((root / "runs" / "07_improve" / "rounds.json").read_text())
    assert on_disk["rounds"] == rounds
    model = json.loads(
        (root / "runs" / "models" / "tiny-gmm-improve" / "v0002" / "model.json").read_text()
    )
    assert model["training"]["samples"] == 400


def test_the_loop_stops_when_no_correction_can_be_recorded(
    plugin: tuple[Path, dict[str, str]],
) -> None:
    root, env = plugin
    cfg = str(root / "tiny.toml")
    run = root / "beyond"
    res = lfd(env, "improve", cfg, "--run-dir", str(run), "--set", "improve.scenes_m=[9.0]")
    assert res.returncode == 0, res.stderr
    doc = json.loads((run / "07_improve" / "rounds.json").read_text())
    assert not doc["success"] and len(doc["rounds"]) == 1
    only = doc["rounds"][0]
    assert only["note"] == "no correction could be recorded"
    assert only["corrections"] == [{"scene": "range_9m", "episode": None, "note": "out of reach"}]
    assert "new_model" not in only  # no update without a correction
    assert not (run / "models" / "tiny-gmm-improve" / "v0002").exists()
