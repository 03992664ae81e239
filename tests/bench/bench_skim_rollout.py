"""Benchmark: a skim rollout with the 30 dross balls, reproduction settings vs synth's.

Fits the skim TP-GMM on the sample dataset in a temporary run folder, then executes
T1 -> T2 -> T3 for three training scenes twice: with the synthetic demonstrations'
physics (200 Hz, 30 solver iterations, IK every 10 ms tick, the monitor every tick) -
the peer, measured in the same run - and with ``[reproduce]``'s (100 Hz, 10 solver
iterations, IK every 5th tick with joint interpolation, the monitor skipping ticks in
which no contact is possible). Target: at least 20x faster than real time. That the
physics still holds is shown by the quantities the metrics rest on, per scene: the
raking disturbance (T2 height std), the tracking error, how far the tool pushes the
balls, and the balls' floating height.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace

import numpy as np
from _prepare import fitted  # the benchmarks run as scripts from their folder

from lfdpipe.sim import skim as skim_mod
from lfdpipe.sim.arm_exec import Control
from lfdpipe.sim.skim_exec import execute
from lfdpipe.tasks.skim.reproduce import cycle_trajectory, scene_frames
from lfdpipe.tasks.skim.scoring import disturbance


def main() -> int:
    cfg, arrays, meta, tables = fitted("skim")
    r = cfg.reproduce
    segs, frames = tables["segments"], tables["frames"]
    durations = (segs["end_s"] - segs["start_s"]).groupby(segs["label"]).mean().to_dict()
    # ball displacement: positions after the dross settles vs at the end
    starts: dict[int, np.ndarray] = {}
    spawn = skim_mod.SkimWorld._spawn_balls

    def spawn_and_remember(self: skim_mod.SkimWorld, rng: np.random.Generator) -> None:
        spawn(self, rng)
        starts[id(self)] = self.ball_positions()

    skim_mod.SkimWorld._spawn_balls = spawn_and_remember  # type: ignore[method-assign]
    finals: dict[int, np.ndarray] = {}
    in_bucket = skim_mod.SkimWorld.in_bucket

    def remember_final(self: skim_mod.SkimWorld, xyz: np.ndarray) -> np.ndarray:
        finals[id(self)] = xyz
        return in_bucket(self, xyz)

    skim_mod.SkimWorld.in_bucket = remember_final  # type: ignore[method-assign]
    settings = {
        "synth": (cfg.scene, 1, 0.0),
        "reproduce": (
            replace(cfg.scene, time_step_s=r.time_step_s, solver_iterations=r.solver_iterations),
            r.ik_every,
            r.monitor_reach_m,
        ),
    }
    rows = []
    for ep in sorted(frames["episode_index"].unique())[:3]:
        pose, tf = scene_frames(frames[frames["episode_index"] == ep])
        traj = cycle_trajectory(arrays, meta, pose, tf, durations, cfg)
        sim_s = len(traj.pos) / r.rate_hz
        row: dict[str, object] = {"scene": int(ep), "simulated_s": round(sim_s, 2)}
        for key, (scene, ik_every, reach) in settings.items():
            starts.clear()
            finals.clear()
            t = time.perf_counter()
            control = Control(
                r.rate_hz, r.collision_margin_m, r.deviation_limit, r.deviation_min_m,
                ik_every, reach,
            )  # fmt: skip
            ro = execute(scene, tf, traj, np.random.default_rng(1), control, balls=True)
            wall = time.perf_counter() - t
            z = ro.executed[[i for i, s in enumerate(ro.label) if s == "T2"], 2]
            err = np.linalg.norm(ro.executed - ro.commanded, axis=1)
            (k0,) = starts
            moved = np.linalg.norm(finals[k0][:, :2] - starts[k0][:, :2], axis=1)
            # balls floating on the zinc (not those in the scoop, the bucket or spilled)
            floating = np.abs(finals[k0][:, 2] - scene.zinc_level_m) < 0.05
            row[key] = {
                "realtime_factor": round(sim_s / wall, 1),
                "t2_height_std_mm": round(
                    disturbance(z, scene.zinc_level_m, r.rate_hz)["std_m"] * 1e3, 3
                ),
                "tracking_mean_mm": round(float(err.mean()) * 1e3, 2),
                "tracking_p99_mm": round(float(np.percentile(err, 99)) * 1e3, 2),
                "ball_push_mean_cm": round(float(moved.mean()) * 100, 1),
                "ball_float_mm": round(
                    float(np.median(finals[k0][floating, 2] - scene.zinc_level_m)) * 1e3, 2
                ),
                "balls_spilled": ro.balls_spilled,
                "completed": not ro.stopped,
            }
        rows.append(row)
    fast = [float(row["reproduce"]["realtime_factor"]) for row in rows]  # type: ignore[index]
    peer = [float(row["synth"]["realtime_factor"]) for row in rows]  # type: ignore[index]

    def holds(row: dict) -> bool:  # type: ignore[type-arg]
        a, b = row["synth"], row["reproduce"]
        return (
            abs(a["t2_height_std_mm"] - b["t2_height_std_mm"]) < 0.1
            and abs(a["tracking_mean_mm"] - b["tracking_mean_mm"]) < 0.5
            and abs(a["ball_push_mean_cm"] - b["ball_push_mean_cm"]) < 0.2 * a["ball_push_mean_cm"]
            and abs(a["ball_float_mm"] - b["ball_float_mm"]) < 2.0
            and a["completed"] == b["completed"]
        )

    print(
        json.dumps(
            {
                "benchmark": "skim_rollout_30_balls",
                "scenes": rows,
                "realtime_factor_min": min(fast),
                "synth_physics_realtime_factor_min": min(peer),
                "speedup_vs_synth_physics": round(float(np.mean(fast) / np.mean(peer)), 2),
                "target": 20.0,
                "physics_holds": all(holds(row) for row in rows),
                "ok": min(fast) >= 20.0 and all(holds(row) for row in rows),
            },
            indent=1,
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
