"""The reproduce stage's tables: ``rollouts.parquet``, ``events.parquet``, ``metrics.json``."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypedDict

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

__all__ = [
    "EVENT_COLUMNS", "EPOCH_NS", "Event", "write_tables", "COVARIANCE_COLUMNS",
    "covariance_columns",
]  # fmt: skip


class Event(TypedDict, total=False):
    """One safety or supervision event of a run (a row of ``events.parquet``).

    ``kind`` is ``collision_stop``, ``deviation_warning``, ``intervention`` or
    ``timeout``; ``t_s`` is seconds from the run's start.
    """

    t_s: float
    kind: str
    subtask: str
    obstacle: str
    distance_m: float
    mahalanobis: float
    note: str


#: Log time of t = 0 in the MCAP files lfdpipe writes (2026-01-01T00:00:00Z).
EPOCH_NS = 1_767_225_600_000_000_000

#: events.parquet columns (``ablation`` for the tunnel's no-flag runs)
EVENT_COLUMNS = [
    "scenario", "mode", "ablation", "t_s", "kind", "subtask", "obstacle", "distance_m",
    "mahalanobis", "note",
]  # fmt: skip


def write_tables(
    folder: Path, rollouts: pd.DataFrame, events: pd.DataFrame, metrics: Mapping[str, object]
) -> None:
    """Write ``rollouts.parquet``, ``events.parquet`` and ``metrics.json`` into ``folder``."""
    meta_v = {b"lfdpipe.schema_version": b"1"}
    pq.write_table(
        pa.Table.from_pandas(rollouts, preserve_index=False).replace_schema_metadata(meta_v),
        folder / "rollouts.parquet",
        compression="zstd",
    )
    pq.write_table(
        pa.Table.from_pandas(
            events.astype({"scenario": str, "mode": str, "kind": str}), preserve_index=False
        ).replace_schema_metadata(meta_v),
        folder / "events.parquet",
        compression="zstd",
    )
    (folder / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")


#: The upper triangle of a 3x3 position covariance, as rollout columns.
COVARIANCE_COLUMNS = ("cov_xx", "cov_xy", "cov_xz", "cov_yy", "cov_yz", "cov_zz")
_TRIU = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


def covariance_columns(cov: np.ndarray | None, n: int, scalar: bool = False) -> dict[str, Any]:
    """Return the GMR position covariance of ``n`` ticks as ``cov_xx`` ... ``cov_zz``.

    ``cov`` is (n, 3, 3), or None (a replay has no envelope: NaN). With ``scalar``, the
    values of the one tick as floats (a row dict), else arrays.
    """
    if cov is None:
        values = {c: np.full(n, np.nan) for c in COVARIANCE_COLUMNS}
    else:
        values = {c: cov[:n, i, j] for c, (i, j) in zip(COVARIANCE_COLUMNS, _TRIU, strict=True)}
    if scalar:
        return {c: float(v[0]) for c, v in values.items()}
    return values
