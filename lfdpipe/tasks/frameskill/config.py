"""The frame-skill family's config sections: any arm URDF, named task frames, sub-tasks.

An arm whose skill is a sequence of sub-tasks, each moving the tool relative to some
task frames (an object, a goal, a bucket), is a frame-skill task: ``[robot]`` (the URDF
and its end-effector link), ``[skill.frames.<name>]`` (where each frame's pose is
logged; the ``world`` frame - the robot base - is always there),
``[skill.subtasks.<name>]`` in order (segmentation rule, target, relevant frames, K),
``[scene]`` (ranges the frames are drawn from, for ``lfd synth`` and the unseen
placements of ``lfd reproduce``) and
``[operator]`` (the simulated demonstrator). ``configs/reach.toml`` documents each key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
import numpy.typing as npt

from lfdpipe.errors import InputError
from lfdpipe.io.urdf import Urdf, read_urdf, resolve_urdf
from lfdpipe.sections import (
    COVAR,
    LABEL_RE,
    LABEL_RULE,
    NONNEG,
    NONNEG_RANGE,
    POS,
    SIGNAL,
    SIGNAL_OR_NONE,
    Config,
    ExtractBase,
    FitBase,
    ImproveBase,
    IngestConfig,
    KeyCheck,
    ReportClaims,
    Section,
    SegmentBase,
)
from lfdpipe.sim.arm_exec import Control
from lfdpipe.sim.retime import ToolLimits

__all__ = [
    "SubtaskLimits",
    "FrameSkillImprove",
    "FrameSkillConfig",
    "Robot",
    "FrameSource",
    "Subtask",
    "Skill",
    "FrameRange",
    "FrameSkillScene",
    "SceneBox",
    "FrameSkillOperator",
    "FrameSkillExtract",
    "FrameSkillSegment",
    "FrameSkillFit",
    "FrameSkillReproduce",
    "ArmControl",
    "WORLD",
    "RULES",
]

#: The robot base frame, available to every sub-task without being logged.
WORLD = "world"
#: Registered segmentation rules (``subtasks.<name>.rule``).
RULES = ("reach", "rest", "height", "arrive", "leave", "end")


@dataclass(frozen=True)
class Robot(Section):
    """The arm: a URDF (a path, or one shipped in ``pybullet_data``) and its tool link."""

    urdf: str = "franka_panda/panda.urdf"
    ee_link: str = "panda_hand"
    tcp_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    home_joints: tuple[float, ...] = ()
    ik_iterations: int = field(default=100, metadata={"ge": 1, "le": 10000})


@dataclass(frozen=True)
class FrameSource(Section):
    """Where one task frame's pose is logged: a ``/tf_static`` child, a pose signal, columns.

    ``columns``: columns of a table's signal ``table`` (its first row): 3 (x, y, z; no
    rotation), 4 (x, y, z, yaw in deg) or 7 (x, y, z, qw, qx, qy, qz).
    """

    tf_child: str = ""
    signal: str = field(default="", metadata=SIGNAL_OR_NONE)
    columns: tuple[str, ...] = ()

    def check(self) -> None:
        """Raise ValueError unless exactly one source is named, columns 3, 4 or 7."""
        if sum(map(bool, (self.tf_child, self.signal, self.columns))) != 1:
            raise ValueError("a frame needs exactly one of tf_child, signal or columns")
        if self.columns and len(self.columns) not in (3, 4, 7):
            raise ValueError(f"columns expected 3, 4 or 7 names, got {len(self.columns)}")


@dataclass(frozen=True)
class Subtask(Section):
    """One sub-task: how it is cut, where it ends, which frames it is learned in, K.

    ``rule = "reach"``: the sub-task ends at the first sample after its start where the
    tool is within ``distance_m`` of its target (the ``target`` frame's origin moved by
    ``offset_m`` in that frame) and slower than ``rest_mps``. ``"rest"``: at the first
    rest (slower than ``rest_mps``) after the tool moved (faster than twice that).
    ``"height"``: where the tool's height in the ``target`` frame leaves ``band_m`` after
    having been inside it (a stroke at a level, such as raking at the zinc surface).
    ``"arrive"``: just before the tool first rests *at* its target - horizontally within
    ``distance_m`` of it, its height in the target frame strictly inside ``band_m``,
    slower than ``rest_mps`` - so the rest starts the next sub-task (the skim's T1 ends
    where the scoop settles at the entry point). ``"leave"``: at the tool's last rest at
    its target (as for ``arrive``) in the rest of the episode, before it leaves for good
    (T2 ends where the scoop last rests at the exit point, then lifts). ``"end"``: the
    sub-task runs to the end of the episode (the last sub-task only).
    """

    rule: str = field(default="reach", metadata={"choices": RULES})
    target: str = WORLD
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    frames: tuple[str, ...] = (WORLD,)
    k: int = field(default=4, metadata={"ge": 1, "le": 32})
    # a sub-task's end is within centimetres of its target, never a metre off
    distance_m: float = field(default=0.01, metadata={"gt": 0.0, "le": 1.0})
    rest_mps: float = field(default=0.02, metadata=POS)
    band_m: tuple[float, float] = (-0.01, 0.01)
    duration_s: float = field(default=2.0, metadata={"gt": 0.0, "le": 3600.0})

    def check(self) -> None:
        """Raise ValueError for a reversed band or a frame listed twice."""
        if self.band_m[0] > self.band_m[1]:
            raise ValueError(f"band_m is reversed: {list(self.band_m)} (expected [low, high])")
        if not self.frames:
            raise ValueError("frames is empty: name the frames the sub-task is learned in")
        twice = sorted({f for f in self.frames if self.frames.count(f) > 1})
        if twice:
            raise ValueError(f"frames lists {twice[0]!r} twice: {list(self.frames)}")


@dataclass(frozen=True)
class Skill(Section):
    """The task frames (``[skill.frames.<name>]``) and the sub-tasks in order."""

    frames: dict[str, FrameSource] = field(default_factory=dict)
    subtasks: dict[str, Subtask] = field(default_factory=dict)
    # where the skill's frame - every pose of the data and of [scene] - lies in the arm's
    # world: x, y, z (m), yaw (deg); a table of poses recorded around another origin is
    # executed in the arm's workspace this way
    origin: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    def check(self) -> None:
        """Raise ValueError for no sub-task, a bad name, or a sub-task naming an unknown frame."""
        if not self.subtasks:
            raise ValueError("needs at least one sub-task ([skill.subtasks.<name>])")
        for kind, table in (("frame", self.frames), ("sub-task", self.subtasks)):
            for n in table:
                if not LABEL_RE.fullmatch(n):
                    raise ValueError(f"{kind} name {n!r}: {LABEL_RULE}")
        if WORLD in self.frames:
            raise ValueError(f"frame {WORLD!r} is the robot base; it is not logged")
        known = {WORLD, *self.frames}
        ends = [n for n, sub in list(self.subtasks.items())[:-1] if sub.rule == "end"]
        if ends:
            raise ValueError(
                f"sub-task {ends[0]!r} has rule 'end' (it runs to the end of the episode): "
                "only the last sub-task can"
            )
        for name, sub in self.subtasks.items():
            for key, f in (*(("frames", f) for f in sub.frames), ("target", sub.target)):
                if f not in known:
                    names = ", ".join(sorted(known))
                    raise ValueError(
                        f"sub-task {name!r} names frame {f!r} (subtasks.{name}.{key}), not one "
                        f"of {names}"
                    )


@dataclass(frozen=True)
class FrameRange(Section):
    """Where a frame is placed in a scene: a box of positions and a yaw range (world)."""

    low_m: tuple[float, float, float] = (0.4, -0.2, 0.0)
    high_m: tuple[float, float, float] = (0.6, 0.2, 0.0)
    yaw_deg: tuple[float, float] = (-30.0, 30.0)

    def middle(self) -> FrameRange:
        """Return the range shrunk to its middle: the frame always at one pose."""
        mid = tuple((lo + hi) / 2 for lo, hi in zip(self.low_m, self.high_m, strict=True))
        yaw = (self.yaw_deg[0] + self.yaw_deg[1]) / 2
        return FrameRange(mid, mid, (yaw, yaw))  # type: ignore[arg-type]

    def check(self) -> None:
        """Raise ValueError unless the box and the yaw range run from low to high."""
        for axis, lo, hi in zip("xyz", self.low_m, self.high_m, strict=True):
            if lo > hi:
                raise ValueError(
                    f"low_m {axis} {lo} exceeds high_m {axis} {hi} (a box from low to high)"
                )
        if self.yaw_deg[0] > self.yaw_deg[1]:
            raise ValueError(f"yaw_deg is reversed: {list(self.yaw_deg)} (expected [low, high])")


@dataclass(frozen=True)
class SceneBox(Section):
    """An obstacle the arm must not touch: a box in the skill's frame or in a task frame's.

    ``center_m`` and ``yaw_deg`` place it in ``frame`` (``world``: the skill's frame; a
    task frame: it moves with that frame in every placement, as a fixture bolted to the
    object would); ``size_m`` is its full extent along its own axes.
    """

    center_m: tuple[float, float, float] = (0.5, 0.0, 0.1)
    size_m: tuple[float, float, float] = field(default=(0.1, 0.1, 0.1), metadata=POS)
    yaw_deg: float = field(default=0.0, metadata={"ge": -360.0, "le": 360.0})
    frame: str = WORLD


@dataclass(frozen=True)
class FrameSkillScene(Section):
    """The arm's scene: frame placements, the table, obstacles the monitor watches.

    ``frames`` are where ``lfd synth`` and the unseen ``lfd reproduce`` placements draw
    the task frames from; ``boxes`` (``[scene.boxes.<name>]``) are obstacles: an arm link
    touching one stops a reproduction (``collision_stop`` naming it) and counts as a
    collision of a synthetic demonstration.
    """

    # the cell (lfdpipe.tasks.frameskill.cells): the family's own, a table with boxes
    kind: str = field(default="tabletop", metadata={"choices": ("tabletop",)})
    frames: dict[str, FrameRange] = field(default_factory=dict)
    # the table top the arm's base stands on (world z)
    table_z_m: float = field(default=0.0, metadata={"ge": -2.0, "le": 2.0})
    boxes: dict[str, SceneBox] = field(default_factory=dict)


@dataclass(frozen=True)
class FrameSkillOperator(Section):
    """``lfd synth``: a demonstrator moving the tool through the sub-tasks' targets.

    Each sub-task is a minimum-jerk move of ``subtasks.<name>.duration_s`` (scaled per
    demonstration by U(1 -/+ ``speed_jitter``)) to its target through a via point lifted
    ``lift_m`` (uniform range) above the straight line, then a rest of ``rest_s``; the
    hand's tremor (``position_noise_m``, ``tremor_m``) on every sample.
    """

    rate_hz: float = field(default=100.0, metadata={"gt": 0.0, "le": 1000.0})
    lift_m: tuple[float, float] = field(default=(0.05, 0.12), metadata=NONNEG_RANGE)
    speed_jitter: float = field(default=0.1, metadata={"ge": 0.0, "le": 0.5})
    rest_s: float = field(default=0.3, metadata={"ge": 0.0, "le": 60.0})
    # a hand's tremor is millimetres: white noise per sample ...
    position_noise_m: float = field(default=0.0005, metadata={"ge": 0.0, "le": 0.1})
    # ... and, tremor_m > 0, a smooth tremor of that amplitude near tremor_hz (sim/hand.py:
    # three sinusoids per axis, as the skim's operator's hand through its haptic device)
    tremor_m: float = field(default=0.0, metadata={"ge": 0.0, "le": 0.05})
    tremor_hz: float = field(default=6.0, metadata={"gt": 0.0, "le": 50.0})


@dataclass(frozen=True)
class FrameSkillExtract(ExtractBase):
    """``lfd extract``: the tool pose on a common clock, seen from every task frame.

    The pose comes from ``pose_signal``: a PoseStamped signal, or with ``pose_columns``
    the named columns of a table (3: position only, 7: with the orientation, wxyz).
    ``smoother``: the positions are smoothed on the common clock (a hand's tremor through
    a haptic device: ``savgol``), before the speed and the frames' views.
    """

    rate_hz: float = field(default=50.0, metadata={"gt": 0.0, "le": 1000.0})
    pose_signal: str = field(default="ee_pose", metadata=SIGNAL)
    pose_columns: tuple[str, ...] = ()
    tf_signal: str = field(default="tf_static", metadata=SIGNAL)
    # the positions' smoother on the common clock: none, average, savgol or butter
    # (zero-phase), with its window (samples), order and cutoff
    smoother: str = field(
        default="none", metadata={"choices": ("none", "average", "savgol", "butter")}
    )
    smoother_window: int = field(default=11, metadata={"ge": 1, "le": 10001})
    smoother_order: int = field(default=3, metadata={"ge": 0, "le": 10})
    smoother_cutoff_hz: float = field(default=5.0, metadata=POS)

    def check(self) -> None:
        """Raise ValueError unless pose_columns names 3 or 7 columns (or none)."""
        if self.pose_columns and len(self.pose_columns) not in (3, 7):
            raise ValueError("pose_columns expected 3 (x, y, z) or 7 (x, y, z, qw, qx, qy, qz)")


@dataclass(frozen=True)
class FrameSkillSegment(SegmentBase):
    """``lfd segment``: the sub-tasks in order, each cut by its rule, and their phase.

    ``cutoff_hz`` > 0: the rules see the tool's positions low-passed at this cutoff
    (zero-phase Butterworth, order 4) and the speed of those, so a hand's tremor does not
    read as motion; 0: the extracted positions and speed. ``phase``: ``"time"`` - the time
    within the sub-task over its duration; ``"dtw"`` - each demonstration's sub-task
    aligned by DTW onto the one of median length, in the sub-task's first frame.
    ``ignore_labels``: annotation labels that name no sub-task (a rest after the task),
    left out of the agreement.
    """

    method: str = field(default="subtasks", metadata={"choices": ("subtasks",)})
    cutoff_hz: float = field(default=0.0, metadata={"ge": 0.0, "le": 500.0})
    phase: str = field(default="time", metadata={"choices": ("time", "dtw")})
    ignore_labels: tuple[str, ...] = ()


@dataclass(frozen=True)
class FrameSkillFit(FitBase):
    """``lfd fit``: one TP-GMM per sub-task over [input, x, y, z(, tilt)] in its frames.

    ``input``: the GMR input, the sub-task's ``phase`` (``[segment] phase``) or its time
    (s). ``tp_init``: EM starts from equal bins along the input, or from k-means.
    ``tilt``: also learn the tool's tilt about its own x axis (frame-invariant), for a
    skill whose orientation matters (a scoop that dumps); without it the reproduction
    holds the demonstrations' mean orientation. ``relevance_points``: input values at
    which each frame's relevance is stored with the model. ``world_frame``: also fit each
    sub-task in the ``world`` frame alone, the plain GMM/GMR ``reproduce.world_baseline``
    compares with.
    """

    reg_covar: float = field(default=1e-5, metadata=COVAR)
    max_iter: int = field(default=200, metadata={"ge": 1, "le": 100000})
    tol: float = field(default=1e-5, metadata={"gt": 0.0, "le": 1.0})
    input: str = field(default="phase", metadata={"choices": ("phase", "time")})
    tp_init: str = field(default="time", metadata={"choices": ("time", "kmeans")})
    tilt: bool = False
    relevance_points: int = field(default=100, metadata={"ge": 2, "le": 10000})
    world_frame: bool = True


@dataclass(frozen=True)
class SubtaskLimits(Section):
    """What a sub-task asks of the tool's motion when retimed: ``[reproduce.tool_limits.<name>]``.

    Bounds on the tool's speed, its speed in the horizontal plane, its acceleration
    (norm) and how fast it turns; unset: the joints' limits alone bound it.
    """

    speed_mps: float = field(default=math.inf, metadata=POS)
    horizontal_speed_mps: float = field(default=math.inf, metadata=POS)
    accel_mps2: float = field(default=math.inf, metadata=POS)
    turn_dps: float = field(default=math.inf, metadata=POS)

    def limits(self) -> ToolLimits:
        """Return the retimer's limits."""
        return ToolLimits(self.speed_mps, self.horizontal_speed_mps, self.accel_mps2, self.turn_dps)


