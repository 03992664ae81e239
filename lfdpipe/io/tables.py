"""CSV and Parquet tables (a spreadsheet export of a robot log), and LeRobot episodes, as signals.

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

__all__ = [
    "iter_table_chunks",
    "iter_lerobot_chunks",
    "find_time_column",
    "TIME_FACTORS",
    "TIME_NAMES",
]

TIME_FACTORS = {"s": 1e9, "ms": 1e6, "us": 1e3, "ns": 1.0}
#: Column names taken for time without asking (compared without case).
TIME_NAMES = ("time", "t", "timestamp", "t_s", "time_s", "stamp")


def infer_time_unit(t: np.ndarray, where: str) -> tuple[str, float]:
    """Return a time column's unit and its median period between rows (s).

    The unit is the first of s, ms, us, ns in which the median period between rows lies
    within (0.1 ms, 60 s].

    Raises
    ------
    InputError
        Naming ``where``: the column does not increase, or its period fits no unit.
    """
    dt = np.diff(t[np.isfinite(t)])
    dt = dt[dt > 0]
    if not dt.size:
        raise InputError(f"{where} does not increase (no period between rows)")
    raw = float(np.median(dt))
    for unit, factor in TIME_FACTORS.items():
        if 1e-4 < raw * factor / 1e9 <= 60.0:
            return unit, raw * factor / 1e9
    raise InputError(f"{where}: rows {raw:g} apart is no period in s, ms, us or ns")


def find_time_column(df: pd.DataFrame, where: str, name: str | None = None) -> str:
    """Return a table's time column.

    ``name`` when given; else the first column named as in :data:`TIME_NAMES`; else the
    only numeric column that increases row by row.

    Raises
    ------
    InputError
        Naming ``where``: ``name`` is not a column, or no column (or more than one) could
        be time - listing the candidates and how to name one (``--time``, or
        ``[ingest.csv] time`` in a config).
    """
    cols = [str(c) for c in df.columns]
    if name is not None:
        if name not in cols:
            raise InputError(f"{where}: no column {name!r} for time (columns: {', '.join(cols)})")
        return name
    named = [c for c in cols if c.lower() in TIME_NAMES]
    if named:
        return named[0]
    rising = [
        c
        for c in cols
        if pd.api.types.is_numeric_dtype(df[c])
        and len(df) > 1
        and bool((np.diff(df[c].to_numpy(dtype=np.float64)) > 0).all())
    ]
    if len(rising) == 1:
        return rising[0]
    if rising:
        raise InputError(
            f"{where}: which column is time? {', '.join(rising)} all increase row by row "
            "(name it: lfd init --time NAME, or [ingest.csv] time)"
        )
    raise InputError(
        f"{where}: no time column: none is named {', '.join(TIME_NAMES)} and no numeric column "
        f"increases row by row (columns: {', '.join(cols)}; name it: lfd init --time NAME, or "
        "[ingest.csv] time)"
    )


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
        When a mapped column is missing (naming it), time or a feature cell is not
        numeric (naming the row), or the table has no rows.
    """
    first, n = True, 0
    last: tuple[int, int, list[object]] | None = None
    for df in _chunks(path, rows):
        # rows are named as a spreadsheet numbers them: the header is line 1
        if len(df) or first:
            out = _signals(df, columns, str(path), first, row_base=2)
            last = _check_time_order(out, str(path), n + 2, last)
            yield out
        first, n = False, n + len(df)
    if n == 0:
        raise InputError(f"{path}: the table has no rows (a header only, or an empty file)")


def iter_lerobot_chunks(
    path: Path, episode: int, columns: CsvColumns, rows: int
) -> Iterator[dict[str, dict[str, list[object]]]]:
    """Yield one LeRobot episode's signals, its features flattened into columns.

    The columns ``[ingest.csv]`` maps are ``<feature>.<name>`` (``observation.state.x``),
    ``timestamp``, ``frame_index`` and ``task`` (each frame's task text); see
    :func:`lfdpipe.io.lerobot.read_episode`.

    Raises
    ------
    InputError
        Naming the dataset and episode, for a mapped column it lacks.
    """
    from lfdpipe.io.lerobot import read_episode

    df = read_episode(path, episode)
    where = f"{path}: episode_index {episode}"
    last: tuple[int, int, list[object]] | None = None
    for start in range(0, len(df), rows):
        out = _signals(df.iloc[start : start + rows], columns, where, start == 0, row_base=0)
        last = _check_time_order(out, where, start, last)
        yield out


def _same(a: object, b: object) -> bool:
    """Equal, or both missing (NaN)."""
    return a == b or (a != a and b != b)  # noqa: PLR0124 - NaN is the one value unequal to itself


