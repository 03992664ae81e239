"""The reactive family: a robot from a config file, on the corridor sample and as a CSV.

Checks the issue's acceptance numbers on the shipped corridor example (policy against
its baselines in the same run, laps in closed loop), the CSV path to the end, and one
clean error for each kind of bad input.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from lfdpipe.cli import app
from lfdpipe.errors import ConfigError
from lfdpipe.io.artefacts import load_model
from lfdpipe.io.ros2write import Ros2McapWriter
from lfdpipe.io.signals import _plugin_flattener
from lfdpipe.schemas import read_table
from lfdpipe.stages.extract import extract
from lfdpipe.stages.ingest import ingest
from lfdpipe.tasks import load_config
from lfdpipe.tasks.reactive.config import sensor_kind
from lfdpipe.tasks.reactive.fit import fit_reactive
from lfdpipe.tasks.reactive.policy import predict_actions
from tests.conftest import CONFIGS, copy_run

VOCAB = ["forward", "veer_right", "veer_left", "turn_left"]


def _metrics(run: Path) -> dict:
    return json.loads((run / "05_reproduce" / "metrics.json").read_text())


@pytest.mark.slow
def test_corridor_policy_matches_its_baselines_and_drives_the_loop(corridor_run: Path) -> None:
    m = _metrics(corridor_run)
    ev = m["evaluation"]
    assert ev["folds"] == 8 and ev["samples"] > 2000
    ours, knn, rf = (ev[k]["accuracy"] for k in ("policy", "knn", "random_forest"))
    # the bar: at least the k-NN baseline's, within 0.02 of RandomForest's
    assert ours >= knn and ours >= rf - 0.02, (ours, knn, rf)
    conf = np.array(ev["policy"]["confusion"])
    assert conf.shape == (4, 4) and conf.sum() == ev["samples"]
    assert math.isclose(np.trace(conf) / conf.sum(), ours, abs_tol=1e-4)
    # two turn rates in the same direction are kept apart: each is recalled on its own
    assert ev["policy"]["per_action"]["veer_left"]["recall"] > 0.5
    assert ev["policy"]["per_action"]["turn_left"]["recall"] > 0.5
    auto = m["summary"]["training_autonomous"]
    assert auto["scenes"] == 10 and auto["success_rate"] >= 0.9 and auto["collisions"] == 0
    assert m["summary"]["training_manual"]["success_rate"] == 1.0  # the demonstrations' laps
    runs = [r for r in m["scenarios"] if r["mode"] == "autonomous"]
    assert all(r["waypoints_passed"] >= 4 for r in runs if r["success"])
    report = (corridor_run / "06_report" / "report.md").read_text()
    assert f"{ours:.3f} vs {knn:.3f} vs {rf:.3f}" in report
    for fig in ("evaluation.png", "closed_loop.png", "features_by_action.png"):
        assert (corridor_run / "06_report" / "figures" / fig).stat().st_size > 0


@pytest.mark.slow
def test_the_corridor_drives_in_pybullet_as_in_the_2d_world(
    corridor_run: Path, tmp_path: Path, runner: CliRunner
) -> None:
    """[scene] simulator = "pybullet": the same policy, the same laps, in real PyBullet."""
    run = copy_run(corridor_run, tmp_path / "run")
    cfg = str(CONFIGS / "corridor.toml")
    res = runner.invoke(
        app, ["reproduce", cfg, "--run-dir", str(run), "--set", 'scene.simulator="pybullet"']
    )
    assert res.exit_code == 0, res.output
    ours, theirs = _metrics(run), _metrics(corridor_run)
    assert ours["evaluation"] == theirs["evaluation"]  # no simulator in the held-out decisions
    auto = ours["summary"]["training_autonomous"]
    assert auto["successes"] == 10 and auto["collisions"] == 0
    base = theirs["summary"]["training_autonomous"]
    assert auto["time_s_mean"] == pytest.approx(base["time_s_mean"], rel=0.03)
    laps = [r for r in ours["scenarios"] if r["mode"] == "autonomous"]
    same = [r for r in theirs["scenarios"] if r["mode"] == "autonomous"]
    # the walls a beam meets a face 0.05 mm early: most laps are decision for decision the same
    assert sum(a["time_s"] == b["time_s"] for a, b in zip(laps, same, strict=True)) >= 6
    # the logged demonstrations, scored by the same rules in PyBullet's geometry
    manual = ours["summary"]["training_manual"]
    assert manual["successes"] == 8 and manual["collisions"] == 0
    assert manual["min_clearance_m"] == pytest.approx(
        theirs["summary"]["training_manual"]["min_clearance_m"], abs=1e-3
    )


def _csv_config(tmp: Path, data: Path, extra: str = "") -> Path:
    cfg = tmp / "mine.toml"
    cfg.write_text(
        f"""task = "reactive"
