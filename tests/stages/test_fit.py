"""lfd fit on the sample datasets, model versions, updates, lfd models."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from lfdpipe.cli import app
from lfdpipe.io.artefacts import load_model
from lfdpipe.stages.extract import extract
from lfdpipe.stages.ingest import ingest
from lfdpipe.stages.segment import segment
from lfdpipe.tasks import load_config
from lfdpipe.tasks.reactive.config import ReactiveConfig
from tests.conftest import CONFIGS, DATASETS, copy_run


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = {}
    for task in ("tunnel", "skim"):
        run = tmp_path_factory.mktemp(f"fit-{task}")
        cfg = load_config(CONFIGS / f"{task}.toml")
        # the initial batches only: the tunnel's update is tested below
        ingest(cfg, run, DATASETS / task / "initial")
        extract(cfg, run)
        segment(cfg, run)
        out[task] = run
    return out


def fit_json(runner: CliRunner, task: str, run: Path, *extra: str) -> dict:
    res = runner.invoke(
        app, ["fit", str(CONFIGS / f"{task}.toml"), "--run-dir", str(run), "--json", *extra]
    )
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


def test_tunnel_fit_version_and_update(
    runner: CliRunner, runs: dict[str, Path], tunnel_run: Path, tmp_path: Path
) -> None:
    doc = fit_json(runner, "tunnel", runs["tunnel"])
    assert doc["kind"] == "gmm-action-classifier" and doc["version"] == 1 and doc["created"]
    m = doc["metrics"]
    assert m["action_accuracy_train"] > 0.9
    assert set(doc["actions"]) == {"forward", "turn_left", "stop", "u_turn", "turn_right"}
    # the paper's GMR over [sectors, flag, lsp, asp]: K by BIC, the lowest kept
    gmr = m["gmr"]
    assert min(gmr["bic_curve"], key=lambda k: gmr["bic_curve"][k]) == str(gmr["n_components"])
    assert gmr["n_components"] >= 5
    # the drift width as the side sonars read it: the 3.0 m drift less the two side
    # transducers' 0.136 m from the middle (measured 2.717 m: window means, lane offsets)
    width = doc["side_width"]
    cfg = load_config(CONFIGS / "tunnel.toml")
    assert isinstance(cfg, ReactiveConfig)
    side_sum = cfg.scene.layout_params["width_m"] - 2 * abs(cfg.sensor.positions_m[0][1])
    assert abs(width["side_sum_m"] - side_sum) < 0.03 and width["decisions"] > 100
    # identical inputs: the existing version, not a duplicate
    again = fit_json(runner, "tunnel", runs["tunnel"])
    assert again["version"] == 1 and not again["created"]
    # the paper's update: warm-start from v1 with the initial and the update batch (the
    # sample run's segmented features: ingested from both batches, datasets/tunnel)
    upd_run = tmp_path / "upd"
    for stage in ("01_ingest", "02_extract", "03_segment"):
        shutil.copytree(tunnel_run / stage, upd_run / stage)
    (upd_run / "models").symlink_to(runs["tunnel"] / "models", target_is_directory=True)
    up = fit_json(runner, "tunnel", upd_run, "--update", "tunnel-gmm@1")
    assert up["parent"] == {"name": "tunnel-gmm", "version": 1} and up["version"] == 2
    assert up["training"]["samples"] > 1200  # paper: 610 to initialise, 1271 to update
    res = runner.invoke(app, ["models", "list", "--run-dir", str(runs["tunnel"]), "--json"])
    rows = json.loads(res.stdout)
    assert [(r["name"], r["version"]) for r in rows] == [("tunnel-gmm", 1), ("tunnel-gmm", 2)]
    res = runner.invoke(
        app, ["models", "show", "tunnel-gmm@2", "--run-dir", str(runs["tunnel"]), "--json"]
    )
    assert res.exit_code == 0 and json.loads(res.stdout)["verified"] is True


def test_skim_tpgmm_per_subtask(runner: CliRunner, runs: dict[str, Path]) -> None:
    doc = fit_json(runner, "skim", runs["skim"])
    sub = doc["subtasks"]
    assert {k: v["frames"] for k, v in sub.items()} == {
        "T1": ["tp1"],
        "T2": ["tp1", "tp2"],
        "T3": ["tp2", "tp3"],
    }
    # reproduction for each training demonstration's own frames (metres)
    assert sub["T1"]["reproduction_error_m"]["mean"] < 0.03
    assert sub["T2"]["reproduction_error_m"]["mean"] < 0.01
    assert sub["T3"]["reproduction_error_m"]["mean"] < 0.06
    arrays, meta = load_model(runs["skim"] / "models", "skim-tpgmm", doc["version"])
    rel = arrays["T2.relevance"]
    assert rel.shape == (100, 2) and np.allclose(rel.sum(axis=1), 1.0)
    # raking starts at TP1 and ends at TP2: the relevance says so
    assert rel[0, 0] > 0.5 and rel[-1, 1] > 0.5
    # the yaw's demonstrated progress from the first to the last frame (of the demos that
    # turn 5 deg or more: 3 in T2): T3 turns from TP2's yaw to TP3's while carrying
    assert {s: v["yaw"]["demonstrations"] for s, v in sub.items()} == {"T1": 0, "T2": 3, "T3": 8}
    t3 = arrays["T3.yaw_progress"]
    assert t3.shape == (100,) and abs(t3[0]) < 0.02 and abs(t3[-1] - 1.0) < 0.02
    assert t3[20] < 0.05 and t3[60] > 0.5 and t3[90] > 0.95
    assert np.allclose(arrays["T1.yaw_progress"], np.linspace(0.0, 1.0, 100))
    assert meta["training"]["features_sha256"]


def test_tampered_model_is_refused_by_show(runner: CliRunner, runs: dict[str, Path]) -> None:
    fit_json(runner, "skim", runs["skim"])
    npz = runs["skim"] / "models" / "skim-tpgmm" / "v0001" / "model.npz"
    original = npz.read_bytes()
    try:
        npz.write_bytes(original[:-1] + bytes([original[-1] ^ 1]))
        res = runner.invoke(app, ["models", "show", "skim-tpgmm@1", "--run-dir", str(runs["skim"])])
        assert res.exit_code == 1 and "refused" in res.stderr
    finally:
        npz.write_bytes(original)


def test_a_frame_skill_update_warm_starts_from_its_parent(
    runner: CliRunner, reach_run: Path, tmp_path: Path
) -> None:
    """lfd fit --update on the frame-skill family starts every sub-task's EM from the parent."""
    run = copy_run(reach_run, tmp_path / "run")
    cfg = str(CONFIGS / "reach.toml")
    args = ["fit", cfg, "--run-dir", str(run), "--json", "--update", "reach-tpgmm@1"]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    up = json.loads(res.stdout)
    assert up["version"] == 2 and up["parent"] == {"name": "reach-tpgmm", "version": 1}
    _, parent = load_model(run / "models", "reach-tpgmm", 1)
    for name, sub in up["subtasks"].items():
        before = parent["subtasks"][name]
        # the same data from the parent's optimum: EM stops at once, where the parent was
        assert sub["n_iter"] <= 2 < before["n_iter"], (name, sub["n_iter"], before["n_iter"])
        assert abs(sub["log_likelihood"] - before["log_likelihood"]) < 1e-4  # nats per sample
