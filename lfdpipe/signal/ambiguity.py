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
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

import numpy as np
import numpy.typing as npt
import pandas as pd

__all__ = ["knn_accuracy", "conditional_entropy", "ambiguity_report", "CONTEXT_SCALE"]

#: Scale of a discrete context column in the k-NN metric: states with different flags are
#: never neighbours.
CONTEXT_SCALE = 1000.0


def knn_accuracy(
    X: npt.ArrayLike,
    y: npt.ArrayLike,
    groups: npt.ArrayLike,
    k: int = 5,
    discrete: tuple[int, ...] = (),
) -> float:
    """Leave-one-group-out accuracy of k-NN (columns in ``discrete`` are contexts)."""
    from sklearn.model_selection import LeaveOneGroupOut, cross_val_score
    from sklearn.neighbors import KNeighborsClassifier

    g = np.asarray(groups)
    if len(np.unique(g)) < 2:
        return math.nan
    arr = np.array(X, dtype=np.float64)
    for c in discrete:
        arr[:, c] *= CONTEXT_SCALE
    model = KNeighborsClassifier(n_neighbors=k)
    labels = np.asarray(y, dtype=object)
    scores = cross_val_score(model, arr, labels, groups=g, cv=LeaveOneGroupOut())
    return float(np.mean(scores))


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


def ambiguity_report(features: pd.DataFrame, bin_m: float = 0.25, k: int = 5) -> dict[str, Any]:
    """Accuracy and entropy on [fd, ld, rd] versus [flag, fd, ld, rd] (rows with truth)."""
    rows = features[features["truth"].notna()]
    if rows.empty:
        return {"note": "no ground truth in these logs"}
    y = rows["truth"].to_numpy(dtype=object)
    g = rows["episode_index"].to_numpy()
    out: dict[str, Any] = {"samples": len(rows), "k": k, "bin_m": bin_m}
    for name, cols in (
        ("without_flag", ["fd", "ld", "rd"]),
        ("with_flag", ["flag", "fd", "ld", "rd"]),
    ):
        X = rows[cols].to_numpy(dtype=np.float64)
        discrete = (0,) if cols[0] == "flag" else ()
        out[name] = {
            "features": cols,
            "knn_accuracy": round(knn_accuracy(X, y, g, k, discrete), 4),
            "conditional_entropy_bits": round(conditional_entropy(X, y, bin_m, discrete), 4),
        }
    return out
