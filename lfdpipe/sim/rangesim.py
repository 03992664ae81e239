"""A simulated range sensor: beams from their transducers, cones, noise, dropouts.

Any world of :mod:`lfdpipe.sim.worlds` answers "how far along this ray is the first
wall"; :class:`RangeSensorSim` turns that into what a real range sensor reports:

- every beam starts at its transducer (``offsets``, robot frame; a laser's all at the
  centre) along its heading;
- a beam with a cone (``cone_half_deg`` > 0, a sonar's) reports the nearest echo
  anywhere in it: five rays across the cone, the shortest wins - so a sonar facing down
  a corridor still hears the side walls at the cone's edge;
- Gaussian range noise of ``noise_m + noise_rel * range`` (std);
- no echo (NaN) beyond ``max_range_m`` and, after the noise, below ``min_range_m``
  (a sonar's ring-down) or at or beyond ``max_range_m``; with ``dropout`` a beam also
  misses a reading with that probability.

With no cone, no relative noise, no minimum range and no dropout it draws exactly what
the reactive family's closed loop always drew (one Gaussian per beam), so a config that
sets none of them is driven as before, reading for reading.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from lfdpipe.sim.worlds import RangeWorld

__all__ = ["RangeSensorSim", "CONE_RAYS"]

Array = npt.NDArray[np.float64]

#: Rays cast across a cone: its two edges, its axis, and halfway between.
CONE_RAYS = (-1.0, -0.5, 0.0, 0.5, 1.0)


@dataclass(frozen=True)
class RangeSensorSim:
    """The sensor's beams and its imperfections (see the module's docstring).

    Parameters
    ----------
    headings_deg : tuple of float
        Beam headings, robot frame, left positive.
    max_range_m : float
        No echo beyond this.
    offsets_m : tuple of (x, y), optional
        Each beam's origin in the robot frame (empty: all at the robot's centre).
    cone_half_deg, min_range_m, noise_m, noise_rel, dropout : float
        The cone's half-width, the ring-down range, the noise's absolute and relative
        std, the probability of a missed reading.
    """

    headings_deg: tuple[float, ...]
    max_range_m: float
    offsets_m: tuple[tuple[float, float], ...] = ()
    cone_half_deg: float = 0.0
    min_range_m: float = 0.0
    noise_m: float = 0.0
    noise_rel: float = 0.0
    dropout: float = 0.0

    def __post_init__(self) -> None:
        if self.offsets_m and len(self.offsets_m) != len(self.headings_deg):
            raise ValueError(
                f"offsets_m has {len(self.offsets_m)} entries for {len(self.headings_deg)} beams"
            )

    @property
    def plain(self) -> bool:
        """Whether the sensor is an ideal ray per beam with absolute noise only."""
        return (
            self.cone_half_deg == 0.0
            and self.min_range_m == 0.0
            and self.noise_rel == 0.0
            and self.dropout == 0.0
        )

    @functools.cached_property
    def _rays(self) -> tuple[Array, Array | None]:
        """Every ray's heading (rad) and origin: a beam's one, or a cone's fan of five."""
        rad = np.radians(np.asarray(self.headings_deg, dtype=np.float64))
        offsets = np.asarray(self.offsets_m, dtype=np.float64) if self.offsets_m else None
        if self.cone_half_deg == 0.0:
            return rad, offsets
        spread = math.radians(self.cone_half_deg) * np.asarray(CONE_RAYS)
        fan = (rad[:, None] + spread[None, :]).ravel()
        return fan, None if offsets is None else np.repeat(offsets, len(CONE_RAYS), axis=0)

    def true_ranges(self, world: RangeWorld, x: float, y: float, yaw: float) -> Array:
        """Return the noise-free reading of every beam (NaN: no echo within range)."""
        heads, offsets = self._rays
        r = world.ranges(x, y, yaw, heads, self.max_range_m, offsets)
        if self.cone_half_deg == 0.0:
            return r
        r = r.reshape(len(self.headings_deg), len(CONE_RAYS))
        near = np.where(np.isnan(r), np.inf, r).min(axis=1)
        return np.where(np.isfinite(near), near, np.nan)

    def read(
        self, world: RangeWorld, x: float, y: float, yaw: float, rng: np.random.Generator
    ) -> Array:
        """Return one reading of every beam from pose (x, y, yaw): NaN where no echo."""
        return self.measure(self.true_ranges(world, x, y, yaw), rng)

    def measure(self, r: Array, rng: np.random.Generator) -> Array:
        """Return what the sensor reports of the true ranges ``r``: noise, losses."""
        if self.plain:
            return r + rng.normal(0.0, self.noise_m, r.shape)
        r = r + rng.normal(0.0, 1.0, r.shape) * (self.noise_m + self.noise_rel * r)
        with np.errstate(invalid="ignore"):
            lost = ~((r >= self.min_range_m) & (r < self.max_range_m))
        if self.dropout > 0.0:
            lost |= rng.random(r.shape) < self.dropout
        return np.where(lost, np.nan, r)
