"""The Dask executor: the same bytes as the local pool, and a killed worker's episode retried.

Runs on a real ``dask.distributed`` ``LocalCluster`` of two worker processes (started
once for the module, as ``lfd`` starts one per process).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from lfdpipe.executor import map_ordered
from lfdpipe.io.episode_log import EpisodeJob
from lfdpipe.sections import ExecutorConfig
from lfdpipe.stages.extract import extract
from lfdpipe.stages.ingest import _work, find_logs, ingest
from lfdpipe.tasks import load_config
from tests.conftest import CONFIGS

pytest.importorskip("distributed")

DASK = ExecutorConfig(kind="dask", workers=2)


def _tree(root: Path) -> dict[str, bytes]:
    """Every file below ``root``; manifests without their wall time."""
    out = {}
    for p in sorted(root.rglob("*")):
        if not p.is_file():
            continue
        data = p.read_bytes()
        if p.name == "_manifest.json":  # when it ran and how long it took aside
            doc = json.loads(data)
            doc.pop("wall_s", None)
            for rec in doc.get("outputs", []):
                rec.pop("mtime_ns", None)
            data = json.dumps(doc, sort_keys=True).encode()
        out[str(p.relative_to(root))] = data
    return out


def test_dask_and_the_local_pool_write_the_same_bytes(tmp_path: Path, runner) -> None:
    from lfdpipe.cli import app

    cfg = load_config(CONFIGS / "reach.toml")
    for name, sets in (
        ("local", ["executor.workers=1", "ingest.workers=1"]),
        ("dask", ['executor.kind="dask"']),
    ):  # fmt: skip  (1 process, 2 workers)
        c = load_config(CONFIGS / "reach.toml", sets)
        ingest(c, tmp_path / name)
        extract(c, tmp_path / name)
    local, dask = _tree(tmp_path / "local"), _tree(tmp_path / "dask")
    assert len(local) > 20 and local.keys() == dask.keys()
    differ = [k for k in local if local[k] != dask[k]]
    assert differ == []
    # where the work ran is not part of any result: the dask-built run is up to date
    args = ["run", str(CONFIGS / "reach.toml"), "--run-dir", str(tmp_path / "dask"), "--json"]
    res = runner.invoke(app, [*args, "--executor", "local", "--set", "reproduce.placements=1"])
    assert res.exit_code == 0, res.output
    ran = {s["stage"]: s["ran"] for s in json.loads(res.stdout)["stages"]}
    assert ran["ingest"] is False and ran["extract"] is False
    assert cfg.executor.kind == "local"  # the shipped default


def _dies_once(job: EpisodeJob) -> dict:
    """Ingest one log; the first attempt at episode 1 writes half of it and kills its worker."""
    marker = job.ep_dir.parent.parent / f"killed_{job.index}"
    if job.index == 1 and not marker.exists():
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.touch()
        job.ep_dir.mkdir(parents=True)
        (job.ep_dir / "ee_pose.parquet").write_bytes(b"PAR1 half a file")
        os._exit(1)  # the worker process dies mid-episode
    return _work(job)


def _jobs(out: Path) -> list[EpisodeJob]:
    cfg = load_config(CONFIGS / "reach.toml")
    logs = find_logs(cfg.ingest.input.resolve())[:4]
    return [
        EpisodeJob(cfg.ingest, cfg.task, None, p, f"sha-{i}", i, p.stem, out / "ep" / p.stem)
        for i, p in enumerate(logs)
    ]


def test_a_worker_killed_mid_episode_has_its_episode_retried(tmp_path: Path) -> None:
    got = map_ordered(_dies_once, _jobs(tmp_path / "dask"), DASK, "episodes")
    assert (tmp_path / "dask" / "killed_1").exists()  # the worker did die
    want = map_ordered(_work, _jobs(tmp_path / "local"), ExecutorConfig(workers=1), "episodes")
    assert [g["row"]["episode_id"] for g in got] == [w["row"]["episode_id"] for w in want]
    assert [g["row"] for g in got] == [w["row"] for w in want]
    # nothing of the attempt that died is kept: the episode's files are a clean run's
    assert _tree(tmp_path / "dask" / "ep") == _tree(tmp_path / "local" / "ep")
