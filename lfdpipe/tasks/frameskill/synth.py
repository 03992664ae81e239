"""A simulated demonstrator moving an arm's tool through the sub-tasks' targets, as ROS 2.

The scene is the frame-skill config's: the arm of ``[robot]`` on a table, the task frames
placed at random within ``[scene.frames.<name>]`` (position box, yaw range). Each
sub-task of ``[skill.subtasks]`` is a minimum-jerk move of its ``duration_s`` (scaled
per demonstration) from where the tool is to the sub-task's target, through a via point
lifted above the straight line (``[operator] lift_m``), then a rest; the arm follows by
IK (kinematically), and what is logged is where its tool actually is.

Topics: ``/ee_pose`` (geometry_msgs/msg/PoseStamped, the tool centre point, at
``operator.rate_hz``), ``/joint_states`` (sensor_msgs/msg/JointState), ``/tf_static``
(tf2_msgs/msg/TFMessage, latched: world -> each task frame) and ``/teleop/annotation``
(std_msgs/msg/String, JSON ``{"subtask": ...}``: ground truth for scoring only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lfdpipe.errors import InputError
from lfdpipe.io.rollouts import EPOCH_NS
from lfdpipe.io.ros2write import Ros2McapWriter
from lfdpipe.io.urdf import resolve_urdf
from lfdpipe.signal.geometry import matrix_from_quaternion, quaternion_multiply
from lfdpipe.sim._bullet import bullet_client, static_box
from lfdpipe.sim.arm import Arm, PlacedArm, Placement, placed
from lfdpipe.sim.hand import Hand
from lfdpipe.sim.rosout import ArmLog
from lfdpipe.tasks.frameskill.config import WORLD, FrameSkillConfig, SceneBox
from lfdpipe.tasks.frameskill.segment import target_position

__all__ = [
    "record_frameskill_demo", "RobotPart", "sample_frame_poses", "arm_scene", "box_pose",
    "min_jerk", "TOPICS",
]  # fmt: skip

TOPICS = (
    ("/ee_pose", "geometry_msgs/msg/PoseStamped", "operator.rate_hz", "tool centre point, world"),
    ("/joint_states", "sensor_msgs/msg/JointState", "operator.rate_hz", "arm joints"),
    ("/tf_static", "tf2_msgs/msg/TFMessage", "latched", "world -> each task frame"),
    ("/teleop/annotation", "std_msgs/msg/String", "on change", "ground truth (JSON)"),
)


def sample_frame_poses(cfg: FrameSkillConfig, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Draw every logged task frame within its ``[scene.frames]`` range (wxyz poses)."""
    out = {WORLD: np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])}
    for name in cfg.skill.frames:
        r = cfg.scene.frames.get(name)
        if r is None:
            raise InputError(f"[scene.frames.{name}]: no placement range for frame {name!r}")
        p = rng.uniform(r.low_m, r.high_m)
        yaw = math.radians(rng.uniform(*r.yaw_deg))
        out[name] = np.array([*p, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    return out


def min_jerk(p0: np.ndarray, p1: np.ndarray, via: np.ndarray, n: int) -> np.ndarray:
    """Positions (n, 3) from p0 to p1 through ``via`` at half time, minimum-jerk timing."""
    s = np.linspace(0.0, 1.0, n)
    tau = 10 * s**3 - 15 * s**4 + 6 * s**5
    # a quadratic Bezier through p0, c, p1 with c chosen so that it passes ``via`` at 1/2
    c = 2 * via - (p0 + p1) / 2
    u = tau[:, None]
    return np.asarray((1 - u) ** 2 * p0 + 2 * (1 - u) * u * c + u**2 * p1, dtype=np.float64)


def box_pose(box: SceneBox, poses: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Return a box's centre (m) and orientation (wxyz) in the skill's frame.

    A box in a task frame is placed by that frame's pose in ``poses`` (wxyz poses).
    """
    half = math.radians(box.yaw_deg) / 2
    q = np.array([math.cos(half), 0.0, 0.0, math.sin(half)])
    c = np.asarray(box.center_m, dtype=np.float64)
    if box.frame == WORLD:
        return c, q
    f = poses[box.frame]
    return f[:3] + matrix_from_quaternion(f[3:][None])[0] @ c, quaternion_multiply(f[3:], q)


def arm_scene(
    cfg: FrameSkillConfig, cid: int, poses: dict[str, np.ndarray] | None = None
) -> tuple[Arm | PlacedArm, dict[str, int]]:
    """Load the config's arm, driven in the skill's frame, and the obstacles around it.

    The table's top lies at ``scene.table_z_m`` of the arm's world; ``skill.origin``
    places the skill's frame - every pose of the data and the config - in that world.
    The obstacles are the table and the ``[scene.boxes]``, by name: those in a task frame
    only when the frames' ``poses`` are given.
    """
    urdf = resolve_urdf(cfg.robot.urdf, cfg.source.parent)
    r = cfg.robot
    arm = Arm(cid, urdf, r.ee_link, r.tcp_offset_m, r.home_joints, r.ik_iterations)
    z = cfg.scene.table_z_m
    obstacles = {"table": static_box(cid, (0.5, 0.0, z - 0.025), (1.0, 1.0, 0.025))}
    at = Placement(cfg.skill.origin)
    for name, box in cfg.scene.boxes.items():
        if box.frame != WORLD and (poses is None or box.frame not in poses):
            continue
        c, q = box_pose(box, poses or {})
        w, x, y, zq = quaternion_multiply(np.r_[at.q[3], at.q[:3]], q)
        half = [v / 2 for v in box.size_m]
        obstacles[name] = static_box(cid, at.to_world(c).tolist(), half, (0.8, 0.4, 0.2, 1.0),
                                     (float(x), float(y), float(zq), float(w)))  # fmt: skip
    return placed(arm, cfg.skill.origin), obstacles


def _quat_xyzw(q_wxyz: np.ndarray) -> list[float]:
    return [float(q_wxyz[1]), float(q_wxyz[2]), float(q_wxyz[3]), float(q_wxyz[0])]


@dataclass(frozen=True)
class FrameSkillDemoStats:
    """What one recorded demonstration holds."""

    duration_s: float
    messages: dict[str, int]
    collisions: int
    frames: dict[str, list[float]]


@dataclass(frozen=True)
class RobotPart:
    """The robot's part of a correction: its tool path up to where the supervisor took over.

    ``pos`` (n, 3) the executed tool positions at ``rate_hz`` from the start of the cycle,
    ``label`` each one's sub-task; ``takeover`` the sub-task the demonstrator does first.
    """

    pos: np.ndarray
    label: list[str]
    rate_hz: float
    takeover: str


def _moves(
    cfg: FrameSkillConfig, poses: dict[str, np.ndarray], rng: np.random.Generator,
    cur: np.ndarray, names: list[str],
) -> list[tuple[str, np.ndarray]]:  # fmt: skip
    """Return the demonstrator's targets, one per sample: each sub-task of ``names`` in turn."""
    op = cfg.operator
    plan: list[tuple[str, np.ndarray]] = []
    for name in names:
        sub = cfg.skill.subtasks[name]
        goal = target_position(poses[sub.target], sub.offset_m)
        dur = sub.duration_s * rng.uniform(1 - op.speed_jitter, 1 + op.speed_jitter)
        via = (cur + goal) / 2 + np.array([0.0, 0.0, rng.uniform(*op.lift_m)])
        path_ = min_jerk(cur, goal, via, max(2, int(round(dur * op.rate_hz))))
        rest = np.repeat(goal[None], int(round(op.rest_s * op.rate_hz)), axis=0)
        plan += [(name, p) for p in path_] + [(name, p) for p in rest]
        cur = goal
    return plan


def _robot_samples(robot: RobotPart, rate_hz: float) -> list[tuple[str, np.ndarray]]:
    """Return the robot's tool path at the log's rate (linear between control ticks)."""
    n = len(robot.pos)
    if not n:
        return []
    t_r = np.arange(n) / robot.rate_hz
    t = np.arange(0.0, t_r[-1] + 1e-9, 1.0 / rate_hz)
    xyz = np.stack([np.interp(t, t_r, robot.pos[:, i]) for i in range(3)], axis=1)
    at = np.minimum(np.searchsorted(t_r, t + 1e-9, side="right") - 1, n - 1)
    return [(robot.label[k], p) for k, p in zip(at, xyz, strict=True)]


def record_frameskill_demo(
    cfg: FrameSkillConfig, seed: int, index: int, path: Path,
    poses: dict[str, np.ndarray] | None = None, robot: RobotPart | None = None,
) -> FrameSkillDemoStats:  # fmt: skip
    """Demonstrate every sub-task once for newly drawn frame poses and write the log.

    ``poses``: the frames' poses (wxyz) instead of drawn ones. ``robot``: a correction of
    ``lfd improve`` - the arm first follows the robot's own tool path (annotated ``"mode":
    "robot"``), then the demonstrator, the supervisor, takes over where the arm stands,
    holds it there for ``operator.rest_s`` and demonstrates the sub-task the robot did not
    finish and the ones after it (``"mode": "supervisor"``, ``"takeover": true`` on its
    first note).
    """
    rng = np.random.default_rng(seed)
    op = cfg.operator
    poses = sample_frame_poses(cfg, rng) if poses is None else poses
    with bullet_client() as cid, Ros2McapWriter(path) as out:
        arm, obstacles = arm_scene(cfg, cid, poses)
        names = arm.joint_names()
        pos, q_xyzw = arm.tcp()
        orient = np.array([q_xyzw[3], q_xyzw[0], q_xyzw[1], q_xyzw[2]])  # held (wxyz)

        log = ArmLog(out, None, EPOCH_NS, 0.0)
        log.frames({
            cfg.skill.frames[name].tf_child or name: (
                [float(v) for v in fp[:3]], dict(zip("wxyz", map(float, fp[3:]), strict=True))
            )
            for name, fp in poses.items() if name != WORLD
        })  # fmt: skip
        dt = 1.0 / op.rate_hz
        t, last, collisions = 0.0, None, 0

        def sample(name: str, target: np.ndarray, mode: dict[str, object]) -> None:
            nonlocal t, last, collisions
            at = arm.move_to(target, _quat_xyzw(orient))
            if any(arm.touches(body) for body in obstacles.values()):
                collisions += 1
            tq = arm.tcp()[1]
            log.pose(t, [float(v) for v in at], [float(v) for v in tq])
            log.joints(t, names, arm.joint_positions().tolist())
            if name != last or mode.get("takeover"):
                log.note(t, {"subtask": name} | mode)
                last = name
            t += dt

        todo, mode = list(cfg.skill.subtasks), dict[str, object]()
        if robot is not None:
            for name, target in _robot_samples(robot, op.rate_hz):
                sample(name, target, {"mode": "robot"})
            todo = todo[todo.index(robot.takeover) :]
            mode = {"mode": "supervisor", "takeover": True}
            if len(robot.pos):
                # the supervisor takes the device where the arm stands and holds it there
                # for a rest, as at every target, before moving on
                pos = arm.tcp()[0]
                for _ in range(int(round(op.rest_s * op.rate_hz))):
                    sample(robot.label[-1], pos, mode)
                    mode.pop("takeover", None)
        plan = _moves(cfg, poses, rng, pos, todo)
        hand = Hand(op.tremor_m, op.tremor_hz, 0.0, rng) if op.tremor_m > 0 else None
        for name, target in plan:
            noisy = target + rng.normal(0.0, op.position_noise_m, 3)
            if hand is not None:
                noisy = noisy + hand.tremor(t)
            sample(name, noisy, mode)
            mode.pop("takeover", None)
    frames = {k: [round(float(v), 5) for v in p] for k, p in poses.items() if k != WORLD}
    return FrameSkillDemoStats(t, log.counts, collisions, frames)
