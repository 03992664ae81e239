"""The fitted reactive policy in closed loop in the config's 2-D scene, from every start pose.

At the scan rate the simulated sensor (``[scene] simulator``, :mod:`lfdpipe.sim.worlds`;
range noise of ``[scene]``) feeds the same :class:`~.sensing.OnlineSectors` that
``lfd extract`` runs; at the decision rate the policy picks the most probable action and
the robot drives its command. The driver's options of ``[reproduce]`` (each off unless
set; :mod:`lfdpipe.sim.driving`) restrict the choice to demonstrated transitions, hold a
new action, commit a turn to its demonstrated angle, and add a lane-keeping reflex and a
forward speed limiter while driving forward. A run ends when the route is done (a lap,
or the goal region), at a collision (the safety stop: clearance below the robot's
radius) or at ``time_limit_s``; with ``reproduce.route`` a finished run succeeds only if
the actions it drove, stretch by stretch, are that route (else ``off_route``, and the
record's ``failure`` says where it left it).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NotRequired, TypedDict

import numpy as np
import pandas as pd

from lfdpipe.errors import InputError
from lfdpipe.executor import map_ordered
from lfdpipe.io.rollouts import Event
from lfdpipe.models.gmr import GMR
from lfdpipe.report.scenarios import ScenarioRecord, first_deviation
from lfdpipe.sim.driving import (
    JunctionRule,
    SideOpening,
    WidthAdapter,
    choose_among,
    junction_creep,
    lane_reflex,
    limiter_scale,
    side_offset,
)
from lfdpipe.sim.world2d import RouteProgress
from lfdpipe.sim.worlds import RangeWorld
from lfdpipe.tasks.reactive.config import Act, ReactiveConfig, ReactiveReproduce, unseen_scene
from lfdpipe.tasks.reactive.demonstrated import SideWidth
from lfdpipe.tasks.reactive.policy import Context, action_log_posterior, predict_actions
from lfdpipe.tasks.reactive.sensing import OnlineSectors
from lfdpipe.tasks.reactive.synth import robot_at, sensor_sim, world_of
from lfdpipe.tasks.reactive.watch import Watch

__all__ = [
    "drive_scenes", "drive_one", "drive_sweep", "score_demonstrations", "ReactiveScenario",
    "BandRecord", "FailedWorld",
]  # fmt: skip


class ReactiveScenario(ScenarioRecord):
    """A reactive run: the common record, how it ended, and what it passed."""

    status: str
    waypoints_passed: int
    min_clearance_m: float
    actions: NotRequired[dict[str, int]]
    failure: NotRequired[str]
    scene: NotRequired[dict[str, float]]
    path_error_m: NotRequired[float]


class FailedWorld(TypedDict):
    """A world of a band that was not completed: its parameters and why."""

    world: int
    scene: dict[str, float]
    failure: str


class BandRecord(TypedDict):
    """One band of ``reproduce.sweep``: its parameter and edges, the worlds driven in it."""

    parameter: str
    band: list[float]
    scenes: int
    successes: int
    collisions: int
    failed: list[FailedWorld]


def drive_one(
    cfg: ReactiveConfig,
    arrays: dict[str, np.ndarray],
    actions: tuple[str, ...],
    i: int,
    side_width: SideWidth | None = None,
    noise_index: int | None = None,
    watch: Watch | None = None,
) -> tuple[ReactiveScenario, list[dict[str, Any]], list[Event]]:
    """Drive the policy from start ``i`` of ``cfg``'s scene (a demonstrator may ``watch``).

    The sensor noise is that of start ``noise_index`` (default ``i``). Returns the run's
    record, its rows (``t_s, x, y, yaw, action, clearance_m``) and events.
    """
    with world_of(cfg) as world:
        return _drive(world, cfg, arrays, actions, i, side_width, noise_index, watch)


_DRIVER_ARRAYS = ("action_angle", "action_min_s", "action_next", "action_first")


def _uses_demonstrated(rep: ReactiveReproduce) -> bool:
    return rep.transitions or rep.hold_fraction > 0 or rep.commit_turns


class _Driver:
    """The driver's options between the policy and the wheels (state of one run)."""

    def __init__(
        self,
        cfg: ReactiveConfig,
        arrays: dict[str, np.ndarray],
        n: int,
        side_width: SideWidth | None,
    ) -> None:
        self.rep = rep = cfg.reproduce
        self.arrays, self.n = arrays, n
        self.context = Context(cfg.fit.context)
        self.commands = arrays["action_commands"]
        _check_model(rep, arrays, side_width)
        vocab = cfg.actions.actions
        self.forward = vocab.index(rep.forward_action) if rep.forward_action in vocab else -1
        self.rate_hz = cfg.scene.scan_rate_hz
        self.act = -1
        self.cmd = np.zeros(2)
        self.hold_until = 0.0
        self.turn_left = 0.0  # the committed turn's angle (rad; 0: none under way)
        self.yaw_total = 0.0  # the heading turned so far, unwrapped (rad)
        self.turn_from = 0.0  # ... when the committed turn began
        self.turn_done = False
        self.creeping = False  # a committed turn's junction creep is under way
        self.offsets: list[float] = []
        self.front = math.inf
        self.odo = 0.0  # the odometer (m)
        self.v = 0.0  # the robot's forward speed now (m/s)
        self.brake: Callable[[], float] = lambda: 1.0  # the robot's braking now (m/s^2)
        self.sides = {1: SideOpening(), -1: SideOpening()}  # left (1), right (-1)
        self.rule = JunctionRule(
            rep.junction_open_m, rep.junction_window_m, rep.junction_offset_m,
            rep.junction_arc_deg, rep.junction_creep_mps, 1.0,
        )  # fmt: skip
        names = list(cfg.extract.sectors)
        self.width: WidthAdapter | None = None
        if rep.width_window > 0 and side_width is not None:
            left, right = side_width["sectors"]
            self.i_width = (
                names.index(rep.width_front_sector) if rep.width_front_sector else -1,
                names.index(left),
                names.index(right),
            )
            self.width = WidthAdapter(
                _number(side_width.get("side_sum_m")), float(side_width["walls_within_m"]),
                rep.width_window, rep.width_front_m, cfg.sensor.max_range_m,
            )  # fmt: skip
        self.gmr: GMR | None = None
        self.scale = np.maximum(np.abs(self.commands).max(axis=0), 1e-9)
        if rep.forward_from_gmr or rep.choose == "gmr":
            d = arrays["gmr.means"].shape[1] - 2
            self.gmr = GMR.from_gmm(
                arrays["gmr.weights"], arrays["gmr.means"], arrays["gmr.covariances"],
                np.arange(d), np.array([d, d + 1]),
            )  # fmt: skip

    def scan(self, online: OnlineSectors) -> None:
        """Take the last scan: the side offset, the openings, the nearest echo ahead."""
        rep = self.rep
        if rep.side_sectors:
            left, right = (online.nearest(s) for s in rep.side_sectors)
            self.offsets.append(side_offset(left, right, rep.lane_side_max_m))
            del self.offsets[:-10]
            for sgn, near in ((1, left), (-1, right)):
                self.sides[sgn].scan(near > rep.junction_open_m > 0, self.odo)
        if rep.limiter_sector:
            self.front = online.nearest(rep.limiter_sector)

    def turn_progress(self) -> bool:
        """End a junction creep after its arc and a committed turn after its angle.

        Returns True when a committed turn just ended.
        """
        swept = abs(self.yaw_total - self.turn_from)
        if self.creeping and swept >= math.radians(self.rep.junction_arc_deg):
            self.creeping = False
            self.cmd[0] = self.commands[self.act][0]
        if self.turn_left > 0.0 and swept >= self.turn_left:
            self.turn_left = 0.0
            self.turn_done = True
            return True
        return False

    def adapt(self, tick: bool) -> Callable[[list[float]], list[float]] | None:
        """Return the width adaptation of the sector values (None: off)."""
        width = self.width
        if width is None:
            return None
        observe = tick and self.act == self.forward and self.turn_left == 0.0
        i_front, i_left, i_right = self.i_width

        def adapted(vals: list[float]) -> list[float]:
            front = vals[i_front] if i_front >= 0 else math.nan
            f, left, right = width.read(front, vals[i_left], vals[i_right], observe)
            out = list(vals)
            out[i_left], out[i_right] = left, right
            if i_front >= 0:
                out[i_front] = f
            return out

        return adapted

    def tick(self, online: OnlineSectors, decision_tick: bool, t: float) -> int:
        """Take one scan and decide when it is time; return the action in force.

        A decision every decision tick; between ticks one when a committed turn just
        ended (and no hold is under way), reading the sectors now and the flag as its
        last tick left it.
        """
        self.scan(online)
        just_done = self.turn_progress()
        if decision_tick:
            return self.decide(self.context.inputs(online.decide(self.adapt(True)), True), t)
        if just_done and t >= self.hold_until:
            return self.decide(self.context.inputs(online.peek(self.adapt(False)), False), t)
        return self.act

    def decide(self, x: np.ndarray, t: float) -> int:
        """One decision on features ``x``; act on it unless a turn or a hold is under way."""
        rep = self.rep
        if rep.choose == "gmr" and self.gmr is not None:
            # the paper's mapping: the action whose command is nearest to GMR's speeds
            speeds = self.gmr.predict_mean(x[None, :])[0]
            d2 = (((self.commands - speeds) / self.scale) ** 2).sum(axis=1)
            p = np.exp(-0.5 * (d2 - d2.min()))
        elif rep.transitions:
            p = np.exp(action_log_posterior(self.arrays, x[None, :], self.n)[0])
        else:
            p = None
        if p is None:
            a = int(predict_actions(self.arrays, x[None, :], self.n)[0])
        elif rep.transitions:
            nxt, first = self.arrays["action_next"], self.arrays["action_first"]
            a, _ = choose_among(p, self.act, self.turn_done, nxt, first)
        else:
            a = int(np.argmax(p))
        if self.act >= 0 and (self.turn_left > 0.0 or t < self.hold_until):
            return self.act
        if a != self.act and rep.hold_fraction > 0:
            self.hold_until = t + rep.hold_fraction * float(self.arrays["action_min_s"][a])
        self.act, self.turn_done, self.creeping = a, False, False
        self.cmd = np.array(self.commands[a], dtype=np.float64)
        if a == self.forward and self.gmr is not None:
            # the learned speed: the demonstrations slow down where they turn or stop
            speed = float(self.gmr.predict_mean(x[None, :])[0, 0])
            self.cmd[0] = min(self.cmd[0], max(rep.forward_min_mps, speed))
        angle = float(self.arrays["action_angle"][a]) if rep.commit_turns else 0.0
        if angle > 0.0:
            self.turn_left, self.turn_from = angle, self.yaw_total
            # the robot's braking: its acceleration limit, or for a first-order robot (time
            # constant tau, stopping from v within v tau) the constant v / (2 tau)
            rule = dataclasses.replace(self.rule, acc_mps2=self.brake())
            opened = {sgn: side.at for sgn, side in self.sides.items()}
            creep = junction_creep(angle, float(self.cmd[1]), self.odo, self.v, opened, rule)
            if creep is not None:
                self.cmd[0], self.creeping = creep, True
        return a

    def command(self) -> tuple[float, float]:
        """Return the wheel command: the action's, with the reflex and the limiter forward."""
        rep = self.rep
        lin, ang = float(self.cmd[0]), float(self.cmd[1])
        if self.act != self.forward or self.forward < 0:
            return lin, ang
        if rep.side_sectors and rep.lane_gain_dps_per_m > 0:
            ang += lane_reflex(
                self.offsets, rep.lane_gain_dps_per_m, rep.lane_damping_s, rep.lane_max_dps,
                self.rate_hz,
            )  # fmt: skip
        if rep.limiter_sector:
            lin *= limiter_scale(self.front, rep.limiter_slow_m, rep.limiter_stop_m)
        return lin, ang

    def moved(self, dyaw: float, v: float, dt: float) -> None:
        """Take the robot's step: heading turned (rad), forward speed (m/s), time (s)."""
        self.yaw_total += dyaw
        self.v = v
        self.odo += v * dt


