"""Typed loading of nested TOML tables into frozen dataclasses, with precise errors.

The loader is generic: a dataclass field's annotation says what the TOML value must be
(``int``, ``float``, ``bool``, ``str``, ``Path``, ``tuple[float, ...]``, fixed tuples,
``dict[str, str]``, or another dataclass), and ``field(metadata=...)`` adds bounds
(``ge``, ``gt``, ``le``, ``lt``) and ``choices``. Every error names the dotted key and
the file, so a user knows exactly which line to fix.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import difflib
import math
import operator
import re
import tomllib
import types
import typing
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar, get_args, get_origin, get_type_hints

from lfdpipe.errors import ConfigError

__all__ = [
    "build", "parse_override", "apply_override", "to_plain", "overrides_in_force", "blame_for",
]  # fmt: skip

#: dotted key -> the ``--set`` text that gave it, while a config is being built
_OVERRIDES: contextvars.ContextVar[dict[str, str] | None] = contextvars.ContextVar(
    "lfdpipe_overrides", default=None
)
_SYNTAX = 'values are TOML: 3, 0.5, true, "text", [4, 8], {T1 = 5}'


@contextlib.contextmanager
def overrides_in_force(texts: list[str] | tuple[str, ...]) -> Iterator[None]:
    """Blame errors on the ``--set`` argument that gave a key, not on the file."""
    table = {".".join(parse_override(t)[0]): t for t in texts}
    token = _OVERRIDES.set(table)
    try:
        yield
    finally:
        _OVERRIDES.reset(token)


def blame_for(key: str, where: str) -> str:
    """Return ``where``, or the ``--set`` argument when the key (or a parent) came from one."""
    table = _OVERRIDES.get() or {}
    k = key.split("[")[0]
    below = [t for d, t in table.items() if d.startswith(f"{k}.")]
    if below:  # an unknown table named by a --set key below it
        return f"--set {below[0]} ({_SYNTAX})"
    while k:
        if k in table:
            return f"--set {table[k]} ({_SYNTAX})"
        k = k.rpartition(".")[0]
    return where


T = TypeVar("T")


def _type_name(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is tuple:
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"list of {_type_name(args[0])}"
        return f"list of {len(args)} numbers"
    if origin is dict:
        return "table of strings"
    if dataclasses.is_dataclass(tp):
        return "table"
    return getattr(tp, "__name__", str(tp))


def _convert(value: Any, tp: Any, key: str, where: str, base_dir: Path) -> Any:
    """Return ``value`` converted to the annotated type ``tp`` or raise ConfigError."""
    origin = get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        members = [a for a in get_args(tp) if a is not type(None)]
        return _convert(value, members[0], key, where, base_dir)
    bad = ConfigError(
        f"{blame_for(key, where)}: key '{key}' expected {_type_name(tp)}, got "
        f"{type(value).__name__} {value!r}"
    )
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(value, dict):
            raise bad
        return _build_dc(tp, value, key, where, base_dir)
    if tp is bool:
        if not isinstance(value, bool):
            raise bad
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise bad
        out = float(value)
        if not math.isfinite(out):
            raise ConfigError(f"{blame_for(key, where)}: key '{key}' must be finite, got {value!r}")
        return out
    if tp is str:
        if not isinstance(value, str):
            raise bad
        return value
    if tp is Path:
        if not isinstance(value, str):
            raise bad
        p = Path(value)
        return p if p.is_absolute() else (base_dir / p).resolve()
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise bad
        args: tuple[Any, ...] = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(
                _convert(v, args[0], f"{key}[{i}]", where, base_dir) for i, v in enumerate(value)
            )
        if len(value) != len(args):
            raise ConfigError(
                f"{blame_for(key, where)}: key '{key}' expected {len(args)} values, "
                f"got {len(value)}"
            )
        return tuple(
            _convert(v, a, f"{key}[{i}]", where, base_dir)
            for i, (v, a) in enumerate(zip(value, args, strict=True))
        )
    if origin is dict:
        if not isinstance(value, dict):
            raise bad
        _, vt = get_args(tp)
        return {str(k): _convert(v, vt, f"{key}.{k}", where, base_dir) for k, v in value.items()}
    raise ConfigError(f"{where}: key '{key}' has an unsupported type {tp!r}")  # pragma: no cover


#: ``metadata={"label": True}``: a signal name (``"optional"``: or empty); sections.LABEL_RE
_LABEL = re.compile(r"[A-Za-z0-9_-]{1,64}")

_OPS: dict[str, Callable[[float, float], bool]] = {
    "ge": operator.ge,
    "gt": operator.gt,
    "le": operator.le,
    "lt": operator.lt,
}


def _check_bounds(value: Any, meta: typing.Mapping[str, Any], key: str, where: str) -> None:
    items: tuple[Any, ...] = value if isinstance(value, tuple) else (value,)
    for v in items:
        if not isinstance(v, int | float) or isinstance(v, bool):
            continue
        for name, word in (("ge", ">="), ("gt", ">"), ("le", "<="), ("lt", "<")):
            if name in meta and not _OPS[name](v, meta[name]):
                raise ConfigError(
                    f"{blame_for(key, where)}: key '{key}' must be {word} {meta[name]}, "
                    f"got {value!r}"
                )
    label = meta.get("label")
    names = [v for v in items if isinstance(v, str)] if label else []
    for text in names:
        if not (label == "optional" and text == "") and not _LABEL.fullmatch(text):
            raise ConfigError(
                f"{blame_for(key, where)}: key '{key}' names signal {text!r}: expected "
                "letters, digits, '_' or '-' (a signal's name names its ingested files)"
            )
    pair = isinstance(value, tuple) and len(value) == 2
    if meta.get("ordered") and pair and value[0] > value[1]:
        raise ConfigError(
            f"{blame_for(key, where)}: key '{key}' is reversed: {list(value)} "
            "(expected [low, high])"
        )
    if "choices" in meta and value not in meta["choices"]:
        choices = ", ".join(repr(c) for c in meta["choices"])
        raise ConfigError(
            f"{blame_for(key, where)}: key '{key}' must be one of {choices}, got {value!r}"
        )


def _build_dc(cls: type[T], data: dict[str, Any], prefix: str, where: str, base_dir: Path) -> T:
    # a section whose keys depend on one of them (``[operator] kind``): its class picks
    # the subclass to build with ``section_for(data)``
    pick = getattr(cls, "section_for", None)
    if callable(pick):
        try:
            cls = pick(data)
        except ValueError as exc:
            key = f"{prefix}.kind" if prefix else "kind"
            raise ConfigError(f"{blame_for(key, where)}: key '{key}': {exc}") from None
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        dotted = ", ".join(f"'{prefix + '.' if prefix else ''}{k}'" for k in unknown)
        near = difflib.get_close_matches(unknown[0], list(fields), n=1)
        hint = f" (did you mean '{prefix + '.' if prefix else ''}{near[0]}'?)" if near else ""
        first = f"{prefix}.{unknown[0]}" if prefix else unknown[0]
        raise ConfigError(
            f"{blame_for(first, where)}: unknown key {dotted}{hint}; "
            f"known: {', '.join(sorted(fields))}"
        )
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if name in data:
            value = _convert(data[name], hints[name], key, where, base_dir)
            _check_bounds(value, f.metadata, key, where)
            kwargs[name] = value
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{where}: missing required key '{key}'")
    obj = cls(**kwargs)
    check = getattr(obj, "check", None)
    if callable(check):
        try:
            check()
        except ValueError as exc:
            blame = blame_for(prefix, where) if prefix else where
            raise ConfigError(f"{blame}: [{prefix or 'top'}] {exc}") from None
    return obj


def build(cls: type[T], data: dict[str, Any], where: str, base_dir: Path, prefix: str = "") -> T:
    """Build dataclass ``cls`` from a parsed TOML table.

    Parameters
    ----------
    cls : type
        A (frozen) dataclass whose annotations describe the table.
    data : dict
        The parsed TOML.
    where : str
        The file name used in error messages.
    base_dir : Path
        Directory against which relative ``Path`` values are resolved.
    prefix : str
        Dotted key of the table inside the file (``"ingest"``), used in messages.

    Raises
    ------
    ConfigError
        Naming the dotted key and ``where`` for unknown keys, wrong types, bad values.
    """
    return _build_dc(cls, data, prefix, where, base_dir)


def parse_override(text: str) -> tuple[list[str], Any]:
    """Split ``section.key=value`` into the key path and the TOML-parsed value.

    A value that is not valid TOML (``--set ingest.input=logs/``) is taken as a string.
    """
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected section.key=value")
    key, raw = text.split("=", 1)
    path = [p for p in key.strip().split(".") if p]
    if not path:
        raise ConfigError(f"--set {text!r}: empty key")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return path, value


def apply_override(data: dict[str, Any], path: list[str], value: Any) -> None:
    """Set ``value`` at the nested ``path`` of ``data``, creating tables on the way."""
    node = data
    for part in path[:-1]:
        nxt = node.setdefault(part, {})
        if not isinstance(nxt, dict):
            raise ConfigError(f"--set {'.'.join(path)}: '{part}' is not a table")
        node = nxt
    node[path[-1]] = value


def to_plain(obj: Any) -> Any:
    """Return a JSON-ready copy of a config dataclass (paths become strings)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [to_plain(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_plain(v) for k, v in obj.items()}
    if isinstance(obj, Path):
        return str(obj)
    return obj
