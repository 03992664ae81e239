"""Rotations and frames on arrays. Quaternions are wxyz throughout (lfdpipe's order).

References: pytransform3d's conventions (``matrix_from_quaternion``), Shoemake's slerp.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = [
    "yaw_tilt",
    "wrap_angle",
    "check_quaternions",
    "bad_pose_rows",
    "matrix_from_quaternion",
    "quaternion_multiply",
    "quaternion_conjugate",
    "slerp",
    "angular_velocity",
    "to_local",
]

Array = npt.NDArray[np.float64]


def bad_pose_rows(p: npt.ArrayLike, q: npt.ArrayLike) -> npt.NDArray[np.intp]:
    """Return the rows that are not poses (a non-finite number, or a quaternion too short).

    ``p`` holds positions (n, 3), ``q`` quaternions (n, 4); a quaternion of norm below
    1e-6 is no rotation.
    """
    pa = np.asarray(p, dtype=np.float64).reshape(-1, 3)
    qa = np.asarray(q, dtype=np.float64).reshape(-1, 4)
    finite = np.isfinite(pa).all(axis=1) & np.isfinite(qa).all(axis=1)
    with np.errstate(invalid="ignore", over="ignore"):
        short = ~(np.linalg.norm(np.where(np.isfinite(qa), qa, 0.0), axis=1) >= 1e-6)
    return np.flatnonzero(~finite | short)


def check_quaternions(q: npt.ArrayLike) -> Array:
    """Return unit quaternions (wxyz) of shape (n, 4), sign-continuous along axis 0.

    Raises
    ------
    ValueError
        ``Expected quaternions with shape (n, 4), got ...`` or a zero quaternion.
    """
    arr = np.asarray(q, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 4:
        raise ValueError(f"Expected quaternions with shape (n, 4), got {arr.shape}")
    norm = np.linalg.norm(arr, axis=1, keepdims=True)
    if np.any(norm < 1e-12):
        raise ValueError("Expected unit quaternions, got a zero quaternion")
    arr = arr / norm
    # q and -q are the same rotation: keep consecutive samples in one hemisphere
    flip = np.cumprod(np.where(np.sum(arr[1:] * arr[:-1], axis=1) < 0, -1.0, 1.0))
    arr[1:] *= flip[:, None]
    return np.asarray(arr, dtype=np.float64)


def matrix_from_quaternion(q: npt.ArrayLike) -> Array:
    """Rotation matrices of shape (n, 3, 3) from quaternions (wxyz) of shape (n, 4)."""
    w, x, y, z = check_quaternions(q).T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def quaternion_multiply(a: npt.ArrayLike, b: npt.ArrayLike) -> Array:
    """Hamilton products a*b of quaternions (wxyz), broadcasting over leading axes."""
    a_ = np.asarray(a, dtype=np.float64)
    b_ = np.asarray(b, dtype=np.float64)
    aw, ax, ay, az = np.moveaxis(a_, -1, 0)
    bw, bx, by, bz = np.moveaxis(b_, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quaternion_conjugate(q: npt.ArrayLike) -> Array:
    """Conjugates (inverse rotations for unit quaternions), wxyz."""
    arr = np.array(q, dtype=np.float64)
    arr[..., 1:] *= -1.0
    return arr


def slerp(t_src: npt.ArrayLike, q: npt.ArrayLike, t_dst: npt.ArrayLike) -> Array:
    """Spherical linear interpolation of quaternions (wxyz) onto new times.

    Times outside the source span take the nearest end value.
    """
    ts = np.asarray(t_src, dtype=np.float64)
    td = np.asarray(t_dst, dtype=np.float64)
    qs = check_quaternions(q)
    i = np.clip(np.searchsorted(ts, td, side="right") - 1, 0, len(ts) - 2)
    span = ts[i + 1] - ts[i]
    u = np.clip(np.where(span > 0, (td - ts[i]) / np.where(span > 0, span, 1), 0.0), 0.0, 1.0)
    q0, q1 = qs[i], qs[i + 1]
    dot = np.clip(np.sum(q0 * q1, axis=1), -1.0, 1.0)
    theta = np.arccos(dot)
    small = theta < 1e-6
    s = np.sin(theta)
    w0 = np.where(small, 1 - u, np.sin((1 - u) * theta) / np.where(small, 1, s))
    w1 = np.where(small, u, np.sin(u * theta) / np.where(small, 1, s))
    out = w0[:, None] * q0 + w1[:, None] * q1
    return np.asarray(out / np.linalg.norm(out, axis=1, keepdims=True), dtype=np.float64)


def angular_velocity(t: npt.ArrayLike, q: npt.ArrayLike) -> Array:
    """World-frame angular velocity (rad/s), shape (n, 3), from quaternions (wxyz).

    Central differences: omega = 2 * dq/dt * conj(q), vector part.
    """
    ts = np.asarray(t, dtype=np.float64)
    qs = check_quaternions(q)
    dq = np.gradient(qs, ts, axis=0)
    w = 2.0 * quaternion_multiply(dq, quaternion_conjugate(qs))
    return np.asarray(w[:, 1:])


def to_local(
    p: npt.ArrayLike, q: npt.ArrayLike, frame_p: npt.ArrayLike, frame_q: npt.ArrayLike
) -> tuple[Array, Array]:
    """Express poses in a frame: A^-1 (x - b) and the rotation conj(q_frame) * q.

    Parameters
    ----------
    p : array-like of shape (n, 3)
    q : array-like of shape (n, 4), wxyz
    frame_p : array-like of shape (3,)
        The frame's origin b in the world.
    frame_q : array-like of shape (4,), wxyz
        The frame's orientation (A = matrix_from_quaternion(frame_q)).

    Returns
    -------
    (ndarray of shape (n, 3), ndarray of shape (n, 4))
    """
    A = matrix_from_quaternion(np.asarray(frame_q)[None, :])[0]
    local_p = (np.asarray(p, dtype=np.float64) - np.asarray(frame_p, dtype=np.float64)) @ A
    local_q = quaternion_multiply(quaternion_conjugate(np.asarray(frame_q, dtype=np.float64)), q)
    return np.asarray(local_p), check_quaternions(local_q)


def wrap_angle(a: float) -> float:
    """Return the angle ``a`` (rad) wrapped to [-pi, pi)."""
    return float((a + np.pi) % (2 * np.pi) - np.pi)


def yaw_tilt(q: npt.ArrayLike) -> tuple[Array, Array]:
    """Yaw and tilt (rad) of orientations R = Rz(yaw) Rx(-tilt), wxyz of shape (n, 4).

    The skim tool's convention: yaw about world z, then a tilt about the tool's x axis
    that lowers its open front (positive tilt empties the scoop).
    """
    R = matrix_from_quaternion(q)
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    tilt = -np.arcsin(np.clip(R[:, 2, 1], -1.0, 1.0))
    return np.asarray(yaw), np.asarray(tilt)
