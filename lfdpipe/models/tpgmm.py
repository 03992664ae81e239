"""Task-Parameterised GMM (thesis eqs. 3.10-3.12; Calinon's formulation), vectorised.

Data: each sample seen from P frames, ``X`` of shape (n_samples, P, D), where frame j's
view is A_j^-1 (x - b_j). Model: priors pi_k and, per component and frame, a Gaussian
(mu_kj, Sigma_kj). One EM for all frames: the E-step multiplies the frames' likelihoods
(sums their logs) so the frames share one assignment; the M-step updates every frame's
mean and covariance from those responsibilities. Convergence on the mean
log-likelihood; ``reg_covar`` on every diagonal. The Python loops run over components
and frames (K x P, a handful), never over samples, and no N x N matrix is formed.

Reproduction for new frame poses {A_j, b_j}: per component, the product of the frames'
Gaussians mapped into the world, N(A_j mu_kj + b_j, A_j Sigma_kj A_j^T) (eq. 3.12), then
GMR (:mod:`lfdpipe.models.gmr`) from the input dimensions (time or phase) to the rest.

Frame relevance (thesis §4.2, [57]): per frame j and input value t, the GMR of frame
j's own mixture gives a conditional covariance S_j(t); its precision's determinant,
det(S_j(t)^-1)^(1/D_out), normalised over the frames, says how much frame j constrains
the movement at t (1 = it alone matters).
"""

from __future__ import annotations

import warnings

import numpy as np
import numpy.typing as npt

from lfdpipe.models.gmr import GMR

__all__ = ["TPGMM", "tpgmm_log_likelihood", "gaussian_product", "frame_relevance"]

Array = npt.NDArray[np.float64]
_LOG2PI = float(np.log(2 * np.pi))


def _log_gauss_frames(X: Array, means: Array, covs: Array) -> Array:
    """Sum over frames of log N(X_j | mu_kj, Sigma_kj), shape (n_samples, K).

    Per frame, one GEMM whitens the data for all components at once:
    X_j [L_1j^-T ... L_Kj^-T], minus the whitened means.
    """
    n, P, D = X.shape
    K = means.shape[0]
    chol = np.linalg.cholesky(covs)  # (K, P, D, D)
    inv_t = np.transpose(np.linalg.inv(chol), (0, 1, 3, 2))  # L^-T
    logdet = 2.0 * np.log(np.diagonal(chol, axis1=2, axis2=3)).sum(axis=2)  # (K, P)
    out = np.full((n, K), -0.5 * P * D * _LOG2PI) - 0.5 * logdet.sum(axis=1)[None, :]
    for j in range(P):
        w = np.concatenate(list(inv_t[:, j]), axis=1)  # (D, K*D)
        off = np.einsum("kd,kde->ke", means[:, j], inv_t[:, j]).reshape(-1)
        z = X[:, j, :] @ w
        z -= off
        z3 = z.reshape(n, K, D)
        out -= 0.5 * np.einsum("nkd,nkd->nk", z3, z3)
    return np.asarray(out, dtype=np.float64)


def tpgmm_log_likelihood(
    X: npt.ArrayLike, priors: npt.ArrayLike, means: npt.ArrayLike, covs: npt.ArrayLike
) -> tuple[float, Array]:
    """Mean log-likelihood and responsibilities (n, K) of data (n, P, D)."""
    x = np.asarray(X, dtype=np.float64)
    lp = _log_gauss_frames(x, np.asarray(means), np.asarray(covs))
    with np.errstate(divide="ignore"):
        lp = lp + np.log(np.asarray(priors, dtype=np.float64))[None, :]
    top = lp.max(axis=1, keepdims=True)
    norm = top[:, 0] + np.log(np.exp(lp - top).sum(axis=1))
    return float(norm.mean()), np.asarray(np.exp(lp - norm[:, None]))


