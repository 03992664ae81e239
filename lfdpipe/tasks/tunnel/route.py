"""The tunnel's teleoperator: a human at the keyboard driving the paper's inspection route.

The route is the paper's Fig. 5: (1) forward, (2) turn left 90 deg at the junction,
(3) forward, (4) stop before the muck pile for a while, (5) U-turn (right, 180 deg),
(6) forward, (7) turn right 90 deg, (8) forward, (9) U-turn at the start.

Operator model (its ``[operator]`` keys: :class:`TunnelRouteOperator`):

- Keyboard-style commands at every scan: forward at ``forward_speed_mps`` with 0 deg/s,
  turns at ``turn_rate_dps`` with 0 m/s (the paper's values), scaled per demonstration
  by a factor ~ U(1 -/+ ``speed_jitter``).
- Cues are judged from the true pose (the operator watches the robot's video): the
  junction centre, the gap to the muck pile or start wall (``stop_distance_m``). The
  operator anticipates the robot's braking distance, then acts after a reaction delay
  ~ U(``reaction_delay_s``); a turn is released with a heading error ~ N(0,
  ``turn_error_deg``), corrected later while driving.
- Lane keeping while driving forward: small steering corrections (at most
  ``steer_rate_dps``) towards the drift's centre line whenever the offset exceeds
  ``steer_deadband_m`` or the heading is off by more than 2 deg.

The robot, its sonar ring and the logs are the reactive family's (``lfd synth``:
:func:`lfdpipe.tasks.reactive.synth.record_reactive_demo`); the drifts' sizes are the
``tunnel`` layout's parameters.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from lfdpipe.sections import NONNEG, NONNEG_RANGE, POS, POS_RANGE
from lfdpipe.tasks.reactive.config import OperatorBase

__all__ = ["ROUTE", "RouteOperator", "TunnelRouteOperator", "heading_of_drift"]

#: (action index, action name, drift for forward / signed turn angle in deg)
ROUTE: tuple[tuple[int, str, str | float], ...] = (
    (1, "forward", "main_out"),
    (2, "turn_left", 90.0),
    (3, "forward", "branch_out"),
    (4, "stop", 0.0),
    (5, "u_turn", -180.0),
    (6, "forward", "branch_in"),
    (7, "turn_right", -90.0),
    (8, "forward", "main_in"),
    (9, "u_turn", -180.0),
)


@dataclass(frozen=True)
class TunnelRouteOperator(OperatorBase):
    """The tunnel's teleoperator: the route's speeds, cues and lane keeping.

    It drives forward at ``forward_speed_mps`` and turns in place at ``turn_rate_dps``
    (both scaled per demonstration by U(1 -/+ ``speed_jitter``)), stops or turns when
    the end wall is ``stop_distance_m`` away, waits ``stop_duration_s`` before the muck
    pile, releases a turn with a heading error of ``turn_error_deg`` (std) and steers
    back to the centre line (``steer_*``). ``robot_size_m``: the P3-DX's body (length,
    width, height), which it judges gaps by.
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


