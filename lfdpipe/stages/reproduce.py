"""``lfd reproduce``: the learned skill run in PyBullet behind the safety monitor, scored.

The shell finds the model (``--model``, or the version of the config's ``fit.name`` fitted
on these features with this config - :func:`~lfdpipe.stages.fit.config_model`),
loads it with the segmented features and hands both to the task's ``reproduce`` hook
(frame-skill: TP-GMR on the arm in the config's cell,
:mod:`lfdpipe.tasks.frameskill.reproduce`, the skim's :mod:`lfdpipe.tasks.skim.reproduce`;
reactive: the policy in closed loop, :mod:`lfdpipe.tasks.reactive.reproduce`), which writes
``rollouts.parquet``, ``events.parquet``, ``metrics.json`` and ``repro.mcap`` into the
stage's temporary folder.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from lfdpipe._configload import to_plain
from lfdpipe.config import Config
from lfdpipe.errors import InputError
from lfdpipe.io.artefacts import load_model, model_json
from lfdpipe.schemas import EVENTS, ROLLOUTS, OutputSchema, read_table
from lfdpipe.stages._manifest import file_record
from lfdpipe.stages._runner import StagePlan, run_stage
from lfdpipe.stages.fit import config_model
from lfdpipe.tasks import ReproduceContext, get_task

__all__ = ["reproduce", "plan", "STAGE_DIR"]

STAGE_DIR = "05_reproduce"
_INPUTS = (
    "03_segment/features.parquet",
    "03_segment/segments.parquet",
    "02_extract/frames.parquet",
)


def plan(cfg: Config, run_dir: Path, model: str | None = None) -> StagePlan:
    """Return the stage folder, input records and config this stage would run with."""
    name, version = config_model(cfg, run_dir, model)
    inputs = []
    found = model_json(run_dir / "models", name, version)
    if found is not None:
        inputs.append(file_record(found, run_dir))
    inputs += [file_record(run_dir / f, run_dir) for f in _INPUTS if (run_dir / f).exists()]
    config = {
        "task": cfg.task,
        "reproduce": to_plain(cfg.reproduce),
        "scene": to_plain(cfg.scene),
        "model": model,
    }
    config |= get_task(cfg.task).stage_config("reproduce", cfg)
    outputs = {"rollouts.parquet": OutputSchema(ROLLOUTS), "events.parquet": OutputSchema(EVENTS)}
    return StagePlan("reproduce", run_dir / STAGE_DIR, inputs, config, outputs)


def reproduce(
    cfg: Config,
    run_dir: Path,
    model: str | None = None,
    force: bool = False,
    gui: bool = False,
) -> dict[str, Any]:
    """Reproduce and score every scene; write ``05_reproduce/``; return ``metrics.json``."""
    the_plan = plan(cfg, run_dir, model)
    if not (run_dir / "03_segment" / "features.parquet").exists():
        raise InputError(f"{run_dir / '03_segment'}: no segmented features (run lfd segment first)")
    task = get_task(cfg.task)

    def build(tmp: Path) -> dict[str, object]:
        name, version = config_model(cfg, run_dir, model)
        arrays, meta = load_model(run_dir / "models", name, version)
        feats = read_table(run_dir / "03_segment" / "features.parquet").to_pandas()
        ctx = ReproduceContext(run_dir, tmp, name, arrays, meta, feats, gui)
        _, fields = task.reproduce(cfg, ctx)
        return fields

    return run_stage(the_plan, build, force, result="metrics.json")
