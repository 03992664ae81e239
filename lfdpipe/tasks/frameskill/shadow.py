"""Shadow mode for the frame-skill family: the skill along new logs, beside the operator.

Each log's tool pose on the common clock and its frames (``lfd extract``'s) go through
:class:`~.runtime.FrameSkillPolicy`, planned for the log's frames. The skill and the
operator take their own time (the skill retimed for the arm, the operator at a
person's pace), so the two are compared at the same share of the work: of each
sub-task - the log's annotation (``/annotation``) where it names them all, else the
sub-tasks' rules cut the operator's path as ``lfd segment`` does - or, where neither
gives them all, of the cycle. Per sample: the skill's sub-task there (beside the
operator's) and the operator's tool against the skill's path in that sub-task - the
distance to its nearest point, in m and as the monitor's Mahalanobis distance under its
GMR covariance, with the monitor's warning. The cycle times are listed per log.
"""

from __future__ import annotations

import math
from typing import NotRequired, TypedDict

import numpy as np
import numpy.typing as npt
import pandas as pd

from lfdpipe.errors import InputError
from lfdpipe.io.episode import EpisodeSignals
from lfdpipe.report.document import Table
from lfdpipe.sim.arm_exec import envelope_distance
from lfdpipe.tasks.base import Shadow
from lfdpipe.tasks.frameskill.config import WORLD, FrameSkillConfig
from lfdpipe.tasks.frameskill.features import frameskill_features
from lfdpipe.tasks.frameskill.runtime import FrameSkillPolicy, ToolObservation
from lfdpipe.tasks.frameskill.segment import subtask_ends

__all__ = [
    "frameskill_shadow", "operator_subtasks", "SHADOW_COLUMNS", "FrameSkillShadow",
    "SubtaskShadow", "CycleTimes",
]  # fmt: skip

#: The columns of ``08_act/decisions.parquet`` for a frame skill.
SHADOW_COLUMNS = (
    "episode", "t_s", "skill_t_s", "subtask", "operator_subtask", "skill_x", "skill_y",
    "skill_z", "operator_x", "operator_y", "operator_z", "distance_m", "mahalanobis",
    "deviation_warning",
)  # fmt: skip


def operator_subtasks(
    cfg: FrameSkillConfig, feats: pd.DataFrame, frames: dict[str, np.ndarray], eid: str
) -> tuple[np.ndarray, str]:
    """Return the operator's sub-task at every sample and where it comes from.

    The log's annotation when it names every sub-task (``"annotation"``); else the
    sub-tasks' rules, cutting the path exactly as ``lfd segment`` does (``"rules"``: the
    rest after the last one is labelled with it); else none (``"none"``: a rule that
    does not fire in the log).
    """
    names = list(cfg.skill.subtasks)
    truth = feats["truth"].to_numpy(dtype=object)
    if {x for x in truth if x is not None} == set(names):
        return truth, "annotation"
    labels = np.full(len(feats), None, dtype=object)
    try:
        ends = subtask_ends(
            cfg.skill, cfg.segment.cutoff_hz, cfg.extract.rate_hz, feats, frames, eid
        )
    except InputError:
        return labels, "none"
    start = 0
    for name, end in zip(names, ends, strict=True):
        labels[start : end + 1] = name
        start = end + 1
    labels[start:] = names[-1]
    return labels, "rules"


def _episode_rows(policy: FrameSkillPolicy, ep: EpisodeSignals) -> tuple[pd.DataFrame, float, str]:
    cfg = policy.cfg
    feats, _, frames = frameskill_features(cfg.extract, cfg.skill, ep)
    poses = {k: v for k, v in frames.items() if k != WORLD}
    ts = feats["timestamp"].to_numpy(dtype=np.float64)
    xyz = feats[["x", "y", "z"]].to_numpy(dtype=np.float64)
    truth, source = operator_subtasks(cfg, feats, frames, ep.episode_id)
    planned = policy.start(poses)  # planned for the log's frames
    skill_s = (len(planned.traj.pos) - 1) / policy.rate_hz
    skill_at = _aligned(ts, truth, planned.traj.label, policy.rate_hz)
    traj = planned.traj
    mean = traj.pos if traj.mean is None else traj.mean
    label = np.asarray(traj.label, dtype=object)
    c = policy.control
    rows = []
    for i in range(len(ts)):
        at = float(skill_at[i])
        d = policy.act(ToolObservation(at, xyz[i]))
        # the skill's path where it is nearest the operator's tool, in the sub-task the
        # skill is in at that share of the work: the tube the monitor would hold it to
        own = np.flatnonzero(label == d.subtask)
        j = int(own[np.argmin(np.linalg.norm(mean[own] - xyz[i], axis=1))])
        off = xyz[i] - mean[j]
        dist = float(np.linalg.norm(off))
        m = envelope_distance(off, traj.cov[j]) if traj.cov is not None else math.nan
        rows.append({
            "episode": ep.episode_id, "t_s": float(ts[i]), "skill_t_s": round(at, 6),
            "subtask": d.subtask, "operator_subtask": truth[i],
            **{f"skill_{a}": float(mean[j, k]) for k, a in enumerate("xyz")},
            **{f"operator_{a}": float(xyz[i, k]) for k, a in enumerate("xyz")},
            "distance_m": dist, "mahalanobis": m,
            "deviation_warning": bool(m > c.deviation_limit and dist > c.min_deviation_m),
        })  # fmt: skip
    return pd.DataFrame(rows, columns=list(SHADOW_COLUMNS)), skill_s, source


