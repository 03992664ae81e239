"""Frame-skill fit: one TP-GMM per sub-task over [input, x, y, z(, tilt)] in its frames.

Each sub-task's model is over the GMR input (its ``phase``, or its time) and the tool
position seen from the sub-task's relevant frames, with the tool's tilt as a frame-
invariant output when ``[fit] tilt`` (arrays ``<sub>.weights/means/covariances``). Each
training demonstration is reproduced for its own frames and compared with itself (mean
distance, metres); frame relevance over the input (``<sub>.relevance`` on
``relevance_grid``) and the demonstrated yaw as progress from the first frame's to the
last's (``<sub>.yaw_progress``) are stored with the model. For the comparison, with
``[fit] world_frame`` each sub-task also gets the same model in the ``world`` frame
alone (``world:<sub>.*``): a plain GMM/GMR in robot coordinates. The model stores each
sub-task's median demonstrated duration (``durations``) and the tool's mean orientation
(world, wxyz, ``orientation``). An update (``lfd fit --update``) warm-starts each
sub-task's EM from the parent.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import TypedDict, cast

import numpy as np
import pandas as pd

from lfdpipe.errors import InputError
from lfdpipe.io.artefacts import ModelMeta, Parent, check_family
from lfdpipe.models.tpgmm import TPGMM, frame_relevance, tpgmm_log_likelihood
from lfdpipe.schemas import read_table
from lfdpipe.tasks.frameskill.config import WORLD, FrameSkillFit, Skill
from lfdpipe.tasks.frameskill.frames import (
    frame_poses,
    frame_transforms,
    read_frames,
    subtask_data,
    yaw_progress,
)

__all__ = [
    "FrameSkillMeta",
    "SubtaskMeta",
    "fit_frameskill",
    "fit_tables",
    "frameskill_log_likelihood",
    "frameskill_meta",
    "mean_quaternion",
    "input_column",
]

#: How a sub-task's tool yaw is reproduced: from its first frame's to its last's, and how
#: many demonstrations turned (``subtasks.<name>.yaw``).
YawMeta = TypedDict("YawMeta", {"from": str, "to": str, "demonstrations": int})


class SubtaskMeta(TypedDict):
    """One sub-task of a frame-skill model (``model.json`` ``subtasks.<name>``)."""

    frames: list[str]
    target: str
    offset_m: list[float]
    n_components: int
    samples: int
    log_likelihood: float
    n_iter: int
    converged: bool
    reproduction_error_m: dict[str, float]
    yaw: YawMeta
    mean_relevance: dict[str, float]
    duration_s: float


class FrameSkillMeta(ModelMeta):
    """A frame-skill model's ``model.json``: the TP-GMM per sub-task and its inputs."""

    features: list[str]
    units: dict[str, str]
    input: str
    i_in: list[int]
    i_out: list[int]
    extra: list[str]
    subtasks: dict[str, SubtaskMeta]
    frames: list[str]
    metrics: dict[str, dict[str, object]]


def frameskill_meta(meta: ModelMeta) -> FrameSkillMeta:
    """Return ``meta`` as a frame-skill model's.

    Raises
    ------
    ArtefactError
        When the model is another family's (naming it).
    """
    check_family(meta, "frame-skill", "subtasks", "a frame skill's TP-GMM per sub-task")
    return cast(FrameSkillMeta, meta)


def input_column(input_: str) -> str:
    """Return the feature column a GMR input reads: ``phase``, or the sub-task's time."""
    return "phase" if input_ == "phase" else "t_sub"


def mean_quaternion(q: np.ndarray) -> np.ndarray:
    """Return the mean of unit quaternions (n, 4), signs aligned to the first (wxyz)."""
    q = np.asarray(q, dtype=np.float64)
    q = np.where((q @ q[0])[:, None] < 0, -q, q)
    m = q.mean(axis=0)
    return np.asarray(m / np.linalg.norm(m), dtype=np.float64)


def _with_input(feats: pd.DataFrame, input_: str) -> pd.DataFrame:
    """Return the features with the input column (``t_sub``: the time since the sub-task began)."""
    if input_column(input_) == "phase":
        return feats
    feats = feats.copy()
    start = feats.groupby(["episode_index", "segment"])["timestamp"].transform("min")
    feats["t_sub"] = feats["timestamp"] - start
    return feats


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


def _fit_one(
    X: np.ndarray, k: int, f: FrameSkillFit, warm: tuple[np.ndarray, ...] | None
) -> tuple[TPGMM, bool]:
    """Fit one TP-GMM; return it and whether EM converged without a warning."""
    model = TPGMM(k, f.reg_covar, f.max_iter, f.tol, f.tp_init, f.seed)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model.fit(X, warm_start=warm)  # type: ignore[arg-type]
    return model, bool(model.converged_) and not caught


def _warm(parent: Parent | None, key: str) -> tuple[np.ndarray, ...] | None:
    if parent is None or f"{key}.weights" not in parent["arrays"]:
        return None
    a = parent["arrays"]
    return a[f"{key}.weights"], a[f"{key}.means"], a[f"{key}.covariances"]


def _duration(feats: pd.DataFrame, segments: pd.DataFrame | None, name: str) -> float:
    """Return a sub-task's median duration over the episodes (from its segments).

    The samples after the last sub-task's end carry its label but are the arm at rest,
    no part of its motion: the segments say where it ended.
    """
    if segments is not None and (segments["label"] == name).any():
        seg = segments[segments["label"] == name]
        per_ep = (seg["end_s"] - seg["start_s"]).groupby(seg["episode_index"]).sum()
    else:
        rows = feats[feats["segment"] == name]
        per_ep = rows.groupby("episode_index")["timestamp"].agg(lambda s: s.max() - s.min())
    return float(np.median(per_ep))


