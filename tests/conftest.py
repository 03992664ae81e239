"""Shared fixtures: repository paths, a CLI runner, and each task's sample run built once.

The sample runs are session-scoped: every test module that needs the tunnel pipeline
run on the sample data, or the skim demonstrations fitted, shares one build. A test
that writes into a run works on a copy (:func:`copy_run`).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from lfdpipe.config import load_config
from lfdpipe.stages.extract import extract
from lfdpipe.stages.fit import fit
from lfdpipe.stages.ingest import ingest
from lfdpipe.stages.run import run
from lfdpipe.stages.segment import segment

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
DATASETS = ROOT / "datasets"


@pytest.fixture
def runner() -> CliRunner:
    return CliRunner()


def copy_run(src: Path, dst: Path) -> Path:
    """Copy a run folder (links kept as links) so a test can change it."""
    shutil.copytree(src, dst, symlinks=True)
    return dst


@pytest.fixture(scope="session")
def tunnel_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Every tunnel stage on the sample data with the shipped config (``make pipeline``)."""
    out = tmp_path_factory.mktemp("tunnel-run") / "run"
    run(load_config(CONFIGS / "tunnel.toml"), out)
    return out


@pytest.fixture(scope="session")
def skim_fitted(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The skim sample demonstrations ingested, extracted, segmented and fitted."""
    out = tmp_path_factory.mktemp("skim-fitted") / "run"
    cfg = load_config(CONFIGS / "skim.toml")
    ingest(cfg, out)
    extract(cfg, out)
    segment(cfg, out)
    fit(cfg, out)
    return out


@pytest.fixture(scope="session")
def corridor_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Every stage of the reactive example ``configs/corridor.toml`` on its sample data."""
    out = tmp_path_factory.mktemp("corridor-run") / "run"
    run(load_config(CONFIGS / "corridor.toml"), out)
    return out


@pytest.fixture(scope="session")
def reach_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Every stage of the frame-skill example ``configs/reach.toml`` on its sample data."""
    out = tmp_path_factory.mktemp("reach-run") / "run"
    run(load_config(CONFIGS / "reach.toml"), out)
    return out
