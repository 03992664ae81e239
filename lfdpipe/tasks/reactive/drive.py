"""The fitted reactive policy in closed loop in the config's 2-D scene, from every start pose.

At the scan rate the simulated sensor (:mod:`lfdpipe.sim.world2d`, range noise of
``[scene]``) feeds the same :class:`~.sensing.OnlineSectors` that ``lfd extract`` runs;
at the decision rate the policy picks the most probable action and the robot drives its
command. A run ends when the route is done (a lap, or the goal region), at a collision
(the safety stop: clearance below the robot's radius) or at ``time_limit_s``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from lfdpipe.io.rollouts import Event
from lfdpipe.sim.teleop_reactive import Robot, world_of
from lfdpipe.sim.world2d import RouteProgress
from lfdpipe.tasks.reactive.config import ReactiveConfig
from lfdpipe.tasks.reactive.policy import predict_actions
from lfdpipe.tasks.reactive.sensing import OnlineSectors

__all__ = ["drive_scenes"]


def _drive_one(
    cfg: ReactiveConfig, arrays: dict[str, np.ndarray], actions: tuple[str, ...], i: int
) -> tuple[dict[str, Any], list[dict[str, Any]], list[Event]]:
    sc, sen = cfg.scene, cfg.sensor
    world = world_of(cfg)
    rng = np.random.default_rng(cfg.reproduce.seed + 1000 * (i + 1))
    x0, y0, yaw0 = sc.starts[i]
    robot = Robot(x0, y0, math.radians(yaw0))
    route = RouteProgress(sc.waypoints, sc.close_loop, x0, y0)
    online = OnlineSectors(sen, cfg.extract)
    rad = np.radians(np.asarray(sen.headings, dtype=np.float64))
    dt = 1.0 / sc.scan_rate_hz
    every = max(1, round(sc.scan_rate_hz / cfg.extract.rate_hz))
    commands = arrays["action_commands"]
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
    record = {
        "scenario": f"start_{i:02d}",
        "success": status == "done",
        "status": status,
        "time_s": round((step + 1) * dt, 3),
        "waypoints_passed": route.passed,
        "min_clearance_m": round(min_clear, 4),
        "actions": dict(sorted(used.items())),
    }
    return record, rows, events


def drive_scenes(
    cfg: ReactiveConfig, arrays: dict[str, np.ndarray], actions: tuple[str, ...]
) -> tuple[list[dict[str, Any]], pd.DataFrame, pd.DataFrame]:
    """Drive the policy from every start pose; return records, rollouts and events."""
    records, rows, events = [], [], []
    for i in range(len(cfg.scene.starts)):
        rec, r, ev = _drive_one(cfg, arrays, actions, i)
        records.append(rec)
        rows += [{"scenario": rec["scenario"], "mode": "autonomous"} | x for x in r]
        events += [{"scenario": rec["scenario"], "mode": "autonomous"} | dict(e) for e in ev]
    return records, pd.DataFrame(rows), pd.DataFrame(events)
