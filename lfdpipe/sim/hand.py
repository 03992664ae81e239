"""An operator's hand moving a tool: minimum-jerk strokes, tremor, a slow drift.

The hand of a person teleoperating an arm (through a haptic device, a space mouse): it
moves the tool along minimum-jerk strokes between poses (x, y, z, yaw, tilt) at the
speed it means to, with a tremor - a sum of three sinusoids near ``tremor_hz`` of
amplitude ``tremor_m`` per axis, seeded - on the position, and, where it holds a level
along a stroke, a slow drift of the height of amplitude ``drift_m`` that builds up and
fades with the stroke. The skim's operator (:mod:`lfdpipe.sim.teleop_skim`) moves the
scoop so; the frame-skill family's demonstrator adds the tremor to its moves
(``[operator] tremor_m``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["Pose", "Stroke", "Hand", "move", "min_jerk_s"]

#: A tool pose of the operator's hand: x, y, z (m), yaw and tilt (rad).
Pose = tuple[float, float, float, float, float]


@dataclass(frozen=True)
class Stroke:
    """One minimum-jerk stroke of the hand: pose (x, y, z, yaw, tilt) to pose."""

    start: Pose
    end: Pose
    duration_s: float
    label: str


def move(
    a: Pose,
    b: Pose,
    speed: float,
    label: str,
    min_s: float = 0.6,
) -> Stroke:
    """Return the stroke from ``a`` to ``b`` at ``speed`` (m/s; turning counts 5 cm/rad)."""
    dist = math.dist(a[:3], b[:3]) + 0.05 * abs(b[3] - a[3]) + 0.05 * abs(b[4] - a[4])
    return Stroke(a, b, max(min_s, dist / speed), label)


def min_jerk_s(s: float) -> float:
    """Return the minimum-jerk progress (0 to 1) at the stroke's time fraction ``s``."""
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


class Hand:
    """Tremor and height drift of the operator's hand (smooth, seeded).

    The tremor: per axis three sinusoids at ``tremor_hz`` times U(0.7, 1.3), random
    phases and weights, their weighted mean scaled to ``tremor_m``; the drift: two slow
    sinusoids (0.12-0.3 Hz) of 60 % and 40 % of ``drift_m``. Every draw is made here, in
    this order, from ``rng``.
    """

    def __init__(
        self, tremor_m: float, tremor_hz: float, drift_m: float, rng: np.random.Generator
    ) -> None:
        self.amp = tremor_m
        self.freq = tremor_hz * rng.uniform(0.7, 1.3, (3, 3))
        self.phase = rng.uniform(0, 2 * math.pi, (3, 3))
        self.weight = rng.uniform(0.3, 1.0, (3, 3))
        self.drift = drift_m
        self.drift_f = rng.uniform(0.12, 0.3, 2)
        self.drift_p = rng.uniform(0, 2 * math.pi, 2)

    def tremor(self, t: float) -> npt.NDArray[np.float64]:
        """Return the tremor's offset (m, x y z) at the hand's time ``t`` (s)."""
        w = np.sin(2 * math.pi * self.freq * t + self.phase) * self.weight
        return np.asarray(self.amp * w.sum(axis=1) / self.weight.sum(axis=1), dtype=np.float64)

    def along(
        self, stroke: Stroke, i: int, n: int, t: float, raking: bool
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Return the hand's target position and intended pose at step ``i`` of ``n``.

        Minimum jerk from the stroke's start to its end, the tremor at time ``t`` on the
        position and, ``raking`` (holding a level along the stroke: the skim's T2), the
        height drift, fading in and out with the stroke, so holding still is still.
        """
        a, b = np.asarray(stroke.start), np.asarray(stroke.end)
        pose = a + (b - a) * min_jerk_s((i + 1) / n)
        target = pose[:3] + self.tremor(t)
        if raking:
            target[2] += self.height_drift(t) * math.sin(math.pi * (i + 1) / n)
        return target, pose

    def height_drift(self, t: float) -> float:
        """Return the height drift (m) at the hand's time ``t`` (s)."""
        return float(
            self.drift * 0.6 * math.sin(2 * math.pi * self.drift_f[0] * t + self.drift_p[0])
            + self.drift * 0.4 * math.sin(2 * math.pi * self.drift_f[1] * t + self.drift_p[1])
        )
