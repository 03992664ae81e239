"""Table contracts: the columns and types of each stage output, with SCHEMA_VERSION.

Version history
---------------
1. First contracts: ingest signals (open columns, versioned by file metadata),
   ``02_extract/features.parquet`` (tunnel and skim), ``02_extract/frames.parquet``,
   ``03_segment/segments.parquet``.

Writing casts to the contract and refuses missing or mistyped columns (extra columns
are allowed only where the contract says so, e.g. the per-frame local coordinates);
reading checks the schema version and raises one :class:`SchemaError` naming every bad
column.
"""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from lfdpipe.errors import SchemaError

__all__ = [
    "SCHEMA_VERSION",
    "FEATURES_COMMON",
    "FEATURES_TUNNEL",
    "FEATURES_SKIM",
    "FRAMES",
    "SEGMENTS",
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

FEATURES_TUNNEL = pa.schema(
    [
        *FEATURES_COMMON,
        ("fd", pa.float64()),
        ("ld", pa.float64()),
        ("rd", pa.float64()),
        ("flag", pa.int64()),
        ("lsp", pa.float64()),
        ("asp", pa.float64()),
        ("odom_x", pa.float64()),
        ("odom_y", pa.float64()),
        ("odom_yaw", pa.float64()),
        ("truth", pa.string()),
    ]
)

FEATURES_SKIM = pa.schema(
    [
        *FEATURES_COMMON,
        *[(c, pa.float64()) for c in ("x", "y", "z", "qw", "qx", "qy", "qz")],
        *[(c, pa.float64()) for c in ("vx", "vy", "vz", "wx", "wy", "wz", "speed")],
        ("truth", pa.string()),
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
