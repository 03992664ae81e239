"""PyBullet client lifetime and the few geometry helpers every scene shares."""

from __future__ import annotations

import ctypes
import os
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from lfdpipe.errors import InputError


def _import_quietly() -> Any:
    """Import pybullet with fd 2 silenced.

    Its C code prints its build time on stderr at import, which would break the CLI's
    promise of one stderr line per error.
    """
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 2)
            import pybullet

            ctypes.CDLL(None).fflush(None)  # flush C's stdio while it still points nowhere
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    return pybullet


pb = _import_quietly()

__all__ = ["pb", "bullet_client", "static_box", "set_physics"]


@contextmanager
def bullet_client(gui: bool = False) -> Iterator[int]:
    """Yield a fresh PyBullet physics client (DIRECT unless ``gui``) and disconnect it."""
    cid = pb.connect(pb.GUI if gui else pb.DIRECT)
    if cid < 0:
        raise InputError("PyBullet could not open its window (is there a display?)")
    try:
        pb.resetSimulation(physicsClientId=cid)
        yield cid
    finally:
        pb.disconnect(physicsClientId=cid)


def set_physics(cid: int, time_step_s: float, solver_iterations: int) -> None:
    """Give a client gravity (9.81 m/s^2 down z), its physics step and solver iterations."""
    pb.setGravity(0, 0, -9.81, physicsClientId=cid)
    pb.setPhysicsEngineParameter(
        fixedTimeStep=time_step_s, numSolverIterations=solver_iterations, physicsClientId=cid
    )


def static_box(
    cid: int,
    center: Sequence[float],
    half_extents: Sequence[float],
    rgba: Sequence[float] = (0.5, 0.5, 0.5, 1.0),
    orientation_xyzw: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
) -> int:
    """Create a fixed box body and return its id (quaternion in PyBullet's xyzw order)."""
    col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half_extents, physicsClientId=cid)
    vis = -1
    if pb.getConnectionInfo(physicsClientId=cid).get("connectionMethod") == pb.GUI:
        vis = pb.createVisualShape(
            pb.GEOM_BOX, halfExtents=half_extents, rgbaColor=rgba, physicsClientId=cid
        )
    return int(
        pb.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=col,
            baseVisualShapeIndex=vis,
            basePosition=center,
            baseOrientation=orientation_xyzw,
            physicsClientId=cid,
        )
    )
