"""A simulated operator skimming dross through a haptic device, logged as a ROS 2 arm.

The operator performs one skimming cycle of the thesis (§4.2): T1 from the start pose
to the entry point TP1, T2 raking at the zinc level from TP1 to the exit point TP2,
T3 scooping - lifting at TP2 - and carrying the dross to the bucket TP3 to dump it.

Operator model (parameters in ``[operator]``): the hand moves the tool along
minimum-jerk strokes between the sub-task's via points at a per-sub-task speed
(``speed_mps``) scaled per demonstration by U(1 -/+ ``speed_jitter``); strokes towards a
target overshoot by a random fraction of up to ``overshoot`` and are corrected; hand
tremor through the device is a sum of three sinusoids near ``tremor_hz`` of amplitude
``tremor_m``; holding the level while raking is imperfect: a slow height drift of
amplitude ``drift_m`` that builds up and fades with the raking stroke; the operator
hesitates ``pause_s`` between sub-tasks. The intended tool pose goes through IK to the
arm's position-controlled joints, and the *executed* tool pose is what ``/ee_pose``
records, at 100 Hz as in the thesis.

Topics: ``/ee_pose`` (geometry_msgs/msg/PoseStamped, tool centre point in the
``world`` = arm base frame), ``/joint_states`` (sensor_msgs/msg/JointState),
``/tf_static`` (tf2_msgs/msg/TFMessage: world -> tp1_entry, tp2_exit, tp3_bucket,
latched), and ``/teleop/annotation`` (std_msgs/msg/String, JSON ``{"subtask": ...}``),
ground truth for scoring only.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from lfdpipe.io.ros2write import Ros2McapWriter
from lfdpipe.sim._bullet import bullet_client
from lfdpipe.sim.rosout import stamp_msg as _stamp
from lfdpipe.sim.skim import SkimWorld, TaskFrames, sample_frames
from lfdpipe.sim.skim_exec import Trajectory
from lfdpipe.sim.teleop_tunnel import EPOCH_NS
from lfdpipe.tasks.skim.config import SkimOperator, SkimScene

__all__ = ["SkimDemoStats", "record_skim_demo", "plan_strokes", "Stroke", "ZINC_DEPTH_M"]

#: The operator holds the scoop plate this far below the zinc level while raking, so
#: the floating dross passes over the plate.
ZINC_DEPTH_M = 0.008


@dataclass(frozen=True)
class Stroke:
    """One minimum-jerk stroke of the hand: pose (x, y, z, yaw, tilt) to pose."""

    start: tuple[float, float, float, float, float]
    end: tuple[float, float, float, float, float]
    duration_s: float
    label: str


@dataclass
class SkimDemoStats:
    """What one recorded demonstration contains (for tests and the dataset README)."""

    duration_s: float = 0.0
    messages: dict[str, int] = field(default_factory=dict)
    subtask_s: dict[str, float] = field(default_factory=dict)
    collisions: int = 0
    min_clearance_m: float = math.inf
    balls_in_bucket: int = 0
    t2_height_dev_m: list[float] = field(default_factory=list)
    frames: TaskFrames | None = None
    contact_kinds: set[str] = field(default_factory=set)


def _move(
    a: tuple[float, float, float, float, float],
    b: tuple[float, float, float, float, float],
    speed: float,
    label: str,
    min_s: float = 0.6,
) -> Stroke:
    dist = math.dist(a[:3], b[:3]) + 0.05 * abs(b[3] - a[3]) + 0.05 * abs(b[4] - a[4])
    return Stroke(a, b, max(min_s, dist / speed), label)


def plan_strokes(
    scene: SkimScene, op: SkimOperator, frames: TaskFrames, rng: np.random.Generator
) -> list[Stroke]:
    """Plan the operator's intended strokes for one cycle, labelled with their sub-task."""
    factor = 1.0 + rng.uniform(-op.speed_jitter, op.speed_jitter)
    v1, v2, v3 = (s * factor for s in op.speed_mps)
    z_rake = scene.zinc_level_m - ZINC_DEPTH_M
    home = (*scene.home, frames.yaw1, 0.0)
    above1 = (frames.tp1[0], frames.tp1[1], scene.zinc_level_m + 0.07, frames.yaw1, 0.0)
    at1 = (frames.tp1[0], frames.tp1[1], z_rake, frames.yaw1, 0.0)
    at2 = (frames.tp2[0], frames.tp2[1], z_rake, frames.yaw2, 0.0)
    lift = (frames.tp2[0], frames.tp2[1], scene.zinc_level_m + op.lift_height_m, frames.yaw2, 0.0)
    above3 = (frames.tp3[0], frames.tp3[1], frames.tp3[2] + 0.06, frames.yaw3, 0.0)
    tilt = math.radians(op.dump_tilt_deg)
    dump = (above3[0], above3[1], above3[2], frames.yaw3, tilt)

    def overshoot(a: Any, b: Any, speed: float, label: str) -> list[Stroke]:
        k = rng.uniform(0.3, 1.0) * op.overshoot
        over = tuple(
            bb + k * (bb - aa) if i < 3 else bb for i, (aa, bb) in enumerate(zip(a, b, strict=True))
        )
        first = _move(a, over, speed, label)  # type: ignore[arg-type]
        return [first, Stroke(over, b, rng.uniform(0.6, 1.0), label)]  # type: ignore[arg-type]

    strokes: list[Stroke] = [Stroke(home, home, rng.uniform(*op.pause_s), "T1")]
    strokes += overshoot(home, above1, v1, "T1")
    strokes.append(_move(above1, at1, v1 * 0.5, "T1"))
    strokes.append(Stroke(at1, at1, rng.uniform(*op.pause_s), "T2"))
    strokes.append(_move(at1, at2, v2, "T2"))
    strokes.append(Stroke(at2, at2, rng.uniform(*op.pause_s), "T2"))
    strokes.append(_move(at2, lift, v3 * 0.6, "T3"))
    strokes += overshoot(lift, above3, v3, "T3")
    strokes.append(_move(above3, dump, v3, "T3", min_s=1.2))
    strokes.append(Stroke(dump, dump, 1.0, "T3"))
    strokes.append(_move(dump, above3, v3, "T3", min_s=1.0))
    return strokes


