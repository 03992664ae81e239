"""The skim cell's simulation parameters: the bath, strip, bucket, iiwa and scoop, the operator.

They belong to the simulation (:mod:`lfdpipe.sim.skim`, :mod:`lfdpipe.sim.teleop_skim`);
the skim cell's config composes them as its ``[scene]`` and ``[operator]`` sections
(:mod:`lfdpipe.tasks.skim.config`), and ``configs/skim.toml`` documents each key.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lfdpipe.sections import NONNEG, NONNEG_RANGE, POS, PROB, Section

__all__ = ["SkimScene", "SkimOperator"]


@dataclass(frozen=True)
class SkimScene(Section):
    """The zinc bath, steel strip and dross bucket around a KUKA iiwa (pybullet_data).

    Dimensions are scaled to the iiwa's ~0.8 m reach; the layout follows the thesis'
    Figs. 2.1-2.2 and 4.6: entry point TP1 and exit point TP2 at the zinc level on the
    two short ends of the bath, the dross bucket TP3 beside it.
    """

    arm_urdf: str = "kuka_iiwa/model.urdf"
    bath_center: tuple[float, float] = (0.58, 0.0)
    bath_size: tuple[float, float] = field(default=(0.34, 0.62), metadata=POS)
    bath_wall_height_m: float = field(default=0.06, metadata=POS)
    bath_wall_thickness_m: float = field(default=0.02, metadata=POS)
    zinc_level_m: float = field(default=0.22, metadata=POS)
    strip_center: tuple[float, float] = (0.78, 0.0)
    strip_size: tuple[float, float, float] = field(default=(0.01, 0.40, 0.45), metadata=POS)
    tp1: tuple[float, float, float] = (0.55, -0.22, 0.22)
    tp2: tuple[float, float, float] = (0.55, 0.22, 0.22)
    tp3: tuple[float, float, float] = (0.22, 0.56, 0.40)
    tp3_yaw_deg: float = field(default=90.0, metadata={"ge": -180.0, "le": 180.0})
    frame_jitter_m: tuple[float, float, float] = field(default=(0.04, 0.015, 0.0), metadata=NONNEG)
    bucket_jitter_m: tuple[float, float, float] = field(default=(0.06, 0.06, 0.03), metadata=NONNEG)
    frame_yaw_jitter_deg: float = field(default=8.0, metadata=NONNEG)
    bucket_size: tuple[float, float, float] = field(default=(0.16, 0.16, 0.12), metadata=POS)
    home: tuple[float, float, float] = (0.35, -0.35, 0.55)
    n_balls: int = field(default=30, metadata={"ge": 0, "le": 200})
    ball_radius_m: float = field(default=0.012, metadata=POS)
    ball_mass_kg: float = field(default=0.01, metadata=POS)
    ball_damping: float = field(default=0.9, metadata=PROB)
    tool_size: tuple[float, float, float] = field(default=(0.14, 0.12, 0.004), metadata=POS)
    tool_lip_m: float = field(default=0.025, metadata=POS)
    time_step_s: float = field(default=0.005, metadata={"gt": 0.0, "le": 0.05})
    solver_iterations: int = field(default=30, metadata={"ge": 1, "le": 500})
    ik_iterations: int = field(default=100, metadata={"ge": 1, "le": 10000})
    ik_threshold: float = field(default=1e-5, metadata=POS)
    pose_rate_hz: float = field(default=100.0, metadata={"gt": 0.0, "le": 1000.0})
    joint_rate_hz: float = field(default=25.0, metadata={"gt": 0.0, "le": 1000.0})


@dataclass(frozen=True)
class SkimOperator(Section):
    """The simulated haptic teleoperator (the thesis' Geomagic Touch operator)."""

    speed_mps: tuple[float, float, float] = field(default=(0.05, 0.025, 0.05), metadata=POS)
    speed_jitter: float = field(default=0.15, metadata={"ge": 0.0, "le": 0.5})
    tremor_m: float = field(default=0.0015, metadata=NONNEG)
    tremor_hz: float = field(default=6.0, metadata=POS)
    drift_m: float = field(default=0.004, metadata=NONNEG)
    overshoot: float = field(default=0.06, metadata={"ge": 0.0, "le": 0.5})
    pause_s: tuple[float, float] = field(default=(0.4, 1.2), metadata=NONNEG_RANGE)
    lift_height_m: float = field(default=0.12, metadata=POS)
    dump_tilt_deg: float = field(default=35.0, metadata={"ge": 0.0, "le": 150.0})
    dump_drop_m: float = field(default=0.05, metadata={"ge": -0.2, "le": 0.11})
    dump_back_m: float = field(default=0.05, metadata={"ge": -0.2, "le": 0.2})
    dump_s: float = field(default=2.0, metadata=POS)
    stamp_jitter_s: float = field(default=0.0005, metadata=NONNEG)
