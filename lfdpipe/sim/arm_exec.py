"""Executing a tool trajectory on an arm behind the safety monitor: one executor, any arm.

The trajectory (a tool position and orientation per control tick, the sub-task of each
tick and optionally the GMR covariance) is followed by IK and joint commands in an
:class:`ArmWorld` - any arm URDF in its scene: the frame-skill family's kinematic arm
on its table (:class:`lfdpipe.sim.arm.KinematicWorld`), the skim's iiwa over the dross
bath under physics (:mod:`lfdpipe.sim.skim_exec`). Every control tick the monitor
(the skim thesis' §2.2, §5.2.5, for any arm):

- measures the closest points between the arm (and its tool) and the scene's
  obstacles; a contact, or one predicted within ``margin_m``, stops the autonomous
  execution: event ``collision_stop`` ("handed back to the operator");
- limits each joint's commanded step to its velocity limit times the tick (the URDF's,
  or the ``[reproduce]`` setting) and measures the joints' peak speed against it: a
  trajectory faster than the arm can follow lags behind, and its tracking error and
  deviation warnings say so;
- computes the Mahalanobis distance of the executed position from the GMR mean with
  the GMR covariance; beyond ``deviation_limit`` (and ``min_deviation_m``) it records
  a ``deviation_warning`` (once per excursion) and execution continues.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import numpy.typing as npt

from lfdpipe.errors import InputError
from lfdpipe.io.rollouts import Event

__all__ = [
    "ArmWorld", "Trajectory", "Rollout", "Control", "execute", "envelope_distance",
    "MAX_TOOL_SPEED_MPS",
]  # fmt: skip

#: A bound on how fast any point of the arm or tool moves (m/s), for skipping monitor
#: ticks in which no contact is possible (the skim's demonstrations peak near 0.5 m/s).
MAX_TOOL_SPEED_MPS = 1.0

Array = npt.NDArray[np.float64]


class ArmWorld(Protocol):
    """An arm in its scene, as the executor drives it (one PyBullet client)."""

    #: the arm's movable joints, in command order
    n_joints: int
    #: the URDF's joint velocity limits (rad/s or m/s; inf where it gives none)
    velocity_limits: Array
    #: what the arm is, for messages (its URDF)
    urdf: str

    def start(self, pos: Array, quat: Array) -> Array:
        """Put the arm at the trajectory's first pose (however the world holds it); joints."""
        ...

    def joint_targets(self, pos: Array, quat: Array) -> Array:
        """Return joints (IK from the arm's state) that put the tool at ``pos``, ``quat``."""
        ...

    def command(self, q: Array) -> None:
        """Command the joints to ``q``."""
        ...

    def advance(self, dt: float) -> None:
        """Let ``dt`` seconds pass (the physics, or nothing for a kinematic arm)."""
        ...

    def joint_speeds(self) -> Array:
        """Return the joints' speeds now."""
        ...

    def tcp(self) -> Array:
        """Return the tool centre point (m) in the trajectory's frame."""
        ...

    def contacts(self, margin: float) -> list[tuple[str, float]]:
        """Return (obstacle, distance) of every arm or tool part within ``margin`` of one."""
        ...


@dataclass
class Trajectory:
    """What to execute: one row per control tick."""

    pos: Array  # (n, 3) commanded tool positions
    quat: Array  # (n, 4) commanded tool orientations, xyzw
    label: list[str]  # (n,) sub-task of each tick
    cov: Array | None = None  # (n, 3, 3) GMR covariance, for the deviation check
    mean: Array | None = None  # (n, 3) GMR mean the check refers to (default: pos)


@dataclass
class Rollout:
    """What happened."""

    t: Array
    commanded: Array
    executed: Array
    label: list[str]
    mahalanobis: Array
    events: list[Event] = field(default_factory=list)
    stopped: bool = False
    #: (n, 3, 3) the GMR covariance at each executed tick (the envelope), or None
    cov: Array | None = None
    #: per joint: the peak measured |joint speed| over its velocity limit
    joint_speed_use: list[float] = field(default_factory=list)
    #: per joint: the velocity limit the commands were held to (None: the URDF gives none)
    joint_speed_limits: list[float | None] = field(default_factory=list)


