"""Time-optimal retiming of a learned tool path under the arm's and the task's limits (TOPP-RA).

The learned path of each sub-task is kept; only its timing is computed anew. The joint
path is the arm's IK along the tool positions (:func:`joint_path`, a kinematic pass
from the first pose, as the executor follows it), and TOPP-RA (``toppra``: Pham & Pham,
"A new approach to time-optimal path parameterization based on reachability analysis",
IEEE T-RO 2018) finds the fastest timing along it under the joints' velocity and
acceleration limits (a fraction ``fraction`` of each, so the executor's own per-tick
step limit is not what bounds the motion) and, per sub-task, the task's own limits on
the tool (:class:`ToolLimits`: its speed, its acceleration, how fast it turns). Each
sub-task starts and ends at rest, as the demonstrations do (the tool stops at a grasp,
a placement). The retimed tool path is the learned one read at the new times: the
positions on the spline TOPP-RA timed, orientations and GMR covariances interpolated
along the path parameter, every tick labelled with its sub-task.

The tool's limits enter TOPP-RA as coordinates of the path beside the joints: the tool
position, its arc length and horizontal arc length (whose rates are the tool's speeds)
and its turned angle (whose rate is its angular speed), so a speed bound is a velocity
bound on one coordinate. The tool's acceleration ``p'(s) s'' + p''(s) s'^2`` is a
second-order constraint on the position coordinates, bounded along 26 directions (a
cube's faces, edges and corners) at ``cos`` of their widest gap times the limit: every
acceleration inside that polytope is within the limit in norm. (Bounding the speeds'
squares as second-order constraints instead left TOPP-RA's controllable sets
uncomputable along the raking stroke.)

Waypoints where no joint moves (a rest) are dropped before retiming: a time-optimal
timing does not wait there.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import NotRequired, TypedDict

import numpy as np
import numpy.typing as npt

from lfdpipe.errors import InputError
from lfdpipe.sim.arm_exec import ArmWorld, Trajectory

__all__ = ["ToolLimits", "joint_path", "Retimed", "SubtaskTiming", "retime", "CONSTRAINTS"]

Array = npt.NDArray[np.float64]

#: a waypoint whose joints all moved less than this (rad or m) from the last one is a rest
_STILL = 1e-6
#: the bound of a coordinate TOPP-RA need not limit (a tool position's own speed)
_FREE = 1e6
#: the constraints a retimed timing can ride, in the order the report names them
CONSTRAINTS = (
    "joint_speed", "joint_accel", "tool_speed", "tool_horizontal_speed", "tool_accel", "tool_turn",
)  # fmt: skip
#: TOPP-RA's gridpoints: one per tick of the sub-task (evenly spaced, between these
#: bounds), doubled up to _GRID_TRIES times while its solution stalls (:func:`_stalled`).
#: Its own proposal (about 100 points) once left 1.3e-4 of path speed one point before a
#: sub-task's end where the limits allow 2: a 1.4 s move timed at 468 s; on the waypoints
#: alone (every 5 ticks) one tick of the raking stroke ran 35 % over its speed bound
_GRID_MAX = 3000
_GRID_MIN = 100
_GRID_TRIES = 4
#: samples of the position spline per waypoint for its arc lengths
_ARC_SUBSTEPS = 8
#: a constraint used to this fraction of its bound at a gridpoint is the active one there
_ACTIVE = 0.97


def _directions() -> tuple[Array, float]:
    """Return the 26 unit directions of a cube's faces, edges, corners; cos of the widest gap.

    The direction farthest from all 26 is equidistant from a face's, an adjacent edge's
    and their corner's (27.6 deg from each).
    """
    d = np.array([v for v in itertools.product((-1, 0, 1), repeat=3) if any(v)], dtype=np.float64)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    face, edge = np.eye(3)[0], np.r_[1.0, 1.0, 0.0] / math.sqrt(2)
    corner = np.ones(3) / math.sqrt(3)
    far = np.cross(face - edge, face - corner)
    return d, float(abs(face @ far) / np.linalg.norm(far))


_DIRS, _COS = _directions()


@dataclass(frozen=True)
class ToolLimits:
    """What a sub-task asks of the tool's motion: bounds on its speed, acceleration, turning."""

    speed_mps: float = math.inf
    #: the speed in the world's horizontal plane (a scoop raking through a bath)
    horizontal_speed_mps: float = math.inf
    accel_mps2: float = math.inf
    turn_dps: float = math.inf