def _min_jerk(s: float) -> float:
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


class _Hand:
    """Tremor and height drift of the operator's hand (smooth, seeded)."""

    def __init__(self, op: SkimOperator, rng: np.random.Generator) -> None:
        self.amp = op.tremor_m
        self.freq = op.tremor_hz * rng.uniform(0.7, 1.3, (3, 3))
        self.phase = rng.uniform(0, 2 * math.pi, (3, 3))
        self.weight = rng.uniform(0.3, 1.0, (3, 3))
        self.drift = op.drift_m
        self.drift_f = rng.uniform(0.12, 0.3, 2)
        self.drift_p = rng.uniform(0, 2 * math.pi, 2)

    def tremor(self, t: float) -> npt.NDArray[np.float64]:
        w = np.sin(2 * math.pi * self.freq * t + self.phase) * self.weight
        return np.asarray(self.amp * w.sum(axis=1) / self.weight.sum(axis=1), dtype=np.float64)

    def height_drift(self, t: float) -> float:
        return float(
            self.drift * 0.6 * math.sin(2 * math.pi * self.drift_f[0] * t + self.drift_p[0])
            + self.drift * 0.4 * math.sin(2 * math.pi * self.drift_f[1] * t + self.drift_p[1])
        )


def _quat_msg(q_xyzw: tuple[float, float, float, float] | list[float]) -> dict[str, float]:
    return {"x": q_xyzw[0], "y": q_xyzw[1], "z": q_xyzw[2], "w": q_xyzw[3]}


