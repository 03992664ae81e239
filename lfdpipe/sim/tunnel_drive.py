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
averaged window to stop showing the turn just made. Without these, a 1 Hz policy has to
recognise the end of a 13 s turn from one sample per demonstration, and it keeps
turning (measured).

While driving forward a lane-keeping reflex steers towards the middle of the drift
from the two side echoes, ``asp += gain (e + damping de/dt)`` with ``e = (ld - rd)/2``
from the last scans, limited to ``lane_max_dps`` and silent unless both walls are
within ``lane_side_max_m``. It stands in for what the operator did by eye; it
decides nothing about the route (``lane_gain_dps_per_m = 0`` turns it off). A forward
speed limiter, like ARIA's ``ArActionLimiterForwards`` on a real P3-DX, scales the
forward speed down linearly from ``limiter_slow_m`` to zero at ``limiter_stop_m`` of
the latest front echo: at 1.5 m/s a 1 Hz decision lands anywhere in 1.5 m, and the
window-averaged fd lags the robot by ~0.75 m, so without it the policy's "stop" came
0.4 m from the muck pile instead of the demonstrated 1.0-1.5 m (measured).

A junction turn pivots where the demonstrations pivoted: every scan the robot notes,
on its odometer, where each side opened (the side echo beyond ``junction_open_m`` for two
scans after a stretch of wall), and when the policy chooses a 90-degree turn towards an
opening it creeps forward or back during the turn's first ``junction_arc_deg`` so the
pivot lands ``junction_offset_m`` past that point (:func:`junction_creep`). Without it
the 1 Hz decision decides where the robot turns: anywhere in 1.5 m of drift (measured:
unseen tunnels 11 of 24 without, 22 of 24 with). The creep stays below the forward
threshold, so the executed command still reads as the demonstrated turn.

The robot follows commands with the teleoperation scene's acceleration limits and
wheel slip; PyBullet casts the sonar rays and checks the body against the walls and
the muck pile every 50 ms (every 10 ms when closer than 0.3 m): a contact stops the
run with a ``collision_stop`` event. The run ends after the route's last action (the
policy leaves it, in the flag state the demonstrations end in), on a collision, or at
``max_duration_s`` (a ``timeout`` event).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from lfdpipe.models.gmr import GMR
from lfdpipe.signal.tunnel_ie import FlagParams, OnlineIE, sector_masks

__all__ = ["TunnelPolicy", "DriveResult", "drive", "junction_creep", "ACC_MPS2", "ANG_ACC_RADPS2"]

ACC_MPS2 = 1.5  # the robot's acceleration limit (as in the teleoperation scene)
ANG_ACC_RADPS2 = math.radians(60.0)
_DT = 0.01


