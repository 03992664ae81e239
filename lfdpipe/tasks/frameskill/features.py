"""Frame-skill features: the tool pose on a common clock, and seen from every task frame.

The tool position (``[extract] pose_signal``, a PoseStamped) is resampled to ``rate_hz``
(linear in the time since the episode's first pose; the orientation by slerp), smoothed
with ``[extract] smoother`` when one is named, with its speed. Each task frame's pose is read once
per episode - the last ``/tf_static`` transform of its child frame, or the first message
of its pose signal - and every sample gets the tool position in that frame
(``<frame>.x/y/z``); ``world`` is the identity. Quaternions are wxyz.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from lfdpipe.errors import InputError
from lfdpipe.io.episode import EpisodeSignals
from lfdpipe.signal.geometry import bad_pose_rows, matrix_from_quaternion, slerp
from lfdpipe.signal.resample import check_gaps
from lfdpipe.signal.smooth import min_samples, smooth
from lfdpipe.tasks.frameskill.config import WORLD, FrameSkillExtract, Skill
from lfdpipe.tasks.reactive.sensing import source_of

__all__ = ["frameskill_features", "frame_pose_of", "IDENTITY"]

IDENTITY = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])


def _pose_from_columns(episode: EpisodeSignals, name: str, cols: tuple[str, ...]) -> np.ndarray:
    df = episode.require("table")
    where = source_of(episode, "table")
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise InputError(
            f"{where}: frame {name!r}: no column {missing[0]!r} (map it in [ingest.csv.signals])"
        )
    v = np.array(df[list(cols)].iloc[0].to_numpy(dtype=np.float64))
    if len(cols) == 3:
        v = np.r_[v, 1.0, 0.0, 0.0, 0.0]
    elif len(cols) == 4:
        half = np.radians(v[3]) / 2
        v = np.r_[v[:3], np.cos(half), 0.0, 0.0, np.sin(half)]
    if bad_pose_rows(v[:3], v[3:]).size:
        raise InputError(f"{where}: frame {name!r}: not a pose ({v.tolist()})")
    v[3:] /= np.linalg.norm(v[3:])
    return v


def frame_pose_of(
    e: FrameSkillExtract, skill: Skill, episode: EpisodeSignals, name: str
) -> np.ndarray:
    """Return a task frame's pose [x, y, z, qw, qx, qy, qz] (world) in one episode.

    Raises
    ------
    InputError
        Naming the log and the frame when the episode does not log it, or its pose is not
        finite.
    """
    if name == WORLD:
        return IDENTITY.copy()
    src = skill.frames[name]
    if src.columns:
        return _pose_from_columns(episode, name, src.columns)
    signal = e.tf_signal if src.tf_child else src.signal
    df = episode.get(signal)
    where = source_of(episode, signal) if df is not None else str(episode.folder)
    if src.tf_child:
        rows = df[df["child_frame_id"] == src.tf_child] if df is not None else None
        if rows is None or rows.empty:
            raise InputError(
                f"{where}: frame {name!r}: no {src.tf_child!r} transform on signal {signal} "
                "([skill.frames] tf_child)"
            )
        r = rows.iloc[-1]
        pose = [r[f"translation.{a}"] for a in "xyz"] + [r[f"rotation.{a}"] for a in "wxyz"]
    else:
        if df is None or df.empty:
            raise InputError(
                f"{where}: frame {name!r}: no pose on signal {signal} ([skill.frames])"
            )
        r = df.iloc[0]
        pose = [r[f"pose.position.{a}"] for a in "xyz"] + [
            r[f"pose.orientation.{a}"] for a in "wxyz"
        ]
    out = np.asarray(pose, dtype=np.float64)
    if bad_pose_rows(out[:3], out[3:]).size:
        raise InputError(
            f"{where}: frame {name!r}: not a pose ({out.tolist()}; expected finite numbers "
            "and a non-zero quaternion)"
        )
    out[3:] /= np.linalg.norm(out[3:])
    return out


def _smoothed(e: FrameSkillExtract, xyz: np.ndarray, eid: str) -> np.ndarray:
    """Return the positions smoothed by ``[extract] smoother`` (as they are with none)."""
    if e.smoother == "none":
        return xyz
    params: dict[str, Any] = {
        "window": e.smoother_window, "order": e.smoother_order,
        "cutoff_hz": e.smoother_cutoff_hz, "rate_hz": e.rate_hz,
    }  # fmt: skip
    need = min_samples(e.smoother, params)
    if len(xyz) < need:
        raise InputError(
            f"episode {eid}: {len(xyz)} samples, the {e.smoother} smoother needs {need}"
        )
    return smooth(xyz, e.smoother, **params)


def tool_speed(ts: np.ndarray, xyz: np.ndarray, rate_hz: float) -> np.ndarray:
    """Return the tool's speed over 0.1 s (central difference) at each sample of the clock.

    Over 0.1 s, so that a hand's tremor does not read as motion; ``ts`` (s) and ``xyz``
    (n, 3) are on the common clock of ``rate_hz``.
    """
    half = max(1, round(0.05 * rate_hz))
    rows = np.arange(len(ts))
    hi, lo = np.minimum(rows + half, len(ts) - 1), np.maximum(rows - half, 0)
    span = np.maximum(ts[hi] - ts[lo], 1e-9)
    return np.asarray(np.linalg.norm(xyz[hi] - xyz[lo], axis=1) / span, dtype=np.float64)


def frameskill_features(
    e: FrameSkillExtract, skill: Skill, episode: EpisodeSignals
) -> tuple[pd.DataFrame, dict[str, Any], dict[str, np.ndarray]]:
    """Return one episode's samples on the common clock, its stats and its frame poses.

    Raises
    ------
    InputError
        For a missing pose signal, a gap longer than ``max_gap_s``, an episode too short
        for the smoother, or a frame a sub-task names that the episode does not log.
    """
    eid = episode.episode_id
    pose = episode.require(e.pose_signal)
    t = pose["t_ns"].to_numpy(dtype=np.int64)
    names = list(e.pose_columns) or [f"pose.position.{a}" for a in "xyz"] + [
        f"pose.orientation.{a}" for a in "wxyz"
    ]
    missing = [c for c in names if c not in pose.columns]
    if missing:
        raise InputError(
            f"{source_of(episode, e.pose_signal)}: signal {e.pose_signal}: no column "
            f"{missing[0]!r} (a PoseStamped signal, or [extract] pose_columns of a table)"
        )
    p = pose[names[:3]].to_numpy(dtype=np.float64)
    q = (
        pose[names[3:]].to_numpy(dtype=np.float64)
        if len(names) == 7
        else np.tile([1.0, 0.0, 0.0, 0.0], (len(t), 1))
    )
    bad = bad_pose_rows(p, q)
    if bad.size:
        i = int(bad[0])
        raise InputError(
            f"{source_of(episode, e.pose_signal)}: signal {e.pose_signal}, message {i}: "
            f"{bad.size} of {len(t)} poses are not poses (the first at {(t[i] - t[0]) / 1e9:.2f} "
            f"s: position {p[i].tolist()}, quaternion wxyz {q[i].tolist()}; expected finite "
            "numbers and a non-zero quaternion)"
        )
    if len(t) < 2:
        raise InputError(f"episode {eid}: {len(t)} poses on {e.pose_signal}, need at least 2")
    n_gaps, longest = check_gaps(t, e.report_gap_s, e.max_gap_s, f"episode {eid}: {e.pose_signal}")
    period = round(1e9 / e.rate_hz)
    tt = np.arange(t[0], t[-1] + 1, period, dtype=np.int64)
    ts = (tt - t[0]) / 1e9
    src_s = (t - t[0]) / 1e9
    xyz = _smoothed(e, np.column_stack([np.interp(ts, src_s, p[:, i]) for i in range(3)]), eid)
    quat = slerp(src_s, q, ts)
    speed = tool_speed(ts, xyz, e.rate_hz)
    cols: dict[str, Any] = {
        "frame_index": np.arange(len(tt), dtype=np.int64),
        "timestamp": ts,
        "t_ns": tt,
        "x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2],
        "qw": quat[:, 0], "qx": quat[:, 1], "qy": quat[:, 2], "qz": quat[:, 3],
        "speed": speed,
    }  # fmt: skip
    frames: dict[str, np.ndarray] = {}
    for name in (WORLD, *skill.frames):
        fp = frame_pose_of(e, skill, episode, name)
        frames[name] = fp
        R = matrix_from_quaternion(fp[3:][None])[0]
        local = (xyz - fp[:3]) @ R  # R^T (p - o), row-wise
        for i, a in enumerate("xyz"):
            cols[f"{name}.{a}"] = local[:, i]
    note = episode.get("annotation")
    truth = np.full(len(tt), None, dtype=object)
    if note is not None and len(note):
        from lfdpipe.io.episode import annotation_labels
        from lfdpipe.signal.resample import hold_previous

        tn, labels = annotation_labels(note, "subtask")
        truth = hold_previous(tn, labels, tt, None)
    cols["truth"] = truth
    stats = {"gaps": n_gaps, "longest_gap_s": round(longest, 4), "samples": len(tt)}
    return pd.DataFrame(cols), stats, frames
