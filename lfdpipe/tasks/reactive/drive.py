"""The fitted reactive policy in closed loop in the config's 2-D scene, from every start pose.

At the scan rate the simulated sensor (``[scene] simulator``, :mod:`lfdpipe.sim.worlds`;
range noise of ``[scene]``) feeds the same :class:`~.sensing.OnlineSectors` that
``lfd extract`` runs; at the decision rate the policy picks the most probable action and
the robot drives its command. A run ends when the route is done (a lap, or the goal
region), at a collision (the safety stop: clearance below the robot's radius) or at
``time_limit_s``.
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
from lfdpipe.sim.world2d import RouteProgress
from lfdpipe.sim.worlds import RangeWorld
from lfdpipe.tasks.reactive.config import ReactiveConfig
from lfdpipe.tasks.reactive.policy import predict_actions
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
        if step % every == every - 1 or step == 0:
            x = online.decide()
            act = int(predict_actions(arrays, x[None, :], len(actions))[0])
        name = actions[act]
        used[name] = used.get(name, 0) + 1
        lin, ang = (float(v) for v in commands[act])
        clear = world.clearance(robot.x, robot.y)
        min_clear = min(min_clear, clear)
        rows.append(
            {"t_s": round(step * dt, 6), "x": robot.x, "y": robot.y, "yaw": robot.yaw,
             "action": name, "clearance_m": clear}
        )  # fmt: skip
        robot.step(lin, ang, dt, (1.0, 1.0))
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
