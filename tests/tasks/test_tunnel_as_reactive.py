"""The tunnel driven by the reactive family: its sonar ring, its policy, in PyBullet.

The tunnel seed, a config of the family (configs/tunnel.toml, fewer scenes:
tests/tasks/tunnel_reactive.py), learns from the tunnel's demonstrations and drives
the tunnel's route in the family's PyBullet world with the family's driver - the
simulated sonar hearing the nearest echo in each transducer's cone, from the
transducer's place on the body - and the route is the one the demonstrations drove.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from lfdpipe.errors import ConfigError
from lfdpipe.stages.extract import extract
from lfdpipe.stages.fit import fit
from lfdpipe.stages.ingest import ingest
from lfdpipe.stages.report import report
from lfdpipe.stages.reproduce import reproduce
from lfdpipe.stages.segment import segment
from lfdpipe.tasks import load_config
from lfdpipe.tasks.reactive.config import ReactiveConfig, unseen_scene
from lfdpipe.tasks.reactive.layouts import lay_out
from tests.conftest import CONFIGS
from tests.tasks.tunnel_reactive import DEMONSTRATED_ROUTE, tunnel_as_reactive

TUNNEL = CONFIGS.parent / "datasets" / "tunnel"  # both batches, as configs/tunnel.toml
INITIAL = TUNNEL / "initial"


def _runs(rollouts: pd.DataFrame, mode: str = "autonomous") -> dict[str, list[str]]:
    """Each run's actions, one entry per stretch of one action."""
    out = {}
    for name, g in rollouts[rollouts["mode"] == mode].groupby("scenario"):
        a = g["action"]
        out[str(name)] = list(a[a != a.shift()])
    return out