@dataclass(frozen=True)
class TunnelPolicy:
    """State -> (action, speeds) from a fitted tunnel model (with or without the flag)."""

    gmr: GMR
    classifier: GMR
    component_action: npt.NDArray[np.int64]
    actions: tuple[str, ...]
    command: npt.NDArray[np.float64]  # (A, 2): the command of each action
    angle: npt.NDArray[np.float64]  # (A,): the angle a turning action sweeps (rad), else 0
    allowed_next: npt.NDArray[np.bool_]  # (A, A): demonstrated transitions (and staying)
    allowed_first: npt.NDArray[np.bool_]  # (A,): demonstrated first actions
    min_s: npt.NDArray[np.float64]  # (A,): the shortest demonstrated segment of each action
    use_flag: bool = True

    @classmethod
    def from_model(
        cls, arrays: dict[str, np.ndarray], meta: dict[str, Any], ablation: str | None = None
    ) -> TunnelPolicy:
        """Build the policy of a stored ``gmm-gmr`` model (``ablation="no_flag"``: the ablation)."""
        pre = "" if ablation is None else f"{ablation}."
        n_in = 4 if ablation is None else 3
        gmr = GMR.from_gmm(
            arrays[f"{pre}weights"],
            arrays[f"{pre}means"],
            arrays[f"{pre}covariances"],
            np.arange(n_in),
            np.array([n_in, n_in + 1]),
        )
        c = f"{pre}classifier."
        n_c = arrays[f"{c}means"].shape[1]
        # a GMR over the state alone only to reuse its responsibilities (eq. 16)
        classifier = GMR.from_gmm(
            arrays[f"{c}weights"],
            np.hstack([arrays[f"{c}means"], np.zeros((len(arrays[f"{c}weights"]), 1))]),
            _pad(arrays[f"{c}covariances"]),
            np.arange(n_c),
            np.array([n_c]),
        )
        return cls(
            gmr,
            classifier,
            np.asarray(arrays[f"{c}component_action"], dtype=np.int64),
            tuple(meta["actions"]),
            np.asarray(arrays["action_command"], dtype=np.float64),
            np.asarray(arrays["action_angle"], dtype=np.float64),
            np.asarray(arrays["action_next"], dtype=bool),
            np.asarray(arrays["action_first"], dtype=bool),
            np.asarray(arrays["action_min_s"], dtype=np.float64),
            ablation is None,
        )

    def decide(
        self,
        fd: float,
        ld: float,
        rd: float,
        flag: int,
        current: int = -1,
        finished: bool = False,
    ) -> tuple[int, float, np.ndarray, np.ndarray]:
        """Return (action index, its probability, GMR speeds (2,), their covariance (2, 2)).

        The choice is the most probable action among those the demonstrations show
        after ``current`` (-1: at the start); ``finished`` (a committed turn just ended)
        excludes going on with ``current``. Probabilities are renormalised over them.
        """
        q = np.array([[flag, fd, ld, rd]] if self.use_flag else [[fd, ld, rd]], dtype=np.float64)
        mean, cov = self.gmr.predict(q)
        resp = self.classifier.responsibilities(q)[0]
        p = np.bincount(self.component_action, weights=resp, minlength=len(self.actions))
        ok = self.allowed_first.copy() if current < 0 else self.allowed_next[current].copy()
        if finished and current >= 0 and ok.sum() > 1:
            ok[current] = False
        p = np.where(ok, p, 0.0)
        a = int(np.argmax(p)) if p.sum() > 0 else int(np.argmax(ok))
        return a, float(p[a] / p.sum()) if p.sum() > 0 else 0.0, mean[0], cov[0]


def _pad(cov: np.ndarray) -> np.ndarray:
    """Append a unit, independent dummy output dimension to covariances (K, D, D)."""
    K, D, _ = cov.shape
    out = np.zeros((K, D + 1, D + 1))
    out[:, :D, :D] = cov
    out[:, D, D] = 1.0
    return out


@dataclass
class DriveResult:
    """One closed-loop run: per-scan rows, decisions, events and how it ended."""

    rows: dict[str, list[Any]] = field(default_factory=dict)
    decisions: list[dict[str, Any]] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)
    ended: str = "timeout"  # "done", "collision", "timeout" or "corrected"
    duration_s: float = 0.0
    collided: bool = False
    takeover: tuple[float, float, float, float] | None = None  # (t, x, y, yaw)
    disagreements: list[dict[str, Any]] = field(default_factory=list)

    def add(self, **row: Any) -> None:
        """Append one row of named values."""
        for k, v in row.items():
            self.rows.setdefault(k, []).append(v)


def _approach(v: float, target: float, step: float) -> float:
    return v + max(-step, min(step, target - v))


