"""Skim features (thesis §4.2): the end-effector pose on a 100 Hz clock, in every task frame.

Positions are resampled linearly, orientations by slerp; positions smoothed with the
configured smoother; linear velocity from the smoothed positions, angular velocity from
the quaternions, speed; for each task frame TPj from ``/tf_static`` the pose expressed
in that frame (``A_j^-1 (x - b_j)`` and ``conj(q_j) q``), columns ``tpj.x ... tpj.qz``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from lfdpipe.errors import InputError
from lfdpipe.io.episode import annotation_labels
from lfdpipe.signal.geometry import angular_velocity, bad_pose_rows, slerp, to_local
from lfdpipe.signal.resample import check_gaps, hold_previous
from lfdpipe.signal.smooth import min_samples, smooth
from lfdpipe.tasks.skim.config import SkimConfig

__all__ = ["skim_features"]


def _frames_from_tf(tf: pd.DataFrame, cfg: SkimConfig, episode: str) -> dict[str, np.ndarray]:
    found: dict[str, np.ndarray] = {}
    children = [src.tf_child for src in cfg.skill.frames.values()]
    wanted = set(children)
    for i, (_, row) in enumerate(tf.iterrows()):
        pose = np.array(
            [row[f"translation.{a}"] for a in "xyz"] + [row[f"rotation.{a}"] for a in "wxyz"],
            dtype=np.float64,
        )
        child = str(row["child_frame_id"])
        # a task frame must be a pose: finite, with a unit-length (non-zero) quaternion
        if child in wanted and bad_pose_rows(pose[:3], pose[3:]).size:
            raise InputError(
                f"episode {episode}: signal tf_static, row {i}: task frame {child!r} is not a "
                f"pose (translation {pose[:3].tolist()}, quaternion wxyz {pose[3:].tolist()})"
            )
        found[child] = pose
    for name in children:
        if name not in found:
            have = ", ".join(sorted(found)) or "none"
            raise InputError(
                f"episode {episode}: task frame {name!r} missing on /tf_static (found: {have})"
            )
    return found


def skim_features(
    pose: pd.DataFrame,
    tf: pd.DataFrame,
    note: pd.DataFrame | None,
    cfg: SkimConfig,
    episode: str,
) -> tuple[pd.DataFrame, dict[str, np.ndarray], dict[str, Any]]:
    """Resample one skim episode to the common clock; return it and its task frames.

    Raises
    ------
    InputError
        For a gap longer than ``max_gap_s``, NaN poses, an episode too short for the
        smoother, or a missing task frame.
    """
    e = cfg.extract
    t = pose["t_ns"].to_numpy(dtype=np.int64)
    p = pose[[f"pose.position.{a}" for a in "xyz"]].to_numpy(dtype=np.float64)
    q = pose[[f"pose.orientation.{a}" for a in "wxyz"]].to_numpy(dtype=np.float64)
    bad = bad_pose_rows(p, q)
    if bad.size:
        first = int(bad[0])
        raise InputError(
            f"episode {episode}: signal ee_pose, row {first}: {bad.size} end-effector poses are "
            f"not poses (first at {(t[first] - t[0]) / 1e9:.2f} s: position {p[first].tolist()}, "
            f"quaternion wxyz {q[first].tolist()}); expected finite positions and non-zero "
            "quaternions"
        )
    n_gaps, longest = check_gaps(t, e.report_gap_s, e.max_gap_s, f"episode {episode}: pose")
    period = round(1e9 / e.rate_hz)
    clock = np.arange(t[0], t[-1] + 1, period, dtype=np.int64)
    params: dict[str, Any] = {
        "window": e.smoother_window,
        "order": e.smoother_order,
        "cutoff_hz": e.smoother_cutoff_hz,
        "rate_hz": e.rate_hz,
    }
    need = min_samples(e.smoother, params)
    if len(clock) < need:
        raise InputError(
            f"episode {episode}: {len(clock)} samples, the {e.smoother} smoother needs {need}"
        )
    ts = (clock - t[0]) / 1e9
    pos = np.column_stack([np.interp(clock, t, p[:, i]) for i in range(3)])
    pos = smooth(pos, e.smoother, **params)
    quat = slerp(t.astype(np.float64), q, clock.astype(np.float64))
    vel = np.gradient(pos, ts, axis=0)
    omega = angular_velocity(ts, quat)
    frames = _frames_from_tf(tf, cfg, episode)
    cols: dict[str, Any] = {
        "frame_index": np.arange(len(clock), dtype=np.int64),
        "timestamp": ts,
        "t_ns": clock,
    }
    for i, a in enumerate("xyz"):
        cols[a] = pos[:, i]
    for i, a in enumerate("wxyz"):
        cols[f"q{a}"] = quat[:, i]
    for i, a in enumerate("xyz"):
        cols[f"v{a}"] = vel[:, i]
    for i, a in enumerate("xyz"):
        cols[f"w{a}"] = omega[:, i]
    cols["speed"] = np.linalg.norm(vel, axis=1)
    t_note, labels = annotation_labels(note, "subtask")
    cols["truth"] = (
        hold_previous(t_note, labels, clock, None) if len(t_note) else [None] * len(clock)
    )
    for prefix, src in cfg.skill.frames.items():
        fp = frames[src.tf_child]
        lp, lq = to_local(pos, quat, fp[:3], fp[3:])
        for i, a in enumerate("xyz"):
            cols[f"{prefix}.{a}"] = lp[:, i]
        for i, a in enumerate("wxyz"):
            cols[f"{prefix}.q{a}"] = lq[:, i]
    stats = {"gaps": n_gaps, "longest_gap_s": round(longest, 4), "samples": len(clock)}
    return (
        pd.DataFrame(cols),
        {s.tf_child: frames[s.tf_child] for s in cfg.skill.frames.values()},
        stats,
    )
