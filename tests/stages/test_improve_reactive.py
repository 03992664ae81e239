"""lfd improve on the reactive family: the tunnel's supervisor loop run by the family.

The tunnel seed as a reactive config (tests/tasks/tunnel_reactive.py) starts from its
weak start (the teleoperator's first two loops, 258 decisions, recorded by the loop) and
drives its 10 training starts each round in PyBullet; the tunnel's teleoperator
(``[operator] kind = "tunnel_route"``) watches a failed run and takes over; its log is a
ROSARIA log like the demonstrations, ingested by the family.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from lfdpipe.cli import app
from lfdpipe.stages.ingest import ingest
from lfdpipe.tasks import load_config
from tests.conftest import DATASETS
from tests.tasks.tunnel_reactive import tunnel_as_reactive


@pytest.mark.slow
@pytest.mark.loops
def test_the_family_supervisor_corrects_the_tunnel_from_its_weak_start(tmp_path: Path) -> None:
    path = tunnel_as_reactive(tmp_path, DATASETS / "tunnel")
    res = CliRunner().invoke(app, ["improve", str(path), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    rounds = doc["rounds"]
    first = rounds[0]
    # measured: 0 of 10 in round 1, 10 of 10 in round 2 after two corrections
    assert first["scenes"] == 10 and first["successes"] < 10
    failed = [o for o in first["outcomes"] if not o["success"]]
    # measured: it turns left again at the muck pile instead of stopping, or turns round
    # at the junction on the way back (off the route at action 4 or 7)
    assert all(
        o["failure"].startswith(("off the route: action 4", "off the route: action 7"))
        for o in failed
    ), failed
    assert doc["success"] and len(rounds) <= 2
    assert doc["initial_samples"] == 258  # 1 Hz decisions of the first two loops
    assert all(r["initial_data_ll"]["ok"] for r in rounds[:-1])
    assert rounds[1]["model"] == first["new_model"] and first["samples"] > 258
    cfg = load_config(path)
    for c in first["corrections"]:
        log = tmp_path / "run" / c["episode"]
        run = tmp_path / f"check_{log.stem}"
        ingest(cfg, run, log)
        ep = next((run / "01_ingest").glob("*/annotation.parquet")).parent
        notes = [json.loads(d) for d in pd.read_parquet(ep / "annotation.parquet")["data"]]
        modes = [n["mode"] for n in notes]
        k = next(i for i, n in enumerate(notes) if n["takeover"])
        assert set(modes[:k]) == {"robot"} and set(modes[k:]) == {"supervisor"}
        # the sonar the family logged is read back by the family: a cloud per scan, up to
        # 16 echo points each
        sonar = pd.read_parquet(ep / "sonar.parquet")
        assert sonar["t_ns"].nunique() == len(notes)
        assert 8 * len(notes) < len(sonar) <= 16 * len(notes)
