"""How ambiguous a state -> action mapping is (the paper's Fig. 2 vs Fig. 3, in numbers).

Fig. 2 and Fig. 3 plot the distance vector against the angular speed without and with
the flag.

Two measures per feature set, on decision rows labelled with the demonstrated action:

- cross-validated accuracy of a k-nearest-neighbour action classifier, leave-one-
  episode-out (a loop is never classified by its own samples). The distances share one
  unit (m) and are used as they are; the flag is a discrete context, so neighbours
  must share it (its axis is scaled by :data:`CONTEXT_SCALE`, far beyond any distance);
- conditional entropy H(action | state bin) in bits, the states binned on a grid of
  ``bin_m`` metres (the flag is discrete and used as is): 0 when every state bin leads
  to one action.

The accuracy is also given for the decisions *within an action*: every decision but the
first after each action change. That first decision's sonar window (the last 1 s)
straddles the operator's switch, so its state is a blend of two actions and no state
rule can own it; the figure on all decisions stays the headline.
``errors_by_decisions_since_change`` shows where the misclassified decisions sit.

``with_flag_history`` adds the distances of the previous ``history`` decisions to
[flag, fd, ld, rd]: k-NN on everything a causal rule could read up to the last
``history`` seconds. It bounds what a better flag could gain on the same data (a flag is
a function of that past, compressed to one discrete value).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from typing import Any, Literal, TypedDict

import numpy as np
import numpy.typing as npt
import pandas as pd

__all__ = [
    "Ambiguity",
    "FeatureSetScore",
    "knn_predict",
    "conditional_entropy",
    "decisions_since_change",
    "ambiguity_report",
    "CONTEXT_SCALE",
]

#: Scale of a discrete context column in the k-NN metric: states with different flags are
#: never neighbours.
CONTEXT_SCALE = 1000.0


#: Held-out folds of the k-NN accuracy: one per episode up to this many episodes.
MAX_FOLDS = 10


def knn_predict(
    X: npt.ArrayLike,
    y: npt.ArrayLike,
    groups: npt.ArrayLike,
    k: int = 5,
    discrete: tuple[int, ...] = (),
) -> npt.NDArray[Any]:
    """Held-out-group k-NN predictions (columns in ``discrete`` are contexts).

    Up to :data:`MAX_FOLDS` groups (episodes) this is leave-one-group-out; beyond, the
    groups are dealt into :data:`MAX_FOLDS` folds (``GroupKFold``), so the cost grows
    with the samples, not with samples times episodes (a fleet of 200 episodes made
    this k-NN the slowest part of extract).
    """
    from sklearn.model_selection import GroupKFold, cross_val_predict
    from sklearn.neighbors import KNeighborsClassifier

    arr = np.array(X, dtype=np.float64)
    for c in discrete:
        arr[:, c] *= CONTEXT_SCALE
    labels = np.asarray(y, dtype=object)
    g = np.asarray(groups)
    cv = GroupKFold(n_splits=min(MAX_FOLDS, len(np.unique(g))))
    # never ask for more neighbours than a fold trains on
    largest = max(len(test) for _, test in cv.split(arr, labels, g))
    k = max(1, min(k, len(labels) - largest))
    model = KNeighborsClassifier(n_neighbors=k)
    pred: npt.NDArray[Any] = cross_val_predict(model, arr, labels, groups=g, cv=cv)
    return pred


def decisions_since_change(y: npt.ArrayLike, groups: npt.ArrayLike) -> npt.NDArray[np.int64]:
    """Decisions since the label last changed within a group (0 at a change and at a start).

    The rows must be in time order within each group.
    """
    labels = np.asarray(y, dtype=object)
    g = np.asarray(groups)
    out = np.zeros(len(labels), dtype=np.int64)
    for i in range(1, len(labels)):
        if g[i] == g[i - 1] and labels[i] == labels[i - 1]:
            out[i] = out[i - 1] + 1
    return out


def _history(X: npt.NDArray[np.float64], groups: npt.NDArray[Any], lags: int) -> Any:
    """Return ``X`` with the rows of the ``lags`` previous decisions appended.

    Before a group's first row, its first row stands in.
    """
    cols = [X]
    for n in range(1, lags + 1):
        lagged = np.empty_like(X)
        for grp in np.unique(groups):
            idx = np.flatnonzero(groups == grp)
            src = np.maximum(np.arange(len(idx)) - n, 0)
            lagged[idx] = X[idx[src]]
        cols.append(lagged)
    return np.concatenate(cols, axis=1)


def conditional_entropy(
    X: npt.ArrayLike, y: npt.ArrayLike, bin_m: float, discrete: tuple[int, ...] = ()
) -> float:
    """H(y | binned X) in bits; columns listed in ``discrete`` are not binned."""
    arr = np.asarray(X, dtype=np.float64)
    keys = np.floor(arr / bin_m).astype(np.int64)
    for c in discrete:
        keys[:, c] = arr[:, c].astype(np.int64)
    labels = np.asarray(y)
    by_state: dict[tuple[int, ...], Counter[Any]] = {}
    for key, lab in zip(map(tuple, keys), labels, strict=True):
        by_state.setdefault(key, Counter())[lab] += 1
    n = len(labels)
    h = 0.0
    for counts in by_state.values():
        m = sum(counts.values())
        h -= sum(c / n * math.log2(c / m) for c in counts.values())
    return h


#: the feature sets scored: the sectors, with the flag, with the flag and their history
_Set = Literal["without_flag", "with_flag", "with_flag_history"]


class FeatureSetScore(TypedDict, total=False):
    """How well one feature set tells the label: k-NN accuracy held out, the entropy."""

    features: list[str]
    knn_accuracy: float
    knn_accuracy_within_action: float
    errors: int
    errors_by_decisions_since_change: dict[str, int]
    conditional_entropy_bits: float


class Ambiguity(TypedDict, total=False):
    """:func:`ambiguity_report`: the decisions scored and each feature set's score."""

    note: str
    samples: int
    k: int
    bin_m: float
    decisions_within_action: int
    without_flag: FeatureSetScore
    with_flag: FeatureSetScore
    with_flag_history: FeatureSetScore