@pytest.mark.slow
@pytest.mark.long
def test_the_family_drives_the_tunnels_route_in_pybullet(tmp_path: Path) -> None:
    cfg = load_config(
        tunnel_as_reactive(
            tmp_path,
            TUNNEL,
            starts=2,
            unseen=2,
            no_flag=True,
            variants=("paper",),
            comparison_scenes=1,
            sweep={"width_m": [2.5, 3.0, 3.5]},
            sweep_scenes=1,
        )  # fmt: skip
    )
    assert isinstance(cfg, ReactiveConfig)
    run = tmp_path / "run"
    for stage in (ingest, extract, segment, fit, reproduce, report):
        stage(cfg, run)
    # how ambiguous the action is without and with the flag: the family measures on the
    # annotation's truth what the tunnel measures (README: 0.807 and 0.962, 1304 decisions)
    amb = json.loads((run / "02_extract" / "_manifest.json").read_text())["metrics"]["ambiguity"]
    assert amb["samples"] == 1304
    assert (amb["without_flag"]["knn_accuracy"], amb["with_flag"]["knn_accuracy"]) == (
        0.8067,
        0.9624,
    )
    m = json.loads((run / "05_reproduce" / "metrics.json").read_text())
    auto = m["summary"]["training_autonomous"]
    assert (auto["scenes"], auto["successes"], auto["collisions"]) == (2, 2, 0)
    # measured 105.5 s a route; the demonstrations, scored by the same rules: 104.1 s,
    # every one the route up to its return (the logs go on: a U-turn at the start wall)
    assert 95.0 < auto["time_s_mean"] < 120.0
    manual = m["summary"]["training_manual"]
    assert (manual["scenes"], manual["successes"]) == (10, 10)
    # the unseen tunnels: the layout's parameters drawn from their ranges with the seed's
    # seed (the seed task's own reproduce drew these), and driven
    unseen = [r for r in m["scenarios"] if r["kind"] == "generalisation" and "ablation" not in r]
    assert [r["scene"] for r in unseen] == [
        {"main_length_m": 20.8, "branch_length_m": 20.25, "width_m": 3.15},
        {"main_length_m": 25.96, "branch_length_m": 17.67, "width_m": 2.92},
    ]
    assert m["summary"]["generalisation_autonomous"]["successes"] == 2
    rollouts = pd.read_parquet(run / "05_reproduce" / "rollouts.parquet")
    routes = {f"start_{i:02d}": DEMONSTRATED_ROUTE for i in range(2)}
    assert _runs(rollouts) == routes | {
        "unseen_00": DEMONSTRATED_ROUTE,
        "unseen_01": DEMONSTRATED_ROUTE,
    }
    # the paper's argument run by the family: the same data and driver without the flag
    # never stops to inspect the muck pile - the dead end looks like the junction (the
    # comparisons drive the first start and unseen tunnel: reproduce.comparison_scenes)
    for kind, n in (("training", 1), ("generalisation", 1)):
        s = m["summary"][f"{kind}_autonomous_no_flag"]
        assert (s["scenes"], s["successes"]) == (n, 0)
    # the paper's own policy (GMR's speeds -> the nearest action, no driver part) fails
    # as the tunnel's driver found (0 of 10, 0 of 4; measured here 0 of 1 and 0 of 1)
    for kind in ("training", "generalisation"):
        paper = m["summary"][f"{kind}_autonomous_paper"]
        assert (paper["scenes"], paper["successes"]) == (1, 0)
    # the comparisons drive the first start pose and unseen tunnel
    driven = {r["name"] for r in m["scenarios"] if r.get("ablation") == "paper"}
    assert driven == {"start_00", "unseen_00"}
    # every training run's mean distance to the nearest demonstrated path (measured 0.05 m)
    assert 0.0 < auto["path_error_m_mean"] < 0.1
    blind = [r for r in m["scenarios"] if r.get("ablation") == "no_flag"]
    assert all(r["failure"].startswith("off the route: ") for r in blind)
    assert all(r != DEMONSTRATED_ROUTE for r in _runs(rollouts, "autonomous_no_flag").values())
    # the band sweep: unseen world 0 again, its width drawn in each band, the rest as drawn
    sweep = m["sweep"]
    assert [(b["parameter"], b["band"], b["scenes"]) for b in sweep] == [
        ("width_m", [2.5, 3.0], 1), ("width_m", [3.0, 3.5], 1),
    ]  # fmt: skip
    assert all(b["successes"] + len(b["failed"]) == 1 for b in sweep)
    # the report says so, from this run's numbers
    md = (run / "06_report" / "report.md").read_text()
    table = md.split("## Unseen worlds per band (reproduce.sweep)")[1].split("## ")[0]
    for b in sweep:
        lo, hi = b["band"]
        assert f"| width_m {lo:g}-{hi:g} | {b['successes']} of 1 | {b['collisions']} |" in table
    assert "| closed loop: unseen worlds of the layout completed | 2 of 2, 0 collisions |" in md
    assert "| closed loop without the context flag: routes completed | 0 of 1, 0 collisions |" in md
    assert "| no_flag | 0 of 1 | 0 of 1 | 0 |" in md
    # the paper's claims beside the numbers; the loop's, which this run did not drive, too
    assert "| 2 of 2, 0 collisions | the kernel applies to similar domains (paper §IV) |" in md
    loop = "| supervisor loop from its weak start: scenes completed per round | not measured |"
    assert loop in md
    # the stop is made before the muck pile (its face at y = the branch's length, 16 m in
    # the training tunnel), as the operator stopped
    # 1.3-1.7 m from it, front to face: well inside the tunnel's stop zone (3.5 m)
    auto_rows = rollouts[rollouts["mode"] == "autonomous"]
    stops = auto_rows[auto_rows["action"] == "stop"].groupby("scenario")["y"].max()
    half_length = 0.455 / 2
    face = pd.Series(
        {r["name"]: r.get("scene", {}).get("branch_length_m", 16.0) for r in m["scenarios"]}
    )
    gaps = face[stops.index] - (stops + half_length)
    assert gaps.between(0.8, 2.5).all(), gaps.to_dict()


def test_the_tunnel_layout_is_the_tunnel_of_the_seed_scene() -> None:
    g = lay_out("tunnel", {"main_length_m": 20.0, "width_m": 3.0})
    # the junction at x = 20, the branch's walls 1.5 m either side of it up to the back
    # wall behind the muck pile (16 + 2.5 m), the main drift's end 3 m past the junction
    assert (18.5, 1.5, 18.5, 18.5) in g.walls and (21.5, 1.5, 21.5, 18.5) in g.walls
    assert (24.5, -1.5, 24.5, 1.5) in g.walls
    assert g.boxes[0] == (20.0, 17.25, 3.0, 2.5)  # the heap: its face at y = 16
    assert g.starts == ((2.5, 0.0, 0.0),)
    assert g.waypoints == ((20.0, 0.0, 1.5), (20.0, 13.5, 2.0))
    with pytest.raises(ValueError, match="has no parameter 'length_m'"):
        lay_out("tunnel", {"length_m": 3.0})
    with pytest.raises(ValueError, match="width_m 1: a drift narrower than 1.2 m"):
        lay_out("tunnel", {"width_m": 1.0})
    with pytest.raises(ValueError, match="'maze' is not a registered scene layout"):
        lay_out("maze", {})


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        ('walls = [[0, 0, 1, 0]]\nlayout = "tunnel"', "builds the walls, boxes and waypoints"),
        ('layout = "tunnel"\nlayout_params = { width_m = 0.5 }', "a drift narrower than"),
        ("layout_params = { width_m = 3.0 }", "layout_params without a layout"),
    ],
)
def test_a_layout_is_checked_at_load(tmp_path: Path, edit: str, message: str) -> None:
    text = tunnel_as_reactive(tmp_path, INITIAL).read_text()
    head, _, rest = text.partition("[scene]\n")
    rest = "\n".join(line for line in rest.splitlines() if not line.startswith("layout"))
    bad = tmp_path / "bad.toml"
    bad.write_text(f"{head}[scene]\n{edit}\n{rest}\n")
    with pytest.raises(ConfigError, match=message):
        load_config(bad)


