"""The tunnel seed written as a config of the reactive family, from configs/tunnel.toml.

Every value comes from the tunnel's config: its sonar ring (headings, transducer
positions, cones, ring-down, noise, dropouts), its sectors and flag rule, its command
cuts, its classifier and GMR settings and its driver. The scene is the tunnel's layout
(lfdpipe/tasks/tunnel/layout.py: the drifts' inner faces, the muck pile and its two
lumps) with its ``[scene]`` sizes, one start per training scene with the operator's
start heading error drawn as the tunnel's reproduce draws it, the route's waypoints
the junction and the muck pile, then back to the start; the unseen tunnels are drawn
from the tunnel's ranges with its seed; a run succeeds only if it drove the demonstrated
route action by action (``reproduce.route``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from lfdpipe.tasks import load_config
from lfdpipe.tasks.tunnel.config import TunnelConfig
from lfdpipe.tasks.tunnel.drive import ACC_MPS2, ANG_ACC_RADPS2
from tests.conftest import TUNNEL_TASK

__all__ = ["tunnel_as_reactive", "DEMONSTRATED_ROUTE", "PAPER_CLAIMS"]

#: the seed paper's claims beside the family's headline rows (000_*.txt)
PAPER_CLAIMS = {
    "action accuracy from the state (k-NN), without vs with the flag": (
        "with IE a state leads to only one action (paper Figs. 2-3)"
    ),
    "training decisions per action": "610 to initialise, 1271 to update (paper §III)",
    "closed loop: routes completed from the scene's start poses, collisions": (
        "the robot finished the task independently (paper Fig. 6)"
    ),
    "closed loop without the context flag: routes completed": (
        "without IE similar states call for different actions (paper Figs. 1-2)"
    ),
    "closed loop: unseen worlds of the layout completed": (
        "the kernel applies to similar domains (paper §IV)"
    ),
    "supervisor loop from its weak start: scenes completed per round": (
        "repeated until the robot finished independently; 610 -> 1271 samples (paper §III)"
    ),
}

#: the route every demonstration drives, action by action
DEMONSTRATED_ROUTE = [
    "forward", "turn_left", "forward", "stop", "u_turn", "forward", "turn_right", "forward",
]  # fmt: skip


def tunnel_as_reactive(
    tmp: Path,
    data: Path,
    *,
    simulator: str = "pybullet",
    starts: int = 10,
    unseen: int = 0,
    flag: str = "route",
    no_flag: bool = False,
    variants: tuple[str, ...] = (),
    comparison_scenes: int = 0,
    improve_input: Path | None = None,
    improve_unseen: int = 0,
) -> Path:
    """Write the tunnel as a reactive config reading ``data``; return its path."""
    t = load_config(TUNNEL_TASK)
    assert isinstance(t, TunnelConfig)
    sc, e, r = t.scene, t.extract, t.reproduce
    pos = [[x, y] for x, y in zip(sc.sonar_x_m, sc.sonar_y_m, strict=True)]
    layout = {
        k: getattr(sc, k)
        for k in (
            "main_length_m", "branch_length_m", "stub_length_m", "width_m",
            "muck_pile_depth_m", "start_offset_m",
        )
    }  # fmt: skip
    err = t.operator.start_heading_error_deg
    yaws = [round(float(np.random.default_rng(1000 + i).normal(0, err)), 3) for i in range(starts)]
    flags = {
        k: getattr(e, k)
        for k in (
            "flag_close_m", "flag_steady_m", "flag_open_m", "flag_side_m", "flag_still_side_m",
        )
    }  # fmt: skip
    driver = {
        k: getattr(r, k)
        for k in (
            "hold_fraction", "lane_gain_dps_per_m", "lane_damping_s", "lane_max_dps",
            "lane_side_max_m", "limiter_slow_m", "limiter_stop_m", "width_window",
            "width_front_m", "junction_open_m", "junction_offset_m", "junction_window_m",
            "junction_arc_deg", "junction_creep_mps",
        )
    }  # fmt: skip
    op = t.operator
    names = (
        "forward_speed_mps", "turn_rate_dps", "speed_jitter", "turn_error_deg", "steer_gain",
        "steer_deadband_m", "steer_rate_dps", "wheel_slip", "stamp_jitter_s",
    )  # fmt: skip
    operator = {k: getattr(op, k) for k in names}
    ranges = ("reaction_delay_s", "stop_distance_m", "stop_duration_s")
    operator |= {k: list(getattr(op, k)) for k in ranges}
    imp = t.improve
    keys = (
        "max_rounds", "corrections_per_round", "takeover_after_s", "takeover_late_s",
        "correction_s", "ll_drop_max", "seed", "scenes",
    )  # fmt: skip
    improve = {k: getattr(imp, k) for k in keys}
    cfg = tmp / "tunnel-reactive.toml"
    cfg.write_text(
        f"""task = "reactive"
