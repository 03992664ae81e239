"""The reactive family's simulators, by name: ``[scene] simulator``.

Both answer the two questions a mobile robot's closed loop asks of its world - what the
range sensor reads from a pose, and how far the robot is from the nearest wall - on the
same ``[scene]`` (wall segments and boxes):

- ``world2d`` (:class:`~lfdpipe.sim.world2d.World2D`): exact 2-D geometry in numpy, the
  fast one;
- ``pybullet`` (:class:`~lfdpipe.sim.world_bullet.BulletWorld`): the scene as PyBullet
  bodies, beams by ``rayTestBatch``, the robot a cylinder.
"""

from __future__ import annotations

from collections.abc import Sequence
from types import TracebackType
from typing import Protocol, Self

import numpy as np
import numpy.typing as npt

__all__ = ["SIMULATORS", "RangeWorld", "open_world"]

#: The simulators ``[scene] simulator`` may name.
SIMULATORS = ("world2d", "pybullet")


class RangeWorld(Protocol):
    """What the closed loop, ``lfd synth`` and the demonstrations' scoring need of a world."""

    def ranges(
        self,
        x: float,
        y: float,
        yaw: float,
        headings_rad: npt.ArrayLike,
        max_range: float,
        offsets: npt.ArrayLike | None = None,
    ) -> npt.NDArray[np.float64]:
        """Distance along every beam to the first obstacle, NaN beyond ``max_range``."""
        ...

    def clearance(self, x: float, y: float) -> float:
        """Distance from the robot's centre to the nearest wall."""
        ...

    def close(self) -> None:
        """Release what the world holds."""
        ...

    def __enter__(self) -> Self: ...

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...


def open_world(
    simulator: str,
    walls: Sequence[Sequence[float]],
    boxes: Sequence[Sequence[float]],
    robot_radius_m: float,
) -> RangeWorld:
    """Return the world of a scene in ``simulator`` (one of :data:`SIMULATORS`)."""
    if simulator == "world2d":
        from lfdpipe.sim.world2d import World2D, segments_of

        return World2D(segments_of(walls, boxes))
    if simulator == "pybullet":
        from lfdpipe.sim.world_bullet import BulletWorld

        return BulletWorld(walls, boxes, robot_radius_m)
    raise ValueError(f"simulator {simulator!r} is not one of {', '.join(SIMULATORS)}")
