"""The fitted reactive policy in closed loop in the config's 2-D scene, from every start pose.

At the scan rate the simulated sensor (``[scene] simulator``, :mod:`lfdpipe.sim.worlds`;
range noise of ``[scene]``) feeds the same :class:`~.sensing.OnlineSectors` that
``lfd extract`` runs; at the decision rate the policy picks the most probable action and
the robot drives its command. The driver's options of ``[reproduce]`` (each off unless
set; :mod:`lfdpipe.sim.driving`) restrict the choice to demonstrated transitions, hold a
new action, commit a turn to its demonstrated angle, and add a lane-keeping reflex and a
forward speed limiter while driving forward. A run ends when the route is done (a lap,
or the goal region), at a collision (the safety stop: clearance below the robot's
radius) or at ``time_limit_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NotRequired

import numpy as np
import pandas as pd

from lfdpipe.errors import InputError
from lfdpipe.executor import map_ordered
from lfdpipe.io.rollouts import Event
from lfdpipe.report.scenarios import ScenarioRecord
from lfdpipe.sim.driving import choose_among, lane_reflex, limiter_scale, side_offset
from lfdpipe.sim.world2d import RouteProgress
from lfdpipe.sim.worlds import RangeWorld
from lfdpipe.tasks.reactive.config import ReactiveConfig, ReactiveReproduce
from lfdpipe.tasks.reactive.policy import action_log_posterior, predict_actions
from lfdpipe.tasks.reactive.sensing import OnlineSectors
from lfdpipe.tasks.reactive.synth import Robot, world_of

__all__ = ["drive_scenes", "score_demonstrations", "ReactiveScenario"]


class ReactiveScenario(ScenarioRecord):
    """A reactive run: the common record, how it ended, and what it passed."""

    status: str
    waypoints_passed: int
    min_clearance_m: float
    actions: NotRequired[dict[str, int]]


def _drive_one(
    cfg: ReactiveConfig, arrays: dict[str, np.ndarray], actions: tuple[str, ...], i: int
) -> tuple[ReactiveScenario, list[dict[str, Any]], list[Event]]:
    with world_of(cfg) as world:
        return _drive(world, cfg, arrays, actions, i)


_DRIVER_ARRAYS = ("action_angle", "action_min_s", "action_next", "action_first")


def _uses_demonstrated(rep: ReactiveReproduce) -> bool:
    return rep.transitions or rep.hold_fraction > 0 or rep.commit_turns


class _Driver:
    """The driver's options between the policy and the wheels (state of one run)."""

    def __init__(self, cfg: ReactiveConfig, arrays: dict[str, np.ndarray], n: int) -> None:
        self.rep = rep = cfg.reproduce
        self.arrays, self.n = arrays, n
        if _uses_demonstrated(rep):
            missing = [k for k in _DRIVER_ARRAYS if k not in arrays]
            if missing:
                raise InputError(
                    f"the model has no {missing[0]} (fitted before lfdpipe stored what the "
                    "demonstrations show about the actions): run lfd fit again"
                )
        self.forward = (
            cfg.actions.actions.index(rep.forward_action)
            if rep.forward_action in cfg.actions.actions
            else -1
        )
        self.rate_hz = cfg.scene.scan_rate_hz
        self.act = -1
        self.hold_until = 0.0
        self.turn_left = 0.0  # the committed turn's angle (rad; 0: none under way)
        self.yaw_total = 0.0  # the heading turned so far, unwrapped (rad)
        self.turn_from = 0.0  # ... when the committed turn began
        self.turn_done = False
        self.offsets: list[float] = []
        self.front = math.inf

    def scan(self, online: OnlineSectors) -> None:
        """Take the last scan's side offset and nearest echo ahead (reflex, limiter)."""
        rep = self.rep
        if rep.lane_sectors:
            left, right = (online.nearest(s) for s in rep.lane_sectors)
            self.offsets.append(side_offset(left, right, rep.lane_side_max_m))
            del self.offsets[:-10]
        if rep.limiter_sector:
            self.front = online.nearest(rep.limiter_sector)

    def turn_ended(self) -> bool:
        """End a committed turn that has swept its angle; True when one just ended."""
        if self.turn_left > 0.0 and abs(self.yaw_total - self.turn_from) >= self.turn_left:
            self.turn_left = 0.0
            self.turn_done = True
            return True
        return False

    def decide(self, x: np.ndarray, t: float) -> int:
        """One decision on features ``x``; act on it unless a turn or a hold is under way."""
        rep = self.rep
        if rep.transitions:
            p = np.exp(action_log_posterior(self.arrays, x[None, :], self.n)[0])
            nxt, first = self.arrays["action_next"], self.arrays["action_first"]
            a, _ = choose_among(p, self.act, self.turn_done, nxt, first)
        else:
            a = int(predict_actions(self.arrays, x[None, :], self.n)[0])
        if self.act >= 0 and (self.turn_left > 0.0 or t < self.hold_until):
            return self.act
        if a != self.act and rep.hold_fraction > 0:
            self.hold_until = t + rep.hold_fraction * float(self.arrays["action_min_s"][a])
        self.act, self.turn_done = a, False
        if rep.commit_turns and float(self.arrays["action_angle"][a]) > 0.0:
            self.turn_left = float(self.arrays["action_angle"][a])
            self.turn_from = self.yaw_total
        return a

    def command(self, lin: float, ang: float) -> tuple[float, float]:
        """Return the wheel command: the action's, with the reflex and the limiter forward."""
        rep = self.rep
        if self.act != self.forward or self.forward < 0:
            return lin, ang
        if rep.lane_sectors and rep.lane_gain_dps_per_m > 0:
            ang += lane_reflex(
                self.offsets, rep.lane_gain_dps_per_m, rep.lane_damping_s, rep.lane_max_dps,
                self.rate_hz,
            )  # fmt: skip
        if rep.limiter_sector:
            lin *= limiter_scale(self.front, rep.limiter_slow_m, rep.limiter_stop_m)
        return lin, ang


