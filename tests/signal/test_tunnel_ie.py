from __future__ import annotations

import numpy as np
import pytest

from lfdpipe.signal.tunnel_ie import (
    FlagParams,
    FlagState,
    flag_step,
    flags_from_distances,
    ring_average,
    sector_distances,
    sector_masks,
)


def test_ring_average_ignores_missing_echoes() -> None:
    w = np.array([[1.0, np.nan, np.nan], [3.0, 2.0, np.nan]])
    assert np.allclose(ring_average(w, 5.0), [2.0, 2.0, 5.0])


def test_ring_average_can_count_no_echo_as_the_range_limit() -> None:
    # near the 5 m limit some scans come back at 4.8 m, the others bring no echo
    w = np.array([[4.8, np.nan, np.nan], [np.nan, 2.0, np.nan], [4.8, 2.0, np.nan]])
    assert np.allclose(ring_average(w, 5.0, "skip"), [4.8, 2.0, 5.0])
    assert np.allclose(ring_average(w, 5.0, "range_limit"), [14.6 / 3, 9.0 / 3, 5.0])


def test_sectors() -> None:
    angles = [90, 50, 30, 10, -10, -30, -50, -90]
    masks = sector_masks(angles, {"front": (-15, 15), "left": (75, 105), "right": (-105, -75)})
    avg = np.array([1.1, 9, 9, 3.0, 2.5, 9, 9, 0.7])
    assert np.allclose(sector_distances(avg, masks), [2.5, 1.1, 0.7])
    with pytest.raises(ValueError, match="holds no transducer"):
        sector_masks(angles, {"front": (100, 120)})


def route() -> np.ndarray:
    """Out, stopped at the pile, U-turn, back past the junction, the start wall."""
    rng = np.random.default_rng(2)
    out = np.column_stack([np.linspace(3.4, 2.0, 20), np.full(20, 1.4), np.full(20, 1.4)])
    stop = np.tile([1.4, 1.45, 1.3], (12, 1)) + rng.normal(0, 0.005, (12, 3))
    uturn = np.column_stack([np.linspace(1.3, 3.4, 8), np.linspace(1.3, 4.5, 8), np.full(8, 1.4)])
    # the junction: the front closes but one side is open - not a dead end
    front = np.r_[np.full(10, 3.3), np.full(5, 1.3), np.full(5, 3.3)]
    left = np.r_[np.full(10, 1.4), np.full(5, 4.0), np.full(5, 1.4)]
    back = np.column_stack([front, left, np.full(20, 1.4)])
    wall = np.column_stack([np.linspace(1.6, 1.2, 6), np.full(6, 1.3), np.full(6, 1.5)])
    return np.vstack([out, stop, uturn, back, wall])


def test_flag_follows_the_route() -> None:
    p = FlagParams(close_m=1.7, steady_m=0.06, still_n=2, dwell_n=9, open_m=3.0, side_m=1.8)
    f = flags_from_distances(route(), p)
    assert set(f[:20]) == {0}
    assert f[20 + 2] == 1 and f[20 + 8] == 1  # still for >= 2, < 9 decisions
    assert f[20 + 9] == 2  # the wait is over
    assert set(f[32:38]) == {2} and f[39] == 3  # U-turn until the front opens
    assert set(f[40:60]) == {3}  # the junction (one side open) is not a dead end
    assert set(f[60:]) == {4}  # the start wall is
    assert np.all(np.diff(f) >= 0)


def test_flag_is_causal_and_online_equals_offline() -> None:
    d = route()
    p = FlagParams()
    offline = flags_from_distances(d, p)
    state = FlagState()
    online = []
    for row in d:  # the closed loop: one decision at a time
        state = flag_step(state, *map(float, row), p)
        online.append(state.flag)
    assert np.array_equal(offline, online)
    for k in (5, 25, 45):
        e = d.copy()
        e[k:] += 3.0
        assert np.array_equal(flags_from_distances(e, p)[:k], offline[:k])


def test_a_still_front_between_open_sides_is_no_stop_with_still_side_m() -> None:
    """Turning at a narrow junction the robot faced its corner: fd 1.6 m and steady for
    two decisions, one side 2.1 m away (measured in a 2.7 m drift). A dead end has walls on
    both sides; with ``still_side_m`` the corner is no stop, the muck pile still is."""
    corner = np.array([[3.0, 2.1, 1.2]] * 2 + [[1.6, 2.1, 1.2]] * 4)
    muck_pile = np.array([[3.0, 1.3, 1.3]] * 2 + [[1.6, 1.3, 1.3]] * 4)
    plain = FlagParams()
    walls = FlagParams(still_side_m=1.8)
    assert flags_from_distances(corner, plain)[-1] == 1  # the old rule: "stopped"
    assert flags_from_distances(corner, walls)[-1] == 0
    assert flags_from_distances(muck_pile, walls)[-1] == 1
    assert np.array_equal(
        flags_from_distances(route(), walls), flags_from_distances(route(), plain)
    )
