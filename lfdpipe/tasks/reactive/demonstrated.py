"""What the demonstrations show about a mobile robot's actions, for the closed loop.

Pure functions of the segmented features and ``segments.parquet``: the median angle each
turning action sweeps, the shortest segment of each action, which action follows which,
the route (the most common action sequence of the episodes that run the whole route) and
the width the side sensors read between two walls. A driver that holds an action for a
fraction of its demonstrated duration, turns through its demonstrated angle, allows only
demonstrated transitions or adapts to a wider or narrower drift reads them from the model.
"""

from __future__ import annotations

from typing import TypedDict

import numpy as np
import pandas as pd

__all__ = [
    "turn_angles", "shortest_segments", "transitions", "route", "side_sum", "SideSum", "SideWidth",
]  # fmt: skip


class SideSum(TypedDict):
    """The demonstrations' width between two walls, as the side sectors read it (m)."""

    side_sum_m: float | None
    walls_within_m: float
    decisions: int


class SideWidth(SideSum):
    """A model's ``side_width``: the width and the two sectors it was read from."""

    sectors: list[str]


def turn_angles(segs: pd.DataFrame | None, actions: list[str], nominal: np.ndarray) -> np.ndarray:
    """Return the median angle (rad) each turning action sweeps: duration x its speed.

    ``nominal`` (A, 2) holds each action's median [linear, angular] command; durations
    come from ``segments.parquet`` (at the command rate when the segmenter cut the
    commands); 0 for actions that do not turn.
    """
    out = np.zeros(len(actions))
    for i, a in enumerate(actions):
        if abs(nominal[i, 1]) < 1e-9 or segs is None:
            continue
        rows = segs[segs["label"] == a]
        if len(rows):
            out[i] = float(np.median(rows["end_s"] - rows["start_s"])) * abs(nominal[i, 1])
    return out


def shortest_segments(segs: pd.DataFrame | None, actions: list[str]) -> np.ndarray:
    """Return the shortest demonstrated segment of each action (s; 0 for none)."""
    out = np.zeros(len(actions))
    if segs is not None:
        for i, a in enumerate(actions):
            d = (segs["end_s"] - segs["start_s"])[segs["label"] == a]
            out[i] = float(d.min()) if len(d) else 0.0
    return out


def transitions(feats: pd.DataFrame, actions: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Return which action follows which in the demonstrations (A, A), and which start (A,).

    ``next[i, j]``: some demonstration goes from action i to action j; ``next[i, i]`` is
    set for every action (an action may go on).
    """
    idx = {a: i for i, a in enumerate(actions)}
    nxt = np.eye(len(actions), dtype=bool)
    first = np.zeros(len(actions), dtype=bool)
    for _, g in feats.groupby("episode_index", sort=True):
        lab = [idx[str(x)] for x in g["segment"]]
        first[lab[0]] = True
        for a, b in zip(lab[:-1], lab[1:], strict=True):
            nxt[a, b] = True
    return nxt, first


def route(feats: pd.DataFrame, flag: str = "flag") -> tuple[list[str], list[int]]:
    """Return the demonstrated action sequence and the episodes that run all of it.

    With a ``flag`` column (the route state machine, which counts the route's events),
    an episode runs the whole route when its flag ends in the last state any episode
    reaches (a correction of ``lfd improve`` covers a stretch of it); without one every
    episode does. The sequence is the most common one among those.
    """
    if flag in feats.columns:
        last = feats.groupby("episode_index", sort=True)[flag].last()
        whole = set(last.index[last == last.max()].tolist())
    else:
        whole = set(feats["episode_index"].unique().tolist())
    seqs: dict[tuple[str, ...], list[int]] = {}
    for e, g in feats.groupby("episode_index", sort=True):
        if e not in whole:
            continue
        lab = g["segment"].to_numpy(dtype=object)
        keep = np.r_[True, lab[1:] != lab[:-1]]
        seqs.setdefault(tuple(str(x) for x in lab[keep]), []).append(int(str(e)))
    best = max(seqs.items(), key=lambda kv: (len(kv[1]), kv[0]))
    return list(best[0]), best[1]


def side_sum(
    feats: pd.DataFrame, left: str, right: str, walls_within_m: float, forward: str = "forward"
) -> SideSum:
    """Return the width the side sectors read between two walls (``left`` + ``right``, m).

    The median over the decisions driving ``forward`` with both side distances closer
    than ``walls_within_m`` (a wall on either side, not a junction or a turn); a closed
    loop measures the drift it drives in by the same rule.
    """
    ld, rd = feats[left].to_numpy(dtype=np.float64), feats[right].to_numpy(dtype=np.float64)
    fwd = feats["segment"].to_numpy() == forward
    walls = (ld < walls_within_m) & (rd < walls_within_m) & fwd
    return {
        "side_sum_m": round(float(np.median(ld[walls] + rd[walls])), 4) if walls.any() else None,
        "walls_within_m": walls_within_m,
        "decisions": int(walls.sum()),
    }