def _refuse_commandless(actions: tuple[str, ...], arrays: dict[str, np.ndarray]) -> None:
    """Raise InputError for an action the closed loop cannot drive (no command)."""
    missing = [a for a, ok in zip(actions, arrays["action_has_command"], strict=True) if not ok]
    if missing:
        raise InputError(
            f"action {missing[0]!r} has no command for the closed loop: no command was logged "
            "with it; give it one in [actions.commands]"
        )


def _number(v: Any) -> float:
    return math.nan if v is None else float(v)


def _check_model(
    rep: ReactiveReproduce, arrays: dict[str, np.ndarray], side_width: SideWidth | None
) -> None:
    """Raise InputError when the model lacks what the driver's options read."""
    if _uses_demonstrated(rep):
        missing = [k for k in _DRIVER_ARRAYS if k not in arrays]
        if missing:
            raise InputError(
                f"the model has no {missing[0]} (fitted before lfdpipe stored what the "
                "demonstrations show about the actions): run lfd fit again"
            )
    for on, key in ((rep.forward_from_gmr, "forward_from_gmr"), (rep.choose == "gmr", "choose")):
        if on and "gmr.means" not in arrays:
            raise InputError(
                f"reproduce.{key} reads the speeds' GMR, which the model has not: "
                "fit it with fit.speeds_gmr = true"
            )
    if rep.width_window > 0 and side_width is None:
        raise InputError(
            "reproduce.width_window reads the demonstrations' width between the walls, which "
            "the model has not: fit it with fit.width_sectors"
        )


