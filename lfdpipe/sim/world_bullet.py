"""The reactive family's world in PyBullet: the same queries as :class:`World2D`.

``[scene]`` becomes one fixed body: each wall segment a vertical box
:data:`WALL_THICKNESS_M` thick and :data:`WALL_HEIGHT_M` tall centred on the segment,
each box of ``boxes`` a solid box. The range sensor's beams are cast with
``rayTestBatch`` at :data:`SENSOR_Z_M`; the robot's footprint is a cylinder of the
robot's radius, and its clearance comes from ``getClosestPoints`` against the scene (a
collision shape placed at the pose, not a body, so the beams never hit the robot). The
clearance is reported as World2D's is, from the robot's centre (the cylinder's gap plus
its radius), so the collision rule "clearance below the robot's radius" reads the same
in both.

Against :class:`~lfdpipe.sim.world2d.World2D` on the same scene the ranges differ by
the walls' thickness (a beam meets a wall's face, half a thickness before its centre
line, more at grazing incidence) and by Bullet's float precision: ``tests/sim/
test_world_bullet.py`` holds them within its stated tolerances, and ``make bench``
(``bench_reactive_world.py``) measures the decisions of a fitted policy on both along
one path and the time per scan.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from types import TracebackType

import numpy as np
import numpy.typing as npt

from lfdpipe.errors import InputError
from lfdpipe.sim._bullet import pb

__all__ = ["BulletWorld", "WALL_THICKNESS_M", "WALL_HEIGHT_M", "SENSOR_Z_M"]

Array = npt.NDArray[np.float64]

#: Thickness of a wall segment's box (m): thin against any range noise, thick enough for
#: Bullet's box-against-cylinder distance to stay exact.
WALL_THICKNESS_M = 1e-4
#: Height of walls and boxes (m).
WALL_HEIGHT_M = 1.0
#: Height of the range sensor's beams and of the robot cylinder's centre (m).
SENSOR_Z_M = 0.3
_ROBOT_HEIGHT_M = 0.4


class BulletWorld:
    """Walls and boxes as one PyBullet body, a range sensor and a cylindrical robot.

    Parameters
    ----------
    walls : sequence of ``[x0, y0, x1, y1]``
        Wall segments (m, world frame).
    boxes : sequence of ``[cx, cy, w, h]``
        Solid rectangles, axis-aligned.
    robot_radius_m : float
        Radius of the robot's footprint.

    The world owns a DIRECT physics client; close it (or use the world as a context
    manager) when done.
    """

    def __init__(
        self,
        walls: Sequence[Sequence[float]],
        boxes: Sequence[Sequence[float]],
        robot_radius_m: float,
    ) -> None:
        if not (walls or boxes):
            raise ValueError("a world needs walls or boxes")
        self.cid = int(pb.connect(pb.DIRECT))
        if self.cid < 0:
            raise InputError("PyBullet could not start a physics client")
        self.radius = float(robot_radius_m)
        half, pos, orn = [], [], []
        h2 = WALL_HEIGHT_M / 2
        for x0, y0, x1, y1 in walls:
            length = math.hypot(x1 - x0, y1 - y0)
            yaw = math.atan2(y1 - y0, x1 - x0)
            half.append((length / 2, WALL_THICKNESS_M / 2, h2))
            pos.append(((x0 + x1) / 2, (y0 + y1) / 2, h2))
            orn.append(pb.getQuaternionFromEuler((0.0, 0.0, yaw), physicsClientId=self.cid))
        for cx, cy, w, h in boxes:
            half.append((w / 2, h / 2, h2))
            pos.append((cx, cy, h2))
            orn.append((0.0, 0.0, 0.0, 1.0))
        col = pb.createCollisionShapeArray(
            [pb.GEOM_BOX] * len(half),
            halfExtents=half,
            collisionFramePositions=pos,
            collisionFrameOrientations=orn,
            physicsClientId=self.cid,
        )
        self.body = int(pb.createMultiBody(0.0, col, -1, (0.0, 0.0, 0.0), physicsClientId=self.cid))
        self._robot = int(
            pb.createCollisionShape(
                pb.GEOM_CYLINDER,
                radius=self.radius,
                height=_ROBOT_HEIGHT_M,
                physicsClientId=self.cid,
            )
        )
        xs = [v for w in walls for v in (w[0], w[2])]
        xs += [v for b in boxes for v in (b[0] - b[2] / 2, b[0] + b[2] / 2)]
        ys = [v for w in walls for v in (w[1], w[3])]
        ys += [v for b in boxes for v in (b[1] - b[3] / 2, b[1] + b[3] / 2)]
        #: farther than any wall from any point near the scene: getClosestPoints' horizon
        self._horizon = 2.0 * math.hypot(max(xs) - min(xs), max(ys) - min(ys)) + 1.0

    def ranges(
        self,
        x: float,
        y: float,
        yaw: float,
        headings_rad: npt.ArrayLike,
        max_range: float,
        offsets: npt.ArrayLike | None = None,
    ) -> Array:
        """Distance along every beam to the first wall or box, NaN beyond ``max_range``.

        Parameters and result as :meth:`World2D.ranges`.
        """
        h = np.asarray(headings_rad, dtype=np.float64) + yaw
        c, s = math.cos(yaw), math.sin(yaw)
        o = np.zeros((len(h), 2)) if offsets is None else np.asarray(offsets, dtype=np.float64)
        px = x + c * o[:, 0] - s * o[:, 1]
        py = y + s * o[:, 0] + c * o[:, 1]
        z = np.full(len(h), SENSOR_Z_M)
        starts = np.stack([px, py, z], axis=1)
        ends = np.stack([px + max_range * np.cos(h), py + max_range * np.sin(h), z], axis=1)
        hits = pb.rayTestBatch(starts.tolist(), ends.tolist(), physicsClientId=self.cid)
        frac = np.array([hit[2] if hit[0] >= 0 else np.nan for hit in hits], dtype=np.float64)
        return frac * max_range

    def clearance(self, x: float, y: float) -> float:
        """Distance from the robot's centre at (x, y) to the nearest wall or box face.

        Below the robot's radius the cylinder touches the scene (negative gaps are
        penetration depths, so the value keeps falling inside a wall).
        """
        points = pb.getClosestPoints(
            bodyA=self.body,
            bodyB=-1,
            distance=self._horizon,
            collisionShapeB=self._robot,
            collisionShapePositionB=(x, y, SENSOR_Z_M),
            physicsClientId=self.cid,
        )
        if not points:
            return math.inf
        return min(float(p[8]) for p in points) + self.radius

    def close(self) -> None:
        """Disconnect the physics client (once)."""
        if self.cid >= 0:
            pb.disconnect(physicsClientId=self.cid)
            self.cid = -1

    def __enter__(self) -> BulletWorld:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
