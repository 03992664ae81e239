"""``lfd extract``: ingested signals -> one row per sample on the task's clock, with features.

The shell reads ``01_ingest/episodes.parquet``, hands each episode's signals to the
task's ``features`` hook (in parallel on the configured executor: a local pool of
``executor.workers``, or a Dask cluster; results in episode order), numbers the rows
(``episode_index``, ``index``), validates the table against the task's schema and
writes ``02_extract/features.parquet``, the task frames (``frames.parquet``, for tasks
that have them) and the manifest with every episode's statistics and the task's
``extract_metrics``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa

from lfdpipe._configload import to_plain
from lfdpipe._progress import amount, announce
from lfdpipe.config import Config
from lfdpipe.documents import Json, as_list
from lfdpipe.errors import InputError
from lfdpipe.executor import map_ordered
from lfdpipe.io.episode import EpisodeSignals
from lfdpipe.schemas import FRAMES, OutputSchema, read_table, write_table
from lfdpipe.stages._manifest import file_record
from lfdpipe.stages._runner import StagePlan, run_stage
from lfdpipe.tasks import get_task
from lfdpipe.tasks.base import EpisodeFeatures

__all__ = ["extract", "plan", "STAGE_DIR"]

STAGE_DIR = "02_extract"
INGEST_DIR = "01_ingest"
_POSE_COLS = ("x", "y", "z", "qw", "qx", "qy", "qz")
#: samples on the common clock from which the stage says how many it will make
LARGE_SAMPLES = 1e6


def plan(cfg: Config, run_dir: Path, keep_going: bool = False) -> StagePlan:
    """Return the stage folder, input records and config this stage would run with.

    ``keep_going`` is part of the config: a run that skipped bad episodes is not the
    result of one that refuses them.
    """
    src = run_dir / INGEST_DIR
    inputs = [file_record(f, run_dir) for f in sorted(src.rglob("*.parquet"))]
    config: dict[str, Json] = {"task": cfg.task, "extract": to_plain(cfg.extract)}
    if keep_going:
        config["keep_going"] = True
    task = get_task(cfg.task)
    config |= task.stage_config("extract", cfg)
    outputs = {
        "features.parquet": OutputSchema(task.features_schema, task.features_extra),
        "frames.parquet": OutputSchema(FRAMES, allow_extra=False, optional=True),
    }
    return StagePlan("extract", run_dir / STAGE_DIR, inputs, config, outputs)


@dataclass(frozen=True)
class _EpisodeJob:
    """One episode for the task's ``features`` hook (pickled to a pool or Dask worker)."""

    cfg: Config
    episode_id: str
    index: int
    src: Path


def _features(job: _EpisodeJob) -> EpisodeFeatures | str:
    """Return the episode's features, or the message of the InputError it raised."""
    try:
        return get_task(job.cfg.task).features(
            job.cfg, EpisodeSignals(job.episode_id, job.src / job.episode_id)
        )
    except InputError as exc:
        return str(exc)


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

    def build(tmp: Path) -> dict[str, object]:
        episodes = read_table(src / "episodes.parquet").to_pandas()
        tables: list[pd.DataFrame] = []
        frame_rows: list[dict[str, Any]] = []
        per_episode: dict[str, Json] = {}
        skipped: list[str] = []
        warnings: list[str] = []
        jobs = [
            _EpisodeJob(cfg, str(row.episode_id), int(row.episode_index), src)
            for row in episodes.itertuples()
        ]
        samples = float(episodes["duration_s"].sum()) * cfg.extract.rate_hz
        if samples >= LARGE_SAMPLES:
            announce(
                f"extract: {len(jobs)} episodes at {cfg.extract.rate_hz:g} Hz = "
                f"{amount(samples)} samples (extract.rate_hz)"
            )
        for job, res in zip(
            jobs, map_ordered(_features, jobs, cfg.executor, "episodes"), strict=True
        ):
            if isinstance(res, str):
                if not keep_going:
                    raise InputError(res)
                skipped.append(res)
                continue
            ep = res
            for prefix, pose in ep.frames.items():
                frame_rows.append(
                    {"episode_index": job.index, "frame": ep.frame_names[prefix], "prefix": prefix}
                    | dict(zip(_POSE_COLS, map(float, pose), strict=True))
                )
            ep.table.insert(0, "episode_index", job.index)
            tables.append(ep.table)
            said = ep.stats.pop("warnings", [])  # what the task did with bad data
            warnings += [f"episode {job.episode_id}: {w}" for w in as_list(said)]
            per_episode[job.episode_id] = ep.stats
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
        metrics: dict[str, object] = {"episodes": per_episode}
        metrics |= task.extract_metrics(cfg, features)
        fields: dict[str, object] = {"metrics": metrics, "skipped": skipped}
        return fields | ({"warnings": warnings} if warnings else {})

    return run_stage(plan(cfg, run_dir, keep_going), build, force)
