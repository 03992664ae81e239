"""The tunnel's teleoperator as a demonstrator of the reactive family (``kind = "tunnel_route"``).

The human of :mod:`lfdpipe.tasks.tunnel.route` - the paper's route (forward, turn left
at the junction, forward, stop before the muck pile, U-turn, forward, turn right,
forward, U-turn), cues judged from the robot's true pose with a reaction delay, lane
keeping while driving forward - driving or watching a robot in a ``[scene] layout =
"tunnel"`` world: ``lfd synth`` records with it in the family's simulator and
``lfd improve``'s supervisor corrects with it. Its keys are the tunnel's ``[operator]``
keys; the tunnel's sizes are the layout's parameters. A recording ends where its route
does, after the last U-turn (``drives_route``), not where the lap closes.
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
)
from lfdpipe.tasks.reactive.layouts import scene_layout
from lfdpipe.tasks.reactive.synth import robot_at
from lfdpipe.tasks.tunnel.route import RouteOperator, TunnelRouteOperator

__all__ = ["ROUTE_OPERATOR", "TunnelRouteOperator", "RouteDriving"]


def _operator(cfg: ReactiveConfig) -> TunnelRouteOperator:
    op = cfg.operator
    if not isinstance(op, TunnelRouteOperator):  # pragma: no cover - the loader builds it
        raise TypeError(f"[operator] is {type(op).__name__}, not the route operator's keys")
    if cfg.scene.layout != "tunnel":
        raise InputError(
            '[operator] kind "tunnel_route" drives a scene.layout "tunnel", not '
            f"{cfg.scene.layout!r}"
        )
    return op


class RouteDriving:
    """One run of the route operator: it follows the route from the robot's true pose.

    It expects the robot to brake as the family's base does (``[scene] accel_mps2``, or
    its first-order lag).
    """

    def __init__(self, cfg: ReactiveConfig, rng: np.random.Generator) -> None:
        op = _operator(cfg)
        tunnel = {**scene_layout("tunnel").params, **cfg.scene.layout_params}
        base = robot_at(cfg, 0.0, 0.0, 0.0)
        base.v = op.forward_speed_mps
        self.sup = RouteOperator(tunnel, op, base.brake_mps2(), rng)
        self.yaw: float | None = None
        self.yaw_total = 0.0

    def act(self, t: float, x: float, y: float, yaw: float, true: Array, seen: Array) -> Act:
        """Return the route action it is on and its command, from the true pose."""
        if self.yaw is None:
            self.yaw_total = yaw
        else:  # the heading unwrapped: a U-turn's 180 deg is measured without wrapping
            self.yaw_total += (yaw - self.yaw + math.pi) % (2 * math.pi) - math.pi
        self.yaw = yaw
        lin, ang = self.sup.command(t, x, y, self.yaw_total)
        return Act(self.sup.action, lin, ang)

    @property
    def done(self) -> bool:
        """Whether it has driven the whole route."""
        return self.sup.done


def _begin(cfg: ReactiveConfig, rng: np.random.Generator, index: int) -> tuple[Pose, RouteDriving]:
    """Start ``index`` with its heading error (and position jitter, if any), then the run."""
    op = _operator(cfg)
    starts = cfg.scene.geometry.starts
    x, y, yaw = starts[index % len(starts)]
    if op.start_jitter_m > 0:
        x, y = x + rng.normal(0.0, op.start_jitter_m), y + rng.normal(0.0, op.start_jitter_m)
    yaw_rad = math.radians(yaw + float(rng.normal(0.0, op.start_jitter_deg)))
    return (float(x), float(y), yaw_rad), RouteDriving(cfg, rng)


#: The tunnel's teleoperator.
ROUTE_OPERATOR = Demonstrator(
    "tunnel_route", TunnelRouteOperator, _begin,
    "the tunnel's teleoperator: the inspection route from the true pose, with reaction delays",
    drives_route=True,
)  # fmt: skip