def joint_path(world: ArmWorld, traj: Trajectory, every: int = 1) -> Array:
    """Return the joints (n, dof) that put the tool on the ticks of ``traj`` by IK.

    A kinematic pass (``world`` sets the joints it is commanded: a
    :class:`~lfdpipe.sim.arm.KinematicWorld`) from the trajectory's first pose, each
    solve from the last one's joints, as the executor follows the path: every ``every``
    ticks, and at each sub-task's first and last tick; the rows between are NaN (the
    retimer's waypoints are the solved ticks: joints interpolated between them would
    kink the path it differentiates).
    """
    n = len(traj.pos)
    labels = np.asarray(traj.label, dtype=object)
    edges = np.flatnonzero(labels[1:] != labels[:-1]) if n > 1 else np.array([], dtype=int)
    at = sorted({*range(0, n, max(1, every)), n - 1, *edges.tolist(), *(edges + 1).tolist()})
    q = np.full((n, world.n_joints), np.nan)
    q[0] = np.asarray(world.start(traj.pos[0], traj.quat[0]), dtype=np.float64)
    for i in at[1:]:
        qi = np.asarray(world.joint_targets(traj.pos[i], traj.quat[i]), dtype=np.float64)
        world.command(qi)
        q[i] = qi
    return q


def _turned(quat: Array) -> Array:
    """Return the angle (rad) the orientation has turned through along ``quat`` (xyzw), summed."""
    dots = np.abs(np.sum(quat[1:] * quat[:-1], axis=1))
    return np.asarray(
        np.r_[0.0, np.cumsum(2.0 * np.arccos(np.clip(dots, 0.0, 1.0)))], dtype=np.float64
    )


@dataclass(frozen=True)
class _Path:
    """One sub-task's path for TOPP-RA: the joints, then the tool's position, arc lengths, angle."""

    cols: Array  # (m, n + 6): joints, x, y, z, arc length, horizontal arc length, angle
    n: int  # joints
    u: Array  # (m,) the path parameter of each waypoint (0..1): its tick over the sub-task's
    span: float  # ticks from the first waypoint to the last

    @staticmethod
    def of(q: Array, pos: Array, quat: Array, ticks: Array) -> _Path:
        """Return the path through waypoints at ``ticks`` (the parameter goes with the tick).

        Spaced by tick, not by count: waypoints solved every few ticks and at the
        sub-task's ends would otherwise kink the spline where the spacing changes.
        """
        from scipy.interpolate import CubicSpline

        span = max(float(ticks[-1] - ticks[0]), 1.0)
        u = (ticks - ticks[0]) / span
        # the arc lengths of the spline the positions follow (not of the chords between
        # waypoints: where the spline bends between them it is longer, and a speed bound
        # on the chords' length let one tick of the raking stroke run 19 % over)
        fine = np.linspace(0.0, 1.0, max(len(u), 1) * _ARC_SUBSTEPS)
        dense = CubicSpline(u, pos)(fine)  # as toppra's SplineInterpolator (not-a-knot)
        step = np.diff(dense, axis=0)
        arc = np.interp(u, fine, np.r_[0.0, np.cumsum(np.linalg.norm(step, axis=1))])
        flat = np.interp(u, fine, np.r_[0.0, np.cumsum(np.linalg.norm(step[:, :2], axis=1))])
        return _Path(np.column_stack([q, pos, arc, flat, _turned(quat)]), q.shape[1], u, span)


def _limits(p: _Path, vel: Array, acc: Array, tool: ToolLimits) -> tuple[Array, Array, ToolLimits]:
    """Return the velocity and acceleration bound of every path coordinate, and the tool's."""
    v = np.r_[
        vel, [_FREE] * 3, min(tool.speed_mps, _FREE), min(tool.horizontal_speed_mps, _FREE),
        min(math.radians(tool.turn_dps), _FREE),
    ]  # fmt: skip
    return v, np.r_[acc, [_FREE] * 6], tool


