"""Scene layouts: a world of the reactive family drawn from a few numbers (``[scene] layout``).

A layout turns named parameters (lengths, widths) into what ``[scene]`` otherwise lists
by hand - wall segments, boxes, start poses and waypoints - so one config describes a
family of worlds: the closed loop drives the layout of ``[scene.layout_params]`` and,
with ``reproduce.unseen_scenes``, worlds of the same layout with parameters drawn from
``reproduce.unseen_ranges`` (the generalisation test). A package adds a layout the
way it adds a sensor kind: a :class:`SceneLayout` in one module, registered in the
``lfdpipe.scene_layouts`` entry-point group.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import NamedTuple

from lfdpipe.plugins import load_named, registered

__all__ = [
    "LaidOut", "SceneLayout", "LAYOUT_GROUP", "registered_layouts", "scene_layout", "lay_out",
]  # fmt: skip

#: Layouts shipped with lfdpipe: name -> ``module:attribute`` of its SceneLayout.
_BUILTIN_LAYOUTS = {"tunnel": "lfdpipe.tasks.tunnel.layout:TUNNEL"}
#: The entry-point group a package adds its own layouts through.
LAYOUT_GROUP = "lfdpipe.scene_layouts"


class LaidOut(NamedTuple):
    """A world as ``[scene]`` lists it (m, world frame; yaw in degrees)."""

    walls: tuple[tuple[float, float, float, float], ...]
    boxes: tuple[tuple[float, float, float, float], ...]
    starts: tuple[tuple[float, float, float], ...]
    waypoints: tuple[tuple[float, float, float], ...]


@dataclass(frozen=True)
class SceneLayout:
    """A named layout: its parameters with their defaults, and how it builds a world.

    ``build(params)`` receives every parameter (the defaults overlaid by the config's)
    and returns the world; it raises ValueError naming a parameter whose value makes no
    world (a drift narrower than the robot, say).
    """

    name: str
    params: Mapping[str, float]
    build: Callable[[Mapping[str, float]], LaidOut]


def registered_layouts() -> dict[str, str]:
    """Return every layout's name and the ``module:attribute`` it loads from."""
    return registered(_BUILTIN_LAYOUTS, LAYOUT_GROUP)


@functools.cache
def scene_layout(name: str) -> SceneLayout:
    """Return the registered layout ``name`` (ValueError listing the known ones)."""
    return load_named(name, registered_layouts(), "layout", "scene layout", SceneLayout)


def lay_out(name: str, given: Mapping[str, float]) -> LaidOut:
    """Build layout ``name`` with the parameters ``given`` over its defaults.

    Raises
    ------
    ValueError
        For an unknown layout, a parameter it does not have (listing those it has), or
        values that make no world.
    """
    layout = scene_layout(name)
    unknown = sorted(set(given) - set(layout.params))
    if unknown:
        raise ValueError(
            f"layout {name!r} has no parameter {unknown[0]!r} ({', '.join(layout.params)})"
        )
    return layout.build({**layout.params, **given})
