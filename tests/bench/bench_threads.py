"""Benchmark: ``lfd fit`` from a plain shell against the Makefile's thread settings.

The CLI sets one BLAS/OpenMP thread before numpy loads (``lfdpipe/_threads.py``), so a
user's shell, which sets no ``OMP_NUM_THREADS``, should be as fast as ``make`` (which
sets both variables to 1). The peer measured in the same run is the libraries' own
default (the variables set to the number of cores, what a plain shell got before).
Each case fits a fresh copy of the same segmented tunnel run in a subprocess.
Target: plain shell / make at most 1.2.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from lfdpipe.stages.extract import extract
from lfdpipe.stages.ingest import ingest
from lfdpipe.stages.segment import segment
from lfdpipe.tasks import load_config

ROOT = Path(__file__).resolve().parents[2]
CFG = ROOT / "configs" / "tunnel.toml"
VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _fit_seconds(segmented: Path, scratch: Path, env: dict[str, str]) -> float:
    run = scratch / "run"
    shutil.rmtree(run, ignore_errors=True)
    shutil.copytree(segmented, run, symlinks=True)
    t = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "lfdpipe", "fit", str(CFG), "--run-dir", str(run)],
        env=env, check=True, capture_output=True, timeout=900,
    )  # fmt: skip
    return time.perf_counter() - t


def main() -> int:
    base = {k: v for k, v in os.environ.items() if k not in VARS}
    cases = {
        "plain_shell": base,
        "make": base | dict.fromkeys(VARS, "1"),
        "library_default": base | dict.fromkeys(VARS, str(os.cpu_count() or 1)),
    }
    with tempfile.TemporaryDirectory() as tmp:
        seg = Path(tmp) / "segmented"
        cfg = load_config(CFG)
        ingest(cfg, seg)
        extract(cfg, seg)
        segment(cfg, seg)
        wall = {name: round(_fit_seconds(seg, Path(tmp), env), 2) for name, env in cases.items()}
    ratio = wall["plain_shell"] / wall["make"]
    print(
        json.dumps(
            {
                "benchmark": "threads_lfd_fit",
                "wall_s": wall,
                "plain_shell_over_make": round(ratio, 2),
                "library_default_over_make": round(wall["library_default"] / wall["make"], 2),
                "target": 1.2,
                "ok": ratio <= 1.2,
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
