"""The skim's arm in its scene for the executor: the iiwa and scoop over the dross bath.

The arm follows the trajectory by IK and position control under physics (the family's
:class:`~lfdpipe.sim.arm.PhysicsWorld`, the bath's :class:`~lfdpipe.sim.skim.SkimWorld`
its :class:`~lfdpipe.sim.arm.SimArm`), as in the synthetic demonstrations (PyBullet's
damped, null-space IK with joint limits, 100 iterations: 0.05 mm median error here,
against FABRIK in the thesis - it is the solver
the scene already has, and accurate at this rate), behind the monitor of
:mod:`lfdpipe.sim.arm_exec`: the obstacles are the bath walls, the strip, the bucket and
the floor. What the skim adds is the dross: the balls in the bucket and spilled at the
end (and sampled over time with ``dross_every_s``), and what an operator working in
closed loop sees (:class:`Observation`).

The skim's trajectories give the scoop's orientation as a yaw about world z and a tilt
about the tool's x axis (:func:`lfdpipe.sim.skim.tool_quat_xyzw`); :meth:`Trajectory.tool`
is the executor's trajectory of it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from lfdpipe.sim import arm_exec
from lfdpipe.sim._bullet import bullet_client
from lfdpipe.sim.arm import KinematicWorld, PhysicsWorld
from lfdpipe.sim.arm_exec import Control
from lfdpipe.sim.retime import joint_path
from lfdpipe.sim.skim import SkimWorld, TaskFrames, tool_quat_xyzw
from lfdpipe.sim.skim_params import SkimScene

__all__ = ["Trajectory", "SkimRollout", "Observation", "execute", "scene_joint_path"]

Array = npt.NDArray[np.float64]

#: How long the arm is held at its start pose while the dross settles (s).
_SETTLE_S = 0.5


@dataclass
class Trajectory:
    """What to execute in the skim scene: one row per control tick."""

    pos: Array  # (n, 3) commanded tool positions, world
    yaw: Array  # (n,)
    tilt: Array  # (n,)
    label: list[str]  # (n,) sub-task of each tick
    cov: Array | None = None  # (n, 3, 3) GMR covariance, for the deviation check
    mean: Array | None = None  # (n, 3) GMR mean the check refers to (default: pos)

    def tool(self) -> arm_exec.Trajectory:
        """Return the executor's trajectory: the scoop's orientation as quaternions."""
        quat = np.array(
            [tool_quat_xyzw(float(y), float(t)) for y, t in zip(self.yaw, self.tilt, strict=True)]
        ).reshape(-1, 4)
        return arm_exec.Trajectory(self.pos, quat, list(self.label), self.cov, self.mean)


@dataclass
class SkimRollout(arm_exec.Rollout):
    """What happened, with the dross: balls in the bucket and spilled, over time."""

    balls_in_bucket: int = 0
    balls_spilled: int = 0
    dross: list[tuple[float, int, int]] = field(default_factory=list)


@dataclass(frozen=True)
class Observation:
    """What an operator working in closed loop sees when a trajectory has been executed."""

    tick: int  # control ticks executed so far
    tcp: Array  # (3,) the executed tool position
    yaw: float  # the last commanded yaw and tilt (rad)
    tilt: float
    balls: Array  # (n_balls, 3) dross positions
    in_bucket: npt.NDArray[np.bool_]  # (n_balls,) which of them lie in the bucket


def scene_joint_path(
    scene: SkimScene, frames: TaskFrames, traj: arm_exec.Trajectory, every: int
) -> tuple[Array, Array]:
    """Return the retimer's joint path in the scene (no dross) and the URDF's velocity limits.

    The joints put the scoop on each tick of ``traj`` (the executor's: :meth:`Trajectory.tool`;
    IK every ``every`` ticks, teleported).
    """
    with bullet_client(False) as cid:
        world = SkimWorld(cid, scene, frames, np.random.default_rng(0), balls=False)
        return joint_path(KinematicWorld(world), traj, every), world.velocity_limits


def _dross_count(world: SkimWorld, scene: SkimScene) -> tuple[int, int]:
    """Balls in the bucket, and balls spilled (fallen below the bath, not in the bucket)."""
    xyz = world.ball_positions()
    inside = world.in_bucket(xyz)
    fallen = xyz[:, 2] < scene.zinc_level_m - 0.1
    return int(inside.sum()), int((fallen & ~inside).sum())


def execute(
    scene: SkimScene,
    frames: TaskFrames,
    traj: Trajectory,
    rng: np.random.Generator,
    control: Control | None = None,
    balls: bool = True,
    gui: bool = False,
    dross_every_s: float = 0.0,
    more: Callable[[Observation], Trajectory | None] | None = None,
) -> SkimRollout:
    """Follow ``traj`` on the arm in the skim scene behind the safety monitor.

    ``control`` sets the rate, IK schedule and monitor (:class:`Control`, its defaults
    when None); ``dross_every_s > 0`` samples (t, balls in the bucket, balls spilled)
    that often. ``more``, an operator in closed loop: called whenever the trajectory so
    far has been executed, with what it sees then (:class:`Observation`); the trajectory
    it returns is executed next (without a GMR envelope), None ends the run.
    """
    c = control or Control()
    dt_tick = 1.0 / c.rate_hz
    dross: list[tuple[float, int, int]] = []
    with bullet_client(gui) as cid:
        world = SkimWorld(cid, scene, frames, rng, balls=balls, carry=True)
        last = [(float(traj.yaw[-1]), float(traj.tilt[-1]))]

        def operator(tick: int, tcp: Array) -> arm_exec.Trajectory | None:
            if more is None:
                return None
            xyz = world.ball_positions() if world.balls else np.zeros((0, 3))
            nxt = more(Observation(tick, tcp, *last[0], xyz, world.in_bucket(xyz)))
            if nxt is None or not len(nxt.pos):
                return None
            last[0] = (float(nxt.yaw[-1]), float(nxt.tilt[-1]))
            return nxt.tool()

        every = max(1, round(dross_every_s * c.rate_hz))

        def sample(i: int) -> None:
            if i % every == 0:
                dross.append((i * dt_tick, *_dross_count(world, scene)))

        sampling = dross_every_s > 0 and bool(world.balls)
        arm = PhysicsWorld(world, scene.time_step_s, _SETTLE_S)
        ro = arm_exec.execute(arm, traj.tool(), c, operator, sample if sampling else None)
        out = SkimRollout(**vars(ro))
        if world.balls:
            out.balls_in_bucket, out.balls_spilled = _dross_count(world, scene)
            if dross_every_s > 0:
                done = int(np.count_nonzero(~np.isnan(out.executed[:, 0])))
                dross.append((done * dt_tick, out.balls_in_bucket, out.balls_spilled))
    out.dross = dross
    return out
