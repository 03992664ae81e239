"""Tunnel reproduction: the learned sonar policy in closed loop, scored like the paper.

Scenes: one training scene per demonstration (the configured tunnel, its own sensor
noise and start heading) and ``generalisation_scenes`` unseen tunnels of the same route
shape with the main drift, the branch and the width drawn from the configured ranges.
Each is driven by the fitted model (:mod:`lfdpipe.tasks.tunnel.drive`) and, with
``ablation``, by the model fitted on the same data without the flag (the paper's Fig. 2
vs Fig. 3 argument, run instead of plotted); those records carry ``"ablation":
"no_flag"``. The demonstrations themselves are the manual baseline, scored by the same
code from their logged odometry and segmented commands.

Route success (:func:`judge_route`): the executed actions - the executed commands cut by
the same segmenter as the demonstrations (``lfd segment``) - equal the demonstrated
route, no collision stop, no timeout, the stop made within ``stop_zone_m`` of the muck
pile and the run ended within ``home_tolerance_m`` of the start. Also scored: time,
the mean distance to the route's centre line and (training scenes) to the demonstrated
paths, and the stop gap.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple, cast

import numpy as np
import pandas as pd

from lfdpipe.executor import map_ordered
from lfdpipe.io.path_mcap import write_path_mcap
from lfdpipe.io.rollouts import EPOCH_NS, EVENT_COLUMNS, write_tables
from lfdpipe.report.scenarios import ScenarioRecord, first_deviation, summarise
from lfdpipe.segment.rules import segment_commands
from lfdpipe.sim._bullet import bullet_client
from lfdpipe.sim.tunnel import TunnelWorld
from lfdpipe.sim.world2d import path_distance
from lfdpipe.tasks.base import ReproduceContext
from lfdpipe.tasks.tunnel.config import TunnelConfig, TunnelScene
from lfdpipe.tasks.tunnel.drive import DriveResult, RunSettings, TunnelPolicy, drive
from lfdpipe.tasks.tunnel.variants import variant

__all__ = [
    "reproduce_tunnel",
    "judge_route",
    "executed_actions",
    "path_distance",
    "centreline",
    "stop_gap",
    "tunnel_scenes",
    "TunnelRun",
    "TunnelScenario",
    "start_pose",
    "judge_run",
]


def executed_actions(
    t_s: np.ndarray, lsp: np.ndarray, asp: np.ndarray, cfg: TunnelConfig
) -> list[str]:
    """Return the action names of an executed command stream, cut like the demonstrations."""
    s = cfg.segment
    segs = segment_commands(t_s, lsp, asp, s.lsp_mps, s.asp_dps, s.min_segment_s, s.uturn_deg)
    return [g.label for g in segs]


def judge_route(
    actions: list[str],
    expected: list[str],
    ended: str,
    stop_gap_m: float | None,
    home_error_m: float,
    stop_zone_m: float,
    home_tolerance_m: float,
) -> tuple[bool, str | None]:
    """Route success and, when it failed, the first reason (``None`` on success).

    ``ended`` is how the run ended: ``done``, ``collision`` or ``timeout``.
    """
    if ended == "collision":
        return False, "collision"
    if ended == "timeout":
        return False, "timeout"
    deviation = first_deviation(actions, expected)
    if deviation is not None:
        return False, deviation
    if stop_gap_m is None:
        return False, "no stop before the muck pile"
    if stop_gap_m > stop_zone_m:
        return False, f"stopped {stop_gap_m:.2f} m from the muck pile (zone {stop_zone_m} m)"
    if home_error_m > home_tolerance_m:
        return False, f"ended {home_error_m:.2f} m from the start (tolerance {home_tolerance_m} m)"
    return True, None


def centreline(scene: TunnelScene) -> np.ndarray:
    """Return the route's centre line: start wall -> junction centre -> muck-pile face."""
    return np.array(
        [[0.0, 0.0], [scene.main_length_m, 0.0], [scene.main_length_m, scene.branch_length_m]]
    )


def stop_gap(
    x: np.ndarray, y: np.ndarray, lsp: np.ndarray, scene: TunnelScene, half_len: float
) -> float | None:
    """Distance from the robot's front to the muck-pile face where it stood still in the branch."""
    still = (np.abs(lsp) < 1e-6) & (y > scene.branch_length_m / 2)
    if not still.any():
        return None
    return round(float(scene.branch_length_m - (y[still].max() + half_len)), 4)