def _drive(
    world: RangeWorld,
    cfg: ReactiveConfig,
    arrays: dict[str, np.ndarray],
    actions: tuple[str, ...],
    i: int,
    side_width: SideWidth | None = None,
    noise_index: int | None = None,
    watch: Watch | None = None,
) -> tuple[ReactiveScenario, list[dict[str, Any]], list[Event]]:
    """Drive from start ``i``; the sensor noise is start ``noise_index``'s (default ``i``)."""
    sc, sen = cfg.scene, cfg.sensor
    noise = i if noise_index is None else noise_index
    rng = np.random.default_rng(cfg.reproduce.seed + 1000 * (noise + 1))
    x0, y0, yaw0 = sc.geometry.starts[i]
    robot = robot_at(cfg, x0, y0, math.radians(yaw0))
    route = RouteProgress(sc.geometry.waypoints, sc.close_loop, x0, y0)
    online = OnlineSectors(sen, cfg.extract)
    beams = sensor_sim(cfg)
    dt = 1.0 / sc.scan_rate_hz
    every = max(1, round(sc.scan_rate_hz / cfg.extract.rate_hz))
    _refuse_commandless(actions, arrays)
    act = 0
    driver = _Driver(cfg, arrays, len(actions), side_width)
    driver.brake = robot.brake_mps2
    rows: list[dict[str, Any]] = []
    events: list[Event] = []
    min_clear = math.inf
    status = "timeout"
    n_steps = int(sc.time_limit_s * sc.scan_rate_hz)
    step = 0
    for step in range(n_steps):
        true = beams.true_ranges(world, robot.x, robot.y, robot.yaw)
        seen = beams.measure(true, rng)
        online.push(seen)
        act = driver.tick(online, step % every == every - 1 or step == 0, step * dt)
        name = actions[act]
        lin, ang = driver.command()
        if watch is not None:
            was = watch.in_control
            sup = watch.step(step * dt, robot, true, seen, name)
            if watch.over:
                status = "corrected"
                break
            if watch.in_control:
                name, lin, ang = sup.action, sup.lin, sup.ang
            watch.write(
                step * dt, seen, Act(name, lin, ang, sup.truth), robot, watch.in_control and not was
            )
        clear = world.clearance(robot.x, robot.y)
        min_clear = min(min_clear, clear)
        rows.append(
            {"t_s": round(step * dt, 6), "x": robot.x, "y": robot.y, "yaw": robot.yaw,
             "action": name, "clearance_m": clear}
        )  # fmt: skip
        yaw = robot.yaw
        robot.step(lin, ang, dt, (1.0, 1.0))
        driver.moved((robot.yaw - yaw + math.pi) % (2 * math.pi) - math.pi, robot.v, dt)
        if world.clearance(robot.x, robot.y) < sc.robot_radius_m:
            status = "collision"
            events.append(
                Event(t_s=round((step + 1) * dt, 6), kind="collision_stop", obstacle="wall",
                      distance_m=round(world.clearance(robot.x, robot.y), 4),
                      note=f"clearance below the robot radius {sc.robot_radius_m} m")
            )  # fmt: skip
            break
        if route.update(robot.x, robot.y):
            status = "done"
            break
    if watch is not None:
        events += watch.events
    if status == "timeout":
        events.append(Event(t_s=round(n_steps * dt, 6), kind="timeout",
                            note=f"{_progress(route)} after {sc.time_limit_s} s"))  # fmt: skip
    duration = round((step + 1) * dt, 3)
    record = _judged(cfg, f"start_{i:02d}", status, duration, route, min_clear, rows)
    return record, rows, events


