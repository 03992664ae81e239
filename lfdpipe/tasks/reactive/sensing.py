"""Range scans of any sensor as one matrix, and the sector features computed from them.

Every range sensor the family reads becomes the same thing: scan times ``t_ns`` of
shape (n_scans,) and ranges of shape (n_scans, n_beams), NaN where a beam saw no echo,
in the beam order of ``Sensor.headings``. :class:`OnlineSectors` then computes the
features scan by scan - each beam averaged over the last ``window`` scans, each sector
reducing its beams - and the optional context flag; ``lfd extract`` runs it over a
logged episode and the closed loop over simulated scans, so offline and online features
are one computation.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import numpy.typing as npt
import pandas as pd
import pyarrow.parquet as pq

from lfdpipe.errors import InputError
from lfdpipe.io.episode import EpisodeSignals
from lfdpipe.io.signals import SonarGeometry
from lfdpipe.signal.resample import hold_previous
from lfdpipe.signal.tunnel_ie import FlagParams, FlagState, flag_step, ring_average
from lfdpipe.tasks.reactive.config import ReactiveExtract, Sector, Sensor, sensor_kind

__all__ = [
    "readings_from_episode", "clean_ranges", "beam_name", "sector_masks",
    "OnlineSectors", "geometry", "ring_geometry", "source_of", "sensor_source",
    "read_laserscan", "read_pointcloud", "read_ranges", "read_table_columns",
]  # fmt: skip

Array = npt.NDArray[np.float64]

#: Two headings closer than this (deg) are the same beam when a scan's layout is checked.
_ANGLE_SLACK_DEG = 0.5


def source_of(episode: EpisodeSignals, signal: str) -> str:
    """Return the raw log a signal of an episode was ingested from (for messages)."""
    path = episode.folder / f"{signal}.parquet"
    try:
        meta = pq.read_schema(path).metadata or {}
    except OSError:
        return str(episode.folder)
    return str(meta.get(b"lfdpipe.source", str(episode.folder).encode()).decode())


def geometry(sensor: Sensor) -> SonarGeometry | None:
    """Return what ``lfd ingest`` needs to read the sensor's signal (its kind's), or None."""
    build = sensor_kind(sensor.kind).geometry
    return None if build is None else build(sensor)


def ring_geometry(sensor: Sensor) -> SonarGeometry:
    """Return the transducer geometry ingest matches a PointCloud ring's points with."""
    return SonarGeometry(
        tuple(p[0] for p in sensor.positions_m),
        tuple(p[1] for p in sensor.positions_m),
        tuple(math.radians(a) for a in sensor.headings_deg),
        math.radians(sensor.angle_tolerance_deg),
    )


def _scan_layout(sensor: Sensor, df: pd.DataFrame, where: str) -> tuple[np.ndarray, Array]:
    t = df["t_ns"].to_numpy(dtype=np.int64)
    starts = np.flatnonzero(np.r_[True, t[1:] != t[:-1]])
    counts = np.diff(np.r_[starts, len(t)])
    angles = np.degrees(df["angle_rad"].to_numpy(dtype=np.float64))
    first, last = angles[starts], angles[starts + counts - 1]
    bad = np.flatnonzero(
        (counts != sensor.beams)
        | (np.abs(first - sensor.angle_min_deg) > _ANGLE_SLACK_DEG)
        | (np.abs(last - sensor.angle_max_deg) > _ANGLE_SLACK_DEG)
    )
    if bad.size:
        i = int(bad[0])
        raise InputError(
            f"{where}: scan {i} has {counts[i]} beams from {first[i]:.1f} to {last[i]:.1f} deg, "
            f"[sensor] expects {sensor.beams} beams from {sensor.angle_min_deg:g} to "
            f"{sensor.angle_max_deg:g} deg"
        )
    ranges = df["range_m"].to_numpy(dtype=np.float64).reshape(len(starts), sensor.beams)
    return t[starts], ranges


