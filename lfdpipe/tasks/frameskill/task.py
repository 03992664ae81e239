"""The frame-skill family's hooks: any arm URDF, named frames, sub-tasks -> TP-GMM per sub-task."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, Never, Protocol, TypeVar, cast

import numpy as np
import pandas as pd

from lfdpipe.documents import Json
from lfdpipe.errors import ConfigError
from lfdpipe.io.artefacts import ModelMeta, Parent
from lfdpipe.io.episode import EpisodeSignals
from lfdpipe.io.lerobot import POSE, LeRobotFeatures
from lfdpipe.report.document import Table
from lfdpipe.report.metrics import ReproduceMetrics, RunMetrics
from lfdpipe.schemas import FEATURES_COMMON
from lfdpipe.sections import Config, ReportClaims
from lfdpipe.tasks.base import (
    EpisodeFeatures,
    Figure,
    HeadlineRow,
    ImproveContext,
    Policy,
    ReportInputs,
    ReproduceContext,
    Segmentation,
    Shadow,
    SupervisorLoop,
    SynthBatch,
    SynthRecord,
    Task,
)
from lfdpipe.tasks.frameskill.cells import cell_of, config_cell, registered_cells
from lfdpipe.tasks.frameskill.config import (
    FrameSkillConfig,
    FrameSkillExtract,
    FrameSkillFit,
    FrameSkillSegment,
    Skill,
)
from lfdpipe.tasks.frameskill.features import frameskill_features
from lfdpipe.tasks.frameskill.fit import fit_frameskill, fit_tables, frameskill_meta
from lfdpipe.tasks.frameskill.frames import read_frames
from lfdpipe.tasks.frameskill.improve import TabletopLoop, record_weak_start
from lfdpipe.tasks.frameskill.report import frameskill_figures, frameskill_headline
from lfdpipe.tasks.frameskill.reproduce import reproduce_frameskill
from lfdpipe.tasks.frameskill.runtime import FrameSkillPolicy
from lfdpipe.tasks.frameskill.segment import segment_frameskill
from lfdpipe.tasks.frameskill.shadow import frameskill_shadow
from lfdpipe.tasks.frameskill.synth import TOPICS, record_frameskill_demo
from lfdpipe.tasks.rounds import GivenLogs, given_source

__all__ = [
    "FrameSkillTask", "TabletopCell", "TABLETOP", "SkillHooks", "SkillParts", "episode_features",
    "skill_lerobot_features", "with_next_and_frames",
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
    @property
    def report(self) -> ReportClaims: ...  # noqa: D102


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
        self, cfg: Config, run_dir: Path, features: pd.DataFrame, parent: Parent | None
    ) -> tuple[dict[str, np.ndarray], ModelMeta]:
        """Fit a TP-GMM per sub-task over its frames, and the world-frame comparison."""
        c = self.parts(cfg)
        return fit_frameskill(c.skill, c.fit, features, *fit_tables(run_dir), parent)

    def claims(self, cfg: Config) -> Mapping[str, str]:
        """Return ``[report] claims``: a document's figure per headline quantity."""
        return dict(self.parts(cfg).report.claims)