def _progress(route: RouteProgress) -> str:
    """How far a run that timed out got along the waypoints."""
    n = len(route.w)
    if route.passed < n:
        return f"{route.passed} of {n} waypoints"
    return f"every waypoint passed ({route.passed} passes), not back at the start"


def _judged(
    cfg: ReactiveConfig,
    name: str,
    status: str,
    duration_s: float,
    route: RouteProgress,
    min_clear: float,
    rows: list[dict[str, Any]],
) -> ReactiveScenario:
    """Return a closed-loop run's record; with ``reproduce.route``, judge its actions too."""
    names = [r["action"] for r in rows]
    driven = [a for k, a in enumerate(names) if k == 0 or a != names[k - 1]]
    want = list(cfg.reproduce.route)
    deviation = first_deviation(driven, want) if want else None
    if status == "done" and deviation is not None:
        status = "off_route"
    record: ReactiveScenario = {
        "name": name,
        "kind": "training",
        "mode": "autonomous",
        "success": status == "done",
        "collisions": int(status == "collision"),
        "deviation_warnings": 0,
        "time_s": {"total": duration_s},
        "status": status,
        "waypoints_passed": route.passed,
        "min_clearance_m": round(min_clear, 4),
        "actions": dict(sorted(Counter(names).items())),
    }
    if deviation is not None:
        record["failure"] = f"off the route: {deviation}"
    return record


