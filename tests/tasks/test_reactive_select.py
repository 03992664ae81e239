"""The reactive policy picks its own settings: k_max and reg_covar by held-out accuracy."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from lfdpipe.cli import app
from lfdpipe.models.gmm import fit_gmm
from lfdpipe.sections import ExecutorConfig
from lfdpipe.tasks.reactive.policy import (
    Context,
    fit_classifier,
    ladder_classifiers,
    predict_actions,
    with_context,
)
from lfdpipe.tasks.reactive.select import grid_of, nested_predictions, select_settings
from tests.conftest import CONFIGS, DATASETS

INLINE = ExecutorConfig(workers=1)


def _rings(seed: int, episodes: int = 4, per: int = 120) -> tuple[np.ndarray, ...]:
    """Action 0 on three clusters round a centre, action 1 at the centre and far out.

    One Gaussian per action cannot separate them (action 0's mean is action 1's
    centre); three components per action can.
    """
    rng = np.random.default_rng(seed)
    xs, ys, eps = [], [], []
    for e in range(episodes):
        ang = np.radians([0, 120, 240])
        c0 = np.column_stack([np.cos(ang), np.sin(ang)]) * 2.0
        c1 = np.array([[0.0, 0.0], [4.5, 0.0], [-4.5, 0.0]])
        for label, centres in ((0, c0), (1, c1)):
            pick = rng.integers(0, 3, per)
            xs.append(centres[pick] + rng.normal(0, 0.3, (per, 2)))
            ys.append(np.full(per, label))
            eps.append(np.full(per, e))
    return np.concatenate(xs), np.concatenate(ys), np.concatenate(eps)


def _alone(
    x: np.ndarray, y: np.ndarray, k_max: int, reg: float, seed: int
) -> dict[str, np.ndarray]:
    """The classifier as one BIC search per action (models.gmm.fit_gmm), stacked."""
    w, m, c, comp = [], [], [], []
    for a in np.unique(y):
        xa = x[y == a]
        gm = fit_gmm(xa, (1, max(1, min(k_max, len(xa) // (4 * x.shape[1])))), seed, reg)
        w.append(gm.weights * len(xa) / len(x))
        m.append(gm.means)
        c.append(gm.covariances)
        comp.append(np.full(len(gm.weights), a))
    return {
        "weights": np.concatenate(w), "means": np.concatenate(m),
        "covariances": np.concatenate(c), "component_action": np.concatenate(comp),
    }  # fmt: skip


def test_one_em_ladder_gives_every_k_max_the_classifier_it_fits_alone() -> None:
    x, y, _ = _rings(0)
    ladder = ladder_classifiers(x, y, 3, (1, 2, 4), 1e-3, seed=3)
    for k in (1, 2, 4):
        alone = _alone(x, y, k, 1e-3, 3)
        got, got_ks = ladder[k]
        assert set(got_ks) == {"0", "1"}  # action 2 has no samples
        for name in alone:
            np.testing.assert_array_equal(got[name], alone[name])
        mine, _ = fit_classifier(x, y, 3, k, 1e-3, seed=3)
        for name in alone:
            np.testing.assert_array_equal(mine[name], alone[name])


def test_the_selection_finds_the_components_the_data_need() -> None:
    x, y, ep = _rings(1)
    g = grid_of((1, 2, 4), (1e-4, 1e-1), 2, 0, 500, 1e-4)
    sel = select_settings(x, y, ep, g, INLINE)
    acc = {(s["k_max"], s["reg_covar"]): s["accuracy"] for s in sel["grid"]}
    assert sel["folds"] == 4 and sel["samples"] == len(y) and len(acc) == 6
    # one Gaussian per action confuses the rings (measured 0.82), two still do (0.95);
    # three clusters each need k >= 3, which k_max 4 allows (0.999)
    assert acc[(1, 1e-4)] < 0.85 and acc[(2, 1e-4)] < 0.96 and acc[(4, 1e-4)] > 0.99
    assert sel["chosen"]["accuracy"] == max(acc.values())
    # k_max 4 ties at both floors: the larger one, the smoother model
    assert (sel["chosen"]["k_max"], sel["chosen"]["reg_covar"]) == (4, 1e-1)


def test_ties_go_to_fewer_components_and_the_larger_floor() -> None:
    rng = np.random.default_rng(2)
    x = np.concatenate([rng.normal(-5, 0.2, (60, 1)), rng.normal(5, 0.2, (60, 1))] * 3)
    y = np.tile(np.repeat([0, 1], 60), 3)
    ep = np.repeat([0, 1, 2], 120)
    sel = select_settings(x, y, ep, grid_of((4, 1, 2), (1e-3, 1e-4), 2, 0, 500, 1e-4), INLINE)
    assert {s["accuracy"] for s in sel["grid"]} == {1.0}
    assert (sel["chosen"]["k_max"], sel["chosen"]["reg_covar"]) == (1, 1e-3)
    assert [(s["k_max"], s["reg_covar"]) for s in sel["grid"]][:2] == [(1, 1e-4), (1, 1e-3)]


def test_nested_scores_never_choose_with_the_held_out_episode() -> None:
    """Each outer fold's choice and predictions are a selection run without that episode."""
    x, y, ep = _rings(4, episodes=4, per=60)
    g = grid_of((1, 2, 4), (1e-4, 3e-1), 2, 0, 500, 1e-4)
    pred, chosen = nested_predictions(x, y, ep, g, INLINE)
    assert len(chosen) == 4
    for e, got in zip(range(4), chosen, strict=True):
        rest = ep != e
        inner = select_settings(x[rest], y[rest], ep[rest], g, INLINE)
        assert got == inner["chosen"]
        arrays, _ = fit_classifier(x[rest], y[rest], 2, got["k_max"], got["reg_covar"])
        np.testing.assert_array_equal(pred[ep == e], predict_actions(arrays, x[ep == e], 2))


