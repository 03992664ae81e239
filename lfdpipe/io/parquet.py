"""Streaming Parquet output of one signal: bounded memory, row groups, provenance metadata.

Rows accumulate in a small buffer that is written as one zstd row group every
``row_group_rows`` rows, so memory does not grow with the log. The schema is fixed by
the first row group; later groups are aligned to it (a column that disappears is filled
with nulls, a new column is an error naming it). If log times ever go backwards the
file is sorted (stable, by ``t_ns``) and exact duplicate rows dropped in one pass when
it is closed; both counts are returned for the manifest.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from lfdpipe.errors import SchemaError
from lfdpipe.io.signals import Columns

__all__ = ["SignalWriter", "MAX_CELLS"]

#: Largest number of buffered values (rows x columns) before a row group is written.
MAX_CELLS = 1 << 18


class SignalWriter:
    """Write one signal's rows to ``dest``.

    Parameters
    ----------
    dest : Path
        Output file.
    metadata : dict of str
        Key-value metadata stored in the Parquet schema.
    row_group_rows : int
        Rows per row group (and the buffer size).
    """

    def __init__(self, dest: Path, metadata: dict[str, str], row_group_rows: int) -> None:
        self.dest = dest
        self.metadata = {k.encode(): v.encode() for k, v in metadata.items()}
        self.row_group_rows = row_group_rows
        self.buffer = Columns()
        self.rows = 0
        self.reordered = 0
        # the largest step back in log time, and the latest time seen before it (ns)
        self.back_ns = 0
        self.back_at_ns = 0
        self.t_min: int | None = None
        self.t_max: int | None = None
        self._writer: pq.ParquetWriter | None = None
        self._schema: pa.Schema | None = None

    def maybe_flush(self) -> None:
        """Write the buffer as a row group once it holds ``row_group_rows`` rows.

        A wide signal flushes earlier: the buffer holds at most :data:`MAX_CELLS` values
        (Python objects, ~32 bytes each), so several signals buffered at once stay
        within a few tens of MB whatever the row-group setting.
        """
        rows = self.buffer.rows
        if rows >= self.row_group_rows or rows * len(self.buffer.data) >= MAX_CELLS:
            self.flush()

    def flush(self) -> None:
        """Write whatever is buffered."""
        if self.buffer.rows == 0:
            return
        table = pa.table(self.buffer.data)
        self.buffer = Columns()
        self._write(table)

    def write_columns(self, columns: dict[str, Any]) -> None:
        """Write whole columns (arrays or lists, one length) after what is buffered."""
        self.flush()
        table = pa.table(columns)
        for start in range(0, table.num_rows, self.row_group_rows):
            self._write(table.slice(start, self.row_group_rows))

    def _write(self, table: pa.Table) -> None:
        if table.num_rows == 0:
            return
        t = np.asarray(table.column("t_ns"), dtype=np.int64)
        prev = self.t_max
        self.reordered += int(np.count_nonzero(np.diff(t) < 0))
        if prev is not None and t[0] < prev:
            self.reordered += 1
        latest = np.maximum.accumulate(np.r_[t[0] if prev is None else prev, t])[1:]
        j = int(np.argmax(latest - t))
        if latest[j] - t[j] > self.back_ns:
            self.back_ns, self.back_at_ns = int(latest[j] - t[j]), int(latest[j])
        lo, hi = int(t.min()), int(t.max())
        self.t_min = lo if self.t_min is None else min(self.t_min, lo)
        self.t_max = hi if self.t_max is None else max(self.t_max, hi)
        if self._writer is None:
            self._schema = table.schema.with_metadata(self.metadata)
            self._writer = pq.ParquetWriter(self.dest, self._schema, compression="zstd")
        table = self._align(table)
        self._writer.write_table(table, row_group_size=self.row_group_rows)
        self.rows += table.num_rows

    def _align(self, table: pa.Table) -> pa.Table:
        schema = self._schema
        if schema is None:  # pragma: no cover - set by flush before the first write
            return table
        extra = [n for n in table.column_names if n not in schema.names]
        if extra:
            raise SchemaError(
                f"{self.dest}: column {extra[0]!r} appears after the first "
                f"{self.rows} rows; expected the columns of the first row group"
            )
        cols = []
        for f in schema:
            if f.name in table.column_names:
                col = table.column(f.name)
                if col.type != f.type:
                    try:
                        col = col.cast(f.type)
                    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
                        raise SchemaError(
                            f"{self.dest}: column {f.name!r} changes type from {f.type} to "
                            f"{col.type}"
                        ) from None
                cols.append(col)
            else:
                cols.append(pa.nulls(table.num_rows, f.type))
        return pa.Table.from_arrays(cols, schema=schema)

    def close(self) -> tuple[int, int, int]:
        """Finish the file; return (rows, rows out of order, duplicates dropped)."""
        self.flush()
        if self._writer is None:
            return 0, 0, 0
        self._writer.close()
        duplicates = 0
        if self.reordered:
            table = pq.read_table(self.dest)
            order = np.argsort(np.asarray(table.column("t_ns")), kind="stable")
            table = table.take(pa.array(order))
            dup = table.to_pandas().duplicated(keep="first").to_numpy()
            duplicates = int(dup.sum())
            if duplicates:
                table = table.filter(pa.array(~dup))
            tmp = self.dest.with_name(self.dest.name + ".sorting")
            pq.write_table(
                table.replace_schema_metadata(self.metadata),
                tmp,
                compression="zstd",
                row_group_size=self.row_group_rows,
            )
            os.replace(tmp, self.dest)
            self.rows = table.num_rows
        return self.rows, self.reordered, duplicates

    def abort(self) -> None:
        """Close and delete a partly written file."""
        if self._writer is not None:
            self._writer.close()
        self.dest.unlink(missing_ok=True)

    @property
    def span(self) -> tuple[int, int]:
        """(first, last) log time written, in ns."""
        return (self.t_min or 0, self.t_max or 0)

    def __repr__(self) -> str:  # pragma: no cover - debugging aid
        return f"SignalWriter({self.dest}, rows={self.rows})"
