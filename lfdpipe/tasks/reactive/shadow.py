"""Shadow mode for the reactive family: the policy along new logs, beside the operator.

Each log's scans go through :class:`~.runtime.ReactivePolicy` one by one, as on the
robot (odometry from the log's pose signal where the driver needs it); at each of
``lfd extract``'s decision times the policy's action and command are put beside the
operator's: the logged action label (``actions.source = "labels"``), or else the action
whose command is nearest to the one the operator logged (``"commands"``).
"""

from __future__ import annotations

import math
from typing import TypedDict

import numpy as np
import pandas as pd

from lfdpipe.errors import InputError
from lfdpipe.io.episode import EpisodeSignals
from lfdpipe.report.document import Table
from lfdpipe.signal.resample import planar_pose_at
from lfdpipe.tasks.base import Shadow
from lfdpipe.tasks.reactive.features import reactive_features
from lfdpipe.tasks.reactive.runtime import Odometry, RangeScan, ReactiveDecision, ReactivePolicy
from lfdpipe.tasks.reactive.sensing import readings_from_episode

__all__ = [
    "reactive_shadow", "SHADOW_COLUMNS", "ReactiveShadow", "ActionAgreement", "Disagreement",
]  # fmt: skip

#: The columns of ``08_act/decisions.parquet`` for a reactive policy.
SHADOW_COLUMNS = (
    "episode", "t_s", "action", "operator_action", "agree", "linear_mps", "angular_rps",
    "operator_linear_mps", "operator_angular_rps", "probability", "mahalanobis",
    "deviation_warning",
)  # fmt: skip

#: Disagreements listed in the summary and the report section (the longest first).
_LISTED = 10


def _odometry(ep: EpisodeSignals, t_scan: np.ndarray) -> list[Odometry]:
    """Return the odometry at every scan from the log's ``pose`` signal (an Odometry)."""
    pose = ep.get("pose")
    if pose is None or len(pose) < 2 or "pose.position.x" not in pose.columns:
        raise InputError(
            f"episode {ep.episode_id}: no pose signal (nav_msgs/Odometry) with 2 or more "
            "poses; the driver turns by angle or creeps past openings "
            "(reproduce.commit_turns, reproduce.junction_open_m) and needs odometry"
        )
    x, y, yaw = planar_pose_at(
        pose["t_ns"].to_numpy(), pose["pose.position.x"].to_numpy(),
        pose["pose.position.y"].to_numpy(), pose["pose.orientation.z"].to_numpy(),
        pose["pose.orientation.w"].to_numpy(), t_scan,
    )  # fmt: skip
    dx, dy = np.diff(x, prepend=x[0]), np.diff(y, prepend=y[0])
    dist = np.cumsum(np.hypot(dx, dy))
    dt = np.diff(t_scan, prepend=t_scan[0]) / 1e9
    with np.errstate(invalid="ignore", divide="ignore"):
        v = np.where(dt > 0, (dx * np.cos(yaw) + dy * np.sin(yaw)) / dt, 0.0)
    return [
        Odometry(float(d), float(a), float(s))
        for d, a, s in zip(dist, yaw, np.nan_to_num(v), strict=True)
    ]


def _nearest_action(policy: ReactivePolicy, lsp: np.ndarray, asp: np.ndarray) -> np.ndarray:
    """Return, per logged command, the action whose command is nearest (scaled per axis)."""
    cmds = policy.arrays["action_commands"]
    scale = np.maximum(np.abs(cmds).max(axis=0), 1e-9)
    got = np.column_stack([lsp, asp])
    d2 = (((got[:, None, :] - cmds[None, :, :]) / scale) ** 2).sum(axis=2)
    names = np.array(policy.actions, dtype=object)[np.argmin(d2, axis=1)]
    return np.asarray(np.where(np.isfinite(got).all(axis=1), names, None), dtype=object)


def _episode_rows(policy: ReactivePolicy, ep: EpisodeSignals) -> pd.DataFrame:
    cfg = policy.cfg
    ops, _ = reactive_features(cfg, ep)  # extract's decisions: the operator's at each
    t_scan, raw = readings_from_episode(cfg.sensor, ep)
    odo = _odometry(ep, t_scan) if policy.odometry_needed else None
    t0 = int(t_scan[0])
    policy.reset()
    got: dict[int, ReactiveDecision] = {}
    for j, (t, r) in enumerate(zip(t_scan, raw, strict=True)):
        d = policy.act(RangeScan((int(t) - t0) / 1e9, r, odo[j] if odo else None))
        if d.decided and d.action is not None:
            got[round(d.decision_t_s * 1e9)] = d
    if cfg.actions.source == "labels":
        operator = ops["action"].to_numpy(dtype=object)
    else:
        operator = _nearest_action(policy, ops["lsp"].to_numpy(), ops["asp"].to_numpy())
    rows = []
    for k, t in enumerate(ops["t_ns"].to_numpy()):
        if int(t) - t0 not in got:  # the last decision, due after the last scan
            continue
        d = got[int(t) - t0]
        op = operator[k]
        rows.append({
            "episode": ep.episode_id, "t_s": d.decision_t_s, "action": d.action,
            "operator_action": op, "agree": bool(op == d.action),
            "linear_mps": d.linear_mps, "angular_rps": d.angular_rps,
            "operator_linear_mps": float(ops["lsp"].iloc[k]),
            "operator_angular_rps": float(ops["asp"].iloc[k]),
            "probability": d.probability, "mahalanobis": d.mahalanobis,
            "deviation_warning": d.deviation_warning,
        })  # fmt: skip
    return pd.DataFrame(rows, columns=list(SHADOW_COLUMNS))


