"""Scoring a segmentation against the annotation: sample agreement and boundary offsets."""

from __future__ import annotations

from typing import TypedDict

import numpy as np

__all__ = ["agreement", "Agreement", "SegmentScore"]


class Agreement(TypedDict):
    """A segmentation scored against the annotation (:func:`agreement`)."""

    agreement: float
    boundaries: int
    true_boundaries: int
    boundary_offsets_s: list[float]
    max_boundary_error_s: float | None


class SegmentScore(TypedDict, total=False):
    """One episode's entry in the segment manifest: its segments and, if annotated, scores.

    :class:`Agreement`'s keys where the episode has an annotation; ``subtask_s`` the
    duration of each sub-task (frame-skill), ``decision_agreement`` the share of decisions
    whose segment matches the annotation (reactive, cut on the commands).
    """

    agreement: float
    boundaries: int
    true_boundaries: int
    boundary_offsets_s: list[float]
    max_boundary_error_s: float | None
    segments: int
    subtask_s: dict[str, float]
    decision_agreement: float


def agreement(
    labels: np.ndarray, truth: np.ndarray, t_s: np.ndarray, ignore: tuple[str, ...] = ()
) -> Agreement:
    """Share of samples whose label equals the truth, and boundary offsets (s)."""
    keep = np.array([isinstance(t, str) and t not in ignore for t in truth])
    share = float(np.mean(labels[keep] == truth[keep])) if keep.any() else float("nan")

    def changes(x: np.ndarray) -> list[tuple[float, str]]:
        def real(v: object) -> bool:  # missing labels read back as None or NaN
            return isinstance(v, str) and v not in ignore

        idx = [i for i in range(1, len(x)) if x[i] != x[i - 1] and real(x[i]) and real(x[i - 1])]
        return [(float(t_s[i]), str(x[i])) for i in idx]

    ours, theirs = changes(labels), changes(truth)
    offsets = (
        [round(a - b, 4) for (a, _), (b, _) in zip(ours, theirs, strict=False)]
        if len(ours) == len(theirs)
        else []
    )
    return {
        "agreement": round(share, 5),
        "boundaries": len(ours),
        "true_boundaries": len(theirs),
        "boundary_offsets_s": offsets,
        "max_boundary_error_s": max((abs(o) for o in offsets), default=None),
    }