def _spans(labels: npt.ArrayLike, t: np.ndarray) -> dict[str, tuple[float, float]]:
    """Return each label's first and last time (a sub-task's span)."""
    lab = np.asarray(labels, dtype=object)
    out = {}
    for name in dict.fromkeys(x for x in lab if x is not None):
        idx = np.flatnonzero(lab == name)
        out[str(name)] = (float(t[idx[0]]), float(t[idx[-1]]))
    return out


def _aligned(
    ts: np.ndarray, truth: np.ndarray, skill_labels: list[str], rate_hz: float
) -> np.ndarray:
    """Return, per operator sample, the skill's time at the same share of the work.

    With the operator's every sub-task known (``truth``: annotated or cut by the rules):
    the same share of that sub-task (each from its first to its last sample); else of
    the whole cycle.
    """
    t_skill = np.arange(len(skill_labels)) / rate_hz
    mine, theirs = _spans(skill_labels, t_skill), _spans(truth, ts)
    if set(theirs) != set(mine) or len(theirs) == 0:
        scale = t_skill[-1] / float(ts[-1]) if ts[-1] > 0 else 1.0
        return ts * scale
    # piecewise linear through each sub-task's start and end, in the skill's order
    knots_op, knots_sk = [], []
    for name, (a, b) in mine.items():
        c, d = theirs[name]
        knots_op += [c, d]
        knots_sk += [a, b]
    order = np.argsort(knots_op, kind="stable")
    out = np.interp(ts, np.asarray(knots_op)[order], np.asarray(knots_sk)[order])
    return np.asarray(out, dtype=np.float64)


class SubtaskShadow(TypedDict):
    """The operator's tool against the skill's path in one sub-task."""

    samples: int
    median_distance_m: float
    p95_distance_m: float
    warnings: int
    subtask_agreement: NotRequired[float]  # where the logs are annotated


class CycleTimes(TypedDict):
    """One log's cycle: the operator's and the skill's (s), where its sub-tasks came from."""

    episode: str
    operator_s: float
    skill_s: float
    subtasks_from: str  # the log's annotation, the sub-tasks' rules, or none


class FrameSkillShadow(TypedDict):
    """``shadow.json``'s frame-skill part."""

    episodes: int
    samples: int
    per_subtask: dict[str, SubtaskShadow]
    deviation_warnings: int
    cycle_times: list[CycleTimes]


def frameskill_shadow(policy: FrameSkillPolicy, episodes: list[EpisodeSignals]) -> Shadow:
    """Run the skill along the episodes; return the samples, the agreement, the section."""
    parts: list[pd.DataFrame] = []
    times: list[CycleTimes] = []
    for ep in episodes:
        rows, skill_s, source = _episode_rows(policy, ep)
        parts.append(rows)
        op_s = round(float(rows["t_s"].iloc[-1]), 3)
        times.append({
            "episode": ep.episode_id, "operator_s": op_s, "skill_s": round(skill_s, 3),
            "subtasks_from": source,
        })  # fmt: skip
    rows = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=SHADOW_COLUMNS)
    per: dict[str, SubtaskShadow] = {}
    for sub in policy.meta["subtasks"]:
        own = rows[rows["subtask"] == sub]
        if not len(own):
            continue
        dist = own["distance_m"].to_numpy()
        entry: SubtaskShadow = {
            "samples": len(own), "median_distance_m": round(float(np.median(dist)), 4),
            "p95_distance_m": round(float(np.percentile(dist, 95)), 4),
            "warnings": int(own["deviation_warning"].sum()),
        }  # fmt: skip
        known = own[own["operator_subtask"].notna()]
        if len(known):
            entry["subtask_agreement"] = round(float((known["operator_subtask"] == sub).mean()), 4)
        per[sub] = entry
    summary: FrameSkillShadow = {
        "episodes": len(episodes), "samples": len(rows), "per_subtask": per,
        "deviation_warnings": int(rows["deviation_warning"].sum()), "cycle_times": times,
    }  # fmt: skip
    return Shadow(rows, summary, _section(summary))


def _section(s: FrameSkillShadow) -> list[Table]:
    rows = []
    for sub, v in s["per_subtask"].items():
        agreed = v.get("subtask_agreement")
        rows.append((
            sub, str(v["samples"]), _mm(v["median_distance_m"]), _mm(v["p95_distance_m"]),
            str(v["warnings"]), "-" if agreed is None else f"{100 * agreed:.1f} %",
        ))  # fmt: skip
    note = (
        f"{s['samples']} samples along {s['episodes']} logs: the operator's tool against the "
        "skill's path in the sub-task the skill is in at the same share of the work; "
        f"{s['deviation_warnings']} of them beyond the monitor's deviation limit."
    )
    head = ("sub-task", "samples", "median distance", "p95 distance", "beyond limit",
            "sub-task agreed")  # fmt: skip
    cycles = [
        (t["episode"], str(t["operator_s"]), str(t["skill_s"]), t["subtasks_from"])
        for t in s["cycle_times"]
    ]
    cols = ("log", "operator's cycle s", "skill's cycle s", "operator's sub-tasks from")
    return [
        Table("the operator against the skill's path", head, rows, note),
        Table("cycle times", cols, cycles, ""),
    ]


def _mm(v: float) -> str:
    return "-" if math.isnan(v) else f"{1000 * v:.1f} mm"
