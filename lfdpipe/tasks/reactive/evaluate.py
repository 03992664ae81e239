"""Evaluation without a simulator: leave-one-episode-out accuracy against baselines.

Every episode in turn is held out; the policy (:func:`~.policy.fit_classifier`) is fitted
on the others and predicts the held-out decisions, and so are two scikit-learn baselines
on the same features and folds: k-NN (standardised features) and a RandomForest. The
scores are pooled over all held-out decisions: accuracy, per-action precision and
recall, and the confusion matrix (rows: demonstrated, columns: predicted).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt

from lfdpipe.tasks.reactive.policy import fit_classifier, predict_actions

__all__ = ["leave_one_episode_out", "scores"]

Predictor = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def scores(y: np.ndarray, pred: np.ndarray, actions: tuple[str, ...]) -> dict[str, Any]:
    """Accuracy, per-action precision/recall/support and the confusion matrix."""
    n = len(actions)
    conf = np.zeros((n, n), dtype=np.int64)
    np.add.at(conf, (y, pred), 1)
    per: dict[str, Any] = {}
    for i, a in enumerate(actions):
        tp, col, row = conf[i, i], conf[:, i].sum(), conf[i].sum()
        per[a] = {
            "precision": round(float(tp / col), 4) if col else None,
            "recall": round(float(tp / row), 4) if row else None,
            "support": int(row),
        }
    return {
        "accuracy": round(float(np.mean(y == pred)), 4) if len(y) else None,
        "per_action": per,
        "confusion": conf.tolist(),
    }


def _ours(k_max: int, reg: float, seed: int, n_actions: int) -> Predictor:
    def run(xtr: np.ndarray, ytr: np.ndarray, xte: np.ndarray) -> np.ndarray:
        arrays, _ = fit_classifier(xtr, ytr, n_actions, k_max, reg, seed)
        return predict_actions(arrays, xte, n_actions)

    return run


def _knn(k: int) -> Predictor:
    from sklearn.neighbors import KNeighborsClassifier
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    def run(xtr: np.ndarray, ytr: np.ndarray, xte: np.ndarray) -> np.ndarray:
        model = make_pipeline(StandardScaler(), KNeighborsClassifier(min(k, len(xtr))))
        return np.asarray(model.fit(xtr, ytr).predict(xte), dtype=np.int64)

    return run


def _forest(trees: int, seed: int) -> Predictor:
    from sklearn.ensemble import RandomForestClassifier

    def run(xtr: np.ndarray, ytr: np.ndarray, xte: np.ndarray) -> np.ndarray:
        model = RandomForestClassifier(trees, random_state=seed, n_jobs=1)
        return np.asarray(model.fit(xtr, ytr).predict(xte), dtype=np.int64)

    return run


def leave_one_episode_out(
    X: npt.ArrayLike,
    y: npt.ArrayLike,
    episodes: npt.ArrayLike,
    actions: tuple[str, ...],
    *,
    k_max: int,
    reg_covar: float,
    seed: int,
    knn_k: int,
    forest_trees: int,
    policy: tuple[np.ndarray, list[Any]] | None = None,
) -> dict[str, Any]:
    """Score the policy and the baselines, each fold holding out one episode.

    Parameters
    ----------
    X : array-like of shape (n_samples, n_features)
    y : array-like of shape (n_samples,)
        Demonstrated action index of every decision.
    episodes : array-like of shape (n_samples,)
        Episode of every decision (the folds).

    policy : (predictions, chosen), optional
        The policy's held-out predictions made elsewhere (with ``fit.select``: nested,
        :func:`~.select.nested_predictions`) and the settings each fold chose: the policy
        is then not fitted here with ``k_max`` and ``reg_covar``.

    Returns
    -------
    dict
        ``folds`` and, per method (``policy``, ``knn``, ``random_forest``), the pooled
        :func:`scores` and the per-fold accuracies; ``predictions`` (n_samples,) of the
        policy, for the report.
    """
    x = np.asarray(X, dtype=np.float64)
    lab = np.asarray(y, dtype=np.int64)
    ep = np.asarray(episodes)
    methods: dict[str, Predictor] = {
        "policy": _ours(k_max, reg_covar, seed, len(actions)),
        "knn": _knn(knn_k),
        "random_forest": _forest(forest_trees, seed),
    }
    folds = np.unique(ep)
    pred = {m: np.empty(len(lab), dtype=np.int64) for m in methods}
    per_fold: dict[str, list[float]] = {m: [] for m in methods}
    for f in folds:
        test = ep == f
        for name, run in methods.items():
            if name == "policy" and policy is not None:
                pred[name][test] = policy[0][test]
            else:
                pred[name][test] = run(x[~test], lab[~test], x[test])
            per_fold[name].append(round(float(np.mean(pred[name][test] == lab[test])), 4))
    out: dict[str, Any] = {"folds": len(folds), "samples": len(lab)}
    for name in methods:
        out[name] = scores(lab, pred[name], actions) | {"fold_accuracy": per_fold[name]}
    if policy is not None:
        out["policy"]["settings_per_fold"] = policy[1]
    out["predictions"] = pred["policy"]
    return out