def start_pose(
    scene: TunnelScene, rng: np.random.Generator, cfg: TunnelConfig
) -> tuple[float, float, float]:
    """Return a scene's start pose, the operator's start heading error drawn from ``rng``."""
    yaw = math.radians(float(rng.normal(0.0, cfg.operator.start_heading_error_deg)))
    return (scene.start_offset_m, 0.0, yaw)


def judge_run(
    rows: dict[str, list[Any]],
    ended: str,
    scene: TunnelScene,
    route: list[str],
    start: tuple[float, float, float],
    cfg: TunnelConfig,
) -> tuple[list[str], float | None, float, bool, str | None]:
    """Score a closed-loop run's rows: (actions, stop gap, home error, success, failure)."""
    rep = cfg.reproduce
    x, y = np.asarray(rows["x"]), np.asarray(rows["y"])
    lsp = np.asarray(rows["lsp_cmd"])
    # the route starts with the first decision (the window fills while standing)
    go = np.asarray(rows["action"], dtype=object) != ""
    acts = executed_actions(
        np.asarray(rows["t_s"])[go], lsp[go], np.asarray(rows["asp_cmd"])[go], cfg
    )
    gap = stop_gap(x, y, lsp, scene, cfg.scene.robot_size_m[0] / 2)
    home = float(np.hypot(x[-1] - start[0], y[-1] - start[1]))
    ok, why = judge_route(acts, route, ended, gap, home, rep.stop_zone_m, rep.home_tolerance_m)
    return acts, gap, home, ok, why


class TunnelRun(NamedTuple):
    """One scene to drive: its name, kind, the tunnel, and the seed of its noise."""

    name: str
    kind: str
    tunnel: TunnelScene
    seed: int


class TunnelScenario(ScenarioRecord, total=False):
    """A tunnel scenario record: the common keys and the route's judgement."""

    failure: str | None
    ended: str
    actions: list[str]
    expected_actions: list[str]
    stop_gap_m: float | None
    home_error_m: float
    centreline_error_m: float
    scene: dict[str, float]
    path_error_m: float
    episode_index: int


def tunnel_scenes(cfg: TunnelConfig, n_train: int) -> list[TunnelRun]:
    """Return the training scenes and the unseen tunnels, in order."""
    rep = cfg.reproduce
    out = [TunnelRun(f"training_{i:02d}", "training", cfg.scene, 1000 + i) for i in range(n_train)]
    for k in range(rep.generalisation_scenes):
        g = np.random.default_rng(rep.generalisation_seed + k)
        sc = replace(
            cfg.scene,
            main_length_m=round(float(g.uniform(*rep.main_length_range_m)), 2),
            branch_length_m=round(float(g.uniform(*rep.branch_length_range_m)), 2),
            width_m=round(float(g.uniform(*rep.width_range_m)), 2),
        )
        out.append(TunnelRun(f"generalisation_{k:02d}", "generalisation", sc, 2000 + k))
    return out


@dataclass
class _Runs:
    """What driving the scenes produced: records, rollout tables, events, time spent."""

    records: list[TunnelScenario] = field(default_factory=list)
    rows: list[pd.DataFrame] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)
    sim_s: float = 0.0
    wall_s: float = 0.0


def _record(
    sname: str, kind: str, abl: str, scene: TunnelScene, res: DriveResult,
    judged: tuple[list[str], float | None, float, bool, str | None], route: list[str],
    demo_paths: list[np.ndarray],
) -> TunnelScenario:  # fmt: skip
    """Return one autonomous run's scenario record."""
    acts, gap, home, ok, why = judged
    xy = np.column_stack([res.rows["x"], res.rows["y"]])
    # a literal, so that ``ablation`` stays the fourth key of metrics.json
    rec = cast(
        TunnelScenario,
        {
            "name": sname,
            "kind": kind,
            "mode": "autonomous",
            **({"ablation": abl} if abl else {}),
            "success": ok,
            "failure": why,
            "ended": res.ended,
            "collisions": int(res.collided),
            "deviation_warnings": 0,
            "time_s": {"total": res.duration_s},
            "actions": acts,
            "expected_actions": route,
            "stop_gap_m": gap,
            "home_error_m": round(home, 4),
            "centreline_error_m": round(float(path_distance(xy, centreline(scene)).mean()), 4),
            "scene": {
                "main_length_m": scene.main_length_m,
                "branch_length_m": scene.branch_length_m,
                "width_m": scene.width_m,
            },
        },
    )
    if kind == "training":
        d = np.array([path_distance(xy, p) for p in demo_paths]).min(axis=0)
        rec["path_error_m"] = round(float(d.mean()), 4)
    return rec


