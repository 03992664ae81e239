"""Settings the policy picks itself: ``k_max`` and ``reg_covar`` by held-out accuracy.

With ``fit.select`` on, ``lfd fit`` tries every pair of ``fit.select_k_max`` and
``fit.select_reg_covar`` by leave-one-episode-out accuracy on the training episodes and
fits the policy with the best (ties: fewer components, then the larger covariance floor:
the smoother model). Per held-out episode and covariance floor one EM ladder serves
every ``k_max`` (:func:`~.policy.ladder_classifiers`), so the grid costs
``episodes x floors`` fits of the largest ``k_max``, on the executor.

``lfd reproduce`` scores the policy nested (:func:`nested_predictions`): for each
held-out episode the settings are chosen again on the other episodes alone, by the same
rule, so the reported accuracy never saw the episode it is measured on. The inner folds
of all outer folds are the pairs of episodes, each fitted once.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import TypedDict

import numpy as np

from lfdpipe.executor import ExecutorConfig, map_ordered
from lfdpipe.tasks.reactive.policy import ladder_classifiers, predict_actions

__all__ = ["Grid", "Setting", "Selection", "grid_of", "nested_predictions", "select_settings"]


class Setting(TypedDict):
    """One point of the grid and its pooled held-out accuracy."""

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


def _predict_held(job: _Held) -> dict[int, np.ndarray]:
    test = np.isin(job.episodes, job.held)
    lad = ladder_classifiers(
        job.x[~test], job.y[~test], job.n_actions, job.k_maxes, job.reg_covar,
        job.seed, job.max_iter, job.tol,
    )  # fmt: skip
    return {k: predict_actions(a, job.x[test], job.n_actions) for k, (a, _) in lad.items()}


def _best(grid: list[Setting]) -> Setting:
    """Return the most accurate; ties: fewer components, then the larger floor."""
    return max(grid, key=lambda s: (s["accuracy"], -s["k_max"], s["reg_covar"]))


@dataclass(frozen=True)
class Grid:
    """The settings tried (``k_max`` x ``reg_covar``) and the EM's own settings."""

    k_maxes: tuple[int, ...]
    regs: tuple[float, ...]
    n_actions: int
    seed: int
    max_iter: int
    tol: float


def _run(
    g: Grid,
    x: np.ndarray,
    y: np.ndarray,
    ep: np.ndarray,
    helds: list[tuple[int, ...]],
    ex: ExecutorConfig,
) -> dict[tuple[tuple[int, ...], float], dict[int, np.ndarray]]:
    jobs = [
        _Held(x, y, ep, h, g.n_actions, g.k_maxes, reg, g.seed, g.max_iter, g.tol)
        for reg in g.regs
        for h in helds
    ]
    out = map_ordered(_predict_held, jobs, ex, "settings fits")
    return {(j.held, j.reg_covar): p for j, p in zip(jobs, out, strict=True)}


def _grid(
    g: Grid,
    y: np.ndarray,
    ep: np.ndarray,
    folds: list[int],
    preds: dict[tuple[tuple[int, ...], float], dict[int, np.ndarray]],
    held_of: dict[int, tuple[int, ...]],
) -> list[Setting]:
    """Pooled accuracy of every setting over ``folds`` (fold e's rows from ``held_of[e]``)."""
    grid: list[Setting] = []
    for k in g.k_maxes:
        for reg in g.regs:
            right = total = 0
            for e in folds:
                held = held_of[e]
                rows = np.isin(ep, held)
                pred = preds[(held, reg)][k]
                mine = ep[rows] == e  # a pair's predictions hold both episodes' rows
                right += int(np.sum(pred[mine] == y[rows][mine]))
                total += int(np.sum(mine))
            grid.append({"k_max": k, "reg_covar": reg, "accuracy": round(right / total, 4)})
    return grid


def select_settings(
    x: np.ndarray,
    y: np.ndarray,
    episodes: np.ndarray,
    g: Grid,
    ex: ExecutorConfig,
) -> Selection:
    """Leave-one-episode-out accuracy of every setting; the best is ``chosen``."""
    folds = [int(e) for e in np.unique(episodes)]
    preds = _run(g, x, y, episodes, [(e,) for e in folds], ex)
    grid = _grid(g, y, episodes, folds, preds, {e: (e,) for e in folds})
    return {
        "by": "leave-one-episode-out accuracy",
        "folds": len(folds),
        "samples": len(y),
        "grid": grid,
        "chosen": _best(grid),
    }


def nested_predictions(
    x: np.ndarray,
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
    preds = _run(g, x, y, episodes, [(e,) for e in folds] + pairs, ex)
    out = np.empty(len(y), dtype=np.int64)
    chosen: list[Setting] = []
    for e in folds:
        inner = [f for f in folds if f != e]
        held_of: dict[int, tuple[int, ...]] = {f: (min(e, f), max(e, f)) for f in inner}
        best = _best(_grid(g, y, episodes, inner, preds, held_of))
        out[episodes == e] = preds[((e,), best["reg_covar"])][best["k_max"]]
        chosen.append(best)
    return out, chosen


def grid_of(
    k_maxes: tuple[int, ...],
    regs: tuple[float, ...],
    n_actions: int,
    seed: int,
    max_iter: int,
    tol: float,
) -> Grid:
    """Return the grid of ``fit.select_k_max`` x ``fit.select_reg_covar``."""
    ks, rs = tuple(sorted(set(k_maxes))), tuple(sorted(set(regs)))
    return Grid(ks, rs, n_actions, seed, max_iter, tol)
