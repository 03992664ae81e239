"""A simulated operator skimming dross through a haptic device, logged as a ROS 2 arm.

The operator performs one skimming cycle of the thesis (§4.2): T1 from the start pose
to the entry point TP1, T2 raking at the zinc level from TP1 to the exit point TP2,
T3 scooping - lifting at TP2 - and carrying the dross to the bucket TP3 to dump it: the
scoop is lowered to ``dump_drop_m`` below TP3 with its front edge over the bucket and
tilted slowly (``dump_tilt_deg`` over ``dump_s``), so the dross rolls off into it.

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

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from lfdpipe.io.rollouts import EPOCH_NS
from lfdpipe.io.ros2write import Ros2McapWriter
from lfdpipe.sim._bullet import bullet_client
from lfdpipe.sim.hand import Hand, Pose, Stroke, move
from lfdpipe.sim.rosout import ArmLog
from lfdpipe.sim.skim import SkimWorld, TaskFrames, sample_frames, scoop_front
from lfdpipe.sim.skim_exec import Observation, Trajectory
from lfdpipe.sim.skim_params import SkimOperator, SkimScene

__all__ = [
    "SkimDemoStats",
    "record_skim_demo",
    "plan_strokes",
    "dump_pose",
    "rake_ends",
    "ZINC_DEPTH_M",
    "ClosedLoopOperator",
    "strokes_trajectory",
]

#: The operator holds the scoop plate this far below the zinc level while raking, so
#: the floating dross passes over the plate.
ZINC_DEPTH_M = 0.008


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


def dump_pose(op: SkimOperator, frames: TaskFrames) -> Pose:
    """Return the level pose (x, y, z, yaw, tilt) the scoop is tilted from over the bucket.

    ``dump_drop_m`` below TP3 and ``dump_back_m`` behind it along the scoop's open front
    (TP3's yaw), so that the front edge, where the dross rolls off, is over the bucket.
    """
    fx, fy = scoop_front(frames.yaw3)
    x, y, z = frames.tp3
    return (x - op.dump_back_m * fx, y - op.dump_back_m * fy, z - op.dump_drop_m, frames.yaw3, 0.0)


def rake_ends(
    frames: TaskFrames, offset_m: float = 0.0, reach_m: float = 0.0, start_m: float = 0.0
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Return the raking stroke's start and end (x, y): TP1 and TP2, or a lane beside them.

    ``offset_m`` moves both sideways (to the left of TP1 -> TP2), ``reach_m`` takes the
    end that much farther than TP2, ``start_m`` the start that much closer to it.
    """
    p1, p2 = np.asarray(frames.tp1[:2]), np.asarray(frames.tp2[:2])
    u = (p2 - p1) / max(float(np.linalg.norm(p2 - p1)), 1e-9)
    n = np.array([-u[1], u[0]])
    return p1 + offset_m * n + start_m * u, p2 + offset_m * n + reach_m * u


def plan_strokes(
    scene: SkimScene, op: SkimOperator, frames: TaskFrames, rng: np.random.Generator,
    start: Pose | None = None, offset_m: float = 0.0, reach_m: float = 0.0,
    start_m: float = 0.0,
) -> list[Stroke]:  # fmt: skip
    """Plan the operator's intended strokes for one cycle, labelled with their sub-task.

    From ``start`` (default: the home pose), raking the lane of :func:`rake_ends`.
    """
    factor = 1.0 + rng.uniform(-op.speed_jitter, op.speed_jitter)
    v1, v2, v3 = (s * factor for s in op.speed_mps)
    z_rake = scene.zinc_level_m - ZINC_DEPTH_M
    home = start or (*scene.home, frames.yaw1, 0.0)
    (x1, y1), (x2, y2) = rake_ends(frames, offset_m, reach_m, start_m)
    above1 = (x1, y1, scene.zinc_level_m + 0.07, frames.yaw1, 0.0)
    at1 = (x1, y1, z_rake, frames.yaw1, 0.0)
    at2 = (x2, y2, z_rake, frames.yaw2, 0.0)
    lift = (x2, y2, scene.zinc_level_m + op.lift_height_m, frames.yaw2, 0.0)
    above3 = dump_pose(op, frames)
    dump = (*above3[:4], math.radians(op.dump_tilt_deg))

    def overshoot(a: Any, b: Any, speed: float, label: str) -> list[Stroke]:
        k = rng.uniform(0.3, 1.0) * op.overshoot
        over = tuple(
            bb + k * (bb - aa) if i < 3 else bb for i, (aa, bb) in enumerate(zip(a, b, strict=True))
        )
        first = move(a, over, speed, label)  # type: ignore[arg-type]
        return [first, Stroke(over, b, rng.uniform(0.6, 1.0), label)]  # type: ignore[arg-type]

    strokes: list[Stroke] = [Stroke(home, home, rng.uniform(*op.pause_s), "T1")]
    strokes += overshoot(home, above1, v1, "T1")
    strokes.append(move(above1, at1, v1 * 0.5, "T1"))
    strokes.append(Stroke(at1, at1, rng.uniform(*op.pause_s), "T2"))
    strokes.append(move(at1, at2, v2, "T2"))
    strokes.append(Stroke(at2, at2, rng.uniform(*op.pause_s), "T2"))
    strokes.append(move(at2, lift, v3 * 0.6, "T3"))
    strokes += overshoot(lift, above3, v3, "T3")
    strokes.append(move(above3, dump, v3, "T3", min_s=op.dump_s))
    strokes.append(Stroke(dump, dump, 1.0, "T3"))
    strokes.append(move(dump, above3, v3, "T3", min_s=1.0))
    return strokes


def _raking(stroke: Stroke) -> bool:
    """Whether ``stroke`` moves the scoop in T2 (where the hand's height drifts)."""
    return stroke.label == "T2" and stroke.start != stroke.end


class _Recorder:
    """One demonstration being recorded: the simulated arm, the log, the clock.

    Every message gets a header stamp with the operator's jitter and a log time 0.2-1.5
    ms after it, both drawn from the demonstration's ``rng`` in message order
    (:class:`~lfdpipe.sim.rosout.ArmLog`).
    """

    def __init__(
        self, world: SkimWorld, out: Ros2McapWriter, scene: SkimScene, op: SkimOperator,
        rng: np.random.Generator, seed: int, stats: SkimDemoStats,
    ) -> None:  # fmt: skip
        self.world, self.scene, self.op = world, scene, op
        self.seed, self.stats = seed, stats
        t0_ns = EPOCH_NS + seed * 3_600_000_000_000
        self.log = ArmLog(out, rng, t0_ns, op.stamp_jitter_s, (2e5, 1.5e6))
        self.dt = scene.time_step_s
        self.pose_every = max(1, round(1.0 / (scene.pose_rate_hz * self.dt)))
        self.joint_every = max(1, round(1.0 / (scene.joint_rate_hz * self.dt)))
        self.ik_every = max(1, round(0.01 / self.dt))
        self.step = 0
        self.label = ""
        self.subtask_start = 0.0

    def note(self, t: float, fields: dict[str, Any]) -> None:
        """Write an annotation: the sub-task (and who drives), for scoring only."""
        self.log.note(t, {"subtask": self.label, "demo": self.seed} | fields)

    def frames(self, frames: TaskFrames) -> None:
        """Write the task frames on ``/tf_static`` (latched)."""
        self.log.frames({
            name: (p, {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)})
            for name, (p, yaw) in frames.as_dict().items()
        })  # fmt: skip

    def sensors(self, t: float) -> npt.NDArray[np.float64] | None:
        """Write this physics step's sensor messages; return the tool position if a pose went."""
        tcp = None
        if self.step % self.pose_every == 0:
            tcp, tq = self.world.tcp_pose()
            self.log.pose(t, tcp, tq)
        if self.step % self.joint_every == 0:
            self.log.joints(t, self.world.joint_names, *self.world.joint_state())
        return tcp

    def robot(self, prefix: Trajectory) -> None:
        """Drive the robot's part of a correction: it follows ``prefix``, one pose per 10 ms."""
        world, per_s = self.world, round(1.0 / self.dt)
        for k in range(len(prefix.pos)):
            world.motor(world.joint_targets(prefix.pos[k], prefix.yaw[k], prefix.tilt[k]))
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

    def stroke(self, stroke: Stroke, hand: Hand, mode: dict[str, Any], corrected: bool) -> None:
        """Move the operator's hand along one stroke (min-jerk), with tremor and drift."""
        world, dt, stats = self.world, self.dt, self.stats
        n = max(1, round(stroke.duration_s / dt))
        raking = _raking(stroke)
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
                target, pose = hand.along(stroke, i, n, t, raking)
                world.motor(world.joint_targets(target.tolist(), pose[3], pose[4]))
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
        self.log.note(t, {"subtask": "end", "demo": self.seed})
        self.stats.duration_s = t
        if self.world.balls:
            self.stats.balls_in_bucket = int(
                self.world.in_bucket(self.world.ball_positions()).sum()
            )
        self.stats.messages = self.log.counts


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
    hand = Hand(op.tremor_m, op.tremor_hz, op.drift_m, rng)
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
        world.set_joints(world.joint_targets(first[:3], first[3], first[4]))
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