class _Recorder:
    """One demonstration being recorded: the simulated arm, the log writer, the clock.

    Every message gets a header stamp with the operator's jitter and a log time a little
    after it, both drawn from the demonstration's ``rng`` in message order.
    """

    def __init__(
        self, world: SkimWorld, out: Ros2McapWriter, scene: SkimScene, op: SkimOperator,
        rng: np.random.Generator, seed: int, stats: SkimDemoStats,
    ) -> None:  # fmt: skip
        self.world, self.out, self.scene, self.op, self.rng = world, out, scene, op, rng
        self.seed, self.stats = seed, stats
        self.t0_ns = EPOCH_NS + seed * 3_600_000_000_000
        self.dt = scene.time_step_s
        self.pose_every = max(1, round(1.0 / (scene.pose_rate_hz * self.dt)))
        self.joint_every = max(1, round(1.0 / (scene.joint_rate_hz * self.dt)))
        self.ik_every = max(1, round(0.01 / self.dt))
        self.counts: dict[str, int] = {}
        self.step = 0
        self.label = ""
        self.subtask_start = 0.0

    def emit(self, topic: str, typename: str, msg: dict[str, Any], t: float, **kw: Any) -> None:
        """Write one message stamped at ``t`` (s from the demonstration's start)."""
        stamp = self.t0_ns + int(round((t + self.rng.normal(0.0, self.op.stamp_jitter_s)) * 1e9))
        log_ns = stamp + int(self.rng.uniform(2e5, 1.5e6))
        if "header" in msg:
            msg["header"]["stamp"] = _stamp(stamp)
        for tf in msg.get("transforms", ()):
            tf["header"]["stamp"] = _stamp(stamp)
        self.out.write(topic, typename, msg, log_ns, **kw)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def note(self, t: float, fields: dict[str, Any]) -> None:
        """Write an annotation: the sub-task (and who drives), for scoring only."""
        data = json.dumps({"subtask": self.label, "demo": self.seed} | fields)
        self.emit("/teleop/annotation", "std_msgs/msg/String", {"data": data}, t)

    def frames(self, frames: TaskFrames) -> None:
        """Write the task frames on ``/tf_static`` (latched)."""
        tfs = [
            {
                "header": {"frame_id": "world"},
                "child_frame_id": name,
                "transform": {
                    "translation": {"x": p[0], "y": p[1], "z": p[2]},
                    "rotation": _quat_msg((0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))),
                },
            }
            for name, (p, yaw) in frames.as_dict().items()
        ]
        self.emit("/tf_static", "tf2_msgs/msg/TFMessage", {"transforms": tfs}, 0.0, latched=True)

    def sensors(self, t: float) -> npt.NDArray[np.float64] | None:
        """Write this physics step's sensor messages; return the tool position if a pose went."""
        tcp = None
        if self.step % self.pose_every == 0:
            tcp, tq = self.world.tcp_pose()
            pose = {
                "position": {"x": tcp[0], "y": tcp[1], "z": tcp[2]},
                "orientation": _quat_msg(tq),
            }
            msg = {"header": {"frame_id": "world"}, "pose": pose}
            self.emit("/ee_pose", "geometry_msgs/msg/PoseStamped", msg, t)
        if self.step % self.joint_every == 0:
            qpos, qvel = self.world.joint_state()
            msg = {
                "header": {"frame_id": ""}, "name": self.world.joint_names,
                "position": qpos, "velocity": qvel,
            }  # fmt: skip
            self.emit("/joint_states", "sensor_msgs/msg/JointState", msg, t)
        return tcp

    def robot(self, prefix: Trajectory) -> None:
        """Drive the robot's part of a correction: it follows ``prefix``, one pose per 10 ms."""
        world, per_s = self.world, round(1.0 / self.dt)
        for k in range(len(prefix.pos)):
            world.command_joints(world.joint_targets(prefix.pos[k], prefix.yaw[k], prefix.tilt[k]))
            for _ in range(self.ik_every):
                t = self.step * self.dt
                lab = prefix.label[k]
                if lab != self.label or self.step % per_s == 0:
                    self.label = lab
                    self.note(t, {"mode": "robot"})
                world.step()
                self.sensors(t)
                self.step += 1
        self.label = ""  # the supervisor's first note says it took over

    def stroke(self, stroke: Stroke, hand: _Hand, mode: dict[str, Any], corrected: bool) -> None:
        """Move the operator's hand along one stroke (min-jerk), with tremor and drift."""
        world, dt, stats = self.world, self.dt, self.stats
        n = max(1, round(stroke.duration_s / dt))
        a, b = np.asarray(stroke.start), np.asarray(stroke.end)
        moving = bool(np.any(a != b))
        for i in range(n):
            t = self.step * dt
            if stroke.label != self.label:
                took_over = corrected and not self.label
                if self.label:
                    stats.subtask_s[self.label] = t - self.subtask_start
                self.label, self.subtask_start = stroke.label, t
                self.note(t, mode | ({"takeover": True} if took_over else {}))
            elif self.step % round(1.0 / dt) == 0:
                self.note(t, mode)
            if self.step % self.ik_every == 0:
                pose = a + (b - a) * _min_jerk((i + 1) / n)
                target = pose[:3] + hand.tremor(t)
                if self.label == "T2" and moving:
                    # the level wanders while raking; it fades in and out with the stroke,
                    # so holding still at TP1/TP2 is still
                    target[2] += hand.height_drift(t) * math.sin(math.pi * (i + 1) / n)
                world.command_joints(world.joint_targets(target, pose[3], pose[4]))
            world.step()
            tcp = self.sensors(t)
            if tcp is not None and self.label == "T2":
                stats.t2_height_dev_m.append(float(tcp[2] - self.scene.zinc_level_m))
            if self.step % 12 == 0:
                self._clearance()
            self.step += 1

    def _clearance(self) -> None:
        cs = self.world.contacts(margin=0.05)
        if cs:
            stats = self.stats
            dmin = min(d for _, d in cs)
            stats.min_clearance_m = min(stats.min_clearance_m, dmin)
            stats.collisions += int(dmin <= 0.0)
            if dmin <= 0.0:
                stats.contact_kinds.add(min(cs, key=lambda c: c[1])[0] + f"@{self.label}")

    def finish(self) -> None:
        """Close the log: the last sub-task's time, the ``end`` note, duration, dross."""
        t = self.step * self.dt
        self.stats.subtask_s[self.label] = t - self.subtask_start
        data = json.dumps({"subtask": "end", "demo": self.seed})
        self.emit("/teleop/annotation", "std_msgs/msg/String", {"data": data}, t)
        self.stats.duration_s = t
        if self.world.balls:
            self.stats.balls_in_bucket = int(
                self.world.in_bucket(self.world.ball_positions()).sum()
            )
        self.stats.messages = self.counts


