"""Benchmark: the policy runtime's time per ``act`` call, beside the sensor's time budget.

Corridor (laser scan in, command out): the sample demonstrations' scans, as logged,
through ``ReactivePolicy.act`` 10^4 times (one log after another, a reset between);
every call counts, and the decision calls (one in two at 10 Hz scans, 5 Hz decisions)
are reported on their own. Reach (tool position in, next target out): one unseen
placement planned once (its time reported apart: TOPP-RA along the arm's joint path),
then 10^4 calls spread over the cycle. Targets: median at most 100 us (corridor) and
1 ms (reach); the budget is the time between two scans (``scene.scan_rate_hz``) or two
control ticks (``extract.rate_hz``).
"""

from __future__ import annotations

import json
import time

import numpy as np
from _prepare import fitted, fitted_run  # the benchmarks run as scripts from their folder

from lfdpipe.io.artefacts import load_model
from lfdpipe.io.episode import EpisodeSignals
from lfdpipe.tasks import get_task
from lfdpipe.tasks.frameskill.reproduce import unseen_scenes
from lfdpipe.tasks.frameskill.runtime import FrameSkillPolicy, ToolObservation
from lfdpipe.tasks.reactive.runtime import RangeScan, ReactivePolicy
from lfdpipe.tasks.reactive.sensing import readings_from_episode

CALLS = 10_000


def _us(seconds: list[float]) -> dict[str, float]:
    a = np.asarray(seconds) * 1e6
    return {
        "median_us": round(float(np.median(a)), 1),
        "p99_us": round(float(np.percentile(a, 99)), 1),
    }


def corridor() -> dict[str, object]:
    with fitted_run("corridor") as (cfg, run):
        arrays, meta = load_model(run / "models", cfg.fit.name)
        folder = run / "01_ingest"
        logs = [readings_from_episode(cfg.sensor, EpisodeSignals(p.name, p))
                for p in sorted(folder.iterdir()) if p.is_dir()]  # fmt: skip
    policy = get_task(cfg.task).policy(cfg, arrays, meta)
    assert isinstance(policy, ReactivePolicy)
    every, decided = [], []
    while len(every) < CALLS:
        for t_ns, raw in logs:
            policy.reset()
            for t, r in zip(t_ns, raw, strict=True):
                scan = RangeScan((int(t) - int(t_ns[0])) / 1e9, r)
                start = time.perf_counter()
                d = policy.act(scan)
                took = time.perf_counter() - start
                every.append(took)
                if d.decided:
                    decided.append(took)
                if len(every) == CALLS:
                    break
            if len(every) == CALLS:
                break
    budget_us = 1e6 / cfg.scene.scan_rate_hz
    out = {"calls": len(every), **_us(every), "decision_calls": len(decided)}
    out |= {f"decision_{k}": v for k, v in _us(decided).items()}
    return out | {"budget_us": budget_us, "target_median_us": 100.0}


def reach() -> dict[str, object]:
    cfg, arrays, meta, _ = fitted("reach")
    policy = get_task(cfg.task).policy(cfg, arrays, meta)
    assert isinstance(policy, FrameSkillPolicy)
    frames = {k: v for k, v in unseen_scenes(cfg)[0].pose.items() if k != "world"}
    policy.reset()
    start = time.perf_counter()
    first = policy.act(ToolObservation(0.0, np.array([0.4, 0.0, 0.3]), frames))
    plan_s = time.perf_counter() - start
    assert policy.planned is not None
    traj = policy.planned.traj
    cycle_s = (len(traj.pos) - 1) / policy.rate_hz
    times = []
    for k in range(1, CALLS + 1):
        t = k / CALLS * cycle_s
        tick = min(int(round(t * policy.rate_hz)), len(traj.pos) - 1)
        obs = ToolObservation(t, traj.pos[tick] + 0.001)
        start = time.perf_counter()
        policy.act(obs)
        times.append(time.perf_counter() - start)
    budget_us = 1e6 / cfg.extract.rate_hz
    return {
        "calls": len(times), **_us(times), "plan_s": round(plan_s, 3),
        "cycle_s": round(cycle_s, 3), "first_subtask": first.subtask,
        "budget_us": budget_us, "target_median_us": 1000.0,
    }  # fmt: skip


def main() -> int:
    c, r = corridor(), reach()
    ok = c["median_us"] <= 100.0 and r["median_us"] <= 1000.0  # type: ignore[operator]
    print(json.dumps({"benchmark": "policy_act", "corridor": c, "reach": r, "ok": ok}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
