"""A vendor's message type and range sensor from a user's own package: an array of ranges.

``vendor_msgs/msg/RangeArray`` - a header and ``float32[] ranges_cm``, one per transducer
in ``[sensor] headings_deg`` order, 0 where a transducer heard no echo - is not a ROS
type lfdpipe knows. Two registrations make it a sensor: the flattener :func:`flatten`
(entry point group ``lfdpipe.flatteners``, named by the type) turns each message into
one row with a ``range_<k>`` column per transducer, in metres; the sensor kind
:data:`KIND` (group ``lfdpipe.sensor_kinds``) reads those columns. The test writes the
same readings as one ``sensor_msgs/Range`` topic per transducer and checks that the
family extracts the same features from both.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from lfdpipe.errors import InputError
from lfdpipe.io.episode import EpisodeSignals
from lfdpipe.io.signals import Columns, IngestContext, base_row
from lfdpipe.tasks.reactive.config import Sensor, SensorKind

#: the vendor's message definition, as the log carries it
MSGDEF = "\n".join(
    [
        "std_msgs/Header header",
        "float32[] ranges_cm",
        "=" * 80,
        "MSG: std_msgs/Header",
        "builtin_interfaces/Time stamp",
        "string frame_id",
        "=" * 80,
        "MSG: builtin_interfaces/Time",
        "int32 sec",
        "uint32 nanosec",
        "",
    ]
)


def flatten(msg: Any, t: int, out: Columns, _: IngestContext) -> None:
    """One row per message: every transducer's range in metres (NaN: no echo)."""
    row = base_row(msg, t)
    for k, r in enumerate(msg.ranges_cm):
        row[f"range_{k}"] = float(r) / 100.0 if r > 0 else math.nan
    out.add(row)


def _read(sensor: Sensor, episode: EpisodeSignals) -> tuple[np.ndarray, np.ndarray]:
    df = episode.require(sensor.signal)
    cols = [f"range_{k}" for k in range(len(sensor.headings))]
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise InputError(f"signal {sensor.signal}: no column {missing[0]!r} (a RangeArray?)")
    return df["t_ns"].to_numpy(dtype=np.int64), df[cols].to_numpy(dtype=np.float64)


KIND = SensorKind("rangearray", _read, lambda sensor: sensor.signal, per_heading="positions_m")
