"""A tiny lfdpipe task from outside the package: a range sensor and a commanded speed.

It is what a user's own plugin looks like: its own config sections, a CSV of its data,
features, a segmenter, a GMM fit and a report row, registered through the
``lfdpipe.tasks`` entry point (see ``tests/tasks/test_plugin.py``). It has no simulator:
reproduce and improve are ``n/a``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa

from lfdpipe.config import Config, ExtractBase, FitBase, SegmentBase
from lfdpipe.io.episode import EpisodeSignals
from lfdpipe.models.gmm import fit_gmm
from lfdpipe.schemas import FEATURES_COMMON
from lfdpipe.signal.resample import check_gaps, hold_previous
from lfdpipe.tasks import EpisodeFeatures, HeadlineRow, Segmentation, Task

FEATURES = pa.schema([*FEATURES_COMMON, ("range", pa.float64()), ("speed", pa.float64())])


@dataclass(frozen=True)
class TinyExtract(ExtractBase):
    """Resampling of the table to ``rate_hz``."""


@dataclass(frozen=True)
class TinySegment(SegmentBase):
    """Slow and fast stretches of the commanded speed."""

    method: str = "speed"
    fast_mps: float = field(default=0.5, metadata={"gt": 0.0})


@dataclass(frozen=True)
class TinyFit(FitBase):
    """A GMM over [range, speed]."""

    k: int = field(default=2, metadata={"ge": 1, "le": 8})


@dataclass(frozen=True)
class TinyConfig(Config):
    """The tiny task's config."""

    extract: TinyExtract
    segment: TinySegment
    fit: TinyFit


class TinyTask(Task[TinyConfig]):
    """Range -> speed, learned as one GMM; no simulator."""

    name = "tiny"
    description = "a range sensor and a commanded speed (test plugin)"
    config_class = TinyConfig
    stages = ("ingest", "extract", "segment", "fit", "report")
    features_schema = FEATURES

    def features(self, cfg: Config, episode: EpisodeSignals) -> EpisodeFeatures:
        c = self.config(cfg)
        table = episode.require("table")
        t = table["t_ns"].to_numpy(dtype=np.int64)
        gaps, longest = check_gaps(t, c.extract.report_gap_s, c.extract.max_gap_s, "table")
        clock = np.arange(t[0], t[-1] + 1, round(1e9 / c.extract.rate_hz), dtype=np.int64)
        df = pd.DataFrame(
            {
                "frame_index": np.arange(len(clock), dtype=np.int64),
                "timestamp": (clock - t[0]) / 1e9,
                "t_ns": clock,
                "range": np.interp(clock, t, table["range"].to_numpy()),
                "speed": hold_previous(t, table["speed"].to_numpy(), clock, 0.0).astype(float),
            }
        )
        return EpisodeFeatures(df, {"samples": len(df), "gaps": gaps, "longest_gap_s": longest})

    def segment(
        self, cfg: Config, run_dir: Path, features: pd.DataFrame, episode_ids: dict[int, str]
    ) -> Segmentation:
        c = self.config(cfg)
        labels = np.where(features["speed"] > c.segment.fast_mps, "fast", "slow").astype(object)
        action = np.zeros(len(features), dtype=np.int64)
        rows: list[dict[str, Any]] = []
        for ei, g in features.groupby("episode_index", sort=True):
            lab = labels[g.index.to_numpy()]
            starts = np.flatnonzero(np.r_[True, lab[1:] != lab[:-1]])
            ends = np.r_[starts[1:], len(lab)]
            ts = g["timestamp"].to_numpy()
            for k, (a, b) in enumerate(zip(starts, ends, strict=True)):
                action[g.index[a:b]] = k + 1
                rows.append(
                    {
                        "episode_index": int(str(ei)), "segment_index": k, "label": str(lab[a]),
                        "action_index": k + 1, "start_frame": int(a), "end_frame": int(b),
                        "start_s": float(ts[a]), "end_s": float(ts[b - 1]), "method": "speed",
                    }
                )  # fmt: skip
        if os.environ.get("TINYTASK_BREAK") == "segment_times":  # check_task must catch it
            for r in rows:
                r["start_s"], r["end_s"] = r["end_s"] + 1.0, r["start_s"]
        return Segmentation(rows, labels, action)

    def fit(
        self, cfg: Config, run_dir: Path, features: pd.DataFrame, parent: dict[str, Any] | None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        c = self.config(cfg)
        if os.environ.get("TINYTASK_FIT_LOG"):  # the tests count the fits this way
            with open(os.environ["TINYTASK_FIT_LOG"], "a") as log:
                log.write(f"k={c.fit.k}\n")
        X = features[["range", "speed"]].to_numpy(dtype=np.float64)
        gm = fit_gmm(X, c.fit.k, c.fit.seed, c.fit.reg_covar, c.fit.max_iter, c.fit.tol)
        arrays = {"weights": gm.weights, "means": gm.means, "covariances": gm.covariances}
        meta = {"kind": "gmm", "features": ["range", "speed"], "metrics": {"bic": gm.bic}}
        return arrays, meta

    def headline(self, cfg: Config, metrics: dict[str, Any]) -> list[HeadlineRow]:
        samples = metrics.get("fit", {}).get("training", {}).get("samples")
        return [("training samples", str(samples), "-", "every sample of every episode")]
