"""The task scorers on small arrays whose answers are known by hand."""

from __future__ import annotations

import numpy as np
import pytest

from lfdpipe.tasks.reactive.evaluate import scores
from lfdpipe.tasks.tunnel.config import TunnelScene
from lfdpipe.tasks.tunnel.reproduce import centreline, path_distance, stop_gap


def test_the_stop_gap_is_measured_from_the_robot_front_where_it_stood_in_the_branch() -> None:
    scene = TunnelScene(main_length_m=20.0, branch_length_m=16.0)
    y = np.array([0.0, 2.0, 9.0, 13.0, 13.5, 13.5, 10.0])
    x = np.full_like(y, 20.0)
    lsp = np.array([1.5, 0.0, 1.5, 0.4, 0.0, 0.0, 1.5])  # stood at y = 2 (main drift) and 13.5
    # the stop in the branch (past half its length) counts: 16 - (13.5 + 0.2)
    assert stop_gap(x, y, lsp, scene, 0.2) == pytest.approx(2.3)
    assert stop_gap(x, y, np.full_like(y, 0.5), scene, 0.2) is None  # never stood still


def test_the_centreline_distance_is_zero_on_it_and_the_offset_beside_it() -> None:
    line = centreline(TunnelScene(main_length_m=20.0, branch_length_m=16.0))
    on = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 8.0], [20.0, 16.0]])
    assert np.allclose(path_distance(on, line), 0.0)
    beside = np.array([[10.0, 0.4], [19.7, 8.0], [25.0, 0.0]])  # the last: 5 m past the corner
    assert np.allclose(path_distance(beside, line), [0.4, 0.3, 5.0])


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
