"""``lfd synth``: simulated teleoperation that writes raw logs like a real robot would.

Each demonstration is one MCAP file, written to a temporary name and renamed, so an
interrupted run never leaves a half-written log. Demonstrations run in parallel
processes; each one is seeded on its own, so the output does not depend on the order
or the number of workers. ``<out>/README.md`` records how the files were made.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lfdpipe.config import Config
from lfdpipe.errors import InputError

__all__ = ["SynthJob", "SynthResult", "plan_jobs", "run_job", "synth", "BATCHES"]

BATCHES = ("initial", "update")


@dataclass(frozen=True)
class SynthJob:
    """One demonstration to record."""

    task: str
    batch: str
    index: int
    seed: int
    path: Path


@dataclass(frozen=True)
class SynthResult:
    """What one recorded demonstration holds."""

    job: SynthJob
    duration_s: float
    messages: dict[str, int]
    collisions: int
    size_bytes: int
    sha256: str
    detail: dict[str, Any]


def plan_jobs(cfg: Config, out: Path) -> list[SynthJob]:
    """List the demonstrations of both batches, with their seeds and file names."""
    stem = "loop" if cfg.task == "tunnel" else "demo"
    jobs = []
    for batch, n, seed0 in (
        ("initial", cfg.synth.demos, cfg.synth.seed),
        ("update", cfg.synth.update_demos, cfg.synth.update_seed),
    ):
        for i in range(n):
            path = out / batch / f"{stem}_{i:03d}.mcap"
            jobs.append(SynthJob(cfg.task, batch, i, seed0 + i, path))
    return jobs


def run_job(cfg: Config, job: SynthJob) -> SynthResult:
    """Record one demonstration to ``job.path`` (atomically)."""
    tmp = job.path.with_name(f".{job.path.name}.tmp{os.getpid()}")
    job.path.parent.mkdir(parents=True, exist_ok=True)
    try:
        detail: dict[str, Any]
        if cfg.task == "tunnel":
            from lfdpipe.sim.teleop_tunnel import record_tunnel_demo

            st = record_tunnel_demo(cfg.scene, cfg.operator, job.seed, tmp, loop_index=job.index)
            detail = {"actions": st.actions, "min_clearance_m": round(st.min_clearance_m, 4)}
            duration, messages, collisions = st.duration_s, st.messages, st.collisions
        else:
            from lfdpipe.sim.teleop_skim import record_skim_demo

            sk = record_skim_demo(cfg.scene, cfg.operator, job.seed, tmp)
            detail = {
                "subtask_s": {k: round(v, 3) for k, v in sk.subtask_s.items()},
                "min_clearance_m": round(sk.min_clearance_m, 4),
                "balls_in_bucket": sk.balls_in_bucket,
            }
            duration, messages, collisions = sk.duration_s, sk.messages, sk.collisions
        os.replace(tmp, job.path)
    finally:
        tmp.unlink(missing_ok=True)
    data = job.path.read_bytes()
    return SynthResult(
        job=job,
        duration_s=round(duration, 3),
        messages=dict(sorted(messages.items())),
        collisions=collisions,
        size_bytes=len(data),
        sha256=hashlib.sha256(data).hexdigest(),
        detail=detail,
    )


def _run_packed(args: tuple[Config, SynthJob]) -> SynthResult:
    return run_job(*args)


def synth(
    cfg: Config,
    out: Path,
    workers: int = 2,
    on_done: Callable[[SynthResult], None] | None = None,
) -> list[SynthResult]:
    """Record every demonstration of the config into ``out`` and write its README.

    Raises
    ------
    InputError
        When ``out`` exists and is not a folder.
    """
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: --out must be a folder")
    jobs = plan_jobs(cfg, out)
    results: list[SynthResult] = []
    if workers <= 1 or len(jobs) == 1:
        for job in jobs:
            results.append(run_job(cfg, job))
            if on_done:
                on_done(results[-1])
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for res in pool.map(_run_packed, [(cfg, j) for j in jobs]):
                results.append(res)
                if on_done:
                    on_done(res)
    _write_readme(cfg, out, results)
    return results


_TOPICS = {
    "tunnel": [
        ("/RosAria/sonar", "sensor_msgs/msg/PointCloud", "10 Hz", "sonar ring echoes, robot frame"),
        ("/RosAria/pose", "nav_msgs/msg/Odometry", "10 Hz", "wheel odometry (drifts)"),
        ("/RosAria/cmd_vel", "geometry_msgs/msg/Twist", "10 Hz", "the operator's commands"),
        ("/tf", "tf2_msgs/msg/TFMessage", "10 Hz", "odom -> base_link"),
        ("/teleop/annotation", "std_msgs/msg/String", "2 Hz + changes", "ground truth (JSON)"),
    ],
    "skim": [
        ("/ee_pose", "geometry_msgs/msg/PoseStamped", "100 Hz", "tool centre point, world"),
        ("/joint_states", "sensor_msgs/msg/JointState", "25 Hz", "iiwa joints"),
        ("/tf_static", "tf2_msgs/msg/TFMessage", "once, latched", "TP1, TP2, TP3"),
        ("/teleop/annotation", "std_msgs/msg/String", "1 Hz + changes", "ground truth (JSON)"),
    ],
}


def _rel(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _write_readme(cfg: Config, out: Path, results: list[SynthResult]) -> None:
    """Describe the dataset: how it was made, topics, rates, counts (deterministic)."""
    cfg_name, out_name = _rel(cfg.source), _rel(out)
    lines = [
        f"# Sample dataset: {cfg.task}",
        "",
        "Simulated teleoperation recorded by `lfd synth` in the PyBullet scene of "
        f"`{cfg_name}`, written as real robots write it: MCAP, ROS 2 profile, CDR "
        "messages with their `ros2msg` schemas embedded (from the rosbags type store, "
        "ROS 2 Humble definitions).",
        "",
        "Regenerate byte-for-byte with `make datasets`, or:",
        "",
        "```sh",
        f"lfd synth {cfg_name} --out {out_name}",
        "```",
        "",
        f"Seeds: initial batch from {cfg.synth.seed}, update batch from "
        f"{cfg.synth.update_seed}; demonstration i of a batch uses seed + i. The "
        "update batch is kept apart for incremental updates (`lfd fit --update`).",
        "",
        "`/teleop/annotation` is ground truth for scoring only: no stage learns from it.",
        "",
        "| topic | type | rate | content |",
        "|---|---|---|---|",
    ]
    lines += [f"| `{t}` | `{ty}` | {r} | {c} |" for t, ty, r, c in _TOPICS[cfg.task]]
    lines += [
        "",
        "| file | seed | duration (s) | messages | size (bytes) | sha256 |",
        "|---|---|---|---|---|---|",
    ]
    total = 0
    for r in results:
        rel = r.job.path.relative_to(out)
        n = sum(r.messages.values())
        total += r.size_bytes
        lines.append(
            f"| `{rel}` | {r.job.seed} | {r.duration_s:.1f} | {n} | {r.size_bytes} | "
            f"`{r.sha256[:16]}` |"
        )
    lines += ["", f"Total: {len(results)} files, {total} bytes.", ""]
    (out / "README.md").write_text("\n".join(lines), encoding="utf-8")


def skim_fixed_bucket_demos(
    cfg: Config, out: Path, n: int, seed: int, workers: int = 2, layout: bool = False
) -> list[Path]:
    """Record ``n`` skim demonstrations whose bucket never moves (``lfd improve``'s start).

    The frames TP1 and TP2 vary as usual; TP3 stays at its nominal position. With
    ``layout`` every frame stays put, yaw included: one fixed cell. The same seeds and
    dross as ``lfd synth`` (``synth.seed + i``), in parallel. Returns the log paths.
    """
    from dataclasses import replace

    scene = replace(cfg.scene, bucket_jitter_m=(0.0, 0.0, 0.0))
    if layout:
        scene = replace(scene, frame_jitter_m=(0.0, 0.0, 0.0), frame_yaw_jitter_deg=0.0)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"demo_{i:03d}.mcap" for i in range(n)]
    with ProcessPoolExecutor(max_workers=max(1, min(workers, n))) as pool:
        list(
            pool.map(
                _record_skim, [(scene, cfg.operator, seed + i, p) for i, p in enumerate(paths)]
            )
        )
    return paths


def _record_skim(job: tuple[Any, Any, int, Path]) -> None:
    from lfdpipe.sim.teleop_skim import record_skim_demo

    scene, op, seed, path = job
    tmp = path.with_name(f".{path.name}.tmp")
    record_skim_demo(scene, op, seed, tmp)
    tmp.replace(path)