class ActionAgreement(TypedDict):
    """How often the policy chose one operator's action, and what it chose instead."""

    decisions: int
    agreed: int
    agreement: float
    policy_chose: dict[str, int]


class Disagreement(TypedDict):
    """A run of decisions where the policy did one thing and the operator another."""

    episode: str
    from_s: float
    to_s: float
    decisions: int
    operator: str | None
    policy: str


class ReactiveShadow(TypedDict):
    """``shadow.json``'s reactive part: the agreement, per action, where they part."""

    episodes: int
    decisions: int
    operator: str
    agreement: float
    per_action: dict[str, ActionAgreement]
    deviation_warnings: int
    disagreements: int
    longest_disagreements: list[Disagreement]


def _stretches(rows: pd.DataFrame) -> list[Disagreement]:
    """Return the runs of decisions where the policy and the operator part, longest first."""
    out: list[Disagreement] = []
    for eid, g in rows.groupby("episode", sort=False):
        off = ~g["agree"].to_numpy()
        t = g["t_s"].to_numpy()
        act, op = g["action"].to_numpy(), g["operator_action"].to_numpy()
        i = 0
        while i < len(off):
            if not off[i]:
                i += 1
                continue
            j = i
            while j + 1 < len(off) and off[j + 1] and act[j + 1] == act[i] and op[j + 1] == op[i]:
                j += 1
            out.append({
                "episode": str(eid), "from_s": round(float(t[i]), 3),
                "to_s": round(float(t[j]), 3), "decisions": j - i + 1,
                "operator": None if op[i] is None else str(op[i]), "policy": str(act[i]),
            })  # fmt: skip
            i = j + 1
    out.sort(key=lambda s: (-s["decisions"], s["episode"], s["from_s"]))
    return out


def reactive_shadow(policy: ReactivePolicy, episodes: list[EpisodeSignals]) -> Shadow:
    """Run the policy along the episodes; return the decisions, the agreement, the section."""
    parts = [_episode_rows(policy, ep) for ep in episodes]
    rows = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=SHADOW_COLUMNS)
    known = rows[rows["operator_action"].notna()]
    per: dict[str, ActionAgreement] = {}
    for a in policy.actions:
        own = known[known["operator_action"] == a]
        if len(own):
            per[a] = {
                "decisions": len(own), "agreed": int(own["agree"].sum()),
                "agreement": round(float(own["agree"].mean()), 4),
                "policy_chose": {str(k): int(v) for k, v in own["action"].value_counts().items()},
            }  # fmt: skip
    stretches = _stretches(known)
    source = "labels" if policy.cfg.actions.source == "labels" else "nearest command"
    agreement = round(float(known["agree"].mean()), 4) if len(known) else math.nan
    summary: ReactiveShadow = {
        "episodes": len(episodes), "decisions": len(rows), "operator": source,
        "agreement": agreement, "per_action": per,
        "deviation_warnings": int(rows["deviation_warning"].sum()),
        "disagreements": len(stretches), "longest_disagreements": stretches[:_LISTED],
    }  # fmt: skip
    return Shadow(rows, summary, _section(summary))


def _section(s: ReactiveShadow) -> list[Table]:
    rows = [
        (a, str(v["decisions"]), _pct(v["agreement"]),
         ", ".join(f"{k} {n}" for k, n in v["policy_chose"].items()))
        for a, v in s["per_action"].items()
    ]  # fmt: skip
    note = (
        f"{s['decisions']} decisions along {s['episodes']} logs; the policy chose the "
        f"operator's action ({s['operator']}) at {_pct(s['agreement'])} of them, with "
        f"{s['deviation_warnings']} deviation warnings."
    )
    head = ("operator's action", "decisions", "policy agreed", "policy chose")
    out = [Table("agreement per action", head, rows, note)]
    listed = [
        (d["episode"], str(d["from_s"]), str(d["to_s"]), str(d["operator"]), d["policy"])
        for d in s["longest_disagreements"]
    ]
    if listed:
        cols = ("log", "from s", "to s", "operator", "policy")
        out.append(Table("longest disagreements", cols, listed, ""))
    return out


def _pct(v: float) -> str:
    return "-" if math.isnan(v) else f"{100 * v:.1f} %"
