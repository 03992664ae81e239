"""The run configuration: one frozen dataclass per stage, loaded from ``configs/*.toml``.

Each section of the TOML file maps to one dataclass below; the loader
(:mod:`lfdpipe._configload`) refuses unknown keys, wrong types and out-of-range values
with a :class:`~lfdpipe.errors.ConfigError` naming the key and the file. Paths are
relative to the config file. ``--set section.key=value`` overrides any key before the
dataclasses are built, so overrides are validated like the file itself.

The scene, operator and reproduce sections depend on the task (``tunnel`` or
``skim``); the classes for each are kept in the registries :data:`SCENES`,
:data:`OPERATORS` and :data:`REPRODUCERS`.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lfdpipe._configload import apply_override, build, parse_override
from lfdpipe.errors import ConfigError

__all__ = [
    "Config",
    "SynthConfig",
    "TunnelScene",
    "TunnelOperator",
    "SkimScene",
    "SkimOperator",
    "IngestConfig",
    "ExtractConfig",
    "SegmentConfig",
    "FitConfig",
    "ReproduceConfig",
    "CsvColumns",
    "SCENES",
    "OPERATORS",
    "REPRODUCERS",
    "TunnelReproduce",
    "ImproveConfig",
    "TASKS",
    "load_config",
]

TASKS = ("tunnel", "skim")

POS = {"gt": 0.0}
NONNEG = {"ge": 0.0}
PROB = {"ge": 0.0, "le": 1.0}


@dataclass(frozen=True)
class SynthConfig:
    """``lfd synth``: how many simulated demonstrations to record, and where."""

    out: Path = Path("datasets")
    seed: int = field(default=0, metadata=NONNEG)
    demos: int = field(default=4, metadata={"ge": 1, "le": 1000})
    update_demos: int = field(default=0, metadata={"ge": 0, "le": 1000})
    update_seed: int = field(default=1000, metadata=NONNEG)


@dataclass(frozen=True)
class TunnelScene:
    """The mining tunnel of the paper's Fig. 5 and the P3-DX with its sonar ring.

    Map: a main drift along +x from the start wall to a junction, continuing past it as
    a short stub, and a branch to the left (+y) that ends at the muck pile.
    """

    main_length_m: float = field(default=20.0, metadata={"ge": 6.0})
    branch_length_m: float = field(default=16.0, metadata={"ge": 6.0})
    stub_length_m: float = field(default=3.0, metadata={"ge": 0.0})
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
    sonar_rate_hz: float = field(default=10.0, metadata=POS)
    pose_rate_hz: float = field(default=10.0, metadata=POS)

    def check(self) -> None:
        """Raise ValueError unless the sonar ring is 16 transducers with angles in [-180, 180]."""
        for name in ("sonar_angles_deg", "sonar_x_m", "sonar_y_m"):
            n = len(getattr(self, name))
            if n != 16:
                raise ValueError(f"{name} expected 16 values (one per transducer), got {n}")
        if any(abs(a) > 180.0 for a in self.sonar_angles_deg):
            raise ValueError("sonar_angles_deg must lie in [-180, 180]")


@dataclass(frozen=True)
class TunnelOperator:
    """The simulated human teleoperator driving the P3-DX through the route."""

    forward_speed_mps: float = field(default=1.5, metadata=POS)
    turn_rate_dps: float = field(default=7.0, metadata=POS)
    speed_jitter: float = field(default=0.05, metadata={"ge": 0.0, "le": 0.5})
    reaction_delay_s: tuple[float, float] = field(default=(0.2, 0.8), metadata=NONNEG)
    stop_distance_m: tuple[float, float] = field(default=(1.3, 1.7), metadata=POS)
    stop_duration_s: tuple[float, float] = field(default=(9.5, 10.5), metadata=POS)
    turn_error_deg: float = field(default=3.0, metadata=NONNEG)
    steer_gain: float = field(default=0.6, metadata=NONNEG)
    steer_deadband_m: float = field(default=0.25, metadata=NONNEG)
    steer_rate_dps: float = field(default=2.0, metadata=NONNEG)
    start_heading_error_deg: float = field(default=2.0, metadata=NONNEG)
    wheel_slip: float = field(default=0.02, metadata={"ge": 0.0, "le": 0.5})
    cmd_rate_hz: float = field(default=10.0, metadata=POS)
    stamp_jitter_s: float = field(default=0.002, metadata=NONNEG)


@dataclass(frozen=True)
class SkimScene:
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
    frame_jitter_m: tuple[float, float, float] = field(default=(0.04, 0.03, 0.0), metadata=NONNEG)
    bucket_jitter_m: tuple[float, float, float] = field(default=(0.06, 0.06, 0.03), metadata=NONNEG)
    frame_yaw_jitter_deg: float = field(default=8.0, metadata=NONNEG)
    bucket_size: tuple[float, float, float] = field(default=(0.16, 0.16, 0.12), metadata=POS)
    home: tuple[float, float, float] = (0.35, -0.35, 0.55)
    n_balls: int = field(default=30, metadata={"ge": 0, "le": 200})
    ball_radius_m: float = field(default=0.012, metadata=POS)
    ball_mass_kg: float = field(default=0.01, metadata=POS)
    ball_damping: float = field(default=0.9, metadata=PROB)
    tool_size: tuple[float, float, float] = field(default=(0.10, 0.09, 0.004), metadata=POS)
    tool_lip_m: float = field(default=0.025, metadata=POS)
    time_step_s: float = field(default=0.005, metadata={"gt": 0.0, "le": 0.05})
    solver_iterations: int = field(default=30, metadata={"ge": 1, "le": 500})
    ik_iterations: int = field(default=100, metadata={"ge": 1})
    ik_threshold: float = field(default=1e-5, metadata=POS)
    pose_rate_hz: float = field(default=100.0, metadata=POS)
    joint_rate_hz: float = field(default=25.0, metadata=POS)


@dataclass(frozen=True)
class SkimOperator:
    """The simulated haptic teleoperator (the thesis' Geomagic Touch operator)."""

    speed_mps: tuple[float, float, float] = field(default=(0.05, 0.025, 0.05), metadata=POS)
    speed_jitter: float = field(default=0.15, metadata={"ge": 0.0, "le": 0.5})
    tremor_m: float = field(default=0.0015, metadata=NONNEG)
    tremor_hz: float = field(default=6.0, metadata=POS)
    drift_m: float = field(default=0.004, metadata=NONNEG)
    overshoot: float = field(default=0.06, metadata={"ge": 0.0, "le": 0.5})
    pause_s: tuple[float, float] = field(default=(0.4, 1.2), metadata=NONNEG)
    lift_height_m: float = field(default=0.12, metadata=POS)
    dump_tilt_deg: float = field(default=55.0, metadata={"ge": 0.0, "le": 150.0})
    stamp_jitter_s: float = field(default=0.0005, metadata=NONNEG)


@dataclass(frozen=True)
class CsvColumns:
    """Column map for CSV/Parquet tables (a spreadsheet export of a robot log)."""

    time: str = "time"
    time_unit: str = field(default="s", metadata={"choices": ("s", "ms", "us", "ns")})
    signals: dict[str, str] = field(default_factory=dict)
    label: str = ""


@dataclass(frozen=True)
class IngestConfig:
    """``lfd ingest``: which topics hold which signal, and how to read the raw logs."""

    input: Path = Path("datasets")
    topics: dict[str, str] = field(default_factory=dict)
    required: tuple[str, ...] = ()
    sonar_angle_tolerance_deg: float = field(default=6.0, metadata=POS)
    row_group_rows: int = field(default=65536, metadata={"ge": 1024})
    workers: int = field(default=2, metadata={"ge": 1, "le": 64})
    csv: CsvColumns = field(default_factory=CsvColumns)


@dataclass(frozen=True)
class ExtractConfig:
    """``lfd extract``: common clock, smoothing and information extraction."""

    rate_hz: float = field(default=1.0, metadata={"gt": 0.0, "le": 1000.0})
    # tunnel: decisions from the mean of the last `sonar_window` scans (paper: 10)
    sonar_window: int = field(default=10, metadata={"ge": 1, "le": 100})
    sonar_max_range_m: float = field(default=5.0, metadata=POS)
    front_deg: tuple[float, float] = (-15.0, 15.0)
    left_deg: tuple[float, float] = (75.0, 105.0)
    right_deg: tuple[float, float] = (-105.0, -75.0)
    flag_close_m: float = field(default=1.7, metadata=POS)
    flag_steady_m: float = field(default=0.06, metadata=POS)
    flag_still_n: int = field(default=2, metadata={"ge": 1})
    flag_dwell_n: int = field(default=9, metadata={"ge": 2})
    flag_open_m: float = field(default=3.0, metadata=POS)
    flag_side_m: float = field(default=1.8, metadata=POS)
    # skim: position smoother and the task frames expected on /tf_static
    smoother: str = field(default="savgol", metadata={"choices": ("average", "savgol", "butter")})
    smoother_window: int = field(default=11, metadata={"ge": 1})
    smoother_order: int = field(default=3, metadata={"ge": 0, "le": 10})
    smoother_cutoff_hz: float = field(default=5.0, metadata=POS)
    frames: tuple[str, ...] = ("tp1_entry", "tp2_exit", "tp3_bucket")
    frame_prefixes: tuple[str, ...] = ("tp1", "tp2", "tp3")
    # gaps: longer than this between samples is reported; longer than max_gap_s fails
    report_gap_s: float = field(default=0.05, metadata=POS)
    max_gap_s: float = field(default=0.5, metadata=POS)

    def check(self) -> None:
        """Raise ValueError when the frame names and prefixes do not pair up."""
        if len(self.frames) != len(self.frame_prefixes):
            raise ValueError("frames and frame_prefixes must have the same length")
        if self.flag_dwell_n <= self.flag_still_n:
            raise ValueError("flag_dwell_n must exceed flag_still_n")


@dataclass(frozen=True)
class SegmentConfig:
    """``lfd segment``: the segmentation rule of the task and its thresholds."""

    method: str = field(default="commands", metadata={"choices": ("commands", "frames")})
    # commands (tunnel)
    lsp_mps: float = field(default=0.3, metadata=POS)
    asp_dps: float = field(default=3.0, metadata=POS)
    min_segment_s: float = field(default=1.0, metadata=NONNEG)
    uturn_deg: float = field(default=135.0, metadata=POS)
    # frames (skim)
    near_m: float = field(default=0.04, metadata=POS)
    zinc_band_m: float = field(default=0.015, metadata=POS)
    still_mps: float = field(default=0.0008, metadata=POS)
    cutoff_hz: float = field(default=2.0, metadata=POS)
    # acceptance of the rule against the annotation (recorded in the manifest)
    boundary_tolerance_s: float = field(default=0.2, metadata=POS)


@dataclass(frozen=True)
class FitConfig:
    """``lfd fit``: mixture sizes, regularisation, and (skim) frames per sub-task."""

    name: str = "model"
    # tunnel: GMM over [flag, fd, ld, rd, lsp, asp]; K by BIC over k_range unless k > 0
    k: int = field(default=0, metadata={"ge": 0, "le": 64})
    k_range: tuple[int, int] = field(default=(4, 14), metadata={"ge": 1, "le": 64})
    reg_covar: float = field(default=1e-4, metadata=POS)
    max_iter: int = field(default=500, metadata={"ge": 1})
    tol: float = field(default=1e-4, metadata=POS)
    seed: int = field(default=0, metadata=NONNEG)
    classifier_k_max: int = field(default=4, metadata={"ge": 1, "le": 32})
    classifier_reg_covar: float = field(default=2e-3, metadata=POS)
    # skim: one TP-GMM per sub-task, input phase (DTW) or time (s)
    input: str = field(default="phase", metadata={"choices": ("phase", "time")})
    k_subtask: dict[str, int] = field(default_factory=lambda: {"T1": 5, "T2": 5, "T3": 5})
    frames_subtask: dict[str, str] = field(
        default_factory=lambda: {"T1": "tp1", "T2": "tp1,tp2", "T3": "tp2,tp3"}
    )
    tp_init: str = field(default="time", metadata={"choices": ("time", "kmeans")})
    tilt: bool = False
    relevance_points: int = field(default=100, metadata={"ge": 2, "le": 10000})


@dataclass(frozen=True)
class ReproduceConfig:
    """``lfd reproduce`` (skim): execution speed, safety limits, scenes, the dross budget."""

    speed_factor: float = field(default=1.2, metadata={"gt": 0.0, "le": 5.0})
    rate_hz: float = field(default=100.0, metadata=POS)
    time_step_s: float = field(default=0.01, metadata={"gt": 0.0, "le": 0.05})
    solver_iterations: int = field(default=10, metadata={"ge": 1, "le": 500})
    ik_every: int = field(default=5, metadata={"ge": 1, "le": 100})
    monitor_reach_m: float = field(default=0.05, metadata=NONNEG)
    collision_margin_m: float = field(default=0.0, metadata=NONNEG)
    deviation_limit: float = field(default=4.0, metadata=POS)
    deviation_min_m: float = field(default=0.01, metadata=NONNEG)
    training_scenes: int = field(default=0, metadata={"ge": 0})
    generalisation_scenes: int = field(default=3, metadata={"ge": 0, "le": 100})
    generalisation_seed: int = field(default=500, metadata=NONNEG)
    budget_s: float = field(default=100.0, metadata=POS)
    budget_scenes: int = field(default=1, metadata={"ge": 0, "le": 20})
    efficiency_per_ball_pct: float = field(default=100.0 / 30.0, metadata=POS)
    spill_penalty_pct: float = field(default=2.0, metadata=NONNEG)
    balls: bool = True


@dataclass(frozen=True)
class TunnelReproduce:
    """``lfd reproduce`` (tunnel): the closed-loop policy, its reflexes, scenes, success."""

    decision_hz: float = field(default=1.0, metadata=POS)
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
    junction_arc_deg: float = field(default=45.0, metadata={"gt": 0.0, "le": 90.0})
    max_duration_factor: float = field(default=2.0, metadata={"gt": 1.0})
    stop_zone_m: float = field(default=3.5, metadata=POS)
    home_tolerance_m: float = field(default=2.5, metadata=POS)
    training_scenes: int = field(default=0, metadata={"ge": 0})
    generalisation_scenes: int = field(default=4, metadata={"ge": 0, "le": 100})
    generalisation_seed: int = field(default=500, metadata=NONNEG)
    main_length_range_m: tuple[float, float] = (14.0, 26.0)
    branch_length_range_m: tuple[float, float] = (10.0, 22.0)
    width_range_m: tuple[float, float] = (2.85, 3.15)
    ablation: bool = True


@dataclass(frozen=True)
class ImproveConfig:
    """``lfd improve``: the weak start, the supervisor, and how far the loop may go."""

    initial_input: Path = Path("datasets")
    max_rounds: int = field(default=5, metadata={"ge": 1, "le": 50})
    scenes: int = field(default=0, metadata={"ge": 0})
    corrections_per_round: int = field(default=2, metadata={"ge": 1, "le": 20})
    generalisation_scenes: int = field(default=0, metadata={"ge": 0, "le": 100})
    takeover_after_s: float = field(default=0.3, metadata=NONNEG)
    takeover_late_s: float = field(default=2.0, metadata=NONNEG)
    correction_s: float = field(default=40.0, metadata=POS)
    takeover_distance_m: float = field(default=0.5, metadata=POS)
    ll_drop_max: float = field(default=0.5, metadata=NONNEG)
    seed: int = field(default=7, metadata=NONNEG)
    # skim: the bucket moves of the scenes, and how close T3 must end to the dump point
    bucket_moves_m: tuple[tuple[float, float, float], ...] = (
        (-0.15, 0.0, 0.0), (0.1, -0.1, 0.0), (0.0, -0.1, 0.0), (-0.12, -0.06, 0.0),
    )  # fmt: skip
    reach_margin_m: float = field(default=0.02, metadata=NONNEG)
    fixed_bucket_demos: int = field(default=0, metadata={"ge": 0, "le": 50})
    fixed_layout: bool = False
    warm_start: bool = True


SCENES: dict[str, type[Any]] = {"tunnel": TunnelScene, "skim": SkimScene}
OPERATORS: dict[str, type[Any]] = {"tunnel": TunnelOperator, "skim": SkimOperator}
REPRODUCERS: dict[str, type[Any]] = {"tunnel": TunnelReproduce, "skim": ReproduceConfig}


@dataclass(frozen=True)
class Config:
    """A whole run configuration (one TOML file)."""

    task: str
    run_dir: Path
    source: Path
    synth: SynthConfig
    scene: Any
    operator: Any
    ingest: IngestConfig
    extract: ExtractConfig
    segment: SegmentConfig
    fit: FitConfig
    reproduce: Any
    improve: ImproveConfig


SECTIONS: dict[str, type[Any] | None] = {
    "synth": SynthConfig,
    "scene": None,
    "operator": None,
    "ingest": IngestConfig,
    "extract": ExtractConfig,
    "segment": SegmentConfig,
    "fit": FitConfig,
    "reproduce": None,
    "improve": ImproveConfig,
}


def load_config(path: Path | str, overrides: list[str] | tuple[str, ...] = ()) -> Config:
    """Load and validate a config file.

    Parameters
    ----------
    path : Path or str
        The TOML file.
    overrides : list of str
        ``section.key=value`` strings applied before validation.

    Returns
    -------
    Config
        The frozen, validated configuration.

    Raises
    ------
    ConfigError
        When the file is missing, is not TOML, or any key is unknown or invalid.
    """
    path = Path(path)
    where = str(path)
    try:
        data: dict[str, Any] = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{where}: config file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{where}: cannot read config ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: not valid TOML ({exc})") from None
    for text in overrides:
        key_path, value = parse_override(text)
        apply_override(data, key_path, value)

    allowed = {"task", "run_dir", *SECTIONS}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ConfigError(
            f"{where}: unknown key {', '.join(repr(k) for k in unknown)}; "
            f"known: {', '.join(sorted(allowed))}"
        )
    task = data.get("task")
    if task not in TASKS:
        raise ConfigError(f"{where}: key 'task' must be one of {', '.join(TASKS)}, got {task!r}")
    base = path.resolve().parent
    run_dir_raw = data.get("run_dir", f"../runs/{task}")
    if not isinstance(run_dir_raw, str):
        raise ConfigError(f"{where}: key 'run_dir' expected str, got {run_dir_raw!r}")
    sections: dict[str, Any] = {}
    for name, cls in SECTIONS.items():
        cls = cls or {"scene": SCENES, "operator": OPERATORS, "reproduce": REPRODUCERS}[name][task]
        table = data.get(name, {})
        if not isinstance(table, dict):
            raise ConfigError(f"{where}: key '{name}' expected a table, got {table!r}")
        sections[name] = build(cls, table, where, base, prefix=name)
    return Config(
        task=task,
        run_dir=(base / run_dir_raw).resolve(),
        source=path.resolve(),
        **sections,
    )