def _drive(
    world: RangeWorld,
    cfg: ReactiveConfig,
    arrays: dict[str, np.ndarray],
    actions: tuple[str, ...],
    i: int,
) -> tuple[ReactiveScenario, list[dict[str, Any]], list[Event]]:
    sc, sen = cfg.scene, cfg.sensor
    rng = np.random.default_rng(cfg.reproduce.seed + 1000 * (i + 1))
    x0, y0, yaw0 = sc.starts[i]
    robot = Robot(x0, y0, math.radians(yaw0))
    route = RouteProgress(sc.waypoints, sc.close_loop, x0, y0)
    online = OnlineSectors(sen, cfg.extract)
    rad = np.radians(np.asarray(sen.headings, dtype=np.float64))
    dt = 1.0 / sc.scan_rate_hz
    every = max(1, round(sc.scan_rate_hz / cfg.extract.rate_hz))
    commands = arrays["action_commands"]
    missing = [a for a, ok in zip(actions, arrays["action_has_command"], strict=True) if not ok]
    if missing:
        raise InputError(
            f"action {missing[0]!r} has no command for the closed loop: no command was logged "
            "with it; give it one in [actions.commands]"
        )
    act = 0
    driver = _Driver(cfg, arrays, len(actions))
    rows: list[dict[str, Any]] = []
    events: list[Event] = []
    used: dict[str, int] = {}
    min_clear = math.inf
    status = "timeout"
    n_steps = int(sc.time_limit_s * sc.scan_rate_hz)
    step = 0
    for step in range(n_steps):
        r = world.ranges(robot.x, robot.y, robot.yaw, rad, sen.max_range_m)
        online.push(r + rng.normal(0.0, sc.range_noise_m, r.shape))
        driver.scan(online)
        just_done = driver.turn_ended()
        t = step * dt
        if step % every == every - 1 or step == 0:
            act = driver.decide(online.decide(), t)
        elif just_done and t >= driver.hold_until:
            act = driver.decide(online.peek(), t)  # the flag waits for its tick
        name = actions[act]
        used[name] = used.get(name, 0) + 1
        lin, ang = driver.command(*(float(v) for v in commands[act]))
        clear = world.clearance(robot.x, robot.y)
        min_clear = min(min_clear, clear)
        rows.append(
            {"t_s": round(step * dt, 6), "x": robot.x, "y": robot.y, "yaw": robot.yaw,
             "action": name, "clearance_m": clear}
        )  # fmt: skip
        yaw = robot.yaw
        robot.step(lin, ang, dt, (1.0, 1.0))
        driver.yaw_total += (robot.yaw - yaw + math.pi) % (2 * math.pi) - math.pi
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
    if status == "timeout":
        events.append(
            Event(t_s=round(n_steps * dt, 6), kind="timeout",
                  note=f"{route.passed} of {len(sc.waypoints)} waypoints after {sc.time_limit_s} s")
        )  # fmt: skip
    record: ReactiveScenario = {
        "name": f"start_{i:02d}",
        "kind": "training",
        "mode": "autonomous",
        "success": status == "done",
        "collisions": int(status == "collision"),
        "deviation_warnings": 0,
        "time_s": {"total": round((step + 1) * dt, 3)},
        "status": status,
        "waypoints_passed": route.passed,
        "min_clearance_m": round(min_clear, 4),
        "actions": dict(sorted(used.items())),
    }
    return record, rows, events


