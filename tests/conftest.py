"""Shared fixtures: repository paths and a CLI runner."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
DATASETS = ROOT / "datasets"


@pytest.fixture
def runner() -> CliRunner:
    return CliRunner()
