"""The reactive family's config sections: any range sensor, named sectors, any action set.

A reactive task is a mobile robot whose policy maps what its range sensor sees now to
one of a set of actions. Everything that differs between robots is a key here, so a
user's own robot needs a config file, not Python: ``[sensor]`` (which kind of range
sensor, how many beams at which headings), ``[extract.sectors]`` (the feature columns),
``[actions]`` (where the demonstrated action comes from and its vocabulary), ``[scene]``
(an optional 2-D world of walls and boxes for the closed loop) and ``[operator]`` (the
simulated demonstrator of ``lfd synth``). ``configs/corridor.toml`` documents each key.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple, Protocol

import numpy as np
import numpy.typing as npt

from lfdpipe.io.episode import EpisodeSignals
from lfdpipe.io.signals import SonarGeometry
from lfdpipe.plugins import load_named, registered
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
from lfdpipe.sim.worlds import SIMULATORS
from lfdpipe.tasks.reactive.layouts import LaidOut, lay_out, scene_layout

__all__ = [
    "ReactiveConfig",
    "Sensor",
    "Sector",
    "Actions",
    "ReactiveScene",
    "OperatorBase",
    "ReactiveOperator",
    "Act",
    "DemoRun",
    "Demonstrator",
    "demonstrator",
    "registered_demonstrators",
    "DEMONSTRATOR_GROUP",
    "ReactiveExtract",
    "ReactiveSegment",
    "ReactiveFit",
    "ReactiveReproduce",
    "ReactiveImprove",
    "unseen_scene",
    "SENSOR_KINDS",
    "SENSOR_KIND_GROUP",
    "SensorKind",
    "sensor_kind",
    "registered_sensor_kinds",
    "REDUCERS",
    "FLAG_RULES",
]

#: Sensor kinds built in (``sensor.kind``): name -> ``module:attribute`` of its SensorKind.
_BUILTIN_KINDS = {
    "laserscan": "lfdpipe.tasks.reactive.kinds:LASERSCAN",
    "pointcloud": "lfdpipe.tasks.reactive.kinds:POINTCLOUD",
    "range": "lfdpipe.tasks.reactive.kinds:RANGE",
    "table": "lfdpipe.tasks.reactive.kinds:TABLE",
}
#: The entry-point group a package adds its own sensor kinds through.
SENSOR_KIND_GROUP = "lfdpipe.sensor_kinds"
#: Demonstrators built in (``operator.kind``): name -> ``module:attribute``.
_BUILTIN_DEMONSTRATORS = {
    "wall_follower": "lfdpipe.tasks.reactive.demonstrators:WALL_FOLLOWER",
    "tunnel_route": "lfdpipe.tasks.tunnel.demonstrator:ROUTE_OPERATOR",
}
#: The entry-point group a package adds its own demonstrators through.
DEMONSTRATOR_GROUP = "lfdpipe.demonstrators"
#: The built-in range sensors the family reads.
SENSOR_KINDS = tuple(_BUILTIN_KINDS)
#: A reading of every beam (m, NaN: no echo).
Array = npt.NDArray[np.float64]
#: How a sector's beams become one number.
REDUCERS = ("min", "mean", "median", "percentile")
#: The fastest turn a command may ask of a mobile base (deg/s): one turn a second.
MAX_TURN_DPS = 360.0
#: Context-flag rules (``extract.flag``): none, or the tunnel's route state machine.
FLAG_RULES = ("none", "route")


@dataclass(frozen=True)
class SensorKind:
    """How the family reads one kind of range sensor: one module defines one.

    ``read(sensor, episode)`` returns the scan times (ns, shape (n_scans,)) and the
    readings as logged (m, shape (n_scans, n_beams), NaN where none was logged) in the
    order of :attr:`Sensor.headings`, raising InputError naming the log when its layout
    disagrees with ``[sensor]``. ``per_heading`` names the ``[sensor]`` key that lists
    one entry per transducer of ``headings_deg`` (``positions_m``, ``signals``,
    ``columns``); ``None`` for a scanner whose ``beams`` spread from ``angle_min_deg``
    to ``angle_max_deg``. ``source(sensor)``: the signal that messages name;
    ``beam(sensor, k)``: how a message names beam ``k``; ``cells_checked``: readings
    that are not finite or beyond ``max_range_m`` are errors of the data (a table's
    cells), not "no echo" (REP 117); ``geometry(sensor)``: what ``lfd ingest`` needs to
    read the signal (a PointCloud ring's transducer layout), or None;
    ``message(sensor, ranges, period_s)``: the message type and content of one
    simulated reading (m, NaN: no echo) as the sensor publishes it, for ``lfd synth``
    and the supervisor loop's logs (None: the kind cannot be simulated).

    A package adds a kind through the ``lfdpipe.sensor_kinds`` entry-point group::

        [project.entry-points."lfdpipe.sensor_kinds"]
        sonar_array = "mypkg.sonar_array:KIND"
    """

    name: str
    read: Callable[[Sensor, EpisodeSignals], tuple[np.ndarray, np.ndarray]]
    source: Callable[[Sensor], str]
    per_heading: str | None = None
    beam: Callable[[Sensor, int], str] | None = None
    cells_checked: bool = False
    geometry: Callable[[Sensor], SonarGeometry] | None = None
    message: Callable[[Sensor, Array, float], tuple[str, dict[str, object]]] | None = None


def registered_sensor_kinds() -> dict[str, str]:
    """Return every sensor kind's name and the ``module:attribute`` it loads from."""
    return registered(_BUILTIN_KINDS, SENSOR_KIND_GROUP)


@functools.cache
def sensor_kind(name: str) -> SensorKind:
    """Return the registered sensor kind ``name``.

    Raises
    ------
    ValueError
        When no kind of that name is registered (listing those that are), or its module
        does not define a SensorKind of that name.
    """
    return load_named(name, registered_sensor_kinds(), "kind", "sensor kind", SensorKind)


@dataclass(frozen=True)
class Sensor(Section):
    """The robot's range sensor: its kind, the signal it arrives in, its beam layout.

    ``laserscan``: one ``sensor_msgs/LaserScan`` signal; ``beams`` and the angle range
    must match every scan. ``pointcloud``: a ROSARIA ``sensor_msgs/PointCloud`` ring;
    one transducer per entry of ``headings_deg`` at ``positions_m``. ``range``: one
    ``sensor_msgs/Range`` signal per transducer (``signals``, one per heading).
    ``table``: distance columns of a CSV/Parquet table (``columns`` of signal ``table``,
    one per heading).
    """

    kind: str = "laserscan"
    signal: str = field(default="scan", metadata=SIGNAL)
    beams: int = field(default=0, metadata={"ge": 0, "le": 100000})
    angle_min_deg: float = -90.0
    angle_max_deg: float = 90.0
    headings_deg: tuple[float, ...] = ()
    positions_m: tuple[tuple[float, float], ...] = ()
    signals: tuple[str, ...] = field(default=(), metadata=SIGNAL)
    columns: tuple[str, ...] = ()
    # the longest-range lidars see a few hundred metres
    max_range_m: float = field(default=5.0, metadata={"gt": 0.0, "le": 1000.0})
    angle_tolerance_deg: float = field(default=6.0, metadata=POS)

    def check(self) -> None:
        """Raise ValueError unless ``kind`` is registered and its layout keys agree."""
        n = len(self.headings_deg)
        need = sensor_kind(self.kind).per_heading
        if need is None:
            if self.beams < 2:
                raise ValueError(f"kind {self.kind!r} needs beams >= 2 (the beam count of a scan)")
            if not -180.0 <= self.angle_min_deg < self.angle_max_deg <= 180.0:
                raise ValueError(
                    f"angle_min_deg {self.angle_min_deg:g} and angle_max_deg "
                    f"{self.angle_max_deg:g} must be [low, high] within [-180, 180]"
                )
            return
        if n == 0:
            raise ValueError(f"kind {self.kind!r} needs headings_deg (one per transducer)")
        if any(abs(a) > 180.0 for a in self.headings_deg):
            raise ValueError("headings_deg must lie in [-180, 180]")
        have = len(getattr(self, need))
        if have != n:
            raise ValueError(f"{need} expected {n} entries (one per heading), got {have}")

    @property
    def headings(self) -> tuple[float, ...]:
        """Beam headings in degrees, robot frame, left positive."""
        if sensor_kind(self.kind).per_heading is not None:
            return self.headings_deg
        step = (self.angle_max_deg - self.angle_min_deg) / (self.beams - 1)
        return tuple(self.angle_min_deg + i * step for i in range(self.beams))


@dataclass(frozen=True)
class Sector(Section):
    """One feature column: the beams whose heading lies in ``heading_deg``, reduced."""

    heading_deg: tuple[float, float] = (-15.0, 15.0)
    reducer: str = field(default="min", metadata={"choices": REDUCERS})
    percentile: float = field(default=10.0, metadata={"ge": 0.0, "le": 100.0})

    def check(self) -> None:
        """Raise ValueError unless the heading range is [low, high] within [-180, 180]."""
        lo, hi = self.heading_deg
        if not -180.0 <= lo <= hi <= 180.0:
            raise ValueError(f"heading_deg [{lo:g}, {hi:g}] must be [low, high] within [-180, 180]")


@dataclass(frozen=True)
class Actions(Section):
    """Where the demonstrated action comes from, its vocabulary, and what each one drives.

    ``source = "labels"``: the action the operator chose, a label signal (a
    ``std_msgs/String`` topic, or a label column of a table) - may be learned from.
    ``source = "commands"``: cut from the commanded velocities with ``lsp_mps`` /
    ``asp_dps`` into ``forward``, ``turn_left``, ``turn_right`` and ``stop``.
    ``truth`` names a signal that is ground truth for scoring only (never learned from).
    ``commands``: action -> [linear m/s, angular deg/s] in the closed loop; an action
    not listed drives the median command demonstrated with it.
    """

    source: str = field(default="labels", metadata={"choices": ("labels", "commands")})
    signal: str = field(default="action", metadata=SIGNAL)
    truth: str = field(default="", metadata=SIGNAL_OR_NONE)
    command_signal: str = field(default="cmd_vel", metadata=SIGNAL)
    vocabulary: tuple[str, ...] = ()
    lsp_mps: float = field(default=0.3, metadata=POS)
    asp_dps: float = field(default=3.0, metadata=POS)
    commands: dict[str, tuple[float, float]] = field(default_factory=dict)

    def check(self) -> None:
        """Raise ValueError for a labels source without a vocabulary, or repeated actions."""
        if self.source == "labels" and len(self.vocabulary) < 2:
            raise ValueError("source 'labels' needs a vocabulary of at least 2 actions")
        if len(set(self.vocabulary)) != len(self.vocabulary):
            raise ValueError("vocabulary lists an action twice")
        for name in (*self.vocabulary, *self.commands):
            if not LABEL_RE.fullmatch(name):
                raise ValueError(f"action name {name!r}: {LABEL_RULE}")
        extra = sorted(set(self.commands) - set(self.actions))
        if extra:
            raise ValueError(f"commands names {extra[0]!r}, not in the vocabulary")
        for name, (_, turn) in self.commands.items():
            if abs(turn) > MAX_TURN_DPS:
                raise ValueError(
                    f"commands.{name} turns at {turn:g} deg/s: a mobile base turns at most "
                    f"{MAX_TURN_DPS:g} deg/s (one turn a second)"
                )

    @property
    def actions(self) -> tuple[str, ...]:
        """The action vocabulary, in the config's order."""
        if self.vocabulary:
            return self.vocabulary
        return ("forward", "turn_left", "turn_right", "stop")


def _segment_distance(x: float, y: float, x0: float, y0: float, x1: float, y1: float) -> float:
    """Distance from the point (x, y) to the segment (x0, y0)-(x1, y1)."""
    dx, dy = x1 - x0, y1 - y0
    u = max(0.0, min(1.0, ((x - x0) * dx + (y - y0) * dy) / (dx * dx + dy * dy)))
    return math.hypot(x - (x0 + u * dx), y - (y0 + u * dy))


@dataclass(frozen=True)
class ReactiveScene(Section):
    """An optional 2-D world for the closed loop and ``lfd synth`` (all in m, world frame).

    ``walls``: segments ``[x0, y0, x1, y1]``; ``boxes``: rectangles ``[cx, cy, w, h]``;
    ``starts``: poses ``[x, y, yaw_deg]``; ``waypoints``: circles ``[x, y, r]`` passed in
    order from the first one ahead of the start; with ``close_loop`` the run succeeds
    when every waypoint was passed and the robot is back within the first's radius of
    its start (a lap), otherwise when the last waypoint is reached (a goal region).
    """

    walls: tuple[tuple[float, float, float, float], ...] = ()
    boxes: tuple[tuple[float, float, float, float], ...] = ()
    starts: tuple[tuple[float, float, float], ...] = ()
    waypoints: tuple[tuple[float, float, float], ...] = ()
    # a registered layout builds walls, boxes, starts and waypoints from a few numbers
    # ("" = the lists above; lfdpipe.tasks.reactive.layouts) ...
    layout: str = ""
    # ... these of its parameters set (the rest keep its defaults)
    layout_params: dict[str, float] = field(default_factory=dict)
    close_loop: bool = True
    # the robot follows commands within these acceleration limits (m/s^2, deg/s^2; a P3-DX:
    # 1.5 and 60); 0 = a first-order lag of 0.2 s
    accel_mps2: float = field(default=0.0, metadata={"ge": 0.0, "le": 50.0})
    turn_accel_dps2: float = field(default=0.0, metadata={"ge": 0.0, "le": 3600.0})
    # a mobile robot's footprint: up to 3 m across its radius (a 100 m robot is a typo)
    robot_radius_m: float = field(default=0.2, metadata={"gt": 0.0, "le": 3.0})
    time_limit_s: float = field(default=120.0, metadata={"gt": 0.0, "le": 3600.0})
    scan_rate_hz: float = field(default=10.0, metadata={"gt": 0.0, "le": 1000.0})
    range_noise_m: float = field(default=0.01, metadata={"ge": 0.0, "le": 1.0})
    # ... plus this fraction of the range (std; a sonar's grows with the distance)
    range_noise_rel: float = field(default=0.0, metadata={"ge": 0.0, "le": 0.5})
    # each beam's cone, half-width (deg): the nearest echo anywhere in it counts (a sonar's;
    # 0 = one ray, a laser's)
    beam_cone_deg: float = field(default=0.0, metadata={"ge": 0.0, "le": 60.0})
    # echoes nearer than this are lost (a sonar's ring-down; 0 = none)
    min_range_m: float = field(default=0.0, metadata={"ge": 0.0, "le": 10.0})
    # the probability that a beam misses a reading (0 = never)
    dropout: float = field(default=0.0, metadata={"ge": 0.0, "le": 0.9})
    # the simulator: "world2d" (exact 2-D geometry in numpy, the fast one) or "pybullet"
    # (walls and boxes as PyBullet bodies, beams by rayTestBatch, the robot a cylinder)
    simulator: str = field(default="world2d", metadata={"choices": SIMULATORS})

    @functools.cached_property
    def geometry(self) -> LaidOut:
        """The world driven: the layout's (``starts`` given override its), or the lists."""
        if not self.layout:
            return LaidOut(self.walls, self.boxes, self.starts, self.waypoints)
        built = lay_out(self.layout, self.layout_params)
        return built._replace(starts=self.starts) if self.starts else built

    def check(self) -> None:
        """Raise ValueError for a degenerate wall, box or waypoint, or a start off the floor.

        A start must lie inside the walls' and boxes' bounds, at least the robot's radius
        from every wall. With a layout the walls, boxes and waypoints are its own.
        """
        if self.layout and (self.walls or self.boxes or self.waypoints):
            raise ValueError(
                f"layout {self.layout!r} builds the walls, boxes and waypoints: list none of them"
            )
        if self.layout_params and not self.layout:
            raise ValueError("layout_params without a layout")
        if (self.accel_mps2 > 0) != (self.turn_accel_dps2 > 0):
            raise ValueError(
                "accel_mps2 and turn_accel_dps2 limit the robot together: set both, or neither "
                "(a first-order lag)"
            )
        self._check_geometry(*self.geometry)

    def _check_geometry(
        self,
        walls: tuple[tuple[float, float, float, float], ...],
        boxes: tuple[tuple[float, float, float, float], ...],
        starts: tuple[tuple[float, float, float], ...],
        waypoints: tuple[tuple[float, float, float], ...],
    ) -> None:
        for i, (x0, y0, x1, y1) in enumerate(walls):
            if (x0, y0) == (x1, y1):
                raise ValueError(f"walls[{i}] {[x0, y0, x1, y1]} has no length (expected two ends)")
        for i, (_, _, w, h) in enumerate(boxes):
            if w <= 0 or h <= 0:
                raise ValueError(f"boxes[{i}]: width and height must be positive, got {w}, {h}")
        for i, (_, _, r) in enumerate(waypoints):
            if r <= 0:
                raise ValueError(f"waypoints[{i}]: radius must be positive, got {r}")
        if not (walls or boxes):
            return
        xs = [v for w in walls for v in (w[0], w[2])]
        xs += [v for b in boxes for v in (b[0] - b[2] / 2, b[0] + b[2] / 2)]
        ys = [v for w in walls for v in (w[1], w[3])]
        ys += [v for b in boxes for v in (b[1] - b[3] / 2, b[1] + b[3] / 2)]
        for i, (x, y, _) in enumerate(starts):
            if not (min(xs) < x < max(xs) and min(ys) < y < max(ys)):
                raise ValueError(
                    f"starts[{i}] ({x}, {y}) lies outside the walls and boxes "
                    f"(x {min(xs)}..{max(xs)}, y {min(ys)}..{max(ys)})"
                )
            for k, (x0, y0, x1, y1) in enumerate(walls):
                d = _segment_distance(x, y, x0, y0, x1, y1)
                if d < self.robot_radius_m:
                    raise ValueError(
                        f"starts[{i}] ({x}, {y}) is {d:.2f} m from walls[{k}], inside the "
                        f"robot's radius {self.robot_radius_m} m"
                    )

    @property
    def given(self) -> bool:
        """Whether the config describes a world to drive in."""
        g = self.geometry
        return bool(g.walls or g.boxes) and bool(g.starts) and bool(g.waypoints)


class Act(NamedTuple):
    """What a demonstrator does at one scan: the action, its command, the rule's truth.

    ``lin`` in m/s, ``ang`` in rad/s (left positive); ``truth``: the action its rule picks
    from the true, undelayed reading (ground truth for scoring; None: the action itself).
    """

    action: str
    lin: float
    ang: float
    truth: str | None = None


class DemoRun(Protocol):
    """One run of a simulated demonstrator: it drives, or watches the robot drive.

    :meth:`act` is called at every scan with the robot's true pose (the operator sees
    the robot) and the sensor's true and measured readings (m, NaN: no echo); it returns
    what the demonstrator does now. Its random draws come from the generator it began
    with, so watching a run never changes it.
    """

    def act(self, t: float, x: float, y: float, yaw: float, true: Array, seen: Array) -> Act:
        """Return what the demonstrator does at time ``t`` (s) from this pose and reading."""
        ...

    @property
    def done(self) -> bool:
        """Whether its demonstration is over (a route it drives to its end)."""
        ...


@dataclass(frozen=True)
class OperatorBase(Section):
    """``[operator]``: the simulated demonstrator of ``lfd synth`` and of ``lfd improve``.

    ``kind`` names a registered :class:`Demonstrator` (``wall_follower``, the family's
    own; a package registers its own in the ``lfdpipe.demonstrators`` entry-point
    group); the other keys are that demonstrator's. Every demonstrator has these: its
    reaction delay (uniform range, drawn per demonstration), the start pose's jitter,
    the wheel slip and the log's header-stamp jitter.
    """

    kind: str = "wall_follower"
    reaction_delay_s: tuple[float, float] = field(default=(0.1, 0.3), metadata=NONNEG_RANGE)
    start_jitter_m: float = field(default=0.15, metadata={"ge": 0.0, "le": 10.0})
    start_jitter_deg: float = field(default=5.0, metadata={"ge": 0.0, "le": 180.0})
    wheel_slip: float = field(default=0.02, metadata={"ge": 0.0, "le": 0.5})
    stamp_jitter_s: float = field(default=0.002, metadata={"ge": 0.0, "le": 1.0})

    def drive_speeds(self) -> dict[str, float]:
        """Return the linear speeds (m/s) it drives with of its own, by key (none here).

        A demonstrator whose keys set its speeds names them, so the config's check holds
        them to what the sensor and the scene allow, as it does ``[actions.commands]``.
        """
        return {}

    @classmethod
    def section_for(cls, data: Mapping[str, object]) -> type[OperatorBase]:
        """Return the keys' class of the demonstrator ``data`` names (its ``kind``)."""
        kind = data.get("kind", "wall_follower")
        if not isinstance(kind, str):
            raise ValueError(f"expected a demonstrator's name, got {kind!r}")
        return demonstrator(kind).params


@dataclass(frozen=True)
class ReactiveOperator(OperatorBase):
    """The wall follower (``kind = "wall_follower"``), with a reaction delay.

    It keeps its ``side`` wall at ``wall_distance_m``: more than ``band_m`` off it it
    veers towards the wall or away from it, and a front echo closer than
    ``turn_front_m`` makes it turn away from the wall. ``actions`` names the four
    choices in the vocabulary: [keep going, veer towards the wall, veer away, turn
    away]; each drives its ``[actions.commands]`` entry. It judges the last scan it has
    seen ``reaction_delay_s`` ago.
    """

    side: str = field(default="right", metadata={"choices": ("left", "right")})
    actions: tuple[str, str, str, str] = ("forward", "veer_right", "veer_left", "turn_left")
    wall_distance_m: float = field(default=1.0, metadata=POS)
    band_m: float = field(default=0.15, metadata=POS)
    turn_front_m: float = field(default=1.6, metadata=POS)
    front_deg: float = field(default=20.0, metadata={"gt": 0.0, "le": 180.0})


@dataclass(frozen=True)
class Demonstrator:
    """A simulated demonstrator of the family: its ``[operator]`` keys and how it begins.

    ``begin(cfg, rng, index)`` draws the demonstration's start near start pose ``index``
    of ``[scene]`` and its own settings (a reaction delay) from ``rng``, in that order,
    and returns the start pose (x, y in m, yaw in rad) and the :class:`DemoRun`.
    ``params`` is the class of its ``[operator]`` keys (an :class:`OperatorBase`).
    ``drives_route``: its runs drive a route of their own to its end (:attr:`DemoRun.done`),
    so a recording ends there, not where the scene's lap closes (the tunnel's
    teleoperator turns round at the start wall after the lap is back home).

    A package adds one through the ``lfdpipe.demonstrators`` entry-point group::

        [project.entry-points."lfdpipe.demonstrators"]
        line_follower = "mypkg.line:DEMONSTRATOR"
    """

    name: str
    params: type[OperatorBase]
    begin: Callable[[ReactiveConfig, np.random.Generator, int], tuple[Pose, DemoRun]]
    description: str = ""
    drives_route: bool = False


#: A planar pose: x, y (m), yaw (rad).
Pose = tuple[float, float, float]


def registered_demonstrators() -> dict[str, str]:
    """Return every demonstrator's name and the ``module:attribute`` it loads from."""
    return registered(_BUILTIN_DEMONSTRATORS, DEMONSTRATOR_GROUP)


@functools.cache
def demonstrator(name: str) -> Demonstrator:
    """Return the registered demonstrator ``name`` (ValueError listing the known ones)."""
    return load_named(name, registered_demonstrators(), "kind", "demonstrator", Demonstrator)


@dataclass(frozen=True)
class ReactiveExtract(ExtractBase):
    """``lfd extract``: decisions from the last ``window`` scans, reduced per sector.

    Each beam is averaged over the window (no echo ignored; silent all window: the
    sensor's max range), then each sector reduces its beams. ``flag = "route"`` adds the
    tunnel's route state machine over the ``flag_sectors`` (front, left, right).
    """

    window: int = field(default=3, metadata={"ge": 1, "le": 100})
    # no beam valid for longer than this: a dead or covered sensor (the episode fails)
    max_blind_s: float = field(default=5.0, metadata=POS)
    # readings that cannot be ranges - negative, or in a table not finite or beyond [sensor]
    # max_range_m: "no_echo" reads them as no echo, counted in the manifest and warned;
    # "refuse" fails the episode naming the beam
    invalid_readings: str = field(default="no_echo", metadata={"choices": ("no_echo", "refuse")})
    # a beam without a valid reading in more than this share of the scans, and silent for
    # longer than max_invalid_s at a stretch, is dead: the episode fails naming it (the
    # corridor laser's worst beam: 15 %; a short clip of a sonar facing open space is not)
    max_invalid_fraction: float = field(default=0.9, metadata={"gt": 0.0, "le": 1.0})
    max_invalid_s: float = field(default=15.0, metadata=POS)
    # a beam reading exactly one value for longer than this is stuck (0: not checked)
    max_constant_s: float = field(default=30.0, metadata=NONNEG)
    sectors: dict[str, Sector] = field(default_factory=dict)
    flag: str = field(default="none", metadata={"choices": FLAG_RULES})
    flag_sectors: tuple[str, str, str] = ("front", "left", "right")
    flag_close_m: float = field(default=1.7, metadata=POS)
    flag_steady_m: float = field(default=0.06, metadata=POS)
    flag_still_n: int = field(default=2, metadata={"ge": 1, "le": 1000})
    flag_dwell_n: int = field(default=9, metadata={"ge": 2, "le": 1000})
    flag_open_m: float = field(default=3.0, metadata=POS)
    flag_side_m: float = field(default=1.8, metadata=POS)
    # a still decision also needs both sides closer than this (a dead end; 0 = not checked)
    flag_still_side_m: float = field(default=0.0, metadata=NONNEG)

    def check(self) -> None:
        """Raise ValueError without sectors, or a route flag over sectors not defined."""
        if not self.sectors:
            raise ValueError("needs at least one sector ([extract.sectors.<name>])")
        for name in self.sectors:
            if not LABEL_RE.fullmatch(name):
                raise ValueError(f"sector name {name!r}: {LABEL_RULE}")
        if self.flag == "route":
            missing = [s for s in self.flag_sectors if s not in self.sectors]
            if missing:
                raise ValueError(f"flag_sectors names {missing[0]!r}, not a sector")
            if self.flag_dwell_n <= self.flag_still_n:
                raise ValueError("flag_dwell_n must exceed flag_still_n")


@dataclass(frozen=True)
class ReactiveSegment(SegmentBase):
    """``lfd segment``: the demonstrated action of every decision, as runs of one action.

    ``method = "actions"``: runs of the decisions' own action; ``"commands"``: the
    command stream cut at its own rate (``[actions] lsp_mps``/``asp_dps``; needs
    ``actions.source = "commands"``), each decision taking the segment in force, a turn
    sweeping more than ``uturn_deg`` (0 = never) a ``u_turn``. Runs shorter than
    ``min_segment_s`` join the run before them.
    """

    method: str = field(default="actions", metadata={"choices": ("actions", "commands")})
    min_segment_s: float = field(default=0.0, metadata=NONNEG)
    uturn_deg: float = field(default=0.0, metadata={"ge": 0.0, "le": 3600.0})


@dataclass(frozen=True)
class ReactiveFit(FitBase):
    """``lfd fit``: one GMM per action over the features (the action classifier).

    ``speeds_gmr`` adds a joint GMM over [features, lsp, asp] with GMR to the two speeds
    (``gmr_k`` components, 0 = by BIC over ``gmr_k_range``; ``gmr_reg_covar`` on its
    covariances' diagonal): the speed the demonstrations drive with in a state.
    ``width_sectors`` names the left and right sectors whose sum, driving forward with
    both closer than ``walls_within_m``, is the width between the walls the
    demonstrations drove in (a closed loop compares it with its own).
    ``select`` picks ``k_max`` and ``reg_covar`` itself: every pair of ``select_k_max``
    and ``select_reg_covar`` is scored by leave-one-episode-out accuracy on the training
    episodes and the best is fitted (``model.json`` ``selection``; lfd reproduce scores
    it nested, choosing again without each held-out episode). ``select_window`` adds the
    decision window to the grid: the scans averaged per decision (``extract.window``)
    are tried at each of these values, the features computed again from ``01_ingest``
    for each; the model records the window it was fitted at, and the closed loop
    averages as many scans (empty: the extract's window only). ``context`` adds
    temporal context to the inputs: each feature's change over each of the last this
    many decisions; ``select_context`` tries each of these values (empty: ``context``).
    """

    k_max: int = field(default=4, metadata={"ge": 1, "le": 32})
    reg_covar: float = field(default=1e-3, metadata=COVAR)
    select: bool = False
    select_k_max: tuple[int, ...] = field(default=(1, 2, 4, 8), metadata={"ge": 1, "le": 32})
    select_reg_covar: tuple[float, ...] = field(default=(1e-4, 1e-3, 1e-2), metadata=COVAR)
    select_window: tuple[int, ...] = field(default=(), metadata={"ge": 1, "le": 100})
    context: int = field(default=0, metadata={"ge": 0, "le": 10})
    select_context: tuple[int, ...] = field(default=(), metadata={"ge": 0, "le": 10})
    speeds_gmr: bool = False
    gmr_k: int = field(default=0, metadata={"ge": 0, "le": 64})
    gmr_k_range: tuple[int, int] = field(
        default=(2, 12), metadata={"ge": 1, "le": 64, "ordered": True}
    )
    gmr_reg_covar: float = field(default=1e-4, metadata=COVAR)
    width_sectors: tuple[str, ...] = ()
    walls_within_m: float = field(default=2.5, metadata=POS)


@dataclass(frozen=True)
class ReactiveReproduce(Section):
    """``lfd reproduce``: evaluation without a simulator, and the closed loop with a scene.

    Leave-one-episode-out accuracy of the policy next to scikit-learn baselines on the
    same features and folds (k-NN with ``knn_k`` neighbours, a RandomForest of
    ``forest_trees`` trees); with ``[scene]`` given, the fitted policy driven from every
    start pose.

    The driver's options, for any mobile robot (each off unless set):
    ``transitions`` - choose only among the actions the demonstrations show after the
    current one (the model's ``action_next``); ``hold_fraction`` - hold a newly chosen
    action this fraction of its shortest demonstrated segment; ``commit_turns`` - a
    turning action runs through the angle its demonstrations swept before another
    decision is acted on (decisions go on, logged; at its end the next is asked for at
    once, and going on with the turn is excluded); while driving ``forward_action``, a
    lane-keeping reflex towards the middle between ``side_sectors`` ([left, right]:
    ``lane_gain_dps_per_m`` x (offset + ``lane_damping_s`` x its rate), at most
    ``lane_max_dps``, only with both walls within ``lane_side_max_m``) and a forward
    speed limiter on the nearest echo of ``limiter_sector`` (full speed beyond
    ``limiter_slow_m``, zero at ``limiter_stop_m``); ``forward_from_gmr`` - forward at
    the GMR speed for the state (``fit.speeds_gmr``), at most the action's own and at
    least ``forward_min_mps``; ``width_window`` - the side sectors (and
    ``width_front_sector`` from ``width_front_m`` on) read as the demonstrations' width
    between the walls would give them (``fit.width_sectors``), from the median of the
    last this many forward decisions between two walls; ``junction_open_m`` - a
    committed turn towards a side of ``side_sectors`` that read beyond this (two scans,
    after a wall) within the last ``junction_window_m`` creeps during its first
    ``junction_arc_deg``, at most ``junction_creep_mps``, so that it pivots
    ``junction_offset_m`` past the opening.

    ``choose`` picks the action: ``"classifier"`` the most probable one, ``"gmr"`` the
    one whose command is nearest to the speeds GMR predicts for the state (the tunnel
    paper's mapping; each speed scaled by its largest command; ``fit.speeds_gmr``).

    ``variants`` drives every start pose again with one option removed (``no_<part>``,
    :data:`DRIVER_VARIANTS`), all of them (``bare``: the classifier alone), the action
    from GMR instead of the classifier (``gmr_action``) or the paper's policy (``paper``:
    bare, the action from GMR), for the report's driver ablation: what each part earns
    on this robot; they and the no-flag policy drive the first ``comparison_scenes``
    start poses and unseen worlds (0: every one), each with the sensor noise it has in
    the shipped policy's runs.
    """

    knn_k: int = field(default=5, metadata={"ge": 1, "le": 100})
    forest_trees: int = field(default=100, metadata={"ge": 1, "le": 2000})
    seed: int = field(default=0, metadata=NONNEG)
    closed_loop: bool = True
    # the action: the classifier's most probable, or the one nearest to GMR's speeds
    choose: str = field(default="classifier", metadata={"choices": ("classifier", "gmr")})
    # the closed loop's driver: each option off unless set (lfdpipe/sim/driving.py)
    transitions: bool = False
    hold_fraction: float = field(default=0.0, metadata={"ge": 0.0, "le": 10.0})
    commit_turns: bool = False
    forward_action: str = "forward"
    side_sectors: tuple[str, ...] = ()
    lane_gain_dps_per_m: float = field(default=8.0, metadata={"ge": 0.0, "le": 360.0})
    lane_damping_s: float = field(default=2.0, metadata={"ge": 0.0, "le": 60.0})
    lane_max_dps: float = field(default=6.0, metadata={"ge": 0.0, "le": 360.0})
    lane_side_max_m: float = field(default=2.5, metadata=POS)
    limiter_sector: str = ""
    limiter_slow_m: float = field(default=2.5, metadata=POS)
    limiter_stop_m: float = field(default=0.8, metadata=NONNEG)
    forward_from_gmr: bool = False
    forward_min_mps: float = field(default=0.5, metadata=NONNEG)
    width_window: int = field(default=0, metadata={"ge": 0, "le": 1000})
    width_front_sector: str = ""
    width_front_m: float = field(default=2.0, metadata=POS)
    junction_open_m: float = field(default=0.0, metadata=NONNEG)
    junction_offset_m: float = field(default=0.75, metadata={"ge": -10.0, "le": 10.0})
    junction_window_m: float = field(default=4.0, metadata=POS)
    junction_arc_deg: float = field(default=60.0, metadata={"gt": 0.0, "le": 180.0})
    junction_creep_mps: float = field(default=0.25, metadata=NONNEG)
    variants: tuple[str, ...] = ()
    # the variants and the no-flag policy drive the first this many start poses and unseen
    # worlds (0: every one), so an everyday run compares where a full one drives them all
    comparison_scenes: int = field(default=0, metadata={"ge": 0, "le": 1000})
    # the actions a run must drive, stretch by stretch, to succeed (empty: reaching the
    # scene's waypoints is enough) - the tunnel's route, which a robot that skips its
    # inspection stop still drives round by the waypoints
    route: tuple[str, ...] = ()
    # also fit the policy on the same features without the context flag and drive it in
    # the same starts and worlds (records with ablation "no_flag"): what the flag earns
    no_flag: bool = False
    # the generalisation test: this many worlds of the scene's layout with the parameters
    # of unseen_ranges drawn uniformly (to the centimetre, in the order listed), each
    # driven from the first start (0 = none; needs scene.layout) ...
    unseen_scenes: int = field(default=0, metadata={"ge": 0, "le": 100})
    unseen_seed: int = field(default=500, metadata={"ge": 0})
    # ... layout parameter -> [low, high]
    unseen_ranges: dict[str, tuple[float, float]] = field(default_factory=dict)
    # the band sweep: sweep_scenes unseen worlds in every band of each parameter of sweep
    # (layout parameter -> band edges, low to high), that parameter drawn within its band
    # and the others from unseen_ranges as the unseen worlds draw them (the same lengths
    # in every band); 0 = none
    sweep_scenes: int = field(default=0, metadata={"ge": 0, "le": 100})
    sweep: dict[str, tuple[float, ...]] = field(default_factory=dict)


@dataclass(frozen=True)
class ReactiveImprove(ImproveBase):
    """``lfd improve``: the scenes of a round and when the demonstrator takes over.

    Each round drives the first ``scenes`` start poses of ``[scene]`` (0: every one)
    and ``unseen_scenes`` unseen worlds of ``reproduce.unseen_ranges`` (the first ones
    ``lfd reproduce`` drives). In a failed scene the ``[operator]`` demonstrator watches
    the same run and takes over where the robot's action first differs from its own
    for ``takeover_after_s`` (at or after the stretch of ``reproduce.route`` the robot
    got wrong; before it, ``takeover_late_s``), and drives for ``correction_s``, up to
    its next change of action.
    """

    # the demonstrations the loop starts from (default: those of [ingest] input) ...
    initial_input: Path = Path()
    # ... or this many the demonstrator records in the run (07_improve/initial), from start
    # pose i with seed synth.seed + i ...
    weak_start_demos: int = field(default=0, metadata={"ge": 0, "le": 100})
    # ... each at most this long (0: the whole route)
    weak_start_s: float = field(default=0.0, metadata={"ge": 0.0, "le": 3600.0})
    scenes: int = field(default=0, metadata={"ge": 0, "le": 1000})
    unseen_scenes: int = field(default=0, metadata={"ge": 0, "le": 100})
    takeover_after_s: float = field(default=0.3, metadata=NONNEG)
    takeover_late_s: float = field(default=2.0, metadata=NONNEG)
    correction_s: float = field(default=20.0, metadata=POS)


def unseen_scene(
    cfg: ReactiveConfig, k: int, band: Mapping[str, tuple[float, float]] | None = None
) -> ReactiveScene:
    """Return the ``k``-th unseen world: the layout's parameters drawn from their ranges.

    ``band`` narrows some ranges (a band of the sweep); a parameter of ``unseen_ranges``
    keeps its place in the order of the draws, so the others are drawn as without it.
    """
    rep, sc = cfg.reproduce, cfg.scene
    g = np.random.default_rng(rep.unseen_seed + k)
    ranges = {**rep.unseen_ranges, **(band or {})}
    drawn = {name: round(float(g.uniform(lo, hi)), 2) for name, (lo, hi) in ranges.items()}
    return dataclasses.replace(
        sc, layout_params={**sc.layout_params, **drawn}, starts=sc.geometry.starts[:1]
    )


#: The driver's parts a variant removes: name -> (whether the part is on, the settings
#: without it).
DRIVER_VARIANTS: dict[
    str,
    tuple[Callable[[ReactiveReproduce], bool], Callable[[ReactiveReproduce], ReactiveReproduce]],
] = {
    "no_transitions": (
        lambda r: r.transitions,
        lambda r: dataclasses.replace(r, transitions=False),
    ),
    "no_hold": (lambda r: r.hold_fraction > 0, lambda r: dataclasses.replace(r, hold_fraction=0.0)),
    "no_committed_turns": (
        lambda r: r.commit_turns,
        lambda r: dataclasses.replace(r, commit_turns=False, junction_open_m=0.0),
    ),
    "no_lane_keeping": (
        lambda r: bool(r.side_sectors) and r.lane_gain_dps_per_m > 0,
        lambda r: dataclasses.replace(r, lane_gain_dps_per_m=0.0),
    ),
    "no_limiter": (
        lambda r: bool(r.limiter_sector),
        lambda r: dataclasses.replace(r, limiter_sector=""),
    ),
    "no_forward_gmr": (
        lambda r: r.forward_from_gmr,
        lambda r: dataclasses.replace(r, forward_from_gmr=False),
    ),
    "no_width_adapt": (
        lambda r: r.width_window > 0,
        lambda r: dataclasses.replace(r, width_window=0),
    ),
    "no_junction_creep": (
        lambda r: r.junction_open_m > 0,
        lambda r: dataclasses.replace(r, junction_open_m=0.0),
    ),
}


#: Variants that drive another policy, not the driver without a part: name -> what they
#: change.
POLICY_VARIANTS = ("bare", "gmr_action", "paper")


def driver_variant(rep: ReactiveReproduce, name: str) -> ReactiveReproduce:
    """Return ``rep`` as variant ``name`` drives (:data:`DRIVER_VARIANTS`, :data:`POLICY_VARIANTS`).

    ``bare``: without every driver part; ``gmr_action``: the action from GMR's speeds;
    ``paper``: both.
    """
    if name == "gmr_action":
        return dataclasses.replace(rep, choose="gmr", variants=())
    if name in ("bare", "paper"):
        out = rep
        for _, remove in DRIVER_VARIANTS.values():
            out = remove(out)
        choose = "gmr" if name == "paper" else out.choose
        return dataclasses.replace(out, variants=(), choose=choose)
    return dataclasses.replace(DRIVER_VARIANTS[name][1](rep), variants=())


@dataclass(frozen=True)
class ReactiveConfig(Config):
    """A reactive-family run configuration: the generic one with the family's sections."""

    ingest: IngestConfig
    scene: ReactiveScene
    operator: OperatorBase
    extract: ReactiveExtract
    segment: ReactiveSegment
    fit: ReactiveFit
    reproduce: ReactiveReproduce
    improve: ReactiveImprove
    report: ReportClaims
    sensor: Sensor
    actions: Actions

    def _check_operator(self, reach: float) -> None:
        """Keep the wall follower to distances its sensor sees, its band inside them."""
        op = self.operator
        if not isinstance(op, ReactiveOperator):
            return
        for key, dist in (
            ("wall_distance_m", op.wall_distance_m),
            ("turn_front_m", op.turn_front_m),
        ):
            if dist >= reach:
                raise KeyCheck(
                    f"operator.{key}",
                    f"{dist:g} m is beyond the sensor's {reach:g} m range (sensor.max_range_m): "
                    "the operator would judge what it cannot see",
                    ("sensor.max_range_m",),
                )
        if op.band_m >= op.wall_distance_m:
            raise KeyCheck(
                "operator.band_m",
                f"{op.band_m:g} m: the band around the wall distance must be narrower than "
                f"the distance itself (operator.wall_distance_m {op.wall_distance_m:g} m)",
                ("operator.wall_distance_m",),
            )

    def _check_unseen(self) -> None:
        """Raise KeyCheck unless the unseen worlds are a layout's, each one buildable."""
        rep = self.reproduce
        n = max(rep.unseen_scenes, self.improve.unseen_scenes)
        if n == 0:
            return
        key = "reproduce.unseen_scenes" if rep.unseen_scenes else "improve.unseen_scenes"
        if not self.scene.layout:
            raise KeyCheck(
                key,
                "unseen worlds are drawn from a layout's parameters: set scene.layout",
                ("scene.layout",),
            )
        if not rep.unseen_ranges:
            raise KeyCheck(
                "reproduce.unseen_ranges",
                "name the layout parameters to draw and their [low, high] ranges",
                (),
            )
        for name, (lo, hi) in rep.unseen_ranges.items():
            if not lo <= hi:
                raise KeyCheck(
                    f"reproduce.unseen_ranges.{name}", f"[{lo:g}, {hi:g}] is not [low, high]", ()
                )
        for k in range(n):
            try:
                unseen_scene(self, k).check()
            except ValueError as exc:
                raise KeyCheck("reproduce.unseen_ranges", f"unseen world {k}: {exc}", ()) from None

    def _check_sweep(self) -> None:
        """Raise KeyCheck unless every band of the sweep is a range of layout worlds."""
        rep = self.reproduce
        if rep.sweep_scenes == 0:
            return
        if not rep.sweep:
            raise KeyCheck(
                "reproduce.sweep_scenes",
                "sweeps bands of a layout parameter: name it and its band edges in "
                "[reproduce.sweep] (width_m = [2.5, 3.0, 3.5])",
                (),
            )
        if not self.scene.layout:
            raise KeyCheck(
                "reproduce.sweep",
                "its worlds are drawn from a layout's parameters: set scene.layout",
                ("scene.layout",),
            )
        params = scene_layout(self.scene.layout).params
        for name, edges in rep.sweep.items():
            key = f"reproduce.sweep.{name}"
            if name not in params:
                known = ", ".join(params)
                layout = self.scene.layout
                raise KeyCheck(key, f"is no parameter of layout {layout!r} ({known})", ())
            if not 2 <= len(edges) <= 21 or any(b <= a for a, b in itertools.pairwise(edges)):
                raise KeyCheck(key, f"{list(edges)}: expected 2-21 band edges, increasing", ())
            for lo, hi in itertools.pairwise(edges):
                for k in range(rep.sweep_scenes):
                    try:
                        unseen_scene(self, k, {name: (lo, hi)}).check()
                    except ValueError as exc:
                        raise KeyCheck(
                            key, f"band [{lo:g}, {hi:g}], world {k}: {exc}", ()
                        ) from None

    def _check_driver(self) -> None:
        """Raise KeyCheck unless the driver's sectors are sectors, its action an action."""
        rep = self.reproduce
        lane = rep.side_sectors
        if lane and (len(lane) != 2 or lane[0] == lane[1]):
            raise KeyCheck(
                "reproduce.side_sectors",
                f"expected two sectors, the left and the right one (got {list(lane)})",
                (),
            )
        for key, names in (
            ("reproduce.side_sectors", rep.side_sectors),
            ("reproduce.limiter_sector", (rep.limiter_sector,) if rep.limiter_sector else ()),
        ):
            missing = [n for n in names if n not in self.extract.sectors]
            if missing:
                raise KeyCheck(
                    key,
                    f"{missing[0]!r} is not a sector of [extract.sectors] "
                    f"({', '.join(self.extract.sectors) or 'none'})",
                    ("extract.sectors",),
                )
        if (
            rep.side_sectors or rep.limiter_sector
        ) and rep.forward_action not in self.actions.actions:
            raise KeyCheck(
                "reproduce.forward_action",
                f"{rep.forward_action!r} is not in [actions] vocabulary "
                f"{', '.join(self.actions.actions)} (the lane reflex and the limiter act on it)",
                ("actions.vocabulary",),
            )
        self._check_unseen()
        self._check_sweep()
        if rep.no_flag and self.extract.flag == "none":
            raise KeyCheck(
                "reproduce.no_flag",
                "drives the policy without the context flag, and extract.flag is none already",
                ("extract.flag",),
            )
        unknown = [a for a in rep.route if a not in self.actions.actions]
        if unknown:
            raise KeyCheck(
                "reproduce.route",
                f"{unknown[0]!r} is not in [actions] vocabulary {', '.join(self.actions.actions)}",
                ("actions.vocabulary",),
            )
        if rep.width_front_sector and rep.width_front_sector not in self.extract.sectors:
            raise KeyCheck(
                "reproduce.width_front_sector",
                f"{rep.width_front_sector!r} is not a sector of [extract.sectors] "
                f"({', '.join(self.extract.sectors)})",
                ("extract.sectors",),
            )
        if rep.width_window > 0 and not self.fit.width_sectors:
            raise KeyCheck(
                "reproduce.width_window",
                "adapting to the width between the walls needs the demonstrations' width: "
                "name the left and right sectors in fit.width_sectors",
                ("fit.width_sectors",),
            )
        if rep.junction_open_m > 0 and not (rep.commit_turns and rep.side_sectors):
            raise KeyCheck(
                "reproduce.junction_open_m",
                "the junction creep moves a committed turn's pivot: it needs "
                "reproduce.commit_turns = true and the side_sectors that see the opening",
                ("reproduce.commit_turns", "reproduce.side_sectors"),
            )
        if rep.limiter_sector and rep.limiter_slow_m <= rep.limiter_stop_m:
            raise KeyCheck(
                "reproduce.limiter_slow_m",
                f"{rep.limiter_slow_m:g} m: full speed must begin beyond the stop distance "
                f"(reproduce.limiter_stop_m {rep.limiter_stop_m:g} m)",
                ("reproduce.limiter_stop_m",),
            )

    def _check_select(self) -> None:
        """Raise KeyCheck for an empty grid of fit.select, or a grid without fit.select."""
        for key in ("select_k_max", "select_reg_covar"):
            if self.fit.select and not getattr(self.fit, key):
                raise KeyCheck(
                    f"fit.{key}", "is empty: fit.select needs at least one value to try",
                    ("fit.select",),
                )  # fmt: skip
        for key in ("select_window", "select_context"):
            if getattr(self.fit, key) and not self.fit.select:
                raise KeyCheck(
                    f"fit.{key}",
                    "is tried with the other settings: set fit.select = true",
                    ("fit.select",),
                )

    def _check_variants(self) -> None:
        """Raise KeyCheck for an unknown variant or one that removes a part that is off."""
        rep = self.reproduce
        if len(set(rep.variants)) != len(rep.variants):
            raise KeyCheck("reproduce.variants", "lists a variant twice", ())
        for name in rep.variants:
            if name in ("gmr_action", "paper"):
                if not self.fit.speeds_gmr:
                    raise KeyCheck(
                        "reproduce.variants",
                        f"{name!r} picks the action from GMR's speeds: fit them with "
                        "fit.speeds_gmr = true",
                        ("fit.speeds_gmr",),
                    )
                if name == "gmr_action" and rep.choose == "gmr":
                    raise KeyCheck(
                        "reproduce.variants",
                        "'gmr_action': reproduce.choose is \"gmr\" already",
                        ("reproduce.choose",),
                    )
                continue
            if name == "bare":
                if not any(on(rep) for on, _ in DRIVER_VARIANTS.values()):
                    raise KeyCheck(
                        "reproduce.variants",
                        "'bare' removes every driver part, and none is on: it would drive "
                        "the shipped policy again",
                        (),
                    )
                continue
            if name not in DRIVER_VARIANTS:
                known = ", ".join([*POLICY_VARIANTS, *DRIVER_VARIANTS])
                raise KeyCheck("reproduce.variants", f"{name!r}: expected one of {known}", ())
            if not DRIVER_VARIANTS[name][0](rep):
                raise KeyCheck(
                    "reproduce.variants",
                    f"{name!r} removes a driver part that is off: it would drive the "
                    "shipped policy again",
                    (),
                )

    def _check_choose(self) -> None:
        """Raise KeyCheck for actions from GMR without GMR."""
        if self.reproduce.choose == "gmr" and not self.fit.speeds_gmr:
            raise KeyCheck(
                "reproduce.choose",
                '"gmr" picks the action nearest to GMR\'s speeds: fit them with '
                "fit.speeds_gmr = true",
                ("fit.speeds_gmr",),
            )

    def _check_fit(self) -> None:
        """Raise KeyCheck unless the width's sectors are a left and a right sector."""
        names = self.fit.width_sectors
        if not names:
            return
        if len(names) != 2 or names[0] == names[1]:
            raise KeyCheck(
                "fit.width_sectors",
                f"expected two sectors, the left and the right one (got {list(names)})",
                (),
            )
        missing = [n for n in names if n not in self.extract.sectors]
        if missing:
            raise KeyCheck(
                "fit.width_sectors",
                f"{missing[0]!r} is not a sector of [extract.sectors] "
                f"({', '.join(self.extract.sectors) or 'none'})",
                ("extract.sectors",),
            )

    def _check_segment(self) -> None:
        """Cut commands only from commands; a U-turn only into a vocabulary that has one."""
        seg = self.segment
        if seg.method != "commands":
            if seg.uturn_deg > 0:
                raise KeyCheck(
                    "segment.uturn_deg",
                    "only segment.method = 'commands' cuts U-turns (it measures the angle a "
                    "turn sweeps); expected 0 with method 'actions'",
                    ("segment.method",),
                )
            return
        if self.actions.source != "commands":
            raise KeyCheck(
                "segment.method",
                "'commands' cuts the commanded speeds: it needs actions.source = 'commands' "
                f"(is {self.actions.source!r})",
                ("actions.source",),
            )
        if seg.uturn_deg > 0 and "u_turn" not in self.actions.actions:
            raise KeyCheck(
                "segment.uturn_deg",
                f"{seg.uturn_deg:g} deg cuts turns into 'u_turn', which is not in [actions] "
                f"vocabulary {', '.join(self.actions.actions)}: add it, or set 0",
                ("actions.vocabulary",),
            )

    def check(self) -> None:
        """Raise KeyCheck for a command faster than the sensor or the scene allow.

        A robot must see what it drives into: no command crosses the sensor's whole
        range in less than a second; and in a scene the robot moves less than its own
        radius between two scans (else it could pass a wall between them unseen).
        """
        reach = self.sensor.max_range_m
        self._check_operator(reach)
        self._check_segment()
        self._check_fit()
        self._check_driver()
        self._check_select()
        self._check_variants()
        self._check_choose()
        step = self.scene.robot_radius_m * self.scene.scan_rate_hz
        commands = self.actions.commands.items()
        speeds = {f"actions.commands.{name}": lin for name, (lin, _) in commands}
        speeds |= {f"operator.{k}": v for k, v in self.operator.drive_speeds().items()}
        for key, speed in speeds.items():
            if abs(speed) > reach:
                raise KeyCheck(
                    key,
                    f"{speed:g} m/s crosses the sensor's {reach:g} m range (sensor.max_range_m) "
                    f"in under a second; expected at most {reach:g} m/s",
                    ("sensor.max_range_m",),
                )
            if self.scene.given and abs(speed) > step:
                raise KeyCheck(
                    key,
                    f"{speed:g} m/s moves the robot more than its radius "
                    f"(scene.robot_radius_m {self.scene.robot_radius_m:g} m) between two scans "
                    f"at scene.scan_rate_hz {self.scene.scan_rate_hz:g}; expected at most "
                    f"{step:g} m/s",
                    ("scene.robot_radius_m", "scene.scan_rate_hz"),
                )
