"""``lfd extract``: ingested signals -> one row per sample on a common clock, with IE features.

Tunnel (paper §II.B, §III): decisions at ``rate_hz`` (1 Hz) from the mean of the last
``sonar_window`` (10) sonar scans; ``fd, ld, rd`` per sector and the causal ``flag``
(:mod:`lfdpipe.signal.tunnel_ie`); ``lsp, asp`` = the command in force at the decision
(previous value); the odometry pose (linear interpolation, for plots); ``truth`` = the
annotated action (previous value), for scoring only.

Skim (thesis §4.2): the end-effector pose resampled to ``rate_hz`` (100 Hz): positions
linearly, orientations by slerp; positions smoothed with the configured smoother;
linear velocity from the smoothed positions, angular velocity from the quaternions,
speed; for each task frame TPj from ``/tf_static`` the pose expressed in that frame
(``A_j^-1 (x - b_j)`` and ``conj(q_j) q``), columns ``tpj.x ... tpj.qz``. The frame poses
go to ``frames.parquet`` for ``fit``.

Gaps longer than ``report_gap_s`` are counted in the manifest; one longer than
``max_gap_s``, an episode too short for the window, or a missing task frame fails with
one line naming the episode. The manifest also records how ambiguous the tunnel's
state -> action mapping is with and without the flag (:mod:`lfdpipe.signal.ambiguity`).
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa

from lfdpipe._configload import to_plain
from lfdpipe.config import Config
from lfdpipe.errors import InputError
from lfdpipe.schemas import FEATURES_SKIM, FEATURES_TUNNEL, FRAMES, read_table, write_table
from lfdpipe.signal.geometry import angular_velocity, slerp, to_local
from lfdpipe.signal.smooth import min_samples, smooth
from lfdpipe.signal.tunnel_ie import (
    FlagParams,
    OnlineIE,
    sector_masks,
)
from lfdpipe.stages._manifest import MANIFEST, file_record, finish_stage, is_up_to_date

__all__ = ["extract", "tunnel_features", "skim_features", "flag_params", "STAGE_DIR"]

STAGE_DIR = "02_extract"
INGEST_DIR = "01_ingest"


def _prev(t_src: np.ndarray, values: np.ndarray, t_dst: np.ndarray, fill: Any) -> np.ndarray:
    """Previous-value (zero-order hold) resampling; before the first sample: ``fill``."""
    i = np.searchsorted(t_src, t_dst, side="right") - 1
    out = np.where(i >= 0, values[np.clip(i, 0, None)], fill)
    return np.asarray(out)


def _gaps(t_ns: np.ndarray, report_s: float, max_s: float, what: str) -> tuple[int, float]:
    """Count gaps longer than ``report_s``; fail on one longer than ``max_s``."""
    d = np.diff(t_ns) / 1e9
    longest = float(d.max()) if d.size else 0.0
    if longest > max_s:
        raise InputError(f"{what} gap of {longest:.2f} s, longer than max_gap_s = {max_s}")
    return int(np.count_nonzero(d > report_s)), longest


def flag_params(cfg: Config) -> FlagParams:
    """Return the flag thresholds of a config (shared with the online policy)."""
    return FlagParams.from_config(cfg.extract)


def _truth_labels(note: pd.DataFrame | None, key: str) -> tuple[np.ndarray, np.ndarray]:
    if note is None or note.empty:
        return np.array([], dtype=np.int64), np.array([], dtype=object)
    labels = [str(json.loads(d).get(key, "")) if d.startswith("{") else d for d in note["data"]]
    return note["t_ns"].to_numpy(), np.array(labels, dtype=object)


def tunnel_features(
    sonar: pd.DataFrame,
    cmd: pd.DataFrame,
    pose: pd.DataFrame | None,
    note: pd.DataFrame | None,
    cfg: Config,
    episode: str,
) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Decision rows of one tunnel episode (pure: tables in, table out).

    Raises
    ------
    InputError
        When the episode has fewer scans than the averaging window or a sonar gap
        longer than ``max_gap_s``.
    """
    e = cfg.extract
    ring = sonar.pivot_table(index="t_ns", columns="sensor_index", values="range_m", dropna=False)
    n_tr = len(cfg.scene.sonar_angles_deg)
    ring = ring.reindex(columns=range(n_tr))
    t_scan = ring.index.to_numpy(dtype=np.int64)
    ranges = ring.to_numpy(dtype=np.float64)
    if len(t_scan) < e.sonar_window:
        raise InputError(
            f"episode {episode}: {len(t_scan)} sonar scans, the decision window needs "
            f"{e.sonar_window}"
        )
    n_gaps, longest = _gaps(t_scan, e.report_gap_s, e.max_gap_s, f"episode {episode}: sonar")
    period = round(1e9 / e.rate_hz)
    start = t_scan[e.sonar_window - 1]
    t_dec = np.arange(start, t_scan[-1] + 1, period, dtype=np.int64)
    masks = sector_masks(
        cfg.scene.sonar_angles_deg,
        {"front": e.front_deg, "left": e.left_deg, "right": e.right_deg},
    )
    # the online feature code, scan by scan: what the robot computes in closed loop
    ie = OnlineIE(e.sonar_window, e.sonar_max_range_m, masks, flag_params(cfg))
    idx = np.searchsorted(t_scan, t_dec, side="right")
    dist = np.empty((len(t_dec), 3))
    flags = np.empty(len(t_dec), dtype=np.int64)
    pushed = 0
    for j, k in enumerate(idx):
        while pushed < k:
            ie.push(ranges[pushed])
            pushed += 1
        fd, ld, rd, flags[j] = ie.decide()
        dist[j] = (fd, ld, rd)
    t_cmd = cmd["t_ns"].to_numpy()
    lsp = _prev(t_cmd, cmd["linear.x"].to_numpy(), t_dec, 0.0)
    asp = _prev(t_cmd, cmd["angular.z"].to_numpy(), t_dec, 0.0)
    ox = oy = oyaw = np.full(len(t_dec), np.nan)
    if pose is not None and len(pose) > 1:
        tp = pose["t_ns"].to_numpy()
        ox = np.interp(t_dec, tp, pose["pose.position.x"].to_numpy())
        oy = np.interp(t_dec, tp, pose["pose.position.y"].to_numpy())
        yaw = 2 * np.arctan2(
            pose["pose.orientation.z"].to_numpy(), pose["pose.orientation.w"].to_numpy()
        )
        oyaw = np.arctan2(np.interp(t_dec, tp, np.sin(yaw)), np.interp(t_dec, tp, np.cos(yaw)))
    t_note, labels = _truth_labels(note, "action")
    truth = _prev(t_note, labels, t_dec, None) if len(t_note) else np.full(len(t_dec), None)
    t0 = int(t_scan[0])
    df = pd.DataFrame(
        {
            "frame_index": np.arange(len(t_dec), dtype=np.int64),
            "timestamp": (t_dec - t0) / 1e9,
            "t_ns": t_dec,
            "fd": dist[:, 0],
            "ld": dist[:, 1],
            "rd": dist[:, 2],
            "flag": flags,
            "lsp": lsp.astype(np.float64),
            "asp": asp.astype(np.float64),
            "odom_x": ox,
            "odom_y": oy,
            "odom_yaw": oyaw,
            "truth": truth,
        }
    )
    return df, {"gaps": n_gaps, "longest_gap_s": round(longest, 4), "decisions": len(df)}


