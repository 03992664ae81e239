"""The tunnel task's config sections: the P3-DX, its sonar ring, the tunnel and the policy.

Every section here is the tunnel's own: :class:`TunnelConfig` narrows the generic
:class:`~lfdpipe.config.Config` to them, and ``configs/tunnel.toml`` documents each key.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lfdpipe.sections import (
    COVAR,
    NONNEG,
    POS,
    POS_RANGE,
    PROB,
    Config,
    ExtractBase,
    FitBase,
    ImproveBase,
    IngestConfig,
    KeyCheck,
    Section,
    SegmentBase,
)
from lfdpipe.sim.tunnel_params import TunnelOperator, TunnelScene

__all__ = [
    "TunnelConfig",
    "TunnelScene",
    "TunnelOperator",
    "TunnelIngest",
    "TunnelExtract",
    "TunnelSegment",
    "TunnelFit",
    "TunnelReproduce",
    "TunnelImprove",
]


@dataclass(frozen=True)
class TunnelIngest(IngestConfig):
    """``lfd ingest`` for the sonar ring: how PointCloud points are matched to transducers."""

    sonar_angle_tolerance_deg: float = field(default=6.0, metadata=POS)


@dataclass(frozen=True)
class TunnelExtract(ExtractBase):
    """``lfd extract``: decisions from the last ``sonar_window`` scans, sectors, the flag."""

    sonar_window: int = field(default=10, metadata={"ge": 1, "le": 100})
    sonar_max_range_m: float = field(default=5.0, metadata=POS)
    # a no-echo reading in the window mean: left out ("skip"), or the range limit
    no_echo: str = field(default="skip", metadata={"choices": ("skip", "range_limit")})
    front_deg: tuple[float, float] = (-15.0, 15.0)
    left_deg: tuple[float, float] = (75.0, 105.0)
    right_deg: tuple[float, float] = (-105.0, -75.0)
    flag_close_m: float = field(default=1.7, metadata=POS)
    flag_steady_m: float = field(default=0.06, metadata=POS)
    flag_still_n: int = field(default=2, metadata={"ge": 1, "le": 1000})
    flag_dwell_n: int = field(default=9, metadata={"ge": 2, "le": 1000})
    flag_open_m: float = field(default=3.0, metadata=POS)
    flag_still_side_m: float = field(default=1.8, metadata=POS)
    flag_side_m: float = field(default=1.8, metadata=POS)
    # a transducer silent for more of the episode, or longer, is dead: the episode fails
    max_invalid_fraction: float = field(default=0.5, metadata=PROB)
    max_invalid_s: float = field(default=15.0, metadata=POS)

    def check(self) -> None:
        """Raise ValueError unless the flag's dwell follows its still count."""
        if self.flag_dwell_n <= self.flag_still_n:
            raise ValueError("flag_dwell_n must exceed flag_still_n")
        for key in ("front_deg", "left_deg", "right_deg"):
            lo, hi = getattr(self, key)
            if not -180.0 <= lo <= hi <= 180.0:
                raise ValueError(f"{key} [{lo:g}, {hi:g}] must be [low, high] within [-180, 180]")


@dataclass(frozen=True)
class TunnelSegment(SegmentBase):
    """``lfd segment``: route actions from the commanded speeds."""

    method: str = field(default="commands", metadata={"choices": ("commands",)})
    lsp_mps: float = field(default=0.3, metadata=POS)
    asp_dps: float = field(default=3.0, metadata=POS)
    min_segment_s: float = field(default=1.0, metadata=NONNEG)
    uturn_deg: float = field(default=135.0, metadata=POS)


@dataclass(frozen=True)
class TunnelFit(FitBase):
    """``lfd fit``: the GMM over [flag, fd, ld, rd, lsp, asp] and the action classifier."""

    k: int = field(default=0, metadata={"ge": 0, "le": 64})
    k_range: tuple[int, int] = field(default=(4, 14), metadata={"ge": 1, "le": 64})
    classifier_k_max: int = field(default=4, metadata={"ge": 1, "le": 32})
    classifier_reg_covar: float = field(default=2e-3, metadata=COVAR)
    drift_walls_m: float = field(default=2.5, metadata=POS)

    def check(self) -> None:
        """Raise ValueError for a bad name or a reversed ``k_range``."""
        super().check()
        if self.k_range[0] > self.k_range[1]:
            raise ValueError(f"k_range {list(self.k_range)} must be [low, high]")


#: The policy variants of ``reproduce.variants`` (each built in variants.py).
VARIANT_NAMES = (
    "paper",
    "gmr_action",
    "no_committed_turns",
    "no_transition_table",
    "no_hold",
    "no_lane_keeping",
    "no_limiter",
    "no_junction_creep",
    "no_width_adapt",
)


