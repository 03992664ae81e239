"""Skim demonstrations recorded in parallel: the fixed-bucket weak start of ``lfd improve``."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import TypeVar

from lfdpipe._procs import die_with_parent
from lfdpipe.sim.teleop_skim import record_skim_demo
from lfdpipe.tasks.skim.config import SkimConfig, SkimOperator, SkimScene

__all__ = ["skim_fixed_bucket_demos", "fixed_bucket_scene"]

S = TypeVar("S", bound=SkimScene)


def fixed_bucket_scene(scene: S, layout: bool = False) -> S:
    """Return ``scene`` with the bucket (TP3) never moved; ``layout``: no frame moves at all."""
    out = replace(scene, bucket_jitter_m=(0.0, 0.0, 0.0))
    if layout:
        out = replace(out, frame_jitter_m=(0.0, 0.0, 0.0), frame_yaw_jitter_deg=0.0)
    return out


def skim_fixed_bucket_demos(
    cfg: SkimConfig, out: Path, n: int, seed: int, workers: int = 2, layout: bool = False
) -> list[Path]:
    """Record ``n`` skim demonstrations whose bucket never moves (``lfd improve``'s start).

    The frames TP1 and TP2 vary as usual; TP3 stays at its nominal position. With
    ``layout`` every frame stays put, yaw included: one fixed cell. The same seeds and
    dross as ``lfd synth`` (``synth.seed + i``), in parallel. Returns the log paths.
    """
    scene = fixed_bucket_scene(cfg.scene, layout)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"demo_{i:03d}.mcap" for i in range(n)]
    with ProcessPoolExecutor(
        max_workers=max(1, min(workers, n)), initializer=die_with_parent
    ) as pool:
        list(
            pool.map(
                _record_skim, [(scene, cfg.operator, seed + i, p) for i, p in enumerate(paths)]
            )
        )
    return paths


def _record_skim(job: tuple[SkimScene, SkimOperator, int, Path]) -> None:
    scene, op, seed, path = job
    tmp = path.with_name(f".{path.name}.tmp")
    record_skim_demo(scene, op, seed, tmp)
    tmp.replace(path)
