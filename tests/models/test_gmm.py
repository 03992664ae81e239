"""fit_gmm's rule for large N: K by BIC on a subsample, the chosen K fitted on every sample."""

from __future__ import annotations

import numpy as np
import pytest

from lfdpipe.models import gmm


def _blobs(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    centres = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]])
    return centres[rng.integers(0, 3, n)] + 0.3 * rng.normal(size=(n, 2))


def test_over_the_limit_k_comes_from_the_subsample_and_the_fit_from_every_sample(monkeypatch):
    X = _blobs(3000)
    full = gmm.fit_gmm(X, (1, 5), seed=0)  # under the limit: every K on every sample
    monkeypatch.setattr(gmm, "SELECT_SAMPLES", 400)
    ruled = gmm.fit_gmm(X, (1, 5), seed=0)
    assert len(full.weights) == len(ruled.weights) == 3
    # the BIC curve is the subsample's (smaller numbers), the fit is on all 3000 samples
    assert ruled.bic_curve[3] < full.bic_curve[3] / 2
    assert ruled.log_likelihood == pytest.approx(full.log_likelihood, abs=1e-3)
    assert ruled.bic == pytest.approx(full.bic, rel=1e-4)
    order = np.argsort(ruled.means[:, 0] + 10 * ruled.means[:, 1])
    want = np.argsort(full.means[:, 0] + 10 * full.means[:, 1])
    np.testing.assert_allclose(ruled.means[order], full.means[want], atol=1e-3)


def test_a_single_k_never_subsamples(monkeypatch):
    X = _blobs(1000)
    monkeypatch.setattr(gmm, "SELECT_SAMPLES", 100)
    one = gmm.fit_gmm(X, 3, seed=0)
    monkeypatch.setattr(gmm, "SELECT_SAMPLES", 10_000)
    assert np.array_equal(one.means, gmm.fit_gmm(X, 3, seed=0).means)