def _tool_constraint(n: int, dof: int, tool: ToolLimits) -> object | None:
    """Return TOPP-RA's second-order constraint of the tool's acceleration, or None.

    With ``q`` the path's coordinates (the tool's position at ``n..n+2``), the
    acceleration ``q''`` of the position along 26 directions (:data:`_DIRS`).
    """
    import toppra.constraint as constraint

    if not math.isfinite(tool.accel_mps2):
        return None
    g = np.full(len(_DIRS), tool.accel_mps2 * _COS)
    out: object = constraint.SecondOrderConstraint(
        lambda _q, _qd, qdd: _DIRS @ qdd[n : n + 3], lambda _q: np.eye(len(g)),
        lambda _q: g, dof, discretization_scheme=constraint.DiscretizationType.Interpolation,
    )  # fmt: skip
    return out


def _stalled(sd: Array, k: Array) -> bool:
    """Return whether the path speed all but stops where its controllable set lets it run.

    TOPP-RA's forward pass on a coarse grid can leave a path speed of 1e-4 one gridpoint
    before a sub-task's end where the controllable set allows 0.3: a 0.7 s move timed
    at 352 s (reach's place, 69 gridpoints; on 100 or more it is 0.72 s).
    """
    x = np.asarray(sd, dtype=np.float64).ravel() ** 2
    top = np.asarray(k, dtype=np.float64)[:, 1]
    inner = slice(1, len(x) - 1)
    return bool(np.any((x[inner] < 1e-4 * top[inner]) & (top[inner] > 1e-9)))


def _timing(
    p: _Path, vel: Array, acc: Array, tool: ToolLimits
) -> tuple[object, Array, Array, Array]:
    """Return the spline, TOPP-RA's gridpoints over the path parameter (0..1), speeds, times."""
    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    ta.setup_logging("WARNING")
    path = ta.SplineInterpolator(p.u, p.cols)
    pcs = [constraint.JointVelocityConstraint(vel), constraint.JointAccelerationConstraint(acc)]
    extra = _tool_constraint(p.n, p.cols.shape[1], tool)
    if extra is not None:
        pcs.append(extra)
    # a gridpoint per tick of the sub-task (at least _GRID_MIN, at most _GRID_MAX), doubled
    # while TOPP-RA's forward pass stalls inside its own controllable sets (_stalled)
    n_grid = min(max(round(float(p.span)) + 1, len(p.u), _GRID_MIN), _GRID_MAX)
    for _ in range(_GRID_TRIES):
        inst = algo.TOPPRA(
            pcs,
            path,
            gridpoints=np.linspace(0.0, 1.0, n_grid),
            parametrizer="ParametrizeConstAccel",
        )
        inst.compute_parameterization(0.0, 0.0)
        data = inst.problem_data
        if data.sd_vec is None or data.gridpoints is None:
            raise InputError(
                f"[reproduce] timing: no timing of the learned path respects the limits "
                f"(TOPP-RA: {data.return_code})"
            )
        if not _stalled(np.asarray(data.sd_vec), np.asarray(data.K)) or n_grid >= _GRID_MAX:
            break
        n_grid = min(2 * n_grid - 1, _GRID_MAX)
    s = np.asarray(data.gridpoints, dtype=np.float64).ravel()
    sd = np.maximum(np.asarray(data.sd_vec, dtype=np.float64).ravel(), 0.0)
    dt = 2.0 * np.diff(s) / np.maximum(sd[:-1] + sd[1:], 1e-12)
    return path, s, sd, np.r_[0.0, np.cumsum(dt)]


def _param_at(s: Array, sd: Array, t: Array, times: Array) -> Array:
    """Return the path parameter at ``times``: constant path acceleration between gridpoints."""
    k = np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 2)
    ds = s[k + 1] - s[k]
    sdd = (sd[k + 1] ** 2 - sd[k] ** 2) / np.maximum(2.0 * ds, 1e-12)
    tau = np.clip(times - t[k], 0.0, t[k + 1] - t[k])
    return np.asarray(np.minimum(s[k] + sd[k] * tau + 0.5 * sdd * tau**2, s[k + 1]))


