"""One ingested episode's signals (``01_ingest/<episode>/<signal>.parquet``), read on demand."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from lfdpipe.errors import InputError
from lfdpipe.schemas import read_table

__all__ = ["EpisodeSignals", "annotation_labels"]


@dataclass(frozen=True)
class EpisodeSignals:
    """The signals of one ingested episode.

    Attributes
    ----------
    episode_id : str
        The episode's name (its log's path below the input, ``/`` as ``__``).
    folder : Path
        ``01_ingest/<episode_id>``.
    """

    episode_id: str
    folder: Path

    def get(self, signal: str) -> pd.DataFrame | None:
        """Return the signal's table, or None when the log had no such signal."""
        path = self.folder / f"{signal}.parquet"
        if not path.exists():
            return None
        df: pd.DataFrame = read_table(path).to_pandas()
        return df

    def require(self, signal: str) -> pd.DataFrame:
        """Return the signal's table.

        Raises
        ------
        InputError
            Naming the episode and the signal when the log had no such signal.
        """
        df = self.get(signal)
        if df is None:
            raise InputError(
                f"episode {self.episode_id}: no {signal} signal in {self.folder} (run lfd ingest)"
            )
        return df


def annotation_labels(note: pd.DataFrame | None, key: str) -> tuple[np.ndarray, np.ndarray]:
    """Return the times (ns) and labels of an annotation signal.

    Each message is a JSON object (the label under ``key``) or a plain string.

    Returns
    -------
    t_ns : ndarray of shape (n_messages,)
    labels : ndarray of shape (n_messages,), dtype object
    """
    if note is None or note.empty:
        return np.array([], dtype=np.int64), np.array([], dtype=object)
    labels = [str(json.loads(d).get(key, "")) if d.startswith("{") else d for d in note["data"]]
    return note["t_ns"].to_numpy(), np.array(labels, dtype=object)
