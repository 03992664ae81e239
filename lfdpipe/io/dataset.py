"""The ingested signals of a whole run as one partitioned Parquet dataset per signal.

``01_ingest`` is laid out by episode - ``01_ingest/<episode_id>/<signal>.parquet`` - so
one signal of every episode is a directory-partitioned dataset: :func:`signal_dataset`
opens it through ``pyarrow.dataset`` with the folder name as an ``episode_id`` column.
A reader takes only the columns and episodes it needs (the filter prunes whole files,
the projection whole column chunks) and streams record batches, so its memory is
bounded by a batch, not by the fleet::

    ds = signal_dataset(run_dir, "sonar")
    scans = ds.to_table(columns=["t_ns", "range_m"],
                        filter=pc.field("episode_id") == "initial__loop_003")

Every stage of lfdpipe already works this way one episode at a time (each worker of the
executor reads its own episode's files); this is the same data for analyses across the
fleet.
"""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pyarrow.dataset as ds

from lfdpipe.errors import InputError

__all__ = ["signal_dataset", "signals_of"]


def signals_of(run_dir: Path) -> list[str]:
    """Return the signal names ingested in any episode of the run, sorted."""
    root = run_dir / "01_ingest"
    return sorted({p.stem for p in root.glob("*/*.parquet")})


def signal_dataset(run_dir: Path, signal: str) -> ds.Dataset:
    """Return one signal of every ingested episode as a dataset with an ``episode_id`` column.

    Raises
    ------
    InputError
        When the run has no ingested episode with that signal (naming the ones it has).
    """
    root = run_dir / "01_ingest"
    files = sorted(str(p) for p in root.glob(f"*/{signal}.parquet"))
    if not files:
        have = ", ".join(signals_of(run_dir)) or "none"
        raise InputError(f"{root}: no episode has signal {signal!r} (signals: {have})")
    partitioning = ds.DirectoryPartitioning(pa.schema([("episode_id", pa.string())]))
    data = ds.dataset(
        files, format="parquet", partitioning=partitioning, partition_base_dir=str(root)
    )
    # the first file's metadata (its source log) would speak for every episode
    return data.replace_schema(data.schema.remove_metadata())
