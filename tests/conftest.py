"""Shared fixtures: repository paths, a CLI runner, and each task's sample run built once.

The sample runs are session-scoped: every test module that needs the tunnel pipeline
run on the sample data, or the skim demonstrations fitted, shares one build - also
across pytest-xdist's workers (``make test`` runs two): the first worker to need a run
builds it under a file lock in the session's shared temporary folder, the others wait
and read it. A test that writes into a run works on a copy (:func:`copy_run`).
"""

from __future__ import annotations

import fcntl
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest
from typer.testing import CliRunner

from lfdpipe.stages.extract import extract
from lfdpipe.stages.fit import fit
from lfdpipe.stages.ingest import ingest
from lfdpipe.stages.run import run
from lfdpipe.stages.segment import segment
from lfdpipe.tasks import load_config

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
DATASETS = ROOT / "datasets"
#: The skim's cell and [skill] (its task frames and sub-tasks), for a minimal skim config.
SKIM_SKILL = "".join(
    ['[scene]\nkind = "dross_bath"\n']
    + [f'[skill.frames.{p}]\ntf_child = "{p}_{n}"\n' for p, n in
     (("tp1", "entry"), ("tp2", "exit"), ("tp3", "bucket"))]
    + [f'[skill.subtasks.{s}]\nrule = "{r}"\ntarget = "{t}"\nframes = {f}\n' for s, r, t, f in
       (("T1", "arrive", "tp1", '["tp1"]'), ("T2", "leave", "tp2", '["tp1", "tp2"]'),
        ("T3", "end", "tp3", '["tp2", "tp3"]'))]
)  # fmt: skip


@pytest.fixture
def runner() -> CliRunner:
    return CliRunner()


def copy_run(src: Path, dst: Path) -> Path:
    """Copy a run folder (links kept as links) so a test can change it."""
    shutil.copytree(src, dst, symlinks=True)
    return dst


def shared_run(
    tmp_path_factory: pytest.TempPathFactory, name: str, build: Callable[[Path], object]
) -> Path:
    """Return ``<shared tmp>/<name>/run``, built by ``build`` once for the whole session.

    Under pytest-xdist each worker has its own base temporary folder inside the
    session's; the run goes to that parent, and a file lock makes the first worker build
    it while the others wait. A build that failed is tried again by the next worker
    (and fails the same way), never read half-written.
    """
    base = tmp_path_factory.getbasetemp()
    root = base.parent if base.name.startswith("popen-gw") else base
    folder = root / f"shared-{name}"
    folder.mkdir(exist_ok=True)
    out, done = folder / "run", folder / "built"
    with (folder / ".lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            if out.exists():  # a build that failed in another worker
                shutil.rmtree(out)
            build(out)
            done.touch()
    return out


@pytest.fixture(scope="session")
def tunnel_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Every stage of the tunnel seed, a reactive config, on its sample data (``make pipeline``)."""
    return shared_run(
        tmp_path_factory, "tunnel-run", lambda out: run(load_config(CONFIGS / "tunnel.toml"), out)
    )


def _fit_skim(out: Path) -> None:
    cfg = load_config(CONFIGS / "skim.toml")
    ingest(cfg, out)
    extract(cfg, out)
    segment(cfg, out)
    fit(cfg, out)


@pytest.fixture(scope="session")
def skim_fitted(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The skim sample demonstrations ingested, extracted, segmented and fitted."""
    return shared_run(tmp_path_factory, "skim-fitted", _fit_skim)


@pytest.fixture(scope="session")
def corridor_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Every stage of the reactive example ``configs/corridor.toml`` on its sample data."""
    return shared_run(
        tmp_path_factory, "corridor-run",
        lambda out: run(load_config(CONFIGS / "corridor.toml"), out),
    )  # fmt: skip


@pytest.fixture(scope="session")
def reach_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Every stage of the frame-skill example ``configs/reach.toml`` on its sample data."""
    return shared_run(
        tmp_path_factory, "reach-run", lambda out: run(load_config(CONFIGS / "reach.toml"), out)
    )


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--update-golden",
        action="store_true",
        help="write tests/golden/*.json from this run instead of comparing (say why in the commit)",
    )
