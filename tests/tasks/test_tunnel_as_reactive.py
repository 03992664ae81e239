"""The tunnel driven by the reactive family: its sonar ring, its policy, in PyBullet.

The tunnel seed as a config of the family (tests/tasks/tunnel_reactive.py: every value
from configs/tunnel.toml) learns from the tunnel's initial demonstrations and drives
the tunnel's route in the family's PyBullet world with the family's driver - the
simulated sonar hearing the nearest echo in each transducer's cone, from the
transducer's place on the body - and the route is the one the demonstrations drove.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from lfdpipe.config import load_config
from lfdpipe.stages.extract import extract
from lfdpipe.stages.fit import fit
from lfdpipe.stages.ingest import ingest
from lfdpipe.stages.reproduce import reproduce
from lfdpipe.stages.segment import segment
from lfdpipe.tasks.reactive.config import ReactiveConfig
from tests.conftest import CONFIGS
from tests.tasks.tunnel_reactive import DEMONSTRATED_ROUTE, tunnel_as_reactive

INITIAL = CONFIGS.parent / "datasets" / "tunnel" / "initial"


def _runs(rollouts: pd.DataFrame) -> dict[str, list[str]]:
    """Each run's actions, one entry per stretch of one action."""
    out = {}
    for name, g in rollouts[rollouts["mode"] == "autonomous"].groupby("scenario"):
        a = g["action"]
        out[str(name)] = list(a[a != a.shift()])
    return out


@pytest.mark.slow
def test_the_family_drives_the_tunnels_route_in_pybullet(tmp_path: Path) -> None:
    cfg = load_config(tunnel_as_reactive(tmp_path, INITIAL, starts=3))
    assert isinstance(cfg, ReactiveConfig)
    run = tmp_path / "run"
    for stage in (ingest, extract, segment, fit, reproduce):
        stage(cfg, run)
    m = json.loads((run / "05_reproduce" / "metrics.json").read_text())
    auto = m["summary"]["training_autonomous"]
    assert (auto["scenes"], auto["successes"], auto["collisions"]) == (3, 3, 0)
    # measured 107.1 s a route; the demonstrations, scored by the same rules: 104.2 s
    assert 95.0 < auto["time_s_mean"] < 120.0
    rollouts = pd.read_parquet(run / "05_reproduce" / "rollouts.parquet")
    assert _runs(rollouts) == {f"start_{i:02d}": DEMONSTRATED_ROUTE for i in range(3)}
    # the stop is made before the muck pile (face at y = 16 m), as the operator stopped
    # 1.3-1.7 m from it, front to face: well inside the tunnel's stop zone (3.5 m)
    auto_rows = rollouts[rollouts["mode"] == "autonomous"]
    stops = auto_rows[auto_rows["action"] == "stop"].groupby("scenario")["y"].max()
    half_length = 0.455 / 2
    gaps = 16.0 - (stops + half_length)
    assert gaps.between(0.8, 2.5).all(), gaps.to_dict()


@pytest.mark.slow
def test_without_the_flag_the_family_cannot_tell_the_dead_ends_apart(tmp_path: Path) -> None:
    """The paper's argument run by the family: the same data and driver, flag = "none"."""
    cfg = load_config(tunnel_as_reactive(tmp_path, INITIAL, starts=2, flag="none"))
    run = tmp_path / "run"
    for stage in (ingest, extract, segment, fit, reproduce):
        stage(cfg, run)
    m = json.loads((run / "05_reproduce" / "metrics.json").read_text())
    assert m["summary"]["training_autonomous"]["successes"] == 0
    # it drives round by the waypoints, but never stops to inspect the muck pile: the
    # dead end looks like the junction (measured: 2 of 2 rounds, no stop)
    auto = [r for r in m["scenarios"] if r["mode"] == "autonomous"]
    assert {r["status"] for r in auto} <= {"off_route", "timeout", "collision"}
    off = [r for r in auto if r["status"] == "off_route"]
    assert all(r["failure"].startswith("off the route: ") for r in off)
    rollouts = pd.read_parquet(run / "05_reproduce" / "rollouts.parquet")
    assert all(r != DEMONSTRATED_ROUTE for r in _runs(rollouts).values())
