"""Shared by the benchmarks: fit a task's model on its sample dataset in a scratch folder."""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from lfdpipe.config import Config
from lfdpipe.io.artefacts import load_model
from lfdpipe.schemas import read_table
from lfdpipe.stages.extract import extract
from lfdpipe.stages.fit import fit
from lfdpipe.stages.ingest import ingest
from lfdpipe.stages.segment import segment
from lfdpipe.tasks import load_config

ROOT = Path(__file__).resolve().parents[2]


@contextmanager
def fitted_run(task: str) -> Iterator[tuple[Config, Path]]:
    """Yield the config and a scratch run of ``task`` on its sample data, fitted."""
    cfg = load_config(ROOT / "configs" / f"{task}.toml")
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp)
        ingest(cfg, run)
        extract(cfg, run)
        segment(cfg, run)
        fit(cfg, run)
        yield cfg, run


def fitted(task: str) -> tuple[Config, dict[str, Any], dict[str, Any], dict[str, Any]]:
    """Return the config, model arrays, model.json and the run's small tables for ``task``.

    The tables (``segments``, ``frames`` when the task has them) are read before the
    scratch folder goes.
    """
    with fitted_run(task) as (cfg, run):
        arrays, meta = load_model(run / "models", cfg.fit.name)
        tables = {
            name: read_table(path).to_pandas()
            for name, path in (
                ("segments", run / "03_segment" / "segments.parquet"),
                ("frames", run / "02_extract" / "frames.parquet"),
            )
            if path.exists()
        }
    return cfg, arrays, meta, tables
