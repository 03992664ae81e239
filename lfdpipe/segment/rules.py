"""Segmenters: from signals (never from the annotation) to labelled intervals.

- ``commands`` (tunnel): each command of ``cmd_vel`` is forward (``lsp > lsp_mps``),
  turning (``|asp| > asp_dps``, not moving forward) or stop; runs of one class form
  segments, runs shorter than ``min_segment_s`` join their predecessor, and a turning
  segment is named by the angle it sweeps (integral of asp): beyond ``uturn_deg`` a
  ``u_turn``, otherwise ``turn_left`` / ``turn_right`` by sign. Segments are numbered
  along the route (the paper's actions 1-9).
  (The frame-skill family's rules - reach, rest, height, arrive, leave, end - are
  :mod:`lfdpipe.tasks.frameskill.segment`.)

It returns segments as (label, start, end) with ``end`` exclusive, in sample indices
of the signal it was given.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["Segment", "segment_commands", "describe"]

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Segment:
    """One labelled interval [start, end) of sample indices."""

    label: str
    start: int
    end: int
    angle_deg: float = 0.0


def segment_commands(
    t_s: npt.ArrayLike,
    lsp: npt.ArrayLike,
    asp: npt.ArrayLike,
    lsp_mps: float = 0.3,
    asp_dps: float = 3.0,
    min_segment_s: float = 1.0,
    uturn_deg: float = 135.0,
) -> list[Segment]:
    """Segment a command stream (times in s, lsp in m/s, asp in rad/s) into actions."""
    t = np.asarray(t_s, dtype=np.float64)
    v = np.asarray(lsp, dtype=np.float64)
    w = np.asarray(asp, dtype=np.float64)
    if t.size == 0:
        return []
    kind = np.where(v > lsp_mps, 0, np.where(np.abs(np.degrees(w)) > asp_dps, 1, 2))
    edges = np.flatnonzero(np.diff(kind)) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [t.size]])
    dt = np.diff(np.concatenate([t, [t[-1] + (t[-1] - t[-2] if t.size > 1 else 0.1)]]))
    runs: list[list[int]] = []
    for s, e in zip(starts, ends, strict=True):
        dur = float(t[e - 1] + dt[e - 1] - t[s])
        if runs and (dur < min_segment_s or kind[s] == kind[runs[-1][0]]):
            runs[-1][1] = e
        else:
            runs.append([int(s), int(e)])
    # a short first run may have swallowed nothing; merge equal neighbours again
    merged: list[list[int]] = []
    for s, e in runs:
        if merged and kind[s] == kind[merged[-1][0]]:
            merged[-1][1] = e
        else:
            merged.append([s, e])
    out = []
    for s, e in merged:
        k = kind[s]
        angle = float(np.degrees(np.sum(w[s:e] * dt[s:e])))
        if k == 0:
            label = "forward"
        elif k == 2:
            label = "stop"
        elif abs(angle) > uturn_deg:
            label = "u_turn"
        else:
            label = "turn_left" if angle > 0 else "turn_right"
        out.append(Segment(label, s, e, round(angle, 2)))
    return out


def describe(segments: list[Segment]) -> list[dict[str, Any]]:
    """Plain dicts of segments (for manifests and tests)."""
    return [s.__dict__ for s in segments]
