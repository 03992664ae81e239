"""The mining-tunnel scene: drift walls, muck pile, the P3-DX body and its sonar ring.

Map (world frame, metres, z up). The main drift runs along +x from the start wall at
``x = 0`` to the junction centred at ``x = L`` (``main_length_m``) and continues
``stub_length_m`` past it; the branch leaves the junction to the left (+y) and ends at
the muck-pile face at ``y = B`` (``branch_length_m``). Both drifts are ``width_m``
wide. This is the route of the paper's Fig. 5: the junction and the two dead ends are
where similar sonar states call for different actions.

The robot is driven kinematically (a unicycle); PyBullet does what it is good at here:
the sonar ray casts (``rayTestBatch``) and the body-against-wall collision checks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from lfdpipe.sim._bullet import pb, static_box
from lfdpipe.sim.tunnel_params import TunnelScene

__all__ = ["TunnelWorld", "SonarReading", "heading_of_drift"]

_WALL = 0.3  # wall thickness


@dataclass(frozen=True)
class SonarReading:
    """One scan: the transducers that returned an echo and their ranges.

    ``index`` holds transducer numbers (ARIA order), ``range_m`` the distance from the
    transducer along its axis, ``x_m``/``y_m`` the echo point in the robot frame.
    """

    index: npt.NDArray[np.int64]
    range_m: npt.NDArray[np.float64]
    x_m: npt.NDArray[np.float64]
    y_m: npt.NDArray[np.float64]


def heading_of_drift(name: str) -> float:
    """Heading (rad) of travel along a drift: ``main_out``, ``branch_out``, ..."""
    return {
        "main_out": 0.0,
        "branch_out": math.pi / 2,
        "branch_in": -math.pi / 2,
        "main_in": math.pi,
    }[name]


class TunnelWorld:
    """Walls, muck pile and robot body in one PyBullet client.

    Parameters
    ----------
    cid : int
        PyBullet physics client id.
    scene : TunnelScene
        Geometry and sensor parameters.
    """

    def __init__(self, cid: int, scene: TunnelScene) -> None:
        self.cid = cid
        self.scene = scene
        L, B, W = scene.main_length_m, scene.branch_length_m, scene.width_m
        S, H = scene.stub_length_m, scene.wall_height_m
        w2, h2, t2 = W / 2, H / 2, _WALL / 2
        x_end = L + w2 + S
        y_end = B + scene.muck_pile_depth_m
        boxes: list[tuple[tuple[float, float, float], tuple[float, float, float]]] = [
            # start wall, behind x = 0
            ((-t2, 0.0, h2), (t2, w2 + _WALL, h2)),
            # right wall of the main drift, y = -W/2
            ((x_end / 2, -w2 - t2, h2), (x_end / 2 + _WALL, t2, h2)),
            # left wall of the main drift, before and after the junction
            (((L - w2) / 2, w2 + t2, h2), ((L - w2) / 2, t2, h2)),
            # end of the stub
            ((x_end + t2, 0.0, h2), (t2, w2 + _WALL, h2)),
            # branch walls, x = L -/+ W/2, from the main drift to behind the muck pile
            ((L - w2 - t2, (w2 + y_end) / 2, h2), (t2, (y_end - w2) / 2, h2)),
            ((L + w2 + t2, (w2 + y_end) / 2, h2), (t2, (y_end - w2) / 2, h2)),
            # back wall of the branch
            ((L, y_end + t2, h2), (w2 + _WALL, t2, h2)),
        ]
        if S > 0:
            boxes.append(((L + w2 + S / 2, w2 + t2, h2), (S / 2 + t2, t2, h2)))
        else:
            boxes.append(((L + w2 + t2, w2 + t2, h2), (t2, t2, h2)))
        self.walls = [static_box(cid, c, e, (0.45, 0.4, 0.35, 1)) for c, e in boxes]
        # the muck pile: a main heap and two smaller lumps, so echoes are not a flat wall
        d = scene.muck_pile_depth_m
        self.muck = [
            static_box(cid, (L, B + d / 2, 0.9), (w2, d / 2, 0.9), (0.3, 0.25, 0.2, 1)),
            static_box(cid, (L - 0.6, B - 0.1, 0.3), (0.5, 0.1, 0.3), (0.3, 0.25, 0.2, 1)),
            static_box(cid, (L + 0.7, B - 0.05, 0.25), (0.4, 0.05, 0.25), (0.3, 0.25, 0.2, 1)),
        ]
        self.obstacles = self.walls + self.muck
        lx, ly, lz = scene.robot_size_m
        col = pb.createCollisionShape(
            pb.GEOM_BOX, halfExtents=(lx / 2, ly / 2, lz / 2), physicsClientId=cid
        )
        self.robot = int(
            pb.createMultiBody(0.0, col, -1, (scene.start_offset_m, 0, lz / 2), physicsClientId=cid)
        )
        self._sx = np.asarray(scene.sonar_x_m, dtype=np.float64)
        self._sy = np.asarray(scene.sonar_y_m, dtype=np.float64)
        self._sa = np.radians(np.asarray(scene.sonar_angles_deg, dtype=np.float64))
        beam = math.radians(scene.sonar_beam_deg)
        self._offsets = np.array([-beam, -beam / 2, 0.0, beam / 2, beam])
        self._sonar_z = lz * 0.8

    @property
    def start_pose(self) -> tuple[float, float, float]:
        """The robot's start pose (x, y, yaw) on the main drift's centre line."""
        return (self.scene.start_offset_m, 0.0, 0.0)

    def _place(self, x: float, y: float, yaw: float) -> None:
        q = pb.getQuaternionFromEuler((0.0, 0.0, yaw), physicsClientId=self.cid)
        lz = self.scene.robot_size_m[2]
        pb.resetBasePositionAndOrientation(self.robot, (x, y, lz / 2), q, physicsClientId=self.cid)

    def clearance(self, x: float, y: float, yaw: float, horizon: float = 2.0) -> float:
        """Smallest distance (m) from the robot body to any wall or the muck pile.

        Negative values are penetration depths; ``horizon`` caps the search.
        """
        self._place(x, y, yaw)
        best = horizon
        for body in self.obstacles:
            for cp in pb.getClosestPoints(self.robot, body, horizon, physicsClientId=self.cid):
                best = min(best, float(cp[8]))
        return best

    def in_collision(self, x: float, y: float, yaw: float) -> bool:
        """Whether the robot body touches a wall or the muck pile at this pose."""
        # a positive horizon: with none, "no point found" would read as distance 0
        return self.clearance(x, y, yaw, horizon=0.05) <= 0.0

    def sonar(self, x: float, y: float, yaw: float, rng: np.random.Generator) -> SonarReading:
        """Cast the 16-transducer ring from pose (x, y, yaw) and return the echoes.

        Each transducer casts a fan of rays across its beam and reports the nearest echo
        along its axis, as a real sonar reports the first return in its cone. Range noise
        is Gaussian (``sonar_noise_m + sonar_noise_rel * r``); a transducer misses a
        reading with probability ``sonar_dropout`` or when nothing is within range
        (ROSARIA then publishes no point for it).
        """
        sc = self.scene
        c, s = math.cos(yaw), math.sin(yaw)
        ox = x + c * self._sx - s * self._sy
        oy = y + s * self._sx + c * self._sy
        ang = yaw + self._sa[:, None] + self._offsets[None, :]
        n_rays = ang.shape[1]
        fx = np.repeat(ox, n_rays)
        fy = np.repeat(oy, n_rays)
        tx = fx + sc.sonar_max_range_m * np.cos(ang).ravel()
        ty = fy + sc.sonar_max_range_m * np.sin(ang).ravel()
        z = self._sonar_z
        starts = [(float(a), float(b), z) for a, b in zip(fx, fy, strict=True)]
        ends = [(float(a), float(b), z) for a, b in zip(tx, ty, strict=True)]
        hits = pb.rayTestBatch(starts, ends, physicsClientId=self.cid)
        frac = np.array([h[2] if h[0] >= 0 else 1.0 for h in hits]).reshape(16, n_rays)
        r = frac.min(axis=1) * sc.sonar_max_range_m
        r = r + rng.normal(0.0, 1.0, 16) * (sc.sonar_noise_m + sc.sonar_noise_rel * r)
        ok = (frac.min(axis=1) < 1.0) & (r >= sc.sonar_min_range_m) & (r < sc.sonar_max_range_m)
        ok &= rng.random(16) >= sc.sonar_dropout
        idx = np.flatnonzero(ok)
        rr = r[idx]
        px = self._sx[idx] + rr * np.cos(self._sa[idx])
        py = self._sy[idx] + rr * np.sin(self._sa[idx])
        return SonarReading(idx.astype(np.int64), rr, px, py)
