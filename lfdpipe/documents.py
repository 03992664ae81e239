"""The JSON documents the stages write and read back: their types.

:data:`Json` is any value a JSON document holds (what :func:`json.loads` returns, or
what a stage hands :func:`json.dumps`); :data:`JsonObject` one object of it - the
free-form parts of a manifest a task fills with its own keys (an episode's extract
statistics, a synthesised log's detail). The parts every stage shares have their own
types: the file records of a manifest's ``inputs`` and ``outputs``
(:class:`FileRecord`, :class:`FolderRecord`, :class:`OutputRecord`) and the
name and version a document gives of a model (:class:`ModelName`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NotRequired, TypeAlias, TypedDict, final

__all__ = [
    "Json", "JsonObject", "as_list", "FileRecord", "FolderRecord", "InputRecord", "OutputRecord",
    "ModelName",
]  # fmt: skip

#: A JSON value: a string, number, true/false, null, an array or an object of them.
Json: TypeAlias = "str | int | float | bool | None | Sequence[Json] | Mapping[str, Json]"
#: A JSON object (read-only view: a task's own dict of its values is one).
JsonObject: TypeAlias = "Mapping[str, Json]"


def as_list(value: Json) -> Sequence[Json]:
    """Return a JSON array as itself, and any other value (a string too) as one element."""
    return value if isinstance(value, list | tuple) else [value]


@final
class FileRecord(TypedDict):
    """One file of a manifest's ``inputs``: its path, size and sha256."""

    path: str
    size: int
    sha256: str


@final
class FolderRecord(TypedDict):
    """One folder of a manifest's ``inputs`` (a rosbag2 bag): the record of each file."""

    path: str
    files: list[FileRecord]


#: What a manifest's ``inputs`` lists: files, and folders read as one log.
InputRecord: TypeAlias = "FileRecord | FolderRecord"


class OutputRecord(TypedDict):
    """One file of a manifest's ``outputs``: its record, modification time and rows."""

    path: str
    size: int
    sha256: str
    mtime_ns: int
    rows: NotRequired[int]


class ModelName(TypedDict):
    """How a document names a stored model: ``models/<name>/v<version>``."""

    name: str
    version: int