def _ring_layout(sensor: Sensor, df: pd.DataFrame, where: str) -> tuple[np.ndarray, Array]:
    ring = df.pivot_table(index="t_ns", columns="sensor_index", values="range_m", dropna=False)
    n = len(sensor.headings_deg)
    if ring.shape[1] and int(ring.columns.max()) >= n:
        raise InputError(
            f"{where}: the ring has {int(ring.columns.max()) + 1} transducers, [sensor] "
            f"headings_deg lists {n}"
        )
    ring = ring.reindex(columns=range(n))
    return ring.index.to_numpy(dtype=np.int64), ring.to_numpy(dtype=np.float64)


def clean_ranges(r: Array, max_range: float) -> Array:
    """Return the ranges with every reading that is no echo as NaN.

    REP 117: a reading that is not finite or not in (0, max_range] is no echo.
    """
    return np.where(np.isfinite(r) & (r > 0) & (r <= max_range), r, np.nan)


def beam_name(sensor: Sensor, k: int) -> str:
    """Name beam ``k`` as the config does: its column, its signal, or its index and heading."""
    name = sensor_kind(sensor.kind).beam
    if name is not None:
        return name(sensor, k)
    if k < len(sensor.headings_deg):
        return f"beam {k} ({sensor.headings_deg[k]:g} deg)"
    return f"beam {k}"


def sensor_source(sensor: Sensor) -> str:
    """Return the signal a message about the sensor names."""
    return sensor_kind(sensor.kind).source(sensor)


def readings_from_episode(sensor: Sensor, episode: EpisodeSignals) -> tuple[np.ndarray, Array]:
    """Return the scan times (ns) and the readings as logged (m; NaN: none logged).

    The sensor's kind reads them (:class:`~lfdpipe.tasks.reactive.config.SensorKind`).

    Returns
    -------
    t_ns : ndarray of shape (n_scans,)
    ranges : ndarray of shape (n_scans, n_beams)

    Raises
    ------
    InputError
        Naming the log and what differs when its layout disagrees with ``[sensor]``, or
        when a signal or column the sensor needs is missing.
    """
    return sensor_kind(sensor.kind).read(sensor, episode)


def read_table_columns(sensor: Sensor, episode: EpisodeSignals) -> tuple[np.ndarray, Array]:
    """Read kind ``table``: the ``columns`` of signal ``table``, one per heading."""
    df = episode.require("table")
    missing = [c for c in sensor.columns if c not in df.columns]
    if missing:
        where = f"{source_of(episode, 'table')}: signal table"
        raise InputError(
            f"{where}: no column {missing[0]!r} ([sensor] columns names it; map it in "
            "[ingest.csv.signals])"
        )
    t = df["t_ns"].to_numpy(dtype=np.int64)
    return t, df[list(sensor.columns)].to_numpy(dtype=np.float64)


def read_laserscan(sensor: Sensor, episode: EpisodeSignals) -> tuple[np.ndarray, Array]:
    """Read kind ``laserscan``: one LaserScan signal, every scan's layout checked."""
    df = episode.require(sensor.signal)
    where = f"{source_of(episode, sensor.signal)}: signal {sensor.signal}"
    for col in ("beam_index", "angle_rad", "range_m"):
        if col not in df.columns:
            raise InputError(f"{where}: not a LaserScan signal (no column {col!r})")
    return _scan_layout(sensor, df, where)


def read_pointcloud(sensor: Sensor, episode: EpisodeSignals) -> tuple[np.ndarray, Array]:
    """Read kind ``pointcloud``: a ring matched to its transducers at ingest."""
    df = episode.require(sensor.signal)
    where = f"{source_of(episode, sensor.signal)}: signal {sensor.signal}"
    if "sensor_index" not in df.columns:
        raise InputError(f"{where}: not a PointCloud ring matched to transducers")
    return _ring_layout(sensor, df, where)


def read_ranges(sensor: Sensor, episode: EpisodeSignals) -> tuple[np.ndarray, Array]:
    """Read kind ``range``: a Range signal per transducer, on the first one's times."""
    tables = [episode.require(s) for s in sensor.signals]
    t0 = tables[0]["t_ns"].to_numpy(dtype=np.int64)
    cols = []
    for s, df in zip(sensor.signals, tables, strict=True):
        if "range_m" not in df.columns:
            raise InputError(f"{source_of(episode, s)}: signal {s}: not a Range signal")
        t = df["t_ns"].to_numpy(dtype=np.int64)
        cols.append(hold_previous(t, df["range_m"].to_numpy(dtype=np.float64), t0, np.nan))
    return t0, np.stack(cols, axis=1).astype(np.float64)