def _frames_from_tf(tf: pd.DataFrame, cfg: Config, episode: str) -> dict[str, np.ndarray]:
    found: dict[str, np.ndarray] = {}
    for _, row in tf.iterrows():
        found[str(row["child_frame_id"])] = np.array(
            [row[f"translation.{a}"] for a in "xyz"] + [row[f"rotation.{a}"] for a in "wxyz"],
            dtype=np.float64,
        )
    for name in cfg.extract.frames:
        if name not in found:
            have = ", ".join(sorted(found)) or "none"
            raise InputError(
                f"episode {episode}: task frame {name!r} missing on /tf_static (found: {have})"
            )
    return found


def skim_features(
    pose: pd.DataFrame,
    tf: pd.DataFrame,
    note: pd.DataFrame | None,
    cfg: Config,
    episode: str,
) -> tuple[pd.DataFrame, dict[str, np.ndarray], dict[str, Any]]:
    """Resample one skim episode to the common clock; return it and its task frames.

    Raises
    ------
    InputError
        For a gap longer than ``max_gap_s``, NaN poses, an episode too short for the
        smoother, or a missing task frame.
    """
    e = cfg.extract
    t = pose["t_ns"].to_numpy(dtype=np.int64)
    p = pose[[f"pose.position.{a}" for a in "xyz"]].to_numpy(dtype=np.float64)
    q = pose[[f"pose.orientation.{a}" for a in "wxyz"]].to_numpy(dtype=np.float64)
    bad = ~np.isfinite(p).all(axis=1) | ~np.isfinite(q).all(axis=1)
    if bad.any():
        raise InputError(
            f"episode {episode}: {int(bad.sum())} end-effector poses are NaN (first at "
            f"{(t[np.argmax(bad)] - t[0]) / 1e9:.2f} s); expected finite poses"
        )
    n_gaps, longest = _gaps(t, e.report_gap_s, e.max_gap_s, f"episode {episode}: pose")
    period = round(1e9 / e.rate_hz)
    clock = np.arange(t[0], t[-1] + 1, period, dtype=np.int64)
    params: dict[str, Any] = {
        "window": e.smoother_window,
        "order": e.smoother_order,
        "cutoff_hz": e.smoother_cutoff_hz,
        "rate_hz": e.rate_hz,
    }
    need = min_samples(e.smoother, params)
    if len(clock) < need:
        raise InputError(
            f"episode {episode}: {len(clock)} samples, the {e.smoother} smoother needs {need}"
        )
    ts = (clock - t[0]) / 1e9
    pos = np.column_stack([np.interp(clock, t, p[:, i]) for i in range(3)])
    pos = smooth(pos, e.smoother, **params)
    quat = slerp(t.astype(np.float64), q, clock.astype(np.float64))
    vel = np.gradient(pos, ts, axis=0)
    omega = angular_velocity(ts, quat)
    frames = _frames_from_tf(tf, cfg, episode)
    cols: dict[str, Any] = {
        "frame_index": np.arange(len(clock), dtype=np.int64),
        "timestamp": ts,
        "t_ns": clock,
    }
    for i, a in enumerate("xyz"):
        cols[a] = pos[:, i]
    for i, a in enumerate("wxyz"):
        cols[f"q{a}"] = quat[:, i]
    for i, a in enumerate("xyz"):
        cols[f"v{a}"] = vel[:, i]
    for i, a in enumerate("xyz"):
        cols[f"w{a}"] = omega[:, i]
    cols["speed"] = np.linalg.norm(vel, axis=1)
    t_note, labels = _truth_labels(note, "subtask")
    cols["truth"] = _prev(t_note, labels, clock, None) if len(t_note) else [None] * len(clock)
    for name, prefix in zip(e.frames, e.frame_prefixes, strict=True):
        fp = frames[name]
        lp, lq = to_local(pos, quat, fp[:3], fp[3:])
        for i, a in enumerate("xyz"):
            cols[f"{prefix}.{a}"] = lp[:, i]
        for i, a in enumerate("wxyz"):
            cols[f"{prefix}.q{a}"] = lq[:, i]
    stats = {"gaps": n_gaps, "longest_gap_s": round(longest, 4), "samples": len(clock)}
    return pd.DataFrame(cols), {n: frames[n] for n in e.frames}, stats


