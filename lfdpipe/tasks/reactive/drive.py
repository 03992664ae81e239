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
from dataclasses import dataclass
from typing import Any, NotRequired, TypedDict

import numpy as np
import pandas as pd

from lfdpipe.executor import map_ordered
from lfdpipe.io.rollouts import Event
from lfdpipe.report.scenarios import ScenarioRecord, first_deviation
from lfdpipe.sim.world2d import RouteProgress
from lfdpipe.sim.worlds import RangeWorld
from lfdpipe.tasks.reactive.config import Act, ReactiveConfig, unseen_scene
from lfdpipe.tasks.reactive.demonstrated import SideWidth
from lfdpipe.tasks.reactive.runtime import Odometry, RangeScan, ReactivePolicy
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
    sc = cfg.scene
    noise = i if noise_index is None else noise_index
    rng = np.random.default_rng(cfg.reproduce.seed + 1000 * (noise + 1))
    x0, y0, yaw0 = sc.geometry.starts[i]
    robot = robot_at(cfg, x0, y0, math.radians(yaw0))
    route = RouteProgress(sc.geometry.waypoints, sc.close_loop, x0, y0)
    beams = sensor_sim(cfg)
    dt = 1.0 / sc.scan_rate_hz
    every = max(1, round(sc.scan_rate_hz / cfg.extract.rate_hz))
    policy = ReactivePolicy(cfg, arrays, actions, side_width)
    odometer = 0.0
    rows: list[dict[str, Any]] = []
    events: list[Event] = []
    min_clear = math.inf
    status = "timeout"
    n_steps = int(sc.time_limit_s * sc.scan_rate_hz)
    step = 0
    for step in range(n_steps):
        true = beams.true_ranges(world, robot.x, robot.y, robot.yaw)
        seen = beams.measure(true, rng)
        scan = RangeScan(step * dt, seen, Odometry(odometer, robot.yaw, robot.v))
        # the simulator's clock: a decision every `every` scans, and on the first
        decision = policy.act(scan, decide=step % every == every - 1 or step == 0)
        name = str(decision.action)
        lin, ang = decision.linear_mps, decision.angular_rps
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
        robot.step(lin, ang, dt, (1.0, 1.0))
        odometer += robot.v * dt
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
