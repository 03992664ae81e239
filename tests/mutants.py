"""Config mutants of the shipped configs: every key of each file, changed in the ways people
and scripts get configs wrong.

A mutant is a config file text and ``--set`` overrides. The kinds: a number negated,
zeroed, made huge, infinite or NaN; a pair reversed or cut short; a string emptied,
made a path escape or a number; a list of names with one repeated or emptied; a
boolean written as text; a name of a table (a frame, sub-task, sector, command)
emptied, made a path or given a slash; ``run_dir`` empty, the root, the home folder or
an input folder. The generator is deterministic: the same files give the same mutants
in the same order.
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["Mutant", "mutants", "SHIPPED"]

#: the configs whose mutants are tried
SHIPPED = ("corridor", "reach", "tunnel", "skim")
#: tables whose keys are names chosen by the user (they become columns, files, rows)
_NAMED = ("skill.frames", "skill.subtasks", "extract.sectors", "scene.frames")
_BAD_NAMES = ("", "../../evil", "a/b", "with space")


@dataclass(frozen=True)
class Mutant:
    """One mutant: the config file's text, the overrides, what was changed (``key``)."""

    config: str
    key: str
    kind: str
    text: str
    sets: tuple[str, ...]

    @property
    def label(self) -> str:
        """A short name for a test id: ``reach:robot.ik_iterations:negated``."""
        return f"{self.config}:{self.key}:{self.kind}"


def _toml(value: Any) -> str:
    """Return ``value`` as a TOML value (lists of numbers, strings and numbers)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if value != value:
            return "nan"
        if value in (float("inf"), float("-inf")):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, int | str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    raise TypeError(value)


def _leaves(data: dict[str, Any], prefix: str = "") -> Iterator[tuple[str, Any]]:
    for key, value in data.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict):
            yield from _leaves(value, dotted + ".")
        else:
            yield dotted, value


def _number_kinds(v: float | int) -> Iterator[tuple[str, Any]]:
    if v:
        yield "negated", -v
    yield "zero", type(v)(0)
    yield "huge", v * 10**9 if v else 10**9
    if isinstance(v, float):
        yield "infinite", float("inf")
        yield "nan", float("nan")


def _value_kinds(value: Any) -> Iterator[tuple[str, Any]]:
    if isinstance(value, bool):
        yield "text_for_bool", "yes"
    elif isinstance(value, int | float):
        yield from _number_kinds(value)
        yield "text_for_number", "abc"
    elif isinstance(value, str):
        yield "empty", ""
        yield "escape", "../../evil"
        yield "number_for_text", 5
    elif isinstance(value, list) and value and all(isinstance(v, int | float) for v in value):
        if len(value) == 2 and value[0] != value[1]:
            yield "reversed", value[::-1]
        yield "short", value[:-1]
        yield "negated", [-v for v in value]
    elif isinstance(value, list) and value and all(isinstance(v, str) for v in value):
        yield "repeated", [value[0], *value]
        yield "emptied", []


def _table_names(data: dict[str, Any]) -> Iterator[tuple[str, str]]:
    for table in _NAMED:
        node: Any = data
        for part in table.split("."):
            node = node.get(part, {}) if isinstance(node, dict) else {}
        for name in node if isinstance(node, dict) else ():
            yield table, name


def _renamed(text: str, table: str, old: str, new: str) -> str:
    """Rename ``[table.old]`` (and its sub-tables) to ``[table."new"]`` in the file."""
    quoted = json.dumps(new)
    return text.replace(f"[{table}.{old}]", f"[{table}.{quoted}]").replace(
        f"[{table}.{old}.", f"[{table}.{quoted}."
    )


def mutants(configs: Path, names: tuple[str, ...] = SHIPPED) -> list[Mutant]:
    """Return every mutant of the named configs in ``configs``, in a stable order."""
    out: list[Mutant] = []
    for name in names:
        text = (configs / f"{name}.toml").read_text()
        data = tomllib.loads(text)
        data.pop("evaluate", None)
        for key, value in _leaves(data):
            if key == "task":
                continue
            for kind, new in _value_kinds(value):
                out.append(Mutant(name, key, kind, text, (f"{key}={_toml(new)}",)))
        for table, old in _table_names(data):
            for i, new in enumerate(_BAD_NAMES):
                renamed = _renamed(text, table, old, new)
                out.append(Mutant(name, f"{table}.{old}", f"bad_name_{i}", renamed, ()))
        logs = json.dumps(str(configs.parent / "datasets" / name))
        dirs = (("empty", '""'), ("root", '"/"'), ("home", f'"{Path.home()}"'), ("input", logs))
        for kind, run_dir in dirs:
            out.append(Mutant(name, "run_dir", f"run_dir_{kind}", text, (f"run_dir={run_dir}",)))
    return out
