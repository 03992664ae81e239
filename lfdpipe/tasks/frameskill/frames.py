"""Task frames for TP-GMM: frame poses from ``frames.parquet``, (A, b) per frame, sub-task data.

Quaternions are wxyz. A frame's transform acts on [input, x, y, z, extra...]: the input
and the frame-invariant extra outputs (the tool's tilt) pass unchanged. The ``world``
frame (the robot base) is the identity, logged or not.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from lfdpipe.errors import InputError
from lfdpipe.models.tpgmm import TPGMM
from lfdpipe.schemas import read_table
from lfdpipe.signal.geometry import matrix_from_quaternion, wrap_angle, yaw_tilt
from lfdpipe.tasks.frameskill.config import WORLD

__all__ = [
    "read_frames",
    "frame_poses",
    "frame_transforms",
    "subtask_model",
    "subtask_data",
    "frame_yaw",
    "yaw_progress",
    "MIN_TURN_RAD",
]

#: Demonstrations whose sub-task turns less than this between its first and last frame
#: carry no measurable yaw progress (their ratio is noise over a small denominator).
MIN_TURN_RAD = float(np.radians(5.0))


def frame_yaw(pose: np.ndarray) -> float:
    """Yaw (rad) of a frame pose [x, y, z, qw, qx, qy, qz] rotated about z."""
    return float(yaw_tilt(pose[3:][None])[0][0])


def yaw_progress(
    feats: pd.DataFrame, frames: pd.DataFrame, label: str, prefixes: list[str],
    input_col: str, grid: np.ndarray,
) -> tuple[np.ndarray, int]:  # fmt: skip
    """Return a sub-task's demonstrated yaw as progress from its first to its last frame.

    For each demonstration the tool's yaw is measured against the first frame's yaw and
    divided by the turn to the last frame's (both wrapped to +-pi), then taken at the
    ``grid`` values of the model input (the mean where an input value repeats); the
    median over the demonstrations turning at least :data:`MIN_TURN_RAD` is returned,
    with their number. Sub-tasks of one frame, or no demonstration turning: the linear
    progress (0 to 1 over the grid), 0.
    """
    lin = (grid - grid[0]) / max(float(grid[-1] - grid[0]), 1e-12)
    if len(prefixes) < 2:
        return lin, 0
    rows = feats[feats["segment"] == label]
    curves = []
    for e, g in rows.groupby("episode_index", sort=True):
        pose = frame_poses(frames[frames["episode_index"] == e])
        y0 = frame_yaw(pose[prefixes[0]])
        turn = wrap_angle(frame_yaw(pose[prefixes[-1]]) - y0)
        if abs(turn) < MIN_TURN_RAD or len(g) < 2:
            continue
        yaw = np.unwrap(yaw_tilt(g[["qw", "qx", "qy", "qz"]].to_numpy(dtype=np.float64))[0])
        rel = (yaw - y0 - 2 * np.pi * np.round((yaw[0] - y0) / (2 * np.pi))) / turn
        x = g[input_col].to_numpy(dtype=np.float64)
        xs, inv = np.unique(x, return_inverse=True)
        mean = np.bincount(inv, weights=rel) / np.bincount(inv)
        curves.append(np.interp(grid, xs, mean))
    if not curves:
        return lin, 0
    return np.median(np.asarray(curves), axis=0), len(curves)


def read_frames(run_dir: Path) -> pd.DataFrame:
    """Return a run's task frame poses per episode (``02_extract/frames.parquet``).

    Raises
    ------
    InputError
        When the file is missing (``lfd extract`` writes it).
    """
    path = run_dir / "02_extract" / "frames.parquet"
    if not path.exists():
        raise InputError(f"{path.parent}: no frames.parquet (run lfd extract)")
    frames: pd.DataFrame = read_table(path).to_pandas()
    return frames


def frame_poses(rows: pd.DataFrame) -> dict[str, np.ndarray]:
    """Frame prefix -> [x, y, z, qw, qx, qy, qz] from the ``frames.parquet`` rows of a scene."""
    by = rows.set_index("prefix")
    cols = ["x", "y", "z", "qw", "qx", "qy", "qz"]
    out = {str(p): by.loc[p, cols].to_numpy(dtype=np.float64) for p in by.index}
    out.setdefault(WORLD, np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]))
    return out


def frame_transforms(
    pose: dict[str, np.ndarray], prefixes: list[str], extra: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Return A (P, D, D) and b (P, D) of the named frames for [input, x, y, z, extra...].

    The ``extra`` trailing dimensions (the scoop's tilt) are the same in every frame:
    identity rows, no offset.
    """
    D = 4 + extra
    A = np.zeros((len(prefixes), D, D))
    b = np.zeros((len(prefixes), D))
    for j, p in enumerate(prefixes):
        A[j, 0, 0] = 1.0
        A[j, 1:4, 1:4] = matrix_from_quaternion(pose[p][3:][None])[0]
        A[j, 4:, 4:] = np.eye(extra)
        b[j, 1:4] = pose[p][:3]
    return A, b


def subtask_model(arrays: dict[str, np.ndarray], label: str) -> TPGMM:
    """Rebuild the stored TP-GMM of one sub-task."""
    return TPGMM.from_params(
        arrays[f"{label}.weights"], arrays[f"{label}.means"], arrays[f"{label}.covariances"]
    )


def subtask_data(
    feats: pd.DataFrame, label: str, prefixes: list[str], input_col: str, tilt: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Return one sub-task's samples as (n, P, 4 or 5) frame views, and their episodes.

    With ``tilt`` the tool's tilt (from the world orientation) is a fifth, frame-
    invariant column. The ``world`` view is the tool's own position columns.
    """
    rows = feats[feats["segment"] == label]
    extra = []
    if tilt:
        extra = [yaw_tilt(rows[["qw", "qx", "qy", "qz"]].to_numpy(dtype=np.float64))[1]]
    views = [
        np.column_stack([rows[input_col].to_numpy(), rows[_position(p)].to_numpy(), *extra])
        for p in prefixes
    ]
    return np.stack(views, axis=1), rows["episode_index"].to_numpy()


def _position(frame: str) -> list[str]:
    """Return the feature columns of the tool's position seen from ``frame``."""
    return ["x", "y", "z"] if frame == WORLD else [f"{frame}.x", f"{frame}.y", f"{frame}.z"]
