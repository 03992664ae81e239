"""The learned tunnel policy driving the P3-DX in closed loop, behind a safety monitor.

Each sonar scan (``sonar_rate_hz``, 10 Hz) goes into :class:`~lfdpipe.signal.tunnel_ie.
OnlineIE` - the object ``lfd extract`` runs over the logs - and every decision tick
(``decision_hz``, the paper's 1 Hz) it gives fd, ld, rd and the causal flag. The
policy (:class:`TunnelPolicy`) conditions the fitted GMM on that state: GMR gives the
speeds (lsp, asp) with their covariance, the classifier the most probable of the five
actions (paper §III step 3), and the action's primitive drives the robot: the
demonstrated median command of that action (forward 1.5 m/s, turns 7 deg/s, stop) until
the next decision, except that a turn - the paper's "turning left at 90 degrees", "U
turn (turn right at 180 degrees)" - runs through the angle its demonstrations swept
(median segment duration x turn rate) before a decision is acted on again. Decisions
go on during the turn (the window and the flag advance exactly as offline); they are
logged, not acted on. The classifier's choice is restricted to the actions the
demonstrations show after the current one (a learned transition table: after a turn
comes forward, after the stop the U-turn or more stopping), so a finished turn is never
"continued" by a second one; and a newly chosen action is held for ``hold_fraction`` of
its shortest demonstrated segment (forward: ~3 s of a 9 s minimum), long enough for the
averaged window to stop showing the turn just made (why each part is there, with the
measurements: ``docs/tunnel-policy.md``).

While driving forward a lane-keeping reflex steers towards the middle of the drift
from the two side echoes, ``asp += gain (e + damping de/dt)`` with ``e = (ld - rd)/2``
from the last scans, limited to ``lane_max_dps`` and silent unless both walls are
within ``lane_side_max_m``. It stands in for what the operator did by eye; it
decides nothing about the route (``lane_gain_dps_per_m = 0`` turns it off). A forward
speed limiter, like ARIA's ``ArActionLimiterForwards`` on a real P3-DX, scales the
forward speed down linearly from ``limiter_slow_m`` to zero at ``limiter_stop_m`` of
the latest front echo: at 1.5 m/s a 1 Hz decision lands anywhere in 1.5 m, and the
window-averaged fd lags the robot by ~0.75 m.

The policy reads the sonar state as the demonstrations' drift would give it: the robot
measures the drift it is in (the median ld + rd of its last ``width_window`` decisions
driving forward between two walls), moves ld and rd by half the difference from the
demonstrations' (the model's ``drift_width``), which keeps its offset from the middle,
and scales a far fd (``width_front_m`` or more: the side walls at the edge of the front
beam) by the widths' ratio. The flag's rule reads the same adapted distances: its
thresholds are in the demonstrations' metres. Every demonstration comes from one drift
width, and without this the policy generalised within about 0.2 m of it
(``docs/tunnel-policy.md``).

A junction turn pivots where the demonstrations pivoted: every scan the robot notes,
on its odometer, where each side opened (the side echo beyond ``junction_open_m`` for two
scans after a stretch of wall), and when the policy chooses a 90-degree turn towards an
opening it creeps forward or back during the turn's first ``junction_arc_deg`` so the
pivot lands ``junction_offset_m`` past that point (:func:`junction_creep`). Without it
the 1 Hz decision decides where the robot turns: anywhere in 1.5 m of drift. The creep
stays below the forward threshold, so the executed command still reads as the
demonstrated turn.

The robot follows commands with the teleoperation scene's acceleration limits and
wheel slip; PyBullet casts the sonar rays and checks the body against the walls and
the muck pile every 50 ms (every 10 ms when closer than 0.3 m): a contact stops the
run with a ``collision_stop`` event. The run ends after the route's last action (the
policy leaves it, in the flag state the demonstrations end in), on a collision, or at
``max_duration_s`` (a ``timeout`` event).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lfdpipe.io.rollouts import Event
from lfdpipe.signal.tunnel_ie import FlagParams, OnlineIE, sector_masks
from lfdpipe.sim.driving import (
    JunctionRule,
    SideOpening,
    WidthAdapter,
    lane_reflex,
    limiter_scale,
    side_offset,
)
from lfdpipe.sim.driving import junction_creep as generic_creep
from lfdpipe.sim.teleop_tunnel import Supervisor, TunnelLog
from lfdpipe.sim.tunnel import SonarReading, TunnelWorld
from lfdpipe.sim.tunnel_policy import TunnelPolicy
from lfdpipe.tasks.reactive.watch import Disagreement
from lfdpipe.tasks.tunnel.config import TunnelExtract, TunnelReproduce

__all__ = [
    "TunnelPolicy",
    "DriveResult",
    "RunSettings",
    "Supervision",
    "drive",
    "junction_creep",
    "ACC_MPS2",
    "ANG_ACC_RADPS2",
]

ACC_MPS2 = 1.5  # the robot's acceleration limit (as in the teleoperation scene)
ANG_ACC_RADPS2 = math.radians(60.0)
_DT = 0.01


@dataclass
class DriveResult:
    """One closed-loop run: per-scan rows, decisions, events and how it ended."""

    rows: dict[str, list[Any]] = field(default_factory=dict)
    decisions: list[dict[str, Any]] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    ended: str = "timeout"  # "done", "collision", "timeout" or "corrected"
    duration_s: float = 0.0
    collided: bool = False
    takeover: tuple[float, float, float, float] | None = None  # (t, x, y, yaw)
    disagreements: list[Disagreement] = field(default_factory=list)

    def add(self, **row: Any) -> None:
        """Append one row of named values."""
        for k, v in row.items():
            self.rows.setdefault(k, []).append(v)


def _approach(v: float, target: float, step: float) -> float:
    return v + max(-step, min(step, target - v))


@dataclass(frozen=True)
class RunSettings:
    """One closed-loop run: where the route ends, the time limit, the start, slip, GUI.

    The run is done when the policy leaves ``last_action`` after choosing it in
    ``final_flag`` (the flag the demonstrations end the route in).
    """

    last_action: str
    final_flag: int
    max_duration_s: float
    start: tuple[float, float, float] | None = None  # (x, y, yaw); the scene's by default
    wheel_slip: float = 0.0  # std of the multiplicative wheel-speed error per command
    gui: bool = False  # pace the run in real time for a person watching


@dataclass(frozen=True)
class Supervision:
    """The simulated supervisor of ``lfd improve`` shadowing a run.

    It follows the route in its head from the true pose; every stretch in which the
    robot's action differs from its own is recorded in ``disagreements``. At
    ``takeover_at`` (s) it takes over (an ``intervention`` event) and drives for
    ``correction_s``, up to its next action change.
    """

    supervisor: Supervisor
    takeover_at: float | None = None
    correction_s: float = 40.0


def drive(
    world: TunnelWorld,
    policy: TunnelPolicy,
    extract: TunnelExtract,
    rep: TunnelReproduce,
    run_as: RunSettings,
    rng: np.random.Generator,
    supervision: Supervision | None = None,
    log: TunnelLog | None = None,
) -> DriveResult:
    """Drive ``policy`` in ``world`` (a :class:`~lfdpipe.sim.tunnel.TunnelWorld`).

    Parameters
    ----------
    world : TunnelWorld
        Scene with the robot.
    policy : TunnelPolicy
        The learned decision maker.
    extract : TunnelExtract
        The feature settings the model was trained with (window, sectors, flag rule).
    rep : TunnelReproduce
        Decision rate, reflex and limits.
    run_as : RunSettings
        The route's end, the timeout, the start pose, wheel slip, GUI pacing.
    rng : numpy.random.Generator
        Sensor noise and wheel slip.
    supervision : Supervision, optional
        A supervisor shadowing the run, and where it takes over.
    log : TunnelLog, optional
        Write the run as a raw ROSARIA log (sonar, odometry, commands, /tf and an
        annotation saying who drives).
    """
    run = _Drive(world, policy, extract, rep, rng, run_as.start, run_as.wheel_slip)
    run.i_last, run.final_flag = policy.actions.index(run_as.last_action), run_as.final_flag
    shadow = _Shadow(supervision) if supervision is not None else None
    n_steps = int(round(run_as.max_duration_s / _DT))
    step = 0
    while step < n_steps:
        t = step * _DT
        sonar_tick = step % run.scan_every == run.scan_every // 2
        if sonar_tick:
            run.sonar()
        just_done = run.turn_progress()
        if shadow is not None and step % run.scan_every == 0 and shadow.step(run, t):
            break
        tick = step % run.decide_every == run.decide_every - 1
        in_control = shadow is not None and shadow.in_control
        asks = tick or (just_done and t >= run.hold_until)
        if not in_control and run.ie.ready and asks and run.decide(t, tick):
            break
        lsp, asp = run.command(in_control)
        if log is not None:
            _log_step(log, run, shadow, step, t, lsp, asp)
        if sonar_tick:
            run.record(t, lsp, asp)
        if step >= run.next_check and run.monitor(step, t):
            break
        run.move(lsp, asp)
        if run_as.gui:
            time.sleep(_DT)
        step += 1
    return run.finish(step, run_as.max_duration_s)


class _Drive:
    """The robot in one closed-loop run: sonar front end, policy, kinematics, monitor.

    Every attribute is state the run carries from one 10 ms step to the next.
    """

    def __init__(
        self, world: TunnelWorld, policy: TunnelPolicy, e: TunnelExtract, rep: TunnelReproduce,
        rng: np.random.Generator,
        start: tuple[float, float, float] | None, wheel_slip: float,
    ) -> None:  # fmt: skip
        sc = world.scene
        self.world, self.policy, self.rep, self.rng, self.wheel_slip = (
            world, policy, rep, rng, wheel_slip,
        )  # fmt: skip
        self.n_sonar = len(sc.sonar_angles_deg)
        self.sonar_rate_hz = sc.sonar_rate_hz
        self.masks = sector_masks(
            sc.sonar_angles_deg, {"front": e.front_deg, "left": e.left_deg, "right": e.right_deg}
        )
        self.ie = OnlineIE(
            e.sonar_window, e.sonar_max_range_m, self.masks, FlagParams.from_config(e), e.no_echo
        )
        pose: tuple[float, float, float] = start if start is not None else world.start_pose
        self.x, self.y, self.yaw = pose
        self.yaw_total = self.yaw
        self.v = self.w = 0.0
        self.out = DriveResult()
        self.scan_every = round(1.0 / (sc.sonar_rate_hz * _DT))
        self.decide_every = round(1.0 / (rep.decision_hz * _DT))
        self.flag_every = max(1, round(rep.decision_hz / e.rate_hz))
        self.decision_k = 0
        self.action = -1
        self.cmd = np.zeros(2)
        self.speeds = np.full(2, np.nan)
        self.cov = np.full((2, 2), np.nan)
        self.p_act = math.nan
        self.fd = self.ld = self.rd = math.nan
        self.flag = 0
        self.offsets: list[float] = []
        self.width = WidthAdapter(
            policy.side_sum_m, policy.side_walls_m, rep.width_window, rep.width_front_m,
            e.sonar_max_range_m,
        )  # fmt: skip
        self.width_shift = 0.0  # what width_adapted adds to ld and rd (m)
        self.fd_now = math.inf
        self.last_scan: SonarReading | None = None
        self.slip_v = self.slip_w = 1.0
        self.seen_last = False
        self.turn_left_rad = self.turn_from = 0.0
        self.turn_done = False
        self.hold_until = 0.0
        self.odo = 0.0  # the robot's odometer: wheel speed integrated (m)
        self.sides = {1: SideOpening(), -1: SideOpening()}  # the left (1) and right (-1) side
        self.i_last = -1
        self.final_flag = 0
        self.next_check = 0

    def action_name(self) -> str:
        """Return the action the robot is in ("" before its first decision)."""
        return self.policy.actions[self.action] if self.action >= 0 else ""

    def sonar(self) -> None:
        """One sonar scan into the feature code, the reflex's offsets and the openings."""
        rep = self.rep
        scan = self.world.sonar(self.x, self.y, self.yaw, self.rng)
        self.last_scan = scan
        r = np.full(self.n_sonar, np.nan)
        r[scan.index] = scan.range_m
        self.ie.push(r)
        # the lane-keeping reflex's side offset, from this scan's side echoes
        left = r[self.masks["left"]]
        right = r[self.masks["right"]]
        lv = float(np.nanmin(left)) if np.isfinite(left).any() else math.inf
        rv = float(np.nanmin(right)) if np.isfinite(right).any() else math.inf
        self.offsets.append(side_offset(lv, rv, rep.lane_side_max_m))
        del self.offsets[:-10]
        front = r[self.masks["front"]]
        self.fd_now = float(np.nanmin(front)) if np.isfinite(front).any() else math.inf
        for sgn, vals in ((1, left), (-1, right)):
            near = float(np.nanmin(vals)) if np.isfinite(vals).any() else math.inf
            self.sides[sgn].scan(near > rep.junction_open_m > 0, self.odo)

    def turn_progress(self) -> bool:
        """End the junction creep and a committed turn in time; True when a turn just ended."""
        swept = abs(self.yaw_total - self.turn_from)
        # the creep that moves a junction turn's pivot lasts its first junction_arc_deg
        if (
            self.turn_left_rad > 0.0
            and self.cmd[0] != 0.0
            and swept >= math.radians(self.rep.junction_arc_deg)
        ):
            self.cmd[0] = 0.0
        if self.turn_left_rad > 0.0:
            # a committed turn ends once the rest of it is what braking still sweeps
            brake = self.w * self.w / (2 * ANG_ACC_RADPS2)
            if swept >= self.turn_left_rad - brake:
                self.turn_left_rad = 0.0
                self.turn_done = True
                self.cmd = np.zeros(2)
                return True
        return False

    def decide(self, t: float, tick: bool) -> bool:
        """One policy decision (acted on unless a turn or hold is under way); True: done.

        The features and the flag advance every decision tick, committed or not; the
        flag at the rate it was learned at (its counters are in decisions), from the
        width-adapted distances the policy reads. The end of a turn asks for a decision at
        once (distances only; the flag waits).
        """
        policy = self.policy
        self.fd, self.ld, self.rd = self.ie.distances()
        fd, ld, rd = self.width_adapted(tick)
        if tick and self.decision_k % self.flag_every == 0:
            # the flag's thresholds are in the demonstrations' metres too
            self.flag = self.ie.step_flag(fd, ld, rd)
        self.decision_k += int(tick)
        committed = self.turn_left_rad > 0.0 or t < self.hold_until
        # the route's last action is under way in the state the demonstrations end in
        self.seen_last = self.seen_last or (
            self.action == self.i_last and self.flag == self.final_flag
        )
        a, self.p_act, self.speeds, self.cov = policy.decide(
            fd, ld, rd, self.flag, self.action, self.turn_done
        )
        if not committed:
            if self.seen_last and a != self.i_last:
                self.out.ended = "done"
                return True
            self._act(t, a)
        self.out.decisions.append(
            {
                "t_s": round(t, 3), "fd": self.fd, "ld": self.ld, "rd": self.rd,
                "flag": self.flag, "width_shift_m": self.width_shift,
                "action": policy.actions[a], "p_action": self.p_act,
                "acted": not committed, "x": self.x, "y": self.y, "yaw": self.yaw,
            }
        )  # fmt: skip
        return False

    def width_adapted(self, tick: bool) -> tuple[float, float, float]:
        """Return fd, ld and rd as the demonstrations' drift would read them.

        The family's :class:`~lfdpipe.sim.driving.WidthAdapter` with the model's
        ``drift_width``: each decision tick driving forward between two walls adds ld + rd
        to the last ``width_window``, half the median's difference from the
        demonstrations' moves both side distances, and a front distance of
        ``width_front_m`` or more is scaled by the widths' ratio. Off with
        ``width_window = 0`` or a model without ``drift_width``.
        """
        forward = self.action_name() == "forward" and self.turn_left_rad == 0.0
        out = self.width.read(self.fd, self.ld, self.rd, tick and forward)
        self.width_shift = self.width.shift
        return out

    def _act(self, t: float, a: int) -> None:
        """Start action ``a``: its command, its hold, a turn's angle and creep, new slip."""
        policy, rep = self.policy, self.rep
        if a != self.action:
            self.hold_until = t + rep.hold_fraction * float(policy.min_s[a])
        self.action = a
        self.turn_done = False
        self.cmd = policy.command[a].copy()
        if policy.actions[a] == "forward" and rep.forward_from_gmr:
            # the learned speed: the demonstrations slow down where they turn or stop
            self.cmd[0] = min(self.cmd[0], max(rep.forward_min_mps, float(self.speeds[0])))
        if policy.angle[a] > 0.0:
            self.turn_left_rad, self.turn_from = float(policy.angle[a]), self.yaw_total
            opened = {sgn: side.at for sgn, side in self.sides.items()}
            self.cmd[0] = junction_creep(policy, a, rep, self.odo, self.v, opened)
        self.slip_v = 1.0 + float(self.rng.normal(0.0, self.wheel_slip))
        self.slip_w = 1.0 + float(self.rng.normal(0.0, self.wheel_slip))

    def command(self, in_control: bool) -> tuple[float, float]:
        """Return the wheel command now: the action's, with the lane reflex and limiter."""
        rep = self.rep
        lsp, asp = float(self.cmd[0]), float(self.cmd[1])
        if not in_control and self.action_name() == "forward":
            if rep.lane_gain_dps_per_m > 0:
                asp += lane_reflex(
                    self.offsets, rep.lane_gain_dps_per_m, rep.lane_damping_s, rep.lane_max_dps,
                    self.sonar_rate_hz,
                )  # fmt: skip
            if rep.limiter_slow_m > rep.limiter_stop_m:
                lsp *= limiter_scale(self.fd_now, rep.limiter_slow_m, rep.limiter_stop_m)
        return lsp, asp

    def record(self, t: float, lsp: float, asp: float) -> None:
        """One rollout row (at the sonar rate)."""
        self.out.add(
            t_s=round(t, 3), x=self.x, y=self.y, yaw=self.yaw, lsp_cmd=lsp, asp_cmd=asp,
            v=self.v, w=self.w, action=self.action_name(), flag=self.flag, fd=self.fd,
            ld=self.ld, rd=self.rd, p_action=self.p_act, gmr_lsp=float(self.speeds[0]),
            gmr_asp=float(self.speeds[1]), gmr_var_lsp=float(self.cov[0, 0]),
            gmr_var_asp=float(self.cov[1, 1]),
        )  # fmt: skip

    def monitor(self, step: int, t: float) -> bool:
        """Check the clearance; True (a collision stop) when the body touches the walls."""
        clear = self.world.clearance(self.x, self.y, self.yaw, horizon=0.5)
        if clear <= 0.0:
            self.out.collided = True
            self.out.ended = "collision"
            self.out.events.append(
                {
                    "t_s": round(t, 3),
                    "kind": "collision_stop",
                    "subtask": self.action_name(),
                    "obstacle": "wall",
                    "distance_m": round(clear, 4),
                    "note": "stopped; handed back to the operator",
                }
            )
            return True
        self.next_check = step + (1 if clear < 0.3 else 5)
        return False

    def finish(self, step: int, max_duration_s: float) -> DriveResult:
        """Close the run after ``step`` steps (a ``timeout`` event if nothing ended it)."""
        out = self.out
        out.duration_s = round(step * _DT, 3)
        if out.ended == "timeout":
            out.events.append(
                {
                    "t_s": out.duration_s,
                    "kind": "timeout",
                    "subtask": self.action_name(),
                    "obstacle": "",
                    "distance_m": math.nan,
                    "note": f"route not finished within {max_duration_s:.0f} s",
                }
            )
        return out

    def move(self, lsp: float, asp: float) -> None:
        """Kinematics: follow the command within the acceleration limits, with wheel slip."""
        self.v = _approach(self.v, lsp, ACC_MPS2 * _DT)
        self.w = _approach(self.w, asp, ANG_ACC_RADPS2 * _DT)
        self.odo += self.v * _DT
        self.x += self.v * self.slip_v * math.cos(self.yaw) * _DT
        self.y += self.v * self.slip_v * math.sin(self.yaw) * _DT
        self.yaw_total += self.w * self.slip_w * _DT
        self.yaw = (self.yaw_total + math.pi) % (2 * math.pi) - math.pi


