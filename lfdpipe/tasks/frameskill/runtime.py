"""The frame-skill policy at run time: the tool's pose and the frames in, the next target out.

:class:`FrameSkillPolicy` is what ``lfd reproduce``'s closed loop plans with: for the
task frames' poses it conditions every sub-task's TP-GMM on them and GMR gives the tool's
path and its covariance at the control rate (:meth:`FrameSkillPolicy.plan`), timed as
the closed loop times it (:meth:`FrameSkillPolicy.cycle`: with ``timing =
"time_optimal"`` retimed by TOPP-RA along the joint path the config's arm takes in that
placement). :meth:`FrameSkillPolicy.act` reads that cycle at the observation's time:
the target of the next control tick, its covariance and sub-task, and the safety
monitor's Mahalanobis distance of the tool from where the skill has it now - the same
distance the executor's monitor measures (:func:`~lfdpipe.sim.arm_exec.envelope_distance`).

The frames come with the first observation of a run; an observation whose frames moved
more than ``reproduce.tolerance_m`` (or 1 degree) from those planned for is planned for
again, the skill going on at the same time along the new path.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from lfdpipe.errors import ObservationError
from lfdpipe.io.urdf import resolve_urdf
from lfdpipe.sim._bullet import bullet_client
from lfdpipe.sim.arm import ArmScene, KinematicWorld
from lfdpipe.sim.arm_exec import Trajectory, envelope_distance
from lfdpipe.sim.retime import joint_path
from lfdpipe.tasks.frameskill.config import WORLD, FrameSkillConfig
from lfdpipe.tasks.frameskill.cycles import Cycle, retime_cycle, retimings
from lfdpipe.tasks.frameskill.features import IDENTITY
from lfdpipe.tasks.frameskill.fit import FrameSkillMeta
from lfdpipe.tasks.frameskill.plan import plan_skill
from lfdpipe.tasks.frameskill.scenes import Scene
from lfdpipe.tasks.frameskill.synth import arm_scene

__all__ = [
    "FrameSkillPolicy", "ToolObservation", "ToolDecision", "tabletop_plan", "placement_joint_path",
]  # fmt: skip

Array = npt.NDArray[np.float64]

#: A frame turned more than this (deg) from the pose planned for is planned for again.
_REPLAN_DEG = 1.0


@dataclass(frozen=True)
class ToolObservation:
    """One observation: its time (s), the tool's position (m, world), the frames' poses.

    ``frames`` maps each task frame the model uses to its pose ``[x, y, z, qw, qx, qy,
    qz]`` (m, world; a unit quaternion); the first observation of a run needs them,
    later ones may leave them out (None: where they were).
    """

    t_s: float
    position_m: npt.ArrayLike
    frames: Mapping[str, npt.ArrayLike] | None = None


@dataclass(frozen=True)
class ToolDecision:
    """The skill at one observation: the next tick's target and how far the tool is off.

    ``tick``: the control tick the observation's time falls on (from the run's first
    observation, at ``extract.rate_hz``); ``target_m``, ``target_quat_xyzw``,
    ``covariance`` (GMR, 3 x 3) and ``subtask`` are those of the next tick, held at the
    last once the skill is ``done``. ``expected_m``: where the skill has the tool now (the
    monitor's reference); ``mahalanobis``: the tool's distance from it under the GMR
    covariance; ``deviation_warning`` beyond ``reproduce.deviation_limit`` and
    ``reproduce.deviation_min_m`` together (the executor's monitor).
    """

    t_s: float
    tick: int
    subtask: str
    target_m: Array
    target_quat_xyzw: Array
    covariance: Array
    expected_m: Array
    mahalanobis: float
    deviation_warning: bool
    done: bool


def tabletop_plan(
    cfg: FrameSkillConfig, arrays: dict[str, np.ndarray], meta: FrameSkillMeta,
    poses: dict[str, np.ndarray], world_only: bool,
) -> Trajectory:  # fmt: skip
    """Return the skill's plan for the frames' ``poses``, the demonstrated orientation held."""
    rate = cfg.extract.rate_hz
    plan = plan_skill(arrays, meta, poses, list(arrays["durations"]), rate, world_only=world_only)
    q = arrays["orientation"]
    q_xyzw = np.array([q[1], q[2], q[3], q[0]], dtype=np.float64)
    return Trajectory(plan.pos, np.tile(q_xyzw, (len(plan.pos), 1)), list(plan.labels), plan.cov)


def placement_joint_path(
    cfg: FrameSkillConfig, scene: Scene[None], plan: Cycle
) -> tuple[np.ndarray, np.ndarray]:
    """Return the plan's joint path in the placement by IK, and the URDF's velocity limits."""
    with bullet_client() as cid:
        world = KinematicWorld(ArmScene(*arm_scene(cfg, cid, scene.pose)))
        return joint_path(world, plan.traj), world.velocity_limits


class FrameSkillPolicy:
    """A fitted frame skill that drives the tool: :meth:`reset`, then :meth:`act`.

    Parameters
    ----------
    cfg : FrameSkillConfig
        The config the model drives with (its arm, its timing, its monitor).
    arrays, meta : the stored model's arrays and ``model.json``.
    """

    def __init__(
        self, cfg: FrameSkillConfig, arrays: dict[str, np.ndarray], meta: FrameSkillMeta
    ) -> None:
        self.cfg, self.arrays, self.meta = cfg, arrays, meta
        self.frames = sorted(
            {f for sub in meta["subtasks"].values() for f in sub["frames"] if f != WORLD}
        )
        self.rate_hz = cfg.extract.rate_hz
        self.control = cfg.reproduce.control(self.rate_hz)
        self.reset()

    def plan(self, poses: Mapping[str, np.ndarray], world_only: bool = False) -> Trajectory:
        """Return the skill's TP-GMR plan for the frames' poses (``world_only``: plain GMR)."""
        return tabletop_plan(self.cfg, self.arrays, self.meta, _with_world(poses), world_only)

    def cycle(self, poses: Mapping[str, np.ndarray]) -> Cycle:
        """Return the plan timed as the closed loop times it in that placement.

        ``timing = "time_optimal"``: retimed along the arm's joint path there under the
        limits of ``[reproduce]`` (with ``reproduce.sweep_limit``, its configured value:
        ``--set`` the one the sweep chose).
        """
        r = self.cfg.reproduce
        plan = Cycle(self.plan(poses))
        if r.timing != "time_optimal":
            return plan
        scene: Scene[None] = Scene("policy", "deployment", _with_world(poses))
        path = placement_joint_path(self.cfg, scene, plan)
        urdf = str(resolve_urdf(self.cfg.robot.urdf, Path(self.cfg.source).parent))
        (rt,) = retimings(r, [plan.traj], [path], urdf, self.rate_hz, [plan.extra])
        return retime_cycle(rt)

    @property
    def planned(self) -> Cycle | None:
        """The cycle the run follows (None before its first observation)."""
        return self._cycle

    def reset(self) -> None:
        """Forget the run: the next :meth:`act` starts a new cycle with its frames."""
        self._cycle: Cycle | None = None
        self._poses: dict[str, np.ndarray] = {}
        self._t0: float | None = None
        self._last = -math.inf

    def start(self, frames: Mapping[str, npt.ArrayLike]) -> Cycle:
        """Start a run for the frames' poses: plan it and return its cycle.

        The run's first :meth:`act` may then leave the frames out; its time is the
        run's start.

        Raises
        ------
        ObservationError
            A frame missing, of another shape, not finite, or not a unit quaternion.
        """
        self.reset()
        self._poses = self._frame_poses(frames, "the run's frames")
        self._cycle = self.cycle(self._poses)
        return self._cycle

    def _check(self, obs: ToolObservation) -> tuple[Array, dict[str, np.ndarray] | None]:
        t = obs.t_s
        if not isinstance(t, numbers.Real) or not math.isfinite(t):
            raise ObservationError(f"tool observation t_s is {t!r}; expected a finite number")
        if t < self._last:
            raise ObservationError(
                f"tool observation at t_s {t:.6f} is older than the last ({self._last:.6f} s)"
            )
        pos = _finite(obs.position_m, (3,), f"tool observation at t_s {t:.6f}: position_m")
        if obs.frames is None:
            if self._cycle is None:
                raise ObservationError(
                    f"tool observation at t_s {t:.6f} has no frames; the first of a run needs "
                    f"the pose of every frame the skill uses ({', '.join(self.frames)})"
                )
            return pos, None
        return pos, self._frame_poses(obs.frames, f"tool observation at t_s {t:.6f}")

    def _frame_poses(self, frames: Mapping[str, npt.ArrayLike], where: str) -> dict[str, Array]:
        poses = {}
        for name in self.frames:
            if name not in frames:
                raise ObservationError(
                    f"{where}: no pose of frame {name!r}; the skill uses {', '.join(self.frames)}"
                )
            p = _finite(frames[name], (7,), f"{where}: frame {name}")
            norm = float(np.linalg.norm(p[3:]))
            if abs(norm - 1.0) > 1e-3:
                raise ObservationError(
                    f"{where}: frame {name}'s quaternion has norm {norm:.4f}; expected a unit "
                    "quaternion [qw, qx, qy, qz]"
                )
            poses[name] = p
        return poses

    def _moved(self, poses: dict[str, np.ndarray]) -> bool:
        tol = self.cfg.reproduce.tolerance_m
        for name, p in poses.items():
            q = self._poses[name]
            turned = 2 * math.degrees(math.acos(min(1.0, abs(float(p[3:] @ q[3:])))))
            if float(np.linalg.norm(p[:3] - q[:3])) > tol or turned > _REPLAN_DEG:
                return True
        return False

    def act(self, obs: ToolObservation) -> ToolDecision:
        """Take one observation; return the next tick's target and the monitor's reading.

        Raises
        ------
        ObservationError
            A time that is not finite or goes back, a position or frame pose that is
            missing, of another shape or not finite, a quaternion that is not a unit one.
        """
        pos, poses = self._check(obs)
        if self._t0 is None:
            self._t0 = float(obs.t_s)
        cycle = self._cycle
        if poses is not None and (cycle is None or self._moved(poses)):
            cycle = self._cycle = self.cycle(poses)
            self._poses = poses
        if cycle is None:  # _check refuses a first observation without frames
            raise ObservationError(f"tool observation at t_s {obs.t_s}: no frames planned for")
        self._last = float(obs.t_s)
        traj = cycle.traj
        n = len(traj.pos)
        tick = int(round((obs.t_s - self._t0) * self.rate_hz))
        now, nxt = min(tick, n - 1), min(tick + 1, n - 1)
        c = self.control
        dist, warn = math.nan, False
        ref = traj.pos if traj.mean is None else traj.mean
        if traj.cov is not None:
            d = pos - ref[now]
            dist = envelope_distance(d, traj.cov[now])
            warn = dist > c.deviation_limit and float(np.linalg.norm(d)) > c.min_deviation_m
        cov = traj.cov[nxt] if traj.cov is not None else np.full((3, 3), np.nan)
        return ToolDecision(
            t_s=float(obs.t_s), tick=tick, subtask=traj.label[nxt],
            target_m=traj.pos[nxt].copy(), target_quat_xyzw=traj.quat[nxt].copy(),
            covariance=np.array(cov), expected_m=ref[now].copy(), mahalanobis=dist,
            deviation_warning=warn, done=tick + 1 >= n,
        )  # fmt: skip


def _with_world(poses: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Return the frames' poses with the world frame (the identity) among them."""
    return {WORLD: IDENTITY, **poses}


def _finite(v: npt.ArrayLike, shape: tuple[int, ...], what: str) -> Array:
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise ObservationError(f"{what} is not numbers") from None
    if a.shape != shape:
        raise ObservationError(f"{what} has shape {a.shape}; expected {shape}")
    if not np.isfinite(a).all():
        raise ObservationError(f"{what} is not finite ({a.tolist()})")
    return a