class TabletopCell(GivenLogs, SkillHooks[FrameSkillConfig]):
    """The family's own cell: any arm URDF on a table, boxes as obstacles (``tabletop``)."""

    name = "tabletop"
    description = (
        "any URDF on a table, boxes as obstacles, frames drawn from [scene.frames]; success "
        "when every sub-task ends within tolerance_m of its target"
    )
    config_class = FrameSkillConfig
    stages = ("ingest", "extract", "segment", "fit", "reproduce", "improve", "report")
    depends = {
        "extract": ("skill",),
        "segment": ("skill",),
        "fit": ("skill",),
        "reproduce": ("robot", "skill", "extract"),
        "report": ("report",),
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
    ) -> tuple[ReproduceMetrics, dict[str, object]]:
        """Run unseen placements on the arm with both models; score the demonstrations."""
        return reproduce_frameskill(self.config(cfg), ctx)

    def supports(self, stage: str, cfg: Config | None = None) -> bool:
        """Improve needs MCAP logs to start from (or records its own) read by topic.

        The loop's logs - its weak start, the corrections - are ROS 2 MCAP with the tool
        pose on a topic, as ``lfd synth`` writes them: a config reading the pose from
        a table (CSV, LeRobot) cannot ingest them.
        """
        if stage != "improve" or cfg is None:
            return super().supports(stage, cfg)
        c = self.config(cfg)
        if c.extract.pose_signal not in c.ingest.topics:
            return False
        return bool(c.improve.weak_start_demos or self.improve_inputs(cfg))

    def improve_source(self, cfg: Config) -> str:
        """Say where the improve stage's initial data come from (for ``lfd run``)."""
        c = self.config(cfg)
        imp = c.improve
        if imp.weak_start_demos:
            held = ", ".join(imp.weak_start_fixed)
            fixed = f", {held} held still" if held else ""
            n = imp.weak_start_demos
            return f"{n} demonstrations it records itself{fixed} (improve.weak_start_demos)"
        return given_source(imp.initial_input, c.ingest.input)

    def improve_logs(self, cfg: Config, out: Path) -> list[Path]:
        """Return the weak start: demonstrations recorded into ``out/initial``, or given."""
        c = self.config(cfg)
        if not c.improve.weak_start_demos:
            return self.improve_inputs(cfg)
        return record_weak_start(c, out / "initial")

    def supervisor(self, cfg: Config, ctx: ImproveContext) -> SupervisorLoop:
        """Return the loop in unseen placements: the demonstrator takes over where one fails."""
        return TabletopLoop(self.config(cfg), ctx)

    def policy(
        self, cfg: Config, arrays: dict[str, np.ndarray], meta: ModelMeta
    ) -> FrameSkillPolicy:
        """Return the skill that plans for the frames given and reads the plan at each tick."""
        return FrameSkillPolicy(self.config(cfg), arrays, frameskill_meta(meta))

    def shadow(
        self, cfg: Config, arrays: dict[str, np.ndarray], meta: ModelMeta,
        episodes: list[EpisodeSignals],
    ) -> Shadow:  # fmt: skip
        """Run the skill along the logs: its targets beside the operator's tool."""
        return frameskill_shadow(self.policy(cfg, arrays, meta), episodes)

    def headline(self, cfg: Config, metrics: RunMetrics) -> list[HeadlineRow]:
        """Measured numbers: TP-GMM against the world frame, the demonstrations."""
        return frameskill_headline(metrics)

    def figures(self, cfg: Config, data: ReportInputs, figdir: Path) -> list[Figure]:
        """Tool paths of unseen placements, end errors per sub-task."""
        return frameskill_figures(self.config(cfg), data, figdir)

    def record(self, cfg: Config, seed: int, index: int, path: Path) -> SynthRecord:
        """One demonstration of every sub-task for newly drawn frame poses."""
        st = record_frameskill_demo(self.config(cfg), seed, index, path)
        return SynthRecord(st.duration_s, st.messages, st.collisions, {"frames": st.frames})


#: The family's own cell (``[scene] kind = "tabletop"``, the default).
TABLETOP = TabletopCell()


