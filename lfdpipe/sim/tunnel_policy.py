"""The learned tunnel policy: the fitted model conditioned on the sonar state.

GMR gives the speeds (lsp, asp) with their covariance, the classifier the most probable
of the demonstrated actions (paper §III step 3), restricted to the actions the
demonstrations show after the current one (a learned transition table).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from lfdpipe.models.gmr import GMR
from lfdpipe.sim.driving import choose_among

__all__ = ["TunnelPolicy"]


@dataclass(frozen=True)
class TunnelPolicy:
    """State -> (action, speeds) from a fitted tunnel model (with or without the flag)."""

    gmr: GMR
    classifier: GMR
    component_action: npt.NDArray[np.int64]
    actions: tuple[str, ...]
    command: npt.NDArray[np.float64]  # (A, 2): the command of each action
    angle: npt.NDArray[np.float64]  # (A,): the angle a turning action sweeps (rad), else 0
    allowed_next: npt.NDArray[np.bool_]  # (A, A): demonstrated transitions (and staying)
    allowed_first: npt.NDArray[np.bool_]  # (A,): demonstrated first actions
    min_s: npt.NDArray[np.float64]  # (A,): the shortest demonstrated segment of each action
    use_flag: bool = True
    #: the demonstrations' ld + rd between two walls (m; NaN: the model does not say) and
    #: the rule that picks those decisions (both side echoes closer than this, m)
    side_sum_m: float = math.nan
    side_walls_m: float = math.nan
    #: "classifier": the most probable action; "gmr": the action whose command is nearest
    #: to GMR's speeds (the paper's mapping), each speed scaled by its largest command
    choose: str = "classifier"

    @classmethod
    def from_model(
        cls, arrays: dict[str, np.ndarray], meta: dict[str, Any], ablation: str | None = None
    ) -> TunnelPolicy:
        """Build the policy of a stored ``gmm-gmr`` model (``ablation="no_flag"``: the ablation)."""
        pre = "" if ablation is None else f"{ablation}."
        n_in = 4 if ablation is None else 3
        gmr = GMR.from_gmm(
            arrays[f"{pre}weights"],
            arrays[f"{pre}means"],
            arrays[f"{pre}covariances"],
            np.arange(n_in),
            np.array([n_in, n_in + 1]),
        )
        width = meta.get("drift_width", {})
        c = f"{pre}classifier."
        n_c = arrays[f"{c}means"].shape[1]
        # a GMR over the state alone only to reuse its responsibilities (eq. 16)
        classifier = GMR.from_gmm(
            arrays[f"{c}weights"],
            np.hstack([arrays[f"{c}means"], np.zeros((len(arrays[f"{c}weights"]), 1))]),
            _pad(arrays[f"{c}covariances"]),
            np.arange(n_c),
            np.array([n_c]),
        )
        return cls(
            gmr,
            classifier,
            np.asarray(arrays[f"{c}component_action"], dtype=np.int64),
            tuple(meta["actions"]),
            np.asarray(arrays["action_command"], dtype=np.float64),
            np.asarray(arrays["action_angle"], dtype=np.float64),
            np.asarray(arrays["action_next"], dtype=bool),
            np.asarray(arrays["action_first"], dtype=bool),
            np.asarray(arrays["action_min_s"], dtype=np.float64),
            ablation is None,
            _number(width.get("side_sum_m")),
            _number(width.get("walls_within_m")),
        )

    def decide(
        self,
        fd: float,
        ld: float,
        rd: float,
        flag: int,
        current: int = -1,
        finished: bool = False,
    ) -> tuple[int, float, np.ndarray, np.ndarray]:
        """Return (action index, its probability, GMR speeds (2,), their covariance (2, 2)).

        The choice is the most probable action among those the demonstrations show
        after ``current`` (-1: at the start); ``finished`` (a committed turn just ended)
        excludes going on with ``current``. Probabilities are renormalised over them.
        """
        q = np.array([[flag, fd, ld, rd]] if self.use_flag else [[fd, ld, rd]], dtype=np.float64)
        mean, cov = self.gmr.predict(q)
        if self.choose == "gmr":
            scale = np.maximum(np.abs(self.command).max(axis=0), 1e-9)
            d2 = (((self.command - mean[0]) / scale) ** 2).sum(axis=1)
            p = np.exp(-0.5 * (d2 - d2.min()))
        else:
            resp = self.classifier.responsibilities(q)[0]
            p = np.bincount(self.component_action, weights=resp, minlength=len(self.actions))
        a, prob = choose_among(p, current, finished, self.allowed_next, self.allowed_first)
        return a, prob, mean[0], cov[0]


def _number(v: Any) -> float:
    """Return ``v`` as a float, NaN for None (a model without the value)."""
    return math.nan if v is None else float(v)


def _pad(cov: np.ndarray) -> np.ndarray:
    """Append a unit, independent dummy output dimension to covariances (K, D, D)."""
    K, D, _ = cov.shape
    out = np.zeros((K, D + 1, D + 1))
    out[:, :D, :D] = cov
    out[:, D, D] = 1.0
    return out
