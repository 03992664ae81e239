from __future__ import annotations

import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from lfdpipe import __version__
from lfdpipe.cli import app


def test_version(runner: CliRunner) -> None:
    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0
    assert res.stdout.strip() == f"lfd {__version__}"


def test_help_lists_commands(runner: CliRunner) -> None:
    res = runner.invoke(app, ["--help"])
    assert res.exit_code == 0
    assert "inspect" in res.stdout


def test_usage_error_exit_2(runner: CliRunner) -> None:
    res = runner.invoke(app, ["inspect"])
    assert res.exit_code == 2
    res = runner.invoke(app, ["no-such-command"])
    assert res.exit_code == 2


def test_lfd_error_is_one_line_exit_1(runner: CliRunner, tmp_path: Path) -> None:
    bad = tmp_path / "notes.txt"
    bad.write_text("hello")
    res = runner.invoke(app, ["inspect", str(bad)])
    assert res.exit_code == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("lfd: error: ")
    assert "notes.txt" in lines[0] and "not a log" in lines[0]
    assert "Traceback" not in res.output


def test_missing_file(runner: CliRunner, tmp_path: Path) -> None:
    res = runner.invoke(app, ["inspect", str(tmp_path / "gone.mcap")])
    assert res.exit_code == 1
    assert "no such file" in res.stderr


def test_dash_h_is_help(runner: CliRunner) -> None:
    for args in (["-h"], ["run", "-h"], ["models", "-h"]):
        res = runner.invoke(app, args)
        assert res.exit_code == 0, args
        assert "Usage:" in res.stdout


def test_an_unknown_from_stage_is_a_usage_error(runner: CliRunner) -> None:
    res = runner.invoke(app, ["run", "configs/tunnel.toml", "--from", "bogus"])
    assert res.exit_code == 2
    assert "'bogus' is no stage; expected one of ingest, extract" in res.output