def _uses(
    path: object, p: _Path, s: Array, sd: Array, vel: Array, acc: Array, tool: ToolLimits
) -> dict[str, Array]:
    """Return, at each gridpoint, each constraint's use: its value over its bound (0: unbounded)."""
    ps = np.asarray(path(s, 1))  # type: ignore[operator]
    pss = np.asarray(path(s, 2))  # type: ignore[operator]
    sdd = np.r_[(sd[1:] ** 2 - sd[:-1] ** 2) / np.maximum(2.0 * np.diff(s), 1e-12), 0.0]
    n = p.n
    qd = ps[:, :n] * sd[:, None]
    qdd = ps[:, :n] * sdd[:, None] + pss[:, :n] * (sd**2)[:, None]
    tool_a = ps[:, n : n + 3] * sdd[:, None] + pss[:, n : n + 3] * (sd**2)[:, None]

    def over(x: Array, bound: float) -> Array:
        return x / bound if math.isfinite(bound) else np.zeros_like(x)

    return {
        "joint_speed": np.max(np.abs(qd) / vel, axis=1),
        "joint_accel": np.max(np.abs(qdd) / acc, axis=1),
        "tool_speed": over(np.abs(ps[:, n + 3]) * sd, tool.speed_mps),
        # the bound TOPP-RA holds: the polytope's (the norm is within it: peak_use reports it)
        "tool_accel": over(np.max(tool_a @ _DIRS.T, axis=1) / _COS, tool.accel_mps2),
        "tool_horizontal_speed": over(np.abs(ps[:, n + 4]) * sd, tool.horizontal_speed_mps),
        "tool_turn": over(np.abs(ps[:, n + 5]) * sd, math.radians(tool.turn_dps)),
    }


def _peak_accel(path: object, p: _Path, s: Array, sd: Array, tool: ToolLimits) -> float:
    """Return the tool's peak acceleration (norm) over its bound (0: unbounded)."""
    if not math.isfinite(tool.accel_mps2):
        return 0.0
    ps = np.asarray(path(s, 1))[:, p.n : p.n + 3]  # type: ignore[operator]
    pss = np.asarray(path(s, 2))[:, p.n : p.n + 3]  # type: ignore[operator]
    sdd = np.r_[(sd[1:] ** 2 - sd[:-1] ** 2) / np.maximum(2.0 * np.diff(s), 1e-12), 0.0]
    a = ps * sdd[:, None] + pss * (sd**2)[:, None]
    return float(np.max(np.linalg.norm(a, axis=1))) / tool.accel_mps2


def _active(uses: dict[str, Array], t: Array) -> dict[str, float]:
    """Return the share of the retimed time (0..1) in which each constraint is the active one."""
    stack = np.stack([uses[c] for c in CONSTRAINTS])
    top = np.argmax(stack, axis=0)
    riding = np.max(stack, axis=0) >= _ACTIVE
    dt = np.r_[np.diff(t), 0.0]
    total = max(float(t[-1]), 1e-12)
    return {
        c: round(float(dt[(top == k) & riding].sum()) / total, 3) for k, c in enumerate(CONSTRAINTS)
    }


def _waypoints(q: Array, a: int, b: int) -> list[int]:
    """Return the ticks of ``a..b-1`` that are the retimer's waypoints: solved, and moving.

    A solved tick (finite joints) where no joint moved from the last waypoint is a rest,
    and left out.
    """
    keep = [a]
    for i in range(a + 1, b):
        if np.isfinite(q[i, 0]) and np.abs(q[i] - q[keep[-1]]).max() > _STILL:
            keep.append(i)
    return keep


class SubtaskTiming(TypedDict):
    """One sub-task's times (s): demonstrated (the plan's), retimed, its bounds.

    ``retimed`` at the fraction of the joint limits and the task's limits,
    ``time_optimal_bound`` at the joints' full limits alone, ``bound_all`` with the
    task's limits too; where the arm moves, the share of the retimed time each
    constraint is active (``active``) and each one's peak use of its bound (``peak_use``).
    """

    demonstrated: float
    retimed: float
    time_optimal_bound: float
    bound_all: float
    active: NotRequired[dict[str, float]]
    peak_use: NotRequired[dict[str, float]]


@dataclass(frozen=True)
class Retimed:
    """A retimed trajectory and, per sub-task, its times (s) and what bounds them."""

    traj: Trajectory
    #: per sub-task: its times and what bounds them
    times: dict[str, SubtaskTiming]
    #: per tick of ``traj``: the retimed parameter's extra channels (``extra``), resampled
    extra: dict[str, Array]


