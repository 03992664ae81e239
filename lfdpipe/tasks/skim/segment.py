"""Skim segmentation: T1/T2/T3 from tool height, task frames and rest, then a DTW phase.

The ``frames`` segmenter runs on the 100 Hz samples and the episode's task frames; then
each sub-task of each demonstration is aligned by DTW (:mod:`lfdpipe.signal.dtw`) onto
the demonstration of median duration, in the frame the sub-task starts from, and the
aligned phase in [0, 1] is stored per sample (``phase``) for time-driven GMR.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from lfdpipe.errors import InputError
from lfdpipe.schemas import read_table
from lfdpipe.segment.agreement import agreement
from lfdpipe.segment.rules import segment_skim
from lfdpipe.signal.dtw import aligned_phase
from lfdpipe.tasks.base import Segmentation
from lfdpipe.tasks.skim.config import SkimConfig

__all__ = ["segment_subtasks", "RELEVANT_START_FRAME"]

#: The frame each sub-task starts from (its trajectory is aligned in that frame).
RELEVANT_START_FRAME = {"T1": "tp1", "T2": "tp1", "T3": "tp2"}

#: Per sub-task, the (rows, local positions (n, 3)) of every demonstration.
_Parts = dict[str, list[tuple[np.ndarray, np.ndarray]]]


def _episode(
    cfg: SkimConfig, g: pd.DataFrame, fr: pd.DataFrame, ei: int, eid: str, out: Segmentation,
    parts: _Parts,
) -> None:  # fmt: skip
    """Segment one episode into ``out`` and collect its sub-tasks for the alignment."""
    tp1 = fr.loc[cfg.extract.frames[0], ["x", "y", "z"]].to_numpy(dtype=np.float64)
    tp2 = fr.loc[cfg.extract.frames[1], ["x", "y", "z"]].to_numpy(dtype=np.float64)
    s_ = cfg.segment
    try:
        segs = segment_skim(
            g["timestamp"].to_numpy(), g[["x", "y", "z"]].to_numpy(), tp1, tp2,
            cfg.extract.rate_hz, s_.near_m, s_.zinc_band_m, s_.still_mps, s_.cutoff_hz,
        )  # fmt: skip
    except ValueError as exc:
        raise InputError(f"episode {eid}: {exc}") from None
    rows = g.index.to_numpy()
    ts = g["timestamp"].to_numpy()
    for k, s in enumerate(segs):
        out.segments.append(
            {
                "episode_index": ei,
                "segment_index": k,
                "label": s.label,
                "action_index": k + 1,
                "start_frame": s.start,
                "end_frame": s.end,
                "start_s": float(ts[s.start]),
                "end_s": float(ts[s.end - 1]) + 1.0 / cfg.extract.rate_hz,
                "method": cfg.segment.method,
            }
        )
        out.labels[rows[s.start : s.end]] = s.label
        out.action_index[rows[s.start : s.end]] = k + 1
        prefix = RELEVANT_START_FRAME.get(s.label, "tp1")
        local = g[[f"{prefix}.x", f"{prefix}.y", f"{prefix}.z"]].to_numpy()[s.start : s.end]
        parts.setdefault(s.label, []).append((rows[s.start : s.end], local))
    out.episodes[eid] = agreement(out.labels[rows], g["truth"].to_numpy(), ts, ignore=("end",))


def segment_subtasks(
    cfg: SkimConfig, run_dir: Path, feats: pd.DataFrame, ids: dict[int, str]
) -> Segmentation:
    """Segment every demonstration into T1-T3 and add the DTW ``phase`` column."""
    src = run_dir / "02_extract" / "frames.parquet"
    if not src.exists():
        raise InputError(f"{src.parent}: no frames.parquet (run lfd extract)")
    frames = read_table(src).to_pandas()
    out = Segmentation(
        [], np.empty(len(feats), dtype=object), np.zeros(len(feats), dtype=np.int64), {}, {}
    )
    parts: _Parts = {}
    for ei, g in feats.groupby("episode_index", sort=True):
        fr = frames[frames["episode_index"] == ei].set_index("frame")
        _episode(cfg, g, fr, int(str(ei)), str(ids[int(str(ei))]), out, parts)
    phase = np.full(len(feats), np.nan)
    for subtask in parts.values():
        ref = sorted(subtask, key=lambda p: len(p[0]))[len(subtask) // 2][1]
        for rows_, local in subtask:
            phase[rows_] = aligned_phase(local, ref)
    out.columns["phase"] = phase
    return out
