"""A simulated human teleoperating the P3-DX around the tunnel route, logged as ROSARIA.

The route is the paper's Fig. 5: (1) forward, (2) turn left 90 deg at the junction,
(3) forward, (4) stop before the muck pile for a while, (5) U-turn (right, 180 deg),
(6) forward, (7) turn right 90 deg, (8) forward, (9) U-turn at the start.

Operator model (parameters in ``[operator]``):

- Keyboard-style commands at ``cmd_rate_hz``: forward at ``forward_speed_mps`` with 0
  deg/s, turns at ``turn_rate_dps`` with 0 m/s (the paper's values), scaled per
  demonstration by a factor ~ U(1 -/+ ``speed_jitter``).
- Cues are judged from the true pose (the operator watches the robot's video): the
  junction centre, the gap to the muck pile or start wall (``stop_distance_m``). The
  operator anticipates the robot's braking distance, then acts after a reaction delay
  ~ U(``reaction_delay_s``); a turn is released with a heading error ~ N(0,
  ``turn_error_deg``), corrected later while driving.
- Lane keeping while driving forward: small steering corrections (at most
  ``steer_rate_dps``) towards the drift's centre line whenever the offset exceeds
  ``steer_deadband_m`` or the heading is off by more than 2 deg.
- The robot follows commands with acceleration limits (1.5 m/s^2, 60 deg/s^2); wheel
  slip ~ N(0, ``wheel_slip``) per command makes the odometry drift from the true pose.
- Sonar with noise and dropouts (see :mod:`lfdpipe.sim.tunnel`); header stamps with
  jitter ~ N(0, ``stamp_jitter_s``); log time 1-4 ms after the stamp (transport).

Topics: ``/RosAria/sonar`` (sensor_msgs/msg/PointCloud), ``/RosAria/pose``
(nav_msgs/msg/Odometry), ``/RosAria/cmd_vel`` (geometry_msgs/msg/Twist), ``/tf``
(odom -> base_link), and ``/teleop/annotation`` (std_msgs/msg/String, JSON: the action
being performed and the true pose), the ground truth kept for scoring only.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lfdpipe.io.ros2write import Ros2McapWriter
from lfdpipe.sim._bullet import bullet_client
from lfdpipe.sim.rosout import StampedLog, stamp_msg
from lfdpipe.sim.tunnel import TunnelWorld, heading_of_drift
from lfdpipe.sim.tunnel_params import TunnelOperator, TunnelScene

__all__ = [
    "ROUTE",
    "Supervisor",
    "TunnelLog",
    "ACTION_NAMES",
    "TunnelDemoStats",
    "record_tunnel_demo",
    "EPOCH_NS",
    "stamp_msg",
]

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
ACTION_NAMES = ("forward", "turn_left", "stop", "turn_right", "u_turn")

#: Log time of the first demonstration: 2026-01-01T00:00:00Z.
EPOCH_NS = 1_767_225_600_000_000_000

_DT = 0.01  # kinematic integration step (s)
_ACC = 1.5  # m/s^2
_ANG_ACC = math.radians(60.0)  # rad/s^2


@dataclass
class TunnelDemoStats:
    """What one recorded demonstration contains (for tests and the dataset README)."""

    duration_s: float = 0.0
    messages: dict[str, int] = field(default_factory=dict)
    actions: list[int] = field(default_factory=list)
    min_clearance_m: float = math.inf
    collisions: int = 0


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class TunnelLog(StampedLog):
    """ROSARIA-style topics written to an MCAP log, with stamp jitter and transport delay.

    Used by the simulated teleoperation and by ``lfd improve``'s correction episodes, so
    both write the same topics and message layouts. ``rng`` draws the jitter and delay;
    ``t0_ns`` is the log time of t = 0.
    """

    def cmd(self, t: float, lsp: float, asp: float) -> None:
        """Write a /RosAria/cmd_vel Twist."""
        msg = {"linear": {"x": lsp}, "angular": {"z": asp}}
        self.emit("/RosAria/cmd_vel", "geometry_msgs/msg/Twist", msg, t)

    def note(self, t: float, note: dict[str, Any]) -> None:
        """Write a /teleop/annotation String (JSON)."""
        self.emit("/teleop/annotation", "std_msgs/msg/String", {"data": json.dumps(note)}, t)

    def sonar(self, t: float, scan: Any) -> None:
        """Write a /RosAria/sonar PointCloud (echo points in the robot frame)."""
        points = [
            {"x": float(a), "y": float(b), "z": 0.0}
            for a, b in zip(scan.x_m, scan.y_m, strict=True)
        ]
        msg = {"header": {"frame_id": "base_link"}, "points": points}
        self.emit("/RosAria/sonar", "sensor_msgs/msg/PointCloud", msg, t)

    def pose(self, t: float, x: float, y: float, yaw: float, v: float, w: float) -> None:
        """Write /RosAria/pose (Odometry) and the odom -> base_link /tf."""
        self.odometry("/RosAria/pose", t, x, y, yaw, v, w)


def _approach(v: float, target: float, rate: float) -> float:
    step = rate * _DT
    return v + max(-step, min(step, target - v))


class _Operator:
    """The human at the keyboard: a state machine over the route's nine actions."""

    def __init__(self, scene: TunnelScene, op: TunnelOperator, rng: np.random.Generator) -> None:
        self.scene, self.op, self.rng = scene, op, rng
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
        self.lsp = 0.0
        self.asp = 0.0

    @property
    def action(self) -> tuple[int, str]:
        idx, name, _ = ROUTE[min(self.phase, len(ROUTE) - 1)]
        return idx, name

    def _delay(self) -> float:
        return float(self.rng.uniform(*self.op.reaction_delay_s))

    def _cue(self, t: float, x: float, y: float, yaw: float) -> bool:
        """Whether the operator perceives that the current action should end."""
        sc = self.scene
        _, kind, arg = ROUTE[self.phase]
        half_len = sc.robot_size_m[0] / 2
        brake = self.v**2 / (2 * _ACC) + self.v * float(np.mean(self.op.reaction_delay_s))
        if kind == "forward":
            drift = str(arg)
            if drift == "main_out":
                return x >= sc.main_length_m - brake + self._aim_error
            if drift == "branch_out":
                return sc.branch_length_m - (y + half_len) <= self.stop_gap + brake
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

    def start(self, t: float, yaw: float) -> None:
        self._enter(t, yaw)

    def command(self, t: float, x: float, y: float, yaw: float) -> tuple[float, float]:
        """Return (lsp, asp) in m/s and rad/s for this command tick."""
        if self.done_at is not None:
            return 0.0, 0.0
        if self.switch_at is None and self._cue(t, x, y, yaw):
            # ``yaw`` is the unwrapped heading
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
        cx, cy = (0.0, 0.0) if drift.startswith("main") else (self.scene.main_length_m, 0.0)
        e = (x - cx) * -math.sin(h) + (y - cy) * math.cos(h)
        psi = _wrap(yaw - h)  # yaw may be unwrapped
        desired = -math.atan2(e, 3.0)
        err = desired - psi
        if abs(e) < self.op.steer_deadband_m and abs(psi) < math.radians(2.0):
            return 0.0
        lim = math.radians(self.op.steer_rate_dps)
        return max(-lim, min(lim, self.op.steer_gain * err))