def drive(
    world: Any,
    policy: TunnelPolicy,
    extract: Any,
    rep: Any,
    last_action: str,
    final_flag: int,
    max_duration_s: float,
    rng: np.random.Generator,
    start: tuple[float, float, float] | None = None,
    wheel_slip: float = 0.0,
    gui: bool = False,
    supervisor: Any = None,
    takeover_at: float | None = None,
    correction_s: float = 40.0,
    log: Any = None,
) -> DriveResult:
    """Drive ``policy`` in ``world`` (a :class:`~lfdpipe.sim.tunnel.TunnelWorld`).

    Parameters
    ----------
    world : TunnelWorld
        Scene with the robot.
    policy : TunnelPolicy
        The learned decision maker.
    extract : ExtractConfig
        The feature settings the model was trained with (window, sectors, flag rule).
    rep : TunnelReproduce
        Decision rate, reflex and limits.
    last_action, final_flag : str, int
        The route's final action and the flag it is demonstrated in: the run is done
        when the policy leaves that action after choosing it in that flag.
    max_duration_s : float
        Timeout.
    rng : numpy.random.Generator
        Sensor noise and wheel slip.
    start : (x, y, yaw), optional
        Start pose; the scene's start pose by default.
    wheel_slip : float
        Std of the multiplicative wheel-speed error per command.
    gui : bool
        Pace the run in real time (for a person watching the PyBullet window).
    supervisor : Supervisor, optional
        A simulated supervisor shadowing the run (``lfd improve``): it follows the route
        in its head from the true pose, and every stretch in which the robot's action
        differs from its own is recorded in ``disagreements``. At ``takeover_at`` (s) it
        takes over (an ``intervention`` event) and drives for ``correction_s``, up to
        its next action change.
    log : TunnelLog, optional
        Write the run as a raw ROSARIA log (sonar, odometry, commands, /tf and an
        annotation saying who drives).
    """
    import time as _time

    sc = world.scene
    e = extract
    masks = sector_masks(
        sc.sonar_angles_deg, {"front": e.front_deg, "left": e.left_deg, "right": e.right_deg}
    )
    ie = OnlineIE(e.sonar_window, e.sonar_max_range_m, masks, FlagParams.from_config(e))
    side_l, side_r = masks["left"], masks["right"]
    x, y, yaw = start if start is not None else world.start_pose
    yaw_total = yaw
    v = w = 0.0
    out = DriveResult()
    scan_every = round(1.0 / (sc.sonar_rate_hz * _DT))
    decide_every = round(1.0 / (rep.decision_hz * _DT))
    flag_every = max(1, round(rep.decision_hz / e.rate_hz))
    decision_k = 0
    action = -1
    cmd = np.zeros(2)
    speeds = np.full(2, np.nan)
    cov = np.full((2, 2), np.nan)
    p_act = math.nan
    fd = ld = rd = math.nan
    flag = 0
    offsets: list[float] = []
    fd_now = math.inf
    last_scan: Any = None
    slip_v = slip_w = 1.0
    seen_last = False
    turn_left_rad = turn_from = 0.0
    turn_done = False
    hold_until = 0.0
    odo = 0.0  # the robot's odometer: wheel speed integrated (m)
    sides = {1: _Opening(), -1: _Opening()}  # the left (1) and right (-1) side
    i_last = policy.actions.index(last_action)
    next_check = 0
    in_control = False  # the supervisor drives
    phase_at_limit = -1
    t_takeover = 0.0
    differ_since: float | None = None
    cmd_every = scan_every  # commands and annotations at the sonar rate (10 Hz)
    n_steps = int(round(max_duration_s / _DT))
    step = 0
    while step < n_steps:
        t = step * _DT
        if step % scan_every == scan_every // 2:
            scan = world.sonar(x, y, yaw, rng)
            last_scan = scan
            r = np.full(len(sc.sonar_angles_deg), np.nan)
            r[scan.index] = scan.range_m
            ie.push(r)
            # the lane-keeping reflex's side offset, from this scan's side echoes
            left = r[side_l]
            right = r[side_r]
            if np.isfinite(left).any() and np.isfinite(right).any():
                lv, rv = float(np.nanmin(left)), float(np.nanmin(right))
                offsets.append((lv - rv) / 2 if max(lv, rv) < rep.lane_side_max_m else math.nan)
            else:
                offsets.append(math.nan)
            del offsets[:-10]
            front = r[masks["front"]]
            fd_now = float(np.nanmin(front)) if np.isfinite(front).any() else math.inf
            for sgn, vals in ((1, left), (-1, right)):
                near = float(np.nanmin(vals)) if np.isfinite(vals).any() else math.inf
                sides[sgn].scan(near > rep.junction_open_m > 0, odo)
        just_done = False
        # the creep that moves a junction turn's pivot lasts its first junction_arc_deg
        if (
            turn_left_rad > 0.0
            and cmd[0] != 0.0
            and abs(yaw_total - turn_from) >= math.radians(rep.junction_arc_deg)
        ):
            cmd[0] = 0.0
        if turn_left_rad > 0.0:
            # a committed turn ends once the rest of it is what braking still sweeps
            brake = w * w / (2 * ANG_ACC_RADPS2)
            if abs(yaw_total - turn_from) >= turn_left_rad - brake:
                turn_left_rad = 0.0
                turn_done = just_done = True
                cmd = np.zeros(2)
        if supervisor is not None and step % cmd_every == 0:
            s_cmd = supervisor.command(t, x, y, yaw_total)
            mine = policy.actions[action] if action >= 0 else ""
            if in_control:
                cmd = np.asarray(s_cmd, dtype=np.float64)
                # the stretch ends at the first action change after correction_s, so the
                # log holds whole actions
                if t - t_takeover >= correction_s and phase_at_limit < 0:
                    phase_at_limit = supervisor.phase
                if supervisor.done or 0 <= phase_at_limit != supervisor.phase:
                    out.ended = "corrected"
                    break
            else:
                # shadowing: where the robot does something else than the supervisor would
                differs = bool(mine) and mine != supervisor.action_name
                if differs and differ_since is None:
                    differ_since = t
                    out.disagreements.append(
                        {"start_s": round(t, 3), "end_s": None, "step": supervisor.phase,
                         "robot": mine, "supervisor": supervisor.action_name}
                    )  # fmt: skip
                elif not differs and differ_since is not None:
                    out.disagreements[-1]["end_s"] = round(t, 3)
                    differ_since = None
                if takeover_at is not None and t >= takeover_at - 1e-9:
                    in_control, t_takeover = True, t
                    cmd = np.asarray(s_cmd, dtype=np.float64)
                    turn_left_rad = 0.0
                    out.takeover = (round(t, 3), x, y, yaw)
                    out.events.append(
                        {
                            "t_s": round(t, 3),
                            "kind": "intervention",
                            "subtask": mine,
                            "obstacle": "",
                            "distance_m": math.nan,
                            "note": f"supervisor took over: robot {mine or 'waiting'}, "
                            f"supervisor {supervisor.action_name} "
                            f"(route step {supervisor.phase + 1})",
                        }
                    )
        tick = step % decide_every == decide_every - 1
        if not in_control and ie.ready and (tick or (just_done and t >= hold_until)):
            # the features and the flag advance every decision tick, committed or not; the
            # flag at the rate it was learned at (its counters are in decisions). The end
            # of a turn asks for a decision at once (distances only; the flag waits).
            if tick and decision_k % flag_every == 0:
                fd, ld, rd, flag = ie.decide()
            else:
                fd, ld, rd = ie.distances()
            decision_k += int(tick)
            committed = turn_left_rad > 0.0 or t < hold_until
            # the route's last action is under way in the state the demonstrations end in
            seen_last = seen_last or (action == i_last and flag == final_flag)
            a, p_act, speeds, cov = policy.decide(fd, ld, rd, flag, action, turn_done)
            if not committed:
                if seen_last and a != i_last:
                    out.ended = "done"
                    break
                if a != action:
                    hold_until = t + rep.hold_fraction * float(policy.min_s[a])
                action = a
                turn_done = False
                cmd = policy.command[a].copy()
                if policy.actions[a] == "forward" and rep.forward_from_gmr:
                    # the learned speed: the demonstrations slow down where they turn or stop
                    cmd[0] = min(cmd[0], max(rep.forward_min_mps, float(speeds[0])))
                if policy.angle[a] > 0.0:
                    turn_left_rad, turn_from = float(policy.angle[a]), yaw_total
                    opened = {sgn: side.at for sgn, side in sides.items()}
                    cmd[0] = junction_creep(policy, a, rep, odo, v, opened)
                slip_v = 1.0 + float(rng.normal(0.0, wheel_slip))
                slip_w = 1.0 + float(rng.normal(0.0, wheel_slip))
            out.decisions.append(
                {
                    "t_s": round(t, 3),
                    "fd": fd,
                    "ld": ld,
                    "rd": rd,
                    "flag": flag,
                    "action": policy.actions[a],
                    "p_action": p_act,
                    "acted": not committed,
                    "x": x,
                    "y": y,
                    "yaw": yaw,
                }
            )
        lsp, asp = float(cmd[0]), float(cmd[1])
        if not in_control and action >= 0 and policy.actions[action] == "forward":
            if rep.lane_gain_dps_per_m > 0:
                asp += _reflex(offsets, rep, sc.sonar_rate_hz)
            if rep.limiter_slow_m > rep.limiter_stop_m:
                ramp = (fd_now - rep.limiter_stop_m) / (rep.limiter_slow_m - rep.limiter_stop_m)
                lsp *= min(1.0, max(0.0, ramp))
        if log is not None:
            if step % cmd_every == 0:
                log.cmd(t, lsp, asp)
                who = "supervisor" if in_control else "robot"
                doing = (
                    supervisor.action_name
                    if in_control
                    else (policy.actions[action] if action >= 0 else "stop")
                )
                if step % (cmd_every * 5) == 0 or (in_control and t == t_takeover):
                    log.note(
                        t,
                        {
                            "action": doing,
                            "mode": who,
                            "takeover": bool(in_control and t == t_takeover),
                            "x": round(x, 4),
                            "y": round(y, 4),
                            "yaw": round(yaw, 5),
                        },
                    )
                log.pose(t, x, y, yaw, v, w)
            if last_scan is not None:
                log.sonar(t, last_scan)
                last_scan = None
        if step % scan_every == scan_every // 2:
            out.add(
                t_s=round(t, 3),
                x=x,
                y=y,
                yaw=yaw,
                lsp_cmd=lsp,
                asp_cmd=asp,
                v=v,
                w=w,
                action=policy.actions[action] if action >= 0 else "",
                flag=flag,
                fd=fd,
                ld=ld,
                rd=rd,
                p_action=p_act,
                gmr_lsp=float(speeds[0]),
                gmr_asp=float(speeds[1]),
                gmr_var_lsp=float(cov[0, 0]),
                gmr_var_asp=float(cov[1, 1]),
            )
        if step >= next_check:
            clear = world.clearance(x, y, yaw, horizon=0.5)
            if clear <= 0.0:
                out.collided = True
                out.ended = "collision"
                out.events.append(
                    {
                        "t_s": round(t, 3),
                        "kind": "collision_stop",
                        "subtask": policy.actions[action] if action >= 0 else "",
                        "obstacle": "wall",
                        "distance_m": round(clear, 4),
                        "note": "stopped; handed back to the operator",
                    }
                )
                break
            next_check = step + (1 if clear < 0.3 else 5)
        v = _approach(v, lsp, ACC_MPS2 * _DT)
        w = _approach(w, asp, ANG_ACC_RADPS2 * _DT)
        odo += v * _DT
        x += v * slip_v * math.cos(yaw) * _DT
        y += v * slip_v * math.sin(yaw) * _DT
        yaw_total += w * slip_w * _DT
        yaw = (yaw_total + math.pi) % (2 * math.pi) - math.pi
        if gui:
            _time.sleep(_DT)
        step += 1
    out.duration_s = round(step * _DT, 3)
    if out.ended == "timeout":
        out.events.append(
            {
                "t_s": out.duration_s,
                "kind": "timeout",
                "subtask": policy.actions[action] if action >= 0 else "",
                "obstacle": "",
                "distance_m": math.nan,
                "note": f"route not finished within {max_duration_s:.0f} s",
            }
        )
    return out


