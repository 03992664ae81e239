"""Benchmark: the reactive family's two simulators on the corridor, decisions and speed.

Fits the corridor policy on its sample data, drives it from every start pose in the
exact 2-D world (``world2d``), then replays every pose of those laps in both worlds with
the same sensor noise and the same online features, and counts the decisions the policy
takes alike: "the same decisions on the same scene" is measured along the same path, so
one early difference does not make every later pose differ. Speed: the time per control
step of the sensing both do (one scan, one clearance check) on the same poses, PyBullet
against world2d in the same run. world2d earns its place as the default while it takes
the same decisions (target: at least 99.5 % alike) and is faster.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time

import numpy as np
from _prepare import fitted  # the benchmarks run as scripts from their folder

from lfdpipe.sim.worlds import open_world
from lfdpipe.tasks.reactive.drive import drive_scenes
from lfdpipe.tasks.reactive.policy import predict_actions
from lfdpipe.tasks.reactive.sensing import OnlineSectors


def main() -> int:
    cfg, arrays, meta, _ = fitted("corridor")
    actions = tuple(meta["actions"])
    cfg = dataclasses.replace(cfg, executor=dataclasses.replace(cfg.executor, workers=1))
    _, rollouts, _ = drive_scenes(cfg, arrays, actions)
    sc, sen = cfg.scene, cfg.sensor
    rad = np.radians(np.asarray(sen.headings, dtype=np.float64))
    every = max(1, round(sc.scan_rate_hz / cfg.extract.rate_hz))
    worlds = {
        name: open_world(name, sc.walls, sc.boxes, sc.robot_radius_m)
        for name in ("world2d", "pybullet")
    }
    alike = decisions = 0
    seconds = dict.fromkeys(worlds, 0.0)
    for _, lap in rollouts.groupby("scenario", sort=True):
        rng = np.random.default_rng(0)
        online = {name: OnlineSectors(sen, cfg.extract) for name in worlds}
        poses = lap[["x", "y", "yaw"]].to_numpy(dtype=np.float64)
        for step, (x, y, yaw) in enumerate(poses):
            noise = rng.normal(0.0, sc.range_noise_m, len(rad))
            for name, world in worlds.items():
                t = time.perf_counter()
                r = world.ranges(x, y, yaw, rad, sen.max_range_m)
                world.clearance(x, y)
                seconds[name] += time.perf_counter() - t
                online[name].push(r + noise)
            if step % every == every - 1 or step == 0:
                x2d, xpb = (online[n].decide()[None, :] for n in worlds)
                a, b = (predict_actions(arrays, v, len(actions))[0] for v in (x2d, xpb))
                alike += int(a == b)
                decisions += 1
    for world in worlds.values():
        world.close()
    steps = len(rollouts)
    share = alike / decisions
    ratio = seconds["pybullet"] / seconds["world2d"]
    print(
        json.dumps(
            {
                "benchmark": "reactive_worlds",
                "laps": int(rollouts["scenario"].nunique()),
                "control_steps": steps,
                "decisions": decisions,
                "decisions_alike": round(share, 5),
                "target_alike": 0.995,
                "world2d_us_per_step": round(seconds["world2d"] / steps * 1e6, 1),
                "pybullet_us_per_step": round(seconds["pybullet"] / steps * 1e6, 1),
                "pybullet_vs_world2d": round(ratio, 2),
                "ok": share >= 0.995 and math.isfinite(ratio),
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
