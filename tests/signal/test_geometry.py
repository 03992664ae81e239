from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from lfdpipe.signal.geometry import matrix_from_quaternion, quaternion_multiply, slerp, to_local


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
