"""Benchmark: ingest + extract over a fleet of episodes, local pool against Dask.

A fleet of ``--episodes`` tunnel logs (the 10 sample logs, linked again and again under
new names: the same bytes, each one episode) goes through ingest and extract with the
local process pool and with a Dask ``LocalCluster``, each with 1 and 2 workers, at two
fleet sizes so the table shows how cost grows with episodes. Measured: wall time, peak
memory of the whole process tree (the lfd process and its workers, sampled every 50 ms),
and throughput in episodes and MB of log per second. Ratios are against the local pool
with one worker in the same run. Each configuration runs in a fresh process.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "configs" / "tunnel.toml"
RUNS = (("local", 1), ("local", 2), ("dask", 1), ("dask", 2))


def _fleet(folder: Path, n: int) -> int:
    """Link ``n`` episodes into ``folder``; return their total size in bytes."""
    logs = sorted((ROOT / "datasets" / "tunnel" / "initial").glob("*.mcap"))
    logs += sorted((ROOT / "datasets" / "tunnel" / "update").glob("*.mcap"))
    folder.mkdir(parents=True)
    size = 0
    for i in range(n):
        src = logs[i % len(logs)]
        (folder / f"ep_{i:05d}.mcap").symlink_to(src)
        size += src.stat().st_size
    return size


def _tree_rss(pid: int) -> int:
    import psutil

    try:
        p = psutil.Process(pid)
        procs = [p, *p.children(recursive=True)]
    except psutil.NoSuchProcess:
        return 0
    total = 0
    for q in procs:
        with contextlib.suppress(psutil.NoSuchProcess):
            total += q.memory_info().rss
    return total


def _one(kind: str, workers: int, logs: Path, run: Path) -> dict[str, float]:
    """Run ingest + extract in a child process; return its wall time and peak tree RSS."""
    sets = [f'executor.kind="{kind}"', f"executor.workers={workers}", f"ingest.workers={workers}"]
    code = (
        "import sys; from pathlib import Path; from lfdpipe.tasks import load_config;"
        "from lfdpipe.stages.ingest import ingest; from lfdpipe.stages.extract import extract;"
        "cfg = load_config(sys.argv[1], sys.argv[4:]);"
        "ingest(cfg, Path(sys.argv[3]), Path(sys.argv[2])); extract(cfg, Path(sys.argv[3]))"
    )
    cmd = [sys.executable, "-c", code, str(CONFIG), str(logs), str(run), *sets]
    t = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    peak = 0
    done = threading.Event()

    def watch() -> None:
        nonlocal peak
        while not done.is_set():
            peak = max(peak, _tree_rss(proc.pid))
            time.sleep(0.05)

    th = threading.Thread(target=watch, daemon=True)
    th.start()
    _, err = proc.communicate()
    wall = time.perf_counter() - t
    done.set()
    th.join()
    if proc.returncode != 0:
        raise SystemExit(f"{kind} x{workers} failed: {err.decode()[-2000:]}")
    return {"wall_s": round(wall, 2), "peak_rss_mb": round(peak / 2**20, 1)}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, nargs="+", default=[50, 200])
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.episodes:
            logs = Path(tmp) / f"fleet_{n}"
            size = _fleet(logs, n)
            base = None
            for kind, workers in RUNS:
                r = _one(kind, workers, logs, Path(tmp) / f"run_{n}_{kind}_{workers}")
                base = base or r["wall_s"]
                rows.append({
                    "episodes": n, "log_mb": round(size / 2**20, 1), "executor": kind,
                    "workers": workers, **r,
                    "episodes_per_s": round(n / r["wall_s"], 2),
                    "mb_per_s": round(size / 2**20 / r["wall_s"], 2),
                    "time_vs_local_1": round(r["wall_s"] / base, 2),
                })  # fmt: skip
                print(json.dumps(rows[-1]), flush=True)
    print(json.dumps({"benchmark": "fleet_ingest_extract", "rows": len(rows)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