@dataclass(frozen=True)
class ArmControl(Section):
    """How the arm executes a reproduction: joint speed limits, the safety monitor, timing.

    The executor (:mod:`lfdpipe.sim.arm_exec`) holds each joint's commanded step to its
    velocity limit (``joint_speed_limits_dps``, one per movable joint; empty: the
    URDF's), stops at a contact or one predicted within ``collision_margin_m``, and
    warns where the tool is more than ``deviation_limit`` Mahalanobis distance (GMR
    covariance) and ``deviation_min_m`` off the learned path. ``ik_every``: IK every
    that many ticks, joint targets interpolated between; ``monitor_reach_m > 0``: the
    monitor skips the ticks in which nothing can come within the margin.

    ``timing``: "demonstrated", each sub-task lasts its demonstrations' duration, at
    their pace along the phase; "time_optimal", the learned path retimed by TOPP-RA
    (:mod:`lfdpipe.sim.retime`) under the joints' velocity and acceleration limits
    (``joint_accel_limits_dps2``) at ``limit_fraction`` of each, and each sub-task's
    limits on the tool (``tool_limits``), every sub-task from rest to rest.
    """

    joint_speed_limits_dps: tuple[float, ...] = field(default=(), metadata=POS)
    collision_margin_m: float = field(default=0.0, metadata=NONNEG)
    deviation_limit: float = field(default=3.0, metadata={"gt": 0.0, "le": 100.0})
    deviation_min_m: float = field(default=0.0, metadata=NONNEG)
    ik_every: int = field(default=1, metadata={"ge": 1, "le": 100})
    monitor_reach_m: float = field(default=0.0, metadata=NONNEG)
    timing: str = field(
        default="demonstrated", metadata={"choices": ("demonstrated", "time_optimal")}
    )
    # per joint acceleration limits (deg/s^2; a URDF has none): the manufacturer's figures
    joint_accel_limits_dps2: tuple[float, ...] = field(default=(), metadata=POS)
    limit_fraction: float = field(default=0.9, metadata={"gt": 0.0, "le": 1.0})
    tool_limits: dict[str, SubtaskLimits] = field(default_factory=dict)
    # the limit sweep (timing = "time_optimal"; lfdpipe.tasks.frameskill.sweep):
    # "<sub-task>.<key>" of tool_limits, retimed at each of sweep_values in the scenes of
    # the demonstrations (the first sweep_scenes; 0: every one); the largest value that,
    # and every value from the smallest to it, keeps each run successful within
    # sweep_tracking_max_m with no more deviation warnings than at the smallest (and
    # whatever the cell watches) is the one used
    sweep_limit: str = ""
    sweep_values: tuple[float, ...] = field(default=(), metadata=POS)
    sweep_tracking_max_m: float = field(default=0.02, metadata=POS)
    sweep_scenes: int = field(default=0, metadata={"ge": 0, "le": 1000})
    # "every": every value in every swept scene (the whole table); "until_failure": the
    # smallest, then larger values in ascending order up to the first that fails - the
    # same choice
    sweep_search: str = field(default="every", metadata={"choices": ("every", "until_failure")})
    # the training scenes - each demonstration's own frames - reproduced (a cell that runs
    # them: the first training_scenes; 0: every one), the demonstration replayed there
    # as the manual baseline in the first manual_scenes of them (0: every one)
    training_scenes: int = field(default=0, metadata={"ge": 0, "le": 1000})
    manual_scenes: int = field(default=0, metadata={"ge": 0, "le": 1000})
    # the physics of an execution under dynamics (the dross bath's always): the step and the
    # constraint solver's iterations per step
    time_step_s: float = field(default=0.005, metadata={"gt": 0.0, "le": 0.05})
    solver_iterations: int = field(default=10, metadata={"ge": 1, "le": 500})

    def control(self, rate_hz: float) -> Control:
        """Return the executor's settings at the control rate ``rate_hz``."""
        return Control(
            rate_hz, self.collision_margin_m, self.deviation_limit, self.deviation_min_m,
            self.ik_every, self.monitor_reach_m,
            tuple(math.radians(v) for v in self.joint_speed_limits_dps),
        )  # fmt: skip

    def tool(self) -> dict[str, ToolLimits]:
        """Return each sub-task's limits on the tool, by name."""
        return {k: v.limits() for k, v in self.tool_limits.items()}

    def joint_limits(
        self, q: npt.NDArray[np.float64], urdf_vel: npt.NDArray[np.float64], urdf: str
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Return the retimer's joint velocity and acceleration limits (rad/s, rad/s^2).

        ``q`` (n, dof): the joint path to retime; ``urdf_vel``: the URDF's velocity limits,
        used where ``joint_speed_limits_dps`` is empty. ``joint_accel_limits_dps2`` gives
        the first joints' limits in the URDF's order; a joint after them (a gripper's
        finger) must hold still along the path, and the retimer sees the first
        ``len(acc)`` joints only (``q[:, :len(acc)]``). InputError naming ``urdf``
        otherwise.
        """
        vel = np.radians(self.joint_speed_limits_dps) if self.joint_speed_limits_dps else urdf_vel
        acc = np.radians(np.asarray(self.joint_accel_limits_dps2, dtype=np.float64))
        n = len(acc)
        moving = [j for j in range(n, q.shape[1]) if np.ptp(q[:, j]) > 1e-9]
        if n > q.shape[1] or moving or len(vel) < n:
            raise InputError(
                f"[reproduce] joint_accel_limits_dps2: {n} limits for {urdf}'s "
                f"{q.shape[1]} movable joints"
                + (f", and joint {moving[0]} after them moves along the path" if moving else "")
                + (
                    f", joint_speed_limits_dps: {len(vel)}"
                    if len(vel) < n and self.joint_speed_limits_dps
                    else ""
                )
                + ": give one per joint that moves, in the URDF's order"
            )
        return np.asarray(vel[:n], dtype=np.float64), acc

    def check_timing(self, subtasks: list[str]) -> None:
        """Raise KeyCheck unless the timing's settings fit: accel limits, known sub-tasks."""
        if self.timing == "time_optimal" and not self.joint_accel_limits_dps2:
            raise KeyCheck(
                "reproduce.joint_accel_limits_dps2",
                "is empty: timing = 'time_optimal' needs the joints' acceleration limits "
                "(deg/s^2, one per movable joint: the arm maker's figures; a URDF has none)",
                ("reproduce.timing",),
            )
        for name in self.tool_limits:
            if name not in subtasks:
                raise KeyCheck(
                    f"reproduce.tool_limits.{name}",
                    f"names no sub-task of [skill.subtasks] ({', '.join(subtasks)})",
                )
        self._check_sweep(subtasks)

    def _check_sweep(self, subtasks: list[str]) -> None:
        """Raise KeyCheck unless the sweep names a tool limit of a sub-task, with values."""
        if not self.sweep_limit:
            return
        sub, _, key = self.sweep_limit.partition(".")
        keys = [f.name for f in fields(SubtaskLimits)]
        if sub not in subtasks or key not in keys:
            raise KeyCheck(
                "reproduce.sweep_limit",
                f"must be <sub-task>.<key>: a sub-task of [skill.subtasks] ({', '.join(subtasks)})"
                f", a key of [reproduce.tool_limits.*] ({', '.join(keys)}); got "
                f"'{self.sweep_limit}'",
            )
        if self.timing != "time_optimal":
            raise KeyCheck(
                "reproduce.sweep_limit",
                "sweeps a limit of the retimed path: set timing = 'time_optimal'",
                ("reproduce.timing",),
            )
        if len(self.sweep_values) < 1:
            raise KeyCheck("reproduce.sweep_values", "is empty: give the values to sweep")


@dataclass(frozen=True)
class FrameSkillReproduce(ArmControl):
    """``lfd reproduce``: unseen placements, the tolerance of success, the comparison.

    The arm runs at the extract rate, held to its joint speed limits, behind the safety
    monitor, timed as demonstrated or time-optimally (:class:`ArmControl`).
    """

    placements: int = field(default=10, metadata={"ge": 1, "le": 1000})
    seed: int = field(default=900, metadata=NONNEG)
    tolerance_m: float = field(default=0.01, metadata={"gt": 0.0, "le": 1.0})
    world_baseline: bool = True
    # reproduce in the demonstrations' own frames too (training scenes: training_scenes of
    # them), and replay the demonstrations there through the executor as the manual
    # baseline (manual_scenes of them); without replay their logged ends are scored
    training: bool = False
    replay: bool = False
    # "kinematic": the joints are set where they are commanded (a position-controlled arm
    # tracking slow paths); "physics": the simulator's motors track the commands under
    # gravity (each joint's URDF effort at position_gain; time_step_s, solver_iterations),
    # so the arm lags where its motors cannot hold the path
    dynamics: str = field(default="kinematic", metadata={"choices": ("kinematic", "physics")})
    position_gain: float = field(default=0.3, metadata={"gt": 0.0, "le": 1.0})

    def check(self) -> None:
        """Raise KeyCheck when the demonstrations are to be replayed in no training scene."""
        if self.replay and not self.training:
            raise KeyCheck(
                "reproduce.replay",
                "replays the demonstrations in their training scenes: set training = true",
                ("reproduce.training",),
            )


@dataclass(frozen=True)
class FrameSkillImprove(ImproveBase):
    """``lfd improve`` of the family's cell: the weak start and the scenes of a round.

    The loop starts from the demonstrations of ``initial_input`` (default: those of
    ``[ingest] input``), or records ``weak_start_demos`` itself (``07_improve/initial``,
    seeds ``synth.seed + i``) with the frames of ``weak_start_fixed`` held at the middle
    of their ``[scene.frames]`` range: a weak start that never saw them move. Each round
    drives the first ``scenes`` unseen placements of ``lfd reproduce`` (0: every one of
    ``reproduce.placements``); in a failed one the demonstrator takes over at the first
    sub-task the robot did not finish and demonstrates the rest from where the arm
    stands. Updates refit the TP-GMMs on all the data unless ``warm_start``.
    """

    initial_input: Path = Path()
    weak_start_demos: int = field(default=0, metadata={"ge": 0, "le": 100})
    weak_start_fixed: tuple[str, ...] = ()
    scenes: int = field(default=0, metadata={"ge": 0, "le": 1000})
    warm_start: bool = False


@dataclass(frozen=True)
class FrameSkillConfig(Config):
    """A frame-skill run configuration: the generic one with the family's sections."""

    ingest: IngestConfig
    scene: FrameSkillScene
    operator: FrameSkillOperator
    extract: FrameSkillExtract
    segment: FrameSkillSegment
    fit: FrameSkillFit
    reproduce: FrameSkillReproduce
    improve: FrameSkillImprove
    robot: Robot
    skill: Skill
    report: ReportClaims

    def check(self) -> None:
        """Raise KeyCheck unless ``[robot]`` fits its URDF (read as text, no simulator).

        The URDF must exist and be one, ``ee_link`` must be one of its links, and
        ``home_joints`` (when given) holds one value per movable joint, each within
        that joint's limits.
        """
        try:
            urdf = read_urdf(resolve_urdf(self.robot.urdf, self.source.parent))
        except InputError as exc:
            raise KeyCheck("robot.urdf", str(exc).removeprefix("[robot] ")) from None
        if self.robot.ee_link not in urdf.links:
            raise KeyCheck(
                "robot.ee_link",
                f"{self.robot.ee_link!r} is not a link of {self.robot.urdf} "
                f"(links: {', '.join(urdf.links)})",
                ("robot.urdf",),
            )
        self._check_home(urdf)
        self.reproduce.check_timing(list(self.skill.subtasks))
        if self.reproduce.world_baseline and not self.fit.world_frame:
            raise KeyCheck(
                "reproduce.world_baseline",
                "compares with the world-frame models: fit them (fit.world_frame = true)",
                ("fit.world_frame",),
            )
        unknown = sorted(set(self.scene.frames) - set(self.skill.frames))
        if unknown:
            raise KeyCheck(
                f"scene.frames.{unknown[0]}",
                f"places no frame of [skill.frames] ({', '.join(self.skill.frames) or 'none'})",
                ("skill.frames",),
            )
        for name, box in self.scene.boxes.items():
            if name == "table":
                raise KeyCheck("scene.boxes.table", "is the table's name: call the box another")
            if box.frame != WORLD and box.frame not in self.skill.frames:
                raise KeyCheck(
                    f"scene.boxes.{name}.frame",
                    f"{box.frame!r} is not {WORLD!r} or a frame of [skill.frames] "
                    f"({', '.join(self.skill.frames) or 'none'})",
                    ("skill.frames",),
                )
        for name in self.improve.weak_start_fixed:
            if name not in self.skill.frames:
                raise KeyCheck(
                    "improve.weak_start_fixed",
                    f"{name!r} is not a frame of [skill.frames] "
                    f"({', '.join(self.skill.frames) or 'none'})",
                    ("skill.frames",),
                )
        missing = [f for f in self.skill.frames if f not in self.scene.frames]
        if missing:
            raise KeyCheck(
                f"skill.frames.{missing[0]}",
                f"has no placement range [scene.frames.{missing[0]}] (lfd synth and the "
                "unseen placements of lfd reproduce draw the frame from it)",
                ("scene.frames",),
            )

    def _check_home(self, urdf: Urdf) -> None:
        home, joints = self.robot.home_joints, urdf.joints
        if not home:
            return
        if len(home) != len(joints):
            raise KeyCheck(
                "robot.home_joints",
                f"{len(home)} values, {self.robot.urdf} has {len(joints)} movable joints "
                f"({', '.join(j.name for j in joints)})",
                ("robot.urdf",),
            )
        for i, (v, j) in enumerate(zip(home, joints, strict=True)):
            if not j.lower - 1e-9 <= v <= j.upper + 1e-9:
                raise KeyCheck(
                    "robot.home_joints",
                    f"value {i} is {v:g} {j.unit}: {j.name} moves within "
                    f"[{j.lower:g}, {j.upper:g}] {j.unit} ({self.robot.urdf})",
                    ("robot.urdf",),
                )
