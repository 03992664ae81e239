"""Tunnel segmentation: the route's actions from the 10 Hz commanded speeds.

The reactive family's ``commands`` segmenter (:func:`~lfdpipe.tasks.reactive.segment.
segment_command_stream`) on each episode's ``cmd_vel``, so boundaries are as sharp as
the commands; each 1 Hz decision row takes the segment in force at its time. The
annotation is only compared with the result, at the command rate.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from lfdpipe.tasks.base import Segmentation
from lfdpipe.tasks.reactive.segment import CommandCut, segment_command_stream
from lfdpipe.tasks.tunnel.config import TunnelConfig

__all__ = ["segment_tunnel"]


def segment_tunnel(
    cfg: TunnelConfig, run_dir: Path, feats: pd.DataFrame, ids: dict[int, str]
) -> Segmentation:
    """Segment every episode's commands; each decision row takes the segment in force."""
    s = cfg.segment
    cut = CommandCut(
        "cmd_vel", s.lsp_mps, s.asp_dps, s.min_segment_s, s.uturn_deg, "annotation", s.method
    )
    return segment_command_stream(cut, run_dir, feats, ids)
