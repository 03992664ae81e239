"""GMM with k-means initialisation and EM (paper §II.C.1-3): scikit-learn's, not ours.

:func:`fit_gmm` fits ``GaussianMixture(init_params="kmeans", covariance_type="full")``;
with a range of K it keeps the K of lowest BIC and returns the whole BIC curve.
:func:`update_gmm` warm-starts EM from an existing model on old + new data (the paper's
incremental update: 610 samples to initialise, 1271 to update).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["GMMFit", "fit_gmm", "fit_gmm_ladder", "update_gmm", "SELECT_SAMPLES"]

#: Above this many samples K is chosen by BIC on an evenly spaced subsample of this
#: many, and only the chosen K is fitted on every sample (warm-started from its
#: subsample fit): a fleet's 10^6 samples fit in minutes, not one EM per K at 10^6.
SELECT_SAMPLES = 100_000

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class GMMFit:
    """Fitted mixture parameters and fit diagnostics."""

    weights: Array
    means: Array
    covariances: Array
    log_likelihood: float
    bic: float
    n_iter: int
    converged: bool
    bic_curve: dict[int, float] = field(default_factory=dict)


def _from_sklearn(gm: object, X: Array, curve: dict[int, float]) -> GMMFit:
    return GMMFit(
        weights=np.asarray(gm.weights_),  # type: ignore[attr-defined]
        means=np.asarray(gm.means_),  # type: ignore[attr-defined]
        covariances=np.asarray(gm.covariances_),  # type: ignore[attr-defined]
        log_likelihood=float(gm.score(X)),  # type: ignore[attr-defined]
        bic=float(gm.bic(X)),  # type: ignore[attr-defined]
        n_iter=int(gm.n_iter_),  # type: ignore[attr-defined]
        converged=bool(gm.converged_),  # type: ignore[attr-defined]
        bic_curve=curve,
    )


def fit_gmm(
    X: npt.ArrayLike,
    n_components: int | tuple[int, int],
    seed: int = 0,
    reg_covar: float = 1e-6,
    max_iter: int = 500,
    tol: float = 1e-4,
) -> GMMFit:
    """Fit a full-covariance GMM; a (lo, hi) range picks K by BIC.

    Over :data:`SELECT_SAMPLES` samples the BIC curve is the subsample's (see there).
    Non-convergence is a warning (scikit-learn's), not an error.
    """
    from sklearn.mixture import GaussianMixture

    x = np.asarray(X, dtype=np.float64)
    ks = (
        range(n_components[0], n_components[1] + 1)
        if isinstance(n_components, tuple)
        else [n_components]
    )
    big = len(x) > SELECT_SAMPLES and len(ks) > 1
    sel = x[np.linspace(0, len(x) - 1, SELECT_SAMPLES).round().astype(np.int64)] if big else x
    best = None
    curve: dict[int, float] = {}
    for k in ks:
        gm = _kmeans_em(k, seed, reg_covar, max_iter, tol).fit(sel)
        curve[k] = float(gm.bic(sel))
        if best is None or curve[k] < curve[best[0]]:
            best = (k, gm)
    if best is None:
        raise ValueError("n_components range is empty")
    if big:  # the chosen K on every sample, from where the subsample left it
        k, sub = best
        gm = GaussianMixture(
            k,
            covariance_type="full",
            reg_covar=reg_covar,
            max_iter=max_iter,
            tol=tol,
            random_state=seed,
            weights_init=sub.weights_,
            means_init=sub.means_,
            precisions_init=sub.precisions_,
        ).fit(x)
        best = (k, gm)
    return _from_sklearn(best[1], x, curve)


def fit_gmm_ladder(
    X: npt.ArrayLike,
    k_hi: int,
    seed: int = 0,
    reg_covar: float = 1e-6,
    max_iter: int = 500,
    tol: float = 1e-4,
) -> list[GMMFit]:
    """Every K from 1 to ``k_hi`` fitted on all of ``X`` (item K - 1), each with its BIC.

    The fits :func:`fit_gmm` makes for a range (1, ``k_hi``) at up to
    :data:`SELECT_SAMPLES` samples: its choice is the first of lowest BIC among them.
    """
    x = np.asarray(X, dtype=np.float64)
    fits = (_kmeans_em(k, seed, reg_covar, max_iter, tol).fit(x) for k in range(1, k_hi + 1))
    return [_from_sklearn(gm, x, {}) for gm in fits]


def _kmeans_em(k: int, seed: int, reg_covar: float, max_iter: int, tol: float) -> Any:
    """Return an unfitted full-covariance ``GaussianMixture`` of ``k`` components (k-means init)."""
    from sklearn.mixture import GaussianMixture

    return GaussianMixture(
        k,
        covariance_type="full",
        init_params="kmeans",
        reg_covar=reg_covar,
        max_iter=max_iter,
        tol=tol,
        random_state=seed,
    )


def update_gmm(
    parent: GMMFit,
    X: npt.ArrayLike,
    seed: int = 0,
    reg_covar: float = 1e-6,
    max_iter: int = 500,
    tol: float = 1e-4,
) -> GMMFit:
    """Warm-start EM from ``parent`` on ``X`` (old and new samples together)."""
    from sklearn.mixture import GaussianMixture

    x = np.asarray(X, dtype=np.float64)
    prec = np.linalg.inv(parent.covariances)
    gm = GaussianMixture(
        len(parent.weights),
        covariance_type="full",
        weights_init=parent.weights,
        means_init=parent.means,
        precisions_init=prec,
        reg_covar=reg_covar,
        max_iter=max_iter,
        tol=tol,
        random_state=seed,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("default")
        gm.fit(x)
    return _from_sklearn(gm, x, {len(parent.weights): float(gm.bic(x))})
