"""lfd report: self-contained html, every figure embedded and non-trivial, reruns identical."""

from __future__ import annotations

import base64
import hashlib
import json
import re
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from typer.testing import CliRunner

from lfdpipe.cli import app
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
        "flag_ambiguity.png",
        "routes.png",
        "bic.png",
        "segmentation.png",
        "driven_routes.png",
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
    done = heads["route completed autonomously (training scenes), collisions"]["ours"]
    assert done.startswith("100% of 10, 0")  # measured with the full settings
    assert heads["the same, model fitted without the flag"]["ours"].startswith("0%")
    # rerun: up to date; forced: the same bytes
    before = {f.name: f.read_bytes() for f in figures}
    res = runner.invoke(app, ["report", cfg, "--run-dir", str(run), "--json"])
    assert json.loads(res.stdout)["up_to_date"] is True
    res = runner.invoke(app, ["report", cfg, "--run-dir", str(run), "--force"])
    assert res.exit_code == 0
    assert {f.name: f.read_bytes() for f in sorted((out / "figures").glob("*.png"))} == before
