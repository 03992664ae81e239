"""The dross-skimming scene: a KUKA iiwa with a scoop over a zinc bath, strip and bucket.

Layout (world = arm base frame, metres, z up), scaled to the iiwa's reach from the
thesis' Figs. 2.1, 2.2 and 4.6: the bath is a walled rectangle whose molten-zinc
surface lies at ``zinc_level_m``; the steel strip rises out of the bath near its far
wall; the dross bucket stands beside the bath. The task frames are TP1 (entry point),
TP2 (exit point) - both at the zinc level on the bath's two short ends - and TP3 (the
dross bucket, at its rim centre).

Floating dross: the zinc surface is a static collision box inside the bath whose top
lies 0.4 ball radii below the zinc level, so each dross ball (a light sphere) floats
with 40 % of its radius submerged. High linear and angular damping stand in for the
viscous drag of molten zinc. The tool and arm do not collide with that surface box
(collision filter), so the scoop plate can pass under floating balls and lift them -
as a real skimmer does - while the balls cannot sink.

The tool: a scoop on a short stalk below the flange - a plate with lips at the back and
sides and an open front. Tool frame: origin at the plate's top-face centre (the tool
centre point recorded on ``/ee_pose``), +y through the open front (the raking
direction), +z the plate normal. It is attached rigidly to the flange: its pose is set
from the flange link each physics step and its velocity given to the solver, so it
pushes and lifts balls.

Quaternions here are PyBullet's xyzw, converted to lfdpipe's wxyz at the boundary.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from lfdpipe.sim._bullet import pb, set_physics, static_box
from lfdpipe.sim.arm import Arm
from lfdpipe.sim.skim_params import SkimScene

__all__ = ["SkimWorld", "TaskFrames", "sample_frames", "scoop_front", "STALK_M"]

#: A position or quaternion: a sequence of floats or an array.
Vec = Sequence[float] | npt.NDArray[np.float64]

#: Flange to plate top along the flange's z axis.
STALK_M = 0.17
_ARM_REST = (0.0, 0.7, 0.0, -1.3, 0.0, 1.1, 0.0)
#: the last joint's seeds (rad) of :meth:`SkimWorld.start_joints`, and its refining solves
_START_WRIST_SEEDS = (0.0, 1.5, -1.5, 2.8, -2.8)
_START_REFINE = 10


@dataclass(frozen=True)
class TaskFrames:
    """Poses of the three task frames: positions (m) and yaw about z (rad)."""

    tp1: tuple[float, float, float]
    tp2: tuple[float, float, float]
    tp3: tuple[float, float, float]
    yaw1: float
    yaw2: float
    yaw3: float

    def as_dict(self) -> dict[str, tuple[tuple[float, float, float], float]]:
        """Map frame name -> (position, yaw)."""
        return {
            "tp1_entry": (self.tp1, self.yaw1),
            "tp2_exit": (self.tp2, self.yaw2),
            "tp3_bucket": (self.tp3, self.yaw3),
        }


def sample_frames(scene: SkimScene, rng: np.random.Generator) -> TaskFrames:
    """Draw TP1-TP3 around their nominal poses within the configured ranges.

    TP1 and TP2 stay at the zinc level; their yaw is the raking direction (TP1 -> TP2)
    plus a small jitter, so the frames' orientation matters to the model.
    """
    jit = np.asarray(scene.frame_jitter_m)
    bj = np.asarray(scene.bucket_jitter_m)
    z = scene.zinc_level_m
    p1 = np.asarray(scene.tp1) + rng.uniform(-1, 1, 3) * jit
    p2 = np.asarray(scene.tp2) + rng.uniform(-1, 1, 3) * jit
    p1[2] = p2[2] = z
    p3 = np.asarray(scene.tp3) + rng.uniform(-1, 1, 3) * bj
    rake = math.atan2(p2[1] - p1[1], p2[0] - p1[0]) - math.pi / 2
    yj = math.radians(scene.frame_yaw_jitter_deg)
    return TaskFrames(
        tp1=(float(p1[0]), float(p1[1]), float(p1[2])),
        tp2=(float(p2[0]), float(p2[1]), float(p2[2])),
        tp3=(float(p3[0]), float(p3[1]), float(p3[2])),
        yaw1=rake + float(rng.uniform(-yj, yj)),
        yaw2=rake + float(rng.uniform(-yj, yj)),
        yaw3=math.radians(scene.tp3_yaw_deg) + float(rng.uniform(-yj, yj)),
    )


def scoop_front(yaw: float) -> npt.NDArray[np.float64]:
    """Return the direction (x, y) of the scoop's open front, the tool's +y, at ``yaw``."""
    return np.array([-math.sin(yaw), math.cos(yaw)])


def tool_quat_xyzw(yaw: float, tilt: float = 0.0) -> tuple[float, float, float, float]:
    """Tool orientation (xyzw): yaw about world z, then tilt about the tool's x axis.

    A positive tilt lowers the open front (+y), which is how the scoop is emptied.
    """
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    cx, sx = math.cos(-tilt / 2), math.sin(-tilt / 2)
    # q = qz(yaw) * qx(-tilt)
    return (cy * sx, sy * sx, sy * cx, cy * cx)


def _qmul(a: Vec, b: Vec) -> tuple[float, float, float, float]:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


_FLIP = (1.0, 0.0, 0.0, 0.0)  # rotation of pi about x: the flange's z points into the tool


class SkimWorld:
    """The arm, tool, bath, strip, bucket and dross balls in one PyBullet client (a SimArm)."""

    def __init__(
        self,
        cid: int,
        scene: SkimScene,
        frames: TaskFrames,
        rng: np.random.Generator,
        balls: bool = True,
        carry: bool = False,
    ) -> None:
        import pybullet_data

        self.carry = carry
        self.cid, self.scene, self.frames = cid, scene, frames
        set_physics(cid, scene.time_step_s, scene.solver_iterations)
        pb.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=cid)
        self.floor = int(pb.loadURDF("plane.urdf", physicsClientId=cid))
        #: the arm at its rest posture, the flange its last link (IK: :meth:`Arm.ik_link`)
        self.robot = Arm(
            cid, Path(scene.arm_urdf), None, home=_ARM_REST,
            ik_iterations=scene.ik_iterations, ik_threshold=scene.ik_threshold,
        )  # fmt: skip
        self.arm, self.ee_link = self.robot.body, self.robot.ee
        self.n_joints, self.joint_names = len(self.robot.joints), self.robot.joint_names()
        #: the URDF's joint velocity limits (rad/s), and the URDF (a :class:`~.arm.SimArm`)
        self.velocity_limits, self.urdf = self.robot.velocity_limits, scene.arm_urdf
        self._build_bath()
        self._build_bucket()
        self._build_tool()
        self.balls: list[int] = []
        if balls and scene.n_balls:
            self._spawn_balls(rng)
        for body in [self.zinc]:
            pb.setCollisionFilterPair(self.tool, body, -1, -1, 0, physicsClientId=cid)
            for link in range(-1, self.n_joints):
                pb.setCollisionFilterPair(self.arm, body, link, -1, 0, physicsClientId=cid)

    # -- construction --------------------------------------------------------------
    def _build_bath(self) -> None:
        sc, cid = self.scene, self.cid
        cx, cy = sc.bath_center
        sx, sy = sc.bath_size[0] / 2, sc.bath_size[1] / 2
        t = sc.bath_wall_thickness_m
        top = sc.zinc_level_m + sc.bath_wall_height_m
        h = top / 2
        steel = (0.35, 0.35, 0.4, 1.0)
        self.bath_walls = [
            static_box(cid, (cx - sx - t / 2, cy, h), (t / 2, sy + t, h), steel),
            static_box(cid, (cx + sx + t / 2, cy, h), (t / 2, sy + t, h), steel),
            static_box(cid, (cx, cy - sy - t / 2, h), (sx, t / 2, h), steel),
            static_box(cid, (cx, cy + sy + t / 2, h), (sx, t / 2, h), steel),
        ]
        r = sc.ball_radius_m
        surf = sc.zinc_level_m - 0.4 * r
        self.zinc = static_box(cid, (cx, cy, surf / 2), (sx, sy, surf / 2), (0.7, 0.7, 0.75, 1))
        scx, scy = sc.strip_center
        th, wd, ht = sc.strip_size
        self.strip = static_box(
            cid, (scx, scy, sc.zinc_level_m + ht / 2 - 0.05), (th / 2, wd / 2, ht / 2 + 0.05)
        )
        self.obstacles = {
            "bath_wall": self.bath_walls,
            "strip": [self.strip],
            "floor": [self.floor],
        }

    def _build_bucket(self) -> None:
        sc, cid = self.scene, self.cid
        bx, by, bz = self.frames.tp3
        wx, wy, wz = sc.bucket_size[0] / 2, sc.bucket_size[1] / 2, sc.bucket_size[2]
        rim = bz - 0.12  # TP3 is the dump point, 12 cm above the rim
        t = 0.005
        base = rim - wz
        parts = [
            ((bx, by, base + t), (wx, wy, t)),
            ((bx - wx, by, base + wz / 2), (t, wy, wz / 2)),
            ((bx + wx, by, base + wz / 2), (t, wy, wz / 2)),
            ((bx, by - wy, base + wz / 2), (wx, t, wz / 2)),
            ((bx, by + wy, base + wz / 2), (wx, t, wz / 2)),
        ]
        self.bucket = [static_box(cid, c, e, (0.2, 0.3, 0.6, 1)) for c, e in parts]
        self.bucket_floor_z = base + 2 * t
        self.bucket_box = (bx - wx, bx + wx, by - wy, by + wy, base, rim)
        if base > 0.01:
            self.bucket.append(static_box(cid, (bx, by, base / 2), (wx, wy, base / 2)))
        self.obstacles["bucket"] = self.bucket

    def _build_tool(self) -> None:
        sc, cid = self.scene, self.cid
        w, d, th = sc.tool_size
        lip = sc.tool_lip_m
        # shapes in the tool frame: origin at the plate's top centre, +y the open front
        shapes = [
            ((w / 2, d / 2, th / 2), (0.0, 0.0, -th / 2)),  # plate
            ((w / 2, 0.002, lip / 2), (0.0, -d / 2, lip / 2)),  # back lip
            ((0.002, d / 2, lip / 2), (-w / 2, 0.0, lip / 2)),  # side lips
            ((0.002, d / 2, lip / 2), (w / 2, 0.0, lip / 2)),
            ((0.008, 0.008, STALK_M / 2), (0.0, -d / 2, STALK_M / 2)),  # stalk
        ]
        col = pb.createCollisionShapeArray(
            [pb.GEOM_BOX] * len(shapes),
            halfExtents=[s[0] for s in shapes],
            collisionFramePositions=[s[1] for s in shapes],
            physicsClientId=cid,
        )
        self.tool = int(pb.createMultiBody(0.0, col, -1, (0, 0, 1.0), physicsClientId=cid))
        # the stalk joins the flange above the back lip
        self.stalk_offset = np.array([0.0, -d / 2, STALK_M])
        for link in range(-1, self.n_joints):
            pb.setCollisionFilterPair(self.arm, self.tool, link, -1, 0, physicsClientId=cid)
        self.sync_tool()

    def _spawn_balls(self, rng: np.random.Generator) -> None:
        sc, cid = self.scene, self.cid
        r = sc.ball_radius_m
        col = pb.createCollisionShape(pb.GEOM_SPHERE, radius=r, physicsClientId=cid)
        p1, p2 = np.asarray(self.frames.tp1), np.asarray(self.frames.tp2)
        lane = p2[:2] - p1[:2]
        length = float(np.linalg.norm(lane))
        u = lane / length
        n = np.array([-u[1], u[0]])
        z = sc.zinc_level_m + 0.6 * r
        placed: list[npt.NDArray[np.float64]] = []
        while len(placed) < sc.n_balls:
            s = rng.uniform(0.12, 0.92) * length
            o = rng.uniform(-0.035, 0.035)
            xy = p1[:2] + s * u + o * n
            if all(np.linalg.norm(xy - q) > 2.1 * r for q in placed):
                placed.append(xy)
        for xy in placed:
            b = int(
                pb.createMultiBody(sc.ball_mass_kg, col, -1, (xy[0], xy[1], z), physicsClientId=cid)
            )
            pb.changeDynamics(
                b,
                -1,
                linearDamping=sc.ball_damping,
                angularDamping=sc.ball_damping,
                lateralFriction=0.4,
                rollingFriction=0.001,
                physicsClientId=cid,
            )
            self.balls.append(b)

    # -- kinematics ------------------------------------------------------------------
    def flange_pose(self) -> tuple[npt.NDArray[np.float64], tuple[float, float, float, float]]:
        """Actual flange position and orientation (xyzw) from forward kinematics."""
        ls = pb.getLinkState(
            self.arm, self.ee_link, computeForwardKinematics=True, physicsClientId=self.cid
        )
        return np.asarray(ls[4], dtype=np.float64), tuple(ls[5])  # type: ignore[return-value]

    def tcp_pose(self) -> tuple[npt.NDArray[np.float64], tuple[float, float, float, float]]:
        """Actual tool-centre-point position and orientation (xyzw)."""
        pos, q = self.flange_pose()
        tq = _qmul(q, _FLIP)  # tool orientation: flange rotated by pi about x
        rot = np.asarray(pb.getMatrixFromQuaternion(tq, physicsClientId=self.cid)).reshape(3, 3)
        tcp = pos - rot @ self.stalk_offset
        return tcp, tq

    def sync_tool(self) -> None:
        """Move the tool body onto the flange (rigid attachment).

        With ``carry``, the tool also gets the flange's velocity (at the tool's origin):
        a body that is only teleported has none, so the solver's friction cannot carry
        the dross resting on the scoop - it slides off as the scoop moves away under it.
        """
        tcp, tq = self.tcp_pose()
        pb.resetBasePositionAndOrientation(self.tool, tcp.tolist(), tq, physicsClientId=self.cid)
        if self.carry:
            ls = pb.getLinkState(
                self.arm, self.ee_link, computeLinkVelocity=1, computeForwardKinematics=True,
                physicsClientId=self.cid,
            )  # fmt: skip
            w = np.asarray(ls[7], dtype=np.float64)
            v = np.asarray(ls[6], dtype=np.float64) + np.cross(w, tcp - np.asarray(ls[4]))
            pb.resetBaseVelocity(self.tool, v.tolist(), w.tolist(), physicsClientId=self.cid)

    def joint_targets(self, tcp: Sequence[float], yaw: float, tilt: float = 0.0) -> list[float]:
        """Joint angles (rad) that put the TCP at ``tcp`` with the given yaw and tilt (IK)."""
        return self.ik(tcp, tool_quat_xyzw(yaw, tilt))

    def ik(self, tcp: Vec, tq: Vec) -> list[float]:
        """Joint angles (rad) that put the TCP at ``tcp`` with orientation ``tq`` (xyzw, IK)."""
        rot = np.asarray(pb.getMatrixFromQuaternion(tq, physicsClientId=self.cid)).reshape(3, 3)
        flange = np.asarray(tcp) + rot @ self.stalk_offset
        return [float(v) for v in self.robot.ik_link(flange, _qmul(tq, _FLIP))]

    def start_joints(self, tcp: Sequence[float], yaw: float, tilt: float = 0.0) -> list[float]:
        """Joint angles for a start pose at ``yaw`` and ``tilt`` (:meth:`start_pose`)."""
        return self.start_pose(tcp, tool_quat_xyzw(yaw, tilt))

    def start_pose(self, tcp: Vec, tq: Vec) -> list[float]:
        """Joint angles for a start pose (orientation ``tq``, xyzw): the best of several IK seeds.

        One IK solve from the rest posture can settle in a posture with the last wrist
        joint at its limit: it misses the pose by up to 3 cm there, and the posture is
        kept as the trajectory goes on (up to 2.5 cm off at the bucket). Each seed - the
        rest posture with the last joint at -2.8 ... 2.8 rad - is refined by repeated
        solves (:meth:`Arm.best_start`). The arm is left there (teleported).
        """
        seeds = [[*_ARM_REST[: self.n_joints - 1], w] for w in _START_WRIST_SEEDS]
        target = np.asarray(tcp, dtype=np.float64)
        solve = lambda: self.ik(tcp, tq)  # noqa: E731
        return self.robot.best_start(target, solve, self.tcp, seeds, _START_REFINE, self.set_joints)

    def motor(self, q: Vec) -> None:
        """Send position targets to the arm's joint motors."""
        pb.setJointMotorControlArray(
            self.arm,
            list(range(self.n_joints)),
            pb.POSITION_CONTROL,
            targetPositions=list(q),
            forces=[320.0] * self.n_joints,
            positionGains=[0.3] * self.n_joints,
            physicsClientId=self.cid,
        )

    def set_joints(self, q: Vec) -> None:
        """Teleport the arm to joint angles ``q`` (for a start pose)."""
        for j, v in enumerate(q):
            pb.resetJointState(self.arm, j, v, physicsClientId=self.cid)
        self.sync_tool()

    def joint_state(self) -> tuple[list[float], list[float]]:
        """Joint positions (rad) and velocities (rad/s)."""
        st = pb.getJointStates(self.arm, list(range(self.n_joints)), physicsClientId=self.cid)
        return [float(s[0]) for s in st], [float(s[1]) for s in st]

    def joint_positions(self) -> npt.NDArray[np.float64]:
        """Return the joint positions (rad)."""
        return np.asarray(self.joint_state()[0])

    def joint_speeds(self) -> npt.NDArray[np.float64]:
        """Return the joint velocities (rad/s)."""
        return np.asarray(self.joint_state()[1])

    def tcp(self) -> npt.NDArray[np.float64]:
        """Return the tool centre point's position."""
        return self.tcp_pose()[0]

    def step(self) -> None:
        """Advance the physics by one time step, carrying the tool with the flange."""
        pb.stepSimulation(physicsClientId=self.cid)
        self.sync_tool()

    # -- monitoring ------------------------------------------------------------------
    def contacts(self, margin: float = 0.0) -> list[tuple[str, float]]:
        """Arm or tool parts within ``margin`` of the bath walls, strip, bucket or floor.

        Returns (obstacle kind, distance) pairs; a negative distance is a penetration.
        """
        found: list[tuple[str, float]] = []
        for kind, bodies in self.obstacles.items():
            for body in bodies:
                for mover in (self.tool, self.arm):
                    if mover == self.arm and kind == "floor":
                        continue
                    pts = pb.getClosestPoints(mover, body, margin, physicsClientId=self.cid)
                    found.extend((kind, float(p[8])) for p in pts)
        return found

    def ball_positions(self) -> npt.NDArray[np.float64]:
        """Positions of the dross balls, shape (n_balls, 3)."""
        return np.array(
            [pb.getBasePositionAndOrientation(b, physicsClientId=self.cid)[0] for b in self.balls]
        ).reshape(-1, 3)

    def in_bucket(self, xyz: npt.NDArray[np.float64]) -> npt.NDArray[np.bool_]:
        """Which points lie inside the bucket's walls, below its rim."""
        x0, x1, y0, y1, z0, z1 = self.bucket_box
        return (
            (xyz[:, 0] > x0) & (xyz[:, 0] < x1) & (xyz[:, 1] > y0) & (xyz[:, 1] < y1)
            & (xyz[:, 2] > z0) & (xyz[:, 2] < z1)
        )  # fmt: skip