@dataclass(frozen=True)
class TunnelReproduce(Section):
    """``lfd reproduce`` (tunnel): the closed-loop policy, its reflexes, scenes, success."""

    decision_hz: float = field(default=1.0, metadata={"ge": 0.1, "le": 100.0})
    hold_fraction: float = field(default=0.3, metadata={"ge": 0.0, "le": 1.0})
    forward_from_gmr: bool = False
    forward_min_mps: float = field(default=0.5, metadata=NONNEG)
    limiter_slow_m: float = field(default=2.5, metadata=NONNEG)
    limiter_stop_m: float = field(default=0.8, metadata=NONNEG)
    lane_gain_dps_per_m: float = field(default=8.0, metadata=NONNEG)
    lane_damping_s: float = field(default=2.0, metadata=NONNEG)
    lane_max_dps: float = field(default=6.0, metadata=NONNEG)
    lane_side_max_m: float = field(default=2.5, metadata=POS)
    junction_open_m: float = field(default=2.0, metadata=NONNEG)
    junction_offset_m: float = 0.75
    junction_window_m: float = field(default=4.0, metadata=POS)
    junction_creep_mps: float = field(default=0.25, metadata=NONNEG)
    junction_arc_deg: float = field(default=60.0, metadata={"gt": 0.0, "le": 90.0})
    width_window: int = field(default=30, metadata={"ge": 0, "le": 1000})
    width_front_m: float = field(default=2.0, metadata=POS)
    max_duration_factor: float = field(default=2.0, metadata={"gt": 1.0, "le": 100.0})
    stop_zone_m: float = field(default=3.5, metadata=POS)
    home_tolerance_m: float = field(default=2.5, metadata=POS)
    training_scenes: int = field(default=0, metadata={"ge": 0, "le": 1000})
    generalisation_scenes: int = field(default=4, metadata={"ge": 0, "le": 100})
    generalisation_seed: int = field(default=500, metadata=NONNEG)
    main_length_range_m: tuple[float, float] = field(default=(14.0, 26.0), metadata=POS_RANGE)
    branch_length_range_m: tuple[float, float] = field(default=(10.0, 22.0), metadata=POS_RANGE)
    width_range_m: tuple[float, float] = field(default=(2.5, 3.5), metadata=POS_RANGE)
    ablation: bool = True
    # policy variants driven in every scene too (lfdpipe/tasks/tunnel/variants.py):
    # "paper" (GMR speeds -> the nearest action, nothing hand-built), or the shipped
    # policy without one part: "gmr_action", "no_committed_turns", "no_transition_table",
    # "no_hold", "no_lane_keeping", "no_limiter", "no_junction_creep", "no_width_adapt"
    variants: tuple[str, ...] = ()
    # the no-flag model and the variants drive the first this many training scenes and
    # the first this many unseen tunnels (0: every scene, as the shipped policy does)
    comparison_scenes: int = field(default=0, metadata={"ge": 0, "le": 1000})

    def check(self) -> None:
        """Raise ValueError for a variant that does not exist."""
        bad = [v for v in self.variants if v not in VARIANT_NAMES]
        if bad:
            raise ValueError(f"variants: no variant {bad[0]!r} (one of {', '.join(VARIANT_NAMES)})")


@dataclass(frozen=True)
class TunnelImprove(ImproveBase):
    """``lfd improve``: the scenes of a round and when the supervisor takes over."""

    scenes: int = field(default=0, metadata={"ge": 0, "le": 1000})
    generalisation_scenes: int = field(default=0, metadata={"ge": 0, "le": 100})
    takeover_after_s: float = field(default=0.3, metadata=NONNEG)
    takeover_late_s: float = field(default=2.0, metadata=NONNEG)
    correction_s: float = field(default=40.0, metadata=POS)
    takeover_distance_m: float = field(default=0.5, metadata=POS)


@dataclass(frozen=True)
class TunnelConfig(Config):
    """A tunnel run configuration: the generic one with the tunnel's sections."""

    ingest: TunnelIngest
    scene: TunnelScene
    operator: TunnelOperator
    extract: TunnelExtract
    segment: TunnelSegment
    fit: TunnelFit
    reproduce: TunnelReproduce
    improve: TunnelImprove

    def check(self) -> None:
        """Raise KeyCheck for an operator faster than the sonar sees (its range a second)."""
        speed, reach = self.operator.forward_speed_mps, self.scene.sonar_max_range_m
        if speed > reach:
            raise KeyCheck(
                "operator.forward_speed_mps",
                f"{speed:g} m/s crosses the sonar's {reach:g} m range "
                f"(scene.sonar_max_range_m) in under a second; expected at most {reach:g} m/s",
                ("scene.sonar_max_range_m",),
            )
