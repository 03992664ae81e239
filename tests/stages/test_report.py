"""lfd report: self-contained html, every figure embedded and non-trivial, reruns identical."""

from __future__ import annotations

import base64
import hashlib
import json
import re
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from lfdpipe import __version__
from lfdpipe._configload import to_plain
from lfdpipe.cli import app
from lfdpipe.tasks import load_config
from lfdpipe.tasks.skim.report import skim_headline
from tests.conftest import CONFIGS, copy_run


@pytest.mark.slow
def test_tunnel_report(runner: CliRunner, tunnel_run: Path, tmp_path: Path) -> None:
    cfg = str(CONFIGS / "tunnel.toml")
    run = copy_run(tunnel_run, tmp_path / "run")
    res = runner.invoke(app, ["run", cfg, "--run-dir", str(run)])
    assert res.exit_code == 0, res.output
    assert "report up to date" in res.output  # the session's run is the whole pipeline
    out = run / "06_report"
    page = (out / "report.html").read_text()
    # no external resource: no http(s) links, no src/href outside data URIs
    assert not re.search(r"(?:src|href)\s*=\s*['\"](?!data:)", page)
    assert "http://" not in page and "https://" not in page
    figures = sorted((out / "figures").glob("*.png"))
    assert {f.name for f in figures} >= {
        "features_by_action.png",
        "evaluation.png",
        "closed_loop.png",
        "learning_curve.png",
    }
    embedded = re.findall(r"data:image/png;base64,([A-Za-z0-9+/=]+)", page)
    assert len(embedded) == len(figures)
    assert {hashlib.sha256(base64.b64decode(b)).hexdigest() for b in embedded} == {
        hashlib.sha256(f.read_bytes()).hexdigest() for f in figures
    }
    for f in figures:  # not blank: many distinct colours, not one flat image
        img = mpimg.imread(f)
        assert img.shape[0] > 200 and img.shape[1] > 300
        assert np.std(img[..., :3]) > 0.05
    md = (out / "report.md").read_text()
    assert all(f"figures/{f.name}" in md for f in figures)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["model"]["name"] == "tunnel-gmm" and metrics["datasets"]
    assert "tunnel-gmm@v0001" in md
    heads = {h["quantity"]: h for h in metrics["headline"]}
    done = heads["closed loop: routes completed from the scene's start poses, collisions"]
    assert done["ours"] == "10 of 10, 0"  # measured with the full settings
    assert done["seed"] == "the robot finished the task independently (paper Fig. 6)"
    nf = heads["closed loop without the context flag: routes completed"]
    assert nf["ours"] == "0 of 2, 0 collisions"  # the first 2 starts (reproduce.comparison_scenes)
    assert nf["comment"].endswith("the first 2 of the 10 starts (reproduce.comparison_scenes)")
    paper = heads["closed loop, the paper's policy (GMR's speeds -> the nearest action): completed"]
    assert paper["ours"] == "0 of 2 starts, 0 of 2 unseen worlds, 0 collisions"
    assert heads["closed loop: unseen worlds of the layout completed"]["ours"] == (
        "4 of 4, 0 collisions"
    )
    # every scene run and every event is in the report, and where the numbers came from
    records = json.loads((run / "05_reproduce" / "metrics.json").read_text())["scenarios"]
    scenes = md.split("## Scenes")[1].split("## Safety events")[0]
    assert scenes.count("\n| ") - 1 == len(records)
    done_runs = sum(r["success"] for r in records)
    assert f"{done_runs} of {len(records)} runs succeeded." in scenes
    events = pd.read_parquet(run / "05_reproduce" / "events.parquet")
    table = md.split("## Safety events")[1].split("## ")[0]
    assert table.count("\n| ") - 1 == len(events) and f"in {len(records)} runs." in table
    # the paper's policy and the no-flag model beside the shipped driver, same scenes
    ablation = md.split("## Driver ablation")[1].split("## ")[0]
    assert "| shipped | 10 of 10 | 4 of 4 | 0 |" in ablation
    assert "| paper | 0 of 2 | 0 of 2 |" in ablation and "| no_flag | 0 of 2 | 0 of 2 |" in ablation
    assert "## Confusion matrix, policy (leave one episode out)" in md
    prov = md.split("## Provenance")[1]
    assert f"- lfdpipe: {__version__}" in prov and re.search(
        r"- commit: ([0-9a-f]{40}|not a)", prov
    )
    assert all(f"`{d['sha256']}`" in prov for d in metrics["datasets"])
    config = json.loads(prov.split("```json")[1].split("```")[0])
    want = to_plain(load_config(CONFIGS / "tunnel.toml"))
    del want["executor"]  # where the work ran is no part of the result
    assert config == json.loads(json.dumps(want))
    # rerun: up to date; forced: the same bytes
    before = {f.name: f.read_bytes() for f in figures}
    res = runner.invoke(app, ["report", cfg, "--run-dir", str(run), "--json"])
    assert json.loads(res.stdout)["up_to_date"] is True
    res = runner.invoke(app, ["report", cfg, "--run-dir", str(run), "--force"])
    assert res.exit_code == 0
    assert {f.name: f.read_bytes() for f in sorted((out / "figures").glob("*.png"))} == before


def _comments(rows: list[tuple[str, str, str, str]]) -> dict[str, str]:
    return {q: c for q, _, _, c in rows}


def _skim_metrics(h_auto: float, collisions: int, warnings: int) -> dict:
    group = {"scenes": 8, "successes": 8, "success_rate": 1.0, "collisions": collisions,
             "deviation_warnings": warnings, "time_s_mean": {"total": 45.0}}  # fmt: skip
    return {
        "reproduce": {
            "speed_factor": 1.2,
            "summary": {
                "training_autonomous": group | {"t2_height_std_m_mean": h_auto},
                "training_manual": group
                | {"time_s_mean": {"total": 54.0}, "t2_height_std_m_mean": 0.0015},  # fmt: skip
            },
            "scenarios": [],
        }
    }


def test_skim_comments_follow_the_numbers() -> None:
    disturbance = "bath disturbance in T2 (height std), autonomous vs manual"
    rows = {q: (o, c) for q, o, _, c in skim_headline(_skim_metrics(0.0006, 0, 1))}
    assert rows[disturbance][1] == "autonomous smoother, as in the thesis"
    assert rows["collisions (training scenes), success"] == (
        "0, 8 of 8",
        "0 collision stops and 1 deviation warning in 8 scenes",
    )
    cycle = rows["time per cycle T1+T2+T3, autonomous vs manual"][1]
    assert "speed_factor 1.2x" in cycle and "a setting" in cycle and "ratio 0.83" in cycle
    rows = {q: (o, c) for q, o, _, c in skim_headline(_skim_metrics(0.002, 2, 3))}
    assert rows[disturbance][1] == "autonomous not smoother: differs from the thesis"
    assert rows["collisions (training scenes), success"][1] == (
        "2 collision stops and 3 deviation warnings in 8 scenes"
    )
