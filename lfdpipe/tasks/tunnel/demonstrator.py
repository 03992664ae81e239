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
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from lfdpipe.errors import InputError
from lfdpipe.sections import NONNEG, NONNEG_RANGE, POS, POS_RANGE
from lfdpipe.tasks.reactive.config import (
    Act,
    Array,
    Demonstrator,
    DemoRecord,
    OperatorBase,
    Pose,
    ReactiveConfig,
)
from lfdpipe.tasks.reactive.layouts import scene_layout

if TYPE_CHECKING:
    from lfdpipe.sim.tunnel_params import TunnelOperator, TunnelScene

__all__ = ["ROUTE_OPERATOR", "TunnelRouteOperator", "RouteDriving"]


@dataclass(frozen=True)
class TunnelRouteOperator(OperatorBase):
    """The tunnel's teleoperator: the route's speeds, cues and lane keeping.

    It drives forward at ``forward_speed_mps`` and turns in place at ``turn_rate_dps``
    (both scaled per demonstration by U(1 -/+ ``speed_jitter``)), stops or turns when
    the end wall is ``stop_distance_m`` away, waits ``stop_duration_s`` before the muck
    pile, releases a turn with a heading error of ``turn_error_deg`` (std) and steers
    back to the centre line (``steer_*``). ``robot_size_m``: the P3-DX's body (length,
    width, height), which it judges gaps by and, in its own simulator, drives.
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
    robot_size_m: tuple[float, float, float] = field(default=(0.455, 0.381, 0.237), metadata=POS)

    def drive_speeds(self) -> dict[str, float]:
        """Return its forward speed at the top of its jitter, for the config's check."""
        return {"forward_speed_mps": self.forward_speed_mps * (1.0 + self.speed_jitter)}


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


def tunnel_params(cfg: ReactiveConfig) -> tuple[TunnelScene, TunnelOperator]:
    """Return the tunnel simulation's parameters of a reactive config of the tunnel.

    The drifts from the layout's parameters, the sonar ring from ``[sensor]`` (headings,
    transducer positions, range) and ``[scene]`` (cone, ring-down, noise, dropouts, rate),
    the teleoperator from ``[operator]``; commands and poses at the scan rate.
    """
    from lfdpipe.sim.tunnel_params import TunnelOperator, TunnelScene

    op, sc, sen = _operator(cfg), cfg.scene, cfg.sensor
    p = {**scene_layout("tunnel").params, **sc.layout_params}
    scene = TunnelScene(
        main_length_m=p["main_length_m"], branch_length_m=p["branch_length_m"],
        stub_length_m=p["stub_length_m"], width_m=p["width_m"],
        muck_pile_depth_m=p["muck_pile_depth_m"], start_offset_m=p["start_offset_m"],
        robot_size_m=op.robot_size_m, sonar_angles_deg=sen.headings_deg,
        sonar_x_m=tuple(x for x, _ in sen.positions_m),
        sonar_y_m=tuple(y for _, y in sen.positions_m), sonar_beam_deg=sc.beam_cone_deg,
        sonar_max_range_m=sen.max_range_m, sonar_min_range_m=sc.min_range_m,
        sonar_noise_m=sc.range_noise_m, sonar_noise_rel=sc.range_noise_rel,
        sonar_dropout=sc.dropout, sonar_rate_hz=sc.scan_rate_hz, pose_rate_hz=sc.scan_rate_hz,
    )  # fmt: skip
    tele = TunnelOperator(
        forward_speed_mps=op.forward_speed_mps, turn_rate_dps=op.turn_rate_dps,
        speed_jitter=op.speed_jitter, reaction_delay_s=op.reaction_delay_s,
        stop_distance_m=op.stop_distance_m, stop_duration_s=op.stop_duration_s,
        turn_error_deg=op.turn_error_deg, steer_gain=op.steer_gain,
        steer_deadband_m=op.steer_deadband_m, steer_rate_dps=op.steer_rate_dps,
        start_heading_error_deg=op.start_jitter_deg, wheel_slip=op.wheel_slip,
        cmd_rate_hz=sc.scan_rate_hz, stamp_jitter_s=op.stamp_jitter_s,
    )  # fmt: skip
    return scene, tele


class RouteDriving:
    """One run of the route operator: it follows the route from the robot's true pose."""

    def __init__(self, cfg: ReactiveConfig, rng: np.random.Generator) -> None:
        from lfdpipe.sim.teleop_tunnel import Supervisor

        self.sup = Supervisor(*tunnel_params(cfg), rng)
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
    op = _operator(cfg)
    starts = cfg.scene.geometry.starts
    x, y, yaw = starts[index % len(starts)]
    if op.start_jitter_m > 0:
        x, y = x + rng.normal(0.0, op.start_jitter_m), y + rng.normal(0.0, op.start_jitter_m)
    yaw_rad = math.radians(yaw + float(rng.normal(0.0, op.start_jitter_deg)))
    return (float(x), float(y), yaw_rad), RouteDriving(cfg, rng)


def _record(cfg: ReactiveConfig, seed: int, index: int, path: Path) -> DemoRecord:
    """One loop of the route in the tunnel's own simulator, as the seed's logs were made.

    The teleoperator drives the P3-DX at 100 Hz within its acceleration limits in the
    PyBullet tunnel of :mod:`lfdpipe.sim.tunnel` from the layout's start (its heading
    error drawn), logged as ROSARIA topics
    (:func:`lfdpipe.sim.teleop_tunnel.record_tunnel_demo`).
    """
    from lfdpipe.sim.teleop_tunnel import record_tunnel_demo

    scene, tele = tunnel_params(cfg)
    st = record_tunnel_demo(scene, tele, seed, path, loop_index=index)
    detail = {"actions": st.actions, "min_clearance_m": round(st.min_clearance_m, 4)}
    return DemoRecord(st.duration_s, st.messages, st.collisions, detail)


#: The tunnel's teleoperator.
ROUTE_OPERATOR = Demonstrator(
    "tunnel_route", TunnelRouteOperator, _begin,
    "the tunnel's teleoperator: the inspection route from the true pose, with reaction delays",
    _record,
)  # fmt: skip