def _m_step(X: Array, resp: Array, reg: float) -> tuple[Array, Array, Array]:
    """Priors, per-frame means and covariances from responsibilities (one GEMM each)."""
    n, P, D = X.shape
    K = resp.shape[1]
    nk = resp.sum(axis=0) + 10 * np.finfo(float).eps
    priors = nk / nk.sum()
    flat = X.reshape(n, P * D)
    means = (resp.T @ flat / nk[:, None]).reshape(K, P, D)
    covs = np.empty((K, P, D, D))
    for k in range(K):
        diff = flat - means[k].reshape(-1)
        weighted = diff * resp[:, k : k + 1]
        full = weighted.T @ diff / nk[k]  # (P*D, P*D); keep the per-frame diagonal blocks
        for j in range(P):
            covs[k, j] = full[j * D : (j + 1) * D, j * D : (j + 1) * D]
    covs += reg * np.eye(D)
    return priors, means, covs


class TPGMM:
    """TP-GMM estimator in scikit-learn style.

    Parameters
    ----------
    n_components : int
    reg_covar : float
        Added to every covariance diagonal.
    max_iter : int
    tol : float
        Stop when the mean log-likelihood improves by less than this.
    init : {"time", "kmeans"}
        ``time``: equal-size bins along input column 0 (time or phase) of frame 0;
        ``kmeans``: k-means on all frames' views side by side.
    random_state : int
        Seeds k-means.

    Attributes
    ----------
    weights_ : ndarray of shape (n_components,)
    means_ : ndarray of shape (n_components, n_frames, n_features)
    covariances_ : ndarray of shape (n_components, n_frames, n_features, n_features)
    converged_, n_iter_, lower_bound_ : bool, int, float
    """

    def __init__(
        self,
        n_components: int = 5,
        reg_covar: float = 1e-6,
        max_iter: int = 200,
        tol: float = 1e-5,
        init: str = "time",
        random_state: int = 0,
    ) -> None:
        self.n_components = n_components
        self.reg_covar = reg_covar
        self.max_iter = max_iter
        self.tol = tol
        self.init = init
        self.random_state = random_state

    def _initial_resp(self, X: Array) -> Array:
        n = X.shape[0]
        K = self.n_components
        if self.init == "time":
            order = np.argsort(X[:, 0, 0], kind="stable")
            labels = np.empty(n, dtype=np.int64)
            labels[order] = np.minimum(np.arange(n) * K // n, K - 1)
        elif self.init == "kmeans":
            from sklearn.cluster import KMeans

            flat = X.reshape(n, -1)
            labels = KMeans(K, n_init=1, random_state=self.random_state).fit_predict(flat)
        else:
            raise ValueError(f"init must be 'time' or 'kmeans', got {self.init!r}")
        resp = np.zeros((n, K))
        resp[np.arange(n), labels] = 1.0
        return resp

    def fit(self, X: npt.ArrayLike, warm_start: tuple[Array, Array, Array] | None = None) -> TPGMM:
        """Fit on data of shape (n_samples, n_frames, n_features); returns self.

        ``warm_start`` (weights, means, covariances) starts EM from an existing model
        (incremental update) instead of the initialisation.
        """
        x = np.asarray(X, dtype=np.float64)
        if x.ndim != 3:
            raise ValueError(f"Expected X with shape (n, P, D), got {x.shape}")
        if warm_start is None:
            priors, means, covs = _m_step(x, self._initial_resp(x), self.reg_covar)
        else:
            priors, means, covs = (np.array(a, dtype=np.float64) for a in warm_start)
        prev = -np.inf
        self.converged_ = False
        self.n_iter_ = 0
        while self.n_iter_ < self.max_iter:
            self.n_iter_ += 1
            ll, resp = tpgmm_log_likelihood(x, priors, means, covs)
            if abs(ll - prev) < self.tol:
                self.converged_ = True
                break
            prev = ll
            priors, means, covs = _m_step(x, resp, self.reg_covar)
        # finish with an E-step so the reported likelihood matches the parameters
        self.lower_bound_, _ = tpgmm_log_likelihood(x, priors, means, covs)
        if not self.converged_:
            warnings.warn(f"TP-GMM EM did not converge in {self.max_iter} iterations", stacklevel=2)
        self.weights_, self.means_, self.covariances_ = priors, means, covs
        return self

    @classmethod
    def from_params(cls, weights: Array, means: Array, covariances: Array) -> TPGMM:
        """Build a fitted model from stored priors, per-frame means and covariances."""
        model = cls(n_components=len(weights))
        model.weights_, model.means_, model.covariances_ = weights, means, covariances
        model.converged_, model.n_iter_, model.lower_bound_ = True, 0, float("nan")
        return model

    def product(
        self, A: npt.ArrayLike, b: npt.ArrayLike, frames: npt.ArrayLike | None = None
    ) -> tuple[Array, Array, Array]:
        """Return the world-frame GMM for frame poses A (P, D, D), b (P, D) (eq. 3.12)."""
        idx = np.arange(self.means_.shape[1]) if frames is None else np.asarray(frames)
        mu, cov = gaussian_product(self.means_[:, idx], self.covariances_[:, idx], A, b)
        return self.weights_, mu, cov

    def reproduce(
        self,
        A: npt.ArrayLike,
        b: npt.ArrayLike,
        t: npt.ArrayLike,
        frames: npt.ArrayLike | None = None,
        n_in: int = 1,
    ) -> tuple[Array, Array]:
        """GMR of the product GMM: outputs (T, D - n_in) and covariances at inputs ``t``."""
        w, mu, cov = self.product(A, b, frames)
        D = mu.shape[1]
        model = GMR.from_gmm(w, mu, cov, np.arange(n_in), np.arange(n_in, D))
        return model.predict(np.asarray(t, dtype=np.float64).reshape(-1, n_in))


def gaussian_product(
    means: npt.ArrayLike, covs: npt.ArrayLike, A: npt.ArrayLike, b: npt.ArrayLike
) -> tuple[Array, Array]:
    """Per component, the product over frames of N(A_j mu_kj + b_j, A_j S_kj A_j^T).

    means (K, P, D), covs (K, P, D, D), A (P, D, D), b (P, D) -> (K, D), (K, D, D).
    """
    m = np.asarray(means, dtype=np.float64)
    S = np.asarray(covs, dtype=np.float64)
    A_ = np.asarray(A, dtype=np.float64)
    b_ = np.asarray(b, dtype=np.float64)
    mw = np.einsum("pij,kpj->kpi", A_, m) + b_[None]
    Sw = np.einsum("pij,kpjl,pml->kpim", A_, S, A_)
    prec = np.linalg.inv(Sw)  # (K, P, D, D)
    lam = prec.sum(axis=1)
    cov = np.linalg.inv(lam)
    mu = np.einsum("kij,kj->ki", cov, np.einsum("kpij,kpj->ki", prec, mw))
    return mu, cov


def frame_relevance(model: TPGMM, t: npt.ArrayLike, n_in: int = 1) -> Array:
    """Normalised precision determinant per frame and input value, shape (T, P)."""
    tt = np.asarray(t, dtype=np.float64).reshape(-1, n_in)
    P = model.means_.shape[1]
    D = model.means_.shape[2]
    scores = np.empty((tt.shape[0], P))
    for j in range(P):
        g = GMR.from_gmm(
            model.weights_,
            model.means_[:, j],
            model.covariances_[:, j],
            np.arange(n_in),
            np.arange(n_in, D),
        )
        _, cov = g.predict(tt)
        sign, logdet = np.linalg.slogdet(cov)
        scores[:, j] = np.exp(-logdet / (D - n_in))
    return np.asarray(scores / scores.sum(axis=1, keepdims=True))