def test_the_window_whose_inputs_tell_the_actions_apart_is_chosen_nested_too() -> None:
    """Two windows' inputs on the same rows: one separates the rings, one is blurred."""
    x, y, ep = _rings(5, episodes=4, per=60)
    rng = np.random.default_rng(6)
    blurred = x + rng.normal(0.0, 1.5, x.shape)
    g = grid_of((1, 4), (1e-4,), 2, 0, 500, 1e-4, windows=(3, 1))
    assert g.inputs == ((1, 0), (3, 0))
    xs = {(1, 0): blurred, (3, 0): x}
    sel = select_settings(xs, y, ep, g, INLINE)
    acc = {(s["window"], s["k_max"]): s["accuracy"] for s in sel["grid"]}
    assert len(acc) == 4 and acc[(3, 4)] > 0.99 and acc[(1, 4)] < 0.9
    assert (sel["chosen"]["window"], sel["chosen"]["k_max"]) == (3, 4)
    # each window's grid points are what a grid of that window alone scores
    alone = select_settings(blurred, y, ep, grid_of((1, 4), (1e-4,), 2, 0, 500, 1e-4), INLINE)
    assert [a["accuracy"] for a in alone["grid"]] == [acc[(1, 1)], acc[(1, 4)]]
    pred, chosen = nested_predictions(xs, y, ep, g, INLINE)
    for e, got in zip(range(4), chosen, strict=True):
        rest = ep != e
        inner = select_settings({k: v[rest] for k, v in xs.items()}, y[rest], ep[rest], g, INLINE)
        assert got == inner["chosen"] and got["window"] == 3
        arrays, _ = fit_classifier(x[rest], y[rest], 2, got["k_max"], got["reg_covar"])
        np.testing.assert_array_equal(pred[ep == e], predict_actions(arrays, x[ep == e], 2))
    # ties go to the shorter window
    same = select_settings({(1, 0): x, (3, 0): x}, y, ep, g, INLINE)
    assert same["chosen"]["window"] == 1


