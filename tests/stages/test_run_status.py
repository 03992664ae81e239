"""lfd run and lfd status: skipping, staleness reasons, exactly the downstream reruns."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from lfdpipe.cli import app
from tests.conftest import CONFIGS, copy_run

CFG = str(CONFIGS / "tunnel.toml")
#: a reduced closed loop (one start, no unseen tunnel, no comparison) keeps the test short
BASE = [
    "--set", "scene.starts=[[2.5, 0.0, -0.643]]", "--set", "reproduce.unseen_scenes=0",
    "--set", "reproduce.no_flag=false", "--set", "reproduce.variants=[]",
    "--set", "improve.max_rounds=1",
]  # fmt: skip


def states(runner: CliRunner, run: Path, *extra: str) -> dict[str, str]:
    res = runner.invoke(app, ["status", CFG, "--run-dir", str(run), "--json", *BASE, *extra])
    assert res.exit_code == 0, res.output
    return {s["stage"]: s["state"] for s in json.loads(res.stdout)}


def run_json(runner: CliRunner, run: Path, *extra: str) -> dict[str, bool]:
    res = runner.invoke(app, ["run", CFG, "--run-dir", str(run), "--json", *BASE, *extra])
    assert res.exit_code == 0, res.output
    return {s["stage"]: s["ran"] for s in json.loads(res.stdout)["stages"]}


@pytest.mark.long  # four closed-loop runs of the tunnel in a row (a minute): make test-loops
def test_run_skips_and_reruns_exactly_downstream(
    runner: CliRunner, tunnel_run: Path, tmp_path: Path
) -> None:
    empty = tmp_path / "empty"
    assert set(states(runner, empty).values()) == {"missing"}
    res = runner.invoke(app, ["status", CFG, "--run-dir", str(empty), "--check", *BASE])
    assert res.exit_code == 1
    everything = dict.fromkeys(
        ("ingest", "extract", "segment", "fit", "reproduce", "improve", "report"), True
    )
    # the session's sample run: every stage of the shipped config, by lfd run's loop
    run = copy_run(tunnel_run, tmp_path / "run")
    res = runner.invoke(app, ["status", CFG, "--run-dir", str(run), "--json", "--check"])
    assert res.exit_code == 0 and {s["state"] for s in json.loads(res.stdout)} == {"up to date"}
    # the reduced closed loop (BASE): exactly the stages that read those keys rerun
    reduced = dict.fromkeys(("ingest", "extract", "segment", "fit"), False)
    assert run_json(runner, run) == reduced | dict.fromkeys(
        ("reproduce", "improve", "report"), True
    )
    assert set(states(runner, run).values()) == {"up to date"}
    assert run_json(runner, run) == dict.fromkeys(everything, False)
    # one segment key changed: segment and fit are stale, and only they rerun
    # the shortest forward runs (9.0-9.2 s) join the turn before them
    key = ["--set", "segment.min_segment_s=9.25"]
    assert states(runner, run, *key) == {
        "ingest": "up to date",
        "extract": "up to date",
        "segment": "stale",
        "fit": "stale",
        "reproduce": "stale",
        "improve": "stale",
        "report": "stale",
    }
    res = runner.invoke(app, ["status", CFG, "--run-dir", str(run), "--json", *BASE, *key])
    why = {s["stage"]: s["reasons"] for s in json.loads(res.stdout)}
    assert why["segment"] == ["config segment.min_segment_s: 1.0 -> 9.25"]
    assert why["fit"] == ["upstream segment is stale"]
    assert run_json(runner, run, *key) == {
        "ingest": False,
        "extract": False,
        "segment": True,
        "fit": True,
        "reproduce": True,
        "improve": True,
        "report": True,
    }
    assert set(states(runner, run, *key).values()) == {"up to date"}
    # --from reruns that stage and the later ones
    ran = run_json(runner, run, *key, "--from", "extract")
    # the same features again: the same model version, and the report is rewritten
    assert ran == {
        "ingest": False,
        "extract": True,
        "segment": True,
        "fit": False,
        "reproduce": True,
        "improve": True,
        "report": True,
    }


def test_a_changed_key_makes_its_stage_and_every_later_one_stale(
    runner: CliRunner, tunnel_run: Path
) -> None:
    """lfd status, without running: a segment key stales segment and what follows."""
    key = ["--set", "segment.min_segment_s=0.3"]
    args = ["status", CFG, "--run-dir", str(tunnel_run), "--json", *key]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    by = {s["stage"]: s for s in json.loads(res.stdout)}
    assert {k: v["state"] for k, v in by.items()} == dict.fromkeys(
        ("ingest", "extract"), "up to date"
    ) | dict.fromkeys(("segment", "fit", "reproduce", "improve", "report"), "stale")
    assert by["segment"]["reasons"] == ["config segment.min_segment_s: 1.0 -> 0.3"]
    assert by["fit"]["reasons"] == ["upstream segment is stale"]
    res = runner.invoke(app, ["status", CFG, "--run-dir", str(tunnel_run), "--check", *key])
    assert res.exit_code == 1


def test_changed_input_file_is_named(runner: CliRunner, tunnel_run: Path, tmp_path: Path) -> None:
    run = copy_run(tunnel_run, tmp_path / "run")
    assert states(runner, run)["extract"] == "up to date"
    cmd = run / "01_ingest" / "initial__loop_001" / "cmd_vel.parquet"
    cmd.write_bytes(cmd.read_bytes())  # same bytes: still up to date
    assert states(runner, run)["extract"] == "up to date"
    cmd.unlink()
    res = runner.invoke(app, ["status", CFG, "--run-dir", str(run), "--json", *BASE])
    by = {s["stage"]: s for s in json.loads(res.stdout)}
    assert by["ingest"]["state"] == "stale"
    assert "output missing: 01_ingest/initial__loop_001/cmd_vel.parquet" in by["ingest"]["reasons"]
    assert any(
        "input gone: 01_ingest/initial__loop_001/cmd_vel.parquet" in r
        for r in by["extract"]["reasons"]
    )


def test_the_same_input_relative_or_absolute_is_one_input(
    tunnel_run: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from lfdpipe.stages.ingest import plan
    from lfdpipe.tasks import load_config

    cfg = load_config(CONFIGS / "tunnel.toml")
    monkeypatch.chdir(CONFIGS.parent)
    relative = plan(cfg, tunnel_run, Path("datasets/tunnel"))
    absolute = plan(cfg, tunnel_run, (CONFIGS.parent / "datasets" / "tunnel").resolve())
    assert relative.inputs == absolute.inputs and relative.config == absolute.config


def test_max_rounds_equal_to_the_config_changes_nothing(tunnel_run: Path) -> None:
    from lfdpipe.stages.improve import plan
    from lfdpipe.tasks import load_config

    cfg = load_config(CONFIGS / "tunnel.toml")
    assert (
        plan(cfg, tunnel_run, None, cfg.improve.max_rounds).config == plan(cfg, tunnel_run).config
    )
    assert plan(cfg, tunnel_run, None, 2).config["max_rounds"] == 2


def test_models_list_finds_every_run_folder(
    runner: CliRunner, tunnel_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "tunnel").symlink_to(tunnel_run)
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(app, ["models", "list", "--json"])
    assert res.exit_code == 0, res.output
    rows = json.loads(res.stdout)
    assert {(r["run"], r["name"]) for r in rows} >= {
        ("runs/tunnel", "tunnel-gmm"), ("runs/tunnel", "tunnel-gmm-improve"),
    }  # fmt: skip
    assert all(r["version"] >= 1 for r in rows)


def test_two_tasks_never_share_a_run_folder(
    runner: CliRunner, skim_fitted: Path, tmp_path: Path
) -> None:
    run = copy_run(skim_fitted, tmp_path / "run")
    before = (run / "01_ingest" / "_manifest.json").read_bytes()
    res = runner.invoke(app, ["ingest", CFG, "--run-dir", str(run)])
    assert res.exit_code == 1
    assert (
        f"lfd: error: {run}: this run folder holds the outputs of task 'frameskill', not "
        "'reactive'; give this task its own --run-dir"
    ) in res.stderr
    assert (run / "01_ingest" / "_manifest.json").read_bytes() == before


def test_run_says_which_data_improve_started_from(
    runner: CliRunner, tunnel_run: Path, tmp_path: Path
) -> None:
    run = copy_run(tunnel_run, tmp_path / "run")
    data = CONFIGS.parent / "datasets" / "tunnel"
    res = runner.invoke(app, ["run", CFG, "--run-dir", str(run), "--input", str(data)])
    assert res.exit_code == 0, res.output
    assert (
        "tunnel: note: --input feeds ingest only; improve started from 2 demonstrations it "
        "records itself (improve.weak_start_demos)"
    ) in res.stderr
    initial = (CONFIGS.parent / "datasets" / "tunnel" / "initial").resolve()
    given = ["--set", f"improve.initial_input='{initial}'", "--set", "improve.weak_start_demos=0"]
    res = runner.invoke(app, ["status", CFG, "--run-dir", str(run), "--json", *given])
    assert {s["stage"]: s["state"] for s in json.loads(res.stdout)}["improve"] == "stale"
    res = runner.invoke(app, ["run", CFG, "--run-dir", str(run), "--json", *BASE, *given])
    assert json.loads(res.stdout)["improve_initial_data"] == f"{initial} (improve.initial_input)"


def test_the_full_evaluation_makes_exactly_the_evaluation_stale(
    runner: CliRunner, tunnel_run: Path
) -> None:
    args = ["status", CFG, "--run-dir", str(tunnel_run), "--json"]
    res = runner.invoke(app, [*args, "--evaluate", "full"])
    assert res.exit_code == 0, res.output
    by = {s["stage"]: s for s in json.loads(res.stdout)}
    assert [by[s]["state"] for s in ("ingest", "extract", "segment", "fit")] == ["up to date"] * 4
    assert by["reproduce"]["state"] == "stale"  # every variant in every scene
    reasons = " ".join(by["reproduce"]["reasons"])
    assert "variants" in reasons and "comparison_scenes: 2 -> 0" in reasons
    res = runner.invoke(app, [*args, "--evaluate", "quick"])
    assert res.exit_code == 1
    assert res.output.strip() == (
        f"lfd: error: {CONFIGS / 'tunnel.toml'}: --evaluate quick: no [evaluate.quick] table "
        "(the config's profiles: full)"
    )
