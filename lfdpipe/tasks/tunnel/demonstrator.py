"""The tunnel's teleoperator as a demonstrator of the reactive family (``kind = "tunnel_route"``).

The human of :mod:`lfdpipe.sim.teleop_tunnel` - the paper's route (forward, turn left
at the junction, forward, stop before the muck pile, U-turn, forward, turn right,
forward, U-turn), cues judged from the robot's true pose with a reaction delay, lane
keeping while driving forward - driving or watching a robot in a ``[scene] layout =
"tunnel"`` world: ``lfd synth`` records with it and ``lfd improve``'s supervisor
corrects with it. Its keys are the tunnel's ``[operator]`` keys; the tunnel's sizes are
the layout's parameters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from lfdpipe.sections import NONNEG, NONNEG_RANGE, POS, POS_RANGE
from lfdpipe.tasks.reactive.config import (
    Act,
    Array,
    Demonstrator,
    OperatorBase,
    Pose,
    ReactiveConfig,
)
from lfdpipe.tasks.reactive.layouts import scene_layout

__all__ = ["ROUTE_OPERATOR", "TunnelRouteOperator", "RouteDriving"]


@dataclass(frozen=True)
class TunnelRouteOperator(OperatorBase):
    """The tunnel's teleoperator: the route's speeds, cues and lane keeping.

    It drives forward at ``forward_speed_mps`` and turns in place at ``turn_rate_dps``
    (both scaled per demonstration by U(1 -/+ ``speed_jitter``)), stops or turns when
    the end wall is ``stop_distance_m`` away, waits ``stop_duration_s`` before the muck
    pile, releases a turn with a heading error of ``turn_error_deg`` (std) and steers
    back to the centre line (``steer_*``). ``robot_length_m``: the body it judges gaps by.
    """

    kind: str = "tunnel_route"
    reaction_delay_s: tuple[float, float] = field(default=(0.2, 0.8), metadata=NONNEG_RANGE)
    start_jitter_m: float = field(default=0.0, metadata={"ge": 0.0, "le": 10.0})
    start_jitter_deg: float = field(default=2.0, metadata={"ge": 0.0, "le": 180.0})
    forward_speed_mps: float = field(default=1.5, metadata=POS)
    turn_rate_dps: float = field(default=7.0, metadata={"gt": 0.0, "le": 360.0})
    speed_jitter: float = field(default=0.05, metadata={"ge": 0.0, "le": 0.5})
    stop_distance_m: tuple[float, float] = field(default=(1.3, 1.7), metadata=POS_RANGE)
    stop_duration_s: tuple[float, float] = field(
        default=(9.5, 10.5), metadata={"gt": 0.0, "le": 600.0, "ordered": True}
    )
    turn_error_deg: float = field(default=3.0, metadata=NONNEG)
    steer_gain: float = field(default=0.6, metadata=NONNEG)
    steer_deadband_m: float = field(default=0.25, metadata=NONNEG)
    steer_rate_dps: float = field(default=2.0, metadata=NONNEG)
    robot_length_m: float = field(default=0.455, metadata=POS)


class RouteDriving:
    """One run of the route operator: it follows the route from the robot's true pose."""

    def __init__(self, cfg: ReactiveConfig, op: TunnelRouteOperator, rng: np.random.Generator):
        from lfdpipe.sim.teleop_tunnel import Supervisor
        from lfdpipe.sim.tunnel_params import TunnelOperator, TunnelScene

        sc = cfg.scene
        if sc.layout != "tunnel":
            raise ValueError(
                f"the tunnel's route operator drives a tunnel layout, not {sc.layout!r}"
            )
        p = {**scene_layout("tunnel").params, **sc.layout_params}
        scene = TunnelScene(
            main_length_m=p["main_length_m"], branch_length_m=p["branch_length_m"],
            stub_length_m=p["stub_length_m"], width_m=p["width_m"],
            muck_pile_depth_m=p["muck_pile_depth_m"], start_offset_m=p["start_offset_m"],
            robot_size_m=(op.robot_length_m, 0.381, 0.237),
        )  # fmt: skip
        tele = TunnelOperator(
            forward_speed_mps=op.forward_speed_mps, turn_rate_dps=op.turn_rate_dps,
            speed_jitter=op.speed_jitter, reaction_delay_s=op.reaction_delay_s,
            stop_distance_m=op.stop_distance_m, stop_duration_s=op.stop_duration_s,
            turn_error_deg=op.turn_error_deg, steer_gain=op.steer_gain,
            steer_deadband_m=op.steer_deadband_m, steer_rate_dps=op.steer_rate_dps,
        )  # fmt: skip
        self.sup = Supervisor(scene, tele, rng)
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
        return Act(self.sup.action_name, lin, ang)

    @property
    def done(self) -> bool:
        """Whether it has driven the whole route."""
        return self.sup.done


def _begin(cfg: ReactiveConfig, rng: np.random.Generator, index: int) -> tuple[Pose, RouteDriving]:
    """Start ``index`` with its heading error (and position jitter, if any), then the run."""
    op = cfg.operator
    if not isinstance(op, TunnelRouteOperator):  # pragma: no cover - the loader builds it
        raise TypeError(f"[operator] is {type(op).__name__}, not the route operator's keys")
    starts = cfg.scene.geometry.starts
    x, y, yaw = starts[index % len(starts)]
    if op.start_jitter_m > 0:
        x, y = x + rng.normal(0.0, op.start_jitter_m), y + rng.normal(0.0, op.start_jitter_m)
    yaw_rad = math.radians(yaw + float(rng.normal(0.0, op.start_jitter_deg)))
    return (float(x), float(y), yaw_rad), RouteDriving(cfg, op, rng)


#: The tunnel's teleoperator.
ROUTE_OPERATOR = Demonstrator(
    "tunnel_route", TunnelRouteOperator, _begin,
    "the tunnel's teleoperator: the inspection route from the true pose, with reaction delays",
)  # fmt: skip
