"""CSV and Parquet tables (a spreadsheet export of a robot log) as an episode's signals.

``[ingest.csv]`` says which column is time and in what unit, which columns hold which
features (``signals``: feature name -> column) and, optionally, which hold labels.
The table becomes signal ``table`` (``t_ns``, ``t_header_ns``, ``frame_id`` and one
column per feature), with a ``label`` column signal ``annotation`` (``data``), and one
signal per entry of ``labels`` (signal name -> text column, ``data``).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from lfdpipe.errors import InputError
from lfdpipe.sections import CsvColumns

__all__ = ["iter_table_chunks", "TIME_FACTORS"]

TIME_FACTORS = {"s": 1e9, "ms": 1e6, "us": 1e3, "ns": 1.0}


def _chunks(path: Path, rows: int) -> Iterator[pd.DataFrame]:
    try:
        if path.suffix.lower() == ".parquet":
            pf = pq.ParquetFile(path)
            for batch in pf.iter_batches(batch_size=rows):
                yield batch.to_pandas()
        else:
            yield from pd.read_csv(path, chunksize=rows)
    except (OSError, ValueError, pd.errors.ParserError) as exc:
        raise InputError(f"{path}: cannot read table ({exc})") from None


def iter_table_chunks(
    path: Path, columns: CsvColumns, rows: int
) -> Iterator[dict[str, dict[str, list[object]]]]:
    """Yield signal name -> columns per chunk of ``rows`` rows (``table``, label signals).

    Raises
    ------
    InputError
        When a mapped column is missing (naming it), or time is not numeric.
    """
    factor = TIME_FACTORS[columns.time_unit]
    text = ({"annotation": columns.label} if columns.label else {}) | dict(columns.labels)
    wanted = [columns.time, *columns.signals.values(), *text.values()]
    first = True
    for df in _chunks(path, rows):
        if first:
            missing = [c for c in wanted if c not in df.columns]
            if missing:
                raise InputError(
                    f"{path}: missing column {missing[0]!r} (expected columns "
                    f"{', '.join(repr(c) for c in wanted)}; see [ingest.csv])"
                )
            first = False
        t = pd.to_numeric(df[columns.time], errors="coerce").to_numpy(dtype=np.float64)
        bad = np.flatnonzero(~np.isfinite(t))
        if bad.size:
            row = int(df.index[bad[0]]) + 2  # header line + 1-based rows
            raise InputError(
                f"{path}: row {row}: column {columns.time!r} expected a number, got "
                f"{df[columns.time].iloc[bad[0]]!r}"
            )
        t_ns = np.round(t * factor).astype(np.int64).tolist()
        table: dict[str, list[object]] = {
            "t_ns": t_ns,
            "t_header_ns": t_ns,
            "frame_id": [""] * len(t_ns),
        }
        for feature, col in columns.signals.items():
            table[feature] = (
                pd.to_numeric(df[col], errors="coerce").to_numpy(dtype=np.float64).tolist()
            )
        out: dict[str, dict[str, list[object]]] = {"table": table}
        for signal, col in text.items():
            out[signal] = {
                "t_ns": t_ns,
                "t_header_ns": t_ns,
                "frame_id": [""] * len(t_ns),
                "data": list(df[col].astype(str)),
            }
        yield out
