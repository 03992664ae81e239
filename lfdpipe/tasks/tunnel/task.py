"""The tunnel task's hooks: sonar ring -> fd/ld/rd + flag -> GMM/GMR -> route actions."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lfdpipe._configload import to_plain
from lfdpipe.io.episode import EpisodeSignals
from lfdpipe.io.lerobot import LeRobotFeatures
from lfdpipe.io.signals import SonarGeometry
from lfdpipe.schemas import FEATURES_TUNNEL, read_table
from lfdpipe.sections import Config
from lfdpipe.signal.ambiguity import ambiguity_report
from lfdpipe.sim.teleop_tunnel import record_tunnel_demo
from lfdpipe.tasks.base import (
    EpisodeFeatures,
    Figure,
    HeadlineRow,
    ImproveContext,
    ReportInputs,
    ReproduceContext,
    Segmentation,
    SupervisorLoop,
    SynthRecord,
    Table,
    Task,
)
from lfdpipe.tasks.tunnel.config import TunnelConfig
from lfdpipe.tasks.tunnel.features import tunnel_features
from lfdpipe.tasks.tunnel.fit import fit_tunnel
from lfdpipe.tasks.tunnel.improve import TunnelLoop
from lfdpipe.tasks.tunnel.report import tunnel_figures, tunnel_headline, tunnel_tables
from lfdpipe.tasks.tunnel.reproduce import reproduce_tunnel
from lfdpipe.tasks.tunnel.segment import segment_tunnel

__all__ = ["TunnelTask"]

_SONAR_KEYS = ("sonar_x_m", "sonar_y_m", "sonar_angles_deg")


class TunnelTask(Task[TunnelConfig]):
    """P3-DX in a mining tunnel: the paper's IE flag, GMM/GMR and supervisor loop."""

    name = "tunnel"
    description = "P3-DX mining-tunnel inspection from sonar (IE flag, GMM/GMR, supervisor)"
    config_class = TunnelConfig
    # the closed loop runs the extract and segment code and the operator's noise model
    depends = {"reproduce": ("extract", "segment", "operator")}
    features_schema = FEATURES_TUNNEL
    synth_stem = "loop"
    synth_topics = (
        ("/RosAria/sonar", "sensor_msgs/msg/PointCloud", "10 Hz", "sonar ring echoes, robot frame"),
        ("/RosAria/pose", "nav_msgs/msg/Odometry", "10 Hz", "wheel odometry (drifts)"),
        ("/RosAria/cmd_vel", "geometry_msgs/msg/Twist", "10 Hz", "the operator's commands"),
        ("/tf", "tf2_msgs/msg/TFMessage", "10 Hz", "odom -> base_link"),
        ("/teleop/annotation", "std_msgs/msg/String", "2 Hz + changes", "ground truth (JSON)"),
    )

    def stage_config(self, stage: str, cfg: Config) -> dict[str, Any]:
        """Ingest and extract depend on the sonar ring's geometry, reproduce on more."""
        c = self.config(cfg)
        if stage == "ingest":
            return {"sonar": {k: to_plain(getattr(c.scene, k)) for k in _SONAR_KEYS}}
        if stage == "extract":
            return {"sonar_angles_deg": list(c.scene.sonar_angles_deg)}
        return super().stage_config(stage, cfg)

    def extra_inputs(self, cfg: Config, stage: str, run_dir: Path) -> list[Path]:
        """Segment cuts the 10 Hz commands of ``01_ingest``."""
        if stage == "segment":
            return sorted((run_dir / "01_ingest").glob("*/cmd_vel.parquet"))
        return []

    def ingest_context(self, cfg: Config) -> SonarGeometry:
        """Return the sonar ring's geometry: PointCloud points are matched to transducers."""
        c = self.config(cfg)
        sc = c.scene
        return SonarGeometry(
            tuple(sc.sonar_x_m),
            tuple(sc.sonar_y_m),
            tuple(math.radians(a) for a in sc.sonar_angles_deg),
            math.radians(c.ingest.sonar_angle_tolerance_deg),
        )

    def features(self, cfg: Config, episode: EpisodeSignals) -> EpisodeFeatures:
        """1 Hz decisions: fd, ld, rd, the flag, the commanded speeds."""
        note = episode.get("annotation")
        table, stats = tunnel_features(
            episode.require("sonar"), episode.require("cmd_vel"), episode.get("pose"), note,
            self.config(cfg), episode.episode_id,
        )  # fmt: skip
        return EpisodeFeatures(table, stats)

    def extract_metrics(self, cfg: Config, features: pd.DataFrame) -> dict[str, Any]:
        """How ambiguous the state -> action mapping is with and without the flag."""
        return {"ambiguity": ambiguity_report(features)}

    def lerobot_features(self, cfg: Config) -> LeRobotFeatures:
        """Return the state the paper's GMR reads ([flag, fd, ld, rd]) and the speeds."""
        return LeRobotFeatures("pioneer_3dx", ("flag", "fd", "ld", "rd"), ("lsp", "asp"))

    def segment(
        self, cfg: Config, run_dir: Path, features: pd.DataFrame, episode_ids: dict[int, str]
    ) -> Segmentation:
        """Route actions from the commanded speeds."""
        return segment_tunnel(self.config(cfg), run_dir, features, episode_ids)

    def fit(
        self, cfg: Config, run_dir: Path, features: pd.DataFrame, parent: dict[str, Any] | None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """GMM/GMR, the action classifier, the no-flag ablation, the route statistics."""
        segs_path = run_dir / "03_segment" / "segments.parquet"
        segs = read_table(segs_path).to_pandas() if segs_path.exists() else None
        return fit_tunnel(self.config(cfg), features, segs, parent)

    def reproduce(
        self, cfg: Config, ctx: ReproduceContext
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """Drive the policy in closed loop in every scene, with the no-flag ablation."""
        return reproduce_tunnel(self.config(cfg), ctx)

    def supervisor(self, cfg: Config, ctx: ImproveContext) -> SupervisorLoop:
        """Return the loop whose supervisor takes over where the robot goes wrong."""
        return TunnelLoop(self.config(cfg), ctx)

    def headline(self, cfg: Config, metrics: dict[str, Any]) -> list[HeadlineRow]:
        """Return the paper's claims next to ours."""
        return tunnel_headline(self.config(cfg), metrics)

    def figures(self, cfg: Config, data: ReportInputs, figdir: Path) -> list[Figure]:
        """Draw the flag's effect, routes, segmentation, the GMM, the driven routes."""
        return tunnel_figures(self.config(cfg), data, figdir)

    def tables(self, cfg: Config, metrics: dict[str, Any]) -> list[Table]:
        """Tabulate the closed-loop ablation of the policy's parts (reproduce.variants)."""
        return tunnel_tables(metrics)

    def record(self, cfg: Config, seed: int, index: int, path: Path) -> SynthRecord:
        """One loop of the route driven by the simulated operator."""
        c = self.config(cfg)
        st = record_tunnel_demo(c.scene, c.operator, seed, path, loop_index=index)
        detail = {"actions": st.actions, "min_clearance_m": round(st.min_clearance_m, 4)}
        return SynthRecord(st.duration_s, st.messages, st.collisions, detail)
