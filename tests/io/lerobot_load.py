"""Load LeRobot datasets with the real ``lerobot`` package; print what it sees as JSON.

Run by tests/io/test_lerobot.py in lerobot's own environment (``.venv-lerobot``, made by
``make test-lerobot``): ``python lerobot_load.py ROOT [ROOT ...]``. For each dataset: episode
and frame counts, fps, the features' shapes, and a few frames (by global index) with
their state, action, episode, frame index, timestamp and task text.
"""

import json
import os
import sys

os.environ["HF_HUB_OFFLINE"] = "1"  # a local root: nothing is fetched

from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402


def describe(root: str) -> dict[str, object]:
    ds = LeRobotDataset("local/" + os.path.basename(root), root=root)
    picks = sorted({0, len(ds) // 3, len(ds) // 2, len(ds) - 1})
    frames = []
    for i in picks:
        f = ds[i]
        frames.append({
            "index": int(f["index"]),
            "episode_index": int(f["episode_index"]),
            "frame_index": int(f["frame_index"]),
            "timestamp": float(f["timestamp"]),
            "state": f["observation.state"].tolist(),
            "action": f["action"].tolist(),
            "task": f["task"],
        })  # fmt: skip
    return {
        "episodes": ds.num_episodes,
        "frames": ds.num_frames,
        "fps": ds.fps,
        "shapes": {k: list(v["shape"]) for k, v in ds.meta.features.items()},
        "picked": frames,
    }


if __name__ == "__main__":
    print(json.dumps({root: describe(root) for root in sys.argv[1:]}))