run_dir = "{tmp / "run"}"
[sensor]
kind = "table"
columns = ["front", "right"]
headings_deg = [0.0, -90.0]
max_range_m = 8.0
[actions]
source = "labels"
signal = "action"
vocabulary = {json.dumps(VOCAB)}
[ingest]
input = "{data}"
required = ["table", "action"]
[ingest.csv]
time = "time"
[ingest.csv.signals]
front = "front"
right = "right"
[ingest.csv.labels]
action = "action"
[extract]
rate_hz = 5.0
window = 1
max_gap_s = 1.0
[extract.sectors.front]
heading_deg = [-5.0, 5.0]
[extract.sectors.right]
heading_deg = [-95.0, -85.0]
[fit]
name = "mine"
reg_covar = 1e-4
{extra}"""
    )
    return cfg


def _write_csvs(corridor_run: Path, out: Path) -> int:
    feats = read_table(corridor_run / "03_segment" / "features.parquet").to_pandas()
    out.mkdir()
    for ei, g in feats.groupby("episode_index"):
        pd.DataFrame(
            {
                "time": g["timestamp"],
                "front": g["front"],
                "right": g["right"],
                "action": g["segment"],
            }
        ).to_csv(out / f"episode_{ei}.csv", index=False)
    return int(feats["episode_index"].nunique())


@pytest.mark.slow
def test_a_csv_of_sector_distances_and_labels_runs_to_a_report(
    corridor_run: Path, tmp_path: Path, runner: CliRunner
) -> None:
    n = _write_csvs(corridor_run, tmp_path / "csv")
    cfg = _csv_config(tmp_path, tmp_path / "csv")
    res = runner.invoke(app, ["run", str(cfg), "--json"])
    assert res.exit_code == 0, res.output
    stages = {s["stage"]: s["ran"] for s in json.loads(res.stdout)["stages"]}
    assert stages == dict.fromkeys(
        ("ingest", "extract", "segment", "fit", "reproduce", "report"), True
    )
    run = tmp_path / "run"
    assert (run / "models" / "mine" / "v0001" / "model.npz").exists()
    mine, theirs = _metrics(run)["evaluation"], _metrics(corridor_run)["evaluation"]
    # the same features and labels through a table: the same held-out decisions
    assert mine["folds"] == n and mine["samples"] == theirs["samples"]
    assert mine["policy"]["confusion"] == theirs["policy"]["confusion"]
    assert mine["knn"]["accuracy"] == theirs["knn"]["accuracy"]
    assert "scenarios" not in _metrics(run)  # no scene given: no closed loop
    report = json.loads((run / "06_report" / "metrics.json").read_text())
    assert any("leave-one-episode-out" in r["quantity"] for r in report["headline"])


def test_a_label_outside_the_vocabulary_is_one_line_naming_file_and_label(
    tmp_path: Path, runner: CliRunner
) -> None:
    data = tmp_path / "csv"
    data.mkdir()
    t = np.arange(20) * 0.2
    acts = ["forward"] * 10 + ["jump"] + ["forward"] * 9
    pd.DataFrame({"time": t, "front": 3.0, "right": 0.8, "action": acts}).to_csv(
        data / "a.csv", index=False
    )
    cfg = _csv_config(tmp_path, data)
    res = runner.invoke(app, ["run", str(cfg)])
    assert res.exit_code == 1
    *progress, line = res.stderr.strip().splitlines()
    # outside a terminal lfd run says which stage starts; the error is one line after it
    assert [re.sub(r"\(at \d+ s\)", "", p) for p in progress] == [
        "mine: ingest ... ",
        "mine: ingest 1/1 logs ",
        "mine: extract ... ",
        "mine: extract 1/1 episodes ",  # worked through; its error follows
    ]
    assert "Traceback" not in res.stderr and line.startswith("lfd: error: ")
    assert str(data / "a.csv") in line and "'jump'" in line and "vocabulary" in line
    assert not (tmp_path / "run" / "02_extract").exists()


@pytest.mark.slow
def test_a_scan_of_another_beam_count_is_refused_naming_both(
    corridor_run: Path, tmp_path: Path, runner: CliRunner
) -> None:
    run = copy_run(corridor_run, tmp_path / "run")
    args = ["extract", str(CONFIGS / "corridor.toml"), "--run-dir", str(run)]
    res = runner.invoke(
        app,
        [
            *args,
            "--set",
            "sensor.beams=181",
            "--set",
            "sensor.angle_min_deg=-90",
            "--set",
            "sensor.angle_max_deg=90",
        ],
    )
    assert res.exit_code == 1
    line = res.stderr.strip()
    assert "\n" not in line and "run_000.mcap" in line
    assert "has 121 beams from -120.0 to 120.0 deg" in line and "expects 181 beams from -90" in line
    # the earlier extract output is intact
    assert read_table(run / "02_extract" / "features.parquet").num_rows > 0


def test_a_sector_without_beams_and_a_vocabulary_less_labels_source_are_config_errors(
    tmp_path: Path,
) -> None:
    cfg = _csv_config(tmp_path, tmp_path)
    text = cfg.read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(
        text.replace('vocabulary = ["forward"', 'xvocabulary = ["forward"').replace(
            "xvocabulary", "# "
        )
    )
    with pytest.raises(ConfigError, match=r"\[actions\] source 'labels' needs a vocabulary"):
        load_config(bad)
    bad.write_text(text.replace('columns = ["front", "right"]', 'columns = ["front"]'))
    with pytest.raises(ConfigError, match="columns expected 2 entries"):
        load_config(bad)


def test_cutting_the_command_stream_is_checked_against_the_actions() -> None:
    corridor = CONFIGS / "corridor.toml"  # actions from labels, vocabulary without u_turn
    with pytest.raises(ConfigError, match=r"segment\.method.*needs actions\.source = 'commands'"):
        load_config(corridor, ["segment.method='commands'"])
    with pytest.raises(ConfigError, match=r"segment\.uturn_deg.*only segment\.method = 'commands'"):
        load_config(corridor, ["segment.uturn_deg=135"])
    sets = ["segment.method='commands'", "actions.source='commands'", "segment.uturn_deg=135"]
    with pytest.raises(ConfigError, match=r"segment\.uturn_deg.*'u_turn', which is not in"):
        load_config(corridor, sets)
    cfg = load_config(corridor, sets[:2])
    assert cfg.segment.method == "commands" and cfg.segment.uturn_deg == 0


def test_the_width_between_walls_needs_a_left_and_a_right_sector() -> None:
    corridor = CONFIGS / "corridor.toml"
    with pytest.raises(ConfigError, match=r"fit\.width_sectors.*expected two sectors"):
        load_config(corridor, ["fit.width_sectors=['front']"])
    with pytest.raises(ConfigError, match=r"fit\.width_sectors.*'wall' is not a sector"):
        load_config(corridor, ["fit.width_sectors=['front', 'wall']"])


def test_an_update_warm_starts_every_action_from_its_parent(corridor_run: Path) -> None:
    """fit --update keeps each action's components (refines them where the new data is)."""
    cfg = load_config(CONFIGS / "corridor.toml")
    arrays, meta = load_model(corridor_run / "models", cfg.fit.name)
    feats = read_table(corridor_run / "03_segment" / "features.parquet").to_pandas()
    segs = read_table(corridor_run / "03_segment" / "segments.parquet").to_pandas()
    few = feats[feats["episode_index"] < 2].reset_index(drop=True)
    one = load_config(CONFIGS / "corridor.toml", ["fit.k_max=1"])
    _, cold = fit_reactive(one, few, segs, None)
    assert set(cold["components_per_action"].values()) == {1}
    new, warm = fit_reactive(one, few, segs, {"arrays": arrays, "meta": meta})
    assert warm["components_per_action"] == meta["components_per_action"]
    assert max(meta["components_per_action"].values()) > 1
    assert new["means"].shape == arrays["means"].shape
    np.testing.assert_array_equal(new["component_action"], arrays["component_action"])
    # a parent over other inputs is no warm start
    other = dict(meta, inputs=["front"])
    _, again = fit_reactive(one, few, segs, {"arrays": arrays, "meta": other})
    assert again["components_per_action"] == cold["components_per_action"]