run_dir = "{tmp / "run"}"
[synth]
out = "{tmp / "synth"}"
stem = "loop"
seed = {t.synth.seed}
demos = {t.synth.demos}
update_demos = {t.synth.update_demos}
update_seed = {t.synth.update_seed}
[sensor]
kind = "pointcloud"
signal = "sonar"
headings_deg = {list(sc.sonar_angles_deg)}
positions_m = {pos}
max_range_m = {e.sonar_max_range_m}
angle_tolerance_deg = {t.ingest.sonar_angle_tolerance_deg}
[actions]
source = "commands"
truth = "annotation"
vocabulary = ["forward", "stop", "turn_left", "turn_right", "u_turn"]
lsp_mps = {t.segment.lsp_mps}
asp_dps = {t.segment.asp_dps}
[scene]
layout = "tunnel"
layout_params = {{ {", ".join(f"{k} = {v}" for k, v in layout.items())} }}
starts = {[[sc.start_offset_m, 0.0, y] for y in yaws]}
close_loop = true
robot_radius_m = {round(math.hypot(*sc.robot_size_m[:2]) / 2, 3)}
time_limit_s = 300.0
scan_rate_hz = {sc.sonar_rate_hz}
range_noise_m = {sc.sonar_noise_m}
range_noise_rel = {sc.sonar_noise_rel}
beam_cone_deg = {sc.sonar_beam_deg}
min_range_m = {sc.sonar_min_range_m}
dropout = {sc.sonar_dropout}
accel_mps2 = {ACC_MPS2}
turn_accel_dps2 = {round(math.degrees(ANG_ACC_RADPS2), 6)}
simulator = "{simulator}"
[operator]
kind = "tunnel_route"
start_jitter_deg = {op.start_heading_error_deg}
robot_size_m = {list(sc.robot_size_m)}
{chr(10).join(f"{k} = {v}" for k, v in operator.items())}
[improve]
initial_input = "{improve_input or data}"
unseen_scenes = {improve_unseen}
warm_start = {str(imp.warm_start).lower()}
{chr(10).join(f"{k} = {v}" for k, v in improve.items())}
[segment]
method = "commands"
min_segment_s = {t.segment.min_segment_s}
uturn_deg = {t.segment.uturn_deg}
boundary_tolerance_s = {t.segment.boundary_tolerance_s}
[fit]
name = "as-reactive"
k_max = {t.fit.classifier_k_max}
reg_covar = {t.fit.classifier_reg_covar}
speeds_gmr = true
gmr_k_range = {list(t.fit.k_range)}
gmr_reg_covar = {t.fit.reg_covar}
width_sectors = ["left", "right"]
walls_within_m = {t.fit.drift_walls_m}
[ingest]
input = "{data}"
required = ["sonar", "cmd_vel"]
[ingest.topics]
sonar = "/RosAria/sonar"
cmd_vel = "/RosAria/cmd_vel"
pose = "/RosAria/pose"
annotation = "/teleop/annotation"
[extract]
rate_hz = {e.rate_hz}
window = {e.sonar_window}
max_gap_s = {e.max_gap_s}
report_gap_s = {e.report_gap_s}
flag = "{flag}"
flag_still_n = {e.flag_still_n}
flag_dwell_n = {e.flag_dwell_n}
{chr(10).join(f"{k} = {v}" for k, v in flags.items())}
[extract.sectors.front]
heading_deg = {list(e.front_deg)}
[extract.sectors.left]
heading_deg = {list(e.left_deg)}
[extract.sectors.right]
heading_deg = {list(e.right_deg)}
[reproduce]
transitions = true
commit_turns = true
side_sectors = ["left", "right"]
limiter_sector = "front"
width_front_sector = "front"
{chr(10).join(f"{k} = {v}" for k, v in driver.items())}
route = {DEMONSTRATED_ROUTE}
unseen_scenes = {unseen}
no_flag = {str(no_flag).lower()}
variants = {list(variants)}
comparison_scenes = {comparison_scenes}
unseen_seed = {r.generalisation_seed}
[report.claims]
{chr(10).join(f'"{k}" = "{v}"' for k, v in PAPER_CLAIMS.items())}
[reproduce.unseen_ranges]
main_length_m = {list(r.main_length_range_m)}
branch_length_m = {list(r.branch_length_range_m)}
width_m = {list(r.width_range_m)}
"""
    )
    return cfg
