"""``lfd init LOG --family frame-skill``: a commented starter config from what a log holds.

The tool pose is the log's PoseStamped topic (one named like ``ee``/``tool``/``tcp``
first), the task frames are the child frames of its ``/tf_static`` transforms, and a
String topic is taken as the scoring-only annotation. What a log cannot tell - the arm's
URDF and tool link, the order of the sub-tasks - is written as a default marked CHECK:
one ``reach`` sub-task per frame, in the order ``/tf_static`` lists them, each learned
in the frame it starts from and the one it goes to.
"""

from __future__ import annotations

import json
from pathlib import Path

from lfdpipe.errors import InputError
from lfdpipe.io.info import info_from_path
from lfdpipe.io.sources import open_source
from lfdpipe.tasks.reactive.starter import path_for

__all__ = ["starter_config"]

_POSE_HINTS = ("ee", "tool", "tcp", "hand", "gripper")


def _static_frames(path: Path, topic: str) -> list[tuple[str, tuple[float, float, float]]]:
    out: dict[str, tuple[float, float, float]] = {}
    for i, (_, _, _, msg) in enumerate(open_source(path).messages({topic})):
        for tf in msg.transforms:
            tr = tf.transform.translation
            out[str(tf.child_frame_id)] = (float(tr.x), float(tr.y), float(tr.z))
        if i >= 10:
            break
    return list(out.items())


def starter_config(log: Path, out: Path) -> str:
    """Return the text of a frame-skill config for ``log``.

    Raises
    ------
    InputError
        When the log holds no PoseStamped topic or no ``/tf_static`` frame.
    """
    info = info_from_path(log)
    by_type: dict[str, list[str]] = {}
    for t in info.topics:
        by_type.setdefault(t.msgtype.split("/")[-1], []).append(t.topic)
    poses = by_type.get("PoseStamped", [])
    if not poses:
        raise InputError(f"{log}: no geometry_msgs/PoseStamped topic (the tool pose)")
    hinted = [t for h in _POSE_HINTS for t in poses if h in t.lower()]
    pose = hinted[0] if hinted else poses[0]
    statics = [t for t in by_type.get("TFMessage", []) if "static" in t]
    frames = _static_frames(log, statics[0]) if statics else []
    if not frames:
        raise InputError(f"{log}: no /tf_static transform (the task frames)")
    names = [n.replace("-", "_").replace("/", "_") for n, _ in frames]
    name = out.stem
    folder = log.parent
    lines = [
        f"# lfdpipe config for {log.name}, written by lfd init (frame-skill family).",
        "# Check the lines marked CHECK; every key is documented in configs/reach.toml.",
        "",
        'task = "frameskill"',
        f'run_dir = "runs/{name}"',
        "",
        "[robot]",
        'urdf = "franka_panda/panda.urdf"   # CHECK: your arm (a path, or one in pybullet_data)',
        'ee_link = "panda_grasptarget"      # CHECK: the URDF link of the tool centre point',
        "",
    ]
    for n, (child, _) in zip(names, frames, strict=True):
        lines += [f"[skill.frames.{n}]", f'tf_child = "{child}"']
    lines += ["", "# CHECK: the sub-tasks in order; one reach per frame is only a start"]
    prev = "world"
    for n in names:
        lines += [
            f"[skill.subtasks.to_{n}]",
            'rule = "reach"',
            f'target = "{n}"',
            f"frames = {json.dumps([prev, n])}",
            "k = 4",
            "distance_m = 0.01",
        ]
        prev = n
    lines += ["", "[scene]                      # CHECK: where the frames may be placed"]
    for n, (_, xyz) in zip(names, frames, strict=True):
        lo = [round(v - 0.1, 3) for v in xyz[:2]] + [round(xyz[2], 3)]
        hi = [round(v + 0.1, 3) for v in xyz[:2]] + [round(xyz[2], 3)]
        lines += [
            f"[scene.frames.{n}]",
            f"low_m = {lo}",
            f"high_m = {hi}",
            "yaw_deg = [-30.0, 30.0]",
        ]
    strings = by_type.get("String", [])
    lines += [
        "",
        "[ingest]",
        f'input = "{path_for(folder, out)}"  # a folder of logs, one episode each',
        'required = ["ee_pose", "tf_static"]',
        "",
        "[ingest.topics]",
        f'ee_pose = "{pose}"',
        f'tf_static = "{statics[0]}"',
        *([f'annotation = "{strings[0]}"   # scoring only'] if strings else []),
        "",
        "[extract]",
        "rate_hz = 50.0",
        "",
        "[fit]",
        f'name = "{name}-tpgmm"',
        "",
    ]
    return "\n".join(lines)