def test_temporal_context_offline_is_what_the_closed_loop_remembers() -> None:
    """with_context over an episode's rows equals Context fed the same decisions."""
    rng = np.random.default_rng(7)
    x = rng.normal(size=(9, 2))
    pos = np.r_[np.arange(4), np.arange(5)]  # two episodes: 4 and 5 decisions
    got = with_context(x, pos, 2)
    assert got.shape == (9, 6)
    np.testing.assert_array_equal(got[:, :2], x)
    # the first decision of an episode stands in for those before it
    np.testing.assert_array_equal(got[4, 2:], 0.0)
    np.testing.assert_array_equal(got[5], np.r_[x[5], x[5] - x[4], x[5] - x[4]])
    np.testing.assert_array_equal(got[8], np.r_[x[8], x[8] - x[7], x[8] - x[6]])
    for lo, hi in ((0, 4), (4, 9)):
        mem = Context(2)
        for i in range(lo, hi):
            peek = mem.inputs(x[i], push=False)  # between decisions: remembers nothing
            np.testing.assert_array_equal(peek, mem.inputs(x[i], push=True))
            np.testing.assert_array_equal(peek, got[i])
    np.testing.assert_array_equal(with_context(x, pos, 0), x)


@pytest.mark.slow
def test_chosen_inputs_are_the_extracts_work_at_that_window_and_drive_with_it(
    tmp_path: Path, runner: CliRunner
) -> None:
    """Three corridor laps, fit.select_window and select_context: the model at the
    chosen inputs is the one fitted with that ``extract.window`` and ``fit.context`` by
    hand, and the closed loop drives it the same."""
    data = tmp_path / "logs"
    data.mkdir()
    for p in sorted((DATASETS / "corridor" / "initial").glob("*.mcap"))[:3]:
        (data / p.name).symlink_to(p)
    cfg = str(CONFIGS / "corridor.toml")
    common = [
        "--set", f"ingest.input={data}", "--set", "scene.starts=[[2, 0.8, 0]]",
        "--set", "reproduce.unseen_scenes=0",
    ]  # fmt: skip
    chosen_run, by_hand = tmp_path / "chosen", tmp_path / "by_hand"
    res = runner.invoke(app, [
        "run", cfg, "--run-dir", str(chosen_run), *common, "--set", "fit.select=true",
        "--set", "fit.select_k_max=[4]", "--set", "fit.select_reg_covar=[1e-4]",
        "--set", "fit.select_window=[1]", "--set", "fit.select_context=[0, 1]",
    ])  # fmt: skip
    assert res.exit_code == 0, res.output
    meta = json.loads(
        (chosen_run / "models" / "corridor-policy" / "v0001" / "model.json").read_text()
    )
    grid = {(g["window"], g["context"]): g["accuracy"] for g in meta["selection"]["grid"]}
    # measured on three laps, averaging 1 scan (the extract's own window is 2): the
    # change over the last decision as an input too 0.8096, without it 0.8051
    assert grid == {(1, 0): 0.8051, (1, 1): 0.8096}
    assert meta["settings"] | {"source": "-"} == {
        "k_max": 4, "reg_covar": 1e-4, "window": 1, "context": 1, "source": "-",
    }  # fmt: skip
    assert meta["settings"]["source"] == "selection"
    assert meta["inputs"] == ["front", "right", "front.d1", "right.d1"]
    res = runner.invoke(app, [
        "run", cfg, "--run-dir", str(by_hand), *common, "--set", "extract.window=1",
        "--set", "fit.context=1", "--set", "fit.k_max=4", "--set", "fit.reg_covar=1e-4",
    ])  # fmt: skip
    assert res.exit_code == 0, res.output
    a = np.load(chosen_run / "models" / "corridor-policy" / "v0001" / "model.npz")
    b = np.load(by_hand / "models" / "corridor-policy" / "v0001" / "model.npz")
    assert sorted(a.files) == sorted(b.files)
    for k in a.files:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    # the closed loop averaged 1 scan per decision and remembered the last decision, as the
    # hand-made one did
    roll_a = pd.read_parquet(chosen_run / "05_reproduce" / "rollouts.parquet")
    roll_b = pd.read_parquet(by_hand / "05_reproduce" / "rollouts.parquet")
    auto = roll_a[roll_a["mode"] == "autonomous"]
    assert len(auto) > 100
    pd.testing.assert_frame_equal(
        auto.reset_index(drop=True), roll_b[roll_b["mode"] == "autonomous"].reset_index(drop=True)
    )
    # the evaluation scores every input on the same decisions; the baselines see the model's
    ev = json.loads((chosen_run / "05_reproduce" / "metrics.json").read_text())["evaluation"]
    ev_b = json.loads((by_hand / "05_reproduce" / "metrics.json").read_text())["evaluation"]
    # (those of the largest window: here the hand-made run's, both at window 1)
    assert ev["samples"] == ev_b["samples"]
    assert (ev["knn"], ev["random_forest"]) == (ev_b["knn"], ev_b["random_forest"])
    # chosen again without each held-out lap (nested): the same inputs every time
    per_fold = [(s["window"], s["context"]) for s in ev["policy"]["settings_per_fold"]]
    assert per_fold == [(1, 1)] * 3
    report = (chosen_run / "06_report" / "report.md").read_text()
    assert "window 1 scans, context 1 decisions" in report


