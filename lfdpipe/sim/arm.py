"""Any arm URDF, kinematically: its tool link, joint limits from the URDF, IK, contacts.

For the frame-skill family: the arm is loaded with a fixed base at the world origin
(a path, or a URDF shipped in ``pybullet_data``), its movable joints and their limits
are read from the URDF, the tool link is found by name, and :meth:`Arm.move_to` puts
the tool centre point at a position with a given orientation by PyBullet's damped IK
(within the joint limits) and sets the joints there - a kinematic execution, as a
position-controlled arm tracking slow trajectories is. :meth:`Arm.touches`
reports a link other than the tool's own touching the table plane.

Quaternions here are PyBullet's xyzw (converted to lfdpipe's wxyz by the callers).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Protocol

import numpy as np
import numpy.typing as npt

from lfdpipe.errors import InputError
from lfdpipe.sim._bullet import pb

__all__ = [
    "Arm", "Placement", "PlacedArm", "placed", "SimArm", "ArmScene", "KinematicWorld",
    "PhysicsWorld",
]  # fmt: skip

Array = npt.NDArray[np.float64]


class Arm:
    """One arm in a PyBullet client, fixed at the world origin."""

    def __init__(
        self,
        cid: int,
        urdf: Path,
        ee_link: str | None,
        tcp_offset: Sequence[float] = (0.0, 0.0, 0.0),
        home: Sequence[float] = (),
        ik_iterations: int = 100,
        ik_threshold: float = 1e-5,
    ) -> None:
        self.cid = cid
        self.urdf = urdf
        try:
            body = pb.loadURDF(str(urdf), (0, 0, 0), useFixedBase=True, physicsClientId=cid)
        except pb.error:
            raise InputError(
                f"[robot] urdf {str(urdf)!r}: not a URDF PyBullet can load (an XML robot "
                "description with its meshes beside it)"
            ) from None
        self.body = int(body)
        links: dict[str, int] = {}
        self.joints: list[int] = []
        lo, hi, speed = [], [], []
        for j in range(pb.getNumJoints(self.body, physicsClientId=cid)):
            info = pb.getJointInfo(self.body, j, physicsClientId=cid)
            links[info[12].decode()] = j
            if info[2] in (pb.JOINT_REVOLUTE, pb.JOINT_PRISMATIC):
                self.joints.append(j)
                a, b = float(info[8]), float(info[9])
                lo.append(a if a < b else -np.pi)
                hi.append(b if a < b else np.pi)
                speed.append(float(info[11]) if info[11] > 0 else np.inf)
        if ee_link is not None and ee_link not in links:
            raise InputError(
                f"{urdf}: no link {ee_link!r} ([robot] ee_link); links: {', '.join(links)}"
            )
        self.ee = links[ee_link] if ee_link is not None else max(links.values())
        self.lower, self.upper = np.array(lo), np.array(hi)
        #: the URDF's joint velocity limits (rad/s or m/s; inf where it gives none)
        self.velocity_limits = np.array(speed, dtype=np.float64)
        self.tcp_offset = np.asarray(tcp_offset, dtype=np.float64)
        self.ik_iterations, self.ik_threshold = ik_iterations, ik_threshold
        # the tool's own links - everything distal to the last movable joint above the
        # ee link (wrist flange, hand, fingers) - may touch what the tool grasps
        root = self.ee
        while root >= 0 and self._joint_type(root) == pb.JOINT_FIXED:
            root = self._parent(root)
        self.tool_links = {j for j in links.values() if self._is_below(j, root)}
        mid = (self.lower + self.upper) / 2
        self.home = np.asarray(home, dtype=np.float64) if len(home) else mid
        if len(self.home) != len(self.joints):
            raise InputError(
                f"[robot] home_joints has {len(self.home)} values, {urdf.name} has "
                f"{len(self.joints)} movable joints"
            )
        self.set_joints(self.home)

    def _joint_type(self, j: int) -> int:
        return int(pb.getJointInfo(self.body, j, physicsClientId=self.cid)[2])

    def _parent(self, j: int) -> int:
        return int(pb.getJointInfo(self.body, j, physicsClientId=self.cid)[16])

    def _is_below(self, j: int, ancestor: int) -> bool:
        while j >= 0:
            if j == ancestor:
                return True
            j = self._parent(j)
        return False

    def joint_names(self) -> list[str]:
        """Return the movable joints' names in the URDF, in :attr:`joints` order."""
        return [
            pb.getJointInfo(self.body, j, physicsClientId=self.cid)[1].decode() for j in self.joints
        ]

    def set_joints(self, q: Sequence[float] | Array) -> None:
        """Set the movable joints to ``q`` (rad or m), kinematically."""
        for j, v in zip(self.joints, q, strict=True):
            pb.resetJointState(self.body, j, float(v), physicsClientId=self.cid)

    def joint_positions(self) -> Array:
        """Return the movable joints' positions."""
        st = pb.getJointStates(self.body, self.joints, physicsClientId=self.cid)
        return np.array([s[0] for s in st], dtype=np.float64)

    def tcp(self) -> tuple[Array, Array]:
        """Return the tool centre point (m, world) and the tool orientation (xyzw)."""
        ls = pb.getLinkState(
            self.body, self.ee, computeForwardKinematics=True, physicsClientId=self.cid
        )
        rot = np.asarray(pb.getMatrixFromQuaternion(ls[5]), dtype=np.float64).reshape(3, 3)
        return np.asarray(ls[4], dtype=np.float64) + rot @ self.tcp_offset, np.asarray(ls[5])

    def ik(self, pos: Sequence[float] | Array, quat_xyzw: Sequence[float]) -> Array:
        """Return joints (IK from the current ones, within the limits) for a TCP pose."""
        rot = np.asarray(pb.getMatrixFromQuaternion(quat_xyzw), dtype=np.float64).reshape(3, 3)
        flange = np.asarray(pos, dtype=np.float64) - rot @ self.tcp_offset
        q = self.ik_link(flange, quat_xyzw)
        return np.asarray(np.clip(q, self.lower, self.upper), dtype=np.float64)

    def ik_link(self, pos: Array, quat_xyzw: Sequence[float]) -> Array:
        """Return PyBullet's IK for a pose of the ee link itself (no TCP offset).

        From the current joints, its null space within the limits and towards the home
        posture; not clipped to the limits.
        """
        q = pb.calculateInverseKinematics(
            self.body, self.ee, pos.tolist(), list(quat_xyzw),
            lowerLimits=self.lower.tolist(), upperLimits=self.upper.tolist(),
            jointRanges=(self.upper - self.lower).tolist(), restPoses=self.home.tolist(),
            maxNumIterations=self.ik_iterations, residualThreshold=self.ik_threshold,
            physicsClientId=self.cid,
        )  # fmt: skip
        return np.asarray(q[: len(self.joints)], dtype=np.float64)

    def best_start(
        self, target: Array, solve: Callable[[], Sequence[float] | Array],
        tcp: Callable[[], Array], seeds: Sequence[Sequence[float]], refine: int = 10,
        set_joints: Callable[[Sequence[float] | Array], None] | None = None,
    ) -> list[float]:  # fmt: skip
        """Set and return the joints of a start pose: the best of several IK seeds.

        One IK solve from one posture can settle where a joint is at its limit and miss
        the pose (and keep that posture as a trajectory goes on). Each seed posture is
        refined by ``refine`` solves (``solve()``: IK for the pose from the joints as
        they are); of the solutions whose ``tcp()`` is within 1 mm of the most accurate
        one's distance to ``target``, the one farthest from its joint limits is set
        (``set_joints``, default the arm's own) and returned.
        """
        put = set_joints or self.set_joints
        found: list[tuple[float, float, list[float]]] = []
        for seed in seeds:
            put(list(seed))
            for _ in range(refine):
                put(solve())
            q = self.joint_positions()
            margin = float(np.min(np.minimum(q - self.lower, self.upper - q)))
            found.append((float(np.linalg.norm(tcp() - target)), margin, q.tolist()))
        best_err = min(f[0] for f in found)
        q_best = max((f for f in found if f[0] <= best_err + 1e-3), key=lambda f: f[1])[2]
        put(q_best)
        return q_best

    def move_to(self, pos: Sequence[float] | Array, quat_xyzw: Sequence[float]) -> Array:
        """Put the TCP at ``pos`` with orientation ``quat_xyzw`` (IK); return where it is."""
        self.set_joints(self.ik(pos, quat_xyzw))
        return self.tcp()[0]

    def contacts(self, other: int, margin: float = 0.0) -> list[float]:
        """Return the distances of the links within ``margin`` of body ``other``.

        The tool's own links (they touch what they grasp) and the base (it stands on the
        table) do not count.
        """
        pts = pb.getClosestPoints(self.body, other, margin, physicsClientId=self.cid)
        return [float(p[8]) for p in pts if p[3] not in self.tool_links and p[3] != -1]

    def touches(self, other: int, margin: float = 0.0) -> bool:
        """Whether a link is within ``margin`` of body ``other``.

        The tool's own links (they touch what they grasp) and the base (it stands on the
        table) do not count.
        """
        return bool(self.contacts(other, margin))