@dataclass(frozen=True)
class Control:
    """The executor's control rate, IK schedule and safety monitor.

    A deviation warning needs more than ``deviation_limit`` Mahalanobis distance from
    the GMR mean and more than ``min_deviation_m`` as well, so a GMR covariance that
    shrinks to millimetres at the frames does not flag IK tracking noise. ``ik_every``:
    solve IK every that many ticks and interpolate the joint targets linearly in between
    (the targets move a few millimetres per tick, so joint-space interpolation is exact
    to well under the IK's own error; see ``tests/bench/bench_skim_rollout.py``).
    ``reach_m > 0``: the monitor measures clearances up to that distance and, while
    everything is farther than one tick of motion at :data:`MAX_TOOL_SPEED_MPS` beyond
    ``margin_m``, skips the ticks in which no contact is possible.
    """

    rate_hz: float = 100.0
    margin_m: float = 0.0
    deviation_limit: float = 4.0
    min_deviation_m: float = 0.01
    ik_every: int = 1
    reach_m: float = 0.0
    #: per joint velocity limits (rad/s); empty: the URDF's
    joint_speed_limits: tuple[float, ...] = ()


class _JointTargets:
    """Joint targets per tick: IK every ``every`` ticks, linear in joint space between.

    Each key frame is solved from the arm's current state when the run reaches it.
    """

    def __init__(self, world: ArmWorld, traj: Trajectory, every: int) -> None:
        self.world, self.traj, self.every = world, traj, max(1, every)
        self.key_a = self.key_b = 0
        self.q_a = self.q_b = self._ik(0)

    def _ik(self, i: int) -> Array:
        return np.asarray(self.world.joint_targets(self.traj.pos[i], self.traj.quat[i]))

    def at(self, i: int) -> Array:
        """Return the joint targets of tick ``i`` (ticks are visited in order)."""
        if self.every == 1:
            return self._ik(i)
        n = len(self.traj.pos)
        if i >= self.key_b:  # the next key frame, solved from the current state
            self.key_a, self.q_a = self.key_b, self.q_b
            self.key_b = min(self.key_a + self.every, n - 1)
            if self.key_b > self.key_a:
                self.q_b = self._ik(self.key_b)
        u = (i - self.key_a) / (self.key_b - self.key_a) if self.key_b > self.key_a else 1.0
        return np.asarray((1.0 - u) * self.q_a + u * self.q_b)


def envelope_distance(d: Array, cov: Array) -> float:
    """Return the Mahalanobis length of the tool's offset ``d`` (3,) under a covariance (3, 3).

    The safety monitor's distance, here and in a frame-skill policy at run time.
    """
    return float(np.sqrt(max(float(d @ np.linalg.solve(cov, d)), 0.0)))


def _deviation(
    out: Rollout, traj: Trajectory, i: int, tcp: Array, dt_tick: float, limit: float,
    min_m: float, deviating: bool,
) -> bool:  # fmt: skip
    """Score tick ``i`` against the GMR envelope; warn when a deviation starts.

    Returns whether the tool is off now (beyond ``limit`` Mahalanobis and ``min_m``).
    """
    if traj.cov is None:
        return deviating
    ref = traj.pos if traj.mean is None else traj.mean
    d = tcp - ref[i]
    m = envelope_distance(d, traj.cov[i])
    out.mahalanobis[i] = m
    off = m > limit and float(np.linalg.norm(d)) > min_m
    if off and not deviating:
        out.events.append(
            {
                "t_s": round(i * dt_tick, 3),
                "kind": "deviation_warning",
                "subtask": traj.label[i],
                "mahalanobis": round(m, 2),
                "distance_m": round(float(np.linalg.norm(d)), 4),
            }
        )
    return off


def _monitor(
    world: ArmWorld, out: Rollout, traj: Trajectory, i: int, dt_tick: float, margin_m: float,
    reach_m: float,
) -> int:  # fmt: skip
    """Run the safety monitor at tick ``i``: stop on a (predicted) collision.

    Returns the next tick to check: with ``reach_m > 0`` the ticks in which no contact
    is possible (everything farther than that many ticks at :data:`MAX_TOOL_SPEED_MPS`
    beyond the margin) are skipped.
    """
    reach = max(margin_m, 0.0) + max(reach_m, 1e-4)
    hits = world.contacts(reach)
    close = [(k, dist) for k, dist in hits if dist <= margin_m]
    next_check = 0
    if reach_m > 0:
        clearance = min((dist for _, dist in hits), default=reach)
        free_ticks = int((clearance - margin_m) / (MAX_TOOL_SPEED_MPS * dt_tick))
        next_check = i + max(1, free_ticks)
    if close:
        kind, dist = min(close, key=lambda c: c[1])
        out.events.append(
            {
                "t_s": round(i * dt_tick, 3),
                "kind": "collision_stop",
                "subtask": traj.label[i],
                "obstacle": kind,
                "distance_m": round(dist, 4),
                "note": "autonomous execution stopped; handed back to the operator",
            }
        )
        out.stopped = True
    return next_check


