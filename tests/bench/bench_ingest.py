"""Benchmark: `lfd ingest` against the bare mcap reader decoding the same log (the floor).

Generates a >= 50 MB ROS 2 MCAP log (sonar PointClouds, odometry and commands, as a
P3-DX records them) with the project's writer, then measures in the same run:

- floor: mcap's reader with mcap-ros2-support's DecoderFactory decoding every message
  (and, for scale, mcap's reader iterating the raw messages without decoding);
- ingest: `lfd ingest` of that file (one worker), in a fresh process, with its peak
  resident memory (VmHWM of the child): with bulk CDR decoding (the default) and with
  ``ingest.bulk_decode=false`` (one decoded object per message).

Targets (issue 20): bulk at least 5x faster than per message, faster than the floor,
peak memory < 300 MB.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from lfdpipe.io.ros2write import Ros2McapWriter

ROOT = Path(__file__).resolve().parents[2]

# VmHWM is the peak of this process image; ru_maxrss would carry over the parent's
# peak across fork + exec on Linux.
CHILD = """
import sys
from lfdpipe.cli import app
try:
    app(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
else:
    code = 0
hwm = [l for l in open("/proc/self/status") if l.startswith("VmHWM")][0].split()[1]
print("peak_rss_mb", int(hwm) / 1024, file=sys.stderr)
sys.exit(code)
"""


def make_log(path: Path, target_mb: float) -> int:
    rng = np.random.default_rng(0)
    n = 0
    t = 1_767_225_600_000_000_000
    angles = np.radians(
        [90, 50, 30, 10, -10, -30, -50, -90, -90, -130, -150, -170, 170, 150, 130, 90]
    )
    with Ros2McapWriter(path, chunk_size=4 << 20) as w:
        while path.stat().st_size < target_mb * 1e6:
            for _ in range(2000):
                t += 100_000_000
                stamp = {"sec": t // 10**9, "nanosec": t % 10**9}
                r = rng.uniform(0.3, 5.0, 16)
                pts = [
                    {"x": float(r[k] * math.cos(a)), "y": float(r[k] * math.sin(a)), "z": 0.0}
                    for k, a in enumerate(angles)
                ]
                w.write(
                    "/RosAria/sonar",
                    "sensor_msgs/msg/PointCloud",
                    {"header": {"stamp": stamp, "frame_id": "base_link"}, "points": pts},
                    t,
                )
                w.write(
                    "/RosAria/pose",
                    "nav_msgs/msg/Odometry",
                    {
                        "header": {"stamp": stamp, "frame_id": "odom"},
                        "pose": {
                            "pose": {
                                "position": {"x": float(rng.normal()), "y": float(rng.normal())},
                                "orientation": {"w": 1.0},
                            }
                        },
                    },
                    t + 1000,
                )
                w.write(
                    "/RosAria/cmd_vel",
                    "geometry_msgs/msg/Twist",
                    {"linear": {"x": float(rng.normal())}, "angular": {"z": float(rng.normal())}},
                    t + 2000,
                )
                n += 3
    return n


def floor(path: Path) -> int:
    count = 0
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _ in reader.iter_decoded_messages(log_time_order=False):
            count += 1
    return count


def _ingest(log: Path, run: str, *sets: str) -> tuple[float, float]:
    """Time ``lfd ingest`` of ``log`` in a fresh process; return (seconds, peak RSS MB)."""
    args = ["ingest", str(ROOT / "configs" / "tunnel.toml"), "--input", str(log.parent),
            "--run-dir", run, "--set", "ingest.workers=1", "--json", "--force"]  # fmt: skip
    for s in sets:
        args += ["--set", s]
    t = time.perf_counter()
    # the child reports its own peak RSS (RUSAGE_CHILDREN would include this large
    # parent's pages at fork time)
    proc = subprocess.run([sys.executable, "-c", CHILD, *args], capture_output=True, text=True)
    elapsed = time.perf_counter() - t
    if proc.returncode != 0:
        raise SystemExit(proc.stderr)
    return elapsed, float(proc.stderr.strip().splitlines()[-1].split()[-1])


def raw_floor(path: Path) -> int:
    with path.open("rb") as f:
        return sum(1 for _ in make_reader(f).iter_messages(log_time_order=False))


def main() -> int:
    target = float(sys.argv[1]) if len(sys.argv) > 1 else 50.0
    with tempfile.TemporaryDirectory() as d:
        log = Path(d) / "logs" / "big.mcap"
        log.parent.mkdir()
        n = make_log(log, target)
        size = log.stat().st_size
        t = time.perf_counter()
        assert floor(log) == n
        t_floor = time.perf_counter() - t
        t = time.perf_counter()
        assert raw_floor(log) == n
        t_raw = time.perf_counter() - t
        t_bulk, peak_bulk = _ingest(log, f"{d}/run-bulk")
        t_each, peak_each = _ingest(log, f"{d}/run-each", "ingest.bulk_decode=false")
    speedup = t_each / t_bulk
    ratio = t_bulk / t_floor
    print(
        json.dumps(
            {
                "benchmark": "ingest_vs_mcap_decoder",
                "file_mb": round(size / 1e6, 1),
                "messages": n,
                "floor_s": round(t_floor, 2),
                "floor_msg_per_s": round(n / t_floor),
                "raw_iter_messages_s": round(t_raw, 2),
                "ingest_bulk_s": round(t_bulk, 2),
                "ingest_bulk_msg_per_s": round(n / t_bulk),
                "ingest_per_message_s": round(t_each, 2),
                "ingest_per_message_msg_per_s": round(n / t_each),
                "bulk_speedup": round(speedup, 2),
                "target_bulk_speedup": 5.0,
                "ratio_bulk_to_floor": round(ratio, 2),
                "target_ratio": 1.0,
                "peak_rss_mb_bulk": round(peak_bulk, 1),
                "peak_rss_mb_per_message": round(peak_each, 1),
                "target_peak_mb": 300,
                "ok": speedup >= 5.0 and ratio < 1.0 and peak_bulk < 300,
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