def _quat_mul(a: Sequence[float] | Array, b: Sequence[float] | Array) -> Array:
    """Return the product ``a b`` of two xyzw quaternions."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


class Placement:
    """Where a skill's frame lies in the arm's world: ``origin`` = x, y, z (m), yaw (deg)."""

    def __init__(self, origin: Sequence[float]) -> None:
        x, y, z, yaw_deg = (float(v) for v in origin)
        c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
        self.rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self.t = np.array([x, y, z])
        half = np.radians(yaw_deg) / 2
        self.q = np.array([0.0, 0.0, np.sin(half), np.cos(half)])  # xyzw
        self.q_inv = self.q * np.array([-1.0, -1.0, -1.0, 1.0])

    def to_world(self, p: npt.ArrayLike) -> Array:
        """Return skill-frame positions (m; (3,) or (n, 3)) in the arm's world."""
        return np.asarray(np.asarray(p, dtype=np.float64) @ self.rot.T + self.t)

    def from_world(self, p: npt.ArrayLike) -> Array:
        """Return positions of the arm's world (m; (3,) or (n, 3)) in the skill frame."""
        return np.asarray((np.asarray(p, dtype=np.float64) - self.t) @ self.rot)


class PlacedArm:
    """An arm driven in a skill's frame that a :class:`Placement` puts in the arm's world.

    Targets and readings are in the skill frame; the arm moves in its own. Demonstrations
    recorded around another origin (a drawing table, a motion-capture room) are executed
    in the arm's workspace this way.
    """

    def __init__(self, arm: Arm, origin: Sequence[float]) -> None:
        self.arm = arm
        self.at = Placement(origin)

    def to_world(self, p: npt.ArrayLike) -> Array:
        """Return a skill-frame position (m) in the arm's world."""
        return self.at.to_world(p)

    def from_world(self, p: npt.ArrayLike) -> Array:
        """Return a position of the arm's world (m) in the skill frame."""
        return self.at.from_world(p)

    def tcp(self) -> tuple[Array, Array]:
        """Return the tool centre point and orientation (xyzw) in the skill frame."""
        p, q = self.arm.tcp()
        return self.from_world(p), _quat_mul(self.at.q_inv, q)

    def move_to(self, pos: Sequence[float] | Array, quat_xyzw: Sequence[float]) -> Array:
        """Put the TCP at a skill-frame pose; return where it is, in the skill frame."""
        at = self.arm.move_to(self.to_world(pos), _quat_mul(self.at.q, quat_xyzw).tolist())
        return self.from_world(at)

    def ik(self, pos: Sequence[float] | Array, quat_xyzw: Sequence[float]) -> Array:
        """Return joints for a skill-frame TCP pose (as :meth:`Arm.ik`)."""
        return self.arm.ik(self.to_world(pos), _quat_mul(self.at.q, quat_xyzw).tolist())

    def touches(self, other: int, margin: float = 0.0) -> bool:
        """Whether a link is within ``margin`` of body ``other`` (as :meth:`Arm.touches`)."""
        return self.arm.touches(other, margin)

    def contacts(self, other: int, margin: float = 0.0) -> list[float]:
        """Return the links' distances within ``margin`` of ``other`` (:meth:`Arm.contacts`)."""
        return self.arm.contacts(other, margin)

    def joint_names(self) -> list[str]:
        """Return the movable joints' names."""
        return self.arm.joint_names()

    def set_joints(self, q: Sequence[float] | Array) -> None:
        """Set the movable joints (as :meth:`Arm.set_joints`)."""
        self.arm.set_joints(q)

    def joint_positions(self) -> Array:
        """Return the movable joints' positions."""
        return self.arm.joint_positions()


