"""Demonstrators of the reactive family: one object records demonstrations and supervises.

``[operator] kind`` picks a registered demonstrator and with it the section's keys: the
family's wall follower (configs/corridor.toml) or the tunnel's route operator
(lfdpipe/tasks/tunnel/demonstrator.py). ``lfd synth`` records with it, in the sensor's
own message layout, and ``lfd improve``'s supervisor watches and takes over with it
(lfdpipe/tasks/reactive/watch.py).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from typer.testing import CliRunner

from lfdpipe.cli import app
from lfdpipe.errors import ConfigError
from lfdpipe.schemas import read_table
from lfdpipe.stages.extract import extract
from lfdpipe.stages.ingest import ingest
from lfdpipe.stages.segment import segment
from lfdpipe.tasks import load_config
from lfdpipe.tasks.reactive.config import ReactiveConfig, ReactiveOperator, sensor_kind
from lfdpipe.tasks.reactive.synth import record_reactive_demo
from lfdpipe.tasks.reactive.watch import Disagreement, takeover_time
from lfdpipe.tasks.tunnel.demonstrator import TunnelRouteOperator
from tests.conftest import CONFIGS
from tests.tasks.tunnel_reactive import DEMONSTRATED_ROUTE, tunnel_as_reactive

INITIAL = CONFIGS.parent / "datasets" / "tunnel" / "initial"


def _messages(path: Path, topic: str) -> list[tuple[str, object]]:
    """Every message of ``topic`` in an MCAP log: its schema name and the decoded message."""
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [
            (schema.name if schema else "", decoded)
            for schema, _, _, decoded in reader.iter_decoded_messages(topics=[topic])
        ]


def test_the_operator_kind_picks_the_sections_keys(tmp_path: Path) -> None:
    corridor = load_config(CONFIGS / "corridor.toml")
    assert isinstance(corridor, ReactiveConfig)
    assert type(corridor.operator) is ReactiveOperator
    assert corridor.operator.kind == "wall_follower"
    cfg = load_config(CONFIGS / "tunnel.toml")
    assert isinstance(cfg, ReactiveConfig)
    op = cfg.operator
    assert isinstance(op, TunnelRouteOperator)  # the route operator's keys, the paper's values
    assert (op.stop_duration_s, op.reaction_delay_s) == ((9.5, 10.5), (0.2, 0.8))
    assert (op.forward_speed_mps, op.turn_rate_dps) == (1.5, 7.0)


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (
            'kind = "tunnel_route"', 'kind = "joystick"',
            "key 'operator.kind': kind 'joystick' is not a registered demonstrator "
            "(wall_follower, tunnel_route)",
        ),
        (
            'kind = "tunnel_route"', 'kind = "tunnel_route"\nband_m = 0.1',
            "unknown key 'operator.band_m'",
        ),
        (
            'kind = "tunnel_route"', "kind = 3",
            "key 'operator.kind': expected a demonstrator's name",
        ),
    ],
)  # fmt: skip
def test_an_unknown_demonstrator_or_another_ones_key_is_one_line(
    tmp_path: Path, old: str, new: str, message: str
) -> None:
    good = tunnel_as_reactive(tmp_path, INITIAL)
    bad = tmp_path / "bad.toml"
    bad.write_text(good.read_text().replace(old, new))
    with pytest.raises(ConfigError) as err:
        load_config(bad)
    assert message in str(err.value) and "\n" not in str(err.value)
    assert str(err.value).startswith(str(bad))


def test_the_tunnel_route_operator_records_the_route_as_a_rosaria_log(tmp_path: Path) -> None:
    """The family's synth with the tunnel's operator writes sonar the family reads back."""
    cfg = load_config(tunnel_as_reactive(tmp_path, tmp_path / "logs", simulator="world2d"))
    assert isinstance(cfg, ReactiveConfig)
    (tmp_path / "logs").mkdir()
    log = tmp_path / "logs" / "run_000.mcap"
    stats = record_reactive_demo(cfg, 3, 0, log)
    assert stats.collisions == 0 and stats.lap
    # a loop of the route at the paper's speeds, the last U-turn at the start wall
    # included: about 130 s (the shipped logs: 125-136 s)
    assert 115.0 < stats.duration_s < 150.0
    sonar = _messages(log, "/RosAria/sonar")
    assert sonar and sonar[0][0] == "sensor_msgs/msg/PointCloud"
    assert stats.messages["/RosAria/sonar"] == len(sonar)
    run = tmp_path / "run"
    for stage in (ingest, extract, segment):
        stage(cfg, run)
    feats = read_table(run / "03_segment" / "features.parquet").to_pandas()
    labels = feats["segment"].astype(str).to_numpy()
    stretches = [a for i, a in enumerate(labels) if i == 0 or a != labels[i - 1]]
    assert stretches[: len(DEMONSTRATED_ROUTE)] == DEMONSTRATED_ROUTE
    # the sectors read back what the world2d sonar heard: both side walls 1.5 m off the
    # centre line (less the transducers' offsets) while driving up the main drift
    fwd = feats[(feats["segment"] == "forward") & (feats["odom_x"] < 15.0)]
    assert np.median(fwd["left"] + fwd["right"]) == pytest.approx(3.0 - 2 * 0.136, abs=0.08)


def test_lfd_synth_of_the_tunnel_as_a_family_config_records_the_seeds_logs(
    tmp_path: Path,
) -> None:
    """The tunnel's teleoperator records in its own simulator: the shipped logs, bit for bit."""
    path = tunnel_as_reactive(tmp_path, INITIAL)
    data = CONFIGS.parent / "datasets" / "tunnel"
    res = CliRunner().invoke(app, ["synth", str(path), "--demos", "1", "--update-demos", "1"])
    assert res.exit_code == 0, res.output
    for batch in ("initial", "update"):
        got = (tmp_path / "synth" / batch / "loop_000.mcap").read_bytes()
        assert got == (data / batch / "loop_000.mcap").read_bytes(), batch


