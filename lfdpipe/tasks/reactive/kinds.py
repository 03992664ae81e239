"""The built-in range sensor kinds of the reactive family (``[sensor] kind``).

Each is a :class:`~lfdpipe.tasks.reactive.config.SensorKind`: how its readings are read
from an ingested episode, which ``[sensor]`` key lists one entry per transducer, how a
message names a beam. A package adds its own kind the same way, in one module, and
registers it in the ``lfdpipe.sensor_kinds`` entry-point group.
"""

from __future__ import annotations

from lfdpipe.tasks.reactive.config import Sensor, SensorKind
from lfdpipe.tasks.reactive.sensing import (
    read_laserscan,
    read_pointcloud,
    read_ranges,
    read_table_columns,
    ring_geometry,
)

__all__ = ["LASERSCAN", "POINTCLOUD", "RANGE", "TABLE"]


def _signal(sensor: Sensor) -> str:
    return sensor.signal


#: one ``sensor_msgs/LaserScan`` signal; ``beams`` from ``angle_min_deg`` to ``angle_max_deg``
LASERSCAN = SensorKind("laserscan", read_laserscan, _signal)
#: a ROSARIA ``sensor_msgs/PointCloud`` ring: a transducer per heading at ``positions_m``
POINTCLOUD = SensorKind(
    "pointcloud", read_pointcloud, _signal, per_heading="positions_m", geometry=ring_geometry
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
