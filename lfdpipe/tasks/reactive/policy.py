"""The reactive policy: one GMM per action over the features, the most probable action wins.

The classifier step of the tunnel paper (§II.C) made general: each demonstrated action
gets a full-covariance GMM over the feature vector (K up to ``k_max`` by BIC), weighted
by the action's share of the samples; stored as one mixture whose components carry
their action, P(action | x) is the summed responsibility of that action's components.
Pure arrays in and out, so the fit, the leave-one-episode-out evaluation and the closed
loop call the same functions.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from lfdpipe.models.gmm import SELECT_SAMPLES, GMMFit, fit_gmm, fit_gmm_ladder, update_gmm
from lfdpipe.models.gmr import log_gaussian, logsumexp

__all__ = [
    "with_context",
    "Context",
    "fit_classifier",
    "ladder_classifiers",
    "action_log_posterior",
    "Classifier",
    "predict_actions",
    "command_table",
]

Array = npt.NDArray[np.float64]
_LOG2PI = float(np.log(2 * np.pi))  # log_gaussian's


def with_context(X: npt.ArrayLike, position: npt.ArrayLike, n: int) -> Array:
    """Return the inputs with each one's change over each of the last ``n`` decisions.

    ``position`` is every row's decision number within its episode (its rows in order):
    row ``i`` gets ``x_i - x_{i-k}`` for k = 1..n, the episode's first decision standing
    in for those before it (a change of 0 at the start). Changes, not the past values
    themselves: a full-covariance GMM sees the same either way (they are a linear map
    of each other) but for the covariance floor, and a distance-based baseline (k-NN)
    is fairer on them.
    """
    x = np.asarray(X, dtype=np.float64)
    if n == 0:
        return x
    pos = np.asarray(position, dtype=np.int64)
    i = np.arange(len(x))
    cols = [x] + [x - x[i - np.minimum(k, pos)] for k in range(1, n + 1)]
    return np.hstack(cols)


class Context:
    """The closed loop's memory of its last decisions, for :func:`with_context`'s inputs."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.past: list[Array] = []

    def inputs(self, x: Array, push: bool) -> Array:
        """Return ``x`` with its changes over the last decisions; ``push``: remember ``x``.

        A decision at the decision rate is remembered; one between them (a committed
        turn just ended) reads the memory and leaves it as it is.
        """
        if self.n == 0:
            return x
        h = self.past
        cols = [x]
        for k in range(1, self.n + 1):
            prev = h[-k] if len(h) >= k else (h[0] if h else x)
            cols.append(x - prev)
        if push:
            h.append(x)
            del h[: -self.n]
        return np.concatenate(cols)


