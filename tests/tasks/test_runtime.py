"""The policy runtime (``lfdpipe.policy``): a model loaded as the policy that drives.

A corridor log replayed scan by scan through ``load_policy(...).act`` decides at the
times ``lfd extract`` does, on the same features bit for bit, and picks the action the
stored model gives those features offline - decision by decision. The reach skill,
given an unseen placement's frames and the tool where the reproduction had it, gives
tick by tick the target the closed loop commanded next and the monitor's distance it
measured. A bad observation is refused with a one-line typed error; a tampered model
is not loaded.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from lfdpipe.cli import app
from lfdpipe.errors import ArtefactError, ObservationError
from lfdpipe.io.artefacts import load_model
from lfdpipe.io.episode import EpisodeSignals
from lfdpipe.policy import (
    FrameSkillPolicy,
    Odometry,
    RangeScan,
    ReactivePolicy,
    ToolObservation,
    load_policy,
    model_location,
)
from lfdpipe.tasks import load_config
from lfdpipe.tasks.frameskill.config import FrameSkillConfig
from lfdpipe.tasks.frameskill.features import frameskill_features
from lfdpipe.tasks.frameskill.reproduce import unseen_scenes
from lfdpipe.tasks.frameskill.shadow import operator_subtasks
from lfdpipe.tasks.reactive.policy import Classifier, fit_classifier, predict_actions
from lfdpipe.tasks.reactive.sensing import readings_from_episode
from tests.conftest import CONFIGS, DATASETS, ROOT, copy_run


def _reproduced(run: Path) -> tuple[str, int]:
    """The model ``lfd reproduce`` evaluated in ``run``: name and version."""
    m = json.loads((run / "05_reproduce" / "metrics.json").read_text())["model"]
    return str(m["name"]), int(m["version"])


def test_a_replayed_log_gets_the_offline_actions_decision_by_decision(corridor_run: Path) -> None:
    cfg = load_config(CONFIGS / "corridor.toml")
    name, version = _reproduced(corridor_run)
    folder = corridor_run / "models" / name / f"v{version:04d}"
    policy = load_policy(folder, cfg)
    assert isinstance(policy, ReactivePolicy)
    arrays, meta = load_model(corridor_run / "models", name, version)
    feats = pd.read_parquet(corridor_run / "02_extract" / "features.parquet")
    episodes = pd.read_parquet(corridor_run / "01_ingest" / "episodes.parquet")
    compared = 0
    for index, eid in zip(episodes["episode_index"][:2], episodes["episode_id"], strict=False):
        ep = EpisodeSignals(eid, corridor_run / "01_ingest" / eid)
        t_ns, raw = readings_from_episode(cfg.sensor, ep)
        policy.reset()
        decided = []
        for t, r in zip(t_ns, raw, strict=True):
            d = policy.act(RangeScan((int(t) - int(t_ns[0])) / 1e9, r))
            if d.decided:
                decided.append(d)
        rows = feats[feats["episode_index"] == index]
        # the decision times are extract's, the features bit for bit
        want_t = (rows["t_ns"].to_numpy() - int(t_ns[0])) / 1e9
        got_t = np.array([d.decision_t_s for d in decided])
        assert len(got_t) >= len(want_t) - 1  # the last is taken once a later scan comes
        n = len(want_t) if len(got_t) >= len(want_t) else len(got_t)
        np.testing.assert_allclose(got_t[:n], want_t[:n], rtol=0, atol=1e-9)
        x = rows[list(meta["inputs"])].to_numpy(dtype=np.float64)
        got_x = np.array([d.features for d in decided[:n]])
        assert got_x.tobytes() == x[:n].tobytes()
        # the actions: the stored model's offline predictions, decision by decision
        offline = np.array(meta["actions"])[predict_actions(arrays, x, len(meta["actions"]))]
        got = np.array([d.action for d in decided[:n]])
        assert (got == offline[:n]).all(), int((got != offline[:n]).sum())
        # and each command is its action's
        for d in decided[:n]:
            lin, ang = cfg.actions.commands[str(d.action)]
            assert (d.linear_mps, d.angular_rps) == (lin, math.radians(ang))
        compared += n
    assert compared > 500
    # the monitor: a state far from every demonstration warns, the demonstrated ones rarely
    assert np.mean([d.deviation_warning for d in decided]) < 0.05
    policy.reset()
    far = np.full(len(cfg.sensor.headings), 4.0)  # a hall: 4 m free all round, never demonstrated
    d = [policy.act(RangeScan(k * 0.1, far)) for k in range(4)][-1]
    assert d.decided and d.deviation_warning and d.mahalanobis > policy.monitor_limit


def test_a_bad_observation_is_refused_with_one_line(corridor_run: Path) -> None:
    cfg = load_config(CONFIGS / "corridor.toml")
    policy = load_policy(corridor_run / "models" / _reproduced(corridor_run)[0], cfg)
    assert isinstance(policy, ReactivePolicy)
    n = len(cfg.sensor.headings)
    ok = np.full(n, 2.0)
    cases = {
        "ranges in shape (120,); the config's [sensor] (laserscan) has 121 beams": RangeScan(
            0.0, ok[:-1]
        ),
        "scan time t_s is nan; expected a finite number": RangeScan(math.nan, ok),
        "ranges are not numbers": RangeScan(0.0, ["a"] * n),
        "odometry yaw_rad is inf": RangeScan(0.0, ok, Odometry(0.0, math.inf, 0.0)),
    }
    for said, obs in cases.items():
        policy.reset()
        with pytest.raises(ObservationError) as err:
            policy.act(obs)
        assert said in str(err.value) and "\n" not in str(err.value)
    policy.reset()
    policy.act(RangeScan(1.0, ok))
    with pytest.raises(ObservationError, match="older than the last"):
        policy.act(RangeScan(0.5, ok))
    # no echo is not an error: NaN, inf and beyond the range are no echo (REP 117)
    policy.reset()
    blind = np.r_[np.nan, np.inf, 9.0, -1.0, ok[4:]]
    assert policy.act(RangeScan(0.0, blind)).action is None  # the window fills first
    assert policy.act(RangeScan(0.1, blind)).action is not None


def test_a_model_is_found_by_name_version_or_folder_and_a_tampered_one_refused(
    corridor_run: Path, tmp_path: Path
) -> None:
    cfg = load_config(CONFIGS / "corridor.toml")
    name, version = _reproduced(corridor_run)
    models = corridor_run / "models"
    assert model_location(f"{name}@{version}", cfg) == (cfg.run_dir / "models", name, version)
    assert model_location(models / name, cfg) == (models, name, None)
    assert model_location(models / name / f"v{version:04d}", cfg) == (models, name, version)
    run = copy_run(corridor_run, tmp_path / "run")
    npz = run / "models" / name / f"v{version:04d}" / "model.npz"
    data = bytearray(npz.read_bytes())
    data[-40] ^= 0xFF
    npz.write_bytes(bytes(data))
    with pytest.raises(ArtefactError, match="refused"):
        load_policy(npz.parent, cfg)
    with pytest.raises(ArtefactError, match="no such model"):
        load_policy(tmp_path / "models" / "nothing", cfg)


def test_the_reach_skill_gives_the_reproductions_targets_and_monitor_tick_by_tick(
    reach_run: Path,
) -> None:
    cfg = load_config(CONFIGS / "reach.toml")
    name, version = _reproduced(reach_run)
    policy = load_policy(reach_run / "models" / name / f"v{version:04d}", cfg)
    assert isinstance(policy, FrameSkillPolicy)
    rollouts = pd.read_parquet(reach_run / "05_reproduce" / "rollouts.parquet")
    for scene in unseen_scenes(cfg)[:2]:
        ro = rollouts[
            (rollouts["scenario"] == scene.name)
            & rollouts["ablation"].isna()
            & (rollouts["mode"] == "autonomous")
        ]
        executed = ro[["x", "y", "z"]].to_numpy()
        frames = {k: v for k, v in scene.pose.items() if k != "world"}
        policy.reset()
        got = [
            policy.act(ToolObservation(i / cfg.extract.rate_hz, p, frames if i == 0 else None))
            for i, p in enumerate(executed)
        ]
        # the target of the next tick is what the closed loop commanded there, and the
        # monitor reads the executed tool as the executor's monitor did
        targets = np.array([d.target_m for d in got])
        assert targets[:-1].tobytes() == ro[["gx", "gy", "gz"]].to_numpy()[1:].tobytes()
        m = np.array([d.mahalanobis for d in got])
        assert m.tobytes() == ro["mahalanobis"].to_numpy().tobytes()
        assert [d.subtask for d in got[:-1]] == list(ro["subtask"])[1:]
        assert [d.done for d in got].index(True) == len(ro) - 1
        assert not any(d.deviation_warning for d in got)
    # the frames moved by 5 cm: planned for again, the skill going on at the same time
    policy.reset()
    frames = {k: v for k, v in unseen_scenes(cfg)[0].pose.items() if k != "world"}
    first = policy.act(ToolObservation(0.0, executed[0], frames))
    moved = {k: v + np.r_[0.05, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0] for k, v in frames.items()}
    a = policy.act(ToolObservation(2.0, executed[0]))
    b = policy.act(ToolObservation(2.0, executed[0], moved))
    assert first.tick == 0 and a.tick == b.tick == 2 * cfg.extract.rate_hz
    again = policy.cycle(moved).traj.pos[b.tick + 1]
    assert b.target_m.tobytes() == again.tobytes() and not np.allclose(a.target_m, again)


def test_a_bad_tool_observation_is_refused_with_one_line(reach_run: Path) -> None:
    cfg = load_config(CONFIGS / "reach.toml")
    policy = load_policy(reach_run / "models" / _reproduced(reach_run)[0], cfg)
    assert isinstance(policy, FrameSkillPolicy)
    frames = {k: v for k, v in unseen_scenes(cfg)[0].pose.items() if k != "world"}
    here = np.array([0.4, 0.0, 0.3])
    tilted = {**frames, "goal": np.r_[frames["goal"][:3], 1.0, 1.0, 0.0, 0.0]}
    cases = {
        "has no frames; the first of a run needs the pose of every frame": ToolObservation(
            0.0, here
        ),
        "no pose of frame 'goal'; the skill uses goal, object": ToolObservation(
            0.0, here, {"object": frames["object"]}
        ),
        "position_m is not finite": ToolObservation(0.0, [0.4, np.nan, 0.3], frames),
        "position_m has shape (2,); expected (3,)": ToolObservation(0.0, here[:2], frames),
        "frame goal's quaternion has norm 1.4142": ToolObservation(0.0, here, tilted),
        "t_s is inf": ToolObservation(math.inf, here, frames),
    }
    for said, obs in cases.items():
        policy.reset()
        with pytest.raises(ObservationError) as err:
            policy.act(obs)
        assert said in str(err.value) and "\n" not in str(err.value), str(err.value)


def _new_logs(runner: CliRunner, config: str, base: Path, tmp: Path) -> tuple[Path, list[str]]:
    """Record 2 new demonstrations (seeds the samples do not use); copy the run.

    Returns the copy and ``lfd act``'s arguments on the new logs.
    """
    fresh = tmp / "fresh"
    res = runner.invoke(
        app, ["synth", config, "--demos", "2", "--seed", "300", "--out", str(fresh)]
    )
    assert res.exit_code == 0, res.output
    run = copy_run(base, tmp / "run")
    return run, ["act", config, "--run-dir", str(run), "--input", str(fresh / "initial")]


def test_lfd_act_puts_the_policy_beside_the_operator_on_new_corridor_logs(
    corridor_run: Path, tmp_path: Path, runner: CliRunner
) -> None:
    config = str(CONFIGS / "corridor.toml")
    run, args = _new_logs(runner, config, corridor_run, tmp_path)
    name, version = _reproduced(run)
    res = runner.invoke(app, [*args, "--model", f"{name}@{version}", "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    rows = pd.read_parquet(run / "08_act" / "decisions.parquet")
    assert doc["decisions"] == len(rows) > 800 and doc["logs"] == ["run_000", "run_001"]
    # every decision: the policy's action beside the logged label, agreement as counted
    assert set(rows["operator_action"]) <= set(cfg_actions := doc["per_action"])
    assert doc["agreement"] == round(float(rows["agree"].mean()), 4)
    assert 0.7 < doc["agreement"] < 1.0  # held-out logs: the policy is no copy of the operator
    for a, v in doc["per_action"].items():
        own = rows[rows["operator_action"] == a]
        assert v["decisions"] == len(own) and v["agreed"] == int(own["agree"].sum())
        assert sum(v["policy_chose"].values()) == len(own)
    assert cfg_actions.keys() <= {"forward", "veer_right", "veer_left", "turn_left"}
    longest = doc["longest_disagreements"][0]
    off = rows[(rows["episode"] == longest["episode"]) & ~rows["agree"]]
    assert longest["from_s"] in set(off["t_s"].round(3))
    # the report's section; a rerun is up to date
    md = (run / "08_act" / "shadow.md").read_text()
    assert f"Shadow mode, {name} v{version:04d} along initial: agreement per action" in md
    assert runner.invoke(app, ["report", config, "--run-dir", str(run)]).exit_code == 0
    assert "agreement per action" in (run / "06_report" / "report.md").read_text()
    res = runner.invoke(app, [*args, "--json"])
    assert res.exit_code == 0 and json.loads(res.stdout)["up_to_date"]
    # logs of another scanner: one line, exit 1, the last shadow run left as it was
    res = runner.invoke(app, [*args, "--set", "sensor.beams=120", "--force"])
    assert res.exit_code == 1 and "120" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert (run / "08_act" / "shadow.md").read_text() == md


def test_lfd_act_holds_the_operators_reach_against_the_skills_path(
    reach_run: Path, tmp_path: Path, runner: CliRunner
) -> None:
    config = str(CONFIGS / "reach.toml")
    run, args = _new_logs(runner, config, reach_run, tmp_path)
    res = runner.invoke(app, [*args, "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    rows = pd.read_parquet(run / "08_act" / "decisions.parquet")
    assert doc["samples"] == len(rows) and set(doc["per_subtask"]) == {
        "approach",
        "transport",
        "place",
    }
    for sub, v in doc["per_subtask"].items():
        own = rows[rows["subtask"] == sub]
        assert v["median_distance_m"] == round(float(own["distance_m"].median()), 4)
        # a new demonstration of the same task: the operator within a few cm of the skill
        assert v["median_distance_m"] < 0.02 and v["subtask_agreement"] > 0.9
    # the skill's cycle is retimed for the arm: faster than the operator's
    for t in doc["cycle_times"]:
        assert 0 < t["skill_s"] < t["operator_s"]
    assert "the operator against the skill's path" in (run / "08_act" / "shadow.md").read_text()


@pytest.mark.parametrize(
    ("script", "log", "fixture", "model"),
    [
        ("deploy_corridor.py", "corridor/initial/run_000.mcap", "corridor_run", "corridor-policy"),
        ("deploy_reach.py", "reach/initial/demo_000.mcap", "reach_run", "reach-tpgmm"),
    ],
)
def test_the_deployment_examples_drive_from_a_replayed_log(
    script: str, log: str, fixture: str, model: str, request: pytest.FixtureRequest
) -> None:
    import subprocess
    import sys

    run: Path = request.getfixturevalue(fixture)
    folder = run / "models" / model
    cmd = [sys.executable, str(ROOT / "examples" / script), str(DATASETS / log), str(folder)]
    out = subprocess.run([*cmd, "--fast"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    if script == "deploy_corridor.py":  # a decision every 0.2 s of a 77 s lap
        assert len(lines) > 300 and lines[0].split()[:3] == ["0.10", "s", "forward"]
    else:  # every tenth tick of the skill, through its three sub-tasks to the end
        assert [ln.split()[2] for ln in (lines[0], lines[-1])] == ["approach", "place"]


@pytest.mark.parametrize("k_max", [3, 8])
def test_one_query_scores_as_the_batch_does_bit_for_bit(k_max: int) -> None:
    # per action k_max components or fewer (one action none): the one-query path sums
    # padded rows below 8 components and each action's own from 8 on
    rng = np.random.default_rng(k_max)
    # each action ten separate clusters: BIC takes every component k_max allows
    centres = rng.uniform(-20, 20, (3, 10, 2))
    X = np.vstack([rng.normal(c, 0.2, (40, 2)) for c in centres.reshape(-1, 2)])
    y = np.repeat([0, 1, 3], 400)
    arrays, chosen = fit_classifier(X, y, 4, k_max, 1e-4)
    assert set(chosen.values()) == {k_max}
    clf = Classifier(arrays, 4)
    for x in rng.uniform(-20, 20, (50, 2)):
        logp, quad = clf.score(x)
        assert logp.tobytes() == clf.log_posterior(x[None, :])[0].tobytes()
        assert logp[2] == -np.inf
        diff = x - arrays["means"]
        want = [d @ np.linalg.solve(c, d) for d, c in zip(diff, arrays["covariances"], strict=True)]
        np.testing.assert_allclose(quad, want, rtol=1e-9)


def test_without_an_annotation_the_rules_cut_the_operators_sub_tasks(reach_run: Path) -> None:
    cfg = load_config(CONFIGS / "reach.toml")
    assert isinstance(cfg, FrameSkillConfig)
    segmented = pd.read_parquet(reach_run / "03_segment" / "features.parquet").merge(
        pd.read_parquet(reach_run / "01_ingest" / "episodes.parquet")[
            ["episode_index", "episode_id"]
        ]
    )
    for folder in sorted((reach_run / "01_ingest").iterdir())[:3]:
        if not folder.is_dir():
            continue
        feats, _, frames = frameskill_features(
            cfg.extract, cfg.skill, EpisodeSignals(folder.name, folder)
        )
        truth, source = operator_subtasks(cfg, feats, frames, folder.name)
        assert source == "annotation"
        cut, source = operator_subtasks(cfg, feats.assign(truth=None), frames, folder.name)
        # the rules exactly as lfd segment cut this demonstration
        assert source == "rules"
        assert list(cut) == list(segmented[segmented["episode_id"] == folder.name]["segment"])
        # a path that stops halfway: no sub-tasks, the whole cycle stands in
        half = feats.iloc[: len(feats) // 3].assign(truth=None)
        assert operator_subtasks(cfg, half, frames, folder.name)[1] == "none"
