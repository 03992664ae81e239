"""Reactive features: decisions at ``rate_hz`` from the last ``window`` scans of any sensor.

Each decision row holds the sector features (and ``flag``) of :class:`OnlineSectors`;
``action``, the demonstrated action in force (a label signal, previous value; or, with
``actions.source = "commands"``, empty until ``lfd segment`` cuts the commands);
``lsp, asp``, the command in force when one was logged; ``truth``, the scoring-only
annotation; and the odometry pose for plots.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from lfdpipe.errors import InputError
from lfdpipe.io.episode import EpisodeSignals, annotation_labels
from lfdpipe.signal.resample import check_gaps, hold_previous, planar_pose_at
from lfdpipe.signal.validity import constant_longest_s, invalid_stats, reading_counts
from lfdpipe.tasks.reactive.config import ReactiveConfig, sensor_kind
from lfdpipe.tasks.reactive.sensing import (
    OnlineSectors,
    beam_name,
    clean_ranges,
    readings_from_episode,
    sensor_source,
    source_of,
)

__all__ = ["reactive_features", "feature_names"]


def feature_names(cfg: ReactiveConfig) -> list[str]:
    """Return the policy's input columns: the sectors in config order, then ``flag`` if any."""
    return list(cfg.extract.sectors) + (["flag"] if cfg.extract.flag == "route" else [])


def _labels(
    cfg: ReactiveConfig, episode: EpisodeSignals, signal: str, t_dec: np.ndarray, check: bool
) -> np.ndarray:
    """Return the label in force at each decision; with ``check`` every label must be known."""
    note = episode.require(signal) if check else episode.get(signal)
    t, labels = annotation_labels(note, "action")
    if check and note is not None:
        vocab = set(cfg.actions.actions)
        bad = [i for i, v in enumerate(labels) if v not in vocab]
        if bad:
            i = bad[0]
            raise InputError(
                f"{source_of(episode, signal)}: signal {signal}, message {i} "
                f"(t = {(t[i] - t[0]) / 1e9:.2f} s): action {labels[i]!r} is not in "
                f"[actions] vocabulary {', '.join(cfg.actions.actions)}"
            )
    if not len(t):
        return np.full(len(t_dec), None, dtype=object)
    return hold_previous(t, labels, t_dec, None)


