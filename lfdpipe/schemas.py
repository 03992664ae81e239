"""Table contracts: the columns and types of each stage output, with SCHEMA_VERSION.

Version history
---------------
1. First contracts: ingest signals (open columns, versioned by file metadata),
   ``02_extract/features.parquet`` (tunnel and skim), ``02_extract/frames.parquet``,
   ``03_segment/segments.parquet``; the columns every ``01_ingest/episodes.parquet``,
   ``03_segment/features.parquet``, ``05_reproduce/rollouts.parquet`` and
   ``events.parquet`` has (checked on the written file by the stage runner).

Writing casts to the contract and refuses missing or mistyped columns (extra columns
are allowed only where the contract says so, e.g. the per-frame local coordinates);
reading checks the schema version and raises one :class:`SchemaError` naming every bad
column.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TypedDict

import pyarrow as pa
import pyarrow.parquet as pq

from lfdpipe.errors import SchemaError

__all__ = [
    "episode_names",
    "SCHEMA_VERSION",
    "FEATURES_COMMON",
    "FRAMES",
    "SEGMENTS",
    "SegmentRow",
    "EPISODES",
    "SEGMENTED",
    "ROLLOUTS",
    "EVENTS",
    "OutputSchema",
    "check_file",
    "write_table",
    "read_table",
]

SCHEMA_VERSION = "1"
_VERSION_KEY = b"lfdpipe.schema_version"

FEATURES_COMMON = pa.schema(
    [
        ("episode_index", pa.int64()),
        ("frame_index", pa.int64()),
        ("timestamp", pa.float64()),
        ("index", pa.int64()),
        ("t_ns", pa.int64()),
    ]
)

FRAMES = pa.schema(
    [
        ("episode_index", pa.int64()),
        ("frame", pa.string()),
        ("prefix", pa.string()),
        *[(c, pa.float64()) for c in ("x", "y", "z", "qw", "qx", "qy", "qz")],
    ]
)


class SegmentRow(TypedDict):
    """One row of ``segments.parquet`` (:data:`SEGMENTS`): a labelled stretch of an episode.

    ``end_frame`` and ``end_s`` are exclusive: the next segment's first sample.
    """

    episode_index: int
    segment_index: int
    label: str
    action_index: int
    start_frame: int
    end_frame: int
    start_s: float
    end_s: float
    method: str


SEGMENTS = pa.schema(
    [
        ("episode_index", pa.int64()),
        ("segment_index", pa.int64()),
        ("label", pa.string()),
        ("action_index", pa.int64()),
        ("start_frame", pa.int64()),
        ("end_frame", pa.int64()),
        ("start_s", pa.float64()),
        ("end_s", pa.float64()),
        ("method", pa.string()),
    ]
)


#: ``01_ingest/episodes.parquet``: these columns, then per signal ``<signal>_messages``,
#: ``<signal>_rows`` and ``<signal>_rate_hz``.
EPISODES = pa.schema(
    [
        ("episode_index", pa.int64()),
        ("episode_id", pa.string()),
        ("task", pa.string()),
        ("source", pa.string()),
        ("source_sha256", pa.string()),
        ("start_ns", pa.int64()),
        ("end_ns", pa.int64()),
        ("duration_s", pa.float64()),
    ]
)

#: ``03_segment/features.parquet``: the extract table with each row's segment.
SEGMENTED = pa.schema([*FEATURES_COMMON, ("segment", pa.string()), ("action_index", pa.int64())])

#: ``05_reproduce/rollouts.parquet``: one row per tick of every run, then task columns.
ROLLOUTS = pa.schema([("scenario", pa.string()), ("mode", pa.string()), ("t_s", pa.float64())])

#: ``05_reproduce/events.parquet``: collision stops, deviation warnings, interventions.
EVENTS = pa.schema(
    [
        ("scenario", pa.string()),
        ("mode", pa.string()),
        ("t_s", pa.float64()),
        ("kind", pa.string()),
        ("subtask", pa.string()),
        ("distance_m", pa.float64()),
    ]
)


@dataclass(frozen=True)
class OutputSchema:
    """The contract of one stage output file: its columns, and whether more may follow."""

    schema: pa.Schema
    allow_extra: bool = True
    optional: bool = False


def _compatible(have: pa.DataType, want: pa.DataType) -> bool:
    """Equal types, or both strings (pandas writes large_string), or no values at all."""
    strings = (pa.string(), pa.large_string())
    return have == want or have == pa.null() or (have in strings and want in strings)


def check_file(path: Path, contract: OutputSchema) -> None:
    """Check a written Parquet file's columns and types against its contract.

    Columns that hold no value at all (type null, e.g. an empty events table) pass, and
    ``large_string`` counts as ``string``.

    Raises
    ------
    SchemaError
        Naming the file and every missing, mistyped or unexpected column.
    """
    if not path.exists():
        if contract.optional:
            return
        raise SchemaError(f"{path}: missing output")
    try:
        have = pq.read_schema(path)
    except (OSError, pa.ArrowInvalid) as exc:
        raise SchemaError(f"{path}: cannot read table ({exc})") from None
    problems = []
    for f in contract.schema:
        if f.name not in have.names:
            problems.append(f"missing column '{f.name}'")
        elif not _compatible(have.field(f.name).type, f.type):
            problems.append(f"column '{f.name}' is {have.field(f.name).type}, expected {f.type}")
    extra = [c for c in have.names if c not in contract.schema.names]
    if extra and not contract.allow_extra:
        problems.append(f"unexpected column '{extra[0]}'")
    if problems:
        raise SchemaError(f"{path}: " + "; ".join(problems))


def _check(table: pa.Table, schema: pa.Schema, where: str, allow_extra: bool) -> pa.Table:
    problems = []
    for f in schema:
        if f.name not in table.column_names:
            problems.append(f"missing column '{f.name}'")
        elif table.schema.field(f.name).type != f.type:
            try:
                table = table.set_column(
                    table.column_names.index(f.name), f.name, table.column(f.name).cast(f.type)
                )
            except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
                problems.append(
                    f"column '{f.name}' is {table.schema.field(f.name).type}, expected {f.type}"
                )
    extra = [c for c in table.column_names if c not in schema.names]
    if extra and not allow_extra:
        problems.append(f"unexpected column '{extra[0]}'")
    if problems:
        raise SchemaError(f"{where}: " + "; ".join(problems))
    order = list(schema.names) + [c for c in table.column_names if c not in schema.names]
    return table.select(order)


def write_table(
    table: pa.Table, schema: pa.Schema, path: Path, allow_extra: bool = False
) -> pa.Table:
    """Validate ``table`` against ``schema`` and write it (zstd) with the schema version.

    Raises
    ------
    SchemaError
        Naming every missing, mistyped or unexpected column.
    """
    table = _check(table, schema, str(path), allow_extra)
    meta = dict(table.schema.metadata or {})
    meta[_VERSION_KEY] = SCHEMA_VERSION.encode()
    pq.write_table(table.replace_schema_metadata(meta), path, compression="zstd")
    return table


def read_table(path: Path, schema: pa.Schema | None = None, allow_extra: bool = True) -> pa.Table:
    """Read a stage table, checking its schema version (and columns, given ``schema``).

    Raises
    ------
    SchemaError
        For a missing file, an unknown or future schema version, or bad columns.
    """
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowInvalid) as exc:
        raise SchemaError(f"{path}: cannot read table ({exc})") from None
    meta = table.schema.metadata or {}
    version = meta.get(_VERSION_KEY, b"").decode()
    if version != SCHEMA_VERSION:
        raise SchemaError(
            f"{path}: schema version {version or 'missing'}, expected {SCHEMA_VERSION} "
            "(rerun the stage that wrote it)"
        )
    if schema is not None:
        table = _check(table, schema, str(path), allow_extra)
    return table


def episode_names(run_dir: Path) -> dict[int, str]:
    """Return episode index -> episode id (its folder under ``01_ingest``) of a run."""
    path = run_dir / "01_ingest" / "episodes.parquet"
    if not path.exists():
        return {}
    eps = read_table(path).to_pydict()
    return {int(i): str(e) for i, e in zip(eps["episode_index"], eps["episode_id"], strict=True)}
