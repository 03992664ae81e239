"""Integrity: "up to date" is true, and a model is what it was when it was fitted.

Runs on copies of the corridor sample run (the reactive family: seconds per stage).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from lfdpipe.cli import app
from lfdpipe.errors import ArtefactError
from lfdpipe.io.artefacts import load_model, save_model
from tests.conftest import CONFIGS, copy_run

CORRIDOR = str(CONFIGS / "corridor.toml")


def _stages(res_stdout: str) -> dict[str, bool]:
    return {s["stage"]: s["ran"] for s in json.loads(res_stdout)["stages"]}


@pytest.mark.slow
def test_a_one_off_fit_never_leaks_into_the_configs_run(
    corridor_run: Path, tmp_path: Path, runner: CliRunner
) -> None:
    run = copy_run(corridor_run, tmp_path / "run")
    rd = ["--run-dir", str(run)]
    res = runner.invoke(app, ["fit", CORRIDOR, *rd, "--set", "fit.k_max=1", "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["version"] == 2
    # the config still fits k_max = 4: its version is v0001, and so is what is evaluated
    res = runner.invoke(app, ["run", CORRIDOR, *rd, "--json"])
    assert res.exit_code == 0, res.output
    assert not any(_stages(res.stdout).values())
    m = json.loads((run / "05_reproduce" / "metrics.json").read_text())
    assert m["model"] == {"name": "corridor-policy", "version": 1}
    assert runner.invoke(app, ["status", CORRIDOR, *rd, "--check"]).exit_code == 0
    # asked for by name, the other version is evaluated
    res = runner.invoke(app, ["reproduce", CORRIDOR, *rd, "--model", "corridor-policy@2"])
    assert res.exit_code == 0, res.output
    m = json.loads((run / "05_reproduce" / "metrics.json").read_text())
    assert m["model"]["version"] == 2


@pytest.mark.slow
def test_an_edited_model_json_is_refused_and_refitted(
    corridor_run: Path, tmp_path: Path, runner: CliRunner
) -> None:
    run = copy_run(corridor_run, tmp_path / "run")
    rd = ["--run-dir", str(run)]
    mj = run / "models" / "corridor-policy" / "v0001" / "model.json"
    doc = json.loads(mj.read_text())
    doc["commands"]["forward"]["linear_mps"] = 2.0  # behaviour-driving metadata
    mj.write_text(json.dumps(doc, indent=2))
    res = runner.invoke(app, ["models", "show", "corridor-policy@1", *rd])
    assert res.exit_code == 1 and "digest does not match" in res.stderr
    res = runner.invoke(app, ["status", CORRIDOR, *rd, "--check", "--json"])
    assert res.exit_code == 1
    fit = next(s for s in json.loads(res.stdout) if s["stage"] == "fit")
    assert fit["state"] == "stale" and "model.json" in fit["reasons"][0]
    res = runner.invoke(app, ["run", CORRIDOR, *rd, "--json"])
    assert res.exit_code == 0, res.output
    ran = _stages(res.stdout)
    assert ran["fit"] and ran["reproduce"] and ran["report"]
    assert json.loads((run / "05_reproduce" / "metrics.json").read_text())["model"]["version"] == 2
    # the refit is the model the tampered one was: same arrays
    a1 = np.load(run / "models" / "corridor-policy" / "v0001" / "model.npz")
    a2, _ = load_model(run / "models", "corridor-policy", 2)
    for k in a2:
        np.testing.assert_array_equal(a1[k], a2[k])


def test_a_model_with_a_non_finite_number_is_never_written(tmp_path: Path) -> None:
    bad = np.ones((2, 3))
    bad[1, 2] = np.nan
    with pytest.raises(
        ArtefactError, match=r"array 'means' holds a non-finite number at index \(1, 2\)"
    ):
        save_model(tmp_path, "m", {"means": bad}, {}, "f")
    with pytest.raises(ArtefactError, match=r"metadata 'metrics.ll' is inf"):
        save_model(tmp_path, "m", {"means": np.ones(2)}, {"metrics": {"ll": float("inf")}}, "f")
    assert not (tmp_path / "m").exists() or not list((tmp_path / "m").iterdir())
    version, folder, created = save_model(tmp_path, "m", {"means": np.ones(2)}, {"k": 1}, "f")
    assert created and json.loads((folder / "model.json").read_text())["digest"]


def _status(runner: CliRunner, run: Path, *extra: str) -> dict[str, dict]:
    res = runner.invoke(app, ["status", CORRIDOR, "--run-dir", str(run), "--json", *extra])
    assert res.exit_code == 0, res.output
    return {s["stage"]: s for s in json.loads(res.stdout)}


@pytest.mark.slow
def test_an_edited_or_damaged_output_makes_its_stage_stale(
    corridor_run: Path, tmp_path: Path, runner: CliRunner
) -> None:
    run = copy_run(corridor_run, tmp_path / "run")
    assert all(s["state"] in ("up to date", "n/a") for s in _status(runner, run).values())
    # a touched file that did not change is still the output
    seg = run / "03_segment" / "features.parquet"
    seg.touch()
    assert _status(runner, run)["segment"]["state"] == "up to date"
    # cut short: caught by its size
    size = seg.stat().st_size
    seg.write_bytes(seg.read_bytes()[:1000])
    st = _status(runner, run)
    assert st["segment"]["state"] == "stale"
    assert (
        f"output changed: 03_segment/features.parquet ({size} -> 1000 bytes)"
        in st["segment"]["reasons"]
    )
    assert st["fit"]["state"] == "stale"  # downstream: its inputs are about to change
    # one digit of the report changed, same size: caught by its hash
    md = run / "06_report" / "report.md"
    text = md.read_text()
    i = text.index("0.8")
    md.write_text(text[:i] + "0.9" + text[i + 3 :])
    assert (
        "output changed: 06_report/report.md (sha256 differs)"
        in _status(runner, run)["report"]["reasons"]
    )
    res = runner.invoke(app, ["run", CORRIDOR, "--run-dir", str(run), "--json"])
    assert res.exit_code == 0, res.output
    ran = _stages(res.stdout)
    assert ran["segment"] and ran["report"] and not ran["fit"]  # same features: same model
    assert md.read_text() == text
    assert all(s["state"] in ("up to date", "n/a") for s in _status(runner, run).values())


@pytest.mark.slow
def test_verify_hashes_outputs_whose_size_and_time_were_kept(
    corridor_run: Path, tmp_path: Path, runner: CliRunner
) -> None:
    import os

    run = copy_run(corridor_run, tmp_path / "run")
    png = run / "06_report" / "figures" / "evaluation.png"
    st = png.stat()
    data = bytearray(png.read_bytes())
    data[-20] ^= 0xFF
    png.write_bytes(bytes(data))
    os.utime(png, ns=(st.st_atime_ns, st.st_mtime_ns))  # the edit hides its time
    assert _status(runner, run)["report"]["state"] == "up to date"  # the fast check
    rep = _status(runner, run, "--verify")["report"]
    assert (
        rep["state"] == "stale"
        and "output changed: 06_report/figures/evaluation.png (sha256 differs)" in rep["reasons"]
    )


def test_lfd_run_prints_every_stages_warnings_and_strict_stops(
    tmp_path: Path, runner: CliRunner
) -> None:
    from mcap.reader import make_reader
    from mcap.writer import Writer

    log = sorted((CONFIGS.parent / "datasets" / "corridor" / "initial").glob("*.mcap"))[0]
    data = tmp_path / "logs"
    data.mkdir()
    # the sample log rewritten in 64 kB chunks, then cut: the chunks before the cut survive
    small = tmp_path / "small.mcap"
    with log.open("rb") as f, small.open("wb") as g:
        w = Writer(g, chunk_size=1 << 16)
        w.start(profile="ros2", library="test")
        ids: dict[int, tuple[int, int]] = {}
        for schema, channel, msg in make_reader(f).iter_messages():
            if channel.id not in ids:
                sid = w.register_schema(schema.name, schema.encoding, schema.data)
                cid = w.register_channel(
                    channel.topic, channel.message_encoding, sid, channel.metadata
                )
                ids[channel.id] = (sid, cid)
            w.add_message(
                ids[channel.id][1], msg.log_time, msg.data, msg.publish_time, msg.sequence
            )
        w.finish()
    (data / "cut.mcap").write_bytes(small.read_bytes()[: int(small.stat().st_size * 0.6)])
    args = ["run", CORRIDOR, "--input", str(data), "--run-dir", str(tmp_path / "run")]
    res = runner.invoke(app, [*args, "--strict"])
    assert res.exit_code == 1
    assert "ingest: 1 warning(s) and --strict:" in res.stderr and "truncated log" in res.stderr
    assert not (tmp_path / "run" / "02_extract").exists()  # stopped before extract
    res = runner.invoke(app, [*args, "--json", "--set", "scene.starts=[[2, 0.8, 0]]"])
    assert res.exit_code == 0, res.output
    assert "corridor: warning: ingest:" in res.stderr and "truncated log" in res.stderr
    stages = json.loads(res.stdout)["stages"]
    assert "truncated log" in stages[0]["warnings"][0] and stages[1]["warnings"] == []


def _first_seconds(src: Path, dst: Path, seconds: float) -> None:
    """Write the first ``seconds`` of a log again, with the real mcap reader and writer."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with src.open("rb") as f, dst.open("wb") as g:
        w = Writer(g)
        w.start(profile="ros2", library="test")
        ids: dict[int, int] = {}
        t0 = None
        for schema, channel, msg in make_reader(f).iter_messages(log_time_order=True):
            t0 = msg.log_time if t0 is None else t0
            if msg.log_time > t0 + seconds * 1e9:
                break
            if channel.id not in ids:
                sid = w.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, sid, channel.metadata
                )
            w.add_message(ids[channel.id], msg.log_time, msg.data, msg.publish_time, msg.sequence)
        w.finish()


def test_too_little_data_for_the_model_names_the_episodes(
    tmp_path: Path, runner: CliRunner
) -> None:
    data = tmp_path / "logs"
    data.mkdir()
    for log in sorted((CONFIGS.parent / "datasets" / "tunnel" / "initial").glob("*.mcap"))[:2]:
        _first_seconds(log, data / log.name, 2.5)
    cfg, rd = str(CONFIGS / "tunnel.toml"), ["--run-dir", str(tmp_path / "run")]
    res = runner.invoke(app, ["ingest", cfg, "--input", str(data), *rd])
    assert res.exit_code == 0, res.output
    for stage in ("extract", "segment"):
        res = runner.invoke(app, [stage, cfg, *rd])
        assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["fit", cfg, *rd])
    assert res.exit_code == 1
    line = res.stderr.strip()
    assert "\n" not in line and "internal error" not in line
    assert "fit tunnel-gmm:" in line and "from 2 episode(s), the shortest episode" in line
