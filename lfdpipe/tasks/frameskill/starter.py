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

A CSV/Parquet table of poses: its time column (as the reactive starter finds it) and
rate, the tool's pose columns (``x, y, z[, qw, qx, qy, qz]``, unprefixed or ``ee_`` /
``tool_``) and each other prefix's as a frame. Without a frame the skill is one
``rest`` stroke in the world frame. Data whose centre lies outside the default arm's
workspace (recorded round another origin) get a ``skill.origin`` that puts their centre
0.5 m in front of the arm and 0.25 m above the table, so the starter runs as written.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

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


#: where a starter puts a skill recorded outside the default arm's workspace: its
#: centre 0.5 m in front of the Panda's base, 0.25 m above the table (m)
_WORKSPACE_CENTRE = (0.5, 0.0, 0.25)
#: ... when its centre lies outside this box of the arm's world (m)
_WORKSPACE_BOX = ((0.3, -0.4, 0.05), (0.7, 0.4, 0.6))


def _table_groups(columns: list[str]) -> tuple[list[str], dict[str, list[str]]]:
    """Return the tool's pose columns and each frame's: ``x, y, z[, qw, qx, qy, qz]``.

    The tool's are the unprefixed ones (``x``) or those of a prefix naming a tool
    (``ee_x``, ``tool.x``); every other prefix (``object_x``, ``goal.qw``) is a frame.
    """
    groups: dict[str, list[str]] = {}
    for c in columns:
        for sep in (".", "_"):
            head, _, axis = c.rpartition(sep)
            if axis in _AXES:
                groups.setdefault(head, []).append(c)
                break
        else:
            if c in _AXES:
                groups.setdefault("", []).append(c)
    poses = {k: p for k, v in groups.items() if (p := _pose_columns(v))}
    tool_key = next((k for k in poses if k == ""), None)
    if tool_key is None:
        tool_key = next((k for h in _POSE_HINTS for k in poses if h in k.lower()), None)
    if tool_key is None:
        return [], {}
    frames = {k.replace(".", "_").replace("-", "_"): v for k, v in poses.items() if k != tool_key}
    return poses[tool_key], frames


def _placement(xyz: np.ndarray) -> tuple[list[float], str]:
    """Return ``skill.origin`` for demonstrations at ``xyz`` (m), and why it is that one."""
    centre = (xyz.min(axis=0) + xyz.max(axis=0)) / 2
    lo, hi = (np.array(b) for b in _WORKSPACE_BOX)
    if bool(np.all(centre >= lo) and np.all(centre <= hi)):
        return [0.0, 0.0, 0.0, 0.0], "the data lie in the arm's workspace as recorded"
    shift = np.array(_WORKSPACE_CENTRE) - centre
    at = ", ".join(f"{round(float(v), 3) + 0.0:.3f}" for v in centre)
    return [round(float(v), 3) for v in shift] + [0.0], (
        f"CHECK: the data's centre ({at}) placed 0.5 m in front of the arm, 0.25 m up"
    )


def _table_starter(log: Path, out: Path) -> str:
    """Return a frame-skill config for a folder of tables of tool (and frame) poses."""
    import pandas as pd

    from lfdpipe.io.tables import find_time_column, infer_time_unit

    df = pd.read_parquet(log) if log.suffix.lower() == ".parquet" else pd.read_csv(log)
    time_col = find_time_column(df, str(log))
    numeric = [str(c) for c in df.columns if c != time_col and pd.api.types.is_numeric_dtype(df[c])]
    tool, frames = _table_groups(numeric)
    if not tool:
        raise InputError(
            f"{log}: no tool pose columns (x, y, z and optionally qw, qx, qy, qz, unprefixed "
            f"or prefixed ee_/tool_); its numeric columns: {', '.join(numeric) or 'none'}"
        )
    t = pd.to_numeric(df[time_col], errors="coerce").to_numpy(dtype=np.float64)
    unit, period = infer_time_unit(t, f"{log}: time column {time_col!r}")
    xyz = df[tool[:3]].to_numpy(dtype=np.float64)
    origin, why = _placement(xyz)
    short = {c: c.rpartition(".")[2].rpartition("_")[2] if c not in _AXES else c for c in tool}
    title = [
        f"# lfdpipe config for {log.name}, written by lfd init (frame-skill family).",
        "# Check the lines marked CHECK; every key is documented in configs/reach.toml.",
    ]
    lines = _head(title, run_dir_for(out, log.parent))
    lines += ["[skill]", f"origin = {origin}   # {why}", ""]
    for n, cols in frames.items():
        lines += [f"[skill.frames.{n}]", f"columns = {json.dumps(cols)}"]
    if frames:
        first = df.iloc[0]
        lines += _plan(
            [(n, tuple(float(first[c]) for c in cols[:3])) for n, cols in frames.items()]
        )
    else:
        end = [round(float(v), 4) for v in np.median(xyz[-max(1, len(xyz) // 50) :], axis=0)]
        lines += [
            "# CHECK: one sub-task, the whole stroke, learned in the world frame (no task frame)",
            "[skill.subtasks.stroke]",
            'rule = "rest"                # ends at the first rest after the tool moved',
            f"offset_m = {end}   # where it ends (success: within reproduce.tolerance_m)",
            'frames = ["world"]',
            "k = 16",
        ]
    signals = [f'{short[c]} = "{c}"' for c in tool]
    signals += [f'{c} = "{c}"' for cols in frames.values() for c in cols]
    lines += [
        "",
        "[ingest]",
        f'input = "{path_for(log.parent, out)}"  # a folder of tables, one episode each',
        'required = ["table"]',
        "",
        "[ingest.csv]",
        f'time = "{time_col}"',
        f'time_unit = "{unit}"',
        "[ingest.csv.signals]",
        *signals,
        "",
        "[extract]",
        f"rate_hz = {1.0 / period:.4g}              # the table's own rate",
        'pose_signal = "table"',
        f"pose_columns = {json.dumps([short[c] for c in tool])}",
        "",
        "[fit]",
        f'name = "{out.stem}-tpgmm"',
        "",
        "[reproduce]",
        *(["placements = 1             # no task frame: one reproduction of the stroke",
           "world_baseline = false"] if not frames else []),
        "",
    ]  # fmt: skip
    return "\n".join(lines)


def starter_config(log: Path, out: Path) -> str:
    """Return the text of a frame-skill config for ``log`` (a ROS log, a LeRobot dataset, a table).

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
    if log_kind(log) == "table":
        return _table_starter(log, out)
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