def placed(arm: Arm, origin: Sequence[float]) -> Arm | PlacedArm:
    """Return ``arm`` placed at ``origin`` - the arm itself for the identity placement."""
    return arm if not any(origin) else PlacedArm(arm, origin)


class SimArm(Protocol):
    """An arm in its PyBullet scene, as the executor's worlds drive it.

    :class:`ArmScene` is any URDF among the family's static obstacles; the skim's
    :class:`~lfdpipe.sim.skim.SkimWorld` is the iiwa with its scoop over the dross bath.
    """

    #: the arm's movable joints, in command order
    n_joints: int
    #: the URDF's joint velocity limits (rad/s or m/s; inf where it gives none)
    velocity_limits: Array
    #: what the arm is, for messages (its URDF)
    urdf: str

    def start_pose(self, pos: Array, quat: Array) -> Sequence[float] | Array:
        """Teleport the arm to a posture for this tool pose (xyzw); return its joints."""
        ...

    def ik(self, pos: Array, quat: Array) -> Sequence[float] | Array:
        """Return joints (IK from the arm's state) that put the tool at ``pos``, ``quat``."""
        ...

    def set_joints(self, q: Sequence[float] | Array) -> None:
        """Teleport the joints to ``q``."""
        ...

    def joint_positions(self) -> Array:
        """Return the joints' positions."""
        ...

    def motor(self, q: Sequence[float] | Array) -> None:
        """Give the joints' position-controlled motors their targets ``q``."""
        ...

    def step(self) -> None:
        """Advance the physics by one time step."""
        ...

    def joint_speeds(self) -> Array:
        """Return the joints' speeds (the physics')."""
        ...

    def tcp(self) -> Array:
        """Return the tool centre point (m) in the trajectory's frame."""
        ...

    def contacts(self, margin: float) -> list[tuple[str, float]]:
        """Return (obstacle, distance) of every arm or tool part within ``margin`` of one."""
        ...