@pytest.mark.slow
def test_lfd_run_chooses_fits_scores_nested_and_reports_the_settings(
    tmp_path: Path, runner: CliRunner
) -> None:
    """Three corridor laps: fit.select's grid in model.json, nested scores, the report."""
    data = tmp_path / "logs"
    data.mkdir()
    for p in sorted((DATASETS / "corridor" / "initial").glob("*.mcap"))[:3]:
        (data / p.name).symlink_to(p)
    cfg, run = str(CONFIGS / "corridor.toml"), tmp_path / "run"
    sets = [
        "--run-dir", str(run), "--set", f"ingest.input={data}",
        "--set", "reproduce.closed_loop=false", "--set", "fit.select=true",
        "--set", "fit.select_k_max=[1, 4]", "--set", "fit.select_reg_covar=[1e-4]",
    ]  # fmt: skip
    res = runner.invoke(app, ["run", cfg, *sets])
    assert res.exit_code == 0, res.output
    meta = json.loads((run / "models" / "corridor-policy" / "v0001" / "model.json").read_text())
    sel, settings = meta["selection"], meta["settings"]
    assert (sel["folds"], sel["by"]) == (3, "leave-one-episode-out accuracy")
    acc = {g["k_max"]: g["accuracy"] for g in sel["grid"]}
    # measured on three laps: one Gaussian per action 0.8021, at most four 0.7968 (the
    # eight laps' selection, fewer episodes held out each, goes the other way)
    assert acc == {1: 0.8021, 4: 0.7968}
    assert (settings["k_max"], settings["reg_covar"], settings["source"]) == (1, 1e-4, "selection")
    assert set(meta["components_per_action"].values()) == {1}
    # what was fitted is the chosen setting: the same arrays as a one-off fit of it
    res = runner.invoke(app, ["fit", cfg, *sets[:4], "--set", "fit.k_max=1",
                              "--set", "fit.reg_covar=1e-4", "--json"])  # fmt: skip
    assert res.exit_code == 0, res.output
    a = np.load(run / "models" / "corridor-policy" / "v0001" / "model.npz")
    b = np.load(run / "models" / "corridor-policy" / "v0002" / "model.npz")
    for k in ("weights", "means", "covariances", "component_action"):
        np.testing.assert_array_equal(a[k], b[k])
    # lfd reproduce chose again without each held-out lap (nested)
    ev = json.loads((run / "05_reproduce" / "metrics.json").read_text())["evaluation"]
    per_fold = ev["policy"]["settings_per_fold"]
    assert len(per_fold) == 3 and {s["k_max"] for s in per_fold} <= {1, 4}
    report = (run / "06_report" / "report.md").read_text()
    assert "Settings the policy chose (fit.select)" in report and "selection.png" in report
    assert (run / "06_report" / "figures" / "selection.png").exists()


def test_an_empty_grid_is_refused_naming_the_key(tmp_path: Path, runner: CliRunner) -> None:
    res = runner.invoke(
        app,
        ["fit", str(CONFIGS / "corridor.toml"), "--run-dir", str(tmp_path),
         "--set", "fit.select=true", "--set", "fit.select_k_max=[]"],
    )  # fmt: skip
    assert res.exit_code == 1
    assert "fit.select_k_max" in res.stderr and "Traceback" not in res.output
