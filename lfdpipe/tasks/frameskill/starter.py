"""``lfd init LOG --family frame-skill``: a commented starter config from what a log holds.

The tool pose is the log's PoseStamped topic (one named like ``ee``/``tool``/``tcp``
first), the task frames are the child frames of its ``/tf_static`` transforms, and a
String topic is taken as the scoring-only annotation. What a log cannot tell - the arm's
URDF and tool link, the order of the sub-tasks - is written as a default marked CHECK:
one ``reach`` sub-task per frame, in the order ``/tf_static`` lists them, each learned
in the frame it starts from and the one it goes to.

A LeRobot v3 dataset is read the same way from its features: the tool pose from the
names of ``observation.state`` (x, y, z, qw, qx, qy, qz), the frames from
``observation.environment_state`` (``<frame>.x`` ...; ``lfd export lerobot`` writes
``frame.<name>.x``), each frame's task as the annotation.
"""

from __future__ import annotations

import json
from pathlib import Path

from lfdpipe.errors import InputError
from lfdpipe.io.info import info_from_path
from lfdpipe.io.sources import open_source
from lfdpipe.tasks.reactive.starter import path_for, run_dir_for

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


_AXES = ("x", "y", "z", "qw", "qx", "qy", "qz")


def _pose_columns(names: list[str]) -> list[str] | None:
    """Return a feature's pose columns, x y z [qw qx qy qz] by their last name part."""
    by_axis = {n.rsplit(".", 1)[-1]: n for n in names}
    if not all(a in by_axis for a in _AXES[:3]):
        return None
    axes = _AXES if all(a in by_axis for a in _AXES) else _AXES[:3]
    return [by_axis[a] for a in axes]


def _lerobot_frames(names: list[str]) -> dict[str, list[str]]:
    """Group environment-state columns into frames: ``<frame>.x`` ... (``frame.`` dropped)."""
    groups: dict[str, list[str]] = {}
    for n in names:
        if "." in n:
            groups.setdefault(n.rsplit(".", 1)[0], []).append(n)
    out = {}
    for prefix, cols in groups.items():
        pose = _pose_columns(cols)
        if pose:
            name = prefix.split(".")[-1].replace("-", "_").replace("/", "_")
            out[name] = pose
    return out


def _head(title: list[str], run_dir: str) -> list[str]:
    """Return a starter's first lines: its title, the task, the run folder, the arm."""
    return [
        *title,
        "",
        'task = "frameskill"',
        f'run_dir = "{run_dir}"',
        "",
        "[robot]",
        'urdf = "franka_panda/panda.urdf"   # CHECK: your arm (a path, or one in pybullet_data)',
        'ee_link = "panda_grasptarget"      # CHECK: the URDF link of the tool centre point',
        "",
    ]


def _plan(frames: list[tuple[str, tuple[float, ...]]]) -> list[str]:
    """Return one reach sub-task per frame, in order, and a 20 cm box around each frame."""
    lines = ["", "# CHECK: the sub-tasks in order; one reach per frame is only a start"]
    prev = "world"
    for n, _ in frames:
        lines += [
            f"[skill.subtasks.to_{n}]", 'rule = "reach"', f'target = "{n}"',
            f"frames = {json.dumps([prev, n])}", "k = 4", "distance_m = 0.01",
        ]  # fmt: skip
        prev = n
    lines += ["", "[scene]                      # CHECK: where the frames may be placed"]
    for n, xyz in frames:
        lo = [round(v - 0.1, 3) for v in xyz[:2]] + [round(xyz[2], 3)]
        hi = [round(v + 0.1, 3) for v in xyz[:2]] + [round(xyz[2], 3)]
        lines += [f"[scene.frames.{n}]", f"low_m = {lo}", f"high_m = {hi}",
                  "yaw_deg = [-30.0, 30.0]"]  # fmt: skip
    return lines


def _lerobot_starter(log: Path, out: Path) -> str:
    """Return a frame-skill config for a LeRobot dataset of tool poses and frame poses."""
    from lfdpipe.io.lerobot import dataset_episodes, dataset_info, flat_columns, read_episode

    info = dataset_info(log)
    first = dataset_episodes(log)[0]
    feats = info["features"]
    cols = {k: flat_columns(k, v) for k, v in feats.items()}
    state = cols.get("observation.state", [])
    pose = _pose_columns(state)
    if not pose:
        raise InputError(
            f"{log}: observation.state has no x, y, z (the tool pose; its names: "
            f"{', '.join(state) or 'none'})"
        )
    frames = _lerobot_frames(cols.get("observation.environment_state", []))
    if not frames:
        raise InputError(
            f"{log}: observation.environment_state names no frame pose (<frame>.x, .y, .z)"
        )
    row = read_episode(log, first).iloc[0]
    short = {c: c.rsplit(".", 1)[-1] for c in pose}
    title = [
        f"# lfdpipe config for the LeRobot dataset {log.name}, written by lfd init",
        "# (frame-skill family). Check the lines marked CHECK; every key is documented in",
        "# configs/reach.toml, and configs/reach-lerobot.toml reads a LeRobot dataset too.",
    ]
    name = out.stem
    lines = _head(title, run_dir_for(out, log))
    for n in frames:
        cols_n = [f"{n}.{c.rsplit('.', 1)[-1]}" for c in frames[n]]
        lines += [f"[skill.frames.{n}]", f"columns = {json.dumps(cols_n)}"]
    lines += _plan([(n, tuple(float(row[c]) for c in fc[:3])) for n, fc in frames.items()])
    signals = [f'{short[c]} = "{c}"' for c in pose]
    for n, fc in frames.items():
        signals += [f'"{n}.{c.rsplit(".", 1)[-1]}" = "{c}"' for c in fc]
    lines += [
        "",
        "[ingest]",
        f'input = "{path_for(log, out)}"  # a LeRobot v3 dataset: one episode per episode_index',
        'required = ["table"]',
        "",
        "[ingest.csv]                 # the dataset's features flattened into columns",
        'time = "timestamp"',
        *(['label = "task"               # each frame\'s task -> the annotation (scoring)']
          if "task_index" in feats else []),
        "[ingest.csv.signals]",
        *signals,
        "",
        "[extract]",
        f"rate_hz = {float(info['fps'])}",
        'pose_signal = "table"',
        f"pose_columns = {json.dumps([short[c] for c in pose])}",
        "",
        "[fit]",
        f'name = "{name}-tpgmm"',
        "",
    ]  # fmt: skip
    return "\n".join(lines)


def starter_config(log: Path, out: Path) -> str:
    """Return the text of a frame-skill config for ``log`` (a ROS log or a LeRobot dataset).

    Raises
    ------
    InputError
        When the log holds no PoseStamped topic or no ``/tf_static`` frame (a LeRobot
        dataset: no tool pose in ``observation.state``, no frame pose in
        ``observation.environment_state``).
    """
    from lfdpipe.io.sources import log_kind

    if log_kind(log) == "lerobot":
        return _lerobot_starter(log, out)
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
    title = [
        f"# lfdpipe config for {log.name}, written by lfd init (frame-skill family).",
        "# Check the lines marked CHECK; every key is documented in configs/reach.toml.",
    ]
    lines = _head(title, run_dir_for(out, folder))
    for n, (child, _) in zip(names, frames, strict=True):
        lines += [f"[skill.frames.{n}]", f'tf_child = "{child}"']
    lines += _plan([(n, xyz) for n, (_, xyz) in zip(names, frames, strict=True)])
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