def _commands(
    cfg: ReactiveConfig, episode: EpisodeSignals, t_dec: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Return the command in force (m/s, rad/s): a Twist signal, or ``lsp``/``asp`` columns."""
    cmd = episode.get(cfg.actions.command_signal)
    cols = ("linear.x", "angular.z")
    if cmd is None or not set(cols) <= set(cmd.columns):
        cmd, cols = episode.get("table"), ("lsp", "asp")
    if cmd is None or not set(cols) <= set(cmd.columns):
        if cfg.actions.source == "commands":
            raise InputError(
                f"episode {episode.episode_id}: actions.source = 'commands' needs a "
                f"{cfg.actions.command_signal} signal (geometry_msgs/Twist) or lsp/asp columns"
            )
        nan = np.full(len(t_dec), np.nan)
        return nan, nan
    t = cmd["t_ns"].to_numpy()
    lsp = hold_previous(t, cmd[cols[0]].to_numpy(dtype=np.float64), t_dec, 0.0)
    asp = hold_previous(t, cmd[cols[1]].to_numpy(dtype=np.float64), t_dec, 0.0)
    return lsp.astype(np.float64), asp.astype(np.float64)


def _pose(episode: EpisodeSignals, t_dec: np.ndarray) -> tuple[np.ndarray, ...]:
    pose = episode.get("pose")
    nan = np.full(len(t_dec), np.nan)
    if pose is None or len(pose) < 2 or "pose.position.x" not in pose.columns:
        return nan, nan, nan
    return planar_pose_at(
        pose["t_ns"].to_numpy(), pose["pose.position.x"].to_numpy(),
        pose["pose.position.y"].to_numpy(), pose["pose.orientation.z"].to_numpy(),
        pose["pose.orientation.w"].to_numpy(), t_dec,
    )  # fmt: skip


def reactive_features(
    cfg: ReactiveConfig, episode: EpisodeSignals, first_after: int = 0
) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Decision rows of one episode (pure but for reading its signal tables).

    The first decision is taken once the window is full, or with ``first_after`` once
    that many scans have come if more (the decision window's selection puts every
    window it tries on the same decisions: those of the largest).

    Raises
    ------
    InputError
        When the sensor's layout disagrees with ``[sensor]``, a label is not in the
        vocabulary, the episode has fewer scans than the window, or a scan gap is
        longer than ``max_gap_s``.
    """
    e = cfg.extract
    eid = episode.episode_id
    t_scan, raw = readings_from_episode(cfg.sensor, episode)
    ranges = clean_ranges(raw, cfg.sensor.max_range_m)
    readings, warnings = _check_readings(cfg, episode, t_scan, raw, ranges)
    first = max(e.window, first_after)
    if len(t_scan) < first:
        raise InputError(f"episode {eid}: {len(t_scan)} scans, the decision window needs {first}")
    n_gaps, longest = check_gaps(t_scan, e.report_gap_s, e.max_gap_s, f"episode {eid}: scan")
    blind_s = _blind_s(cfg, episode, t_scan, ranges)
    share, _ = invalid_stats(t_scan, ranges)
    period = round(1e9 / e.rate_hz)
    t_dec = np.arange(t_scan[first - 1], t_scan[-1] + 1, period, dtype=np.int64)
    online = OnlineSectors(cfg.sensor, e)
    idx = np.searchsorted(t_scan, t_dec, side="right")
    feats = np.empty((len(t_dec), len(online.names)))
    pushed = 0
    for j, k in enumerate(idx):
        while pushed < k:
            online.push(ranges[pushed])
            pushed += 1
        feats[j] = online.decide()
    lsp, asp = _commands(cfg, episode, t_dec)
    from_labels = cfg.actions.source == "labels"
    action = (
        _labels(cfg, episode, cfg.actions.signal, t_dec, check=True)
        if from_labels
        else np.full(len(t_dec), None, dtype=object)
    )
    truth = (
        _labels(cfg, episode, cfg.actions.truth, t_dec, check=False)
        if cfg.actions.truth
        else np.full(len(t_dec), None, dtype=object)
    )
    ox, oy, oyaw = _pose(episode, t_dec)
    t0 = int(t_scan[0])
    cols: dict[str, Any] = {
        "frame_index": np.arange(len(t_dec), dtype=np.int64),
        "timestamp": (t_dec - t0) / 1e9,
        "t_ns": t_dec,
    }
    for i, name in enumerate(online.names):
        cols[name] = feats[:, i] if name != "flag" else feats[:, i].astype(np.int64)
    cols |= {"lsp": lsp, "asp": asp, "action": action, "truth": truth}
    cols |= {"odom_x": ox, "odom_y": oy, "odom_yaw": oyaw}
    df = pd.DataFrame(cols)
    invalid = float(np.mean(np.isnan(ranges))) if ranges.size else 0.0
    stats = {
        "gaps": n_gaps,
        "longest_gap_s": round(longest, 4),
        "decisions": len(df),
        "scans": len(t_scan),
        "beams": int(ranges.shape[1]),
        "no_echo_share": round(invalid, 5),
        "blind_longest_s": round(blind_s, 3),
        "no_echo_share_max_beam": round(float(share.max()), 4) if share.size else 0.0,
        "readings": readings,
    }
    if warnings:
        stats["warnings"] = warnings
    return df, stats


def _blind_s(
    cfg: ReactiveConfig, episode: EpisodeSignals, t_scan: np.ndarray, ranges: np.ndarray
) -> float:
    """Return the longest time (s) no beam gave a valid reading; refuse a blind sensor."""
    e = cfg.extract
    blind = np.isnan(ranges).all(axis=1, keepdims=True)
    _, blind_s = invalid_stats(t_scan, np.where(blind, np.nan, 0.0))
    if blind_s[0] > e.max_blind_s:
        raise InputError(
            f"{source_of(episode, sensor_source(cfg.sensor))}: "
            f"episode {episode.episode_id}: no beam of the sensor gave a valid reading for "
            f"{blind_s[0]:.1f} s (extract.max_blind_s = {e.max_blind_s:g}): a dead or covered "
            "sensor"
        )
    return float(blind_s[0])


def _check_readings(
    cfg: ReactiveConfig, episode: EpisodeSignals, t: np.ndarray, raw: np.ndarray,
    ranges: np.ndarray,
) -> tuple[dict[str, int], list[str]]:  # fmt: skip
    """Count the readings that cannot be ranges; refuse a dead or stuck beam.

    Returns the counts for the manifest and the warnings (``invalid_readings =
    "no_echo"``: read as no echo). A table's non-finite and beyond-limit cells are
    errors of the data; a LaserScan's or Range's are REP 117's "no echo" and only counted.

    Raises
    ------
    InputError
        Naming the log and the beam: with ``invalid_readings = "refuse"`` for a reading
        that cannot be a range, and for a beam without a valid reading in more than
        ``max_invalid_fraction`` of the scans and for longer than ``max_invalid_s``, or
        stuck at one value longer than ``max_constant_s``.
    """
    e, sensor = cfg.extract, cfg.sensor
    where = source_of(episode, sensor_source(sensor))
    counts = reading_counts(raw, sensor.max_range_m)
    bad = counts["negative"].copy()
    kinds = ["negative"]
    if sensor_kind(sensor.kind).cells_checked:
        bad += counts["non_finite"] + counts["beyond_limit"]
        kinds += ["non_finite", "beyond_limit"]
    warnings = []
    for k in np.flatnonzero(bad):
        what = ", ".join(
            f"{int(counts[c][k])} {c.replace('_', '-')}" for c in kinds if counts[c][k]
        )
        if e.invalid_readings == "refuse":
            raise InputError(
                f"{where}: {beam_name(sensor, int(k))}: {what} readings (extract.invalid_readings "
                "= refuse)"
            )
        warnings.append(f"{beam_name(sensor, int(k))}: {what} readings read as no echo")
    share, silent = invalid_stats(t, ranges)
    for k in np.flatnonzero((share > e.max_invalid_fraction) & (silent > e.max_invalid_s)):
        raise InputError(
            f"{where}: {beam_name(sensor, int(k))}: no valid reading in {share[k]:.0%} of "
            f"{len(t)} scans, none for {silent[k]:.1f} s (extract.max_invalid_fraction = "
            f"{e.max_invalid_fraction:g}, max_invalid_s = {e.max_invalid_s:g}): a dead sensor"
        )
    if e.max_constant_s > 0:
        still = constant_longest_s(t, ranges)
        for k in np.flatnonzero(still > e.max_constant_s):
            raise InputError(
                f"{where}: {beam_name(sensor, int(k))}: the same reading for {still[k]:.1f} s "
                f"(extract.max_constant_s = {e.max_constant_s:g}): a stuck sensor"
            )
    return {c: int(v.sum()) for c, v in counts.items()}, warnings
