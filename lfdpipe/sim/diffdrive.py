"""A differential-drive base: pose, velocities, and how it follows a command.

Two responses, as a base's controller gives them:

- a first-order lag (``tau_s``): the velocities approach the command by
  ``1 - exp(-dt / tau)`` each step - a base whose motor controller has a time constant;
- acceleration limits (``acc_mps2``, ``ang_acc_dps2`` > 0): the velocities move towards
  the command by at most the limit times ``dt`` - ARIA's P3-DX, whose firmware ramps
  its wheel speeds.

Wheel slip multiplies the commanded velocities; the heading turns first and the base
then moves along the new heading, each step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["DiffDrive", "TAU_S"]

#: The default time constant (s) of the first-order response.
TAU_S = 0.2


def _approach(v: float, target: float, step: float) -> float:
    return v + max(-step, min(step, target - v))


@dataclass
class DiffDrive:
    """A differential-drive base at (x, y, yaw) with forward speed ``v`` and turn rate ``w``."""

    x: float
    y: float
    yaw: float
    v: float = 0.0
    w: float = 0.0
    tau_s: float = TAU_S
    acc_mps2: float = 0.0
    ang_acc_dps2: float = 0.0

    @property
    def ramped(self) -> bool:
        """Whether the base follows commands within acceleration limits (else a lag)."""
        return self.acc_mps2 > 0.0 and self.ang_acc_dps2 > 0.0

    def braking_s(self) -> float:
        """Return the time the base takes to stop from its forward speed now."""
        return abs(self.v) / self.acc_mps2 if self.ramped else self.tau_s

    def brake_mps2(self) -> float:
        """Return the constant deceleration that stops the base as soon as it does."""
        return self.acc_mps2 if self.ramped else max(abs(self.v), 1e-3) / (2 * self.tau_s)

    def step(self, v_cmd: float, w_cmd: float, dt: float, slip: tuple[float, float]) -> None:
        """Advance ``dt`` seconds towards the command (m/s, rad/s) with wheel slip factors."""
        if self.ramped:
            self.v = _approach(self.v, v_cmd * slip[0], self.acc_mps2 * dt)
            self.w = _approach(self.w, w_cmd * slip[1], math.radians(self.ang_acc_dps2) * dt)
        else:
            a = 1.0 - math.exp(-dt / self.tau_s)
            self.v += a * (v_cmd * slip[0] - self.v)
            self.w += a * (w_cmd * slip[1] - self.w)
        self.yaw = (self.yaw + self.w * dt + math.pi) % (2 * math.pi) - math.pi
        self.x += self.v * math.cos(self.yaw) * dt
        self.y += self.v * math.sin(self.yaw) * dt
