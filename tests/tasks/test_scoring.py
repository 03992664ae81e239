"""The task scorers on small arrays whose answers are known by hand."""

from __future__ import annotations

import numpy as np
import pytest

from lfdpipe.tasks.reactive.evaluate import scores


def test_scores_pool_the_confusion_and_per_action_precision_and_recall() -> None:
    y = np.array([0, 0, 0, 1, 1, 2])
    pred = np.array([0, 0, 1, 1, 1, 0])
    got = scores(y, pred, ("forward", "turn", "stop"))
    assert got["confusion"] == [[2, 1, 0], [0, 2, 0], [1, 0, 0]]
    assert got["accuracy"] == pytest.approx(4 / 6, abs=1e-4)
    per = got["per_action"]
    assert per["forward"] == {"precision": pytest.approx(2 / 3, abs=1e-4),
                              "recall": pytest.approx(2 / 3, abs=1e-4), "support": 3}  # fmt: skip
    assert per["turn"]["precision"] == pytest.approx(2 / 3, abs=1e-4)
    assert per["turn"]["recall"] == 1.0
    assert per["stop"] == {"precision": None, "recall": 0.0, "support": 1}  # never predicted
