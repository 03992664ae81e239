"""The frame-skill family's hooks: any arm URDF, named frames, sub-tasks -> TP-GMM per sub-task."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol, TypeVar, cast

import numpy as np
import pandas as pd

from lfdpipe.io.episode import EpisodeSignals
from lfdpipe.io.lerobot import POSE, LeRobotFeatures
from lfdpipe.schemas import FEATURES_COMMON
from lfdpipe.sections import Config
from lfdpipe.tasks.base import (
    EpisodeFeatures,
    Figure,
    HeadlineRow,
    ReportInputs,
    ReproduceContext,
    Segmentation,
    SynthRecord,
    Task,
)
from lfdpipe.tasks.frameskill.config import (
    FrameSkillConfig,
    FrameSkillExtract,
    FrameSkillFit,
    FrameSkillSegment,
    Skill,
)
from lfdpipe.tasks.frameskill.features import frameskill_features
from lfdpipe.tasks.frameskill.fit import fit_frameskill, fit_tables
from lfdpipe.tasks.frameskill.frames import read_frames
from lfdpipe.tasks.frameskill.report import frameskill_figures, frameskill_headline
from lfdpipe.tasks.frameskill.reproduce import reproduce_frameskill
from lfdpipe.tasks.frameskill.segment import segment_frameskill
from lfdpipe.tasks.frameskill.synth import TOPICS, record_frameskill_demo

__all__ = [
    "FrameSkillTask", "SkillHooks", "SkillParts", "episode_features", "skill_lerobot_features",
    "with_next_and_frames",
]  # fmt: skip


def episode_features(
    e: FrameSkillExtract, skill: Skill, episode: EpisodeSignals
) -> EpisodeFeatures:
    """Return an episode's tool pose on the common clock, seen from every task frame.

    The frames are named in ``frames.parquet`` as logged (their ``/tf_static`` child).
    """
    table, stats, frames = frameskill_features(e, skill, episode)
    names = {k: skill.frames[k].tf_child or k if k in skill.frames else k for k in frames}
    return EpisodeFeatures(table, stats, frames, names)


def skill_lerobot_features(skill: Skill, urdf: str) -> LeRobotFeatures:
    """Return the tool pose, the next sample's pose as the action, each frame's pose.

    The frames' columns are ``frame.<name>.x`` ... ``frame.<name>.qz`` (the pose
    ``[skill.frames.<name>] columns`` reads back), constant over an episode.
    """
    frames = tuple(f"frame.{n}.{a}" for n in skill.frames for a in POSE)
    action = tuple(f"next.{a}" for a in POSE)
    robot = Path(urdf).parent.name or Path(urdf).stem
    return LeRobotFeatures(robot, POSE, action, frames)


def with_next_and_frames(table: pd.DataFrame, skill: Skill, run_dir: Path) -> pd.DataFrame:
    """Return the segmented features with the next pose and each frame's world pose."""
    frames = read_frames(run_dir)
    pose = list(POSE)
    nxt = table.groupby("episode_index", sort=False)[pose].shift(-1)
    table[[f"next.{a}" for a in pose]] = nxt.fillna(table[pose]).to_numpy()
    for name in skill.frames:
        rows = frames[frames["prefix"] == name].set_index("episode_index")[pose]
        at = rows.reindex(table["episode_index"]).to_numpy()
        table[[f"frame.{name}.{a}" for a in pose]] = at
    return table


class SkillParts(Protocol):
    """The sections the family's learning hooks read: any config that holds them."""

    @property
    def extract(self) -> FrameSkillExtract: ...  # noqa: D102
    @property
    def skill(self) -> Skill: ...  # noqa: D102
    @property
    def segment(self) -> FrameSkillSegment: ...  # noqa: D102
    @property
    def fit(self) -> FrameSkillFit: ...  # noqa: D102


P = TypeVar("P", bound=Config)


class SkillHooks(Task[P]):
    """The family's learning hooks - features, segmentation, the TP-GMM fit, the export.

    Shared by every task whose config holds the family's ``[extract]``, ``[skill]``,
    ``[segment]`` and ``[fit]`` (:class:`SkillParts`): the family's own and the skim's.
    """

    def parts(self, cfg: Config) -> SkillParts:
        """Return the family's sections of ``cfg`` (the task's config)."""
        return cast(SkillParts, self.config(cfg))

    def features(self, cfg: Config, episode: EpisodeSignals) -> EpisodeFeatures:
        """Return the tool pose on the common clock, seen from every task frame."""
        c = self.parts(cfg)
        return episode_features(c.extract, c.skill, episode)

    def lerobot_table(self, cfg: Config, run_dir: Path) -> pd.DataFrame:
        """Return the segmented features with the next pose and each frame's world pose."""
        return with_next_and_frames(
            super().lerobot_table(cfg, run_dir), self.parts(cfg).skill, run_dir
        )

    def segment(
        self, cfg: Config, run_dir: Path, features: pd.DataFrame, episode_ids: dict[int, str]
    ) -> Segmentation:
        """Cut the configured sub-tasks in order, each by its rule."""
        frames = read_frames(run_dir)
        c = self.parts(cfg)
        return segment_frameskill(
            c.skill, c.segment, c.extract.rate_hz, features, frames, episode_ids
        )

    def fit(
        self, cfg: Config, run_dir: Path, features: pd.DataFrame, parent: dict[str, Any] | None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Fit a TP-GMM per sub-task over its frames, and the world-frame comparison."""
        c = self.parts(cfg)
        return fit_frameskill(c.skill, c.fit, features, *fit_tables(run_dir), parent)


class FrameSkillTask(SkillHooks[FrameSkillConfig]):
    """An arm whose skill is sub-tasks relative to task frames, configured, not programmed."""

    name = "frameskill"
    description = (
        "frame skill of an arm: any URDF, named task frames, sub-tasks in order "
        "(TP-GMM per sub-task, IK execution, world-frame GMR for comparison)"
    )
    config_class = FrameSkillConfig
    stages = ("ingest", "extract", "segment", "fit", "reproduce", "report")
    depends = {
        "extract": ("skill",),
        "segment": ("skill",),
        "fit": ("skill",),
        "reproduce": ("robot", "skill", "extract"),
    }
    features_schema = FEATURES_COMMON
    features_extra = True
    synth_stem = "demo"
    synth_topics = TOPICS

    def lerobot_features(self, cfg: Config) -> LeRobotFeatures:
        """Return the tool pose, the next sample's pose as the action, each frame's pose."""
        c = self.config(cfg)
        return skill_lerobot_features(c.skill, c.robot.urdf)

    def reproduce(
        self, cfg: Config, ctx: ReproduceContext
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """Run unseen placements on the arm with both models; score the demonstrations."""
        return reproduce_frameskill(self.config(cfg), ctx)

    def headline(self, cfg: Config, metrics: dict[str, Any]) -> list[HeadlineRow]:
        """Measured numbers: TP-GMM against the world frame, the demonstrations."""
        return frameskill_headline(metrics)

    def figures(self, cfg: Config, data: ReportInputs, figdir: Path) -> list[Figure]:
        """Tool paths of unseen placements, end errors per sub-task."""
        return frameskill_figures(self.config(cfg), data, figdir)

    def record(self, cfg: Config, seed: int, index: int, path: Path) -> SynthRecord:
        """One demonstration of every sub-task for newly drawn frame poses."""
        st = record_frameskill_demo(self.config(cfg), seed, index, path)
        return SynthRecord(st.duration_s, st.messages, st.collisions, {"frames": st.frames})
