"""Time-optimal retiming of a learned tool path under the arm's joint limits (TOPP-RA).

The learned path of each sub-task is kept; only its timing is computed anew. The joint
path is the arm's IK along the tool positions (:func:`joint_path`, a kinematic pass
from the first pose, as the executor follows it), and TOPP-RA (``toppra``: Pham & Pham,
"A new approach to time-optimal path parameterization based on reachability analysis",
IEEE T-RO 2018) finds the fastest timing along it under the joints' velocity and
acceleration limits (a fraction ``fraction`` of each, so the executor's own per-tick
step limit is not what bounds the motion). Each sub-task starts and ends at rest, as the
demonstrations do (the tool stops at a grasp, a placement). The retimed tool path is
the learned one read at the new times: positions and GMR covariances interpolated along
the path parameter, every tick labelled with its sub-task.

Waypoints where no joint moves (a rest) are dropped before retiming: a time-optimal
timing does not wait there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from lfdpipe.errors import InputError
from lfdpipe.sim.arm_exec import ArmWorld, Trajectory

__all__ = ["joint_path", "Retimed", "retime"]

Array = npt.NDArray[np.float64]

#: a waypoint whose joints all moved less than this (rad or m) from the last one is a rest
_STILL = 1e-6


def joint_path(world: ArmWorld, traj: Trajectory) -> Array:
    """Return the joints (n, dof) that put the tool on each tick of ``traj`` by IK.

    A kinematic pass (``world`` sets the joints it is commanded: a
    :class:`~lfdpipe.sim.arm.KinematicWorld`) from the trajectory's first pose, each
    solve from the last one's joints, as the executor follows the path.
    """
    q = [np.asarray(world.start(traj.pos[0], traj.quat[0]), dtype=np.float64)]
    for i in range(1, len(traj.pos)):
        qi = np.asarray(world.joint_targets(traj.pos[i], traj.quat[i]), dtype=np.float64)
        world.command(qi)
        q.append(qi)
    return np.asarray(q)


def _timing(q: Array, vel: Array, acc: Array) -> tuple[Array, Array, Array]:
    """Return TOPP-RA's gridpoints over ``q``'s path parameter (0..1), path speeds, times (s)."""
    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    ta.setup_logging("WARNING")
    path = ta.SplineInterpolator(np.linspace(0.0, 1.0, len(q)), q)
    pcs = [constraint.JointVelocityConstraint(vel), constraint.JointAccelerationConstraint(acc)]
    inst = algo.TOPPRA(pcs, path, parametrizer="ParametrizeConstAccel")
    inst.compute_parameterization(0.0, 0.0)
    data = inst.problem_data
    if data.sd_vec is None or data.gridpoints is None:
        raise InputError(
            f"[reproduce] timing: no timing of the learned path respects the joint limits "
            f"(TOPP-RA: {data.return_code})"
        )
    s = np.asarray(data.gridpoints, dtype=np.float64).ravel()
    sd = np.maximum(np.asarray(data.sd_vec, dtype=np.float64).ravel(), 0.0)
    dt = 2.0 * np.diff(s) / np.maximum(sd[:-1] + sd[1:], 1e-12)
    return s, sd, np.r_[0.0, np.cumsum(dt)]


def _param_at(s: Array, sd: Array, t: Array, times: Array) -> Array:
    """Return the path parameter at ``times``: constant path acceleration between gridpoints."""
    k = np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 2)
    ds = s[k + 1] - s[k]
    sdd = (sd[k + 1] ** 2 - sd[k] ** 2) / np.maximum(2.0 * ds, 1e-12)
    tau = np.clip(times - t[k], 0.0, t[k + 1] - t[k])
    return np.asarray(np.minimum(s[k] + sd[k] * tau + 0.5 * sdd * tau**2, s[k + 1]))


@dataclass(frozen=True)
class Retimed:
    """A retimed trajectory and, per sub-task, its times (s)."""

    traj: Trajectory
    #: per sub-task: demonstrated (the plan's), retimed (at ``fraction`` of the limits)
    #: and the time-optimal bound at the full limits
    times: dict[str, dict[str, float]]


def retime(
    traj: Trajectory, q: Array, vel: Array, acc: Array, fraction: float, rate_hz: float
) -> Retimed:
    """Return ``traj`` retimed time-optimally along its joint path ``q`` (per sub-task).

    ``vel`` and ``acc``: per joint velocity and acceleration limits; the timing uses
    ``fraction`` of each. The new trajectory is sampled at ``rate_hz``.
    """
    labels = np.asarray(traj.label, dtype=object)
    starts = [0, *np.flatnonzero(labels[1:] != labels[:-1]) + 1, len(labels)]
    pos, quat, cov, names = [], [], [], []
    times: dict[str, dict[str, float]] = {}
    for a, b in zip(starts[:-1], starts[1:], strict=True):
        name = str(labels[a])
        keep = [a] + [i for i in range(a + 1, b) if np.abs(q[i] - q[i - 1]).max() > _STILL]
        if len(keep) < 2:  # the sub-task does not move the arm: one tick
            s_new = np.zeros(1)
            bound = took = 0.0
        else:
            s, sd, t = _timing(q[keep], vel * fraction, acc * fraction)
            took = float(t[-1])
            bound = float(_timing(q[keep], vel, acc)[2][-1])
            n = max(2, int(np.ceil(took * rate_hz)) + 1)
            s_new = _param_at(s, sd, t, np.minimum(np.arange(n) / rate_hz, took))
        u = np.linspace(0.0, 1.0, len(keep))
        seg = traj.pos[keep]
        pos.append(np.column_stack([np.interp(s_new, u, seg[:, k]) for k in range(3)]))
        qs = traj.quat[keep]
        qi = np.column_stack([np.interp(s_new, u, qs[:, k]) for k in range(4)])
        quat.append(qi / np.linalg.norm(qi, axis=1, keepdims=True))  # nlerp: dense waypoints
        if traj.cov is not None:
            c = traj.cov[keep].reshape(len(keep), 9)
            cov.append(
                np.stack([np.interp(s_new, u, c[:, k]) for k in range(9)], axis=1).reshape(-1, 3, 3)
            )
        names += [name] * len(s_new)
        times[name] = {
            "demonstrated": round((b - a) / rate_hz, 3),
            "retimed": round(len(s_new) / rate_hz, 3),
            "time_optimal_bound": round(bound, 3),
        }
    out = Trajectory(np.vstack(pos), np.vstack(quat), names, np.vstack(cov) if cov else None)
    return Retimed(out, times)