def fit_classifier(
    X: npt.ArrayLike,
    y: npt.ArrayLike,
    n_actions: int,
    k_max: int,
    reg_covar: float,
    seed: int = 0,
    max_iter: int = 500,
    tol: float = 1e-4,
    warm: dict[str, np.ndarray] | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    """Fit the per-action GMMs.

    Parameters
    ----------
    X : array-like of shape (n_samples, n_features)
    y : array-like of shape (n_samples,)
        Action index of every sample, in ``range(n_actions)``.
    n_actions : int
        Size of the vocabulary; an action without samples gets no component.
    k_max : int
        Most components per action (fewer when an action has few samples).
    warm : dict, optional
        A stored classifier's arrays (``fit --update``): each action it has components
        for is warm-started from them, keeping their number, so an update refines the
        classifier where the new samples are instead of refitting it everywhere.

    Returns
    -------
    arrays : dict
        ``weights`` (K,), ``means`` (K, D), ``covariances`` (K, D, D) and
        ``component_action`` (K,) of the stacked mixture.
    n_components : dict of str to int
        Components chosen per action index (as a string key).
    """
    if warm is None:
        return ladder_classifiers(X, y, n_actions, (k_max,), reg_covar, seed, max_iter, tol)[k_max]
    x = np.asarray(X, dtype=np.float64)
    lab = np.asarray(y, dtype=np.int64)
    fits: list[tuple[int, int, GMMFit]] = []
    for a in range(n_actions):
        xa = x[lab == a]
        if len(xa) == 0:
            continue
        if (warm["component_action"] == a).any():
            own = warm["component_action"] == a
            w0 = warm["weights"][own] / warm["weights"][own].sum()
            prev = GMMFit(w0, warm["means"][own], warm["covariances"][own], 0.0, 0.0, 0, True)
            fits.append((a, len(xa), update_gmm(prev, xa, seed, reg_covar, max_iter, tol)))
        else:
            hi = _k_hi(k_max, len(xa), x.shape[1])
            fits.append((a, len(xa), fit_gmm(xa, (1, hi), seed, reg_covar, max_iter, tol)))
    return _stacked(fits, len(x))


def _k_hi(k_max: int, n: int, dim: int) -> int:
    """Most components an action of ``n`` samples gets: ``k_max``, at least 4 D samples each."""
    return max(1, min(k_max, n // (4 * dim)))


def _stacked(
    fits: list[tuple[int, int, GMMFit]], n: int
) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    """Stack per-action mixtures ``(action, samples, fit)`` into one, weighted by samples."""
    arrays = {
        "weights": np.concatenate([gm.weights * (na / n) for _, na, gm in fits]),
        "means": np.concatenate([gm.means for *_, gm in fits]),
        "covariances": np.concatenate([gm.covariances for *_, gm in fits]),
        "component_action": np.concatenate(
            [np.full(len(gm.weights), a, dtype=np.int64) for a, _, gm in fits]
        ),
    }
    return arrays, {str(a): len(gm.weights) for a, _, gm in fits}


def ladder_classifiers(
    X: npt.ArrayLike,
    y: npt.ArrayLike,
    n_actions: int,
    k_maxes: tuple[int, ...],
    reg_covar: float,
    seed: int = 0,
    max_iter: int = 500,
    tol: float = 1e-4,
) -> dict[int, tuple[dict[str, np.ndarray], dict[str, int]]]:
    """Return what :func:`fit_classifier` fits for each ``k_max`` of ``k_maxes``, at once.

    Each action's mixtures are fitted once for every K up to the largest ``k_max`` (an EM
    ladder); a ``k_max`` keeps the K of lowest BIC among those it allows, which is the
    choice a fit with that ``k_max`` makes from the same fits - so a grid of ``k_max``
    costs one fit with the largest, and every classifier is the one fitted alone.
    """
    x = np.asarray(X, dtype=np.float64)
    lab = np.asarray(y, dtype=np.int64)
    per: dict[int, list[tuple[int, int, GMMFit]]] = {k: [] for k in k_maxes}
    for a in range(n_actions):
        xa = x[lab == a]
        if len(xa) == 0:
            continue
        his = {k: _k_hi(k, len(xa), x.shape[1]) for k in k_maxes}
        if len(xa) > SELECT_SAMPLES:  # fit_gmm's subsample path: one fit per k_max
            for k, hi in his.items():
                per[k].append((a, len(xa), fit_gmm(xa, (1, hi), seed, reg_covar, max_iter, tol)))
            continue
        ladder = fit_gmm_ladder(xa, max(his.values()), seed, reg_covar, max_iter, tol)
        for k, hi in his.items():
            best = min(range(hi), key=lambda i: (ladder[i].bic, i))
            per[k].append((a, len(xa), ladder[best]))
    return {k: _stacked(fits, len(x)) for k, fits in per.items()}


#: Rows scored at a time: memory bounded at a fleet's 10^6 samples.
_CHUNK_ROWS = 65536


class Classifier:
    """A stored classifier ready to score: its covariances' Cholesky factors taken once.

    The closed loop and the runtime score one decision at a time; the factors are the
    same numbers every call, so they are computed once here.
    """

    def __init__(self, arrays: dict[str, np.ndarray], n_actions: int) -> None:
        self.means = arrays["means"]
        self.chol = np.linalg.cholesky(arrays["covariances"])
        self.log_weights = np.log(arrays["weights"])
        self.component_action = arrays["component_action"]
        self.n_actions = n_actions
        self._own = [self.component_action == a for a in range(n_actions)]
        self._logdet = 2.0 * np.log(np.diagonal(self.chol, axis1=1, axis2=2)).sum(axis=1)
        # one query's per-action sums in one logsumexp: each action's components in a row,
        # padded with -inf (index K). Only while every row is shorter than 8: numpy sums
        # fewer than 8 terms one after another, so a padded row (+ 0.0) is summed exactly
        # as the action's own; from 8 on it sums in blocks and the padding would regroup
        self._present = [a for a, own in enumerate(self._own) if own.any()]
        rows = [np.flatnonzero(self._own[a]) for a in self._present]
        width = max((len(r) for r in rows), default=0)
        self._rows: np.ndarray | None = None
        if 0 < width < 8:
            K = len(self.component_action)
            self._rows = np.array([np.r_[r, np.full(width - len(r), K)] for r in rows])

    def log_posterior(self, X: npt.ArrayLike) -> Array:
        """Log P(action | x) of every row, shape (n_samples, n_actions); -inf: unseen action."""
        x = np.atleast_2d(np.asarray(X, dtype=np.float64))
        lp = log_gaussian(x, self.means, self.chol) + self.log_weights[None, :]
        return self._posterior(lp)

    def _posterior(self, lp: Array) -> Array:
        out = np.full((len(lp), self.n_actions), -np.inf)
        for a, own in enumerate(self._own):
            if own.any():
                out[:, a] = logsumexp(lp[:, own], axis=1)
        norm = logsumexp(out, axis=1, keepdims=True)
        return np.asarray(out - norm, dtype=np.float64)

    def score(self, x: npt.ArrayLike) -> tuple[Array, Array]:
        """Return log P(action | x) and the squared distances from every component, of one x.

        ``x`` (D,); the log posterior (n_actions,), the squared Mahalanobis distances (K,).

        :func:`~lfdpipe.models.gmr.log_gaussian`'s numbers for one query in one batched
        solve over the components (its loop solves each in turn; the same LAPACK call per
        component, so the same bits), at a tenth of the time.
        """
        v = np.asarray(x, dtype=np.float64)
        diff = v[None, :] - self.means  # (K, D)
        z = np.ascontiguousarray(np.linalg.solve(self.chol, diff[:, :, None])[:, :, 0])[None]
        quad = np.einsum("nkd,nkd->nk", z, z)
        D = self.means.shape[1]
        lg = -0.5 * (quad + self._logdet[None, :] + D * _LOG2PI)
        lp = np.asarray(lg, dtype=np.float64) + self.log_weights[None, :]
        if self._rows is None:
            return self._posterior(lp)[0], quad[0]
        out = np.full((1, self.n_actions), -np.inf)
        out[0, self._present] = logsumexp(np.append(lp[0], -np.inf)[self._rows], axis=1)
        norm = logsumexp(out, axis=1, keepdims=True)
        return np.asarray(out - norm, dtype=np.float64)[0], quad[0]

    def mahalanobis(self, quad: Array, action: int) -> float:
        """Return the distance from the nearest component of ``action`` (inf: none).

        ``quad``: :meth:`score`'s squared distances.
        """
        own = quad[self._own[action]]
        return float(np.sqrt(own.min())) if own.size else math.inf


def action_log_posterior(arrays: dict[str, np.ndarray], X: npt.ArrayLike, n_actions: int) -> Array:
    """Log P(action | x) for every row, shape (n_samples, n_actions); -inf for unseen actions."""
    x = np.atleast_2d(np.asarray(X, dtype=np.float64))
    if len(x) > _CHUNK_ROWS:
        parts = [
            action_log_posterior(arrays, x[lo : lo + _CHUNK_ROWS], n_actions)
            for lo in range(0, len(x), _CHUNK_ROWS)
        ]
        return np.concatenate(parts)
    return Classifier(arrays, n_actions).log_posterior(x)


def predict_actions(arrays: dict[str, np.ndarray], X: npt.ArrayLike, n_actions: int) -> np.ndarray:
    """Return the most probable action index of every row, shape (n_samples,)."""
    return np.asarray(np.argmax(action_log_posterior(arrays, X, n_actions), axis=1))


def command_table(
    actions: tuple[str, ...],
    configured: dict[str, tuple[float, float]],
    labels: np.ndarray,
    lsp: np.ndarray,
    asp: np.ndarray,
) -> tuple[Array, dict[str, Any]]:
    """Each action's closed-loop command [m/s, rad/s] and where it came from.

    A configured command ([linear m/s, angular deg/s]) wins; otherwise the median of
    the commands demonstrated with the action; NaN when neither exists.
    """
    out = np.full((len(actions), 2), np.nan)
    source: dict[str, Any] = {}
    for i, a in enumerate(actions):
        if a in configured:
            out[i] = (configured[a][0], np.radians(configured[a][1]))
            source[a] = "config"
            continue
        own = (labels == a) & np.isfinite(lsp) & np.isfinite(asp)
        if own.any():
            out[i] = (np.median(lsp[own]), np.median(asp[own]))
            source[a] = f"median of {int(own.sum())} demonstrated commands"
        else:
            source[a] = "none"
    return out, source
