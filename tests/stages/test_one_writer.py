"""One run folder, one writer: the lock, workers that die with their parent, stale temporaries."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from lfdpipe._procs import pid_alive
from lfdpipe.cli import app
from lfdpipe.io.artefacts import save_model
from lfdpipe.stages._runner import temp_folder
from tests.conftest import CONFIGS

HOLD = """
import fcntl, os, sys, time
fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT)
fcntl.flock(fd, fcntl.LOCK_EX)
os.write(fd, f"{os.getpid()}\\n".encode())
print("locked", flush=True)
sys.stdin.read()
"""


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_a_second_writer_is_refused_naming_the_holder(tmp_path: Path, runner: CliRunner) -> None:
    run = tmp_path / "run"
    run.mkdir()
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(run / ".lock")],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
        res = runner.invoke(app, ["run", str(CONFIGS / "corridor.toml"), "--run-dir", str(run)])
        assert res.exit_code == 1
        line = res.stderr.strip()
        assert f"another lfd (PID {holder.pid}) is writing this run folder" in line
        assert "\n" not in line and not (run / "01_ingest").exists()
    finally:
        holder.communicate("")
    # the holder is gone: its lock went with it
    res = runner.invoke(
        app, ["ingest", str(CONFIGS / "corridor.toml"), "--run-dir", str(run), "--json"]
    )
    assert res.exit_code == 0, res.output


POOL = """
import os, sys, time
from concurrent.futures import ProcessPoolExecutor
from lfdpipe._procs import die_with_parent
with ProcessPoolExecutor(2, initializer=die_with_parent) as pool:
    futs = [pool.submit(time.sleep, 60) for _ in range(2)]
    time.sleep(0.5)
    print(" ".join(str(p) for p in pool._processes), flush=True)
    time.sleep(60)
"""


def test_pool_workers_die_with_their_parent() -> None:
    parent = subprocess.Popen([sys.executable, "-c", POOL], stdout=subprocess.PIPE, text=True)
    assert parent.stdout is not None
    workers = [int(p) for p in parent.stdout.readline().split()]
    assert len(workers) == 2 and all(pid_alive(p) for p in workers)
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(pid_alive(p) for p in workers):
        time.sleep(0.05)
    for p in workers:  # reaped by init once killed; a zombie has no /proc/<pid>/cmdline
        assert not pid_alive(p) or not Path(f"/proc/{p}/cmdline").read_bytes()


def test_stale_temporaries_of_dead_processes_are_removed(tmp_path: Path) -> None:
    dead = _dead_pid()
    models = tmp_path / "models"
    stale = models / "m" / f".v0001.tmp{dead}"
    stale.mkdir(parents=True)
    live = models / "m" / f".v0001.tmp{os.getppid()}"  # a living process's: kept
    live.mkdir()
    save_model(models, "m", {"a": np.ones(2)}, {}, "f")
    assert not stale.exists() and live.exists()
    old = tmp_path / f".02_extract.old-{dead}"
    old.mkdir()
    temp_folder(tmp_path / "02_extract")
    assert not old.exists()