class ArmScene:
    """Any arm of :class:`Arm` (or placed: :class:`PlacedArm`) among named static obstacles.

    The family's :class:`SimArm`: the arm is started at a pose by IK from its home
    joints; ``obstacles`` names the bodies the monitor watches (the table, the boxes).
    Under physics (:class:`PhysicsWorld`) the joints' motors hold each target with the
    URDF's effort limits at ``position_gain``.
    """

    def __init__(
        self, arm: Arm | PlacedArm, obstacles: dict[str, int], position_gain: float = 0.3
    ) -> None:
        base = arm if isinstance(arm, Arm) else arm.arm
        self.arm, self.obstacles, self.base = arm, obstacles, base
        self.n_joints = len(base.joints)
        self.velocity_limits = base.velocity_limits
        self.urdf = str(base.urdf)
        self.home = arm.joint_positions()
        self.gain = position_gain
        self.effort = [
            float(pb.getJointInfo(base.body, j, physicsClientId=base.cid)[10]) for j in base.joints
        ]

    def start_pose(self, pos: Array, quat: Array) -> Array:
        """Set the arm at the pose by IK from its home joints; return its joints."""
        self.arm.set_joints(self.home)
        self.arm.set_joints(self.arm.ik(pos, quat.tolist()))
        return self.arm.joint_positions()

    def ik(self, pos: Array, quat: Array) -> Array:
        """Return IK from the arm's joints."""
        return self.arm.ik(pos, quat.tolist())

    def set_joints(self, q: Sequence[float] | Array) -> None:
        """Set the joints to ``q``."""
        self.arm.set_joints(q)

    def joint_positions(self) -> Array:
        """Return the joints' positions."""
        return self.arm.joint_positions()

    def motor(self, q: Sequence[float] | Array) -> None:
        """Send position targets to the joints' motors (the URDF's efforts, the gain)."""
        b = self.base
        pb.setJointMotorControlArray(
            b.body, b.joints, pb.POSITION_CONTROL, targetPositions=list(q), forces=self.effort,
            positionGains=[self.gain] * self.n_joints, physicsClientId=b.cid,
        )  # fmt: skip

    def step(self) -> None:
        """Advance the physics by one time step."""
        pb.stepSimulation(physicsClientId=self.base.cid)

    def joint_speeds(self) -> Array:
        """Return the joints' speeds."""
        b = self.base
        st = pb.getJointStates(b.body, b.joints, physicsClientId=b.cid)
        return np.array([s[1] for s in st], dtype=np.float64)

    def tcp(self) -> Array:
        """Return the tool centre point, in the skill's frame."""
        return self.arm.tcp()[0]

    def contacts(self, margin: float) -> list[tuple[str, float]]:
        """Return the arm's links (not the tool's, nor the base) near each obstacle."""
        return [
            (name, d) for name, body in self.obstacles.items()
            for d in self.arm.contacts(body, margin)
        ]  # fmt: skip