class _Shadow:
    """The supervisor watching a run: its disagreements, its takeover and its stretch."""

    def __init__(self, supervision: Supervision) -> None:
        self.sup = supervision.supervisor
        self.takeover_at = supervision.takeover_at
        self.correction_s = supervision.correction_s
        self.in_control = False  # the supervisor drives
        self.phase_at_limit = -1
        self.t_takeover = 0.0
        self.differ_since: float | None = None

    def step(self, run: _Drive, t: float) -> bool:
        """Watch (or drive) at one command tick; True when the correction is over."""
        sup, out = self.sup, run.out
        s_cmd = sup.command(t, run.x, run.y, run.yaw_total)
        mine = run.action_name()
        if self.in_control:
            run.cmd = np.asarray(s_cmd, dtype=np.float64)
            # the stretch ends at the first action change after correction_s, so the log
            # holds whole actions
            if t - self.t_takeover >= self.correction_s and self.phase_at_limit < 0:
                self.phase_at_limit = sup.phase
            if sup.done or 0 <= self.phase_at_limit != sup.phase:
                out.ended = "corrected"
                return True
            return False
        # shadowing: where the robot does something else than the supervisor would
        differs = bool(mine) and mine != sup.action_name
        if differs and self.differ_since is None:
            self.differ_since = t
            out.disagreements.append(
                {"start_s": round(t, 3), "end_s": None, "step": sup.phase,
                 "robot": mine, "supervisor": sup.action_name}
            )  # fmt: skip
        elif not differs and self.differ_since is not None:
            out.disagreements[-1]["end_s"] = round(t, 3)
            self.differ_since = None
        if self.takeover_at is not None and t >= self.takeover_at - 1e-9:
            self.in_control, self.t_takeover = True, t
            run.cmd = np.asarray(s_cmd, dtype=np.float64)
            run.turn_left_rad = 0.0
            out.takeover = (round(t, 3), run.x, run.y, run.yaw)
            out.events.append(
                {
                    "t_s": round(t, 3),
                    "kind": "intervention",
                    "subtask": mine,
                    "obstacle": "",
                    "distance_m": math.nan,
                    "note": f"supervisor took over: robot {mine or 'waiting'}, "
                    f"supervisor {sup.action_name} (route step {sup.phase + 1})",
                }
            )
        return False