def ambiguity_report(
    features: pd.DataFrame,
    bin_m: float = 0.25,
    k: int = 5,
    history: int = 3,
    sectors: Sequence[str] = ("fd", "ld", "rd"),
    flag: str | None = "flag",
    label: str = "truth",
) -> Ambiguity:
    """Accuracy and entropy of ``label`` on the ``sectors`` versus [``flag``, sectors].

    ``features`` holds decision rows in time order per ``episode_index``; rows without a
    ``label`` are left out (the tunnel's: the annotation's truth; a family's labels: the
    demonstrated action). Without a ``flag`` only ``without_flag`` (the sectors) is
    measured; with one also ``with_flag`` and ``with_flag_history`` (the flag and the
    sectors' last ``history`` decisions).
    """
    rows = features[features[label].notna()] if label in features.columns else features[:0]
    if rows.empty:
        return {"note": "no ground truth in these logs"}
    y = rows[label].to_numpy(dtype=object)
    g = rows["episode_index"].to_numpy()
    since = decisions_since_change(y, g)
    within = since > 0
    out: Ambiguity = {
        "samples": len(rows),
        "k": k,
        "bin_m": bin_m,
        "decisions_within_action": int(within.sum()),
    }
    if len(np.unique(g)) < 2:
        out["note"] = "one episode: no leave-one-episode-out accuracy"
    cols = list(sectors)
    dist = rows[cols].to_numpy(dtype=np.float64)
    sets: dict[_Set, tuple[list[str], npt.NDArray[np.float64], tuple[int, ...]]] = {
        "without_flag": (cols, dist, ())
    }
    if flag is not None:
        fl = rows[[flag]].to_numpy(dtype=np.float64)
        sets["with_flag"] = ([flag, *cols], np.hstack([fl, dist]), (0,))
        sets["with_flag_history"] = (
            [flag, *cols] + [f"{c}[-{n}]" for n in range(1, history + 1) for c in cols],
            np.hstack([fl, _history(dist, g, history)]),
            (0,),
        )
    for name, (names, X, discrete) in sets.items():
        entry: FeatureSetScore = {"features": names}
        if len(np.unique(g)) >= 2:
            ok = knn_predict(X, y, g, k, discrete) == y
            errors = Counter(min(int(s), 2) for s in since[~ok])
            entry["knn_accuracy"] = round(float(ok.mean()), 4)
            entry["knn_accuracy_within_action"] = round(float(ok[within].mean()), 4)
            entry["errors"] = int((~ok).sum())
            entry["errors_by_decisions_since_change"] = {
                "0": errors[0], "1": errors[1], "2+": errors[2]
            }  # fmt: skip
        else:
            entry["knn_accuracy"] = math.nan
        if name != "with_flag_history":
            entry["conditional_entropy_bits"] = round(conditional_entropy(X, y, bin_m, discrete), 4)
        out[name] = entry
    return out