def score_demonstrations(
    cfg: ReactiveConfig,
    paths: dict[str, pd.DataFrame],
    driven: dict[str, list[tuple[str, float]]] | None = None,
) -> tuple[list[ReactiveScenario], pd.DataFrame]:
    """Score every demonstration's logged path in the scene by the same rules (mode manual).

    ``paths`` maps an episode to its path (``t_s, x, y, yaw``, the odometry), ``driven``
    to its segments (label, start s). Success: the route done from where the episode
    starts (and with ``reproduce.route``, the segments begun by then that route); a
    collision: clearance below the robot's radius at a logged pose; time: until the
    route was done, else the episode.
    """
    with world_of(cfg) as world:
        return _score(world, cfg, paths, driven or {})


def _score(
    world: RangeWorld,
    cfg: ReactiveConfig,
    paths: dict[str, pd.DataFrame],
    driven: dict[str, list[tuple[str, float]]],
) -> tuple[list[ReactiveScenario], pd.DataFrame]:
    sc = cfg.scene
    records: list[ReactiveScenario] = []
    rows = []
    for name, g in paths.items():
        xs, ys = g["x"].to_numpy(dtype=np.float64), g["y"].to_numpy(dtype=np.float64)
        route = RouteProgress(sc.geometry.waypoints, sc.close_loop, float(xs[0]), float(ys[0]))
        t = g["t_s"].to_numpy(dtype=np.float64)
        end = len(g) - 1
        for j, (x, y) in enumerate(zip(xs, ys, strict=True)):
            if route.update(float(x), float(y)):
                end = j
                break
        part = g.iloc[: end + 1]
        clear = np.array(
            [world.clearance(float(x), float(y)) for x, y in zip(part["x"], part["y"], strict=True)]
        )
        want = list(cfg.reproduce.route)
        deviation = None
        if want and name in driven:
            done_s = float(t[end] - t[0])
            labels = [a for a, start in driven[name] if start <= done_s]
            stretches = [a for i, a in enumerate(labels) if i == 0 or a != labels[i - 1]]
            deviation = first_deviation(stretches, want)
        status = "done" if route.done else "incomplete"
        if route.done and deviation is not None:
            status = "off_route"
        rec: ReactiveScenario = {
            "name": name, "kind": "training", "mode": "manual", "success": status == "done",
            "collisions": int((clear < sc.robot_radius_m).any()),
            "deviation_warnings": 0, "time_s": {"total": round(float(t[end] - t[0]), 3)},
            "status": status, "waypoints_passed": route.passed,
            "min_clearance_m": round(float(clear.min()), 4),
        }  # fmt: skip
        if deviation is not None:
            rec["failure"] = f"off the route: {deviation}"
        records.append(rec)
        rows.append(
            pd.DataFrame(
                {"scenario": name, "mode": "manual", "t_s": part["t_s"] - t[0], "x": part["x"],
                 "y": part["y"], "yaw": part["yaw"], "action": None, "clearance_m": clear}
            )
        )  # fmt: skip
    return records, (pd.concat(rows, ignore_index=True) if rows else pd.DataFrame())


@dataclass(frozen=True)
class _StartRun:
    """One closed-loop drive from start pose ``index`` (pickled to a worker)."""

    cfg: ReactiveConfig
    arrays: dict[str, np.ndarray]
    actions: tuple[str, ...]
    index: int
    side_width: SideWidth | None = None
    unseen: int = -1  # >= 0: the unseen world of that index, from its first start
    band: dict[str, tuple[float, float]] | None = None  # that world drawn in a sweep's band


