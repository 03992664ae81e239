from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from lfdpipe.models.tpgmm import TPGMM, frame_relevance, gaussian_product


def frame(p: np.ndarray, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    A = np.eye(4)
    A[1:, 1:] = Rotation.from_euler("z", yaw).as_matrix()
    return A, np.r_[0.0, p]


def demos(seed: int = 1, m: int = 6, arc: float = 0.3, yaw: float = 0.3) -> tuple[np.ndarray, list]:
    """Reaching from frame 1's origin to frame 2's, with an arc in frame 1's y."""
    rng = np.random.default_rng(seed)
    views, poses = [], []
    for _ in range(m):
        # frames vary as the skim task's do: tenths of a metre, tenths of a radian
        p1, p2 = rng.uniform(-0.3, 0.3, 3), rng.uniform(-0.3, 0.3, 3) + [2, 0, 0]
        (A1, b1), (A2, b2) = frame(p1, rng.uniform(-yaw, yaw)), frame(p2, rng.uniform(-yaw, yaw))
        t = np.linspace(0, 1, 150)
        s = 3 * t**2 - 2 * t**3
        x = (
            p1 * (1 - s)[:, None]
            + p2 * s[:, None]
            + (A1[1:, 1:] @ [0, arc, 0]) * np.sin(np.pi * t)[:, None]
        )
        pts = np.column_stack([t, x])
        views.append(
            np.stack([np.linalg.solve(A, (pts - b).T).T for A, b in ((A1, b1), (A2, b2))], 1)
        )
        poses.append(((A1, A2), (b1, b2), x))
    return np.vstack(views), poses


def test_reproduction_moves_rigidly_with_the_frames() -> None:
    X, _ = demos()
    model = TPGMM(6, reg_covar=1e-5).fit(X)
    rng = np.random.default_rng(9)
    (A1, b1), (A2, b2) = frame(np.r_[0.2, 0.1, 0.0], 0.4), frame(np.r_[2.4, -0.3, 0.2], -0.2)
    A, b = np.stack([A1, A2]), np.stack([b1, b2])
    t = np.linspace(0, 1, 40)
    base, base_cov = model.reproduce(A, b, t)
    # one rigid transform applied to both frames
    R = Rotation.from_euler("xyz", rng.uniform(-1, 1, 3)).as_matrix()
    T = np.eye(4)
    T[1:, 1:] = R
    c = np.r_[0.0, rng.normal(size=3)]
    moved, moved_cov = model.reproduce(T[None] @ A, (b @ T.T) + c, t)
    assert np.allclose(moved, base @ R.T + c[1:], atol=1e-9)
    assert np.allclose(moved_cov, R @ base_cov @ R.T, atol=1e-9)


def test_reproduction_for_training_frames_stays_close_to_the_demonstrations() -> None:
    # frames moved (not turned) between demonstrations: one shape, so GMR with time as
    # input can follow it; the error left is GMR's piecewise-linear approximation
    X, poses = demos(arc=0.0, yaw=0.0)
    model = TPGMM(4, reg_covar=1e-5).fit(X)
    assert model.converged_
    for (A1, A2), (b1, b2), x in poses:
        mean, _ = model.reproduce(np.stack([A1, A2]), np.stack([b1, b2]), np.linspace(0, 1, 150))
        err = np.linalg.norm(mean - x, axis=1)
        assert np.mean(err) < 0.1  # 5 % of the 2 m reach
        assert err[0] < 0.05 and err[-1] < 0.05  # pinned by the frames at both ends


def test_gaussian_product_of_identical_gaussians_halves_the_covariance() -> None:
    mu = np.array([[[0.0, 1.0], [0.0, 1.0]]])
    cov = np.array([[np.eye(2), np.eye(2)]])
    A = np.stack([np.eye(2), np.eye(2)])
    m, c = gaussian_product(mu, cov, A, np.zeros((2, 2)))
    assert np.allclose(m, [[0.0, 1.0]]) and np.allclose(c, 0.5 * np.eye(2))


def test_relevance_is_normalised_and_favours_the_tight_frame() -> None:
    X, _ = demos()
    model = TPGMM(6, reg_covar=1e-5).fit(X)
    rel = frame_relevance(model, np.linspace(0, 1, 11))
    assert np.allclose(rel.sum(axis=1), 1.0)
    assert rel[0, 0] > 0.9 and rel[-1, 1] > 0.9  # start pinned to frame 1, end to frame 2