def record_skim_demo(
    scene: SkimScene,
    op: SkimOperator,
    seed: int,
    path: Path,
    frames: TaskFrames | None = None,
    balls: bool = True,
    prefix: Trajectory | None = None,
) -> SkimDemoStats:
    """Perform one skimming cycle and write it to ``path`` as a ROS 2 MCAP log.

    Parameters
    ----------
    scene, op : SkimScene, SkimOperator
        Scene and operator parameters.
    seed : int
        Seeds the frame poses, the dross and every choice of the operator.
    path : Path
        Output ``.mcap`` file.
    frames : TaskFrames, optional
        Task frames to use instead of sampling them.
    balls : bool
        Simulate the 30 dross balls (slower, realistic contacts).
    prefix : Trajectory, optional
        A correction of ``lfd improve``: the robot first follows these tool poses (one
        per 10 ms, annotated ``"mode": "robot"``); the operator - the supervisor - then
        takes over with the rest of the cycle from the start of raking (the pause at
        TP1, T2, T3), annotated ``"mode": "supervisor"``.

    Returns
    -------
    SkimDemoStats
    """
    rng = np.random.default_rng(seed)
    frames = frames or sample_frames(scene, rng)
    strokes = plan_strokes(scene, op, frames, rng)
    hand = _Hand(op, rng)
    if prefix is not None:
        # the supervisor's part: from the pause at TP1 that starts raking on
        first_t2 = min(i for i, s in enumerate(strokes) if s.label == "T2")
        strokes = strokes[first_t2:]
    stats = SkimDemoStats(frames=frames)
    with bullet_client() as cid, Ros2McapWriter(path) as out:
        world = SkimWorld(cid, scene, frames, rng, balls=balls)
        rec = _Recorder(world, out, scene, op, rng, seed, stats)
        rec.frames(frames)
        first = strokes[0].start
        if prefix is not None:
            first = (*prefix.pos[0], prefix.yaw[0], prefix.tilt[0])
        world.reset_joints(world.joint_targets(first[:3], first[3], first[4]))
        # let the balls settle on the zinc before the operator starts
        for _ in range(round(0.5 / scene.time_step_s)):
            world.step()
        mode = {} if prefix is None else {"mode": "supervisor"}
        if prefix is not None:
            rec.robot(prefix)
        for stroke in strokes:
            rec.stroke(stroke, hand, mode, prefix is not None)
        rec.finish()
    return stats
