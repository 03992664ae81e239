"""lfd improve on the reactive family: the tunnel's supervisor loop run by the family.

The tunnel seed as a reactive config (tests/tasks/tunnel_reactive.py) starts from the
initial batch (5 demonstrations, 655 decisions; the paper's 610 samples) and drives its 10 training
starts and 4 unseen tunnels each round in PyBullet; the tunnel's teleoperator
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
def test_the_family_supervisor_corrects_the_tunnel_from_the_initial_batch(tmp_path: Path) -> None:
    data = DATASETS / "tunnel"
    path = tunnel_as_reactive(
        tmp_path, data, unseen=4, improve_input=data / "initial", improve_unseen=4
    )
    res = CliRunner().invoke(app, ["improve", str(path), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    rounds = doc["rounds"]
    first = rounds[0]
    # measured: 13 of 14 in rounds 1 and 2 (unseen_00 goes on past the muck pile), 14 of 14
    # in round 3
    assert first["scenes"] == 14 and first["successes"] < 14
    failed = [o for o in first["outcomes"] if not o["success"]]
    # measured: it turns left again at the muck pile instead of stopping (off the route)
    assert all(o["failure"].startswith("off the route: action 4") for o in failed), failed
    assert doc["success"] and len(rounds) <= 3
    assert doc["initial_samples"] == 655  # 1 Hz decisions of the 5 loops (paper: 610)
    assert all(r["initial_data_ll"]["ok"] for r in rounds[:-1])
    assert rounds[1]["model"] == first["new_model"] and first["samples"] > 655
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
