from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from lfdpipe.signal.geometry import (
    bad_pose_rows,
    matrix_from_quaternion,
    quaternion_multiply,
    slerp,
    to_local,
    yaw_tilt,
)


def wxyz(r: Rotation) -> np.ndarray:
    q = r.as_quat()  # scipy is xyzw
    return np.column_stack([q[:, 3], q[:, :3]])


def test_matrix_matches_scipy() -> None:
    r = Rotation.random(20, random_state=3)
    assert np.allclose(matrix_from_quaternion(wxyz(r)), r.as_matrix(), atol=1e-12)


def test_slerp_matches_scipy() -> None:
    r = Rotation.random(2, random_state=4)
    from scipy.spatial.transform import Slerp

    t = np.linspace(0, 1, 11)
    ref = Slerp([0, 1], r)(t)
    got = slerp([0.0, 1.0], wxyz(r), t)
    assert np.allclose(np.abs(np.sum(got * wxyz(ref), axis=1)), 1.0, atol=1e-12)


def test_to_local_inverts_the_frame() -> None:
    rng = np.random.default_rng(5)
    frame = Rotation.random(1, random_state=6)
    b = rng.normal(size=3)
    local_p = rng.normal(size=(7, 3))
    local_q = wxyz(Rotation.random(7, random_state=7))
    world_p = local_p @ frame.as_matrix()[0].T + b
    world_q = quaternion_multiply(wxyz(frame)[0], local_q)
    p, q = to_local(world_p, world_q, b, wxyz(frame)[0])
    assert np.allclose(p, local_p, atol=1e-12)
    assert np.allclose(np.abs(np.sum(q * local_q, axis=1)), 1.0, atol=1e-12)


def test_yaw_tilt_inverts_the_tool_convention() -> None:
    from lfdpipe.sim.skim import tool_quat_xyzw

    rng = np.random.default_rng(0)
    yaw = rng.uniform(-3.0, 3.0, 50)
    tilt = rng.uniform(-1.2, 1.2, 50)
    xyzw = np.array([tool_quat_xyzw(a, b) for a, b in zip(yaw, tilt, strict=True)])
    got_yaw, got_tilt = yaw_tilt(xyzw[:, [3, 0, 1, 2]])
    assert np.allclose(got_yaw, yaw, atol=1e-9) and np.allclose(got_tilt, tilt, atol=1e-9)


def test_frame_transforms_leave_the_tilt_alone() -> None:
    from lfdpipe.tasks.frameskill.frames import frame_transforms

    q = Rotation.from_euler("z", 40, degrees=True).as_quat()  # xyzw
    pose = {"tp1": np.r_[0.3, -0.2, 0.1, q[3], q[0], q[1], q[2]]}
    A, b = frame_transforms(pose, ["tp1"], extra=1)
    assert A.shape == (1, 5, 5) and b.shape == (1, 5)
    assert A[0, 4, 4] == 1.0 and not A[0, 4, :4].any() and not A[0, :4, 4].any()
    assert b[0, 4] == 0.0 and np.allclose(b[0, 1:4], [0.3, -0.2, 0.1])
    assert np.allclose(A[0, 1:4, 1:4], Rotation.from_quat(q).as_matrix())


def test_bad_pose_rows_finds_non_finite_numbers_and_zero_quaternions() -> None:
    p = np.zeros((6, 3))
    q = np.tile([1.0, 0.0, 0.0, 0.0], (6, 1))
    p[1, 2] = np.nan
    q[3] = 0.0
    q[4] = [np.inf, 0.0, 0.0, 0.0]
    q[5] = [0.0, 0.0, 2e-6, 0.0]  # short, but a rotation once normalised
    assert bad_pose_rows(p, q).tolist() == [1, 3, 4]
    assert bad_pose_rows(p[0], q[0]).size == 0
