"""Settings the policy picks itself: its inputs, ``k_max`` and ``reg_covar`` by held-out accuracy.

With ``fit.select`` on, ``lfd fit`` tries every pair of ``fit.select_k_max`` and
``fit.select_reg_covar`` - with ``fit.select_window`` at every decision window, on the
features at that window (:mod:`~.windows`), and with ``fit.select_context`` at every
temporal context (:func:`~.policy.with_context`) - by leave-one-episode-out accuracy on
the training episodes and fits the policy with the best (ties: fewer components, the
larger covariance floor: the smoother model, then less context and the shorter window:
the quicker). Per held-out episode, covariance floor and inputs one EM ladder serves
every ``k_max`` (:func:`~.policy.ladder_classifiers`), so the grid costs ``episodes x
floors x windows x contexts`` fits of the largest ``k_max``, on the executor.

``lfd reproduce`` scores the policy nested (:func:`nested_predictions`): for each
held-out episode the settings are chosen again on the other episodes alone, by the same
rule, so the reported accuracy never saw the episode it is measured on. The inner folds
of all outer folds are the pairs of episodes, each fitted once.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TypedDict

import numpy as np

from lfdpipe.executor import ExecutorConfig, map_ordered
from lfdpipe.tasks.reactive.policy import ladder_classifiers, predict_actions

__all__ = [
    "Grid", "Setting", "Selection", "InputKey", "Inputs", "grid_of", "nested_predictions",
    "select_settings",
]  # fmt: skip


#: The policy's inputs named by their decision window and temporal context.
InputKey = tuple[int, int]
#: The inputs of each (window, context) tried, (n_samples, n_inputs), on the same rows.
Inputs = Mapping[InputKey, np.ndarray]
#: Held-out predictions by (inputs, held-out episodes, floor), then by ``k_max``.
Predictions = dict[tuple[InputKey, tuple[int, ...], float], dict[int, np.ndarray]]


class Setting(TypedDict):
    """One point of the grid and its pooled held-out accuracy."""

    window: int
    context: int
    k_max: int
    reg_covar: float
    accuracy: float


class Selection(TypedDict):
    """What ``model.json`` records of the selection (``selection``)."""

    by: str
    folds: int
    samples: int
    grid: list[Setting]
    chosen: Setting


@dataclass(frozen=True)
class _Held:
    """Fit without the episodes ``held``; predict their rows for every ``k_max``."""

    x: np.ndarray
    y: np.ndarray
    episodes: np.ndarray
    held: tuple[int, ...]
    n_actions: int
    k_maxes: tuple[int, ...]
    reg_covar: float
    seed: int
    max_iter: int
    tol: float
    inputs: InputKey


def _predict_held(job: _Held) -> dict[int, np.ndarray]:
    test = np.isin(job.episodes, job.held)
    lad = ladder_classifiers(
        job.x[~test], job.y[~test], job.n_actions, job.k_maxes, job.reg_covar,
        job.seed, job.max_iter, job.tol,
    )  # fmt: skip
    return {k: predict_actions(a, job.x[test], job.n_actions) for k, (a, _) in lad.items()}


def _best(grid: list[Setting]) -> Setting:
    """Return the best; ties: fewer components, larger floor, less context, shorter window."""
    return max(
        grid,
        key=lambda s: (s["accuracy"], -s["k_max"], s["reg_covar"], -s["context"], -s["window"]),
    )


@dataclass(frozen=True)
class Grid:
    """The settings tried (inputs x ``k_max`` x ``reg_covar``) and the EM's own settings.

    ``inputs``: the (window, context) pairs tried, each the policy's inputs at that
    decision window with that temporal context.
    """

    k_maxes: tuple[int, ...]
    regs: tuple[float, ...]
    n_actions: int
    seed: int
    max_iter: int
    tol: float
    inputs: tuple[InputKey, ...]


def _inputs(g: Grid, x: Inputs | np.ndarray) -> Inputs:
    """Return the inputs by key: one array is the inputs of the grid's one key."""
    if isinstance(x, np.ndarray):
        if len(g.inputs) != 1:
            raise ValueError(f"inputs for {g.inputs} (window, context) expected, got one array")
        return {g.inputs[0]: x}
    return x


