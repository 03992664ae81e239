"""Task frames for TP-GMM: frame poses from ``frames.parquet``, (A, b) per frame, sub-task data.

Quaternions are wxyz. A frame's transform acts on [input, x, y, z, extra...]: the input
and the frame-invariant extra outputs (the scoop's tilt) pass unchanged.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from lfdpipe.models.tpgmm import TPGMM
from lfdpipe.signal.geometry import matrix_from_quaternion, yaw_tilt

__all__ = ["frame_poses", "frame_transforms", "subtask_model", "subtask_data"]


def frame_poses(rows: pd.DataFrame) -> dict[str, np.ndarray]:
    """Frame prefix -> [x, y, z, qw, qx, qy, qz] from the ``frames.parquet`` rows of a scene."""
    by = rows.set_index("prefix")
    cols = ["x", "y", "z", "qw", "qx", "qy", "qz"]
    return {str(p): by.loc[p, cols].to_numpy(dtype=np.float64) for p in by.index}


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

    With ``tilt`` the scoop's tilt (from the world orientation) is a fifth, frame-
    invariant column.
    """
    rows = feats[feats["segment"] == label]
    extra = []
    if tilt:
        extra = [yaw_tilt(rows[["qw", "qx", "qy", "qz"]].to_numpy(dtype=np.float64))[1]]
    views = [
        np.column_stack(
            [rows[input_col].to_numpy(), rows[[f"{p}.x", f"{p}.y", f"{p}.z"]].to_numpy(), *extra]
        )
        for p in prefixes
    ]
    return np.stack(views, axis=1), rows["episode_index"].to_numpy()
