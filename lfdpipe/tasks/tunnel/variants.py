"""Policy variants for the tunnel's closed-loop ablation (``reproduce.variants``).

The shipped policy is the paper's model plus hand-built parts (docs/tunnel-policy.md);
each variant removes one of them, or, ``paper``, all of them: GMR's speeds from
[flag, fd, ld, rd], the action whose command is nearest to them, held for the decision
period (paper §III). A variant is a pure change of the policy and the reproduce
settings; the scenes, the start poses and the judge are the shipped policy's.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from lfdpipe.sim.tunnel_policy import TunnelPolicy
from lfdpipe.tasks.tunnel.config import TunnelReproduce

__all__ = ["VARIANTS", "variant"]

Variant = Callable[[TunnelPolicy, TunnelReproduce], tuple[TunnelPolicy, TunnelReproduce]]


def _gmr_action(p: TunnelPolicy, r: TunnelReproduce) -> tuple[TunnelPolicy, TunnelReproduce]:
    return dataclasses.replace(p, choose="gmr"), r


def _no_committed_turns(
    p: TunnelPolicy, r: TunnelReproduce
) -> tuple[TunnelPolicy, TunnelReproduce]:
    return dataclasses.replace(p, angle=np.zeros_like(p.angle)), r


def _no_transition_table(
    p: TunnelPolicy, r: TunnelReproduce
) -> tuple[TunnelPolicy, TunnelReproduce]:
    every = np.ones_like(p.allowed_next)
    return dataclasses.replace(
        p, allowed_next=every, allowed_first=np.ones_like(p.allowed_first)
    ), r


def _no_hold(p: TunnelPolicy, r: TunnelReproduce) -> tuple[TunnelPolicy, TunnelReproduce]:
    return p, dataclasses.replace(r, hold_fraction=0.0)


def _no_lane_keeping(p: TunnelPolicy, r: TunnelReproduce) -> tuple[TunnelPolicy, TunnelReproduce]:
    return p, dataclasses.replace(r, lane_gain_dps_per_m=0.0)


def _no_limiter(p: TunnelPolicy, r: TunnelReproduce) -> tuple[TunnelPolicy, TunnelReproduce]:
    return p, dataclasses.replace(r, limiter_slow_m=0.0, limiter_stop_m=0.0)


def _no_junction_creep(p: TunnelPolicy, r: TunnelReproduce) -> tuple[TunnelPolicy, TunnelReproduce]:
    return p, dataclasses.replace(r, junction_creep_mps=0.0)


def _no_width_adapt(p: TunnelPolicy, r: TunnelReproduce) -> tuple[TunnelPolicy, TunnelReproduce]:
    return p, dataclasses.replace(r, width_window=0)


_PARTS: dict[str, Variant] = {
    "gmr_action": _gmr_action,
    "no_committed_turns": _no_committed_turns,
    "no_transition_table": _no_transition_table,
    "no_hold": _no_hold,
    "no_lane_keeping": _no_lane_keeping,
    "no_limiter": _no_limiter,
    "no_junction_creep": _no_junction_creep,
    "no_width_adapt": _no_width_adapt,
}


def _paper(p: TunnelPolicy, r: TunnelReproduce) -> tuple[TunnelPolicy, TunnelReproduce]:
    for part in _PARTS.values():
        p, r = part(p, r)
    return p, r


#: every variant, by the name its records carry as ``ablation``
VARIANTS: dict[str, Variant] = {"paper": _paper, **_PARTS}


def variant(
    name: str, policy: TunnelPolicy, rep: TunnelReproduce
) -> tuple[TunnelPolicy, TunnelReproduce]:
    """Return the policy and settings of variant ``name``."""
    return VARIANTS[name](policy, rep)
