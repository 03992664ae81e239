"""Evaluation without a simulator: leave-one-episode-out accuracy against baselines.

Every episode in turn is held out; the policy (:func:`~.policy.fit_classifier`) is fitted
on the others and predicts the held-out decisions, and so are two scikit-learn baselines
on the same features and folds: k-NN (standardised features) and a RandomForest. The
scores are pooled over all held-out decisions: accuracy, per-action precision and
recall, and the confusion matrix (rows: demonstrated, columns: predicted).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NotRequired, TypedDict

import numpy as np
import numpy.typing as npt

from lfdpipe.tasks.reactive.policy import fit_classifier, predict_actions
from lfdpipe.tasks.reactive.select import Setting

__all__ = ["leave_one_episode_out", "scores", "ActionScore", "Scores", "MethodScores", "Evaluation"]


class ActionScore(TypedDict):
    """One action's held-out precision and recall (None: never predicted / demonstrated)."""

    precision: float | None
    recall: float | None
    support: int


class Scores(TypedDict):
    """Pooled held-out scores: accuracy, per action, the confusion matrix (rows: demonstrated)."""

    accuracy: float | None
    per_action: dict[str, ActionScore]
    confusion: list[list[int]]


class MethodScores(Scores):
    """One method's scores, its per-fold accuracies and, for the policy, what it chose."""

    fold_accuracy: list[float]
    #: fit.select, nested: the setting each fold chose without its episode
    settings_per_fold: NotRequired[list[Setting]]
    #: why the policy was scored as it was (two episodes: no nested choice)
    note: NotRequired[str]
    #: the held-out decisions against the scoring-only ground truth
    accuracy_vs_truth: NotRequired[float]


class Evaluation(TypedDict, total=False):
    """``metrics.json`` ``evaluation``: the folds and each method's scores (one episode: a note)."""

    note: str
    folds: int
    samples: int
    policy: MethodScores
    knn: MethodScores
    random_forest: MethodScores


Predictor = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def scores(y: np.ndarray, pred: np.ndarray, actions: tuple[str, ...]) -> Scores:
    """Accuracy, per-action precision/recall/support and the confusion matrix."""
    n = len(actions)
    conf = np.zeros((n, n), dtype=np.int64)
    np.add.at(conf, (y, pred), 1)
    per: dict[str, ActionScore] = {}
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
    policy: tuple[np.ndarray, list[Setting]] | None = None,
) -> tuple[Evaluation, np.ndarray]:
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
    evaluation : Evaluation
        ``folds`` and, per method (``policy``, ``knn``, ``random_forest``), the pooled
        :func:`scores` and the per-fold accuracies.
    predictions : ndarray of shape (n_samples,)
        The policy's held-out prediction of every decision, for the report.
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
    scored: dict[str, MethodScores] = {}
    for name in methods:
        sc = scores(lab, pred[name], actions)
        scored[name] = {
            "accuracy": sc["accuracy"], "per_action": sc["per_action"],
            "confusion": sc["confusion"], "fold_accuracy": per_fold[name],
        }  # fmt: skip
    if policy is not None:
        scored["policy"]["settings_per_fold"] = policy[1]
    out: Evaluation = {
        "folds": len(folds), "samples": len(lab), "policy": scored["policy"],
        "knn": scored["knn"], "random_forest": scored["random_forest"],
    }  # fmt: skip
    return out, pred["policy"]