def _drive_start(job: _StartRun) -> tuple[ReactiveScenario, list[dict[str, Any]], list[Event]]:
    if job.unseen < 0:
        return drive_one(job.cfg, job.arrays, job.actions, job.index, job.side_width)
    scene = unseen_scene(job.cfg, job.unseen, job.band)
    cfg = dataclasses.replace(job.cfg, scene=scene)
    # its own sensor noise: that of a start after the scene's last
    noise = len(job.cfg.scene.geometry.starts) + job.unseen
    rec, rows, events = drive_one(cfg, job.arrays, job.actions, 0, job.side_width, noise)
    rec["name"], rec["kind"] = f"unseen_{job.unseen:02d}", "generalisation"
    drawn = {**job.cfg.reproduce.unseen_ranges, **(job.band or {})}
    rec["scene"] = {k: scene.layout_params[k] for k in drawn}
    return rec, rows, events


def drive_sweep(
    cfg: ReactiveConfig,
    arrays: dict[str, np.ndarray],
    actions: tuple[str, ...],
    side_width: SideWidth | None = None,
) -> list[BandRecord]:
    """Drive ``reproduce.sweep_scenes`` unseen worlds in every band of ``reproduce.sweep``.

    World ``k`` of a band is the ``k``-th unseen world with the band's parameter drawn
    within the band (the other parameters, and the sensor noise, as unseen world ``k``
    has them). Returns one entry per band: the parameter, the band, the worlds driven,
    completed and collided, and each failed world's parameters and failure.
    """
    rep = cfg.reproduce
    bands = [
        (name, band) for name, edges in rep.sweep.items() for band in itertools.pairwise(edges)
    ]  # fmt: skip
    jobs = [
        _StartRun(cfg, arrays, actions, 0, side_width, k, {name: band})
        for name, band in bands for k in range(rep.sweep_scenes)
    ]  # fmt: skip
    done = list(map_ordered(_drive_start, jobs, cfg.executor, "sweep worlds"))
    out: list[BandRecord] = []
    for j, (name, (lo, hi)) in enumerate(bands):
        recs = [rec for rec, _, _ in done[j * rep.sweep_scenes : (j + 1) * rep.sweep_scenes]]
        failed: list[FailedWorld] = [
            {"world": k, "scene": r["scene"], "failure": r.get("failure") or r["status"]}
            for k, r in enumerate(recs) if not r["success"]
        ]  # fmt: skip
        out.append({
            "parameter": name, "band": [lo, hi], "scenes": len(recs),
            "successes": sum(bool(r["success"]) for r in recs),
            "collisions": sum(int(r["collisions"]) for r in recs), "failed": failed,
        })  # fmt: skip
    return out


def drive_scenes(
    cfg: ReactiveConfig,
    arrays: dict[str, np.ndarray],
    actions: tuple[str, ...],
    side_width: SideWidth | None = None,
    limit: int = 0,
    label: str = "",
) -> tuple[list[ReactiveScenario], pd.DataFrame, pd.DataFrame]:
    """Drive the policy from every start pose and in the unseen worlds.

    Returns the records, rollouts and events.

    ``side_width`` is the model's ``side_width`` (the demonstrations' width between the
    walls, ``fit.width_sectors``), which ``reproduce.width_window`` adapts to. With
    ``limit`` only the first that many start poses and unseen worlds, each with the
    sensor noise it has among all of them. ``label`` names the policy in the progress
    lines (a variant's name).
    """
    records: list[ReactiveScenario] = []
    rows: list[dict[str, Any]] = []
    events: list[dict[str, Any]] = []
    n_starts, n_unseen = len(cfg.scene.geometry.starts), cfg.reproduce.unseen_scenes
    if limit:
        n_starts, n_unseen = min(limit, n_starts), min(limit, n_unseen)
    jobs = [_StartRun(cfg, arrays, actions, i, side_width) for i in range(n_starts)]
    jobs += [_StartRun(cfg, arrays, actions, 0, side_width, k) for k in range(n_unseen)]
    what = f"start poses ({label})" if label else "start poses"
    for rec, r, ev in map_ordered(_drive_start, jobs, cfg.executor, what):
        records.append(rec)
        rows += [{"scenario": rec["name"], "mode": "autonomous"} | x for x in r]
        events += [{"scenario": rec["name"], "mode": "autonomous"} | dict(e) for e in ev]
    return records, pd.DataFrame(rows), pd.DataFrame(events)
