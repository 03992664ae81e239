"""A robot description (URDF) read as text: its links, movable joints and their limits.

The frame-skill family checks ``[robot]`` at load - before any stage runs - against the
file itself: that it is a URDF, that the tool link exists, that ``home_joints`` has one
value per movable joint and each lies within its joint's limits. Reading the XML takes
milliseconds where loading the robot into PyBullet (meshes and all) takes a third of
a second, so the check costs nothing at every ``lfd`` command.

The movable joints come in PyBullet's order - the links numbered depth first from the
root, each link's children in the order of their joints in the file - so index ``i``
of :attr:`Urdf.joints` is the ``i``-th movable joint :class:`lfdpipe.sim.arm.Arm`
drives (``tests/io/test_urdf.py`` compares the two on the URDFs of ``pybullet_data``).
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from lfdpipe.errors import InputError

__all__ = ["Urdf", "UrdfJoint", "read_urdf", "resolve_urdf"]

#: URDF joint types PyBullet moves, and its name for each.
_MOVABLE = {"revolute": "revolute", "continuous": "revolute", "prismatic": "prismatic"}
_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?")


@dataclass(frozen=True)
class UrdfJoint:
    """One movable joint: its name, kind (revolute or prismatic) and limits (rad or m).

    A joint without limits, or whose limits are not an interval, has the limits (-inf,
    inf); as in PyBullet, a continuous joint's limits hold when it states them.
    """

    name: str
    kind: str
    lower: float
    upper: float

    @property
    def unit(self) -> str:
        """``rad`` or ``m``."""
        return "rad" if self.kind == "revolute" else "m"


@dataclass(frozen=True)
class Urdf:
    """What a URDF holds that a config can be checked against."""

    path: Path
    name: str
    links: tuple[str, ...]
    joints: tuple[UrdfJoint, ...]


def resolve_urdf(urdf: str, base: Path) -> Path:
    """Return the URDF file: ``urdf`` relative to ``base``, else one in ``pybullet_data``.

    Raises
    ------
    InputError
        When neither exists.
    """
    import pybullet_data

    for cand in (base / urdf, Path(pybullet_data.getDataPath()) / urdf):
        if cand.is_file():
            return cand
    raise InputError(
        f"[robot] urdf {urdf!r}: no such file (relative to {base}, or in pybullet_data)"
    )


def _number(text: str) -> float:
    """Return the number a URDF attribute starts with, as PyBullet reads it (``-1.57.``)."""
    m = _NUMBER.match(text.strip())
    return float(m.group(0)) if m else 0.0


def _limits(joint: ET.Element, kind: str) -> tuple[float, float]:
    lim = joint.find("limit")
    if lim is None:
        return -math.inf, math.inf
    lo, hi = _number(lim.get("lower", "0")), _number(lim.get("upper", "0"))
    return (lo, hi) if lo < hi else (-math.inf, math.inf)


def read_urdf(path: Path) -> Urdf:
    """Read a URDF's links and movable joints (in PyBullet's order).

    Raises
    ------
    InputError
        When the file cannot be read, is not XML, has no ``<robot>`` root, or its joints
        do not form one tree (a joint without parent or child, a link with two parents).
    """
    try:
        # blanks before the XML declaration and NULs after the root are common in URDFs
        # written by exporters; PyBullet reads them, and so do we
        text = path.read_bytes().strip(b" \t\r\n\x00")
    except OSError as exc:
        raise InputError(f"{path}: cannot read the URDF ({exc.strerror})") from None
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise InputError(f"{path}: not a URDF (not XML: {exc})") from None
    if root.tag != "robot":
        raise InputError(f"{path}: not a URDF (the root element is <{root.tag}>, not <robot>)")
    children: dict[str, list[tuple[str, ET.Element]]] = {}
    parent_of: dict[str, str] = {}
    for joint in root.findall("joint"):
        parent, child = joint.find("parent"), joint.find("child")
        name = joint.get("name", "?")
        if parent is None or child is None or not parent.get("link") or not child.get("link"):
            raise InputError(f"{path}: joint {name!r} needs <parent link=...> and <child link=...>")
        p, c = str(parent.get("link")), str(child.get("link"))
        if c in parent_of:
            raise InputError(f"{path}: link {c!r} is the child of two joints (not a tree)")
        parent_of[c] = p
        children.setdefault(p, []).append((c, joint))
    names = [str(link.get("name")) for link in root.findall("link")]
    roots = [n for n in names if n not in parent_of]
    if len(roots) != 1:
        raise InputError(f"{path}: expected one root link, found {len(roots)} ({roots[:3]})")
    links: list[str] = []
    joints: list[UrdfJoint] = []
    stack = list(reversed(children.get(roots[0], [])))
    while stack:  # depth first, children in file order (PyBullet's link numbering)
        link, joint = stack.pop()
        stack.extend(reversed(children.get(link, [])))
        links.append(link)
        kind = str(joint.get("type", ""))
        if kind in _MOVABLE:
            lo, hi = _limits(joint, kind)
            joints.append(UrdfJoint(str(joint.get("name")), _MOVABLE[kind], lo, hi))
    return Urdf(path, str(root.get("name", path.stem)), tuple(links), tuple(joints))
