"""The decision window the policy picks itself (``fit.select_window``).

The window - how many scans each beam is averaged over before the sectors reduce it
(``extract.window``) - sets how much the policy smooths the sensor's noise against how
late it sees a change: a per-action GMM on the corridor's laser was 0.844 accurate
averaging 1 scan, 0.859 at 2, 0.878 at 3 and 0.883 at 5 (leave-one-lap-out, k_max 8).
It is a property of the features, so each window tried is the extract's work again:
:func:`window_tables` computes the segmented features of every ingested episode at
each window, as ``lfd extract`` and ``lfd segment`` would with that window, and puts
them on the same decisions (those of the largest window, whose first decision comes
last), so their held-out accuracies are counted over the same rows.

The model records the window it was fitted at (``settings.window``);
:func:`model_config` is the config a consumer of the model drives with - the closed
loop averages as many scans as the model's features did.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from lfdpipe.errors import InputError
from lfdpipe.executor import map_ordered
from lfdpipe.io.episode import EpisodeSignals
from lfdpipe.schemas import read_table
from lfdpipe.tasks.reactive.config import ReactiveConfig
from lfdpipe.tasks.reactive.features import reactive_features
from lfdpipe.tasks.reactive.segment import segment_reactive

__all__ = ["at_window", "at_inputs", "model_config", "window_tables", "segmented_at"]


def at_window(cfg: ReactiveConfig, window: int) -> ReactiveConfig:
    """Return ``cfg`` with ``extract.window`` = ``window`` (itself if it already is)."""
    if cfg.extract.window == window:
        return cfg
    return dataclasses.replace(cfg, extract=dataclasses.replace(cfg.extract, window=window))


def at_inputs(cfg: ReactiveConfig, window: int, context: int) -> ReactiveConfig:
    """Return ``cfg`` at a decision window and temporal context (``fit.context``)."""
    out = at_window(cfg, window)
    if out.fit.context == context:
        return out
    return dataclasses.replace(out, fit=dataclasses.replace(out.fit, context=context))


def model_config(cfg: ReactiveConfig, settings: object) -> ReactiveConfig:
    """Return the config a model fitted with ``settings`` (its ``model.json``'s) drives with.

    A model whose settings chose a decision window and a temporal context averages that
    many scans and remembers that many decisions; any other drives with the config's.
    """
    if not isinstance(settings, dict):
        return cfg
    window, context = settings.get("window"), settings.get("context")
    return at_inputs(
        cfg,
        window if isinstance(window, int) else cfg.extract.window,
        context if isinstance(context, int) else cfg.fit.context,
    )


@dataclass(frozen=True)
class _Episode:
    """One ingested episode's decisions at a window (pickled to a worker)."""

    cfg: ReactiveConfig
    episode_id: str
    index: int
    src: Path
    first_after: int


def _features(job: _Episode) -> pd.DataFrame:
    ep = EpisodeSignals(job.episode_id, job.src / job.episode_id)
    table, _ = reactive_features(job.cfg, ep, job.first_after)
    table.insert(0, "episode_index", job.index)
    return table


def segmented_at(
    cfg: ReactiveConfig, run_dir: Path, episodes: Iterable[int], first_after: int = 0
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Return the segmented features and the segments of ``episodes`` at ``cfg``'s window.

    What ``lfd extract`` and ``lfd segment`` write for those episodes of
    ``<run_dir>/01_ingest`` (the features' ``segment`` and ``action_index`` columns),
    the first decision once ``first_after`` scans have come if that is later than the
    window.
    """
    src = run_dir / "01_ingest"
    listed = read_table(src / "episodes.parquet").to_pandas()
    wanted = {int(e) for e in episodes}
    ids = {
        int(i): str(e) for i, e in zip(listed["episode_index"], listed["episode_id"], strict=True)
    }
    missing = sorted(wanted - set(ids))
    if missing:
        raise InputError(f"{src / 'episodes.parquet'}: no episode {missing[0]} of the features")
    jobs = [_Episode(cfg, ids[i], i, src, first_after) for i in sorted(wanted)]
    tables = map_ordered(_features, jobs, cfg.executor, f"episodes at window {cfg.extract.window}")
    feats = pd.concat(tables, ignore_index=True)
    feats.insert(3, "index", np.arange(len(feats), dtype=np.int64))
    seg = segment_reactive(cfg, run_dir, feats, ids)
    feats["segment"] = seg.labels
    feats["action_index"] = seg.action_index
    for name, values in seg.columns.items():
        feats[name] = values
    return feats, pd.DataFrame(seg.segments)


def window_tables(
    cfg: ReactiveConfig, run_dir: Path, windows: Iterable[int], episodes: Iterable[int]
) -> dict[int, pd.DataFrame]:
    """Return the segmented features at each window, all on the largest window's decisions.

    Raises
    ------
    InputError
        When the windows' decisions disagree in their demonstrated actions (they are
        the same decisions; an action cut by its own timing could differ).
    """
    ws = sorted(set(windows))
    eps = sorted({int(e) for e in episodes})
    out = {w: segmented_at(at_window(cfg, w), run_dir, eps, ws[-1])[0] for w in ws}
    ref = out[ws[-1]]["segment"].astype(str).to_numpy()
    for w, table in out.items():
        if len(table) != len(ref) or (table["segment"].astype(str).to_numpy() != ref).any():
            raise InputError(
                f"fit.select_window: the decisions at window {w} are labelled otherwise than "
                f"at window {ws[-1]} (segment.min_segment_s cuts them by time): choose the "
                "window by hand (extract.window)"
            )
    return out