def _drive_scenes(cfg: TunnelConfig, ctx: ReproduceContext, route: list[str], out: _Runs) -> None:
    """Drive every scene with the model, the no-flag model (``ablation``) and ``variants``.

    The comparisons (the no-flag model, the variants) drive the first
    ``comparison_scenes`` scenes of each kind only, when that is set.
    """
    rep, arrays, meta, feats = cfg.reproduce, ctx.arrays, ctx.meta, ctx.features
    n_train = rep.training_scenes or feats["episode_index"].nunique()
    demo_paths = [
        g[["odom_x", "odom_y"]].to_numpy(dtype=np.float64)
        for _, g in feats.groupby("episode_index", sort=True)
    ]
    longest = float(feats.groupby("episode_index")["timestamp"].max().max())
    shipped = TunnelPolicy.from_model(arrays, meta)
    policies = [("", shipped, rep)]
    if rep.ablation and "no_flag.weights" in arrays:
        policies.append(("no_flag", TunnelPolicy.from_model(arrays, meta, "no_flag"), rep))
    policies += [(v, *variant(v, shipped, rep)) for v in rep.variants]
    end_flag = int(meta["route_end_flag"])
    scenes = tunnel_scenes(cfg, n_train)
    # the k-th scene of its kind (training, generalisation): the comparisons drive the first
    rank = [sum(o.kind == sc.kind for o in scenes[:i]) for i, sc in enumerate(scenes)]
    jobs = [
        _SceneRun(cfg, sname, kind, scene, seed, abl, policy, settings, route, end_flag,
                  settings.max_duration_factor * longest, ctx.gui)
        for (sname, kind, scene, seed), k in zip(scenes, rank, strict=True)
        for abl, policy, settings in policies
        if not abl or not rep.comparison_scenes or k < rep.comparison_scenes
    ]  # fmt: skip
    for job, (res, wall) in zip(
        jobs, map_ordered(_drive_one, jobs, cfg.executor, "runs"), strict=True
    ):
        sname, abl, scene = job.name, job.ablation, job.scene
        out.wall_s += wall
        out.sim_s += res.duration_s
        judged = judge_run(res.rows, res.ended, scene, route, job.start, cfg)
        out.records.append(_record(sname, job.kind, abl, scene, res, judged, route, demo_paths))
        mode = "autonomous" + (f"_{abl}" if abl else "")
        df = pd.DataFrame(res.rows)
        df.insert(0, "scenario", sname)
        df.insert(1, "mode", mode)
        out.rows.append(df)
        out.events += [
            {"scenario": sname, "mode": mode, "ablation": abl, "mahalanobis": math.nan, **e}
            for e in res.events
        ]


@dataclass(frozen=True)
class _SceneRun:
    """One closed-loop drive: a scene, a policy, its settings (pickled to a worker)."""

    cfg: TunnelConfig
    name: str
    kind: str
    scene: Any
    seed: int
    ablation: str
    policy: TunnelPolicy
    settings: Any
    route: list[str]
    end_flag: int
    max_duration_s: float
    gui: bool

    @property
    def start(self) -> Any:
        """The start pose this run's seed draws (the same in the worker and here)."""
        return start_pose(self.scene, np.random.default_rng(self.seed), self.cfg)


def _drive_one(job: _SceneRun) -> tuple[Any, float]:
    """Drive one scene with one policy; return the result and the wall time it took."""
    rng = np.random.default_rng(job.seed)
    start = start_pose(job.scene, rng, job.cfg)
    t0 = time.perf_counter()
    with bullet_client(job.gui) as cid:
        world = TunnelWorld(cid, job.scene)
        run_as = RunSettings(
            job.route[-1], job.end_flag, job.max_duration_s, start,
            job.cfg.operator.wheel_slip, job.gui,
        )  # fmt: skip
        res = drive(world, job.policy, job.cfg.extract, job.settings, run_as, rng)
    return res, time.perf_counter() - t0


