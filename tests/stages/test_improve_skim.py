"""lfd improve on skim: a weak start that still generalises, and one the supervisor corrects.

Each test runs the skim supervisor loop from its own weak start: the shipped one (5
demonstrations whose bucket never moved, datasets/skim/weak_start), or 5 recorded in the
run with every frame fixed: different data by design.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from lfdpipe.cli import app
from lfdpipe.stages.ingest import ingest
from lfdpipe.tasks import load_config
from tests.conftest import CONFIGS


@pytest.mark.slow
@pytest.mark.loops
def test_skim_weak_start_still_ends_over_moved_buckets(tmp_path: Path) -> None:
    """Trained where the bucket never moved, T3 still ends over moved buckets: in TP3's
    frame every demonstration's T3 ends at the origin, in TP2's it moves with TP2, so
    TP-GMM trusts TP3 at the end (measured: the scoop's front edge 0.6-1.1 cm from TP3,
    success within 6 cm)."""
    cfg_path = str(CONFIGS / "skim.toml")
    res = CliRunner().invoke(
        app, ["improve", cfg_path, "--run-dir", str(tmp_path), "--max-rounds", "1", "--json"]
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    (first,) = doc["rounds"]
    assert doc["success"] and first["successes"] == first["scenes"] == 4
    assert not first["corrections"]
    assert max(o["miss_m"] for o in first["outcomes"]) < 0.06


@pytest.mark.slow
@pytest.mark.loops
def test_skim_supervisor_corrects_a_weak_start_from_one_fixed_cell(tmp_path: Path) -> None:
    # every frame fixed, yaw included: in both frames T3 always ends at the same point, so
    # TP-GMM cannot tell which one the bucket is and misses moved buckets
    cfg_path = str(CONFIGS / "skim.toml")
    # recorded in the run (07_improve/initial), not the shipped weak start
    fixed = ["--set", "improve.fixed_bucket_demos=5", "--set", "improve.fixed_layout=true"]
    args = ["--max-rounds", "3", *fixed, "--json"]
    res = CliRunner().invoke(app, ["improve", cfg_path, "--run-dir", str(tmp_path), *args])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    rounds = doc["rounds"]
    first = rounds[0]
    misses = [o for o in first["outcomes"] if not o["success"]]
    # it misses the moved buckets, or its T3 to the old bucket hits the bath wall
    assert len(misses) >= 2 and any(o["failure"].startswith("missed the bucket") for o in misses)
    assert all(o["failure"].startswith(("missed the bucket", "collision")) for o in misses)
    assert len(first["corrections"]) == 2 and first["samples_added"] > 0
    # the supervisor's T2-T3 where it failed teach it: the refitted model (the paper's
    # "new training data added to the previous", retrained) ends over every moved bucket
    assert doc["success"] and len(rounds) >= 2
    assert all(o["miss_m"] < 0.03 for o in rounds[-1]["outcomes"])
    assert rounds[1]["model"] == first["new_model"]
    assert first["parent"] == {"name": "skim-tpgmm-improve", "version": 1, "warm_start": False}
    # every correction is a raw log the pipeline reads: robot until TP1, then the supervisor
    cfg = load_config(CONFIGS / "skim.toml")
    for c in first["corrections"]:
        log = tmp_path / c["episode"]
        run = tmp_path / f"check_{log.stem}"
        ingest(cfg, run, log)
        ep = next((run / "01_ingest").glob("*/annotation.parquet")).parent
        notes = pd.read_parquet(ep / "annotation.parquet")
        parsed = [json.loads(d) for d in notes["data"]]
        modes = [n.get("mode") for n in parsed]
        assert modes[0] == "robot" and "supervisor" in modes
        k = next(i for i, n in enumerate(parsed) if n.get("takeover"))
        t_take = int(notes["t_ns"].iloc[k])
        pose = pd.read_parquet(ep / "ee_pose.parquet")
        at = pose.iloc[int(np.searchsorted(pose["t_ns"].to_numpy(), t_take))]
        # the supervisor's first pose is where the robot handed over (the end of its T1)
        got = np.array([at["pose.position.x"], at["pose.position.y"]])
        want = np.array([c["takeover"]["x"], c["takeover"]["y"]])
        assert np.linalg.norm(got - want) < 0.02
