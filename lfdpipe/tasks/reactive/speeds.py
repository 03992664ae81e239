"""The speeds a mobile robot drives with a state: a joint GMM with GMR to the commands.

A GMM over [inputs, lsp, asp] (K by BIC over a range unless given) and Gaussian mixture
regression from the inputs to the two speeds (the tunnel paper's §II.C), with each
component's majority action; an update warm-starts EM from the parent's mixture. The
closed loop may take its forward speed from the GMR mean for the state it reads.
"""

from __future__ import annotations

from typing import TypedDict

import numpy as np

from lfdpipe.models.gmm import GMMFit, fit_gmm, update_gmm
from lfdpipe.models.gmr import GMR, log_gaussian

__all__ = ["fit_speeds_gmr", "mean_log_likelihood", "SpeedsMetrics"]


class SpeedsMetrics(TypedDict):
    """The speeds' GMM and GMR in ``model.json`` ``metrics.gmr``."""

    log_likelihood: float
    bic: float
    bic_curve: dict[str, float]
    n_components: int
    n_iter: int
    converged: bool
    action_accuracy_train: float
    speed_rmse: dict[str, float]


def fit_speeds_gmr(
    X: np.ndarray,
    labels: np.ndarray,
    actions: list[str],
    n_in: int,
    k: int | tuple[int, int],
    seed: int,
    reg_covar: float,
    max_iter: int,
    tol: float,
    parent: dict[str, np.ndarray] | None = None,
) -> tuple[dict[str, np.ndarray], SpeedsMetrics]:
    """Fit the GMM over ``X`` = [inputs, lsp, asp] and GMR to the speeds.

    Parameters
    ----------
    X : ndarray of shape (n_samples, n_in + 2)
    labels : ndarray of shape (n_samples,)
        Each sample's action (a name in ``actions``).
    k : int or (int, int)
        The number of components, or the range BIC picks it from.
    parent : dict, optional
        The parent's ``weights``, ``means``, ``covariances``: EM warm-starts from them.

    Returns
    -------
    arrays : dict
        ``weights``, ``means``, ``covariances`` and ``component_action`` (the action each
        component is most responsible for, as an index into ``actions``).
    metrics : dict
        Log-likelihood, BIC (and its curve), components, iterations, the training
        accuracy of the components' actions and the speeds' RMSE.
    """
    if parent is None:
        gm = fit_gmm(X, k, seed, reg_covar, max_iter, tol)
    else:
        prev = GMMFit(parent["weights"], parent["means"], parent["covariances"], 0.0, 0.0, 0, True)
        gm = update_gmm(prev, X, seed, reg_covar, max_iter, tol)
    i_in, i_out = np.arange(n_in), np.array([n_in, n_in + 1])
    model = GMR.from_gmm(gm.weights, gm.means, gm.covariances, i_in, i_out)
    resp = model.responsibilities(X[:, :n_in])
    score = np.stack([resp[labels == a].sum(axis=0) for a in actions])  # (A, K)
    comp_action = np.argmax(score, axis=0)
    p_action = np.stack([resp[:, comp_action == i].sum(axis=1) for i in range(len(actions))], 1)
    pred = np.array(actions, dtype=object)[np.argmax(p_action, axis=1)]
    speeds = model.predict_mean(X[:, :n_in])
    metrics: SpeedsMetrics = {
        "log_likelihood": round(gm.log_likelihood, 6),
        "bic": round(gm.bic, 3),
        "bic_curve": {str(k_): round(v, 3) for k_, v in gm.bic_curve.items()},
        "n_components": len(gm.weights),
        "n_iter": gm.n_iter,
        "converged": gm.converged,
        "action_accuracy_train": round(float(np.mean(pred == labels)), 4),
        "speed_rmse": {
            "lsp_mps": round(float(np.sqrt(np.mean((speeds[:, 0] - X[:, n_in]) ** 2))), 4),
            "asp_rad_s": round(float(np.sqrt(np.mean((speeds[:, 1] - X[:, n_in + 1]) ** 2))), 4),
        },
    }
    arrays = {
        "weights": gm.weights,
        "means": gm.means,
        "covariances": gm.covariances,
        "component_action": comp_action.astype(np.int64),
    }
    return arrays, metrics


def mean_log_likelihood(arrays: dict[str, np.ndarray], X: np.ndarray) -> float:
    """Mean log-likelihood (nats per sample) of ``X`` under a stored GMM."""
    chol = np.linalg.cholesky(np.asarray(arrays["covariances"], dtype=np.float64))
    ll = log_gaussian(X, np.asarray(arrays["means"], dtype=np.float64), chol)
    ll = ll + np.log(np.asarray(arrays["weights"], dtype=np.float64))[None, :]
    return float(np.mean(np.logaddexp.reduce(ll, axis=1)))