def test_the_cli_sets_one_blas_thread_from_any_shell() -> None:
    import os
    import subprocess
    import sys

    probe = (
        "import os, lfdpipe.cli, numpy; from threadpoolctl import threadpool_info; "
        "print(max(i['num_threads'] for i in threadpool_info()), os.environ['MKL_NUM_THREADS'])"
    )
    names = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    plain = {k: v for k, v in os.environ.items() if k not in names}
    out = subprocess.run([sys.executable, "-c", probe], env=plain, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["1", "1"]
    # a value the user chose is kept
    mine = plain | {"MKL_NUM_THREADS": "3"}
    out = subprocess.run([sys.executable, "-c", probe], env=mine, capture_output=True, text=True)
    assert out.stdout.split()[1] == "3"


def test_numpy_runs_its_avx2_loops_on_every_x86_machine_unless_the_user_chose() -> None:
    import os
    import platform
    import subprocess
    import sys

    if platform.machine() not in ("x86_64", "AMD64"):
        pytest.skip("the AVX-512 loops exist on x86-64 only")
    probe = (
        "import os, lfdpipe, numpy; from numpy._core._multiarray_umath import __cpu_features__ "
        "as f; print(os.environ['NPY_DISABLE_CPU_FEATURES'].replace(' ', ','), f['AVX512_SKX'])"
    )
    plain = {k: v for k, v in os.environ.items() if k != "NPY_DISABLE_CPU_FEATURES"}
    out = subprocess.run([sys.executable, "-c", probe], env=plain, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["X86_V4,AVX512_ICL,AVX512_SPR", "False"]
    mine = plain | {"NPY_DISABLE_CPU_FEATURES": ""}  # a value the user chose is kept
    out = subprocess.run([sys.executable, "-c", probe], env=mine, capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.startswith(" ")  # still empty


def test_gui_without_a_display_is_one_clean_error(
    runner: CliRunner, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    res = runner.invoke(app, ["reproduce", "configs/tunnel.toml", "--gui"])
    assert res.exit_code == 1
    assert res.stderr.strip() == (
        "lfd: error: --gui needs a display, and DISPLAY is not set (run without --gui)"
    )


def test_lfd_run_outside_a_terminal_shows_each_stage_and_ends_with_the_headline(
    tmp_path: Path,
) -> None:
    """What make pipeline shows: a line per stage as it starts, the measured headline last."""
    import json
    import subprocess
    import sys

    from tests.conftest import CONFIGS

    cmd = [sys.executable, "-m", "lfdpipe", "run", str(CONFIGS / "reach.toml"),
           "--run-dir", str(tmp_path / "run"), "--set", "reproduce.placements=2",
           "--set", "improve.weak_start_demos=0"]  # fmt: skip
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    lines = res.stderr.splitlines()
    starts = [ln.split(" ... ")[0] for ln in lines if " ... (at " in ln]
    assert starts == [
        f"reach: {s}"
        for s in ("ingest", "extract", "segment", "fit", "reproduce", "improve", "report")
    ]
    # work counts as they happen: logs, episodes, the cycles retimed and the runs (2
    # placements, TP-GMM and world frame);
    # a count under way is printed too when a stage takes longer than 10 s (a busy machine)
    found = [re.search(r"(\w+) (\d+)/(\d+) (\w+) \(at \d+ s\)$", ln) for ln in lines]
    counts = [(m[1], int(m[2]), int(m[3]), m[4]) for m in found if m]
    assert all(0 < k <= n for _, k, n, _ in counts)
    assert [c for c in counts if c[1] == c[2] and c[0] != "improve"] == [
        ("ingest", 8, 8, "logs"), ("extract", 8, 8, "episodes"), ("reproduce", 4, 4, "retiming"),
        ("reproduce", 4, 4, "runs"),
    ]  # fmt: skip
    # the supervisor loop from the sample demonstrations (no weak start): its 2 placements
    # driven, both completed in round 1
    assert ("improve", 2, 2, "runs") in counts and ("improve", 8, 8, "episodes") in counts
    head = json.loads((tmp_path / "run" / "06_report" / "metrics.json").read_text())["headline"]
    # every line is the run's: make pipeline shows two runs side by side
    assert lines and all(ln.startswith("reach: ") for ln in lines)
    ran = ", ".join(
        f"{s} ran"
        for s in ("ingest", "extract", "segment", "fit", "reproduce", "improve", "report")
    )
    assert f"reach: run (frameskill): {ran}" in lines
    start = lines.index(f"reach: run (frameskill): {ran}")
    assert lines[start + 1 :] == [
        *(f"reach: {r['quantity']}: {r['ours']}" for r in head),
        f"reach: report: {tmp_path / 'run' / '06_report' / 'report.html'}",
    ]
    assert len(head) >= 2


def test_paths_in_messages_are_absolute_whatever_was_typed(
    tmp_path: Path, runner: CliRunner, monkeypatch: pytest.MonkeyPatch
) -> None:
    from tests.conftest import CONFIGS

    monkeypatch.chdir(tmp_path)
    res = runner.invoke(app, ["inspect", "missing.mcap"])
    assert res.exit_code == 1
    assert res.stderr.strip() == f"lfd: error: {tmp_path / 'missing.mcap'}: no such file or folder"
    args = ["ingest", str(CONFIGS / "corridor.toml"), "--input", "logs", "--run-dir", "run"]
    res = runner.invoke(app, args)
    assert res.exit_code == 1 and f"{tmp_path / 'logs'}: no such file or folder" in res.stderr


def test_usage_names_values_not_python_types(runner: CliRunner) -> None:
    for command in (["run"], ["reproduce"], ["improve"], ["synth"], ["fit"], ["status"]):
        text = runner.invoke(app, [*command, "--help"]).stdout
        assert "list[str]" not in text and "int range" not in text, command
    assert "--set KEY=VALUE" in runner.invoke(app, ["run", "--help"]).stdout
