"""Skim fit (thesis §4.2, Table 4.2): one TP-GMM per sub-task with its relevant frames.

Each TP-GMM is over [input, x, y, z] seen from the sub-task's relevant frames (T1: TP1;
T2: TP1, TP2; T3: TP2, TP3), input the DTW phase (or time). Each training demonstration
is reproduced for its own frames and compared with the demonstration (mean distance,
metres); frame relevance over the input is stored with the model. An update
warm-starts each sub-task's EM from the parent (``lfd improve`` refits on all the data
instead, ``improve.warm_start = false``).
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import pandas as pd

from lfdpipe.errors import InputError
from lfdpipe.models.tpgmm import TPGMM, frame_relevance, tpgmm_log_likelihood
from lfdpipe.tasks.skim.config import SkimConfig
from lfdpipe.tasks.skim.frames import frame_poses, frame_transforms, subtask_data, yaw_progress

__all__ = ["fit_skim", "skim_log_likelihood"]


def _reproduction_errors(
    model: TPGMM, feats: pd.DataFrame, frames: pd.DataFrame, label: str, prefixes: list[str],
    input_col: str, tilt: bool,
) -> list[float]:  # fmt: skip
    """Reproduce every demonstration of a sub-task for its own frames.

    Returns the mean distance (m) of each reproduction to its demonstration.
    """
    errs = []
    for e in np.unique(feats.loc[feats["segment"] == label, "episode_index"]):
        A, b = frame_transforms(
            frame_poses(frames[frames["episode_index"] == e]), prefixes, int(tilt)
        )
        demo = feats[(feats["episode_index"] == e) & (feats["segment"] == label)]
        mean, _ = model.reproduce(A, b, demo[input_col].to_numpy())
        errs.append(
            float(np.mean(np.linalg.norm(mean[:, :3] - demo[["x", "y", "z"]].to_numpy(), axis=1)))
        )
    return errs


def fit_skim(
    cfg: SkimConfig, feats: pd.DataFrame, frames: pd.DataFrame, parent: dict[str, Any] | None
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Fit one TP-GMM per sub-task over its frame views; reproduce every demonstration."""
    f = cfg.fit
    input_col = "phase" if f.input == "phase" else "t_sub"
    if input_col == "t_sub":
        feats = feats.copy()
        feats["t_sub"] = feats["timestamp"] - feats.groupby(["episode_index", "segment"])[
            "timestamp"
        ].transform("min")
    arrays: dict[str, Any] = {}
    sub_meta: dict[str, Any] = {}
    grid = np.linspace(
        0.0, 1.0 if f.input == "phase" else float(feats[input_col].max()), f.relevance_points
    )
    for label, sub in cfg.skill.subtasks.items():
        prefixes = list(sub.frames)
        X, _ = subtask_data(feats, label, prefixes, input_col, f.tilt)
        if len(X) == 0:
            raise InputError(f"no samples of sub-task {label} in the segmented features")
        model = TPGMM(sub.k, f.reg_covar, f.max_iter, f.tol, f.tp_init, f.seed)
        warm = None
        if parent is not None and f"{label}.weights" in parent["arrays"]:
            a = parent["arrays"]
            warm = (a[f"{label}.weights"], a[f"{label}.means"], a[f"{label}.covariances"])
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            model.fit(X, warm_start=warm)
        errs = _reproduction_errors(model, feats, frames, label, prefixes, input_col, f.tilt)
        rel = frame_relevance(model, grid)
        progress, turning = yaw_progress(feats, frames, label, prefixes, input_col, grid)
        arrays[f"{label}.yaw_progress"] = progress
        arrays[f"{label}.weights"] = model.weights_
        arrays[f"{label}.means"] = model.means_
        arrays[f"{label}.covariances"] = model.covariances_
        arrays[f"{label}.relevance"] = rel
        sub_meta[label] = {
            "frames": prefixes,
            "n_components": sub.k,
            "samples": int(len(X)),
            "log_likelihood": round(float(model.lower_bound_), 6),
            "n_iter": int(model.n_iter_),
            "converged": bool(model.converged_) and not caught,
            "reproduction_error_m": {
                "mean": round(float(np.mean(errs)), 5),
                "max": round(float(np.max(errs)), 5),
            },
            "yaw": {"from": prefixes[0], "to": prefixes[-1], "demonstrations": turning},
            "mean_relevance": dict(
                zip(prefixes, np.round(rel.mean(axis=0), 4).tolist(), strict=True)
            ),
        }
    arrays["relevance_grid"] = grid
    meta = {
        "kind": "tpgmm",
        "features": ["input", "x", "y", "z"] + (["tilt"] if f.tilt else []),
        "units": {"input": "1" if f.input == "phase" else "s", "x": "m", "y": "m", "z": "m"}
        | ({"tilt": "rad"} if f.tilt else {}),
        "input": f.input,
        "i_in": [0],
        "i_out": [1, 2, 3, 4] if f.tilt else [1, 2, 3],
        "extra": ["tilt"] if f.tilt else [],
        "subtasks": sub_meta,
        "metrics": {
            label: {
                k: v
                for k, v in m.items()
                if k in ("log_likelihood", "n_iter", "converged", "reproduction_error_m")
            }
            for label, m in sub_meta.items()
        },
    }
    return arrays, meta


def skim_log_likelihood(arrays: dict[str, np.ndarray], meta: dict[str, Any], feats: Any) -> float:
    """Mean log-likelihood (nats per sample) of segmented skim features under a TP-GMM."""
    total, n = 0.0, 0
    col = "phase" if meta.get("input") == "phase" else "t_sub"
    for s, sub_meta in meta["subtasks"].items():
        X, _ = subtask_data(feats, s, sub_meta["frames"], col, bool(meta.get("extra")))
        if len(X):
            ll, _ = tpgmm_log_likelihood(
                X, arrays[f"{s}.weights"], arrays[f"{s}.means"], arrays[f"{s}.covariances"]
            )
            total += ll * len(X)
            n += len(X)
    return total / max(n, 1)