def fit_tables(run_dir: Path) -> tuple[pd.DataFrame | None, pd.DataFrame]:
    """Return a run's segments (None before ``lfd segment``) and its frame poses.

    Raises
    ------
    InputError
        When ``02_extract/frames.parquet`` is missing (``lfd extract`` writes it).
    """
    segs_path = run_dir / "03_segment" / "segments.parquet"
    segs = read_table(segs_path).to_pandas() if segs_path.exists() else None
    return segs, read_frames(run_dir)


def fit_frameskill(
    skill: Skill, f: FrameSkillFit, feats: pd.DataFrame, segments: pd.DataFrame | None,
    frames: pd.DataFrame, parent: Parent | None = None,
) -> tuple[dict[str, np.ndarray], FrameSkillMeta]:  # fmt: skip
    """Fit every sub-task's TP-GMM and its world-frame comparison.

    ``segments`` (``03_segment/segments.parquet``) gives the sub-tasks' durations,
    ``frames`` (``02_extract/frames.parquet``) each demonstration's frame poses,
    ``parent`` the model an update warm-starts from.
    """
    feats = _with_input(feats, f.input)
    col = input_column(f.input)
    top = 1.0 if f.input == "phase" else float(feats[col].max())
    grid = np.linspace(0.0, top, f.relevance_points)
    arrays: dict[str, np.ndarray] = {}
    subs: dict[str, SubtaskMeta] = {}
    durations = []
    for name, sub in skill.subtasks.items():
        prefixes = list(sub.frames)
        X, _ = subtask_data(feats, name, prefixes, col, f.tilt)
        if len(X) == 0:
            raise InputError(f"sub-task {name!r} has no samples (run lfd segment)")
        fitted = {name: _fit_one(X, sub.k, f, _warm(parent, name))}
        if f.world_frame:
            views = subtask_data(feats, name, [WORLD], col, f.tilt)[0]
            fitted[f"{WORLD}:{name}"] = _fit_one(views, sub.k, f, _warm(parent, f"{WORLD}:{name}"))
        model, converged = fitted[name]
        errs = _reproduction_errors(model, feats, frames, name, prefixes, col, f.tilt)
        rel = frame_relevance(model, grid)
        progress, turning = yaw_progress(feats, frames, name, prefixes, col, grid)
        for key, (m, _) in fitted.items():
            arrays[f"{key}.weights"] = m.weights_
            arrays[f"{key}.means"] = m.means_
            arrays[f"{key}.covariances"] = m.covariances_
        arrays[f"{name}.relevance"] = rel
        arrays[f"{name}.yaw_progress"] = progress
        durations.append(_duration(feats, segments, name))
        subs[name] = {
            "frames": prefixes, "target": sub.target, "offset_m": list(sub.offset_m),
            "n_components": sub.k, "samples": int(len(X)),
            "log_likelihood": round(float(model.lower_bound_), 6),
            "n_iter": int(model.n_iter_), "converged": converged,
            "reproduction_error_m": {
                "mean": round(float(np.mean(errs)), 5), "max": round(float(np.max(errs)), 5),
            },
            "yaw": {"from": prefixes[0], "to": prefixes[-1], "demonstrations": turning},
            "mean_relevance": dict(
                zip(prefixes, np.round(rel.mean(axis=0), 4).tolist(), strict=True)
            ),
            "duration_s": round(durations[-1], 4),
        }  # fmt: skip
    arrays["relevance_grid"] = grid
    arrays["durations"] = np.asarray(durations, dtype=np.float64)
    arrays["orientation"] = mean_quaternion(feats[["qw", "qx", "qy", "qz"]].to_numpy())
    return arrays, _meta(skill, f, subs)


def _meta(skill: Skill, f: FrameSkillFit, subs: dict[str, SubtaskMeta]) -> FrameSkillMeta:
    """Return the model's description: features, units, input, each sub-task's fit."""
    extra = ["tilt"] if f.tilt else []
    units = {"input": "1" if f.input == "phase" else "s", "x": "m", "y": "m", "z": "m"}
    return {
        "kind": "tpgmm-per-subtask",
        "family": "frame-skill",
        "features": ["input", "x", "y", "z", *extra],
        "units": units | ({"tilt": "rad"} if f.tilt else {}),
        "input": f.input,
        "i_in": [0],
        "i_out": [1, 2, 3, *([4] if f.tilt else [])],
        "extra": extra,
        "subtasks": subs,
        "frames": [WORLD, *skill.frames],
        "metrics": {n: _kept(m) for n, m in subs.items()},
    }


def _kept(m: SubtaskMeta) -> dict[str, object]:
    """Return what ``metrics`` keeps of a sub-task's fit."""
    return {
        "log_likelihood": m["log_likelihood"], "n_iter": m["n_iter"],
        "converged": m["converged"], "reproduction_error_m": m["reproduction_error_m"],
    }  # fmt: skip


def frameskill_log_likelihood(
    arrays: dict[str, np.ndarray], model: ModelMeta, feats: pd.DataFrame
) -> float:
    """Mean log-likelihood (nats per sample) of segmented features under the TP-GMMs."""
    meta = frameskill_meta(model)
    feats = _with_input(feats, meta.get("input", "phase"))
    col = input_column(meta.get("input", "phase"))
    total, n = 0.0, 0
    for s, sub_meta in meta["subtasks"].items():
        X, _ = subtask_data(feats, s, sub_meta["frames"], col, bool(meta.get("extra")))
        if len(X):
            ll, _ = tpgmm_log_likelihood(
                X, arrays[f"{s}.weights"], arrays[f"{s}.means"], arrays[f"{s}.covariances"]
            )
            total += ll * len(X)
            n += len(X)
    return total / max(n, 1)
