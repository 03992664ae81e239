"""``lfd segment``: sub-tasks (skim T1-T3) or route actions (tunnel 1-9) from the signals.

Tunnel: the ``commands`` segmenter runs on each episode's 10 Hz ``cmd_vel`` (so
boundaries are as sharp as the commands), and each 1 Hz decision row takes the segment
in force at its time. Skim: the ``frames`` segmenter runs on the 100 Hz samples and the
episode's task frames; then each sub-task of each demonstration is aligned by DTW
(:mod:`lfdpipe.signal.dtw`) onto the demonstration of median duration, in the frame the
sub-task starts from, and the aligned phase in [0, 1] is stored per sample (``phase``)
for time-driven GMR. The annotation is never read by the rules; it is only compared
with their result: the share of samples whose segment equals the annotation and the
distance of every boundary to the annotated one go to the manifest.

Outputs: ``03_segment/segments.parquet`` (``episode_index, segment_index, label,
action_index, start_frame, end_frame`` (exclusive), ``start_s, end_s, method``) and
``03_segment/features.parquet`` (the extract table plus ``segment``, ``action_index``
and, for skim, ``phase``).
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
from lfdpipe.schemas import SEGMENTS, read_table, write_table
from lfdpipe.segment.rules import Segment, segment_commands, segment_skim
from lfdpipe.signal.dtw import aligned_phase
from lfdpipe.stages._manifest import MANIFEST, file_record, finish_stage, is_up_to_date

__all__ = ["segment", "agreement", "STAGE_DIR", "RELEVANT_START_FRAME"]

STAGE_DIR = "03_segment"

#: The frame each sub-task starts from (its trajectory is aligned in that frame).
RELEVANT_START_FRAME = {"T1": "tp1", "T2": "tp1", "T3": "tp2"}


def agreement(
    labels: np.ndarray, truth: np.ndarray, t_s: np.ndarray, ignore: tuple[str, ...] = ()
) -> dict[str, Any]:
    """Share of samples whose label equals the truth, and boundary offsets (s)."""
    keep = np.array([isinstance(t, str) and t not in ignore for t in truth])
    share = float(np.mean(labels[keep] == truth[keep])) if keep.any() else float("nan")

    def changes(x: np.ndarray) -> list[tuple[float, str]]:
        def real(v: object) -> bool:  # missing labels read back as None or NaN
            return isinstance(v, str) and v not in ignore

        idx = [i for i in range(1, len(x)) if x[i] != x[i - 1] and real(x[i]) and real(x[i - 1])]
        return [(float(t_s[i]), str(x[i])) for i in idx]

    ours, theirs = changes(labels), changes(truth)
    offsets = (
        [round(a - b, 4) for (a, _), (b, _) in zip(ours, theirs, strict=False)]
        if len(ours) == len(theirs)
        else []
    )
    return {
        "agreement": round(share, 5),
        "boundaries": len(ours),
        "true_boundaries": len(theirs),
        "boundary_offsets_s": offsets,
        "max_boundary_error_s": max((abs(o) for o in offsets), default=None),
    }


def _tunnel(cfg: Config, run_dir: Path, feats: pd.DataFrame, eid: str) -> tuple[list[Segment], Any]:
    cmd_path = run_dir / "01_ingest" / eid / "cmd_vel.parquet"
    if not cmd_path.exists():
        raise InputError(f"episode {eid}: no cmd_vel in {cmd_path.parent} (run lfd ingest)")
    cmd = read_table(cmd_path).to_pandas()
    t_cmd = cmd["t_ns"].to_numpy()
    s = cfg.segment
    segs = segment_commands(
        (t_cmd - t_cmd[0]) / 1e9,
        cmd["linear.x"].to_numpy(),
        cmd["angular.z"].to_numpy(),
        s.lsp_mps,
        s.asp_dps,
        s.min_segment_s,
        s.uturn_deg,
    )
    return segs, t_cmd


def plan(cfg: Config, run_dir: Path) -> tuple[Path, list[dict[str, Any]], dict[str, Any]]:
    """Return the stage folder, input records and config this stage would run with."""
    src = run_dir / "02_extract"
    inputs = [file_record(f, run_dir) for f in sorted(src.glob("*.parquet"))]
    if cfg.task == "tunnel":
        cmds = sorted((run_dir / "01_ingest").glob("*/cmd_vel.parquet"))
        inputs += [file_record(f, run_dir) for f in cmds]
    config: dict[str, Any] = {"task": cfg.task, "segment": to_plain(cfg.segment)}
    return run_dir / STAGE_DIR, inputs, config


def segment(cfg: Config, run_dir: Path, force: bool = False) -> dict[str, Any]:
    """Run the segment stage on ``02_extract`` into ``03_segment``; return the manifest."""
    src = run_dir / "02_extract"
    if not (src / "features.parquet").exists():
        raise InputError(f"{src}: no features (run lfd extract first)")
    final, inputs, config = plan(cfg, run_dir)
    if not force and is_up_to_date(final, inputs, config):
        old: dict[str, Any] = json.loads((final / MANIFEST).read_text())
        return old | {"up_to_date": True}
    started = time.perf_counter()
    feats = read_table(src / "features.parquet").to_pandas()
    episodes = read_table(run_dir / "01_ingest" / "episodes.parquet").to_pandas()
    ids = dict(zip(episodes["episode_index"], episodes["episode_id"], strict=True))
    frames = read_table(src / "frames.parquet").to_pandas() if cfg.task == "skim" else None
    seg_rows: list[dict[str, Any]] = []
    labels = np.empty(len(feats), dtype=object)
    action = np.zeros(len(feats), dtype=np.int64)
    phase = np.full(len(feats), np.nan)
    per_episode: dict[str, Any] = {}
    by_task: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for ei, g in feats.groupby("episode_index", sort=True):
        eid = str(ids[int(ei)])
        rows = g.index.to_numpy()
        t_row = g["t_ns"].to_numpy()
        if cfg.task == "tunnel":
            segs, t_cmd = _tunnel(cfg, run_dir, g, eid)
            t0 = int(t_row[0] - round(g["timestamp"].iloc[0] * 1e9))
            bounds_ns = np.array([t_cmd[s.start] for s in segs] + [t_cmd[-1] + 1])
            which = np.clip(np.searchsorted(bounds_ns, t_row, side="right") - 1, 0, len(segs) - 1)
            for k, s in enumerate(segs):
                mask = which == k
                frame_idx = np.flatnonzero(mask)
                seg_rows.append(
                    {
                        "episode_index": int(ei),
                        "segment_index": k,
                        "label": s.label,
                        "action_index": k + 1,
                        "start_frame": int(frame_idx[0]) if frame_idx.size else -1,
                        "end_frame": int(frame_idx[-1] + 1) if frame_idx.size else -1,
                        "start_s": (int(bounds_ns[k]) - t0) / 1e9,
                        "end_s": (int(bounds_ns[k + 1]) - t0) / 1e9,
                        "method": cfg.segment.method,
                    }
                )
            labels[rows] = [segs[k].label for k in which]
            action[rows] = which + 1
            # boundaries measured at the command rate against the annotation stream
            note_path = run_dir / "01_ingest" / eid / "annotation.parquet"
            score: dict[str, Any] = {"segments": len(segs)}
            if note_path.exists():
                note = read_table(note_path).to_pandas()
                t_note = note["t_ns"].to_numpy()
                truth_cmd = np.array([json.loads(d)["action"] for d in note["data"]], dtype=object)[
                    np.clip(np.searchsorted(t_note, t_cmd, side="right") - 1, 0, None)
                ]
                lab_cmd = np.array(
                    [s.label for s in segs for _ in range(s.end - s.start)], dtype=object
                )
                score = agreement(lab_cmd, truth_cmd, (t_cmd - t0) / 1e9) | score
                score["decision_agreement"] = round(
                    float(np.mean(labels[rows] == g["truth"].to_numpy())), 5
                )
            per_episode[eid] = score
        else:
            if frames is None:  # pragma: no cover - read above for skim
                raise InputError(f"{src}: no frames.parquet (run lfd extract)")
            fr = frames[frames["episode_index"] == ei].set_index("frame")
            tp1 = fr.loc[cfg.extract.frames[0], ["x", "y", "z"]].to_numpy(dtype=np.float64)
            tp2 = fr.loc[cfg.extract.frames[1], ["x", "y", "z"]].to_numpy(dtype=np.float64)
            s_ = cfg.segment
            try:
                segs = segment_skim(
                    g["timestamp"].to_numpy(),
                    g[["x", "y", "z"]].to_numpy(),
                    tp1,
                    tp2,
                    cfg.extract.rate_hz,
                    s_.near_m,
                    s_.zinc_band_m,
                    s_.still_mps,
                    s_.cutoff_hz,
                )
            except ValueError as exc:
                raise InputError(f"episode {eid}: {exc}") from None
            ts = g["timestamp"].to_numpy()
            for k, s in enumerate(segs):
                seg_rows.append(
                    {
                        "episode_index": int(ei),
                        "segment_index": k,
                        "label": s.label,
                        "action_index": k + 1,
                        "start_frame": s.start,
                        "end_frame": s.end,
                        "start_s": float(ts[s.start]),
                        "end_s": float(ts[s.end - 1]) + 1.0 / cfg.extract.rate_hz,
                        "method": cfg.segment.method,
                    }
                )
                labels[rows[s.start : s.end]] = s.label
                action[rows[s.start : s.end]] = k + 1
                prefix = RELEVANT_START_FRAME.get(s.label, "tp1")
                local = g[[f"{prefix}.x", f"{prefix}.y", f"{prefix}.z"]].to_numpy()[s.start : s.end]
                by_task.setdefault(s.label, []).append((rows[s.start : s.end], local))
            truth = g["truth"].to_numpy()
            per_episode[eid] = agreement(labels[rows], truth, ts, ignore=("end",))
    for parts in by_task.values():
        ref = sorted(parts, key=lambda p: len(p[0]))[len(parts) // 2][1]
        for rows_, local in parts:
            phase[rows_] = aligned_phase(local, ref)
    out = feats.copy()
    out["segment"] = labels
    out["action_index"] = action
    if cfg.task == "skim":
        out["phase"] = phase
    tmp = run_dir / f".{STAGE_DIR}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        write_table(pa.Table.from_pylist(seg_rows), SEGMENTS, tmp / "segments.parquet")
        table = pa.Table.from_pandas(out, preserve_index=False)
        table = table.replace_schema_metadata({b"lfdpipe.schema_version": b"1"})
        pa.parquet.write_table(table, tmp / "features.parquet", compression="zstd")
        tol = cfg.segment.boundary_tolerance_s
        errs = [v.get("max_boundary_error_s") for v in per_episode.values()]
        shares = [
            v.get("agreement") for v in per_episode.values() if v.get("agreement") is not None
        ]
        summary = {
            "agreement_min": min(shares) if shares else None,
            "agreement_mean": round(float(np.mean(shares)), 5) if shares else None,
            "max_boundary_error_s": max((e for e in errs if e is not None), default=None),
            "boundary_tolerance_s": tol,
            "episodes_with_all_boundaries": sum(1 for e in errs if e is not None),
        }
        manifest = finish_stage(
            tmp,
            final,
            "segment",
            config,
            inputs,
            started,
            metrics={"summary": summary, "episodes": per_episode},
        )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return manifest | {"up_to_date": False}
