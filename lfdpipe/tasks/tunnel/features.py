"""Tunnel features (paper §II.B, §III): 1 Hz decisions from the sonar ring.

Decisions at ``rate_hz`` (1 Hz) from the mean of the last ``sonar_window`` (10) sonar
scans; ``fd, ld, rd`` per sector and the causal ``flag`` (:mod:`lfdpipe.signal.tunnel_ie`,
the same online code the closed loop runs); ``lsp, asp`` = the command in force at the
decision (previous value); the odometry pose (linear interpolation, for plots);
``truth`` = the annotated action (previous value), for scoring only.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from lfdpipe.errors import InputError
from lfdpipe.io.episode import annotation_labels
from lfdpipe.signal.resample import check_gaps, hold_previous, planar_pose_at
from lfdpipe.signal.tunnel_ie import FlagParams, OnlineIE, sector_masks
from lfdpipe.signal.validity import invalid_stats
from lfdpipe.tasks.tunnel.config import TunnelConfig

__all__ = ["tunnel_features", "flag_params"]


def flag_params(cfg: TunnelConfig) -> FlagParams:
    """Return the flag thresholds of a config (shared with the online policy)."""
    return FlagParams.from_config(cfg.extract)


def _check_transducers(
    t_scan: np.ndarray, ranges: np.ndarray, cfg: TunnelConfig, episode: str
) -> tuple[np.ndarray, np.ndarray]:
    """Return each transducer's invalid share and longest silence (s); refuse a dead one.

    Raises
    ------
    InputError
        Naming the episode and the transducer, past ``max_invalid_fraction`` or
        ``max_invalid_s``: a dead sonar reads as open space.
    """
    e = cfg.extract
    share, silent = invalid_stats(t_scan, ranges)
    dead = np.flatnonzero((share > e.max_invalid_fraction) | (silent > e.max_invalid_s))
    if dead.size:
        k = int(dead[0])
        raise InputError(
            f"episode {episode}: sonar transducer {k} ({cfg.scene.sonar_angles_deg[k]:g} deg) "
            f"gave no valid reading in {share[k]:.0%} of the scans, {silent[k]:.1f} s at most "
            f"(extract.max_invalid_fraction = {e.max_invalid_fraction:g}, max_invalid_s = "
            f"{e.max_invalid_s:g}): a dead sonar reads as open space"
        )
    return share, silent


def _decisions(
    t_scan: np.ndarray, ranges: np.ndarray, t_dec: np.ndarray, cfg: TunnelConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Return (fd, ld, rd) (n, 3) and the flag (n,) at each decision time ``t_dec``.

    The online feature code, scan by scan: what the robot computes in closed loop.
    """
    e = cfg.extract
    masks = sector_masks(
        cfg.scene.sonar_angles_deg,
        {"front": e.front_deg, "left": e.left_deg, "right": e.right_deg},
    )
    ie = OnlineIE(e.sonar_window, e.sonar_max_range_m, masks, flag_params(cfg), e.no_echo)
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
    return dist, flags


def tunnel_features(
    sonar: pd.DataFrame,
    cmd: pd.DataFrame,
    pose: pd.DataFrame | None,
    note: pd.DataFrame | None,
    cfg: TunnelConfig,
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
    n_gaps, longest = check_gaps(t_scan, e.report_gap_s, e.max_gap_s, f"episode {episode}: sonar")
    share, silent = _check_transducers(t_scan, ranges, cfg, episode)
    dup_scans = int(sonar.duplicated(["t_ns", "sensor_index"]).sum())
    period = round(1e9 / e.rate_hz)
    start = t_scan[e.sonar_window - 1]
    t_dec = np.arange(start, t_scan[-1] + 1, period, dtype=np.int64)
    dist, flags = _decisions(t_scan, ranges, t_dec, cfg)
    t_cmd = cmd["t_ns"].to_numpy()
    lsp = hold_previous(t_cmd, cmd["linear.x"].to_numpy(), t_dec, 0.0)
    asp = hold_previous(t_cmd, cmd["angular.z"].to_numpy(), t_dec, 0.0)
    ox = oy = oyaw = np.full(len(t_dec), np.nan)
    if pose is not None and len(pose) > 1:
        ox, oy, oyaw = planar_pose_at(
            pose["t_ns"].to_numpy(), pose["pose.position.x"].to_numpy(),
            pose["pose.position.y"].to_numpy(), pose["pose.orientation.z"].to_numpy(),
            pose["pose.orientation.w"].to_numpy(), t_dec,
        )  # fmt: skip
    t_note, labels = annotation_labels(note, "action")
    truth = hold_previous(t_note, labels, t_dec, None) if len(t_note) else np.full(len(t_dec), None)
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
    stats: dict[str, Any] = {
        "gaps": n_gaps, "longest_gap_s": round(longest, 4), "decisions": len(df)
    }  # fmt: skip
    stats |= {
        "invalid_fraction": [round(float(v), 4) for v in share],
        "invalid_longest_s": round(float(silent.max()), 3),
        "duplicate_scans": dup_scans,
    }
    return df, stats