class Supervisor:
    """The teleoperator of :func:`record_tunnel_demo`, shadowing an autonomous run.

    It follows the route in its head from the robot's true pose (the video the operator
    watches) with its own reaction delays, so ``action_name`` is what it would be doing
    now; once it takes over, :meth:`command` drives. Its random draws come from its own
    generator, so watching never changes the run it watches.
    """

    def __init__(self, scene: TunnelScene, op: TunnelOperator, rng: np.random.Generator) -> None:
        self._op = _Operator(scene, op, rng)
        self._started = False

    @property
    def phase(self) -> int:
        """Index (0-based) of the route step it is on."""
        return self._op.phase

    @property
    def action_name(self) -> str:
        """The action it is doing (or would be doing)."""
        return self._op.action[1]

    @property
    def done(self) -> bool:
        """Whether the route is finished."""
        return self._op.done_at is not None

    def command(self, t: float, x: float, y: float, yaw_total: float) -> tuple[float, float]:
        """(lsp, asp) for this command tick, from the true pose (``yaw_total`` unwrapped)."""
        if not self._started:
            self._op.start(t, yaw_total)
            self._started = True
        return self._op.command(t, x, y, yaw_total)


@dataclass
class _Base:
    """The robot's true pose, its odometry estimate and its wheel speeds."""

    x: float
    y: float
    yaw: float
    yaw_total: float  # unwrapped heading, for the operator's sense of "turned enough"
    ox: float
    oy: float
    oyaw: float
    v: float = 0.0
    w: float = 0.0

    def move(self, lsp: float, asp: float, slip_v: float, slip_w: float) -> None:
        """Acceleration-limited tracking of the command, slip on the true pose."""
        self.v = _approach(self.v, lsp, _ACC)
        self.w = _approach(self.w, asp, _ANG_ACC)
        self.x += self.v * slip_v * math.cos(self.yaw) * _DT
        self.y += self.v * slip_v * math.sin(self.yaw) * _DT
        self.yaw_total += self.w * slip_w * _DT
        self.yaw = _wrap(self.yaw_total)
        self.ox += self.v * math.cos(self.oyaw) * _DT
        self.oy += self.v * math.sin(self.oyaw) * _DT
        self.oyaw = _wrap(self.oyaw + self.w * _DT)