class KinematicWorld:
    """An arm set to its joint commands (no dynamics), for the executor (an ArmWorld).

    A position-controlled arm tracking slow trajectories reaches each commanded joint
    position within its tick, so the joints are set there; their speed is the step
    over the tick. The arm is set at the trajectory's first pose
    (:meth:`SimArm.start_pose`: from its home joints, each time), where a robot's
    approach move would bring it; from there each joint moves at most its velocity
    limit fast.
    """

    def __init__(self, arm: SimArm) -> None:
        self.arm = arm
        self.n_joints, self.velocity_limits, self.urdf = arm.n_joints, arm.velocity_limits, arm.urdf
        self._q = arm.joint_positions()
        self._speed = np.zeros(self.n_joints)

    def start(self, pos: Array, quat: Array) -> Array:
        """Set the arm at the first pose; return its joints."""
        self._q = np.asarray(self.arm.start_pose(pos, quat), dtype=np.float64)
        return self._q

    def joint_targets(self, pos: Array, quat: Array) -> Array:
        """Return IK from the arm's joints."""
        return np.asarray(self.arm.ik(pos, quat))

    def command(self, q: Array) -> None:
        """Set the joints to ``q``."""
        self.arm.set_joints(q)

    def advance(self, dt: float) -> None:
        """Measure the joints' speed over the tick (they are where they were commanded)."""
        q = self.arm.joint_positions()
        self._speed = (q - self._q) / dt
        self._q = q

    def joint_speeds(self) -> Array:
        """Return the joints' speeds over the last tick."""
        return self._speed

    def tcp(self) -> Array:
        """Return the tool centre point."""
        return self.arm.tcp()

    def contacts(self, margin: float) -> list[tuple[str, float]]:
        """Return the arm's parts near the scene's obstacles."""
        return self.arm.contacts(margin)


class PhysicsWorld:
    """An arm under physics, its joints' motors position-controlled, for the executor.

    The simulator's motors track each commanded joint position (the arm lags where its
    motors cannot hold the path: gravity, inertia, the effort limits), ``time_step_s``
    physics steps per control tick; at the first pose (:meth:`SimArm.start_pose`) the
    arm is held ``settle_s`` before the run starts (the skim's dross settles on the zinc).
    """

    def __init__(self, arm: SimArm, time_step_s: float, settle_s: float = 0.0) -> None:
        self.arm, self.time_step_s, self.settle_s = arm, time_step_s, settle_s
        self.n_joints, self.velocity_limits, self.urdf = arm.n_joints, arm.velocity_limits, arm.urdf

    def start(self, pos: Array, quat: Array) -> Array:
        """Put the arm at the start pose and hold it there for ``settle_s``."""
        q = np.asarray(self.arm.start_pose(pos, quat))
        self.arm.motor(q.tolist())
        for _ in range(round(self.settle_s / self.time_step_s)):
            self.arm.step()
        return q

    def joint_targets(self, pos: Array, quat: Array) -> Array:
        """Return IK from the arm's state."""
        return np.asarray(self.arm.ik(pos, quat))

    def command(self, q: Array) -> None:
        """Send position targets to the joints' motors."""
        self.arm.motor(q.tolist())

    def advance(self, dt: float) -> None:
        """Step the physics for ``dt``."""
        for _ in range(max(1, round(dt / self.time_step_s))):
            self.arm.step()

    def joint_speeds(self) -> Array:
        """Return the joints' measured speeds."""
        return np.asarray(self.arm.joint_speeds())

    def tcp(self) -> Array:
        """Return the tool centre point."""
        return self.arm.tcp()

    def contacts(self, margin: float) -> list[tuple[str, float]]:
        """Return the arm's parts near the scene's obstacles."""
        return self.arm.contacts(margin)