def strokes_trajectory(strokes: list[Stroke], hand: Hand, t0: float, rate_hz: float) -> Trajectory:
    """Return the hand's path along ``strokes`` at ``rate_hz``: min-jerk, tremor, drift.

    As :meth:`_Recorder.stroke` moves the hand, at the control rate of reproduction;
    ``t0`` is the hand's clock (s) at the first tick.
    """
    pos, yaw, tilt, label = [], [], [], []
    t = t0
    for st in strokes:
        n = max(1, round(st.duration_s * rate_hz))
        raking = _raking(st)
        for i in range(n):
            target, pose = hand.along(st, i, n, t, raking)
            pos.append(target)
            yaw.append(pose[3])
            tilt.append(pose[4])
            label.append(st.label)
            t += 1.0 / rate_hz
    return Trajectory(np.array(pos).reshape(-1, 3), np.array(yaw), np.array(tilt), label)


#: Extra tilt (deg) of a second dump when dross is still on the scoop after the first.
_REDUMP_DEG = 15.0
#: A ball this close to the tool (m) and not in the bucket is on the scoop.
_ON_SCOOP_M = 0.1
#: The scoop stays this far (m) inside the bath's walls when the operator moves the lane.
_WALL_CLEARANCE_M = 0.015


class ClosedLoopOperator:
    """The simulated operator of ``lfd synth`` skimming in closed loop for a time budget.

    The manual baseline of the dross removal: the thesis' operator watches the bath and
    the scoop, and so does this one, with the demonstrations' hand (speeds, tremor,
    drift, overshoot, pauses: :func:`plan_strokes`). Called by
    :func:`~lfdpipe.sim.skim_exec.execute` whenever its last strokes are done:

    - after a dump it looks at the scoop: dross still on it, it tilts
      ``_REDUMP_DEG`` further once and holds;
    - otherwise it looks at the dross still floating in the bath; none left, it stops.
      It rakes again where the dross is: its lane moved sideways to the floating dross'
      median offset from TP1 -> TP2, from just behind the nearest ball (not before TP1)
      and on past TP2 until the scoop's front edge reaches the farthest ball, as far as
      the scoop stays ``_WALL_CLEARANCE_M`` inside the bath's walls.

    Every trajectory is cut at the end of the budget.
    """

    def __init__(
        self, scene: SkimScene, op: SkimOperator, frames: TaskFrames, rate_hz: float,
        budget_s: float, rng: np.random.Generator,
    ) -> None:  # fmt: skip
        self.scene, self.op, self.frames, self.rate_hz = scene, op, frames, rate_hz
        self.budget_ticks = round(budget_s * rate_hz)
        self.rng = rng
        self.hand = Hand(op.tremor_m, op.tremor_hz, op.drift_m, rng)
        self.dumped = False  # the last trajectory ended with a dump
        self.passes: list[dict[str, float]] = []

    def first(self) -> Trajectory:
        """Return the first cycle: from the home pose, raking TP1 -> TP2."""
        return self._cycle(None, 0, 0.0, 0.0, 0.0)

    def __call__(self, obs: Observation) -> Trajectory | None:
        """Return what to do next, having seen ``obs``; None when done or out of time."""
        if obs.tick >= self.budget_ticks:
            return None
        here: Pose = (float(obs.tcp[0]), float(obs.tcp[1]), float(obs.tcp[2]), obs.yaw, obs.tilt)
        if self.dumped:
            self.dumped = False
            near = np.linalg.norm(obs.balls - obs.tcp, axis=1) < _ON_SCOOP_M
            if np.any(near & ~obs.in_bucket):
                return self._redump(here, obs.tick)
        floating = self._floating(obs.balls)
        if not len(floating):
            return None
        return self._cycle(here, obs.tick, *self._lane(floating))

    # -- what it sees ------------------------------------------------------------------
    def _floating(self, balls: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        sc = self.scene
        (cx, cy), (sx, sy) = sc.bath_center, sc.bath_size
        on = (
            (np.abs(balls[:, 2] - sc.zinc_level_m) < 0.03)
            & (np.abs(balls[:, 0] - cx) < sx / 2) & (np.abs(balls[:, 1] - cy) < sy / 2)
        )  # fmt: skip
        return balls[on]

    def _lane(self, floating: npt.NDArray[np.float64]) -> tuple[float, float, float]:
        """Return the lane towards the floating dross: offset, reach past TP2, start after TP1."""
        f = self.frames
        p1, p2 = np.asarray(f.tp1[:2]), np.asarray(f.tp2[:2])
        length = float(np.linalg.norm(p2 - p1))
        u = (p2 - p1) / length
        n = np.array([-u[1], u[0]])
        rel = floating[:, :2] - p1
        depth = self.scene.tool_size[1]
        along = rel @ u
        r = self.scene.ball_radius_m
        offset = float(np.median(rel @ n))
        reach = max(0.0, float(along.max()) + r - length - depth / 2)
        # the back lip a ball's width behind the nearest ball, never behind TP1 or past TP2
        start = min(max(0.0, float(along.min()) - r - depth / 2 - 2 * r), length)
        # as far as the scoop stays clear of the walls at both ends (2 mm steps): sideways,
        # then past TP2 (where the end alone moves)
        while offset != 0.0 and not all(self._clear(offset, reach, start)):
            offset = math.copysign(max(0.0, abs(offset) - 0.002), offset)
        while reach > 0.0 and not self._clear(offset, reach, start)[1]:
            reach = max(0.0, reach - 0.002)
        return offset, reach, start

    def _clear(self, offset: float, reach: float, start: float) -> tuple[bool, bool]:
        """Whether the scoop stays inside the bath by the clearance at the lane's two ends."""
        sc, f = self.scene, self.frames
        (cx, cy), (sx, sy) = sc.bath_center, sc.bath_size
        w, d = sc.tool_size[0] / 2, sc.tool_size[1] / 2
        out = []
        for end, yaw in zip(rake_ends(f, offset, reach, start), (f.yaw1, f.yaw2), strict=True):
            front = scoop_front(yaw)
            across = np.array([front[1], -front[0]])  # the tool's x axis
            corners = [end + i * w * across + j * d * front for i in (-1, 1) for j in (-1, 1)]
            out.append(
                all(
                    abs(c[0] - cx) <= sx / 2 - _WALL_CLEARANCE_M
                    and abs(c[1] - cy) <= sy / 2 - _WALL_CLEARANCE_M
                    for c in corners
                )
            )
        return out[0], out[1]

    # -- what it does ------------------------------------------------------------------
    def _cut(self, traj: Trajectory, tick: int) -> Trajectory:
        k = max(0, self.budget_ticks - tick)
        return Trajectory(traj.pos[:k], traj.yaw[:k], traj.tilt[:k], traj.label[:k])

    def _cycle(
        self, here: Pose | None, tick: int, offset: float, reach: float, start: float
    ) -> Trajectory:
        strokes = plan_strokes(
            self.scene, self.op, self.frames, self.rng, here, offset, reach, start
        )
        self.dumped = True
        self.passes.append({"t_s": round(tick / self.rate_hz, 2), "offset_m": round(offset, 4),
                            "reach_m": round(reach, 4), "start_m": round(start, 4)})  # fmt: skip
        traj = strokes_trajectory(strokes, self.hand, tick / self.rate_hz, self.rate_hz)
        return self._cut(traj, tick)

    def _redump(self, here: Pose, tick: int) -> Trajectory:
        tilt = math.radians(self.op.dump_tilt_deg + _REDUMP_DEG)
        dump = (*here[:4], tilt)
        level = (*here[:4], 0.0)
        strokes = [
            move(here, dump, self.op.speed_mps[2], "T3", min_s=self.op.dump_s),
            Stroke(dump, dump, 1.0, "T3"),
            move(dump, level, self.op.speed_mps[2], "T3", min_s=1.0),
        ]
        traj = strokes_trajectory(strokes, self.hand, tick / self.rate_hz, self.rate_hz)
        return self._cut(traj, tick)