def _run(
    g: Grid,
    xs: Inputs,
    y: np.ndarray,
    ep: np.ndarray,
    helds: list[tuple[int, ...]],
    ex: ExecutorConfig,
) -> Predictions:
    jobs = [
        _Held(xs[w], y, ep, h, g.n_actions, g.k_maxes, reg, g.seed, g.max_iter, g.tol, w)
        for w in g.inputs
        for reg in g.regs
        for h in helds
    ]
    out = map_ordered(_predict_held, jobs, ex, "settings fits")
    return {(j.inputs, j.held, j.reg_covar): p for j, p in zip(jobs, out, strict=True)}


def _grid(
    g: Grid,
    y: np.ndarray,
    ep: np.ndarray,
    folds: list[int],
    preds: Predictions,
    held_of: dict[int, tuple[int, ...]],
) -> list[Setting]:
    """Pooled accuracy of every setting over ``folds`` (fold e's rows from ``held_of[e]``)."""
    grid: list[Setting] = []
    for w in g.inputs:
        for k in g.k_maxes:
            for reg in g.regs:
                right = total = 0
                for e in folds:
                    held = held_of[e]
                    rows = np.isin(ep, held)
                    pred = preds[(w, held, reg)][k]
                    mine = ep[rows] == e  # a pair's predictions hold both episodes' rows
                    right += int(np.sum(pred[mine] == y[rows][mine]))
                    total += int(np.sum(mine))
                acc = round(right / total, 4)
                grid.append({
                    "window": w[0], "context": w[1], "k_max": k, "reg_covar": reg,
                    "accuracy": acc,
                })  # fmt: skip
    return grid


def select_settings(
    x: Inputs | np.ndarray,
    y: np.ndarray,
    episodes: np.ndarray,
    g: Grid,
    ex: ExecutorConfig,
) -> Selection:
    """Leave-one-episode-out accuracy of every setting; the best is ``chosen``.

    ``x``: the inputs of each (window, context) of the grid (one array for a grid of one).
    """
    folds = [int(e) for e in np.unique(episodes)]
    preds = _run(g, _inputs(g, x), y, episodes, [(e,) for e in folds], ex)
    grid = _grid(g, y, episodes, folds, preds, {e: (e,) for e in folds})
    return {
        "by": "leave-one-episode-out accuracy",
        "folds": len(folds),
        "samples": len(y),
        "grid": grid,
        "chosen": _best(grid),
    }


def nested_predictions(
    x: Inputs | np.ndarray,
    y: np.ndarray,
    episodes: np.ndarray,
    g: Grid,
    ex: ExecutorConfig,
) -> tuple[np.ndarray, list[Setting]]:
    """Held-out predictions of every row with the settings chosen without its episode.

    Returns the predictions and, per outer fold (sorted episodes), the setting chosen on
    the other episodes. Needs at least three episodes (two to choose on).
    """
    folds = [int(e) for e in np.unique(episodes)]
    pairs = [tuple(p) for p in itertools.combinations(folds, 2)]
    preds = _run(g, _inputs(g, x), y, episodes, [(e,) for e in folds] + pairs, ex)
    out = np.empty(len(y), dtype=np.int64)
    chosen: list[Setting] = []
    for e in folds:
        inner = [f for f in folds if f != e]
        held_of: dict[int, tuple[int, ...]] = {f: (min(e, f), max(e, f)) for f in inner}
        best = _best(_grid(g, y, episodes, inner, preds, held_of))
        key = (best["window"], best["context"])
        out[episodes == e] = preds[(key, (e,), best["reg_covar"])][best["k_max"]]
        chosen.append(best)
    return out, chosen


def grid_of(
    k_maxes: tuple[int, ...],
    regs: tuple[float, ...],
    n_actions: int,
    seed: int,
    max_iter: int,
    tol: float,
    windows: tuple[int, ...] = (1,),
    contexts: tuple[int, ...] = (0,),
) -> Grid:
    """Return the grid of windows x contexts x ``fit.select_k_max`` x ``fit.select_reg_covar``."""
    ks, rs = tuple(sorted(set(k_maxes))), tuple(sorted(set(regs)))
    keys = tuple((w, c) for w in sorted(set(windows)) for c in sorted(set(contexts)))
    return Grid(ks, rs, n_actions, seed, max_iter, tol, keys)
