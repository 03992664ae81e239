"""``lfd segment``: every episode cut into labelled segments by the task's segmenter.

The shell reads ``02_extract/features.parquet``, calls the task's ``segment`` hook
(reactive: actions from the labels or the commands; skim: sub-tasks T1-T3 with a DTW phase),
and writes ``03_segment/segments.parquet`` (``episode_index, segment_index, label,
action_index, start_frame, end_frame`` (exclusive), ``start_s, end_s, method``) and
``03_segment/features.parquet`` (the extract table plus ``segment``, ``action_index``
and the task's extra columns). The annotation is never read by the rules; it is only
compared with their result: the share of samples whose segment equals the annotation
and the distance of every boundary to the annotated one go to the manifest.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from lfdpipe._configload import to_plain
from lfdpipe.config import Config
from lfdpipe.documents import Json
from lfdpipe.errors import InputError
from lfdpipe.schemas import SEGMENTED, SEGMENTS, OutputSchema, read_table, write_table
from lfdpipe.stages._manifest import file_record
from lfdpipe.stages._runner import StagePlan, run_stage
from lfdpipe.tasks import get_task

__all__ = ["segment", "plan", "STAGE_DIR"]

STAGE_DIR = "03_segment"


def plan(cfg: Config, run_dir: Path) -> StagePlan:
    """Return the stage folder, input records and config this stage would run with."""
    task = get_task(cfg.task)
    src = run_dir / "02_extract"
    inputs = [file_record(f, run_dir) for f in sorted(src.glob("*.parquet"))]
    inputs += [file_record(f, run_dir) for f in task.extra_inputs(cfg, "segment", run_dir)]
    config: dict[str, Json] = {"task": cfg.task, "segment": to_plain(cfg.segment)}
    config |= task.stage_config("segment", cfg)
    outputs = {
        "segments.parquet": OutputSchema(SEGMENTS, allow_extra=False),
        "features.parquet": OutputSchema(SEGMENTED),
    }
    return StagePlan("segment", run_dir / STAGE_DIR, inputs, config, outputs)


def _summary(cfg: Config, per_episode: dict[str, Any]) -> dict[str, Any]:
    errs = [v.get("max_boundary_error_s") for v in per_episode.values()]
    shares = [v.get("agreement") for v in per_episode.values() if v.get("agreement") is not None]
    return {
        "agreement_min": min(shares) if shares else None,
        "agreement_mean": round(float(np.mean(shares)), 5) if shares else None,
        "max_boundary_error_s": max((e for e in errs if e is not None), default=None),
        "boundary_tolerance_s": cfg.segment.boundary_tolerance_s,
        "episodes_with_all_boundaries": sum(1 for e in errs if e is not None),
    }


def segment(cfg: Config, run_dir: Path, force: bool = False) -> dict[str, Any]:
    """Run the segment stage on ``02_extract`` into ``03_segment``; return the manifest."""
    src = run_dir / "02_extract"
    if not (src / "features.parquet").exists():
        raise InputError(f"{src}: no features (run lfd extract first)")
    task = get_task(cfg.task)

    def build(tmp: Path) -> dict[str, object]:
        feats = read_table(src / "features.parquet").to_pandas()
        episodes = read_table(run_dir / "01_ingest" / "episodes.parquet").to_pandas()
        ids = {
            int(i): str(e)
            for i, e in zip(episodes["episode_index"], episodes["episode_id"], strict=True)
        }
        seg = task.segment(cfg, run_dir, feats, ids)
        out = feats.copy()
        out["segment"] = seg.labels
        out["action_index"] = seg.action_index
        for name, values in seg.columns.items():
            out[name] = values
        write_table(pa.Table.from_pylist(seg.segments), SEGMENTS, tmp / "segments.parquet")
        table = pa.Table.from_pandas(out, preserve_index=False)
        table = table.replace_schema_metadata({b"lfdpipe.schema_version": b"1"})
        pq.write_table(table, tmp / "features.parquet", compression="zstd")
        return {"metrics": {"summary": _summary(cfg, seg.episodes), "episodes": seg.episodes}}

    return run_stage(plan(cfg, run_dir), build, force)
