"""The built-in range sensor kinds of the reactive family (``[sensor] kind``).

Each is a :class:`~lfdpipe.tasks.reactive.config.SensorKind`: how its readings are read
from an ingested episode, which ``[sensor]`` key lists one entry per transducer, how a
message names a beam. A package adds its own kind the same way, in one module, and
registers it in the ``lfdpipe.sensor_kinds`` entry-point group.
"""

from __future__ import annotations

import math

import numpy as np

from lfdpipe.tasks.reactive.config import Array, Sensor, SensorKind
from lfdpipe.tasks.reactive.sensing import (
    read_laserscan,
    read_pointcloud,
    read_ranges,
    read_table_columns,
    ring_geometry,
)

__all__ = ["LASERSCAN", "POINTCLOUD", "RANGE", "TABLE", "laserscan_message", "pointcloud_message"]


def _signal(sensor: Sensor) -> str:
    return sensor.signal


def laserscan_message(
    sensor: Sensor, ranges: Array, period_s: float
) -> tuple[str, dict[str, object]]:
    """Return a ``sensor_msgs/LaserScan`` of ``ranges`` (NaN: no echo, sent as inf per REP 117)."""
    return "sensor_msgs/msg/LaserScan", {
        "header": {"frame_id": "base_laser"},
        "angle_min": math.radians(sensor.angle_min_deg),
        "angle_max": math.radians(sensor.angle_max_deg),
        "angle_increment": math.radians(
            (sensor.angle_max_deg - sensor.angle_min_deg) / (sensor.beams - 1)
        ),
        "scan_time": period_s,
        "range_min": 0.05,
        "range_max": sensor.max_range_m,
        "ranges": np.where(np.isnan(ranges), np.inf, ranges).astype(np.float32),
    }


def pointcloud_message(
    sensor: Sensor, ranges: Array, period_s: float
) -> tuple[str, dict[str, object]]:
    """Return a ROSARIA ``sensor_msgs/PointCloud``: a point per transducer that heard an echo.

    A point lies ``range`` along the transducer's heading from its position (robot
    frame); a transducer without an echo publishes no point.
    """
    points = []
    for h, (px, py), r in zip(sensor.headings, sensor.positions_m, ranges, strict=True):
        if math.isfinite(r):
            a = math.radians(h)
            points.append({"x": px + r * math.cos(a), "y": py + r * math.sin(a), "z": 0.0})
    return "sensor_msgs/msg/PointCloud", {"header": {"frame_id": "base_link"}, "points": points}


#: one ``sensor_msgs/LaserScan`` signal; ``beams`` from ``angle_min_deg`` to ``angle_max_deg``
LASERSCAN = SensorKind("laserscan", read_laserscan, _signal, message=laserscan_message)
#: a ROSARIA ``sensor_msgs/PointCloud`` ring: a transducer per heading at ``positions_m``
POINTCLOUD = SensorKind(
    "pointcloud",
    read_pointcloud,
    _signal,
    per_heading="positions_m",
    geometry=ring_geometry,
    message=pointcloud_message,
)
#: one ``sensor_msgs/Range`` signal per transducer (``signals``)
RANGE = SensorKind(
    "range", read_ranges, _signal, per_heading="signals",
    beam=lambda sensor, k: f"signal {sensor.signals[k]!r}",
)  # fmt: skip
#: distance columns of a CSV/Parquet table (``columns`` of signal ``table``)
TABLE = SensorKind(
    "table", read_table_columns, lambda sensor: "table", per_heading="columns",
    beam=lambda sensor, k: f"column {sensor.columns[k]!r}", cells_checked=True,
)  # fmt: skip
