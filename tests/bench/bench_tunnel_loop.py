"""Benchmark: one closed-loop tunnel run against real time, and against its own sensing.

Fits the tunnel model on the sample dataset (initial batch) in a temporary run folder,
then drives training scene 0 (the full route, ~140 s simulated) with the learned
policy. Target: at least 100x faster than real time. The peer measured in the same run
is the bare sensing the loop cannot avoid - the same number of sonar ray casts
(``rayTestBatch``, 80 rays) and closest-point checks at the same rates, with no policy -
so ``overhead`` says what the policy, features and bookkeeping add.
"""

from __future__ import annotations

import json
import math
import time

import numpy as np
from _prepare import fitted  # the benchmarks run as scripts from their folder

from lfdpipe.sim._bullet import bullet_client
from lfdpipe.sim.tunnel import TunnelWorld
from lfdpipe.tasks.tunnel.drive import RunSettings, TunnelPolicy, drive


def main() -> int:
    cfg, arrays, meta, _ = fitted("tunnel")
    policy = TunnelPolicy.from_model(arrays, meta)
    longest = 300.0
    rng = np.random.default_rng(1000)
    yaw0 = math.radians(float(rng.normal(0.0, cfg.operator.start_heading_error_deg)))
    with bullet_client() as cid:
        world = TunnelWorld(cid, cfg.scene)
        t = time.perf_counter()
        run_as = RunSettings(
            meta["route"][-1], int(meta["route_end_flag"]), longest,
            (cfg.scene.start_offset_m, 0.0, yaw0), cfg.operator.wheel_slip,
        )  # fmt: skip
        res = drive(world, policy, cfg.extract, cfg.reproduce, run_as, rng)
        wall = time.perf_counter() - t
        # the peer: the same sensing along the driven path, without the policy
        xs, ys, yaws = res.rows["x"], res.rows["y"], res.rows["yaw"]
        checks = int(res.duration_s * 20)
        t = time.perf_counter()
        for x, y, yaw in zip(xs, ys, yaws, strict=True):
            world.sonar(x, y, yaw, rng)
        for i in range(checks):
            j = min(len(xs) - 1, i // 2)
            world.clearance(xs[j], ys[j], yaws[j], horizon=0.5)
        bare = time.perf_counter() - t
    factor = res.duration_s / wall
    print(
        json.dumps(
            {
                "benchmark": "tunnel_closed_loop",
                "ended": res.ended,
                "simulated_s": res.duration_s,
                "wall_s": round(wall, 3),
                "realtime_factor": round(factor, 1),
                "target": 100.0,
                "bare_sensing_s": round(bare, 3),
                "overhead_vs_bare_sensing": round(wall / bare, 2),
                "ok": factor >= 100.0 and res.ended == "done",
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
