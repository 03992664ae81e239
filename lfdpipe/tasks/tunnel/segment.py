"""Tunnel segmentation: the route's actions from the 10 Hz commanded speeds.

The ``commands`` segmenter runs on each episode's ``cmd_vel`` (so boundaries are as
sharp as the commands), and each 1 Hz decision row takes the segment in force at its
time. The annotation is only compared with the result, at the command rate.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lfdpipe.errors import InputError
from lfdpipe.schemas import read_table
from lfdpipe.segment.agreement import agreement
from lfdpipe.segment.rules import Segment, segment_commands
from lfdpipe.tasks.base import Segmentation
from lfdpipe.tasks.tunnel.config import TunnelConfig

__all__ = ["segment_tunnel"]


def _commands(cfg: TunnelConfig, run_dir: Path, eid: str) -> tuple[list[Segment], np.ndarray]:
    cmd_path = run_dir / "01_ingest" / eid / "cmd_vel.parquet"
    if not cmd_path.exists():
        raise InputError(f"episode {eid}: no cmd_vel in {cmd_path.parent} (run lfd ingest)")
    cmd = read_table(cmd_path).to_pandas()
    t_cmd = cmd["t_ns"].to_numpy()
    s = cfg.segment
    segs = segment_commands(
        (t_cmd - t_cmd[0]) / 1e9,
        cmd["linear.x"].to_numpy(),
        cmd["angular.z"].to_numpy(),
        s.lsp_mps,
        s.asp_dps,
        s.min_segment_s,
        s.uturn_deg,
    )
    return segs, t_cmd


def _score(
    run_dir: Path,
    eid: str,
    segs: list[Segment],
    t_cmd: np.ndarray,
    t0: int,
    decision_labels: np.ndarray,
    decision_truth: np.ndarray,
) -> dict[str, Any]:
    """Agreement with the annotation, measured at the command rate."""
    score: dict[str, Any] = {"segments": len(segs)}
    note_path = run_dir / "01_ingest" / eid / "annotation.parquet"
    if not note_path.exists():
        return score
    note = read_table(note_path).to_pandas()
    t_note = note["t_ns"].to_numpy()
    truth_cmd = np.array([json.loads(d)["action"] for d in note["data"]], dtype=object)[
        np.clip(np.searchsorted(t_note, t_cmd, side="right") - 1, 0, None)
    ]
    lab_cmd = np.array([s.label for s in segs for _ in range(s.end - s.start)], dtype=object)
    score = agreement(lab_cmd, truth_cmd, (t_cmd - t0) / 1e9) | score
    score["decision_agreement"] = round(float(np.mean(decision_labels == decision_truth)), 5)
    return score


def segment_tunnel(
    cfg: TunnelConfig, run_dir: Path, feats: pd.DataFrame, ids: dict[int, str]
) -> Segmentation:
    """Segment every episode's commands; each decision row takes the segment in force."""
    seg_rows: list[dict[str, Any]] = []
    labels = np.empty(len(feats), dtype=object)
    action = np.zeros(len(feats), dtype=np.int64)
    per_episode: dict[str, Any] = {}
    for ei, g in feats.groupby("episode_index", sort=True):
        eid = str(ids[int(str(ei))])
        rows = g.index.to_numpy()
        t_row = g["t_ns"].to_numpy()
        segs, t_cmd = _commands(cfg, run_dir, eid)
        t0 = int(t_row[0] - round(g["timestamp"].iloc[0] * 1e9))
        bounds_ns = np.array([t_cmd[s.start] for s in segs] + [t_cmd[-1] + 1])
        which = np.clip(np.searchsorted(bounds_ns, t_row, side="right") - 1, 0, len(segs) - 1)
        for k, s in enumerate(segs):
            frame_idx = np.flatnonzero(which == k)
            seg_rows.append(
                {
                    "episode_index": int(str(ei)),
                    "segment_index": k,
                    "label": s.label,
                    "action_index": k + 1,
                    "start_frame": int(frame_idx[0]) if frame_idx.size else -1,
                    "end_frame": int(frame_idx[-1] + 1) if frame_idx.size else -1,
                    "start_s": (int(bounds_ns[k]) - t0) / 1e9,
                    "end_s": (int(bounds_ns[k + 1]) - t0) / 1e9,
                    "method": cfg.segment.method,
                }
            )
        labels[rows] = [segs[k].label for k in which]
        action[rows] = which + 1
        per_episode[eid] = _score(
            run_dir, eid, segs, t_cmd, t0, labels[rows], g["truth"].to_numpy()
        )
    return Segmentation(seg_rows, labels, action, {}, per_episode)