def _log_step(
    log: TunnelLog,
    run: _Drive,
    shadow: _Shadow | None,
    step: int,
    t: float,
    lsp: float,
    asp: float,
) -> None:
    """Write one step of the run as the robot's raw log would hold it."""
    if step % run.scan_every == 0:
        log.cmd(t, lsp, asp)
        in_control = shadow is not None and shadow.in_control
        taking_over = shadow is not None and in_control and t == shadow.t_takeover
        if in_control and shadow is not None:
            doing = shadow.sup.action_name
        else:
            doing = run.action_name() or "stop"
        if step % (run.scan_every * 5) == 0 or taking_over:
            log.note(
                t,
                {
                    "action": doing,
                    "mode": "supervisor" if in_control else "robot",
                    "takeover": bool(taking_over),
                    "x": round(run.x, 4),
                    "y": round(run.y, 4),
                    "yaw": round(run.yaw, 5),
                },
            )
        log.pose(t, run.x, run.y, run.yaw, run.v, run.w)
    if run.last_scan is not None:
        log.sonar(t, run.last_scan)
        run.last_scan = None


def junction_creep(
    policy: TunnelPolicy,
    a: int,
    rep: TunnelReproduce,
    odo: float,
    v: float,
    opened: dict[int, float],
) -> float:
    """Return the creep (m/s) that puts a junction turn's pivot where demonstrations pivot.

    That is ``junction_offset_m`` past the point where the turn's side opened.
    A 1 Hz decision lands anywhere in 1.5 m of drift, and turning in place wherever it
    lands leaves the robot off the branch's centre line. Creeping at ``v_c`` while the
    heading sweeps its first ``arc`` moves the pivot by ``(v_c / w) sin(arc)`` along the
    old heading and by ``(v_c / w)(1 - cos(arc))`` sideways, so the creep that cancels
    the miss ``e`` (braking distance included) is ``-e w / sin(arc)``, the arc shortened
    by what the braking sweeps, and at most ``junction_creep_mps`` either way.

    Parameters
    ----------
    policy, a : TunnelPolicy, int
        The policy and the turning action it chose (its command and learned angle).
    rep : TunnelReproduce
        ``junction_*`` settings.
    odo, v : float
        The odometer (m) and the forward speed (m/s) now.
    opened : dict
        Odometer where the left (1) and right (-1) side last opened (NaN: never).

    Returns
    -------
    float
        0 for U-turns (135 deg or more), with the rule off (``junction_open_m = 0``), or
        when no opening on the turn's side began within ``junction_window_m``.
    """
    rule = JunctionRule(
        rep.junction_open_m, rep.junction_window_m, rep.junction_offset_m, rep.junction_arc_deg,
        rep.junction_creep_mps, ACC_MPS2,
    )  # fmt: skip
    w = float(policy.command[a][1])
    creep = generic_creep(float(policy.angle[a]), w, odo, v, opened, rule)
    return 0.0 if creep is None else creep