def test_actions_from_gmr_need_the_speeds_gmr(tmp_path: Path) -> None:
    text = tunnel_as_reactive(tmp_path, INITIAL).read_text()
    bad = tmp_path / "bad.toml"
    for edit, key in (
        ("route = [", "reproduce.choose"),
        ("variants = []", "reproduce.variants"),
    ):
        changed = text.replace("speeds_gmr = true", "speeds_gmr = false")
        if key == "reproduce.choose":
            changed = changed.replace(edit, 'choose = "gmr"\n' + edit, 1)
        else:
            changed = changed.replace(edit, 'variants = ["paper"]')
        bad.write_text(changed)
        with pytest.raises(ConfigError, match=rf"{key}.*fit.speeds_gmr = true"):
            load_config(bad)


def test_unseen_worlds_need_a_layout_and_ranges_that_build(tmp_path: Path) -> None:
    text = tunnel_as_reactive(tmp_path, INITIAL, unseen=3).read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("width_m = [2.5, 3.5]", "width_m = [0.5, 0.9]"))
    with pytest.raises(ConfigError, match=r"reproduce.unseen_ranges.*unseen world 0: width_m"):
        load_config(bad)
    bad.write_text(text.replace('layout = "tunnel"', 'layout = ""').replace("layout_params", "#"))
    with pytest.raises(ConfigError, match="unseen worlds are drawn from a layout"):
        load_config(bad)


def test_a_band_of_the_sweep_is_the_unseen_world_with_one_parameter_narrowed(
    tmp_path: Path,
) -> None:
    cfg = load_config(tunnel_as_reactive(tmp_path, INITIAL, unseen=4))
    assert isinstance(cfg, ReactiveConfig)
    for k in range(4):
        world = unseen_scene(cfg, k).layout_params
        narrow = unseen_scene(cfg, k, {"width_m": (2.5, 2.75)}).layout_params
        # the same lengths (the draws keep their order), the width within the band
        assert {n: narrow[n] for n in ("main_length_m", "branch_length_m")} == {
            n: world[n] for n in ("main_length_m", "branch_length_m")
        }
        assert 2.5 <= narrow["width_m"] <= 2.75
    # a parameter the unseen worlds do not draw is drawn after the others
    stub = unseen_scene(cfg, 0, {"stub_length_m": (1.0, 2.0)}).layout_params
    assert 1.0 <= stub["stub_length_m"] <= 2.0
    assert stub["width_m"] == unseen_scene(cfg, 0).layout_params["width_m"]


@pytest.mark.parametrize(
    ("sets", "message"),
    [
        (["reproduce.sweep_scenes=2"], r"sweep_scenes': sweeps bands of a layout parameter"),
        (["reproduce.sweep={width_m=[3.0, 2.5]}", "reproduce.sweep_scenes=2"],
         r"sweep\.width_m': \[3\.0, 2\.5\]: expected 2-21 band edges, increasing"),
        (["reproduce.sweep={length_m=[3.0, 3.5]}", "reproduce.sweep_scenes=2"],
         r"sweep\.length_m': is no parameter of layout 'tunnel' \(main_length_m, "),
        (["reproduce.sweep={width_m=[0.5, 1.0]}", "reproduce.sweep_scenes=2"],
         r"sweep\.width_m': band \[0\.5, 1\], world 0: width_m 0\.\d+: a drift narrower"),
    ],
)  # fmt: skip
def test_a_sweep_is_checked_at_load(sets: list[str], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_config(CONFIGS / "tunnel.toml", sets)
    full = load_config(CONFIGS / "tunnel.toml", evaluate="full")
    assert isinstance(full, ReactiveConfig)
    assert (full.reproduce.sweep_scenes, full.reproduce.sweep) == (
        24, {"width_m": (2.5, 2.75, 3.0, 3.25, 3.5)},
    )  # fmt: skip