def heading_of_drift(name: str) -> float:
    """Heading (rad) of travel along a drift: ``main_out``, ``branch_out``, ..."""
    return {
        "main_out": 0.0,
        "branch_out": math.pi / 2,
        "branch_in": -math.pi / 2,
        "main_in": math.pi,
    }[name]


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class RouteOperator:
    """The human at the keyboard: a state machine over the route's nine actions.

    ``tunnel``: the layout's parameters (``main_length_m``, ``branch_length_m``);
    ``brake_mps2``: the deceleration the operator expects of the robot (it anticipates
    the braking distance). Its random draws come from ``rng``: the speed factor and the
    stop gap now, each action's aim, stop time and turn error as it begins.
    """

    def __init__(
        self, tunnel: Mapping[str, float], op: TunnelRouteOperator, brake_mps2: float,
        rng: np.random.Generator,
    ) -> None:  # fmt: skip
        self.tunnel, self.op, self.rng, self.brake_mps2 = tunnel, op, rng, brake_mps2
        self.speed_factor = 1.0 + rng.uniform(-op.speed_jitter, op.speed_jitter)
        self.v = op.forward_speed_mps * self.speed_factor
        self.w = math.radians(op.turn_rate_dps) * self.speed_factor
        self.stop_gap = rng.uniform(*op.stop_distance_m)
        self.phase = 0
        self.phase_start_t = 0.0
        self.phase_start_yaw = 0.0
        self.switch_at: float | None = None
        self.done_at: float | None = None
        self.turn_release = 0.0
        self.started = False

    @property
    def action(self) -> str:
        """The action it is doing (or, watching, would be doing)."""
        return ROUTE[min(self.phase, len(ROUTE) - 1)][1]

    @property
    def done(self) -> bool:
        """Whether the route is finished."""
        return self.done_at is not None

    def _delay(self) -> float:
        return float(self.rng.uniform(*self.op.reaction_delay_s))

    def _cue(self, t: float, x: float, y: float, yaw: float) -> bool:
        """Whether the operator perceives that the current action should end."""
        p = self.tunnel
        _, kind, arg = ROUTE[self.phase]
        half_len = self.op.robot_size_m[0] / 2
        brake = self.v**2 / (2 * self.brake_mps2) + self.v * float(
            np.mean(self.op.reaction_delay_s)
        )
        if kind == "forward":
            drift = str(arg)
            if drift == "main_out":
                return x >= p["main_length_m"] - brake + self._aim_error
            if drift == "branch_out":
                return p["branch_length_m"] - (y + half_len) <= self.stop_gap + brake
            if drift == "branch_in":
                return y <= brake + self._aim_error
            return x - half_len <= self.stop_gap + brake
        if kind == "stop":
            return t - self.phase_start_t >= self._stop_for
        # ``yaw`` is unwrapped here, so a U-turn's 180 deg is measured without wrapping
        turned = abs(yaw - self.phase_start_yaw)
        return turned >= math.radians(abs(float(arg))) - self.turn_release

    def _enter(self, t: float, yaw: float) -> None:
        self.phase_start_t = t
        self.phase_start_yaw = yaw
        self._aim_error = float(self.rng.normal(0.0, 0.2))
        self._stop_for = float(self.rng.uniform(*self.op.stop_duration_s))
        # release the key early by the angle the robot turns during the reaction delay,
        # with the operator's heading error on top
        err = math.radians(float(self.rng.normal(0.0, self.op.turn_error_deg)))
        self.turn_release = self.w * float(np.mean(self.op.reaction_delay_s)) + err

    def command(self, t: float, x: float, y: float, yaw: float) -> tuple[float, float]:
        """Return (lsp, asp) in m/s and rad/s from the true pose (``yaw`` unwrapped)."""
        if not self.started:
            self._enter(t, yaw)
            self.started = True
        if self.done_at is not None:
            return 0.0, 0.0
        if self.switch_at is None and self._cue(t, x, y, yaw):
            self.switch_at = t + self._delay()
        if self.switch_at is not None and t >= self.switch_at:
            self.switch_at = None
            self.phase += 1
            if self.phase >= len(ROUTE):
                self.done_at = t
                self.phase = len(ROUTE) - 1
                return 0.0, 0.0
            self._enter(t, yaw)
        _, kind, arg = ROUTE[self.phase]
        if kind == "forward":
            return self.v, self._steer(str(arg), x, y, yaw)
        if kind == "stop":
            return 0.0, 0.0
        return 0.0, math.copysign(self.w, float(arg))

    def _steer(self, drift: str, x: float, y: float, yaw: float) -> float:
        h = heading_of_drift(drift)
        cx = 0.0 if drift.startswith("main") else self.tunnel["main_length_m"]
        e = (x - cx) * -math.sin(h) + y * math.cos(h)
        psi = _wrap(yaw - h)  # yaw may be unwrapped
        desired = -math.atan2(e, 3.0)
        err = desired - psi
        if abs(e) < self.op.steer_deadband_m and abs(psi) < math.radians(2.0):
            return 0.0
        lim = math.radians(self.op.steer_rate_dps)
        return max(-lim, min(lim, self.op.steer_gain * err))
