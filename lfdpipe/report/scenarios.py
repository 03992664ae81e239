"""One summary of scenario records for every task: per kind, mode and ablation.

A scenario record (:class:`ScenarioRecord`: one run of ``lfd reproduce``, an entry of
``metrics.json``'s ``scenarios``) holds at least ``name, kind ("training" |
"generalisation"), mode ("autonomous" | "manual"), success, collisions,
deviation_warnings, time_s`` and, for an ablation run, ``ablation``; a task's records
add their own keys. :func:`summarise` groups them - kind first, then mode, the
run without ablation before the ablations - counts scenes, successes (and their rate)
and collisions, and adds what the task's ``extra`` computes from each group.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NotRequired, TypedDict, TypeVar

__all__ = ["summarise", "ScenarioRecord", "GroupCounts", "first_deviation"]


class ScenarioRecord(TypedDict):
    """What every task's scenario record holds (DESIGN.md, ``metrics.json``)."""

    name: str
    kind: str
    mode: str
    success: bool
    collisions: int
    deviation_warnings: int
    time_s: dict[str, float]
    ablation: NotRequired[str]


class GroupCounts(TypedDict):
    """What every group of :func:`summarise` counts; a task's group adds its means."""

    scenes: int
    successes: int
    success_rate: float
    collisions: int


R = TypeVar("R", bound=ScenarioRecord)
G = TypeVar("G", bound=GroupCounts)

_KINDS = ("training", "generalisation")
_MODES = ("autonomous", "manual")


def summarise(records: Sequence[R], group: Callable[[GroupCounts, list[R]], G]) -> dict[str, G]:
    """Return ``{"<kind>_<mode>[_<ablation>]": {scenes, success_rate, collisions, ...}}``.

    Parameters
    ----------
    records : list of dict
        The scenario records.
    group : callable
        ``group(counts, records)`` returns one group's entry: the common counts, then the
        task's own means of the group's records.
    """
    out: dict[str, G] = {}
    for kind in _KINDS:
        for mode in _MODES:
            rs_mode = [r for r in records if r["kind"] == kind and r["mode"] == mode]
            ablations = sorted({str(r["ablation"]) for r in rs_mode if r.get("ablation")})
            for abl in [None, *ablations]:
                rs = [r for r in rs_mode if r.get("ablation") == abl]
                if not rs:
                    continue
                key = f"{kind}_{mode}" + (f"_{abl}" if abl else "")
                counts: GroupCounts = {
                    "scenes": len(rs),
                    "successes": sum(bool(r["success"]) for r in rs),
                    "success_rate": round(sum(r["success"] for r in rs) / len(rs), 3),
                    "collisions": sum(r["collisions"] for r in rs),
                }
                out[key] = group(counts, rs)
    return out


def first_deviation(actions: list[str], expected: list[str]) -> str | None:
    """Where an executed action sequence first leaves the route (``None``: it does not)."""
    for i, (a, b) in enumerate(zip(actions, expected, strict=False)):
        if a != b:
            return f"action {i + 1}: expected {b}, got {a}"
    if len(actions) < len(expected):
        return f"missing actions from {len(actions) + 1}: {', '.join(expected[len(actions) :])}"
    if len(actions) > len(expected):
        return f"extra actions from {len(expected) + 1}: {', '.join(actions[len(expected) :])}"
    return None