_REDUCE: dict[str, Callable[[Array, Sector], float]] = {
    "min": lambda v, s: float(v.min()),
    "mean": lambda v, s: float(v.mean()),
    "median": lambda v, s: float(np.median(v)),
    "percentile": lambda v, s: float(np.percentile(v, s.percentile)),
}


def sector_masks(headings_deg: npt.ArrayLike, sectors: dict[str, Sector]) -> dict[str, np.ndarray]:
    """Which beams (by heading, deg) fall in each named sector.

    Raises
    ------
    ValueError
        Naming a sector that holds no beam.
    """
    a = np.asarray(headings_deg, dtype=np.float64)
    out = {}
    for name, sec in sectors.items():
        lo, hi = sec.heading_deg
        m = (a >= lo) & (a <= hi)
        if not m.any():
            raise ValueError(f"sector {name!r} [{lo:g}, {hi:g}] deg holds no beam of the sensor")
        out[name] = m
    return out


class OnlineSectors:
    """The family's features computed scan by scan, as the robot does in closed loop.

    :meth:`push` takes each scan as it arrives (shape (n_beams,), NaN = no echo);
    :meth:`decide` averages each beam over the last ``window`` scans, reduces every
    sector and, with the route flag, advances it by one decision.
    """

    def __init__(self, sensor: Sensor, extract: ReactiveExtract) -> None:
        self.window = extract.window
        self.max_range = sensor.max_range_m
        self.sectors = dict(extract.sectors)
        try:
            self.masks = sector_masks(sensor.headings, self.sectors)
        except ValueError as exc:
            raise InputError(f"[extract.sectors] {exc}") from None
        self.flag_rule = extract.flag
        route = extract.flag == "route"
        self.flag_idx = [list(self.sectors).index(s) for s in extract.flag_sectors] if route else []
        self.params = FlagParams.from_config(extract) if route else None
        self.state = FlagState()
        self._scans: list[Array] = []

    @property
    def names(self) -> list[str]:
        """The feature columns, in order: the sectors, then ``flag`` with a flag rule."""
        return list(self.sectors) + (["flag"] if self.params is not None else [])

    def push(self, ranges: npt.ArrayLike) -> None:
        """Add one scan, shape (n_beams,)."""
        self._scans.append(np.asarray(ranges, dtype=np.float64))
        if len(self._scans) > self.window:
            del self._scans[0]

    def _sectors(self) -> list[float]:
        if not self._scans:
            raise ValueError("no scan yet")
        avg = ring_average(np.stack(self._scans), self.max_range)
        return [_REDUCE[s.reducer](avg[self.masks[n]], s) for n, s in self.sectors.items()]

    def decide(self, adapt: Callable[[list[float]], list[float]] | None = None) -> Array:
        """Return the feature vector for a decision now, shape (len(names),).

        ``adapt`` maps the sector values before the flag reads them (a closed loop that
        reads the sectors as the demonstrations' surroundings would give them).
        """
        vals = self._sectors()
        if adapt is not None:
            vals = adapt(vals)
        if self.params is not None:
            fd, ld, rd = (vals[i] for i in self.flag_idx)
            self.state = flag_step(self.state, fd, ld, rd, self.params)
            vals.append(float(self.state.flag))
        return np.asarray(vals, dtype=np.float64)

    def peek(self, adapt: Callable[[list[float]], list[float]] | None = None) -> Array:
        """Return the features now without advancing the flag (a decision between ticks).

        The flag's counters are in decisions at the rate it was learned at; a driver
        that asks for a decision between two ticks (a committed turn just ended) reads
        the sectors now and the flag as the last tick left it.
        """
        vals = self._sectors()
        if adapt is not None:
            vals = adapt(vals)
        if self.params is not None:
            vals.append(float(self.state.flag))
        return np.asarray(vals, dtype=np.float64)

    def nearest(self, name: str) -> float:
        """Return the nearest echo of the last scan in sector ``name`` (m; inf for none)."""
        if not self._scans:
            raise ValueError("no scan yet")
        v = self._scans[-1][self.masks[name]]
        v = v[np.isfinite(v)]
        return float(v.min()) if v.size else math.inf
