"""The tunnel's simulation parameters: the tunnel, the P3-DX and its sonar ring, the operator.

They belong to the tunnel's own simulation (:mod:`lfdpipe.sim.tunnel`,
:mod:`lfdpipe.sim.teleop_tunnel`), in which the ``tunnel_route`` demonstrator records the
seed's logs; :func:`lfdpipe.tasks.tunnel.demonstrator.tunnel_params` builds them from a
reactive config of the tunnel (``configs/tunnel.toml`` documents each key).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lfdpipe.sections import NONNEG, NONNEG_RANGE, POS, POS_RANGE, PROB, Section

__all__ = ["TunnelScene", "TunnelOperator"]


@dataclass(frozen=True)
class TunnelScene(Section):
    """The mining tunnel of the paper's Fig. 5 and the P3-DX with its sonar ring.

    Map: a main drift along +x from the start wall to a junction, continuing past it as
    a short stub, and a branch to the left (+y) that ends at the muck pile.
    """

    main_length_m: float = field(default=20.0, metadata={"ge": 6.0, "le": 1000.0})
    branch_length_m: float = field(default=16.0, metadata={"ge": 6.0, "le": 1000.0})
    stub_length_m: float = field(default=3.0, metadata={"ge": 0.0, "le": 1000.0})
    width_m: float = field(default=3.0, metadata={"ge": 1.2, "le": 8.0})
    wall_height_m: float = field(default=2.5, metadata=POS)
    muck_pile_depth_m: float = field(default=2.5, metadata=POS)
    start_offset_m: float = field(default=2.5, metadata=POS)
    robot_size_m: tuple[float, float, float] = field(default=(0.455, 0.381, 0.237), metadata=POS)
    sonar_angles_deg: tuple[float, ...] = (
        90.0, 50.0, 30.0, 10.0, -10.0, -30.0, -50.0, -90.0,
        -90.0, -130.0, -150.0, -170.0, 170.0, 150.0, 130.0, 90.0,
    )  # fmt: skip
    sonar_x_m: tuple[float, ...] = (
        0.069, 0.114, 0.148, 0.166, 0.166, 0.148, 0.114, 0.069,
        -0.157, -0.203, -0.237, -0.255, -0.255, -0.237, -0.203, -0.157,
    )  # fmt: skip
    sonar_y_m: tuple[float, ...] = (
        0.136, 0.119, 0.078, 0.027, -0.027, -0.078, -0.119, -0.136,
        -0.136, -0.119, -0.078, -0.027, 0.027, 0.078, 0.119, 0.136,
    )  # fmt: skip
    sonar_beam_deg: float = field(default=15.0, metadata={"ge": 0.0, "le": 60.0})
    sonar_max_range_m: float = field(default=5.0, metadata=POS)
    sonar_min_range_m: float = field(default=0.1, metadata=NONNEG)
    sonar_noise_m: float = field(default=0.01, metadata=NONNEG)
    sonar_noise_rel: float = field(default=0.01, metadata=NONNEG)
    sonar_dropout: float = field(default=0.02, metadata=PROB)
    sonar_rate_hz: float = field(default=10.0, metadata={"gt": 0.0, "le": 1000.0})
    pose_rate_hz: float = field(default=10.0, metadata={"gt": 0.0, "le": 1000.0})

    def check(self) -> None:
        """Raise ValueError unless the sonar ring is 16 transducers with angles in [-180, 180]."""
        for name in ("sonar_angles_deg", "sonar_x_m", "sonar_y_m"):
            n = len(getattr(self, name))
            if n != 16:
                raise ValueError(f"{name} expected 16 values (one per transducer), got {n}")
        if any(abs(a) > 180.0 for a in self.sonar_angles_deg):
            raise ValueError("sonar_angles_deg must lie in [-180, 180]")


@dataclass(frozen=True)
class TunnelOperator(Section):
    """The simulated human teleoperator driving the P3-DX through the route."""

    forward_speed_mps: float = field(default=1.5, metadata=POS)
    # a mobile base turns at most one turn a second
    turn_rate_dps: float = field(default=7.0, metadata={"gt": 0.0, "le": 360.0})
    speed_jitter: float = field(default=0.05, metadata={"ge": 0.0, "le": 0.5})
    reaction_delay_s: tuple[float, float] = field(default=(0.2, 0.8), metadata=NONNEG_RANGE)
    stop_distance_m: tuple[float, float] = field(default=(1.3, 1.7), metadata=POS_RANGE)
    stop_duration_s: tuple[float, float] = field(
        default=(9.5, 10.5), metadata={"gt": 0.0, "le": 600.0, "ordered": True}
    )
    turn_error_deg: float = field(default=3.0, metadata=NONNEG)
    steer_gain: float = field(default=0.6, metadata=NONNEG)
    steer_deadband_m: float = field(default=0.25, metadata=NONNEG)
    steer_rate_dps: float = field(default=2.0, metadata=NONNEG)
    start_heading_error_deg: float = field(default=2.0, metadata=NONNEG)
    wheel_slip: float = field(default=0.02, metadata={"ge": 0.0, "le": 0.5})
    cmd_rate_hz: float = field(default=10.0, metadata={"gt": 0.0, "le": 1000.0})
    stamp_jitter_s: float = field(default=0.002, metadata=NONNEG)
