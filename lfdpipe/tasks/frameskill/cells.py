"""Work cells of the frame-skill family: the scene an arm works in (``[scene] kind``).

A frame-skill config learns its skill the family's way - features, the sub-tasks cut
by their rules, a TP-GMM per sub-task, the export - whatever the arm works on. What
differs between one arm's work and another's is the cell: what stands around the arm,
how a demonstration is recorded in it, how a reproduction is executed and judged, and
what the supervisor does when it fails. ``[scene] kind`` names the cell:

- ``tabletop`` (the default, :mod:`lfdpipe.tasks.frameskill.task`): any URDF on a table
  with boxes as obstacles, the task frames drawn from ``[scene.frames]``, success when
  every sub-task ends within ``reproduce.tolerance_m`` of its target;
- ``dross_bath`` (:mod:`lfdpipe.tasks.skim`): the seed thesis' zinc bath with its
  dross, the simulated haptic operator, the dross removal scored within a budget, the
  supervisor who moves the bucket.

A cell is a :class:`~lfdpipe.tasks.frameskill.task.SkillHooks` subclass whose
:attr:`~lfdpipe.tasks.Task.config_class` holds the family's ``[extract]``,
``[skill]``, ``[segment]`` and ``[fit]`` and its own ``[scene]`` (with the ``kind``
key), ``[operator]``, ``[reproduce]`` and ``[improve]``; the family's task calls its
scene hooks (reproduce, the supervisor loop, the report's rows and figures, ``lfd
synth``'s recorder) and never its learning ones. A package adds a cell through the
``lfdpipe.cells`` entry-point group::

    [project.entry-points."lfdpipe.cells"]
    press_brake = "mypkg.brake:PRESS_BRAKE"
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from typing import Any, cast

from lfdpipe.plugins import load_named, registered
from lfdpipe.sections import Config, KeyCheck
from lfdpipe.tasks.base import Task

__all__ = [
    "CELL_GROUP", "DEFAULT_CELL", "registered_cells", "cell", "cell_of", "config_cell", "kind_in",
]  # fmt: skip

#: The entry-point group a package adds its own cells through.
CELL_GROUP = "lfdpipe.cells"
#: The cell of a config whose ``[scene]`` names no ``kind``.
DEFAULT_CELL = "tabletop"

#: What a cell is: a task object (a SkillHooks subclass's instance, the family's hooks)
_TASK = cast("type[Task[Any]]", Task)

_BUILTIN_CELLS = {
    "tabletop": "lfdpipe.tasks.frameskill.task:TABLETOP",
    "dross_bath": "lfdpipe.tasks.skim.task:DROSS_BATH",
}


def registered_cells() -> dict[str, str]:
    """Return every cell's name and the ``module:attribute`` it loads from."""
    return registered(_BUILTIN_CELLS, CELL_GROUP)


@functools.cache
def cell(name: str) -> Task[Any]:
    """Return the registered cell ``name`` (ValueError listing the known ones)."""
    return load_named(name, registered_cells(), "scene", "frame-skill cell", _TASK)


def kind_in(data: Mapping[str, Any]) -> str:
    """Return the cell a config file's tables name (``[scene] kind``, else the default).

    Raises
    ------
    KeyCheck
        ``scene.kind`` is not a string.
    """
    scene = data.get("scene", {})
    kind = scene.get("kind", DEFAULT_CELL) if isinstance(scene, Mapping) else DEFAULT_CELL
    if not isinstance(kind, str):
        raise KeyCheck("scene.kind", f"expected the name of a frame-skill cell, got {kind!r}")
    return kind


def cell_of(data: Mapping[str, Any]) -> Task[Any]:
    """Return the cell a config file's tables name.

    Raises
    ------
    KeyCheck
        ``scene.kind`` names no registered cell (listing them), or its plugin cannot be
        loaded.
    """
    try:
        return cell(kind_in(data))
    except ValueError as exc:
        raise KeyCheck("scene.kind", str(exc)) from None


def config_cell(cfg: Config) -> Task[Any]:
    """Return the cell a built config belongs to (its ``scene.kind``; ValueError if none)."""
    return cell(str(getattr(cfg.scene, "kind", DEFAULT_CELL)))
