"""Reactive segmentation: the demonstrated action of every decision, cut into runs.

``method = "actions"`` cuts the decisions' own action: with ``actions.source =
"labels"`` the operator's label (read by extract); with ``"commands"`` the command in
force at each decision: ``forward`` above ``lsp_mps``, else ``turn_left``/``turn_right``
beyond ``asp_dps``, else ``stop``. Runs shorter than ``min_segment_s`` join the run
before them.

``method = "commands"`` cuts the command stream itself, at its own rate
(:func:`~lfdpipe.segment.rules.segment_commands`: boundaries as sharp as the commands,
however slow the decisions), a turn sweeping more than ``uturn_deg`` being a ``u_turn``;
each decision takes the segment in force at its time, and the segments' times are the
commands'. This is what a policy that holds an action for its demonstrated duration or
turns through its demonstrated angle learns from.

The scoring-only ``truth`` is compared with the result, never used to make it (with
``"commands"`` at the command rate, and at the decisions as ``decision_agreement``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lfdpipe.errors import InputError
from lfdpipe.io.episode import EpisodeSignals, annotation_labels
from lfdpipe.schemas import SegmentRow
from lfdpipe.segment.agreement import agreement
from lfdpipe.segment.rules import Segment, segment_commands
from lfdpipe.tasks.base import Segmentation
from lfdpipe.tasks.reactive.config import ReactiveConfig

__all__ = ["segment_reactive", "actions_from_commands", "CommandCut", "segment_command_stream"]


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


@dataclass(frozen=True)
class CommandCut:
    """How :func:`segment_command_stream` cuts an episode's command stream.

    ``signal`` is the commands' signal (a ``geometry_msgs/Twist``: ``linear.x``,
    ``angular.z``; without it the ``table`` signal's ``lsp``/``asp`` columns);
    ``truth`` the scoring-only annotation signal ("" for none); ``uturn_deg`` 0 for no
    U-turns; ``method`` what ``segments.parquet`` records.
    """

    signal: str
    lsp_mps: float
    asp_dps: float
    min_segment_s: float
    uturn_deg: float
    truth: str
    method: str


def _command_stream(folder: Path, eid: str, signal: str) -> tuple[np.ndarray, ...]:
    """Return the episode's command times (ns), linear (m/s) and angular (rad/s) speeds."""
    ep = EpisodeSignals(eid, folder)
    cmd, cols = ep.get(signal), ("linear.x", "angular.z")
    if cmd is None or not set(cols) <= set(cmd.columns):
        cmd, cols = ep.get("table"), ("lsp", "asp")
    if cmd is None or not set(cols) <= set(cmd.columns) or not len(cmd):
        raise InputError(
            f"episode {eid}: no {signal} in {folder} (segment.method = 'commands' cuts the "
            "commanded speeds: a geometry_msgs/Twist signal or lsp/asp columns; run lfd ingest)"
        )
    return (
        cmd["t_ns"].to_numpy(),
        cmd[cols[0]].to_numpy(dtype=np.float64),
        cmd[cols[1]].to_numpy(dtype=np.float64),
    )


def _score_commands(
    folder: Path,
    cut: CommandCut,
    segs: list[Segment],
    t_cmd: np.ndarray,
    t0: int,
    decision_labels: np.ndarray,
    decision_truth: np.ndarray,
) -> dict[str, Any]:
    """Agreement with the truth annotation, measured at the command rate."""
    score: dict[str, Any] = {"segments": len(segs)}
    note = EpisodeSignals(folder.name, folder).get(cut.truth) if cut.truth else None
    if note is None:
        return score
    t_note, labels = annotation_labels(note, "action")
    truth_cmd = labels[np.clip(np.searchsorted(t_note, t_cmd, side="right") - 1, 0, None)]
    lab_cmd = np.array([s.label for s in segs for _ in range(s.end - s.start)], dtype=object)
    score = agreement(lab_cmd, truth_cmd, (t_cmd - t0) / 1e9) | score
    score["decision_agreement"] = round(float(np.mean(decision_labels == decision_truth)), 5)
    return score


def segment_command_stream(
    cut: CommandCut, run_dir: Path, features: pd.DataFrame, episode_ids: dict[int, str]
) -> Segmentation:
    """Cut every episode's command stream; each decision row takes the segment in force.

    Raises
    ------
    InputError
        Naming the episode when it has no command stream.
    """
    seg_rows: list[SegmentRow] = []
    labels = np.empty(len(features), dtype=object)
    action = np.zeros(len(features), dtype=np.int64)
    per_episode: dict[str, Any] = {}
    uturn = cut.uturn_deg if cut.uturn_deg > 0 else math.inf
    for ei, g in features.groupby("episode_index", sort=True):
        eid = str(episode_ids.get(int(str(ei)), str(ei)))
        folder = run_dir / "01_ingest" / eid
        rows = g.index.to_numpy()
        t_row = g["t_ns"].to_numpy()
        t_cmd, lsp, asp = _command_stream(folder, eid, cut.signal)
        segs = segment_commands(
            (t_cmd - t_cmd[0]) / 1e9, lsp, asp, cut.lsp_mps, cut.asp_dps, cut.min_segment_s, uturn
        )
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
                    "method": cut.method,
                }
            )
        labels[rows] = [segs[k].label for k in which]
        action[rows] = which + 1
        per_episode[eid] = _score_commands(
            folder, cut, segs, t_cmd, t0, labels[rows], g["truth"].to_numpy()
        )
    return Segmentation(seg_rows, labels, action, {}, per_episode)


def segment_reactive(
    cfg: ReactiveConfig, run_dir: Path, features: pd.DataFrame, episode_ids: dict[int, str]
) -> Segmentation:
    """Cut every episode into runs of one action (``[segment] method``).

    Raises
    ------
    InputError
        Naming the episode when decisions have no demonstrated action, or (``method =
        "commands"``) it has no command stream or cuts an action not in the vocabulary.
    """
    a = cfg.actions
    if cfg.segment.method == "commands":
        sg = cfg.segment
        cut = CommandCut(
            a.command_signal, a.lsp_mps, a.asp_dps, sg.min_segment_s, sg.uturn_deg, a.truth,
            "commands",
        )  # fmt: skip
        out = segment_command_stream(cut, run_dir, features, episode_ids)
        unknown = sorted({str(x) for x in out.labels} - set(a.actions))
        if unknown:
            raise InputError(
                f"segment.method = 'commands' cut the action {unknown[0]!r}, which is not in "
                f"[actions] vocabulary {', '.join(a.actions)}"
            )
        return out
    n = len(features)
    labels = np.empty(n, dtype=object)
    action_index = np.zeros(n, dtype=np.int64)
    segments: list[SegmentRow] = []
    per_episode: dict[str, Any] = {}
    period = 1.0 / cfg.extract.rate_hz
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
                    # exclusive, as end_frame: the next run's first decision (the last
                    # run: one decision period after its last decision)
                    "end_s": float(t_s[e]) if e < len(lab) else float(t_s[-1]) + period,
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