def _annotate(
    log: TunnelLog, stats: TunnelDemoStats, oper: _Operator, base: _Base, t: float,
    last_action: int, every_5th: bool, loop_index: int,
) -> int:  # fmt: skip
    """Annotate the true action at a command tick (on a change, every 5th tick); return it."""
    idx, name = oper.action
    if idx != last_action or every_5th:
        if idx != last_action:
            stats.actions.append(idx)
        note = {
            "action": name, "action_index": idx, "loop": loop_index,
            "x": round(base.x, 4), "y": round(base.y, 4), "yaw": round(base.yaw, 5),
        }  # fmt: skip
        log.note(t, note)
        return int(idx)
    return last_action


def record_tunnel_demo(
    scene: TunnelScene,
    op: TunnelOperator,
    seed: int,
    path: Path,
    loop_index: int = 0,
    max_duration_s: float = 600.0,
) -> TunnelDemoStats:
    """Drive one loop of the route and write it to ``path`` as a ROS 2 MCAP log.

    Parameters
    ----------
    scene, op : TunnelScene, TunnelOperator
        Scene and operator parameters.
    seed : int
        Seeds every random choice of this demonstration.
    path : Path
        Output ``.mcap`` file.
    loop_index : int
        Recorded in the annotation.
    max_duration_s : float
        Safety cap on the simulated time.

    Returns
    -------
    TunnelDemoStats
    """
    rng = np.random.default_rng(seed)
    stats = TunnelDemoStats()
    with bullet_client() as cid, Ros2McapWriter(path) as out:
        world = TunnelWorld(cid, scene)
        x, y, yaw = world.start_pose
        yaw += math.radians(float(rng.normal(0.0, op.start_heading_error_deg)))
        base = _Base(x, y, yaw, yaw, x, y, yaw)
        oper = _Operator(scene, op, rng)
        oper.start(0.0, base.yaw_total)
        lsp = asp = 0.0
        slip_v = slip_w = 1.0
        cmd_every = round(1.0 / (op.cmd_rate_hz * _DT))
        sonar_every = round(1.0 / (scene.sonar_rate_hz * _DT))
        pose_every = round(1.0 / (scene.pose_rate_hz * _DT))
        last_action = -1
        step = 0
        log = TunnelLog(out, rng, EPOCH_NS + seed * 3_600_000_000_000, op.stamp_jitter_s)
        while True:
            t = step * _DT
            if step % cmd_every == 0:
                lsp, asp = oper.command(t, base.x, base.y, base.yaw_total)
                slip_v = 1.0 + float(rng.normal(0.0, op.wheel_slip))
                slip_w = 1.0 + float(rng.normal(0.0, op.wheel_slip))
                if oper.done_at is None or t - oper.done_at < 0.5:
                    log.cmd(t, lsp, asp)
                fifth = step % (cmd_every * 5) == 0
                last_action = _annotate(log, stats, oper, base, t, last_action, fifth, loop_index)
            if (oper.done_at is not None and t - oper.done_at >= 0.5) or t > max_duration_s:
                break
            base.move(lsp, asp, slip_v, slip_w)
            if step % sonar_every == sonar_every // 2:
                log.sonar(t, world.sonar(base.x, base.y, base.yaw, rng))
                clear = world.clearance(base.x, base.y, base.yaw)
                stats.min_clearance_m = min(stats.min_clearance_m, clear)
                stats.collisions += int(clear <= 0.0)
            if step % pose_every == 0:
                log.pose(t, base.ox, base.oy, base.oyaw, base.v, base.w)
            step += 1
        stats.duration_s = step * _DT
        stats.messages = log.counts
    return stats
