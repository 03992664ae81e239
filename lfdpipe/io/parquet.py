"""Streaming Parquet output of one signal: bounded memory, row groups, provenance metadata.

Rows accumulate in a small buffer that is written as one zstd row group every
``row_group_rows`` rows, so memory does not grow with the log; whole columns from the
bulk decoder join the same row groups. Row groups are compressed and written on a
thread of the writer's own, at most two behind, while the next rows are decoded. The
schema is fixed by the first row group; later groups are aligned to it (a column that
disappears is filled with nulls, a new column is an error naming it). If log times ever
go backwards the file is sorted (stable, by ``t_ns``) and exact duplicate rows dropped
in one pass when it is closed; both counts are returned for the manifest.
"""

from __future__ import annotations

import contextlib
import os
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from lfdpipe.errors import SchemaError
from lfdpipe.io.signals import Columns

__all__ = ["SignalWriter", "MAX_CELLS"]

#: Row groups handed to the writing thread and not yet written, at most.
_WRITES_AHEAD = 2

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
        #: rows taken but not yet written (less than a row group, except before a flush)
        self._pending: list[pa.Table] = []
        self._pending_rows = 0
        # row groups are encoded and compressed on a thread of their own (pyarrow
        # releases the GIL), overlapping the decoding of what comes next; in order
        self._thread: ThreadPoolExecutor | None = None
        self._inflight: deque[Future[None]] = deque()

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
        self._push_buffer()
        self._drain(final=True)

    def write_columns(self, columns: dict[str, Any]) -> None:
        """Append whole columns (arrays or lists, one length) after what is buffered.

        They are written in full row groups of ``row_group_rows``, whatever the sizes of
        the calls; the rest waits for the next call or :meth:`flush`.
        """
        self._push_buffer()
        self._push(pa.table(columns))
        self._drain(final=False)

    def _push_buffer(self) -> None:
        """Take the buffered rows (they come before whatever is pushed next)."""
        if self.buffer.rows:
            table = pa.table(self.buffer.data)
            self.buffer = Columns()
            self._push(table)

    def _push(self, table: pa.Table) -> None:
        """Take rows in order: check their log times, align them, queue them for writing."""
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
        self._pending.append(self._align(table))
        self._pending_rows += table.num_rows

    def _drain(self, final: bool) -> None:
        """Write the queued rows as full row groups (and, when ``final``, the rest)."""
        size, writer = self.row_group_rows, self._writer
        if writer is None or not self._pending_rows:
            return
        if self._pending_rows < size and not final:
            return
        table = pa.concat_tables(self._pending)
        full = table.num_rows if final else table.num_rows - table.num_rows % size
        for start in range(0, full, size):
            self._write_group(writer, table.slice(start, min(size, full - start)))
        self.rows += full
        rest = table.slice(full)
        self._pending = [rest] if rest.num_rows else []
        self._pending_rows = rest.num_rows

    def _write_group(self, writer: pq.ParquetWriter, table: pa.Table) -> None:
        """Hand one row group to the writing thread; at most two wait, bounding memory."""
        if self._thread is None:
            self._thread = ThreadPoolExecutor(1, thread_name_prefix="parquet")
        self._inflight.append(self._thread.submit(writer.write_table, table, self.row_group_rows))
        while len(self._inflight) > _WRITES_AHEAD:
            self._inflight.popleft().result()

    def _finish_writes(self) -> None:
        """Wait for every row group handed over (raising the first error) and stop the thread."""
        try:
            while self._inflight:
                self._inflight.popleft().result()
        finally:
            self._inflight.clear()
            if self._thread is not None:
                self._thread.shutdown()
                self._thread = None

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
        self._finish_writes()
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
        with contextlib.suppress(Exception):  # the file is deleted whatever failed
            self._finish_writes()
        if self._writer is not None:
            self._writer.close()
        self.dest.unlink(missing_ok=True)

    @property
    def span(self) -> tuple[int, int]:
        """(first, last) log time written, in ns."""
        return (self.t_min or 0, self.t_max or 0)

    def __repr__(self) -> str:  # pragma: no cover - debugging aid
        return f"SignalWriter({self.dest}, rows={self.rows})"