def score_demonstrations(
    cfg: ReactiveConfig, paths: dict[str, pd.DataFrame]
) -> tuple[list[ReactiveScenario], pd.DataFrame]:
    """Score every demonstration's logged path in the scene by the same rules (mode manual).

    ``paths`` maps an episode to its path (``t_s, x, y, yaw``, the odometry). Success:
    the route done from where the episode starts; a collision: clearance below the
    robot's radius at a logged pose; time: until the route was done, else the episode.
    """
    with world_of(cfg) as world:
        return _score(world, cfg, paths)


def _score(
    world: RangeWorld, cfg: ReactiveConfig, paths: dict[str, pd.DataFrame]
) -> tuple[list[ReactiveScenario], pd.DataFrame]:
    sc = cfg.scene
    records: list[ReactiveScenario] = []
    rows = []
    for name, g in paths.items():
        xs, ys = g["x"].to_numpy(dtype=np.float64), g["y"].to_numpy(dtype=np.float64)
        route = RouteProgress(sc.waypoints, sc.close_loop, float(xs[0]), float(ys[0]))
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
        records.append(
            {"name": name, "kind": "training", "mode": "manual", "success": route.done,
             "collisions": int((clear < sc.robot_radius_m).any()),
             "deviation_warnings": 0, "time_s": {"total": round(float(t[end] - t[0]), 3)},
             "status": "done" if route.done else "incomplete", "waypoints_passed": route.passed,
             "min_clearance_m": round(float(clear.min()), 4)}
        )  # fmt: skip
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


def _drive_start(job: _StartRun) -> tuple[ReactiveScenario, list[dict[str, Any]], list[Event]]:
    return _drive_one(job.cfg, job.arrays, job.actions, job.index)


def drive_scenes(
    cfg: ReactiveConfig, arrays: dict[str, np.ndarray], actions: tuple[str, ...]
) -> tuple[list[ReactiveScenario], pd.DataFrame, pd.DataFrame]:
    """Drive the policy from every start pose; return records, rollouts and events."""
    records: list[ReactiveScenario] = []
    rows: list[dict[str, Any]] = []
    events: list[dict[str, Any]] = []
    jobs = [_StartRun(cfg, arrays, actions, i) for i in range(len(cfg.scene.starts))]
    for rec, r, ev in map_ordered(_drive_start, jobs, cfg.executor, "start poses"):
        records.append(rec)
        rows += [{"scenario": rec["name"], "mode": "autonomous"} | x for x in r]
        events += [{"scenario": rec["name"], "mode": "autonomous"} | dict(e) for e in ev]
    return records, pd.DataFrame(rows), pd.DataFrame(events)