def _speed_limits(world: ArmWorld, c: Control) -> Array:
    """Return the joints' velocity limits: the setting, else the URDF's (inf: none).

    Raises
    ------
    InputError
        When the setting names another number of joints than the arm has, or a limit
        is not positive.
    """
    limits = np.asarray(c.joint_speed_limits or world.velocity_limits, dtype=np.float64)
    if len(limits) != world.n_joints or not np.all(limits > 0):
        raise InputError(
            f"[reproduce] joint_speed_limits_dps: expected {world.n_joints} positive limits "
            f"(one per joint of {world.urdf}), got {len(limits)}: "
            f"{np.round(np.degrees(limits), 1).tolist()}"
        )
    return limits


def _append(out: Rollout, a: Trajectory, b: Trajectory, dt_tick: float) -> Trajectory:
    """Return ``a`` then ``b``, the rollout's arrays grown to match (``b`` not yet run).

    An operator's trajectory has no GMR envelope, so neither may the one it follows.
    """
    if a.cov is not None:
        raise ValueError("an operator's trajectory cannot follow one with a GMR envelope")
    traj = Trajectory(np.vstack([a.pos, b.pos]), np.vstack([a.quat, b.quat]), [*a.label, *b.label])
    m = len(b.pos)
    out.t = np.arange(len(traj.pos), dtype=np.float64) * dt_tick
    out.commanded, out.label = traj.pos, list(traj.label)
    out.executed = np.vstack([out.executed, np.full((m, 3), np.nan)])
    out.mahalanobis = np.r_[out.mahalanobis, np.full(m, np.nan)]
    return traj


def _trim(out: Rollout, traj: Trajectory) -> None:
    """Cut the rollout's arrays at the last executed tick (after a collision stop)."""
    if not math.isnan(out.executed[-1, 0]):
        return
    last = int(np.flatnonzero(~np.isnan(out.executed[:, 0]))[-1]) + 1
    out.t, out.commanded, out.executed = out.t[:last], traj.pos[:last], out.executed[:last]
    out.label, out.mahalanobis = out.label[:last], out.mahalanobis[:last]
    out.cov = None if traj.cov is None else traj.cov[:last]


#: What an operator working in closed loop is asked when the trajectory so far has been
#: executed: (ticks executed, the executed tool position) -> the next trajectory, or None.
More = Callable[[int, Array], "Trajectory | None"]


def execute(
    world: ArmWorld,
    traj: Trajectory,
    control: Control | None = None,
    more: More | None = None,
    on_tick: Callable[[int], None] | None = None,
) -> Rollout:
    """Follow ``traj`` on the arm behind the safety monitor; stop at a (predicted) collision.

    ``control`` sets the rate, IK schedule and monitor (:class:`Control`, its defaults
    when None). ``more``, an operator in closed loop: called whenever the trajectory so
    far has been executed; the trajectory it returns is executed next (without a GMR
    envelope), None ends the run. ``on_tick(i)`` is called after tick ``i``'s motion (a
    world's own measurements, such as the skim's dross counts).
    """
    c = control or Control()
    n = len(traj.pos)
    dt_tick = 1.0 / c.rate_hz
    executed = np.full((n, 3), np.nan)
    out = Rollout(
        np.arange(n, dtype=np.float64) * dt_tick, traj.pos, executed, list(traj.label),
        np.full(n, np.nan),
    )  # fmt: skip
    limits = _speed_limits(world, c)
    max_step = limits * dt_tick
    q_cmd = np.asarray(world.start(traj.pos[0], traj.quat[0]), dtype=np.float64)
    deviating = False
    next_check = 0
    targets = _JointTargets(world, traj, c.ik_every)
    peak = np.zeros(world.n_joints)
    i = -1
    while True:
        i += 1
        if i == n:
            nxt = None if more is None else more(i, executed[i - 1].copy())
            if nxt is None or not len(nxt.pos):
                break
            traj = targets.traj = _append(out, traj, nxt, dt_tick)
            executed, n = out.executed, len(traj.pos)
        q_cmd = q_cmd + np.clip(targets.at(i) - q_cmd, -max_step, max_step)
        world.command(q_cmd)
        world.advance(dt_tick)
        peak = np.maximum(peak, np.abs(world.joint_speeds()))
        tcp = world.tcp()
        executed[i] = tcp
        if on_tick is not None:
            on_tick(i)
        deviating = _deviation(
            out, traj, i, tcp, dt_tick, c.deviation_limit, c.min_deviation_m, deviating
        )
        if i < next_check:
            continue
        next_check = _monitor(world, out, traj, i, dt_tick, c.margin_m, c.reach_m)
        if out.stopped:
            break
    out.cov = traj.cov
    out.joint_speed_use = [round(float(v), 4) for v in peak / limits]
    out.joint_speed_limits = [round(float(v), 6) if np.isfinite(v) else None for v in limits]
    _trim(out, traj)
    return out