def _read_signal(ep_dir: Path, signal: str, required: bool, episode: str) -> pd.DataFrame | None:
    path = ep_dir / f"{signal}.parquet"
    if not path.exists():
        if required:
            raise InputError(f"episode {episode}: no {signal} signal in {ep_dir} (run lfd ingest)")
        return None
    df: pd.DataFrame = read_table(path).to_pandas()
    return df


def plan(cfg: Config, run_dir: Path) -> tuple[Path, list[dict[str, Any]], dict[str, Any]]:
    """Return the stage folder, input records and config this stage would run with."""
    src = run_dir / INGEST_DIR
    inputs = [file_record(f, run_dir) for f in sorted(src.rglob("*.parquet"))]
    config: dict[str, Any] = {"task": cfg.task, "extract": to_plain(cfg.extract)}
    if cfg.task == "tunnel":
        config["sonar_angles_deg"] = list(cfg.scene.sonar_angles_deg)
    return run_dir / STAGE_DIR, inputs, config


def extract(cfg: Config, run_dir: Path, force: bool = False) -> dict[str, Any]:
    """Run the extract stage on ``<run_dir>/01_ingest`` into ``<run_dir>/02_extract``.

    Returns the stage manifest (with ``up_to_date`` set when nothing had to run).
    """
    from lfdpipe.signal.ambiguity import ambiguity_report

    src = run_dir / INGEST_DIR
    if not (src / "episodes.parquet").exists():
        raise InputError(f"{src}: no ingested episodes (run lfd ingest first)")
    episodes = read_table(src / "episodes.parquet").to_pandas()
    final, inputs, config = plan(cfg, run_dir)
    if not force and is_up_to_date(final, inputs, config):
        old: dict[str, Any] = json.loads((final / MANIFEST).read_text())
        return old | {"up_to_date": True}
    started = time.perf_counter()
    tables: list[pd.DataFrame] = []
    frame_rows: list[dict[str, Any]] = []
    per_episode: dict[str, Any] = {}
    for row in episodes.itertuples():
        eid, ei = str(row.episode_id), int(row.episode_index)
        ep_dir = src / eid
        note = _read_signal(ep_dir, "annotation", False, eid)
        if cfg.task == "tunnel":
            df, stats = tunnel_features(
                _read_signal(ep_dir, "sonar", True, eid),  # type: ignore[arg-type]
                _read_signal(ep_dir, "cmd_vel", True, eid),  # type: ignore[arg-type]
                _read_signal(ep_dir, "pose", False, eid),
                note,
                cfg,
                eid,
            )
        else:
            df, frames, stats = skim_features(
                _read_signal(ep_dir, "ee_pose", True, eid),  # type: ignore[arg-type]
                _read_signal(ep_dir, "tf_static", True, eid),  # type: ignore[arg-type]
                note,
                cfg,
                eid,
            )
            for (name, v), prefix in zip(frames.items(), cfg.extract.frame_prefixes, strict=True):
                frame_rows.append(
                    {"episode_index": ei, "frame": name, "prefix": prefix}
                    | dict(zip(("x", "y", "z", "qw", "qx", "qy", "qz"), map(float, v), strict=True))
                )
        df.insert(0, "episode_index", ei)
        tables.append(df)
        per_episode[eid] = stats
    features = pd.concat(tables, ignore_index=True)
    features.insert(3, "index", np.arange(len(features), dtype=np.int64))
    tmp = run_dir / f".{STAGE_DIR}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        schema = FEATURES_TUNNEL if cfg.task == "tunnel" else FEATURES_SKIM
        write_table(
            pa.Table.from_pandas(features, preserve_index=False),
            schema,
            tmp / "features.parquet",
            allow_extra=cfg.task == "skim",
        )
        metrics: dict[str, Any] = {"episodes": per_episode}
        if cfg.task == "tunnel":
            metrics["ambiguity"] = ambiguity_report(features)
        else:
            write_table(pa.Table.from_pylist(frame_rows), FRAMES, tmp / "frames.parquet")
        manifest = finish_stage(tmp, final, "extract", config, inputs, started, metrics=metrics)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return manifest | {"up_to_date": False}
