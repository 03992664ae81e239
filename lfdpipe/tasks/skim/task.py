"""The dross bath: the skim seed's cell of the frame-skill family (``[scene] kind = "dross_bath"``).

``configs/skim.toml`` is a frame-skill config; what is the skim's own is this cell: the
zinc bath with its dross balls (:mod:`lfdpipe.sim.skim`), the simulated haptic operator
who records the demonstrations and works in closed loop as the manual baseline
(:mod:`lfdpipe.sim.teleop_skim`), the reproduction scored like the thesis (dross removal
within a budget, the limit sweep: :mod:`lfdpipe.tasks.skim.reproduce`), and the
supervisor who moves the bucket (:mod:`lfdpipe.tasks.skim.improve`).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from lfdpipe.io.lerobot import LeRobotFeatures
from lfdpipe.report.metrics import ReproduceMetrics, RunMetrics
from lfdpipe.schemas import FEATURES_COMMON
from lfdpipe.sections import Config
from lfdpipe.sim.teleop_skim import record_skim_demo
from lfdpipe.tasks.base import (
    Figure,
    HeadlineRow,
    ImproveContext,
    ReportInputs,
    ReproduceContext,
    SupervisorLoop,
    SynthBatch,
    SynthRecord,
)
from lfdpipe.tasks.frameskill.task import (
    SkillHooks,
    skill_lerobot_features,
)
from lfdpipe.tasks.skim.config import SkimConfig
from lfdpipe.tasks.skim.improve import SkimLoop, skim_initial_logs
from lfdpipe.tasks.skim.report import skim_figures, skim_headline
from lfdpipe.tasks.skim.reproduce import reproduce_skim
from lfdpipe.tasks.skim.synth import fixed_bucket_scene

__all__ = ["DrossBathCell", "DROSS_BATH"]


class DrossBathCell(SkillHooks[SkimConfig]):
    """Dross skimming of a zinc bath: sub-tasks T1-T3, TP-GMM with frames TP1-TP3.

    Its features, segmentation (``[skill.subtasks]`` T1-T3 by the family's rules, the
    DTW phase), fit and LeRobot table are the frame-skill family's (:class:`SkillHooks`).
    """

    name = "dross_bath"
    description = (
        "the skim seed's zinc bath: dross balls, the haptic operator, dross removal within a "
        "budget, the supervisor who moves the bucket (T1-T3, frames TP1-TP3)"
    )
    config_class = SkimConfig
    depends = {"report": ("report",)}
    features_schema = FEATURES_COMMON
    features_extra = True  # the family's pose, speed and frame views follow
    synth_stem = "demo"
    synth_topics = (
        ("/ee_pose", "geometry_msgs/msg/PoseStamped", "100 Hz", "tool centre point, world"),
        ("/joint_states", "sensor_msgs/msg/JointState", "25 Hz", "iiwa joints"),
        ("/tf_static", "tf2_msgs/msg/TFMessage", "once, latched", "TP1, TP2, TP3"),
        ("/teleop/annotation", "std_msgs/msg/String", "1 Hz + changes", "ground truth (JSON)"),
    )

    def lerobot_features(self, cfg: Config) -> LeRobotFeatures:
        """Return the family's: the tool pose, the next pose as the action, the frames."""
        c = self.config(cfg)
        return skill_lerobot_features(c.skill, c.scene.arm_urdf)

    def reproduce(
        self, cfg: Config, ctx: ReproduceContext
    ) -> tuple[ReproduceMetrics, dict[str, object]]:
        """TP-GMR cycles on the arm behind the safety monitor; the demonstrations replayed."""
        return reproduce_skim(self.config(cfg), ctx)

    def improve_inputs(self, cfg: Config) -> list[Path]:
        """Return the weak start's logs (none when it is recorded by the loop itself)."""
        if self.config(cfg).improve.fixed_bucket_demos:
            return []
        return super().improve_inputs(cfg)

    def improve_source(self, cfg: Config) -> str:
        """Say where the weak start comes from: recorded by the loop, or a folder of logs."""
        n = self.config(cfg).improve.fixed_bucket_demos
        if n:
            return f"{n} demonstrations it records itself (improve.fixed_bucket_demos)"
        return super().improve_source(cfg)

    def improve_logs(self, cfg: Config, out: Path) -> list[Path]:
        """Return the weak start: fixed-bucket demonstrations recorded into ``out``, or given."""
        return skim_initial_logs(self.config(cfg), out)

    def supervisor(self, cfg: Config, ctx: ImproveContext) -> SupervisorLoop:
        """Return the moved-bucket loop: the supervisor rakes and scoops where T3 misses."""
        return SkimLoop(self.config(cfg), ctx)

    def headline(self, cfg: Config, metrics: RunMetrics) -> list[HeadlineRow]:
        """Return the thesis' claims next to ours."""
        return skim_headline(metrics)

    def figures(self, cfg: Config, data: ReportInputs, figdir: Path) -> list[Figure]:
        """Segmentation, TP-GMM, reproduction, raking height, times, dross, scenes."""
        return skim_figures(self.config(cfg), data, figdir)

    def record(self, cfg: Config, seed: int, index: int, path: Path) -> SynthRecord:
        """One skimming cycle by the simulated haptic operator."""
        c = self.config(cfg)
        sk = record_skim_demo(c.scene, c.operator, seed, path)
        detail = {
            "subtask_s": {k: round(v, 3) for k, v in sk.subtask_s.items()},
            "min_clearance_m": round(sk.min_clearance_m, 4),
            "balls_in_bucket": sk.balls_in_bucket,
        }
        return SynthRecord(sk.duration_s, sk.messages, sk.collisions, detail)

    def synth_batches(self, cfg: Config) -> list[SynthBatch]:
        """Return the initial and update batches and the weak start (``weak_start_demos``)."""
        c = self.config(cfg)
        weak = replace(c, scene=fixed_bucket_scene(c.scene))
        note = (
            "lfd improve's weak start, demonstrations whose bucket never moves "
            "(improve.initial_input)."
        )
        return [
            *super().synth_batches(cfg),
            SynthBatch("weak_start", c.synth.weak_start_demos, c.synth.seed, weak, note),
        ]


#: The skim's cell (``[scene] kind = "dross_bath"``).
DROSS_BATH = DrossBathCell()
