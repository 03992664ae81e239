"""The mining tunnel as a scene layout of the reactive family (``[scene] layout = "tunnel"``).

The paper's Fig. 5 as wall segments and boxes: the main drift along
+x from the start wall to the junction at ``main_length_m`` and on for
``stub_length_m``, the branch to the left (+y) ending at the muck pile ``branch_length_m``
from the junction, both ``width_m`` wide. The walls are the drifts' inner faces; the
muck pile is its heap and the two lumps before it. The start is on the main drift's
centre line ``start_offset_m`` from the start wall, facing the junction; the waypoints
are the junction and the muck pile, so a lap (``close_loop``) is the inspection route
there and back.
"""

from __future__ import annotations

from collections.abc import Mapping

from lfdpipe.tasks.reactive.layouts import LaidOut, SceneLayout

__all__ = ["TUNNEL"]

#: the narrowest drift a P3-DX can turn about in (m): its length and a margin
_MIN_WIDTH_M = 1.2
#: the longest drift a scene builds (m): longer is a typo, not a mine
_MAX_LENGTH_M = 1000.0


def _build(p: Mapping[str, float]) -> LaidOut:
    L, B, W = p["main_length_m"], p["branch_length_m"], p["width_m"]
    S, d, start = p["stub_length_m"], p["muck_pile_depth_m"], p["start_offset_m"]
    for key in ("main_length_m", "branch_length_m", "stub_length_m"):
        if p[key] > _MAX_LENGTH_M:
            raise ValueError(f"{key} {p[key]:g}: a drift longer than {_MAX_LENGTH_M:g} m")
    if W < _MIN_WIDTH_M:
        raise ValueError(f"width_m {W:g}: a drift narrower than {_MIN_WIDTH_M} m")
    if not (W < L and W < B):
        raise ValueError(f"main_length_m and branch_length_m must exceed width_m {W:g}")
    if not 0 < start < L - W:
        raise ValueError(
            f"start_offset_m {start:g} must lie between the start wall and the junction"
        )
    if S < 0 or d <= 0:
        raise ValueError("stub_length_m must be >= 0 and muck_pile_depth_m > 0")
    w2 = W / 2
    x_end, y_end = L + w2 + S, B + d
    walls = [
        (0.0, -w2, 0.0, w2), (0.0, -w2, x_end, -w2), (0.0, w2, L - w2, w2),
        (L - w2, w2, L - w2, y_end), (L + w2, w2, L + w2, y_end), (L - w2, y_end, L + w2, y_end),
    ]  # fmt: skip
    walls.append((x_end, -w2, x_end, w2))  # the end of the stub (or of the junction)
    if S > 0:
        walls.append((L + w2, w2, x_end, w2))
    boxes = [(L, B + d / 2, W, d), (L - 0.6, B - 0.1, 1.0, 0.2), (L + 0.7, B - 0.05, 0.8, 0.1)]
    return LaidOut(
        walls=tuple(walls),
        boxes=tuple(boxes),
        starts=((start, 0.0, 0.0),),
        waypoints=((L, 0.0, w2), (L, B - 2.5, 2.0)),
    )


#: the tunnel of configs/tunnel.toml's [scene] by default
TUNNEL = SceneLayout(
    "tunnel",
    {
        "main_length_m": 20.0,
        "branch_length_m": 16.0,
        "stub_length_m": 3.0,
        "width_m": 3.0,
        "muck_pile_depth_m": 2.5,
        "start_offset_m": 2.5,
    },
    _build,
)
