"""The ambiguity measures on hand-built decision sequences."""

from __future__ import annotations

import numpy as np
import pandas as pd

from lfdpipe.signal.ambiguity import ambiguity_report, decisions_since_change, knn_predict


def test_decisions_since_change_restarts_at_each_change_and_episode() -> None:
    y = ["a", "a", "b", "b", "b", "a", "a", "a"]
    g = [0, 0, 0, 0, 0, 0, 1, 1]
    assert decisions_since_change(y, g).tolist() == [0, 1, 0, 1, 2, 0, 0, 1]


def _lagging_episodes(n_eps: int = 2) -> pd.DataFrame:
    """Episodes whose distance shows each action one decision late, as a 1 s sonar mean
    does: the first decision after every change carries the previous action's state."""
    rng = np.random.default_rng(0)
    route = ["forward"] * 6 + ["turn_left"] * 6 + ["forward"] * 6
    level = {"forward": 3.0, "turn_left": 1.0}
    rows = []
    for e in range(n_eps):
        for i, a in enumerate(route):
            seen = route[max(i - 1, 0)]
            fd = level[seen] + rng.normal(0, 0.05)
            rows.append({"episode_index": e, "fd": fd, "ld": 1.5, "rd": 1.5,
                         "flag": 0, "truth": a})  # fmt: skip
    return pd.DataFrame(rows)


def test_the_first_decision_after_a_change_is_the_only_one_missed() -> None:
    feats = _lagging_episodes()
    rep = ambiguity_report(feats, k=3)
    w = rep["with_flag"]
    # 2 changes per episode, each seen one decision late: 4 of 36 decisions wrong (with 2
    # episodes and k = 3 the other episode's late decision is always outvoted)
    assert w["errors"] == 4
    assert w["errors_by_decisions_since_change"] == {"0": 4, "1": 0, "2+": 0}
    assert w["knn_accuracy"] == round(32 / 36, 4)
    assert rep["decisions_within_action"] == 36 - 4 - 2  # less changes and episode starts
    assert w["knn_accuracy_within_action"] == 1.0
    # the previous decisions' distances do not tell a switch that the sonar has not seen
    assert rep["with_flag_history"]["errors_by_decisions_since_change"]["0"] == 4


def test_knn_predict_never_uses_the_held_out_episode() -> None:
    # every episode has its own label at the same state: left-out neighbours always disagree
    X = np.zeros((6, 1))
    y = ["a", "a", "b", "b", "c", "c"]
    pred = knn_predict(X, y, [0, 0, 1, 1, 2, 2], k=1)
    assert not any(p == t for p, t in zip(pred, y, strict=True))
