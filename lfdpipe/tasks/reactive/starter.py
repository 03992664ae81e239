"""``lfd init LOG --family reactive``: a commented starter config from what a log holds.

The log's topics are sorted by message type into the family's roles: the range sensor
(``LaserScan``: beam count and angles from its first scan; ``PointCloud``: headings of
the points of its fullest scan among the first ones; ``Range``: one signal per topic),
the demonstrated action (a ``String`` topic, vocabulary from its messages), the commands
(``Twist``) and the pose (``Odometry``/``PoseStamped``). A CSV/Parquet table maps its
numeric columns to distance columns and a text column to the labels. What the log
cannot tell (transducer headings of Range topics or table columns, which sectors
matter) is written as a default with a comment saying to check it.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from lfdpipe.errors import InputError
from lfdpipe.io.info import LogInfo, info_from_path
from lfdpipe.io.sources import log_kind, open_source
from lfdpipe.io.tables import find_time_column, infer_time_unit

__all__ = ["starter_config", "path_for"]

_LABEL_HINTS = ("action", "label", "teleop", "command_name", "mode")
#: At most this many messages of a label topic are read for the vocabulary.
_LABEL_SCAN = 20000


def _first(path: Path, topic: str, n: int = 1) -> list[Any]:
    out = []
    for _, _, _, msg in open_source(path).messages({topic}):
        out.append(msg)
        if len(out) >= n:
            break
    return out


def _vocabulary(path: Path, topic: str) -> list[str]:
    seen: dict[str, None] = {}
    for i, (_, _, _, msg) in enumerate(open_source(path).messages({topic})):
        text = str(msg.data)
        if text.startswith("{"):
            text = str(json.loads(text).get("action", ""))
        seen.setdefault(text, None)
        if i >= _LABEL_SCAN or len(seen) > 50:
            break
    return sorted(seen)


def _by_type(info: LogInfo) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for t in info.topics:
        short = t.msgtype.split("/")[-1]
        out.setdefault(short, []).append(t.topic)
    return out


def _signal_name(topic: str) -> str:
    name = topic.strip("/").split("/")[-1].replace("-", "_") or "signal"
    return name if name[0].isalpha() else f"s_{name}"


def _sensor_from_log(
    path: Path, types: dict[str, list[str]]
) -> tuple[list[str], dict[str, str], list[float]]:
    """Return the [sensor] lines, the signal -> topic entries and the beam headings."""
    if types.get("LaserScan"):
        topic = types["LaserScan"][0]
        scan = _first(path, topic)[0]
        n = len(scan.ranges)
        a0, a1 = (
            math.degrees(scan.angle_min),
            math.degrees(scan.angle_min + (n - 1) * scan.angle_increment),
        )
        return (
            [
                'kind = "laserscan"',
                'signal = "scan"',
                f"beams = {n}                  # from the log's first scan",
                f"angle_min_deg = {a0:.3f}",
                f"angle_max_deg = {a1:.3f}",
                f"max_range_m = {float(scan.range_max):g}",
            ],
            {"scan": topic},
            [float(v) for v in np.linspace(a0, a1, n)],
        )
    if types.get("PointCloud"):
        topic = types["PointCloud"][0]
        scans = _first(path, topic, 50)
        full = max(scans, key=lambda m: len(m.points))
        heads = [round(math.degrees(math.atan2(p.y, p.x)), 1) for p in full.points]
        pos = [[0.0, 0.0] for _ in heads]
        return (
            [
                'kind = "pointcloud"',
                'signal = "sonar"',
                f"headings_deg = {heads}   # of the fullest scan's points: check against the robot",
                f"positions_m = {pos}   # CHECK: transducer positions (m, robot frame)",
                "max_range_m = 5.0            # CHECK: the sensor's range limit",
            ],
            {"sonar": topic},
            heads,
        )
    if types.get("Range"):
        topics = types["Range"]
        names = [_signal_name(t) for t in topics]
        heads = _spread(len(topics))
        return (
            [
                'kind = "range"',
                f"signals = {json.dumps(names)}",
                f"headings_deg = {heads}   # CHECK: the heading of each transducer (deg, left +)",
                f"max_range_m = {float(_first(path, topics[0])[0].max_range):g}",
            ],
            dict(zip(names, topics, strict=True)),
            heads,
        )
    raise InputError(
        f"{path}: no range sensor topic (sensor_msgs LaserScan, PointCloud or Range) to start "
        "a reactive config from"
    )


def _from_log(path: Path, info: LogInfo) -> dict[str, Any]:
    types = _by_type(info)
    sensor, topics, heads = _sensor_from_log(path, types)
    strings = types.get("String", [])
    hinted = [t for h in _LABEL_HINTS for t in strings if h in t.lower()]
    label = hinted[0] if hinted else (strings[0] if strings else None)
    actions: list[str]
    if label is not None:
        topics["action"] = label
        vocab = _vocabulary(path, label)
        actions = ['source = "labels"', 'signal = "action"', f"vocabulary = {json.dumps(vocab)}"]
        others = [t for t in strings if t != label]
        if others:
            actions.append(
                f"# other String topics: {', '.join(others)} - map one in [ingest.topics] and "
                "name it in truth = to score against it (never learned from)"
            )
    elif types.get("Twist"):
        actions = ['source = "commands"   # forward / turn_left / turn_right / stop from cmd_vel']
    else:
        raise InputError(f"{path}: no action label (std_msgs/String) nor command (Twist) topic")
    if types.get("Twist"):
        topics["cmd_vel"] = types["Twist"][0]
    poses = types.get("Odometry") or types.get("PoseStamped") or []
    if poses:
        topics["pose"] = poses[0]
    return {"sensor": sensor, "actions": actions, "topics": topics, "csv": None, "headings": heads}


def _sector_name(column: str, taken: set[str]) -> str:
    name = "".join(ch if ch.isalnum() or ch in "_-" else "_" for ch in column)[:60] or "column"
    while name in taken:
        name += "_"
    taken.add(name)
    return name


#: At most this many tables of the folder are read for the largest reading.
_TABLES_READ = 200


def _largest(path: Path, columns: list[str]) -> float:
    """Return the largest finite reading of ``columns`` in the tables beside ``path``.

    ``lfd ingest`` reads the whole folder, and a reading beyond ``max_range_m`` is no
    echo: the limit is what the folder's tables reach, not the first one's.
    """
    import pandas as pd

    best = -math.inf
    for f in sorted(path.parent.glob(f"*{path.suffix}"))[:_TABLES_READ]:
        try:
            df = pd.read_parquet(f) if f.suffix.lower() == ".parquet" else pd.read_csv(f)
        except (OSError, ValueError):
            continue  # lfd ingest names a table it cannot read
        cols = [c for c in columns if c in df.columns]
        vals = df[cols].apply(pd.to_numeric, errors="coerce").to_numpy(dtype=float)
        vals = vals[np.isfinite(vals)]
        if vals.size:
            best = max(best, float(vals.max()))
    if not math.isfinite(best) or best <= 0:
        raise InputError(f"{path}: no positive distance in {', '.join(columns)}")
    return best


def _from_table(path: Path, time: str | None = None) -> dict[str, Any]:
    import pandas as pd

    df = (
        pd.read_parquet(path)
        if path.suffix.lower() == ".parquet"
        else pd.read_csv(path, nrows=20000)
    )
    time_col = find_time_column(df, str(path), time)
    numeric = [str(c) for c in df.columns if c != time_col and pd.api.types.is_numeric_dtype(df[c])]
    text = [str(c) for c in df.columns if c != time_col and str(c) not in numeric]
    if not numeric:
        raise InputError(f"{path}: no numeric (distance) column")
    if not text:
        raise InputError(f"{path}: no text column with the demonstrated action")
    t = pd.to_numeric(df[time_col], errors="coerce").to_numpy(dtype=np.float64)
    unit, period = infer_time_unit(t, f"{path}: time column {time_col!r}")
    heads = _spread(len(numeric))
    sensor = [
        'kind = "table"',
        f"columns = {json.dumps(numeric)}",
        f"headings_deg = {heads}   # each column's heading (deg, left +): a closed loop's",
        f"max_range_m = {_largest(path, numeric):g}   # the largest reading of the folder's tables",
    ]
    vocab = sorted(map(str, pd.unique(df[text[0]].astype(str))))[:50]
    actions = ['source = "labels"', 'signal = "action"', f"vocabulary = {json.dumps(vocab)}"]
    taken: set[str] = set()
    sectors = [(_sector_name(c, taken), h, h) for c, h in zip(numeric, heads, strict=True)]
    csv = {"time": time_col, "unit": unit, "signals": numeric, "label": text[0]}
    return {
        "sensor": sensor, "actions": actions, "topics": {}, "csv": csv, "headings": heads,
        "period_s": period, "sectors": sectors,
    }  # fmt: skip


def starter_config(log: Path, out: Path, time: str | None = None) -> str:
    """Return the text of a reactive-family config for ``log``, its paths relative to ``out``.

    ``time`` names a table's time column (else it is found: a column named as time, or
    the only one that increases row by row).

    Raises
    ------
    InputError
        When the log holds no range sensor or no action source, or a table no time column.
    """
    info = info_from_path(log)
    parts = _from_table(log, time) if log_kind(log) == "table" else _from_log(log, info)
    folder = log if log.is_dir() and log_kind(log) != "rosbag2" else log.parent
    name = out.stem
    lines = [
        f"# lfdpipe config for {log.name}, written by lfd init (reactive family).",
        "# Check the lines marked CHECK; every key is documented in configs/corridor.toml.",
        "",
        'task = "reactive"',
        f'run_dir = "{run_dir_for(out, folder)}"     # stage outputs, a folder of their own',
        "",
        "[sensor]                     # the range sensor found in the log",
        *parts["sensor"],
        "",
        "[actions]                    # the demonstrated action",
        *parts["actions"],
        "",
        "[ingest]",
        f'input = "{path_for(folder, out)}"  # a folder of logs, one episode each',
    ]
    if parts["csv"] is None:
        lines += ["", "[ingest.topics]              # signal name -> topic, by message type"]
        lines += [f'{k} = "{v}"' for k, v in parts["topics"].items()]
    else:
        c = parts["csv"]
        lines += [
            "", "[ingest.csv]", f'time = "{c["time"]}"',
            f'time_unit = "{c["unit"]}"            # from the period between rows',
        ]  # fmt: skip
        lines += ["[ingest.csv.signals]"] + [f'{s} = "{s}"' for s in c["signals"]]
        lines += ["[ingest.csv.labels]", f'action = "{c["label"]}"']
    lines += _extract_lines(parts)
    table = parts.get("period_s") is not None
    windows, per = ("[1, 2, 3]", "rows") if table else ("[1, 2, 3, 5]", "scans")
    lines += [
        "",
        "[fit]",
        f'name = "{name}-policy"',
        "select = true                # k_max, reg_covar, window chosen by held-out accuracy from:",
        "select_k_max = [1, 2, 4, 8]  # ... GMM components per action at most",
        "select_reg_covar = [1e-4, 1e-3, 1e-2]  # ... the covariance floor (feature units^2)",
        f"select_window = {windows}  # ... {per} averaged per decision (extract.window)",
        "k_max = 4                    # (with select = false: these)",
        "reg_covar = 1e-4",
        "",
        "# [scene] (walls, boxes, starts, waypoints) adds a closed loop: see corridor.toml",
        "",
    ]
    return "\n".join(lines) + "\n"


def _extract_lines(parts: dict[str, Any]) -> list[str]:
    """Return the [extract] section: a table's at its own rate, a log's defaults."""
    out: list[str] = []
    period = parts.get("period_s")
    if period is None:
        out += [
            "",
            "[extract]",
            "rate_hz = 5.0                # decisions per second",
            "window = 2                   # scans averaged per decision",
            "max_gap_s = 1.0              # a longer gap between scans fails the episode",
            "# sectors: the policy's inputs (CHECK: keep those that decide the action)",
        ]
        out += _sectors(parts["headings"])
    else:
        rate = 1.0 / period
        out += [
            "",
            "[extract]",
            f"rate_hz = {rate:.4g}              # a decision per row: the table's rate "
            f"(rows {period:.4g} s apart)",
            "window = 1                   # each row is one reading of every column",
            f"report_gap_s = {2.5 * period:.3g}           # gaps over 2.5 rows are reported",
            f"max_gap_s = {max(1.0, 10.0 * period):.3g}              # a longer one fails it",
            "# sectors: one per distance column (CHECK: keep those that decide the action)",
        ]
        for sector, lo, hi in parts["sectors"]:
            out += [
                f"[extract.sectors.{sector}]",
                f"heading_deg = [{lo}, {hi}]",
                'reducer = "min"',
            ]
    return out


def run_dir_for(config: Path, logs: Path) -> str:
    """Return ``runs/<name>`` below the config's folder, or beside ``logs`` if that is in them.

    A run folder inside the folder of logs it reads is refused at load (ingest would read
    its outputs as logs): a config written into the logs' own folder runs beside them.
    """
    runs, logs = config.resolve().parent / "runs" / config.stem, logs.resolve()
    if runs == logs or logs in runs.parents:
        runs = logs.parent / "runs" / config.stem
    return path_for(runs, config)


def path_for(path: Path, config: Path) -> str:
    """Return ``path`` relative to the config's folder when below it, else absolute."""
    p, base = path.resolve(), config.resolve().parent
    return os.path.relpath(p, base) if p.is_relative_to(base) else str(p)


def _spread(n: int) -> list[float]:
    """Return distinct placeholder headings for n transducers or columns, right to left."""
    return [round(float(h), 1) for h in np.linspace(-90.0, 90.0, n)] if n > 1 else [0.0]


def _sectors(headings: list[float]) -> list[str]:
    """Front, left and right where the beams reach; else one sector per transducer."""
    h = np.asarray(headings, dtype=np.float64)
    spec = {"front": (-15.0, 15.0), "left": (75.0, 105.0), "right": (-105.0, -75.0)}
    if len(h) <= 8:
        spec = {f"beam_{i}": (float(v) - 0.5, float(v) + 0.5) for i, v in enumerate(h)}
    out = []
    for name, (lo, hi) in spec.items():
        if ((h >= lo) & (h <= hi)).any():
            out += [f"[extract.sectors.{name}]", f"heading_deg = [{lo}, {hi}]", 'reducer = "min"']
    return out