def test_a_pointcloud_message_holds_one_point_per_echo_at_its_transducer() -> None:
    cfg = load_config(CONFIGS / "corridor.toml")
    assert isinstance(cfg, ReactiveConfig)
    sensor = dataclasses.replace(
        cfg.sensor, kind="pointcloud", headings_deg=(90.0, 0.0, -90.0),
        positions_m=((0.0, 0.1), (0.2, 0.0), (0.0, -0.1)),
    )  # fmt: skip
    message = sensor_kind("pointcloud").message
    assert message is not None
    typename, msg = message(sensor, np.array([1.0, np.nan, 2.0]), 0.1)
    assert typename == "sensor_msgs/msg/PointCloud"
    pts = [(round(p["x"], 9), round(p["y"], 9)) for p in msg["points"]]  # type: ignore[index]
    assert pts == [(0.0, 1.1), (0.0, -2.1)]
    assert sensor_kind("range").message is None  # a kind that cannot be simulated says so


def _d(start: float, end: float | None, step: int) -> Disagreement:
    return {"start_s": start, "end_s": end, "step": step, "robot": "a", "supervisor": "b"}


def test_the_takeover_is_at_the_first_disagreement_that_matters() -> None:
    ds = [_d(1.0, 1.2, 0), _d(5.0, 8.0, 1), _d(12.0, 12.4, 3), _d(20.0, None, 3)]
    # no stretch known to be wrong: the first lasting after_s
    assert takeover_time(ds, 30.0, None, 0.3, 2.0) == 5.0
    # stretch 3 went wrong: earlier ones matter only when they last late_s
    assert takeover_time(ds, 30.0, 3, 0.3, 2.0) == 5.0
    assert takeover_time(ds, 30.0, 3, 0.3, 4.0) == 12.0
    # one still open at the end lasts to the end of the run
    assert takeover_time(ds[3:], 20.2, 3, 0.3, 2.0) is None
    assert takeover_time(ds[3:], 20.3, 3, 0.3, 2.0) == 20.0
    assert takeover_time([], 30.0, None, 0.3, 2.0) is None


def test_the_corridor_loop_learns_the_lap_from_its_first_corner(corridor_run: Path) -> None:
    """lfd run's supervisor loop: from one demonstration cut after 30 s to every lap."""
    doc = json.loads((corridor_run / "07_improve" / "rounds.json").read_text())
    lc = doc["learning_curve"]
    # measured: 3 of 10 laps in round 1, 10 of 10 in round 2 after two corrections
    assert doc["success"] and lc[-1]["successes"] == lc[-1]["scenes"] == 10
    assert lc[0]["successes"] < 10 and len(lc) <= 5
    first = doc["rounds"][0]
    assert first["parent"]["version"] == 1 and first["new_model"] == lc[1]["model"]
    assert first["samples"] > doc["initial_samples"]
    for c in (c for r in doc["rounds"] for c in r["corrections"] if c.get("episode")):
        log = corridor_run / c["episode"]
        notes = [json.loads(msg.data) for _, msg in _messages(log, "/teleop/annotation")]
        modes = pd.Series([n["mode"] for n in notes])
        # the robot's part, then the demonstrator's from its takeover to the log's end
        take = [i for i, n in enumerate(notes) if n["takeover"]]
        assert len(take) == 1 and (modes[: take[0]] == "robot").all()
        assert (modes[take[0] :] == "supervisor").all()
        assert c["supervised_s"] >= 20.0  # improve.correction_s, to the next action change
    md = (corridor_run / "06_report" / "report.md").read_text()
    curve = " -> ".join(str(r["successes"]) for r in lc)
    row = "| supervisor loop from its weak start: scenes completed per round |"
    assert f"{row} {curve} of 10 |" in md
    assert "## Supervisor loop" in md
