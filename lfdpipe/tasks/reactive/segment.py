"""Reactive segmentation: the demonstrated action of every decision, cut into runs.

With ``actions.source = "labels"`` the action is the operator's label (read by extract);
with ``"commands"`` it is cut from the command in force: ``forward`` above
``lsp_mps``, else ``turn_left``/``turn_right`` beyond ``asp_dps``, else ``stop``. Runs
shorter than ``min_segment_s`` join the run before them. The scoring-only ``truth`` is
compared with the result, never used to make it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from lfdpipe.errors import InputError
from lfdpipe.segment.agreement import agreement
from lfdpipe.tasks.base import Segmentation
from lfdpipe.tasks.reactive.config import ReactiveConfig

__all__ = ["segment_reactive", "actions_from_commands"]


def actions_from_commands(
    lsp: np.ndarray, asp: np.ndarray, lsp_mps: float, asp_dps: float
) -> np.ndarray:
    """Label each command (m/s, rad/s): forward, turn_left, turn_right or stop."""
    thr = math.radians(asp_dps)
    out = np.where(asp > thr, "turn_left", np.where(asp < -thr, "turn_right", "stop"))
    return np.where(lsp > lsp_mps, "forward", out).astype(object)


def _merge_short(labels: np.ndarray, t_s: np.ndarray, min_s: float) -> np.ndarray:
    out = labels.copy()
    if min_s <= 0 or len(out) < 2:
        return out
    starts = np.flatnonzero(np.r_[True, out[1:] != out[:-1]])
    ends = np.r_[starts[1:], len(out)]
    for a, b in zip(starts[1:], ends[1:], strict=True):
        dur = (t_s[b - 1] - t_s[a]) if b < len(out) else math.inf
        if dur < min_s:
            out[a:b] = out[a - 1]
    return out


def segment_reactive(
    cfg: ReactiveConfig, features: pd.DataFrame, episode_ids: dict[int, str]
) -> Segmentation:
    """Cut every episode into runs of one action.

    Raises
    ------
    InputError
        Naming the episode when decisions have no demonstrated action.
    """
    a = cfg.actions
    n = len(features)
    labels = np.empty(n, dtype=object)
    action_index = np.zeros(n, dtype=np.int64)
    segments: list[dict[str, Any]] = []
    per_episode: dict[str, Any] = {}
    for key, rows in features.groupby("episode_index", sort=True).indices.items():
        ei = int(str(key))
        eid = episode_ids.get(ei, str(ei))
        part = features.iloc[rows]
        t_s = part["timestamp"].to_numpy(dtype=np.float64)
        if a.source == "commands":
            lab = actions_from_commands(
                part["lsp"].to_numpy(), part["asp"].to_numpy(), a.lsp_mps, a.asp_dps
            )
        else:
            lab = part["action"].to_numpy(dtype=object)
            valid = np.flatnonzero(~pd.isna(lab))
            if not valid.size:
                raise InputError(f"episode {eid}: no {a.signal} label at any decision")
            # decisions before the first label take the first one (the operator's start)
            lab[: valid[0]] = lab[valid[0]]
        lab = _merge_short(lab, t_s, cfg.segment.min_segment_s)
        starts = np.flatnonzero(np.r_[True, lab[1:] != lab[:-1]])
        ends = np.r_[starts[1:], len(lab)]
        run = np.zeros(len(lab), dtype=np.int64)
        for j, (s, e) in enumerate(zip(starts, ends, strict=True)):
            run[s:e] = j + 1
            segments.append(
                {
                    "episode_index": ei,
                    "segment_index": j,
                    "label": str(lab[s]),
                    "action_index": j + 1,
                    "start_frame": int(part["frame_index"].iloc[s]),
                    "end_frame": int(part["frame_index"].iloc[e - 1]) + 1,
                    "start_s": float(t_s[s]),
                    "end_s": float(t_s[e - 1]),
                    "method": f"actions:{a.source}",
                }
            )
        labels[rows] = lab
        action_index[rows] = run
        ep: dict[str, Any] = {"segments": len(starts)}
        truth = part["truth"].to_numpy(dtype=object)
        if a.truth and not pd.isna(truth).all():
            ep |= agreement(lab, truth, t_s)
        per_episode[eid] = ep
    return Segmentation(segments, labels, action_index, episodes=per_episode)
