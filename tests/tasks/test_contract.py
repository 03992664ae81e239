"""Every shipped config through every stage its task supports, on one tiny episode.

The checks are :func:`lfdpipe.testing.check_task` (in the spirit of scikit-learn's
``check_estimator``), which a plugin's own tests call the same way
(``tests/tasks/test_plugin.py`` runs it on the tiny task of a user's package).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from lfdpipe.stages.ingest import find_logs
from lfdpipe.tasks import get_task, load_config
from lfdpipe.testing import check_task
from tests.conftest import CONFIGS

#: The smallest settings that still run every stage of a task (one scene, one round).
TINY = {
    "tunnel": [
        "scene.starts=[[2.5, 0.0, -0.643]]", "reproduce.unseen_scenes=0",
        "reproduce.no_flag=false", "reproduce.variants=[]", "improve.max_rounds=1",
        "improve.weak_start_demos=0",
    ],
    "skim": [
        "reproduce.training_scenes=1", "reproduce.generalisation_scenes=0",
        "reproduce.budget_scenes=0", "reproduce.balls=false", 'reproduce.sweep_limit=""',
        "improve.fixed_bucket_demos=0",
        "improve.max_rounds=1", "improve.corrections_per_round=1",
        "improve.bucket_moves_m=[[-0.15, 0.0, 0.0]]",
    ],
    "corridor": ["scene.starts=[[2, 0.8, 0]]"],
    "reach": ["reproduce.placements=1"],
    "reach-lerobot": ["reproduce.placements=1"],
}  # fmt: skip

#: Every shipped config (one per example of a task or family), by file stem.
SHIPPED = sorted(p.stem for p in CONFIGS.glob("*.toml"))


@pytest.mark.slow
@pytest.mark.parametrize("stem", SHIPPED)
def test_every_stage_on_a_tiny_episode(tmp_path: Path, stem: str) -> None:
    config = CONFIGS / f"{stem}.toml"
    cfg = load_config(config)
    log = find_logs(cfg.ingest.input)[0]
    data = tmp_path / "input"
    data.mkdir()
    (data / log.name).symlink_to(log)
    sets = [*TINY.get(stem, []), f"improve.initial_input='{data}'"]
    done = check_task(config, tmp_path / "run", sets, data)
    task = get_task(cfg.task)
    assert done.task == cfg.task
    assert done.stages == tuple(s for s in task.stages if task.supports(s, cfg))
    assert done.episodes >= 1 and done.samples > 0
    if "reproduce" in done.stages:  # every shipped config has a scene: both kinds of run
        m = json.loads((tmp_path / "run" / "05_reproduce" / "metrics.json").read_text())
        assert {r["mode"] for r in m["scenarios"]} == {"autonomous", "manual"}
        assert (tmp_path / "run" / "05_reproduce" / "repro.mcap").stat().st_size > 0