class FrameSkillTask(SkillHooks[Config]):
    """An arm whose skill is sub-tasks relative to task frames, configured, not programmed.

    The learning hooks are the family's (:class:`SkillHooks`) for every config; the
    scene's - reproduce, the supervisor loop, the report's rows and figures, ``lfd
    synth`` - are the cell's that ``[scene] kind`` names (:mod:`.cells`: the family's
    ``tabletop``, the skim's ``dross_bath``, a package's own).
    """

    name = "frameskill"
    description = (
        "frame skill of an arm: any URDF, named task frames, sub-tasks in order "
        "(TP-GMM per sub-task, IK execution behind the safety monitor; the cell an arm works "
        "in is [scene] kind)"
    )
    config_class = FrameSkillConfig
    stages = ("ingest", "extract", "segment", "fit", "reproduce", "improve", "report")
    features_schema = FEATURES_COMMON
    features_extra = True
    synth_stem = "demo"
    synth_topics = TOPICS

    def config_class_for(self, data: Mapping[str, object]) -> type[Config]:
        """Return the config class of the cell ``[scene] kind`` names."""
        return cell_of(data).config_class

    def plugins(self) -> dict[str, list[str]]:
        """Return the registered cells (``scene.kind``)."""
        return {"scene.kind": list(registered_cells())}

    def cell(self, cfg: Config) -> Task[Any]:
        """Return the cell ``cfg`` works in (its ``[scene] kind``)."""
        return config_cell(cfg)

    def config(self, cfg: Config) -> Config:
        """Return ``cfg`` when it is a config of the family (of its cell's class).

        Raises
        ------
        ConfigError
            When ``cfg`` belongs to another task.
        """
        want = self.cell(cfg).config_class if cfg.task == self.name else self.config_class
        if not isinstance(cfg, want):
            raise ConfigError(
                f"task {self.name!r} got a config of task {cfg.task!r} "
                f"({type(cfg).__name__}, expected {want.__name__})"
            )
        return cfg

    def supports(self, stage: str, cfg: Config | None = None) -> bool:
        """Whether the family has the stage (with ``cfg``: whether its cell runs it)."""
        if cfg is None:
            return stage in self.stages
        return self.cell(self.config(cfg)).supports(stage, cfg)

    def stage_config(self, stage: str, cfg: Config) -> dict[str, Json]:
        """Return what the cell's ``stage`` depends on beyond its own section."""
        return self.cell(self.config(cfg)).stage_config(stage, cfg)

    def extra_inputs(self, cfg: Config, stage: str, run_dir: Path) -> list[Path]:
        """Return the cell's further inputs of ``stage``."""
        return self.cell(self.config(cfg)).extra_inputs(cfg, stage, run_dir)

    def lerobot_features(self, cfg: Config) -> LeRobotFeatures | None:
        """Return the tool pose, the next sample's pose as the action, each frame's pose."""
        return self.cell(self.config(cfg)).lerobot_features(cfg)

    def reproduce(
        self, cfg: Config, ctx: ReproduceContext
    ) -> tuple[ReproduceMetrics, dict[str, object]]:
        """Reproduce in the cell's scenes and judge the runs the cell's way."""
        return self.cell(self.config(cfg)).reproduce(cfg, ctx)

    def improve_inputs(self, cfg: Config) -> list[Path]:
        """Return the raw logs the cell's supervisor loop starts from."""
        return self.cell(self.config(cfg)).improve_inputs(cfg)

    def improve_source(self, cfg: Config) -> str:
        """Say where the cell's supervisor loop's weak start comes from."""
        return self.cell(self.config(cfg)).improve_source(cfg)

    def improve_logs(self, cfg: Config, out: Path) -> list[Path]:
        """Return (or record into ``out``) the cell's weak start."""
        return self.cell(self.config(cfg)).improve_logs(cfg, out)

    def supervisor(self, cfg: Config, ctx: ImproveContext) -> SupervisorLoop:
        """Return the cell's part of the supervisor loop."""
        return self.cell(self.config(cfg)).supervisor(cfg, ctx)

    def policy(
        self, cfg: Config, arrays: dict[str, np.ndarray], meta: ModelMeta
    ) -> Policy[Never, object]:
        """Return the cell's policy runtime."""
        return self.cell(self.config(cfg)).policy(cfg, arrays, meta)

    def shadow(
        self, cfg: Config, arrays: dict[str, np.ndarray], meta: ModelMeta,
        episodes: list[EpisodeSignals],
    ) -> Shadow:  # fmt: skip
        """Run the cell's policy along the logs (``lfd act``)."""
        return self.cell(self.config(cfg)).shadow(cfg, arrays, meta, episodes)

    def headline(self, cfg: Config, metrics: RunMetrics) -> list[HeadlineRow]:
        """Return the cell's headline rows."""
        return self.cell(self.config(cfg)).headline(cfg, metrics)

    def figures(self, cfg: Config, data: ReportInputs, figdir: Path) -> list[Figure]:
        """Draw the cell's figures (the family's model figures among them)."""
        return self.cell(self.config(cfg)).figures(cfg, data, figdir)

    def claims(self, cfg: Config) -> Mapping[str, str]:
        """Return what the cell's document claims per headline quantity."""
        return self.cell(self.config(cfg)).claims(cfg)

    def tables(self, cfg: Config, metrics: RunMetrics) -> list[Table]:
        """Return the cell's own report tables."""
        return self.cell(self.config(cfg)).tables(cfg, metrics)

    def synth_topic_rows(self, cfg: Config) -> tuple[tuple[str, str, str, str], ...]:
        """Return what the cell's recorded logs hold."""
        return self.cell(self.config(cfg)).synth_topic_rows(cfg)

    def record(self, cfg: Config, seed: int, index: int, path: Path) -> SynthRecord:
        """Record one demonstration by the cell's demonstrator."""
        return self.cell(self.config(cfg)).record(cfg, seed, index, path)

    def synth_batches(self, cfg: Config) -> list[SynthBatch]:
        """Return the folders ``lfd synth`` records in the cell."""
        return self.cell(self.config(cfg)).synth_batches(cfg)
