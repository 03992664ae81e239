"""Gaussian Mixture Regression (paper eqs. 12-17), vectorised over queries and components.

For a mixture with priors pi_k, means mu_k and covariances Sigma_k over [inputs, outputs],
the regression matrices A_k = Sigma_oi,k Sigma_ii,k^-1 and conditional covariances
S_k = Sigma_oo,k - A_k Sigma_io,k are computed once (:class:`GMR`); a query x gets
responsibilities gamma_k(x) proportional to pi_k N(x | mu_i,k, Sigma_ii,k), in the log
domain (log-sum-exp), and

    mean(x) = sum_k gamma_k (mu_o,k + A_k (x - mu_i,k))                    (eq. 17)
    cov(x)  = sum_k gamma_k (S_k + m_k m_k^T) - mean mean^T  (exact, total variance)

The paper's eq. 18, sum_k gamma_k^2 S_k, is available as ``covariance="paper"``: it
drops the spread of the component means and shrinks the within-component term by gamma,
so it underestimates the conditional covariance wherever components overlap.

References: Calinon, "A tutorial on task-parameterized movement learning and retrieval"
(2016); the seed paper, §II.C.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["GMR", "gmr_predict", "log_gaussian", "logsumexp"]

Array = npt.NDArray[np.float64]
_LOG2PI = float(np.log(2 * np.pi))
#: Queries per block in batch prediction.
BLOCK = 1024


def log_gaussian(X: Array, means: Array, chol: Array) -> Array:
    """Log N(x | mu_k, Sigma_k) for every row and component, shape (n_samples, n_components).

    ``chol`` holds the lower Cholesky factors of the covariances, shape (K, D, D).
    """
    diff = X[:, None, :] - means[None, :, :]  # (N, K, D)
    K, D = means.shape
    z = np.empty_like(diff)
    for k in range(K):  # a triangular solve per component; vectorised over queries
        z[:, k, :] = np.linalg.solve(chol[k], diff[:, k, :].T).T
    logdet = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
    out = -0.5 * (np.einsum("nkd,nkd->nk", z, z) + logdet[None, :] + D * _LOG2PI)
    return np.asarray(out, dtype=np.float64)


def logsumexp(a: Array, axis: int = -1, keepdims: bool = False) -> Array:
    """log(sum(exp(a))) along ``axis`` of a real array: scipy.special.logsumexp's numbers.

    The same operations in the same order as scipy's (the largest term taken out, the
    rest summed by ``log1p``, the direct sum where that is not finite), so every value is
    bit for bit scipy's, without its array-API dispatch: 0.2 ms a call there against
    about 15 us here, and the reactive closed loop calls it five times a decision.
    """
    a = np.asarray(a, dtype=np.float64)
    if a.shape[axis] == 0:  # an empty sum: log 0
        out = np.full_like(np.sum(a, axis=axis, keepdims=True), -np.inf)
        return np.asarray(out if keepdims else np.squeeze(out, axis=axis), dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        out_inf = np.log(np.sum(np.exp(a), axis=axis, keepdims=True))
        a_max = np.max(a, axis=axis, keepdims=True)
        top = a == a_max
        m = np.sum(top.astype(np.float64), axis=axis, keepdims=True)
        s = np.sum(np.exp(np.where(top, -np.inf, a) - a_max), axis=axis, keepdims=True)
        s = np.where(s == 0, s, s / m)
        out = np.log1p(s) + np.log(m) + a_max
    out = np.where(np.isfinite(out), out, out_inf)
    return np.asarray(out if keepdims else np.squeeze(out, axis=axis), dtype=np.float64)


def _cached(obj: object, name: str, make: Any) -> Array:
    """Per-instance cache on a frozen dataclass (derived arrays, computed once)."""
    found = obj.__dict__.get(name)
    if found is None:
        found = make()
        object.__setattr__(obj, name, found)
    return found  # type: ignore[no-any-return]


@dataclass(frozen=True)
class GMR:
    """Precomputed conditioning of a GMM on the input dimensions ``i_in``.

    Build with :meth:`from_gmm`; call :meth:`predict`. Every query-dependent step is a
    batched matrix product over the K components, so one query costs a few numpy calls
    and 10^5 queries a few BLAS calls.
    """

    log_norm: Array  # log pi_k - log det(Sigma_ii,k) / 2 - D_in log(2 pi) / 2
    mu_in: Array  # (K, Di)
    mu_out: Array  # (K, Do)
    whiten_t: Array  # (K, Di, Di): L_k^-T, so ||(x - mu) L^-T||^2 is the Mahalanobis term
    A_t: Array  # (K, Di, Do): regression matrices, transposed
    cond_cov: Array  # (K, Do, Do)

    @classmethod
    def from_gmm(
        cls,
        priors: npt.ArrayLike,
        means: npt.ArrayLike,
        covariances: npt.ArrayLike,
        i_in: npt.ArrayLike,
        i_out: npt.ArrayLike,
    ) -> GMR:
        """Condition the mixture (priors (K,), means (K, D), covariances (K, D, D))."""
        pi = np.asarray(priors, dtype=np.float64)
        mu = np.asarray(means, dtype=np.float64)
        cov = np.asarray(covariances, dtype=np.float64)
        ii = np.asarray(i_in, dtype=np.int64)
        io = np.asarray(i_out, dtype=np.int64)
        s_ii = cov[:, ii[:, None], ii[None, :]]
        s_oi = cov[:, io[:, None], ii[None, :]]
        s_oo = cov[:, io[:, None], io[None, :]]
        chol = np.linalg.cholesky(s_ii)
        eye = np.broadcast_to(np.eye(len(ii)), s_ii.shape)
        inv_chol = np.linalg.solve(chol, eye)  # L^-1
        A = s_oi @ np.linalg.inv(s_ii)
        cond = s_oo - A @ np.transpose(s_oi, (0, 2, 1))
        with np.errstate(divide="ignore"):
            log_pi = np.log(pi)
        logdet = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
        log_norm = log_pi - 0.5 * (logdet + len(ii) * _LOG2PI)
        return cls(
            log_norm,
            mu[:, ii],
            mu[:, io],
            np.ascontiguousarray(np.transpose(inv_chol, (0, 2, 1))),
            np.ascontiguousarray(np.transpose(A, (0, 2, 1))),
            cond,
        )

    def _terms(self, X: npt.ArrayLike) -> tuple[Array, Array]:
        """Responsibilities (N, K) and per-component conditional means (N, K, Do).

        Two GEMMs over all components at once: x [L_1^-T ... L_K^-T] gives the whitened
        queries, x [A_1^T ... A_K^T] the regression terms; the component offsets are
        precomputed, so no (K, N, D) difference array is ever formed.
        """
        x = np.atleast_2d(np.asarray(X, dtype=np.float64))
        n = x.shape[0]
        K, di = self.mu_in.shape
        do = self.mu_out.shape[1]
        z = x @ self._w_all  # (N, K*Di): the whitened queries
        z -= self._w_off.reshape(-1)
        z3 = z.reshape(n, K, di)
        logp = np.einsum("nki,nki->nk", z3, z3)
        logp *= -0.5
        logp += self.log_norm
        logp -= logp.max(axis=1, keepdims=True)
        np.exp(logp, out=logp)
        logp /= logp.sum(axis=1, keepdims=True)
        m = x @ self._a_all
        m += self._a_off.reshape(-1)
        return logp, m.reshape(n, K, do)

    @property
    def _w_all(self) -> Array:
        return _cached(self, "_w_all_", lambda: np.concatenate(list(self.whiten_t), axis=1))

    @property
    def _w_off(self) -> Array:
        return _cached(self, "_w_off_", lambda: np.einsum("ki,kij->kj", self.mu_in, self.whiten_t))

    @property
    def _a_all(self) -> Array:
        return _cached(self, "_a_all_", lambda: np.concatenate(list(self.A_t), axis=1))

    @property
    def _a_off(self) -> Array:
        return _cached(
            self,
            "_a_off_",
            lambda: self.mu_out - np.einsum("ki,kio->ko", self.mu_in, self.A_t),
        )

    def responsibilities(self, X: npt.ArrayLike) -> Array:
        """gamma_k(x), shape (n_samples, n_components) (eq. 16, log-sum-exp)."""
        return self._terms(X)[0]

    def predict_mean(self, X: npt.ArrayLike) -> Array:
        """Conditional mean of the outputs, shape (n_samples, D_out) (eq. 17).

        Large batches run in blocks of :data:`BLOCK` queries so the intermediate arrays
        stay in cache (3x faster at 10^5 queries than one pass).
        """
        x = np.atleast_2d(np.asarray(X, dtype=np.float64))
        out = np.empty((x.shape[0], self.mu_out.shape[1]))
        for lo in range(0, x.shape[0], BLOCK):
            g, m = self._terms(x[lo : lo + BLOCK])
            out[lo : lo + BLOCK] = np.einsum("nk,nko->no", g, m)
        return out

    def predict(self, X: npt.ArrayLike, covariance: str = "exact") -> tuple[Array, Array]:
        """Conditional mean (n, D_out) and covariance (n, D_out, D_out) of the outputs.

        ``covariance``: ``"exact"`` (law of total variance) or ``"paper"`` (eq. 18).
        """
        g, m = self._terms(X)
        mean = np.einsum("nk,nko->no", g, m)
        if covariance == "paper":
            cov = np.einsum("nk,kop->nop", g**2, self.cond_cov)
        elif covariance == "exact":
            gm = g[:, :, None] * m
            second = np.einsum("nk,kop->nop", g, self.cond_cov) + np.einsum("nko,nkp->nop", gm, m)
            cov = second - mean[:, :, None] * mean[:, None, :]
        else:
            raise ValueError(f"covariance must be 'exact' or 'paper', got {covariance!r}")
        return mean, cov


def gmr_predict(
    priors: npt.ArrayLike,
    means: npt.ArrayLike,
    covariances: npt.ArrayLike,
    i_in: npt.ArrayLike,
    i_out: npt.ArrayLike,
    X: npt.ArrayLike,
    covariance: str = "exact",
) -> tuple[Array, Array]:
    """Condition the mixture and predict at ``X`` (n, len(i_in)) in one call."""
    return GMR.from_gmm(priors, means, covariances, i_in, i_out).predict(X, covariance)
