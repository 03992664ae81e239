"""A frame-skill cell from a user's package, found through the ``lfdpipe.cells`` entry point."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from lfdpipe.cli import app
from lfdpipe.tasks import get_task, load_config
from tests.conftest import CONFIGS, ROOT, copy_run


@pytest.fixture
def bench_cell(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """An installed-looking distribution whose entry point names the bench cell."""
    dist = tmp_path / "site" / "benchcell-0.1.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: benchcell\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[lfdpipe.cells]\nbench = benchcell:BENCH\n")
    monkeypatch.syspath_prepend(str(ROOT / "tests" / "plugins"))
    monkeypatch.syspath_prepend(str(tmp_path / "site"))


@pytest.mark.slow
def test_a_package_adds_a_cell_the_family_drives(
    bench_cell: None, reach_run: Path, tmp_path: Path, runner: CliRunner
) -> None:
    res = runner.invoke(app, ["tasks", "--json"])
    assert res.exit_code == 0, res.output
    family = next(t for t in json.loads(res.stdout) if t["task"] == "frameskill")
    assert family["plugins"]["scene.kind"] == ["tabletop", "dross_bath", "bench"]
    sets = ['scene.kind="bench"', "scene.bench_height_m=0.08"]
    cfg = load_config(CONFIGS / "reach.toml", sets)
    assert type(cfg).__name__ == "BenchConfig" and get_task("frameskill").cell(cfg).name == "bench"
    # the cell's keys are its own: the family's tabletop does not know them
    res = runner.invoke(
        app, ["status", str(CONFIGS / "reach.toml"), "--set", "scene.bench_height_m=0.08"]
    )
    assert res.exit_code == 1 and "unknown key 'scene.bench_height_m'" in res.output
    # the family learns, the cell reproduces (its bench one more box) and reports
    run = copy_run(reach_run, tmp_path / "run")
    args = [str(CONFIGS / "reach.toml"), "--run-dir", str(run)]
    more = [*sets, "reproduce.placements=1", "reproduce.world_baseline=false"]
    opts = [a for s in more for a in ("--set", s)]
    res = runner.invoke(app, ["reproduce", *args, *opts])
    assert res.exit_code == 0, res.output
    m = json.loads((run / "05_reproduce" / "metrics.json").read_text())
    assert m["task"] == "frameskill"
    assert [r["success"] for r in m["scenarios"] if r["mode"] == "autonomous"] == [True]
    res = runner.invoke(app, ["report", *args, *opts])
    assert res.exit_code == 0, res.output
    report = (run / "06_report" / "report.md").read_text()
    assert "| runs a collision stopped (the bench cell) | 0 of 1 |" in report
    assert "unseen placements: every sub-task within 1 cm" in report  # the family's rows
    # the bench between the objects and the goals, 30 cm high: the demonstrations cross it
    tall = ["scene.bench_center_m=[0.47, 0.0]", "scene.bench_height_m=0.3"]
    res = runner.invoke(app, ["reproduce", *args, *opts, *(a for s in tall for a in ("--set", s))])
    assert res.exit_code == 1
    assert "an arm link touches [scene.boxes.bench] there" in res.output
