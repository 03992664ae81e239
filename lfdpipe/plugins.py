"""Named plugins: built-in ``module:attribute`` targets and a package's entry points.

Tasks (``lfdpipe.tasks``), the reactive family's sensor kinds (``lfdpipe.sensor_kinds``)
and scene layouts (``lfdpipe.scene_layouts``) are each a table of names: lfdpipe's own,
then every installed package's entry points of the group, which may not shadow a
built-in name. Each registry checks what it loads against its own type.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from importlib.metadata import entry_points
from typing import TypeVar

__all__ = ["registered", "load_target", "load_named"]

T = TypeVar("T")


def registered(builtin: Mapping[str, str], group: str) -> dict[str, str]:
    """Return every name of ``group`` and its ``module:attribute``, built-ins first."""
    found = dict(builtin)
    for ep in sorted(entry_points(group=group), key=lambda e: e.name):
        found.setdefault(ep.name, ep.value)
    return found


def load_target(target: str) -> object:
    """Import ``module:attribute`` and return the attribute.

    Raises
    ------
    ImportError, AttributeError
        As the import raises them (a registry names the plugin in its own error).
    """
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


def load_named(name: str, known: Mapping[str, str], word: str, noun: str, cls: type[T]) -> T:
    """Load the plugin ``name`` of table ``known``: an instance of ``cls`` of that name.

    Raises
    ------
    ValueError
        ``"<word> 'name' ..."``: not in the table (listing it), its target cannot be
        imported, or it is no ``cls`` whose ``name`` is ``name``.
    """
    if name not in known:
        raise ValueError(f"{word} {name!r} is not a registered {noun} ({', '.join(known)})")
    try:
        found = load_target(known[name])
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"{word} {name!r}: cannot load {known[name]} ({exc})") from None
    if not isinstance(found, cls) or getattr(found, "name", None) != name:
        raise ValueError(f"{word} {name!r}: {known[name]} is not a {cls.__name__} named {name!r}")
    return found