def _manual(cfg: TunnelConfig, feats: pd.DataFrame, route: list[str], out: _Runs) -> None:
    """Score the manual baseline: the demonstrations, by the same code."""
    rep, scene = cfg.reproduce, cfg.scene
    half_len = scene.robot_size_m[0] / 2
    with bullet_client() as cid:
        world = TunnelWorld(cid, scene)
        for i, (_, g) in enumerate(feats.groupby("episode_index", sort=True)):
            xy = g[["odom_x", "odom_y"]].to_numpy(dtype=np.float64)
            yaw = g["odom_yaw"].to_numpy(dtype=np.float64)
            lab = g["segment"].to_numpy(dtype=object)
            keep = np.r_[True, lab[1:] != lab[:-1]]
            acts = [str(a) for a in lab[keep]]
            hits = sum(
                world.in_collision(float(a), float(b), float(c))
                for (a, b), c in zip(xy, yaw, strict=True)
            )
            gap = stop_gap(xy[:, 0], xy[:, 1], g["lsp"].to_numpy(), scene, half_len)
            home = float(np.hypot(xy[-1, 0] - scene.start_offset_m, xy[-1, 1]))
            dur = float(g["timestamp"].max() - g["timestamp"].min())
            ok, why = judge_route(
                acts, route, "done", gap, home, rep.stop_zone_m, rep.home_tolerance_m
            )
            out.records.append(
                {
                    "name": f"training_{i:02d}",
                    "kind": "training",
                    "mode": "manual",
                    "episode_index": int(g["episode_index"].iloc[0]),
                    "success": ok and hits == 0,
                    "failure": why if hits == 0 else "collision",
                    "ended": "done",
                    "collisions": int(hits > 0),
                    "deviation_warnings": 0,
                    "time_s": {"total": round(dur, 3)},
                    "actions": acts,
                    "expected_actions": route,
                    "stop_gap_m": gap,
                    "home_error_m": round(home, 4),
                    "centreline_error_m": round(
                        float(path_distance(xy, centreline(scene)).mean()), 4
                    ),
                }
            )
            out.rows.append(_demo_rows(f"training_{i:02d}", g, xy, yaw, lab))


def _demo_rows(
    name: str, g: pd.DataFrame, xy: np.ndarray, yaw: np.ndarray, lab: np.ndarray
) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "scenario": name,
            "mode": "manual",
            "t_s": g["timestamp"].to_numpy() - float(g["timestamp"].min()),
            "x": xy[:, 0],
            "y": xy[:, 1],
            "yaw": yaw,
            "lsp_cmd": g["lsp"].to_numpy(),
            "asp_cmd": g["asp"].to_numpy(),
            "action": lab.astype(str),
            "flag": g["flag"].to_numpy(),
            "fd": g["fd"].to_numpy(),
            "ld": g["ld"].to_numpy(),
            "rd": g["rd"].to_numpy(),
        }
    )


def reproduce_tunnel(
    cfg: TunnelConfig, ctx: ReproduceContext
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Drive and score every scene; write the tables into ``ctx.out``.

    Returns ``metrics.json`` and the extra manifest fields (the real-time factor).
    """
    route = list(ctx.meta["route"])
    runs = _Runs()
    _drive_scenes(cfg, ctx, route, runs)
    _manual(cfg, ctx.features, route, runs)
    metrics = {
        "task": cfg.task,
        "model": {"name": ctx.model_name, "version": ctx.meta["version"]},
        "route": route,
        "scenarios": runs.records,
        "summary": _summary(runs.records),
    }
    all_rows = pd.concat(runs.rows, ignore_index=True)
    write_tables(ctx.out, all_rows, pd.DataFrame(runs.events, columns=EVENT_COLUMNS), metrics)
    write_path_mcap(ctx.out / "repro.mcap", all_rows, EPOCH_NS)
    speed = runs.sim_s / runs.wall_s if runs.wall_s > 0 else math.nan
    return metrics, {"model": metrics["model"], "realtime_factor": round(speed, 1)}


def _summary(records: list[TunnelScenario]) -> dict[str, Any]:
    return summarise(records, _means)


def _means(rs: list[TunnelScenario]) -> dict[str, Any]:
    """Time, distance to the centre line and the demonstrations, and how runs failed."""
    pe = [r["path_error_m"] for r in rs if r.get("path_error_m") is not None]
    return {
        "time_s_mean": round(float(np.mean([r["time_s"]["total"] for r in rs])), 2),
        "centreline_error_m_mean": round(float(np.mean([r["centreline_error_m"] for r in rs])), 4),
        **({"path_error_m_mean": round(float(np.mean(pe)), 4)} if pe else {}),
        "failures": sorted({r["failure"] for r in rs if r["failure"]}),
        # where failed runs first left the route (a timeout's failure hides it)
        "deviations": sorted(
            {
                d
                for r in rs
                if not r["success"] and (d := first_deviation(r["actions"], r["expected_actions"]))
            }
        ),
    }
