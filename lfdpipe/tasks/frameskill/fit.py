"""Frame-skill fit: one TP-GMM per sub-task over [phase, x, y, z] in its relevant frames.

For the comparison the issue asks for, each sub-task also gets the same model in the
``world`` frame alone (arrays ``world:<sub>.*``): a plain GMM/GMR in robot coordinates.
The model stores each sub-task's median demonstrated duration and the tool's mean
orientation (world, wxyz) the reproduction holds.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import pandas as pd

from lfdpipe.errors import InputError
from lfdpipe.models.tpgmm import TPGMM
from lfdpipe.tasks.frameskill.config import WORLD, FrameSkillConfig

__all__ = ["fit_frameskill", "subtask_views", "mean_quaternion"]


def subtask_views(feats: pd.DataFrame, label: str, frames: tuple[str, ...]) -> np.ndarray:
    """Return one sub-task's samples seen from its frames, shape (n, P, 4): [phase, x, y, z]."""
    rows = feats[feats["segment"] == label]
    views = [
        np.column_stack([rows["phase"].to_numpy(), rows[[f"{f}.x", f"{f}.y", f"{f}.z"]].to_numpy()])
        for f in frames
    ]
    return np.stack(views, axis=1).astype(np.float64)


def mean_quaternion(q: np.ndarray) -> np.ndarray:
    """Return the mean of unit quaternions (n, 4), signs aligned to the first (wxyz)."""
    q = np.asarray(q, dtype=np.float64)
    q = np.where((q @ q[0])[:, None] < 0, -q, q)
    m = q.mean(axis=0)
    return np.asarray(m / np.linalg.norm(m), dtype=np.float64)


def _fit_one(X: np.ndarray, k: int, cfg: FrameSkillConfig) -> TPGMM:
    f = cfg.fit
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # non-convergence is recorded in model.json
        return TPGMM(k, f.reg_covar, f.max_iter, f.tol, init="time", random_state=f.seed).fit(X)


def fit_frameskill(
    cfg: FrameSkillConfig, feats: pd.DataFrame, segments: pd.DataFrame | None = None
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Fit every sub-task's TP-GMM and its world-frame comparison.

    A sub-task's duration is the median over the episodes of its segment's (``segments``,
    ``03_segment/segments.parquet``): the samples after the last sub-task's end, which
    carry its label, are the arm at rest, no part of its motion. Without ``segments``,
    the span of the rows labelled with it.
    """
    arrays: dict[str, np.ndarray] = {}
    subs: dict[str, Any] = {}
    durations = []
    for name, sub in cfg.skill.subtasks.items():
        rows = feats[feats["segment"] == name]
        if rows.empty:
            raise InputError(f"sub-task {name!r} has no samples (run lfd segment)")
        for key, frames in ((name, sub.frames), (f"{WORLD}:{name}", (WORLD,))):
            model = _fit_one(subtask_views(feats, name, frames), sub.k, cfg)
            arrays[f"{key}.weights"] = model.weights_
            arrays[f"{key}.means"] = model.means_
            arrays[f"{key}.covariances"] = model.covariances_
            if key == name:
                subs[name] = {
                    "frames": list(frames), "target": sub.target, "offset_m": list(sub.offset_m),
                    "n_components": sub.k, "converged": bool(model.converged_),
                    "n_iter": int(model.n_iter_),
                    "log_likelihood": round(float(model.lower_bound_), 6),
                }  # fmt: skip
        if segments is not None and (segments["label"] == name).any():
            seg = segments[segments["label"] == name]
            per_ep = (seg["end_s"] - seg["start_s"]).groupby(seg["episode_index"]).sum()
        else:
            per_ep = rows.groupby("episode_index")["timestamp"].agg(lambda s: s.max() - s.min())
        durations.append(float(np.median(per_ep)))
        subs[name]["duration_s"] = round(durations[-1], 4)
    arrays["durations"] = np.asarray(durations, dtype=np.float64)
    arrays["orientation"] = mean_quaternion(feats[["qw", "qx", "qy", "qz"]].to_numpy())
    meta = {
        "kind": "tpgmm-per-subtask",
        "family": "frame-skill",
        "subtasks": subs,
        "frames": [WORLD, *cfg.skill.frames],
    }
    return arrays, meta