@dataclass
class _Opening:
    """Where (odometer, m) one side of the robot last opened; NaN until it has.

    An opening starts at the first open scan after a stretch of wall (5 scans) and counts
    once the side has read open two scans in a row: a dropout or the flicker at a corner
    neither starts nor ends one.
    """

    at: float = math.nan
    candidate: float = math.nan
    open_run: int = 0
    closed_run: int = 0

    def scan(self, is_open: bool, odo: float) -> None:
        """Take one scan of this side: whether it read open, at odometer ``odo``."""
        if is_open:
            self.closed_run = 0
            self.open_run += 1
            if math.isnan(self.candidate):
                self.candidate = odo
            if self.open_run >= 2:
                self.at = self.candidate
        else:
            self.open_run = 0
            self.closed_run += 1
            if self.closed_run >= 5:
                self.candidate = math.nan


def junction_creep(
    policy: TunnelPolicy, a: int, rep: Any, odo: float, v: float, opened: dict[int, float]
) -> float:
    """Return the creep (m/s) that puts a junction turn's pivot where demonstrations pivot.

    That is ``junction_offset_m`` past the point where the turn's side opened.
    A 1 Hz decision lands anywhere in 1.5 m of drift, and turning in place wherever it
    lands leaves the robot off the branch's centre line (measured on 24 unseen tunnels:
    every run that pivoted more than 0.8 m past the junction centre failed, every one
    within 0.6 m succeeded). Creeping at ``v_c`` while the heading sweeps its first
    ``arc`` moves the pivot by ``(v_c / w) sin(arc)`` along the old heading and by
    ``(v_c / w)(1 - cos(arc))`` sideways, so the creep that cancels the miss ``e``
    (braking distance included) is ``-e w / sin(arc)``, the arc shortened by what the
    braking sweeps, and at most ``junction_creep_mps`` either way.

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
    ang = float(policy.angle[a])
    w_cmd = abs(float(policy.command[a][1]))
    side = 1 if policy.command[a][1] > 0 else -1
    since = odo - opened[side]
    if (
        rep.junction_open_m <= 0
        or w_cmd <= 0
        or ang >= math.radians(135.0)
        or not 0.0 <= since <= rep.junction_window_m
    ):
        return 0.0
    miss = odo + v * v / (2 * ACC_MPS2) - (opened[side] + rep.junction_offset_m)
    arc = max(math.radians(10.0), math.radians(rep.junction_arc_deg) - w_cmd * v / ACC_MPS2)
    creep = -miss * w_cmd / math.sin(arc)
    return float(max(-rep.junction_creep_mps, min(rep.junction_creep_mps, creep)))


def _reflex(offsets: list[float], rep: Any, rate_hz: float) -> float:
    """Lane-keeping correction (rad/s) from the recent side offsets (m)."""
    o = np.asarray(offsets[-10:], dtype=np.float64)
    if o.size < 6 or not np.isfinite(o).all():
        return 0.0
    now, before = float(o[-5:].mean()), float(o[-10:-5].mean()) if o.size >= 10 else float(o[0])
    rate = (now - before) / (min(5, o.size - 5) / rate_hz)
    corr = math.radians(rep.lane_gain_dps_per_m) * (now + rep.lane_damping_s * rate)
    lim = math.radians(rep.lane_max_dps)
    return float(max(-lim, min(lim, corr)))
