"""``lfd extract``: ingested signals -> one row per sample on the task's clock, with features.

The shell reads ``01_ingest/episodes.parquet``, hands each episode's signals to the
task's ``features`` hook, numbers the rows (``episode_index``, ``index``), validates the
table against the task's schema and writes ``02_extract/features.parquet``, the task
frames (``frames.parquet``, for tasks that have them) and the manifest with every
episode's statistics and the task's ``extract_metrics``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa

from lfdpipe._configload import to_plain
from lfdpipe._progress import counted
from lfdpipe.config import Config
from lfdpipe.errors import InputError
from lfdpipe.io.episode import EpisodeSignals
from lfdpipe.schemas import FRAMES, OutputSchema, read_table, write_table
from lfdpipe.stages._manifest import file_record
from lfdpipe.stages._runner import StagePlan, run_stage
from lfdpipe.tasks import get_task

__all__ = ["extract", "plan", "STAGE_DIR"]

STAGE_DIR = "02_extract"
INGEST_DIR = "01_ingest"
_POSE_COLS = ("x", "y", "z", "qw", "qx", "qy", "qz")


def plan(cfg: Config, run_dir: Path, keep_going: bool = False) -> StagePlan:
    """Return the stage folder, input records and config this stage would run with.

    ``keep_going`` is part of the config: a run that skipped bad episodes is not the
    result of one that refuses them.
    """
    src = run_dir / INGEST_DIR
    inputs = [file_record(f, run_dir) for f in sorted(src.rglob("*.parquet"))]
    config: dict[str, Any] = {"task": cfg.task, "extract": to_plain(cfg.extract)}
    if keep_going:
        config["keep_going"] = True
    task = get_task(cfg.task)
    config |= task.stage_config("extract", cfg)
    outputs = {
        "features.parquet": OutputSchema(task.features_schema, task.features_extra),
        "frames.parquet": OutputSchema(FRAMES, allow_extra=False, optional=True),
    }
    return StagePlan("extract", run_dir / STAGE_DIR, inputs, config, outputs)


def extract(
    cfg: Config, run_dir: Path, force: bool = False, keep_going: bool = False
) -> dict[str, Any]:
    """Run the extract stage on ``<run_dir>/01_ingest`` into ``<run_dir>/02_extract``.

    An episode the task cannot use (a dead sensor, a label outside the vocabulary) fails
    the stage, or with ``keep_going`` is skipped and listed in the manifest's
    ``skipped``. Returns the stage manifest (with ``up_to_date`` set when nothing had to
    run).

    Raises
    ------
    InputError
        For the first bad episode unless ``keep_going``; when every episode is bad.
    """
    src = run_dir / INGEST_DIR
    if not (src / "episodes.parquet").exists():
        raise InputError(f"{src}: no ingested episodes (run lfd ingest first)")
    task = get_task(cfg.task)

    def build(tmp: Path) -> dict[str, Any]:
        episodes = read_table(src / "episodes.parquet").to_pandas()
        tables: list[pd.DataFrame] = []
        frame_rows: list[dict[str, Any]] = []
        per_episode: dict[str, Any] = {}
        skipped: list[str] = []
        for row in counted(list(episodes.itertuples()), "episodes"):
            eid, ei = str(row.episode_id), int(row.episode_index)
            try:
                ep = task.features(cfg, EpisodeSignals(eid, src / eid))
            except InputError as exc:
                if not keep_going:
                    raise
                skipped.append(str(exc))
                continue
            for prefix, pose in ep.frames.items():
                frame_rows.append(
                    {"episode_index": ei, "frame": ep.frame_names[prefix], "prefix": prefix}
                    | dict(zip(_POSE_COLS, map(float, pose), strict=True))
                )
            ep.table.insert(0, "episode_index", ei)
            tables.append(ep.table)
            per_episode[eid] = ep.stats
        if not tables:
            raise InputError(f"{src}: no usable episode ({len(skipped)} skipped: {skipped[0]})")
        features = pd.concat(tables, ignore_index=True)
        features.insert(3, "index", np.arange(len(features), dtype=np.int64))
        write_table(
            pa.Table.from_pandas(features, preserve_index=False),
            task.features_schema,
            tmp / "features.parquet",
            allow_extra=task.features_extra,
        )
        if frame_rows:
            write_table(pa.Table.from_pylist(frame_rows), FRAMES, tmp / "frames.parquet")
        metrics: dict[str, Any] = {"episodes": per_episode}
        metrics |= task.extract_metrics(cfg, features)
        return {"metrics": metrics, "skipped": skipped}

    return run_stage(plan(cfg, run_dir, keep_going), build, force)
