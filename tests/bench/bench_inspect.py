"""Benchmark: `lfd inspect` against its floor, the bare mcap reader on the same file.

Writes a ROS 2 log (200 000 PoseStamped by default) with the project's writer, then
times, in the same run, (a) mcap's SeekingReader.iter_messages(log_time_order=False)
touching every message (the floor: no Python reader beats its per-message loop) and
(b) info_from_mcap, which also validates chunk CRCs and survives truncation (what
``lfd inspect --verify`` runs); target ratio <= 1.5. Then (c) info_from_mcap_summary, the
default answer from the summary section and message indexes, against (b); target: at
least 10x faster, and the same answer.
"""

from __future__ import annotations

import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

from mcap.reader import make_reader

from lfdpipe.io.info import info_from_mcap, info_from_mcap_summary
from lfdpipe.io.ros2write import Ros2McapWriter


def make_log(path: Path, n: int) -> None:
    with Ros2McapWriter(path) as w:
        for i in range(n):
            t = 1_767_225_600_000_000_000 + i * 10_000_000
            stamp = {"sec": t // 10**9, "nanosec": t % 10**9}
            w.write(
                "/ee_pose",
                "geometry_msgs/msg/PoseStamped",
                {
                    "header": {"stamp": stamp, "frame_id": "world"},
                    "pose": {
                        "position": {"x": i * 1e-4, "y": 0.1, "z": 0.2},
                        "orientation": {"w": 1.0},
                    },
                },
                t,
            )


def floor(path: Path) -> int:
    with path.open("rb") as f:
        return sum(1 for _ in make_reader(f).iter_messages(log_time_order=False))


def best_of(fn, arg, repeat: int = 5) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn(arg)
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> int:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 200_000
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "bench.mcap"
        make_log(path, n)
        size = path.stat().st_size
        t_floor = best_of(floor, path)
        t_ours = best_of(info_from_mcap, path)
        t_summary = best_of(info_from_mcap_summary, path)
        fast = info_from_mcap_summary(path)
        assert info_from_mcap(path).messages == n
        same = fast is not None and fast.to_dict() == info_from_mcap(path).to_dict() | {
            "source": "summary"
        }
    ratio = t_ours / t_floor
    speedup = t_ours / t_summary
    print(
        json.dumps(
            {
                "benchmark": "inspect_vs_mcap_reader",
                "messages": n,
                "file_mb": round(size / 1e6, 1),
                "floor_s": round(t_floor, 3),
                "inspect_s": round(t_ours, 3),
                "floor_msg_per_s": round(n / t_floor),
                "ratio": round(ratio, 2),
                "target_ratio": 1.5,
                "ok": ratio <= 1.5,
            }
        )
    )
    print(
        json.dumps(
            {
                "benchmark": "inspect_summary_vs_full_pass",
                "messages": n,
                "full_pass_s": round(t_ours, 3),
                "summary_s": round(t_summary, 5),
                "speedup": round(speedup, 1),
                "same_answer": same,
                "target_speedup": 10,
                "ok": same and speedup >= 10,
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