def retime(
    traj: Trajectory, q: Array, vel: Array, acc: Array, fraction: float, rate_hz: float,
    tool: dict[str, ToolLimits] | None = None, extra: dict[str, Array] | None = None,
) -> Retimed:  # fmt: skip
    """Return ``traj`` retimed time-optimally along its joint path ``q`` (per sub-task).

    ``vel`` and ``acc``: per joint velocity and acceleration limits; the timing uses
    ``fraction`` of each. ``tool``: a sub-task's limits on the tool (by name; none for
    the others). ``extra``: per tick channels of ``traj`` (a yaw, a tilt) read at the
    new times too. The new trajectory is sampled at ``rate_hz``.
    """
    labels = np.asarray(traj.label, dtype=object)
    starts = [0, *np.flatnonzero(labels[1:] != labels[:-1]) + 1, len(labels)]
    pos, quat, cov, names = [], [], [], []
    more: dict[str, list[Array]] = {k: [] for k in extra or {}}
    times: dict[str, SubtaskTiming] = {}
    for a, b in zip(starts[:-1], starts[1:], strict=True):
        name = str(labels[a])
        lim = (tool or {}).get(name, ToolLimits())
        keep = _waypoints(q, a, b)
        shown = round((b - a) / rate_hz, 3)
        rec: SubtaskTiming
        if len(keep) < 2:  # the sub-task does not move the arm: one tick
            s_new = np.zeros(1)
            seg_pos = traj.pos[keep]
            rec = {"demonstrated": shown, "retimed": round(1 / rate_hz, 3),
                   "time_optimal_bound": 0.0, "bound_all": 0.0}  # fmt: skip
        else:
            p = _Path.of(q[keep], traj.pos[keep], traj.quat[keep], np.asarray(keep, dtype=float))
            path, s, sd, t = _timing(p, *_limits(p, vel * fraction, acc * fraction, lim))
            took = float(t[-1])
            free = ToolLimits()
            bound = float(_timing(p, *_limits(p, vel, acc, free))[3][-1])
            bound_all = (
                bound if lim == free else float(_timing(p, *_limits(p, vel, acc, lim))[3][-1])
            )
            n = max(2, int(np.ceil(took * rate_hz)) + 1)
            s_new = _param_at(s, sd, t, np.minimum(np.arange(n) / rate_hz, took))
            seg_pos = np.asarray(path(s_new))[:, p.n : p.n + 3]  # type: ignore[operator]
            uses = _uses(path, p, s, sd, vel * fraction, acc * fraction, lim)
            full = {"joint_speed": fraction, "joint_accel": fraction}
            peak = {c: float(np.max(u)) * full.get(c, 1.0) for c, u in uses.items()}
            peak["tool_accel"] = _peak_accel(path, p, s, sd, lim)
            rec = {
                "demonstrated": shown,
                "retimed": round(len(s_new) / rate_hz, 3),
                "time_optimal_bound": round(bound, 3),
                "bound_all": round(bound_all, 3),
                "active": _active(uses, t),
                "peak_use": {c: round(v, 4) for c, v in peak.items()},
            }
        u = (np.asarray(keep, dtype=float) - a) / max(float(keep[-1] - a), 1.0)
        pos.append(seg_pos if len(keep) >= 2 else np.repeat(seg_pos, len(s_new), axis=0))
        qs = traj.quat[keep]
        qi = np.column_stack([np.interp(s_new, u, qs[:, k]) for k in range(4)])
        quat.append(qi / np.linalg.norm(qi, axis=1, keepdims=True))  # nlerp: dense waypoints
        if traj.cov is not None:
            c = traj.cov[keep].reshape(len(keep), 9)
            cov.append(
                np.stack([np.interp(s_new, u, c[:, k]) for k in range(9)], axis=1).reshape(-1, 3, 3)
            )
        for k, ch in (extra or {}).items():
            more[k].append(np.interp(s_new, u, np.asarray(ch, dtype=np.float64)[keep]))
        names += [name] * len(s_new)
        times[name] = rec
    out = Trajectory(np.vstack(pos), np.vstack(quat), names, np.vstack(cov) if cov else None)
    return Retimed(out, times, {k: np.concatenate(v) for k, v in more.items()})
