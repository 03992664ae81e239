"""Scoring a segmentation against the annotation: sample agreement and boundary offsets."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["agreement"]


def agreement(
    labels: np.ndarray, truth: np.ndarray, t_s: np.ndarray, ignore: tuple[str, ...] = ()
) -> dict[str, Any]:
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
