"""A range sensor kind from a user's own package: a table of distances in centimetres.

Registered by the test through the ``lfdpipe.sensor_kinds`` entry-point group; it reads
the ``columns`` of the ``table`` signal as the built-in ``table`` kind does and turns
centimetres into metres, so its features must equal the built-in kind's on the same data
written in metres.
"""

from __future__ import annotations

import numpy as np

from lfdpipe.io.episode import EpisodeSignals
from lfdpipe.tasks.reactive.config import Sensor, SensorKind
from lfdpipe.tasks.reactive.sensing import read_table_columns


def _read(sensor: Sensor, episode: EpisodeSignals) -> tuple[np.ndarray, np.ndarray]:
    t, cm = read_table_columns(sensor, episode)
    return t, cm / 100.0


KIND = SensorKind(
    "table_cm", _read, lambda sensor: "table", per_heading="columns",
    beam=lambda sensor, k: f"column {sensor.columns[k]!r} (cm)", cells_checked=True,
)  # fmt: skip
#: registered under the name "not_it": the registry refuses a kind whose name differs
WRONG = KIND