def _check_time_order(
    chunk: dict[str, dict[str, list[object]]], where: str, first_row: int,
    last: tuple[int, int, list[object]] | None,
) -> tuple[int, int, list[object]] | None:  # fmt: skip
    """Refuse rows whose time runs backwards, or repeats with other values; return the last.

    A table is one clock: a row before its predecessor (two rows swapped), or two rows
    at one time that disagree (another distance, another label), cannot both be true.
    The same row twice is harmless and passes. ``last``: the previous chunk's last row
    (its number, time and values).
    """
    names = [k for k in chunk["table"] if k not in ("t_ns", "t_header_ns", "frame_id")]
    cols = [(f"column {k!r}", chunk["table"][k]) for k in names]
    cols += [(f"label {sig!r}", c["data"]) for sig, c in chunk.items() if sig != "table"]
    t = np.asarray(chunk["table"]["t_ns"], dtype=np.int64)
    if not len(t):
        return last

    def row(i: int) -> tuple[int, int, list[object]]:
        return first_row + i, int(t[i]), [c[i] for _, c in cols]

    if last is not None:  # the previous chunk's last row, then this chunk's
        _check_pair(where, cols, last, row(0))
    dt = np.diff(t)
    for i in np.flatnonzero(dt <= 0):  # backwards, or a repeated time: look closer
        _check_pair(where, cols, row(int(i)), row(int(i) + 1))
    return row(len(t) - 1)


def _check_pair(
    where: str, cols: list[tuple[str, list[object]]], a: tuple[int, int, list[object]],
    b: tuple[int, int, list[object]],
) -> None:  # fmt: skip
    """Refuse row ``b`` before row ``a`` in time, or at its time with other values."""
    (r0, t0, v0), (r1, t1, v1) = a, b
    if t1 < t0:
        raise InputError(
            f"{where}: row {r1}: time {t1 / 1e9:.6f} s is before row {r0}'s "
            f"{t0 / 1e9:.6f} s (a table's rows run forward in time)"
        )
    differ = [k for k, (x, y) in enumerate(zip(v0, v1, strict=True)) if not _same(x, y)]
    if t1 == t0 and differ:
        k = differ[0]
        raise InputError(
            f"{where}: rows {r0} and {r1} share the time {t1 / 1e9:.6f} s with other values "
            f"({cols[k][0]}: {v0[k]!r} and {v1[k]!r})"
        )


def _signals(
    df: pd.DataFrame, columns: CsvColumns, where: str, first: bool, row_base: int
) -> dict[str, dict[str, list[object]]]:
    """Return signal name -> columns of one chunk of a table."""
    factor = TIME_FACTORS[columns.time_unit]
    text = ({"annotation": columns.label} if columns.label else {}) | dict(columns.labels)
    wanted = [columns.time, *columns.signals.values(), *text.values()]
    if first:
        missing = [c for c in wanted if c not in df.columns]
        if missing:
            shown = ", ".join(repr(c) for c in list(df.columns)[:40])
            raise InputError(
                f"{where}: missing column {missing[0]!r} (expected columns "
                f"{', '.join(repr(c) for c in wanted)}; see [ingest.csv]; it has {shown})"
            )
    t = pd.to_numeric(df[columns.time], errors="coerce").to_numpy(dtype=np.float64)
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        row = int(df.index[bad[0]]) + row_base
        raise InputError(
            f"{where}: row {row}: column {columns.time!r} expected a number, got "
            f"{df[columns.time].iloc[bad[0]]!r}"
        )
    t_ns = np.round(t * factor).astype(np.int64).tolist()
    table: dict[str, list[object]] = {
        "t_ns": t_ns,
        "t_header_ns": t_ns,
        "frame_id": [""] * len(t_ns),
    }
    for feature, col in columns.signals.items():
        values = pd.to_numeric(df[col], errors="coerce")
        words = np.flatnonzero((df[col].notna() & values.isna()).to_numpy())
        if words.size:  # a cell that is no number: an error of the table, not a missing value
            row = int(df.index[words[0]]) + row_base
            cells = "1 such cell" if words.size == 1 else f"{words.size} such cells"
            raise InputError(
                f"{where}: row {row}: column {col!r} expected a number, got "
                f"{df[col].iloc[words[0]]!r} ({cells} in this chunk; an empty cell is a "
                "missing value)"
            )
        table[feature] = values.to_numpy(dtype=np.float64).tolist()
    out: dict[str, dict[str, list[object]]] = {"table": table}
    for signal, col in text.items():
        out[signal] = {
            "t_ns": t_ns,
            "t_header_ns": t_ns,
            "frame_id": [""] * len(t_ns),
            # an empty cell is an empty label (the task decides whether it may be)
            "data": [str(v) for v in df[col].astype(object).where(df[col].notna(), "")],
        }
    return out
