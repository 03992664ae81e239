"""The reactive family's hooks: any range sensor -> named sectors -> a per-action GMM policy."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd

from lfdpipe._configload import to_plain
from lfdpipe.documents import Json
from lfdpipe.errors import InputError
from lfdpipe.io.artefacts import ModelMeta, Parent
from lfdpipe.io.episode import EpisodeSignals
from lfdpipe.io.lerobot import LeRobotFeatures
from lfdpipe.io.signals import SONAR_RING, IngestContext
from lfdpipe.report.metrics import ReproduceMetrics, RunMetrics
from lfdpipe.schemas import FEATURES_COMMON, read_table
from lfdpipe.sections import Config
from lfdpipe.signal.ambiguity import ambiguity_report
from lfdpipe.tasks.base import (
    EpisodeFeatures,
    Figure,
    HeadlineRow,
    ImproveContext,
    ReportInputs,
    ReproduceContext,
    Segmentation,
    Shadow,
    SupervisorLoop,
    SynthRecord,
    Table,
    Task,
)
from lfdpipe.tasks.reactive.config import (
    ReactiveConfig,
    registered_demonstrators,
    registered_sensor_kinds,
    sensor_kind,
)
from lfdpipe.tasks.reactive.features import reactive_features
from lfdpipe.tasks.reactive.fit import fit_reactive, reactive_meta
from lfdpipe.tasks.reactive.improve import ReactiveLoop
from lfdpipe.tasks.reactive.layouts import registered_layouts
from lfdpipe.tasks.reactive.report import reactive_figures, reactive_headline, reactive_tables
from lfdpipe.tasks.reactive.reproduce import reproduce_reactive
from lfdpipe.tasks.reactive.runtime import ReactivePolicy
from lfdpipe.tasks.reactive.segment import segment_reactive
from lfdpipe.tasks.reactive.sensing import geometry
from lfdpipe.tasks.reactive.shadow import reactive_shadow
from lfdpipe.tasks.reactive.synth import TOPICS, record_reactive_demo, topic_rows
from lfdpipe.tasks.reactive.windows import model_config
from lfdpipe.tasks.rounds import GivenLogs, given_source

__all__ = ["ReactiveTask"]


class ReactiveTask(GivenLogs, Task[ReactiveConfig]):
    """A mobile robot of any range sensor and action set, configured, not programmed."""

    name = "reactive"
    description = (
        "reactive policy of a mobile robot: any range sensor, named sectors, any action "
        "vocabulary (per-action GMM; evaluation against k-NN/RandomForest; closed loop in 2-D "
        "or PyBullet; the supervisor loop with a simulated demonstrator)"
    )
    config_class = ReactiveConfig
    stages = ("ingest", "extract", "segment", "fit", "reproduce", "improve", "report")
    depends = {
        "extract": ("sensor", "actions"),
        "segment": ("actions",),
        "fit": ("actions",),
        "reproduce": ("sensor", "extract", "actions", "operator"),
        "report": ("report",),
    }
    features_schema = FEATURES_COMMON
    features_extra = True
    synth_stem = "run"
    synth_topics = TOPICS

    def synth_world_of(self, cfg: Config) -> str:
        """Return the ``[scene]`` simulator the demonstrations are recorded in."""
        if self.config(cfg).scene.simulator == "pybullet":
            return "PyBullet world (walls and boxes as bodies, rays cast; kinematic robot)"
        return "2-D world (walls and boxes, kinematic robot)"

    def plugins(self) -> dict[str, list[str]]:
        """Return the registered sensor kinds, scene layouts and demonstrators."""
        return {
            "sensor.kind": list(registered_sensor_kinds()),
            "scene.layout": list(registered_layouts()),
            "operator.kind": list(registered_demonstrators()),
        }

    def stage_config(self, stage: str, cfg: Config) -> dict[str, Json]:
        """Ingest depends on the sensor when its kind needs a geometry (a PointCloud ring)."""
        c = self.config(cfg)
        if stage == "ingest":
            needs = sensor_kind(c.sensor.kind).geometry is not None
            return {"sensor": to_plain(c.sensor)} if needs else {}
        return super().stage_config(stage, cfg)

    def policy(self, cfg: Config, arrays: dict[str, np.ndarray], meta: ModelMeta) -> ReactivePolicy:
        """Return the policy with the driver of ``[reproduce]``, at the window its fit chose."""
        m = reactive_meta(meta)
        c = model_config(self.config(cfg), m.get("settings"))
        return ReactivePolicy(c, arrays, tuple(m["actions"]), m.get("side_width"))

    def shadow(
        self, cfg: Config, arrays: dict[str, np.ndarray], meta: ModelMeta,
        episodes: list[EpisodeSignals],
    ) -> Shadow:  # fmt: skip
        """Run the policy along the logs: its action beside the operator's, per decision."""
        return reactive_shadow(self.policy(cfg, arrays, meta), episodes)

    def ingest_context(self, cfg: Config) -> IngestContext:
        """Return the ring geometry for a PointCloud sensor (``sonar_ring``), else nothing."""
        ring = geometry(self.config(cfg).sensor)
        return IngestContext({SONAR_RING: ring} if ring is not None else {})

    def features(self, cfg: Config, episode: EpisodeSignals) -> EpisodeFeatures:
        """Sector features at the decision rate, the demonstrated action, the command."""
        table, stats = reactive_features(self.config(cfg), episode)
        return EpisodeFeatures(table, stats)

    def extract_metrics(self, cfg: Config, features: pd.DataFrame) -> dict[str, object]:
        """How ambiguous features -> action is, with and without the flag.

        k-NN accuracy leave-one-episode-out (the flag as a context neighbours share) and
        H(action | state bin) in bits, on the sectors alone and with the flag rule; of
        the demonstrated action (``actions.source = "labels"``), else of the
        annotation's ground truth (``actions.truth``), never learned from.
        """
        c = self.config(cfg)
        label = "action" if c.actions.source == "labels" else "truth"
        if features[label].isna().all() or features["episode_index"].nunique() < 2:
            return {}
        flag = "flag" if c.extract.flag != "none" else None
        return {
            "ambiguity": ambiguity_report(
                features, sectors=tuple(c.extract.sectors), flag=flag, label=label
            )
        }

    def lerobot_features(self, cfg: Config) -> LeRobotFeatures:
        """Return the sector distances (and route flag) the policy reads, the speeds."""
        c = self.config(cfg)
        state = tuple(c.extract.sectors) + (("flag",) if c.extract.flag == "route" else ())
        return LeRobotFeatures(c.sensor.kind + "_robot", state, ("lsp", "asp"))

    def extra_inputs(self, cfg: Config, stage: str, run_dir: Path) -> list[Path]:
        """Return the inputs a stage reads besides the previous stage's outputs.

        ``segment.method = "commands"`` cuts the command (and truth) signals of
        ``01_ingest``; ``reproduce.no_flag`` fits a policy on ``03_segment``'s segments,
        and ``reproduce.route`` checks the demonstrations' against it.
        """
        c = self.config(cfg)
        if stage == "reproduce" and (c.reproduce.no_flag or c.reproduce.route):
            return [run_dir / "03_segment" / "segments.parquet"]
        if stage != "segment" or c.segment.method != "commands":
            return []
        names = [c.actions.command_signal, "table", *([c.actions.truth] if c.actions.truth else [])]
        return sorted(p for n in names for p in (run_dir / "01_ingest").glob(f"*/{n}.parquet"))

    def segment(
        self, cfg: Config, run_dir: Path, features: pd.DataFrame, episode_ids: dict[int, str]
    ) -> Segmentation:
        """Cut runs of one demonstrated action (or of the command stream)."""
        return segment_reactive(self.config(cfg), run_dir, features, episode_ids)

    def fit(
        self, cfg: Config, run_dir: Path, features: pd.DataFrame, parent: Parent | None
    ) -> tuple[dict[str, np.ndarray], ModelMeta]:
        """Fit the per-action GMM classifier, the actions' commands and what demonstrations show."""
        segs_path = run_dir / "03_segment" / "segments.parquet"
        segs = read_table(segs_path).to_pandas() if segs_path.exists() else None
        return fit_reactive(self.config(cfg), features, segs, parent, run_dir)

    def reproduce(
        self, cfg: Config, ctx: ReproduceContext
    ) -> tuple[ReproduceMetrics, dict[str, object]]:
        """Leave-one-episode-out evaluation; the closed loop when a scene is given."""
        return reproduce_reactive(self.config(cfg), ctx)

    def supports(self, stage: str, cfg: Config | None = None) -> bool:
        """Improve needs a scene to drive in and a sensor the simulator can log."""
        if stage != "improve" or cfg is None:
            return super().supports(stage, cfg)
        c = self.config(cfg)
        simulable = sensor_kind(c.sensor.kind).message is not None
        return c.scene.given and c.reproduce.closed_loop and simulable

    def improve_source(self, cfg: Config) -> str:
        """Say where the improve stage's initial data come from (for ``lfd run``)."""
        imp = self.config(cfg).improve
        if imp.weak_start_demos:
            cut = f", {imp.weak_start_s:g} s each" if imp.weak_start_s else ""
            n = imp.weak_start_demos
            return f"{n} demonstrations it records itself{cut} (improve.weak_start_demos)"
        return given_source(imp.initial_input, self.config(cfg).ingest.input)

    def improve_logs(self, cfg: Config, out: Path) -> list[Path]:
        """Return the weak start: demonstrations recorded into ``out/initial``, or given."""
        c = self.config(cfg)
        imp = c.improve
        if not imp.weak_start_demos:
            return self.improve_inputs(cfg)
        rec = c
        if imp.weak_start_s:
            rec = dataclasses.replace(
                c, scene=dataclasses.replace(c.scene, time_limit_s=imp.weak_start_s)
            )
        (out / "initial").mkdir(parents=True, exist_ok=True)
        logs = []
        for i in range(imp.weak_start_demos):
            path = out / "initial" / f"{self.synth_stem}_{i:03d}.mcap"
            self.record(rec, c.synth.seed + i, i, path)
            logs.append(path)
        return logs

    def supervisor(self, cfg: Config, ctx: ImproveContext) -> SupervisorLoop:
        """Return the loop in which the ``[operator]`` demonstrator corrects failed scenes."""
        c = self.config(cfg)
        if not self.supports("improve", cfg):
            raise InputError(
                "lfd improve drives the closed loop: it needs a [scene] (walls or a layout, "
                "starts, waypoints), reproduce.closed_loop and a sensor kind that can be "
                f"simulated (laserscan, pointcloud; [sensor] kind is {c.sensor.kind!r})"
            )
        return ReactiveLoop(c, ctx)

    def claims(self, cfg: Config) -> dict[str, str]:
        """Return ``[report] claims``: a document's figure per headline quantity."""
        return dict(self.config(cfg).report.claims)

    def headline(self, cfg: Config, metrics: RunMetrics) -> list[HeadlineRow]:
        """Measured numbers: accuracy against the baselines, the closed loop."""
        return reactive_headline(metrics)

    def figures(self, cfg: Config, data: ReportInputs, figdir: Path) -> list[Figure]:
        """Features by action, the evaluation, the driven paths."""
        return reactive_figures(self.config(cfg), data, figdir)

    def tables(self, cfg: Config, metrics: RunMetrics) -> list[Table]:
        """Tabulate the held-out confusion matrices of the policy and its baselines."""
        return reactive_tables(self.config(cfg), metrics)

    def synth_topic_rows(self, cfg: Config) -> tuple[tuple[str, str, str, str], ...]:
        """Return the topics of ``[ingest.topics]`` the config's logs are written on."""
        return topic_rows(self.config(cfg))

    def record(self, cfg: Config, seed: int, index: int, path: Path) -> SynthRecord:
        """One demonstration by the ``[operator]`` demonstrator in the ``[scene]`` simulator."""
        c = self.config(cfg)
        st = record_reactive_demo(c, seed, index, path)
        detail = {"actions": st.actions, "lap": st.lap}
        return SynthRecord(st.duration_s, st.messages, st.collisions, detail)
