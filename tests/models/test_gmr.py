from __future__ import annotations

import numpy as np
import pytest
from gmr import GMM
from scipy.special import logsumexp as scipy_logsumexp
from scipy.stats import multivariate_normal

from lfdpipe.models.gmm import fit_gmm, update_gmm
from lfdpipe.models.gmr import GMR, log_gaussian, logsumexp


def random_mixture(seed: int, k: int = 4, d: int = 5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(k, d, d))
    return (
        rng.dirichlet(np.ones(k)),
        rng.normal(size=(k, d)) * 2,
        a @ np.transpose(a, (0, 2, 1)) + 0.5 * np.eye(d),
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gmr_matches_the_gmr_package(seed: int) -> None:
    pi, mu, cov = random_mixture(seed)
    i_in, i_out = np.array([0, 2, 3]), np.array([1, 4])
    X = np.random.default_rng(seed + 10).normal(size=(50, 3)) * 2
    ours = GMR.from_gmm(pi, mu, cov, i_in, i_out)
    ref = GMM(n_components=4, priors=pi, means=mu, covariances=cov)
    mean, c = ours.predict(X)
    assert np.abs(mean - ref.predict(i_in, X)).max() < 1e-9
    assert np.abs(ours.predict_mean(X) - mean).max() < 1e-12
    for n in range(0, 50, 7):
        mvn = ref.condition(i_in, X[n]).to_mvn()  # moment-matched conditional = exact covariance
        assert np.abs(mvn.covariance - c[n]).max() < 1e-9


def test_one_component_gmr_is_linear_regression() -> None:
    rng = np.random.default_rng(3)
    x = rng.normal(size=(2000, 2))
    y = x @ np.array([[1.5], [-0.7]]) + 0.3 + 0.1 * rng.normal(size=(2000, 1))
    data = np.hstack([x, y])
    mu, cov = data.mean(axis=0), np.cov(data.T, bias=True)
    model = GMR.from_gmm([1.0], mu[None], cov[None], [0, 1], [2])
    design = np.hstack([x, np.ones((2000, 1))])
    beta, *_ = np.linalg.lstsq(design, y, rcond=None)
    q = rng.normal(size=(20, 2))
    assert np.allclose(model.predict_mean(q), np.hstack([q, np.ones((20, 1))]) @ beta, atol=1e-10)


def test_densities_match_scipy() -> None:
    pi, mu, cov = random_mixture(4)
    X = np.random.default_rng(5).normal(size=(30, 5))
    got = log_gaussian(X, mu, np.linalg.cholesky(cov))
    for k in range(4):
        assert np.allclose(got[:, k], multivariate_normal(mu[k], cov[k]).logpdf(X), atol=1e-10)


def test_logsumexp_is_scipys_bit_for_bit() -> None:
    """The policy's log-sum-exp gives scipy's numbers exactly: ties, -inf, +inf, NaN."""
    rng = np.random.default_rng(0)
    for _ in range(3000):
        a = rng.normal(0.0, 10 ** rng.uniform(-2, 3), (int(rng.integers(1, 6)), 8))
        kind = rng.integers(5)
        if kind == 1:
            a[rng.random(a.shape) < 0.4] = -np.inf  # unseen actions, whole rows too
        elif kind == 2:
            a = np.round(a)  # ties for the largest term
        elif kind == 3:
            a[rng.random(a.shape) < 0.2] = np.inf
        elif kind == 4:
            a[rng.random(a.shape) < 0.2] = np.nan
        for axis, keep in ((1, False), (1, True), (0, False)):
            with np.errstate(all="ignore"):
                want = scipy_logsumexp(a, axis=axis, keepdims=keep)
            got = logsumexp(a, axis=axis, keepdims=keep)
            assert got.shape == want.shape
            assert np.array_equal(got.view(np.int64), want.view(np.int64)) or np.array_equal(
                got, want, equal_nan=True
            ), a
    assert logsumexp(np.zeros((3, 0)), axis=1).tolist() == [-np.inf] * 3


def test_paper_covariance_underestimates_where_components_overlap() -> None:
    pi = np.array([0.5, 0.5])
    mu = np.array([[0.0, -1.0], [0.0, 1.0]])  # same input, different outputs
    cov = np.array([np.eye(2) * 0.1, np.eye(2) * 0.1])
    g = GMR.from_gmm(pi, mu, cov, [0], [1])
    _, exact = g.predict([[0.0]])
    _, paper = g.predict([[0.0]], covariance="paper")
    assert exact[0, 0, 0] == pytest.approx(0.1 + 1.0)  # within + between components
    assert paper[0, 0, 0] == pytest.approx(0.25 * 0.1 * 2)
    with pytest.raises(ValueError, match="covariance must be"):
        g.predict([[0.0]], covariance="other")


def test_gmm_recovers_a_known_mixture_and_bic_picks_k() -> None:
    rng = np.random.default_rng(6)
    true_means = np.array([[0.0, 0.0], [5.0, 5.0], [-5.0, 5.0]])
    X = np.vstack([rng.normal(m, 0.5, size=(400, 2)) for m in true_means])
    fit = fit_gmm(X, (1, 6), seed=0)
    assert len(fit.weights) == 3
    assert min(fit.bic_curve, key=fit.bic_curve.get) == 3  # type: ignore[arg-type]
    order = np.argsort(fit.means[:, 0] + 10 * fit.means[:, 1])
    assert np.allclose(
        fit.means[order], true_means[np.argsort(true_means[:, 0] + 10 * true_means[:, 1])], atol=0.1
    )
    assert np.allclose(fit.weights, 1 / 3, atol=0.02)
    assert np.allclose(fit.covariances, 0.25 * np.eye(2), atol=0.05)
    # a warm-started update on more of the same data stays put and converges fast
    more = np.vstack([X, np.vstack([rng.normal(m, 0.5, size=(200, 2)) for m in true_means])])
    upd = update_gmm(fit, more)
    assert upd.converged and upd.n_iter <= 5
    assert np.allclose(np.sort(upd.means[:, 0]), np.sort(fit.means[:, 0]), atol=0.1)
