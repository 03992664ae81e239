"""``lfd synth``: simulated teleoperation that writes raw logs like a real robot would.

Each demonstration is one MCAP file, written to a temporary name and renamed, so an
interrupted run never leaves a half-written log. Demonstrations run in parallel
processes; each one is seeded on its own, so the output does not depend on the order
or the number of workers. ``<out>/README.md`` records how the files were made.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable, Mapping
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from lfdpipe._procs import die_with_parent
from lfdpipe.config import Config
from lfdpipe.errors import InputError
from lfdpipe.tasks import get_task

__all__ = ["SynthJob", "SynthResult", "plan_jobs", "run_job", "synth"]


@dataclass(frozen=True)
class SynthJob:
    """One demonstration to record; ``cfg``: its batch's own config (None: the run's)."""

    task: str
    batch: str
    index: int
    seed: int
    path: Path
    cfg: Config | None = None


@dataclass(frozen=True)
class SynthResult:
    """What one recorded demonstration holds."""

    job: SynthJob
    duration_s: float
    messages: dict[str, int]
    collisions: int
    size_bytes: int
    sha256: str
    detail: Mapping[str, object]


def plan_jobs(cfg: Config, out: Path, batches: tuple[str, ...] | None = None) -> list[SynthJob]:
    """List the demonstrations of every batch the task records (or of ``batches`` only).

    Each with its seed and file name, ``<out>/<batch>/<stem>_NNN.mcap``.
    """
    task = get_task(cfg.task)
    jobs = []
    for b in task.synth_batches(cfg):
        if batches is not None and b.name not in batches:
            continue
        own = None if b.cfg is cfg else b.cfg
        for i in range(b.demos):
            path = out / b.name / f"{cfg.synth.stem or task.synth_stem}_{i:03d}.mcap"
            jobs.append(SynthJob(cfg.task, b.name, i, b.seed + i, path, own))
    return jobs


def run_job(cfg: Config, job: SynthJob) -> SynthResult:
    """Record one demonstration to ``job.path`` (atomically)."""
    tmp = job.path.with_name(f".{job.path.name}.tmp{os.getpid()}")
    job.path.parent.mkdir(parents=True, exist_ok=True)
    try:
        rec = get_task(cfg.task).record(job.cfg or cfg, job.seed, job.index, tmp)
        os.replace(tmp, job.path)
    finally:
        tmp.unlink(missing_ok=True)
    data = job.path.read_bytes()
    return SynthResult(
        job=job,
        duration_s=round(rec.duration_s, 3),
        messages=dict(sorted(rec.messages.items())),
        collisions=rec.collisions,
        size_bytes=len(data),
        sha256=hashlib.sha256(data).hexdigest(),
        detail=rec.detail,
    )


def _run_packed(args: tuple[Config, SynthJob]) -> SynthResult:
    return run_job(*args)


def synth(
    cfg: Config,
    out: Path,
    workers: int = 2,
    on_done: Callable[[SynthResult], None] | None = None,
    options: list[str] | None = None,
    batches: tuple[str, ...] | None = None,
) -> list[SynthResult]:
    """Record every demonstration of the config into ``out`` and write its README.

    ``options`` are the command-line options that changed the config (``--demos 2``);
    the README's command repeats them, so it reproduces the data. ``batches``: only
    these folders (None: every batch the task records).

    Raises
    ------
    InputError
        When ``out`` exists and is not a folder.
    """
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: --out must be a folder")
    jobs = plan_jobs(cfg, out, batches)
    results: list[SynthResult] = []
    if workers <= 1 or len(jobs) == 1:
        for job in jobs:
            results.append(run_job(cfg, job))
            if on_done:
                on_done(results[-1])
    else:
        with ProcessPoolExecutor(max_workers=workers, initializer=die_with_parent) as pool:
            for res in pool.map(_run_packed, [(cfg, j) for j in jobs]):
                results.append(res)
                if on_done:
                    on_done(res)
    _write_readme(cfg, out, results, options or [])
    return results


def _rel(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _seeds_line(cfg: Config, results: list[SynthResult]) -> str:
    """Say where each batch's seeds start, and what the batches beyond the two are for."""
    text = (
        f"Seeds: initial batch from {cfg.synth.seed}, update batch from "
        f"{cfg.synth.update_seed}; demonstration i of a batch uses seed + i. The "
        "update batch is kept apart for incremental updates (`lfd fit --update`)."
    )
    written = {r.job.batch for r in results}
    for b in get_task(cfg.task).synth_batches(cfg):
        if b.name not in ("initial", "update") and b.name in written:
            text += f" The {b.name} batch (seeds from {b.seed}): {b.note}"
    return text


def _write_readme(cfg: Config, out: Path, results: list[SynthResult], options: list[str]) -> None:
    """Describe the dataset: how it was made, topics, rates, counts (deterministic)."""
    cfg_name, out_name = _rel(cfg.source), _rel(out)
    lines = [
        f"# Sample dataset: {cfg.source.stem}",
        "",
        "Simulated teleoperation recorded by `lfd synth` in the "
        f"{get_task(cfg.task).synth_world_of(cfg)} of "
        f"`{cfg_name}`, written as real robots write it: MCAP, ROS 2 profile, CDR "
        "messages with their `ros2msg` schemas embedded (from the rosbags type store, "
        "ROS 2 Humble definitions).",
        "",
        "Regenerate byte-for-byte with `make datasets`, or:",
        "",
        "```sh",
        " ".join(["lfd synth", cfg_name, "--out", out_name, *options]),
        "```",
        "",
        _seeds_line(cfg, results),
        "",
        "`/teleop/annotation` is ground truth for scoring only: no stage learns from it.",
        "",
        "| topic | type | rate | content |",
        "|---|---|---|---|",
    ]
    rows = get_task(cfg.task).synth_topic_rows(cfg)
    lines += [f"| `{t}` | `{ty}` | {r} | {c} |" for t, ty, r, c in rows]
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
