"""The reactive family's own simulated demonstrator: a wall follower with a reaction delay.

A demonstrator (:class:`~lfdpipe.tasks.reactive.config.Demonstrator`, ``[operator]
kind``) is what ``lfd synth`` records demonstrations with and what ``lfd improve``'s
simulated supervisor watches and corrects with: one object for both. The wall follower
(``kind = "wall_follower"``, keys :class:`~lfdpipe.tasks.reactive.config.ReactiveOperator`)
judges the scan it saw ``reaction_delay_s`` ago - the nearest echo within ``front_deg``
of straight ahead and the nearest within 10 deg of its ``side`` - and picks one of four
actions: turn away from the wall when the front is closer than ``turn_front_m``; else
veer towards the wall or away from it when more than ``band_m`` off
``wall_distance_m``; else keep going. Each action drives its ``[actions.commands]``
entry. Its ``truth`` is what the same rule picks from the true, undelayed scan.
"""

from __future__ import annotations

import math

import numpy as np

from lfdpipe.errors import InputError
from lfdpipe.tasks.reactive.config import (
    Act,
    Array,
    Demonstrator,
    Pose,
    ReactiveConfig,
    ReactiveOperator,
)

__all__ = ["WALL_FOLLOWER", "WallFollowing"]


class _Rule:
    """The wall follower's choice from one scan (ranges in m, NaN = no echo)."""

    def __init__(self, cfg: ReactiveConfig, op: ReactiveOperator) -> None:
        headings_deg = np.asarray(cfg.sensor.headings, dtype=np.float64)
        self.op = op
        side = -90.0 if op.side == "right" else 90.0
        self.front = np.abs(headings_deg) <= op.front_deg
        self.side = np.abs(headings_deg - side) <= 10.0
        if not self.front.any() or not self.side.any():
            raise InputError("[operator] the sensor has no beam ahead or to the side")
        self.max_range = cfg.sensor.max_range_m

    def __call__(self, r: Array) -> str:
        full = np.where(np.isnan(r), self.max_range, r)
        front, side = float(full[self.front].min()), float(full[self.side].min())
        keep, toward, away, turn = self.op.actions
        if front < self.op.turn_front_m:
            return turn
        if side > self.op.wall_distance_m + self.op.band_m:
            return toward
        if side < self.op.wall_distance_m - self.op.band_m:
            return away
        return keep


class WallFollowing:
    """One run of the wall follower: it judges each scan ``delay`` scans after it came."""

    def __init__(self, cfg: ReactiveConfig, op: ReactiveOperator, delay: int) -> None:
        missing = [a for a in op.actions if a not in cfg.actions.commands]
        if missing:
            raise InputError(f"[operator] action {missing[0]!r} has no [actions.commands] entry")
        self.rule = _Rule(cfg, op)
        self.commands = cfg.actions.commands
        self.delay = delay
        self.seen: list[Array] = []

    def act(self, t: float, x: float, y: float, yaw: float, true: Array, seen: Array) -> Act:
        """Return the action of the scan seen ``delay`` scans ago, and its command."""
        self.seen.append(seen)
        del self.seen[: -(self.delay + 1)]
        action = self.rule(self.seen[0])
        lin, ang_deg = self.commands[action]
        return Act(action, lin, math.radians(ang_deg), self.rule(true))

    @property
    def done(self) -> bool:
        """Never: the scene's waypoints end a lap."""
        return False


def _begin(cfg: ReactiveConfig, rng: np.random.Generator, index: int) -> tuple[Pose, WallFollowing]:
    """Start pose ``index`` with the jitter, then the reaction delay, drawn in that order."""
    op = cfg.operator
    if not isinstance(op, ReactiveOperator):  # pragma: no cover - the loader builds its class
        raise TypeError(f"[operator] is {type(op).__name__}, not the wall follower's keys")
    x0, y0, yaw0 = cfg.scene.geometry.starts[index % len(cfg.scene.geometry.starts)]
    pose = (
        x0 + rng.normal(0, op.start_jitter_m),
        y0 + rng.normal(0, op.start_jitter_m),
        math.radians(yaw0 + rng.normal(0, op.start_jitter_deg)),
    )
    delay = int(round(rng.uniform(*op.reaction_delay_s) * cfg.scene.scan_rate_hz))
    return pose, WallFollowing(cfg, op, delay)


#: The family's own demonstrator.
WALL_FOLLOWER = Demonstrator(
    "wall_follower", ReactiveOperator, _begin,
    "follows one wall at a distance with four actions, after a reaction delay",
)  # fmt: skip