def _range_log(path: Path, headings: list[float]) -> None:
    """A real MCAP with one sensor_msgs/Range topic per transducer and a label topic."""
    with Ros2McapWriter(path) as w:
        for k in range(30):
            t = 1_000_000_000 + k * 100_000_000
            stamp = {"sec": t // 10**9, "nanosec": t % 10**9}
            for i, _ in enumerate(headings):
                r = 1.0 + 0.1 * i + 0.01 * k if i != 2 else math.inf  # transducer 2: no echo
                msg = {"header": {"stamp": stamp, "frame_id": f"sonar_{i}"}, "range": r,
                       "min_range": 0.05, "max_range": 4.0, "field_of_view": 0.3}  # fmt: skip
                w.write(f"/range/{i}", "sensor_msgs/msg/Range", msg, t)
            w.write("/label", "std_msgs/msg/String", {"data": "go" if k < 15 else "stop"}, t)


def _range_config(home: Path, sensor: str, topics: str, right: str) -> Path:
    """A config of :func:`_range_log`'s readings: ``sensor``'s keys, two sectors."""
    cfg = home / "r.toml"
    cfg.write_text(
        f"""task = "reactive"
run_dir = "{home / "run"}"
[sensor]
{sensor}
headings_deg = [30.0, 0.0, -30.0]
max_range_m = 4.0
[actions]
signal = "label"
vocabulary = ["go", "stop"]
[ingest]
input = "{home / "data"}"
[ingest.topics]
{topics}
label = "/label"
[extract]
rate_hz = 2.0
window = 2
[extract.sectors.ahead]
heading_deg = [-40.0, 40.0]
reducer = "mean"
[extract.sectors.right]
heading_deg = [-40.0, -20.0]
{right}
"""
    )
    return cfg


_RANGE_TOPICS = "\n".join(f'r{i} = "/range/{i}"' for i in range(3))


def test_range_topics_one_per_transducer_become_sectors(tmp_path: Path) -> None:
    heads = [30.0, 0.0, -30.0]
    (tmp_path / "data").mkdir()
    _range_log(tmp_path / "data" / "ep.mcap", heads)
    sensor = 'kind = "range"\nsignals = ["r0", "r1", "r2"]'
    cfg = _range_config(
        tmp_path, sensor, _RANGE_TOPICS, 'reducer = "percentile"\npercentile = 50.0'
    )
    c = load_config(cfg)
    ingest(c, tmp_path / "run")
    extract(c, tmp_path / "run")
    f = read_table(tmp_path / "run" / "02_extract" / "features.parquet").to_pandas()
    # decision j at scan 1 + 5 j: mean of scans k-1, k per transducer; no echo: max range
    k = 1 + 5 * np.arange(len(f))
    r0, r1 = 1.0 + 0.01 * (k - 0.5), 1.1 + 0.01 * (k - 0.5)
    np.testing.assert_allclose(f["ahead"], (r0 + r1 + 4.0) / 3, atol=1e-9)
    np.testing.assert_allclose(f["right"], 4.0, atol=1e-9)
    assert list(f["action"]) == ["go"] * 3 + ["stop"] * 3


@pytest.mark.slow
def test_lfd_init_writes_a_starter_config_that_runs(tmp_path: Path, runner: CliRunner) -> None:
    logs = sorted((CONFIGS.parent / "datasets" / "corridor" / "initial").glob("*.mcap"))[:2]
    data = tmp_path / "logs"
    data.mkdir()
    for p in logs:
        (data / p.name).symlink_to(p)
    out = tmp_path / "mine.toml"
    res = runner.invoke(app, ["init", str(data / logs[0].name), "--out", str(out)])
    assert res.exit_code == 0, res.output
    cfg = load_config(out)
    assert cfg.task == "reactive" and cfg.sensor.kind == "laserscan"
    assert (cfg.sensor.beams, cfg.sensor.angle_min_deg, cfg.sensor.angle_max_deg) == (
        121,
        -120,
        120,
    )
    assert set(cfg.actions.vocabulary) == set(VOCAB) and cfg.actions.signal == "action"
    assert cfg.ingest.topics == {
        "scan": "/scan", "action": "/teleop/action", "cmd_vel": "/cmd_vel", "pose": "/odom"
    }  # fmt: skip
    assert cfg.ingest.input == data and list(cfg.extract.sectors) == ["front", "left", "right"]
    assert cfg.fit.select and cfg.fit.select_window == (1, 2, 3, 5)
    res = runner.invoke(app, ["run", str(out), "--json"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "runs" / "mine" / "06_report" / "report.md").exists()
    assert _metrics(tmp_path / "runs" / "mine")["evaluation"]["folds"] == 2
    # never overwritten
    res = runner.invoke(app, ["init", str(data / logs[0].name), "--out", str(out)])
    assert res.exit_code == 1 and "never overwrites" in res.stderr


def test_lfd_init_from_a_csv_and_from_a_log_without_a_range_sensor(
    tmp_path: Path, runner: CliRunner
) -> None:
    t = np.arange(50) * 0.1
    pd.DataFrame(
        {"time": t, "d_left": 2.0, "d_front": 3.0 - t / 10, "act": ["go"] * 25 + ["stop"] * 25}
    ).to_csv(tmp_path / "a.csv", index=False)
    out = tmp_path / "csv.toml"
    res = runner.invoke(app, ["init", str(tmp_path / "a.csv"), "--out", str(out)])
    assert res.exit_code == 0, res.output
    cfg = load_config(out)
    assert cfg.sensor.kind == "table" and cfg.sensor.columns == ("d_left", "d_front")
    assert cfg.ingest.csv.labels == {"action": "act"} and cfg.actions.vocabulary == ("go", "stop")
    # a sector per distance column, named after it; decisions at the table's 10 Hz
    assert list(cfg.extract.sectors) == ["d_left", "d_front"]
    assert (cfg.extract.rate_hz, cfg.extract.window) == (10.0, 1)
    skim = sorted((CONFIGS.parent / "datasets" / "skim" / "initial").glob("*.mcap"))[0]
    res = runner.invoke(app, ["init", str(skim), "--out", str(tmp_path / "s.toml")])
    assert res.exit_code == 1 and not (tmp_path / "s.toml").exists()
    line = res.stderr.strip()
    assert "\n" not in line and str(skim) in line and "no range sensor topic" in line


def _range_table(case: str) -> pd.DataFrame:
    """40 s of a two-column range table at 5 Hz, damaged as ``case`` says."""
    rng = np.random.default_rng(0)
    n = 200
    df = pd.DataFrame({
        "time": np.arange(n) * 0.2,
        "front": (3.0 + rng.normal(0, 0.1, n)).astype(object),
        "right": 0.8 + rng.normal(0, 0.05, n),
        "action": (["forward"] * 50 + ["veer_right"] * 50) * 2,
    })  # fmt: skip
    if case == "negative":
        df.loc[100:129, "right"] = -1.0
    elif case == "inf":
        df.loc[10:14, "front"] = np.inf
    elif case == "huge":
        df.loc[20:24, "front"] = 1e308
    elif case == "text":
        df.loc[7, "front"] = "abc"
    elif case == "dead":
        df["front"] = 0.0
    elif case == "stuck":
        df["right"] = 8.0  # the range limit, the whole file
    elif case == "empty label":
        df.loc[5, "action"] = None
    elif case == "header only":
        df = df.iloc[:0]
    elif case == "swapped":
        df.loc[[40, 41], "time"] = df.loc[[41, 40], "time"].to_numpy()
    elif case == "repeated time":  # 50 rows again at their times, other distances and label
        again = df.iloc[60:110].copy()
        again["right"] += 0.5
        again["action"] = "veer_left"
        df = pd.concat([df.iloc[:110], again, df.iloc[110:]]).sort_values("time", kind="stable")
    elif case == "the same row twice":
        df = pd.concat([df.iloc[:30], df.iloc[29:]])
    return df


#: what each damaged table gives: a warning after "mine: warning: extract: episode e0: ",
#: or the error line's text
_WARNED = "warning: extract: episode e0: "


@pytest.mark.parametrize(
    ("case", "outcome"),
    [
        ("negative", _WARNED + "column 'right': 30 negative readings read as no echo"),
        ("inf", _WARNED + "column 'front': 5 non-finite readings read as no echo"),
        ("huge", _WARNED + "column 'front': 5 beyond-limit readings read as no echo"),
        ("text", "e0.csv: row 9: column 'front' expected a number, got 'abc'"),
        ("dead", "e0.csv: column 'front': no valid reading in 100% of 200 scans"),
        ("stuck", "e0.csv: column 'right': the same reading for 39.8 s (extract.max_constant_s"),
        ("empty label", "e0.csv: signal action, message 5 (t = 1.00 s): action '' is not in"),
        ("header only", "e0.csv: the table has no rows (a header only, or an empty file)"),
        ("swapped", "e0.csv: row 43: time 8.000000 s is before row 42's 8.200000 s"),
        ("repeated time", "e0.csv: rows 62 and 63 share the time 12.000000 s with other values"),
    ],
)
def test_every_bad_cell_of_a_range_table_is_counted_or_refused(
    case: str, outcome: str, tmp_path: Path, runner: CliRunner
) -> None:
    data = tmp_path / "csv"
    data.mkdir()
    _range_table(case).to_csv(data / "e0.csv", index=False)
    _range_table("good").to_csv(data / "e1.csv", index=False)
    cfg = _csv_config(tmp_path, data)
    res = runner.invoke(app, ["run", str(cfg), "--json"])
    run = tmp_path / "run"
    if outcome.startswith(_WARNED):
        assert res.exit_code == 0, res.output
        assert f"mine: {outcome}" in res.stderr.splitlines()
        readings = json.loads((run / "02_extract" / "_manifest.json").read_text())["metrics"]
        counts = readings["episodes"]["e0"]["readings"]
        assert sum(counts.values()) == int(outcome.split(": ")[-1].split()[0])
        assert readings["episodes"]["e1"]["readings"] == dict.fromkeys(counts, 0)
        # the same data, refused when the config says so
        strict = ["--set", 'extract.invalid_readings="refuse"']
        res = runner.invoke(app, ["run", str(cfg), *strict, "--run-dir", str(tmp_path / "r2")])
        assert res.exit_code == 1 and "(extract.invalid_readings = refuse)" in res.stderr
    else:
        assert res.exit_code == 1
        line = res.stderr.strip().splitlines()[-1]
        assert line.startswith("lfd: error: ") and outcome in line, line
        assert "Error" not in line.split("lfd: error: ")[1]  # no Python exception named
        assert not (run / "models").exists()  # never a model fitted on it


def test_a_starter_written_among_its_logs_runs_beside_them(
    tmp_path: Path, runner: CliRunner
) -> None:
    log = sorted((CONFIGS.parent / "datasets" / "corridor" / "initial").glob("*.mcap"))[0]
    data = tmp_path / "logs"
    data.mkdir()
    (data / log.name).symlink_to(log)
    out = data / "mine.toml"  # in the logs' own folder: runs/ there would be read as logs
    res = runner.invoke(app, ["init", str(data / log.name), "--out", str(out)])
    assert res.exit_code == 0, res.output
    cfg = load_config(out)
    assert cfg.ingest.input == data and cfg.run_dir == tmp_path / "runs" / "mine"


def test_the_same_row_twice_is_read_as_it_is(tmp_path: Path, runner: CliRunner) -> None:
    data = tmp_path / "csv"
    data.mkdir()
    _range_table("the same row twice").to_csv(data / "e0.csv", index=False)
    _range_table("good").to_csv(data / "e1.csv", index=False)
    res = runner.invoke(app, ["ingest", str(_csv_config(tmp_path, data))])
    assert res.exit_code == 0, res.output
    table = pd.read_parquet(tmp_path / "run" / "01_ingest" / "e0" / "table.parquet")
    assert len(table) == 201 and table["t_ns"].is_monotonic_increasing


def _installed(site: Path, name: str, entry_points: str) -> None:
    """Write ``site/<name>-0.1.dist-info``: a package importlib.metadata finds installed."""
    info = site / f"{name}-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(entry_points)


def test_a_sensor_kind_from_a_users_package_reads_its_own_data(tmp_path: Path) -> None:
    """A kind registered through the entry point runs like a built-in one."""
    _installed(
        tmp_path / "site", "cmtable",
        "[lfdpipe.sensor_kinds]\ntable_cm = cmtable:KIND\nnot_it = cmtable:WRONG\n"
        "missing = cmtable:NOTHING\n",
    )  # fmt: skip
    plugins = CONFIGS.parent / "tests" / "plugins"
    path = os.pathsep.join([str(tmp_path / "site"), str(plugins), os.environ.get("PYTHONPATH", "")])
    env = os.environ | {"PYTHONPATH": path}

    def lfd(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "lfdpipe", *args], env=env, capture_output=True, text=True,
            timeout=300,
        )  # fmt: skip

    runs = {}
    for kind, scale in (("table", 1.0), ("table_cm", 100.0)):
        home = tmp_path / kind
        (home / "csv").mkdir(parents=True)
        for e, case in enumerate(("negative", "good")):
            df = _range_table(case)
            df[["front", "right"]] = df[["front", "right"]].astype(float) * scale
            df.to_csv(home / "csv" / f"e{e}.csv", index=False)
        cfg = _csv_config(home, home / "csv")
        text = cfg.read_text().replace('kind = "table"', f'kind = "{kind}"')
        cfg.write_text(text.replace("max_range_m = 8.0", f"max_range_m = 8.0\n# {kind}"))
        for stage in ("ingest", "extract"):
            res = lfd(stage, str(cfg))
            assert res.returncode == 0, res.stderr
        runs[kind] = home / "run"
        if kind == "table_cm":  # the kind names its own beams in the warnings
            assert (
                "lfd: warning: extract: episode e0: column 'right' (cm): 30 negative readings "
                "read as no echo" in res.stderr.splitlines()
            ), res.stderr
    ours, builtin = (
        read_table(runs[k] / "02_extract" / "features.parquet").to_pandas()
        for k in ("table_cm", "table")
    )
    pd.testing.assert_frame_equal(ours, builtin, check_exact=False, rtol=1e-12, atol=1e-12)
    assert len(ours) > 300
    # every registered kind is listed; a registration that is not a kind of its name is refused
    cfg = tmp_path / "table" / "mine.toml"
    for kind, says in (
        ("sonar", "is not a registered sensor kind (laserscan, pointcloud, range, table, missing, "
         "not_it, table_cm)"),
        ("not_it", "cmtable:WRONG is not a SensorKind named 'not_it'"),
        ("missing", "cannot load cmtable:NOTHING"),
    ):  # fmt: skip
        res = lfd("ingest", str(cfg), "--set", f'sensor.kind="{kind}"')
        assert res.returncode == 1
        line = res.stderr.strip()
        assert "\n" not in line and says in line, line
        assert line.startswith(f'lfd: error: --set sensor.kind="{kind}" '), line


def test_an_update_refines_each_actions_components_where_the_new_samples_are() -> None:
    from lfdpipe.tasks.reactive.policy import fit_classifier

    rng = np.random.default_rng(5)
    # action 0 around (0, 0), action 1 around (3, 0) and (0, 3): well apart
    x0 = rng.normal([0.0, 0.0], 0.2, (300, 2))
    x1 = np.vstack([rng.normal([3.0, 0.0], 0.2, (150, 2)), rng.normal([0.0, 3.0], 0.2, (150, 2))])
    X, y = np.vstack([x0, x1]), np.r_[np.zeros(300, int), np.ones(300, int)]
    first, ks = fit_classifier(X, y, 2, k_max=4, reg_covar=1e-4)
    assert ks["1"] >= 2 and (predict_actions(first, X, 2) == y).mean() > 0.99
    # new samples of action 0 a little to the right: warm-started, the same components
    more = rng.normal([0.4, 0.0], 0.2, (300, 2))
    X2, y2 = np.vstack([X, more]), np.r_[y, np.zeros(300, int)]
    warm, ks2 = fit_classifier(X2, y2, 2, k_max=4, reg_covar=1e-4, warm=first)
    assert ks2 == ks  # the number of components of each action is kept
    own = warm["component_action"] == 0
    mean0 = (warm["weights"][own, None] * warm["means"][own]).sum(0) / warm["weights"][own].sum()
    assert mean0[0] == pytest.approx(0.2, abs=0.03)  # moved to the old and new samples' mean
    assert warm["weights"].sum() == pytest.approx(1.0)
    assert warm["weights"][own].sum() == pytest.approx(600 / 900)  # the action's share
    # untouched action 1: its components stay where they were
    np.testing.assert_allclose(
        np.sort(warm["means"][~own][:, 0]),
        np.sort(first["means"][first["component_action"] == 1][:, 0]),
        atol=0.02,
    )


def _user_table(corridor_run: Path, out: Path, laps: int = 8) -> list[Path]:
    """The corridor's laser as a user's table: time ``t_s``, 9 Hz, 4 distance columns."""
    beams = {"front": 60, "front_left": 82, "front_right": 38, "right": 15}  # 0, 44, -44, -90 deg
    out.mkdir()
    written = []
    for ep in sorted((corridor_run / "01_ingest").glob("initial__run_*"))[:laps]:
        scan = read_table(ep / "scan.parquet").to_pandas()
        wide = scan.pivot(index="t_ns", columns="beam_index", values="range_m")
        wide = wide[list(beams.values())].fillna(8.0)  # no echo: the laser's range
        t = wide.index.to_numpy(dtype=np.int64)
        grid = t[0] + np.round(np.arange(0, (t[-1] - t[0]) / 1e9, 1 / 9.0) * 1e9).astype(np.int64)
        rows = wide.iloc[np.searchsorted(t, grid).clip(0, len(t) - 1)]
        act = read_table(ep / "action.parquet").to_pandas()[["t_ns", "data"]]
        table = pd.DataFrame({"t_ns": grid, **{k: rows[b].to_numpy() for k, b in beams.items()}})
        table = pd.merge_asof(table, act.sort_values("t_ns"), on="t_ns").dropna()
        table.insert(0, "t_s", (table.pop("t_ns") - grid[0]) / 1e9)
        path = out / f"{ep.name}.csv"
        table.rename(columns={"data": "action"}).to_csv(path, index=False)
        written.append(path)
    return written


@pytest.mark.slow
def test_lfd_init_on_a_users_table_runs_as_written(
    corridor_run: Path, tmp_path: Path, runner: CliRunner
) -> None:
    """A table nobody here named: time in ``t_s``, 9 Hz, 4 distance columns, 4 labels.

    Two laps of the corridor (the starter's settings selection, scored nested from three
    episodes on, costs minutes on all eight: measured 201 s for the whole run, README).
    """
    tables = _user_table(corridor_run, tmp_path / "logs", laps=2)
    cfg = tmp_path / "mine.toml"
    res = runner.invoke(app, ["init", str(tables[0]), "--out", str(cfg)])
    assert res.exit_code == 0, res.output
    c = load_config(cfg)
    assert c.ingest.csv.time == "t_s" and c.ingest.csv.time_unit == "s"
    assert list(c.extract.sectors) == ["front", "front_left", "front_right", "right"]
    assert c.extract.rate_hz == pytest.approx(9.0, rel=1e-3) and c.extract.window == 1
    assert c.actions.vocabulary == tuple(sorted(VOCAB))
    res = runner.invoke(app, ["run", str(cfg)])
    assert res.exit_code == 0, res.output
    run = tmp_path / "runs" / "mine"
    assert (run / "06_report" / "report.md").exists()
    # the gap threshold fits the table's period: no row-to-row gap is reported
    manifest = json.loads((run / "02_extract" / "_manifest.json").read_text())
    episodes = manifest["metrics"]["episodes"]
    assert len(episodes) == len(tables)
    assert all(not e.get("gaps") for e in episodes.values()), episodes
    ev = _metrics(run)["evaluation"]
    assert ev["samples"] > 1000 and 0.0 < ev["policy"]["accuracy"] <= 1.0
    # the starter chose its own settings; two laps are too few to choose again per fold
    model = json.loads(next((run / "models").glob("*/v0001/model.json")).read_text())
    assert model["settings"]["source"] == "selection" and len(model["selection"]["grid"]) == 36
    # the window too: averaging 1, 2 or 3 rows (the table's own decisions are rows)
    assert {g["window"] for g in model["selection"]["grid"]} == {1, 2, 3}
    assert c.fit.select_window == (1, 2, 3)
    assert "settings_per_fold" not in ev["policy"] and "two episodes" in ev["policy"]["note"]


def test_a_tables_time_column_is_found_or_named(tmp_path: Path, runner: CliRunner) -> None:
    t = np.arange(40) * 0.25
    base = {"seq": np.arange(40), "stamp_ms": t * 1000 + 5e5, "d": 2.0}
    base["act"] = ["go"] * 20 + ["stop"] * 20
    pd.DataFrame(base).to_csv(tmp_path / "two.csv", index=False)
    res = runner.invoke(app, ["init", str(tmp_path / "two.csv"), "--out", str(tmp_path / "a.toml")])
    assert res.exit_code == 1 and not (tmp_path / "a.toml").exists()
    line = res.stderr.strip()
    assert "\n" not in line and "which column is time? seq, stamp_ms" in line and "--time" in line
    # named: its unit from the rows' period (250 in ms: 4 Hz)
    res = runner.invoke(
        app,
        [
            "init",
            str(tmp_path / "two.csv"),
            "--time",
            "stamp_ms",
            "--out",
            str(tmp_path / "b.toml"),
        ],
    )
    assert res.exit_code == 0, res.output
    c = load_config(tmp_path / "b.toml")
    assert (c.ingest.csv.time, c.ingest.csv.time_unit, c.extract.rate_hz) == ("stamp_ms", "ms", 4)
    res = runner.invoke(app, ["inspect", str(tmp_path / "two.csv")])
    assert res.exit_code == 0
    # the console keeps the brackets of the hint (it was read as markup)
    assert "[ingest.csv] time" in res.stdout


def _range_array_log(path: Path, n: int) -> None:
    """The readings of :func:`_range_log` as one vendor RangeArray message per scan."""
    from mcap_ros2.writer import Writer

    from tests.plugins.rangearray import MSGDEF

    with path.open("wb") as f:
        w = Writer(f)
        array = w.register_msgdef("vendor_msgs/msg/RangeArray", MSGDEF)
        label = w.register_msgdef("std_msgs/msg/String", "string data\n")
        for k in range(30):
            t = 1_000_000_000 + k * 100_000_000
            stamp = {"sec": t // 10**9, "nanosec": t % 10**9}
            cm = [(1.0 + 0.1 * i + 0.01 * k) * 100 if i != 2 else 0.0 for i in range(n)]
            msg = {"header": {"stamp": stamp, "frame_id": "sonar"}, "ranges_cm": cm}
            w.write_message("/vendor/ranges", array, msg, log_time=t, publish_time=t)
            w.write_message("/label", label, {"data": "go" if k < 15 else "stop"}, t, t)
        w.finish()


def test_a_message_type_and_sensor_kind_from_a_users_package(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A vendor's message: a flattener and a kind, each one module and an entry point."""
    _installed(
        tmp_path / "site", "rangearray",
        "[lfdpipe.sensor_kinds]\nrangearray = rangearray:KIND\n"
        "[lfdpipe.flatteners]\nvendor_msgs/msg/RangeArray = rangearray:flatten\n",
    )  # fmt: skip
    # the entry points as importlib.metadata finds an installed package's
    monkeypatch.syspath_prepend(str(CONFIGS.parent / "tests" / "plugins"))
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    sensor_kind.cache_clear()
    _plugin_flattener.cache_clear()
    heads = [30.0, 0.0, -30.0]
    runs = {}
    try:
        for kind in ("range", "rangearray"):
            home = tmp_path / kind
            (home / "data").mkdir(parents=True)
            if kind == "range":
                _range_log(home / "data" / "ep.mcap", heads)
                sensor = 'kind = "range"\nsignals = ["r0", "r1", "r2"]'
                topics = _RANGE_TOPICS
            else:
                _range_array_log(home / "data" / "ep.mcap", 3)
                sensor = 'kind = "rangearray"\nsignal = "sonar"\n'
                sensor += "positions_m = [[0.1, 0.05], [0.12, 0.0], [0.1, -0.05]]"
                topics = 'sonar = "/vendor/ranges"'
            cfg = _range_config(home, sensor, topics, 'reducer = "min"')
            c = load_config(cfg)
            ingest(c, home / "run")
            extract(c, home / "run")
            runs[kind] = read_table(home / "run" / "02_extract" / "features.parquet").to_pandas()
    finally:  # the next test sees only the registered kinds and flatteners
        sensor_kind.cache_clear()
        _plugin_flattener.cache_clear()
    ours, builtin = runs["rangearray"], runs["range"]
    cols = ["timestamp", "ahead", "right", "action"]
    pd.testing.assert_frame_equal(ours[cols], builtin[cols], check_exact=False, atol=1e-6)
    assert len(ours) == 6 and ours["right"].notna().all()
