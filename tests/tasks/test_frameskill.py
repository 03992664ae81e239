"""The frame-skill family: an arm from a config file, on the reach sample (Franka Panda).

Checks the issue's acceptance numbers (unseen placements within 1 cm with TP-GMM, the
world-frame GMR on the same placements clearly worse), the segmentation against the
annotation, and one clean error each for a frame missing from the log and a URDF
without the named link.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from lfdpipe.cli import app
from lfdpipe.errors import ConfigError, InputError
from lfdpipe.io.artefacts import load_model
from lfdpipe.schemas import read_table
from lfdpipe.tasks import load_config
from lfdpipe.tasks.frameskill.config import ArmControl
from tests.conftest import CONFIGS, copy_run


@pytest.mark.slow
def test_tpgmm_places_within_a_centimetre_where_world_gmr_does_not(reach_run: Path) -> None:
    m = json.loads((reach_run / "05_reproduce" / "metrics.json").read_text())
    tp = [r for r in m["scenarios"] if r["kind"] == "generalisation" and "ablation" not in r]
    world = [r for r in m["scenarios"] if r.get("ablation") == "world_frame"]
    assert len(tp) == len(world) == 10
    # every unseen placement: each sub-task ends within 1 cm of its target, no collision
    for r in tp:
        assert r["success"] and r["collisions"] == 0, r
        assert set(r["end_error_m"]) == {"approach", "transport", "place"}
        assert max(r["end_error_m"].values()) <= 0.01
    # the same placements: the object and goal differ from the demonstrations', so a
    # model in robot coordinates misses by centimetres
    assert [r["frames"] for r in tp] == [r["frames"] for r in world]
    s = m["summary"]
    assert s["generalisation_autonomous_world_frame"]["success_rate"] <= 0.2
    for sub, err in s["generalisation_autonomous_world_frame"]["end_error_m_mean"].items():
        assert err > 5 * s["generalisation_autonomous"]["end_error_m_mean"][sub], sub
    assert s["training_manual"]["success_rate"] == 1.0
    # retimed under the Panda's joint limits (timing = "time_optimal", 90 % of them): the
    # arm follows the learned path within 5 mm, never at a limit, faster than the
    # demonstrations and close to the time-optimal bound; each placement its own time
    for r in tp:
        assert r["deviation_warnings"] == 0 and r["tracking_m"]["max"] < 0.005, r
        assert r["joint_speed_use"] < 1.0
        for sub, t in r["timing"].items():
            assert t["time_optimal_bound"] <= t["retimed"] < t["demonstrated"], (sub, t)
            assert t["retimed"] <= 1.15 * t["time_optimal_bound"], (sub, t)
        assert r["time_s"]["total"] == pytest.approx(
            sum(t["retimed"] for t in r["timing"].values())
        )
    assert len({r["time_s"]["total"] for r in tp}) >= 8
    report = (reach_run / "06_report" / "report.md").read_text()
    assert "plain GMR in the world frame" in report
    assert "retimed under the joint limits" in report
    for fig in ("placements.png", "end_errors.png"):
        assert (reach_run / "06_report" / "figures" / fig).stat().st_size > 0


@pytest.mark.slow
def test_subtasks_are_cut_where_the_annotation_puts_them(reach_run: Path) -> None:
    seg = json.loads((reach_run / "03_segment" / "_manifest.json").read_text())["metrics"]
    assert seg["summary"]["agreement_min"] > 0.85
    segs = read_table(reach_run / "03_segment" / "segments.parquet").to_pandas()
    for _, g in segs.groupby("episode_index"):
        assert list(g["label"]) == ["approach", "transport", "place"]
    arrays, meta = load_model(reach_run / "models", "reach-tpgmm")
    assert meta["subtasks"]["transport"]["frames"] == ["object", "goal"]
    assert arrays["transport.means"].shape == (5, 2, 4)  # K, frames, [phase, x, y, z]
    assert arrays["world:transport.means"].shape == (5, 1, 4)
    assert np.isfinite(arrays["orientation"]).all()


@pytest.mark.slow
def test_a_frame_missing_from_the_log_is_one_line_naming_file_and_frame(
    reach_run: Path, tmp_path: Path, runner: CliRunner
) -> None:
    run = copy_run(reach_run, tmp_path / "run")
    args = ["extract", str(CONFIGS / "reach.toml"), "--run-dir", str(run)]
    res = runner.invoke(app, [*args, "--set", "skill.frames.goal.tf_child=bin"])
    assert res.exit_code == 1
    line = res.stderr.strip()
    assert "\n" not in line and "demo_000.mcap" in line and "frame 'goal'" in line
    assert "'bin'" in line


def test_a_urdf_without_the_named_link_is_one_line(tmp_path: Path, runner: CliRunner) -> None:
    out = tmp_path / "data"
    res = runner.invoke(
        app, ["synth", str(CONFIGS / "reach.toml"), "--demos", "1", "--out", str(out),
              "--set", "robot.ee_link=panda_gripper"],
    )  # fmt: skip
    assert res.exit_code == 1
    line = res.stderr.strip()
    assert "\n" not in line and line.startswith("lfd: error: --set robot.ee_link=panda_gripper")
    assert "'panda_gripper' is not a link of franka_panda/panda.urdf" in line
    assert "panda_grasptarget" in line  # the links it has
    assert not out.exists()  # refused at load: nothing written


def test_a_subtask_naming_an_undefined_frame_is_a_config_error(tmp_path: Path) -> None:
    text = (CONFIGS / "reach.toml").read_text().replace('frames = ["goal"]', 'frames = ["bin"]')
    bad = tmp_path / "bad.toml"
    bad.write_text(
        text.replace('"../datasets/reach"', f'"{CONFIGS.parent / "datasets" / "reach"}"')
    )
    with pytest.raises(ConfigError, match="sub-task 'place' names frame 'bin'"):
        load_config(bad)


def test_lfd_init_frame_skill_writes_a_config_that_runs(tmp_path: Path, runner: CliRunner) -> None:
    logs = sorted((CONFIGS.parent / "datasets" / "reach" / "initial").glob("*.mcap"))[:3]
    data = tmp_path / "logs"
    data.mkdir()
    for p in logs:
        (data / p.name).symlink_to(p)
    out = tmp_path / "arm.toml"
    res = runner.invoke(
        app, ["init", str(data / logs[0].name), "--family", "frame-skill", "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
    cfg = load_config(out)
    assert cfg.task == "frameskill" and cfg.extract.pose_signal == "ee_pose"
    assert (
        cfg.ingest.topics["ee_pose"] == "/ee_pose"
        and cfg.ingest.topics["tf_static"] == "/tf_static"
    )
    assert {k: v.tf_child for k, v in cfg.skill.frames.items()} == {
        "object": "object",
        "goal": "goal",
    }
    assert list(cfg.skill.subtasks) == ["to_object", "to_goal"]
    assert cfg.skill.subtasks["to_goal"].frames == ("object", "goal")
    res = runner.invoke(app, ["run", str(out), "--set", "reproduce.placements=2", "--json"])
    assert res.exit_code == 0, res.output
    m = json.loads((tmp_path / "runs" / "arm" / "05_reproduce" / "metrics.json").read_text())
    assert m["summary"]["generalisation_autonomous"]["scenes"] == 2
    res = runner.invoke(app, ["init", str(data / logs[0].name), "--family", "arm"])
    assert res.exit_code == 2 and "unknown family 'arm'" in res.stderr


def test_the_segmentation_rules_fire_where_they_should() -> None:
    from lfdpipe.tasks.frameskill.config import Subtask
    from lfdpipe.tasks.frameskill.segment import RULE_FUNCTIONS, _Span

    t = np.linspace(0.0, 3.0, 151)
    # rest until 0.5 s, move up to 2.0 s (at the band from 1.0 s), rest afterwards
    z = np.interp(t, [0.0, 0.5, 1.0, 1.5, 2.0, 3.0], [0.3, 0.3, 0.0, 0.0, 0.2, 0.2])
    xyz = np.column_stack([t * 0, t * 0, z])
    speed = np.abs(np.gradient(z, t))
    span = _Span(xyz, speed, np.array([0.0, 0.0, 0.2]), z)
    sub = Subtask(rule="rest", rest_mps=0.02, band_m=(-0.005, 0.005), distance_m=0.005)
    assert t[RULE_FUNCTIONS["rest"](span, sub)] == pytest.approx(1.0, abs=0.03)
    assert t[RULE_FUNCTIONS["height"](span, sub)] == pytest.approx(1.5, abs=0.03)
    assert t[RULE_FUNCTIONS["reach"](span, sub)] == pytest.approx(2.0, abs=0.03)
    far = _Span(xyz, speed, np.array([1.0, 0.0, 0.0]), z - 1.0)
    assert RULE_FUNCTIONS["reach"](far, sub) is None and RULE_FUNCTIONS["height"](far, sub) is None


@pytest.mark.slow
def test_arrive_and_leave_cut_at_the_first_and_the_last_rest_at_the_target() -> None:
    from lfdpipe.tasks.frameskill.config import Subtask
    from lfdpipe.tasks.frameskill.segment import RULE_FUNCTIONS, _Span

    t = np.linspace(0.0, 6.0, 301)
    # to the target (1 s), rest, creep 2 cm along it, rest, lift out of the band, rest
    x = np.interp(t, [0.0, 1.0, 2.0, 3.0, 6.0], [-0.5, 0.0, 0.0, 0.02, 0.02])
    z = np.interp(t, [0.0, 4.0, 5.0, 6.0], [0.0, 0.0, 0.1, 0.1])
    xyz = np.column_stack([x, t * 0, z])
    speed = np.linalg.norm(np.gradient(xyz, t, axis=0), axis=1)
    span = _Span(xyz, speed, np.zeros(3), z)
    sub = Subtask(rest_mps=0.001, band_m=(-0.01, 0.01), distance_m=0.04)
    arrive = RULE_FUNCTIONS["arrive"](span, sub)
    # the sample before the first rest at the target ends the sub-task; the rest is the next's
    assert arrive is not None and speed[arrive] >= 0.001 and speed[arrive + 1] < 0.001
    assert t[arrive + 1] == pytest.approx(1.0, abs=0.03)
    # the last rest at the target, before the lift: the creep's rest, not the first one
    leave = RULE_FUNCTIONS["leave"](span, sub)
    assert leave is not None and t[leave] == pytest.approx(4.0, abs=0.03)
    assert RULE_FUNCTIONS["end"](span, sub) == len(t) - 1
    # never at the target's level: neither fires
    high = _Span(xyz, speed, np.zeros(3), z + 1.0)
    assert RULE_FUNCTIONS["arrive"](high, sub) is None
    assert RULE_FUNCTIONS["leave"](high, sub) is None


def test_a_box_in_a_task_frame_moves_with_it_and_stops_every_run_that_touches_it(
    reach_run: Path, tmp_path: Path, runner: CliRunner
) -> None:
    """[scene.boxes]: an obstacle on the goal stops each placement's run, named; in the
    skill's frame where the demonstrations pass, the reachability check refuses it."""
    run = copy_run(reach_run, tmp_path / "run")
    base = ["reproduce", str(CONFIGS / "reach.toml"), "--run-dir", str(run)]
    sets = ["reproduce.placements=3", "reproduce.world_baseline=false"]
    post = "size_m = [0.08, 0.08, 0.1], frame = 'goal'"
    args = [*base, *(a for s in sets for a in ("--set", s))]
    res = runner.invoke(
        app, [*args, "--set", f"scene.boxes.post={{center_m = [0, 0, 0.25], {post}}}"]
    )
    assert res.exit_code == 0, res.output
    m = json.loads((run / "05_reproduce" / "metrics.json").read_text())
    auto = [r for r in m["scenarios"] if r["mode"] == "autonomous"]
    assert [r["collisions"] for r in auto] == [1, 1, 1] and not any(r["success"] for r in auto)
    ev = read_table(run / "05_reproduce" / "events.parquet").to_pandas()
    stops = ev[ev["kind"] == "collision_stop"]
    assert list(stops["obstacle"]) == ["post"] * 3 and set(stops["subtask"]) == {"transport"}
    assert stops["t_s"].nunique() == 3  # each placement's goal, met at its own time
    # the same post in the skill's frame, where a demonstration's arm passes: refused
    goal = auto[0]["frames"]["goal"]
    at = f"[{goal[0]}, {goal[1]}, {goal[2] + 0.25}]"
    world = f"scene.boxes.post={{center_m = {at}, size_m = [0.08, 0.08, 0.1]}}"
    res = runner.invoke(app, [*args, "--force", "--set", world])
    assert res.exit_code == 1
    err = res.output.strip().splitlines()[-1]
    assert "the arm cannot reach the demonstrated pose" in err, err
    assert "an arm link touches [scene.boxes.post] there; move the box, or the skill" in err
    # a box in no frame of the skill, or called table: the key named
    for bad, key in (("frame = 'shelf'", "scene.boxes.post.frame"), (None, "scene.boxes.table")):
        box = "post" if bad else "table"
        res = runner.invoke(app, [*args, "--set", f"scene.boxes.{box}={{{bad or 'yaw_deg = 0'}}}"])
        assert res.exit_code == 1 and key in res.output, res.output


def test_a_goal_out_of_reach_raises_deviation_warnings_and_fails(
    reach_run: Path, tmp_path: Path, runner: CliRunner
) -> None:
    run = copy_run(reach_run, tmp_path / "run")
    sets = [
        "reproduce.placements=2", "reproduce.world_baseline=false",
        "scene.frames.goal.low_m=[1.3, 0.2, 0.03]", "scene.frames.goal.high_m=[1.4, 0.3, 0.03]",
    ]  # fmt: skip
    args = ["reproduce", str(CONFIGS / "reach.toml"), "--run-dir", str(run)]
    res = runner.invoke(app, [*args, *(a for s in sets for a in ("--set", s))])
    assert res.exit_code == 0, res.output
    m = json.loads((run / "05_reproduce" / "metrics.json").read_text())
    auto = [r for r in m["scenarios"] if r["mode"] == "autonomous"]
    assert len(auto) == 2
    for r in auto:  # the arm reaches about 0.85 m: IK cannot follow, the monitor says so
        assert not r["success"] and r["deviation_warnings"] >= 1
        # the last sub-task it reached ends far off (stretched out, an arm may touch the table)
        last = list(r["end_error_m"])[-1]
        assert r["end_error_m"][last] > 0.2
        assert last == "place" or r["collisions"] == 1
    ev = read_table(run / "05_reproduce" / "events.parquet").to_pandas()
    warn = ev[ev["kind"] == "deviation_warning"]
    assert len(warn) == sum(r["deviation_warnings"] for r in auto)
    assert (warn["mahalanobis"] >= 3.0).all()  # beyond the limit (events round to 0.01)


@pytest.mark.slow
def test_a_csv_of_tool_poses_and_frame_columns_fits_the_same_model(
    reach_run: Path, tmp_path: Path, runner: CliRunner
) -> None:
    """The reach sample as tables: tool pose columns, object and goal pose columns."""
    feats = read_table(reach_run / "02_extract" / "features.parquet").to_pandas()
    frames = read_table(reach_run / "02_extract" / "frames.parquet").to_pandas()
    pose = ["x", "y", "z", "qw", "qx", "qy", "qz"]
    data = tmp_path / "csv"
    data.mkdir()
    for ei, g in feats.groupby("episode_index"):
        table = g[["timestamp", *pose]].rename(columns={"timestamp": "time"})
        for f in ("object", "goal"):
            row = frames[(frames["episode_index"] == ei) & (frames["prefix"] == f)].iloc[0]
            for c in pose:
                table[f"{f}_{c}"] = row[c]
        table.to_csv(data / f"demo_{ei:03d}.csv", index=False)
    text = (CONFIGS / "reach.toml").read_text()
    head, _, rest = text.partition("[ingest]")
    rest = rest[rest.index("[extract]") :]
    signals = (
        "\n".join(f'{c} = "{c}"' for c in pose)
        + "\n"
        + "\n".join(f'{f}_{c} = "{f}_{c}"' for f in ("object", "goal") for c in pose)
    )
    cfg = tmp_path / "csv.toml"
    cfg.write_text(
        head.replace('run_dir = "../runs/reach"', f'run_dir = "{tmp_path / "run"}"')
        .replace('tf_child = "object"', f"columns = {[f'object_{c}' for c in pose]}")
        .replace('tf_child = "goal"', f"columns = {[f'goal_{c}' for c in pose]}")
        + f'[ingest]\ninput = "{data}"\nrequired = ["table"]\n[ingest.csv]\ntime = "time"\n'
        + f"[ingest.csv.signals]\n{signals}\n\n"
        + rest.replace('pose_signal = "ee_pose"', f'pose_signal = "table"\npose_columns = {pose}')
    )
    # the model is the point: reproduced in 2 of the unseen placements
    res = runner.invoke(app, ["run", str(cfg), "--set", "reproduce.placements=2", "--json"])
    assert res.exit_code == 0, res.output
    mine, _ = load_model(tmp_path / "run" / "models", "reach-tpgmm")
    theirs, _ = load_model(reach_run / "models", "reach-tpgmm")
    assert mine.keys() == theirs.keys()
    for k in theirs:
        np.testing.assert_allclose(mine[k], theirs[k], rtol=1e-6, atol=1e-9, err_msg=k)
    m = json.loads((tmp_path / "run" / "05_reproduce" / "metrics.json").read_text())
    assert m["summary"]["generalisation_autonomous"]["success_rate"] == 1.0


def test_lfd_init_reads_a_lerobot_dataset_of_tool_and_frame_poses(
    tmp_path: Path, runner: CliRunner
) -> None:
    from lfdpipe.stages.extract import extract
    from lfdpipe.stages.ingest import ingest

    dataset = CONFIGS.parent / "datasets" / "reach-lerobot"
    out = tmp_path / "arm.toml"
    res = runner.invoke(app, ["init", str(dataset), "--family", "frame-skill", "--out", str(out)])
    assert res.exit_code == 0, res.output
    cfg = load_config(out)
    assert cfg.extract.pose_signal == "table" and cfg.extract.rate_hz == 50.0
    assert cfg.extract.pose_columns == ("x", "y", "z", "qw", "qx", "qy", "qz")
    assert cfg.ingest.csv.signals["qw"] == "observation.state.qw"
    assert cfg.skill.frames["goal"].columns[0] == "goal.x"
    assert cfg.ingest.csv.signals["goal.x"] == "observation.environment_state.frame.goal.x"
    assert list(cfg.skill.subtasks) == ["to_object", "to_goal"] and cfg.ingest.csv.label == "task"
    # the same data as configs/reach-lerobot.toml reads: the same poses and frames
    ingest(cfg, tmp_path / "run")
    extract(cfg, tmp_path / "run")
    ref = load_config(CONFIGS / "reach-lerobot.toml")
    ingest(ref, tmp_path / "ref")
    extract(ref, tmp_path / "ref")
    a = pd.read_parquet(tmp_path / "run" / "02_extract" / "features.parquet")
    b = pd.read_parquet(tmp_path / "ref" / "02_extract" / "features.parquet")
    cols = ["x", "y", "z", "qw", "object.x", "goal.y"]
    pd.testing.assert_frame_equal(a[cols], b[cols])


def test_a_urdf_pybullet_cannot_load_is_named(tmp_path: Path) -> None:
    from lfdpipe.errors import InputError
    from lfdpipe.sim._bullet import bullet_client
    from lfdpipe.sim.arm import Arm

    bad = tmp_path / "arm.urdf"
    bad.write_text("not a robot description")
    with (
        bullet_client() as cid,
        pytest.raises(InputError, match=r"arm\.urdf': not a URDF PyBullet can load"),
    ):
        Arm(cid, bad, "tool")


def test_large_work_is_announced_before_it_starts(
    reach_run: Path, tmp_path: Path, runner: CliRunner, monkeypatch: pytest.MonkeyPatch
) -> None:
    import lfdpipe.stages.extract as extract_stage
    import lfdpipe.tasks.frameskill.reproduce as frameskill_reproduce
    from lfdpipe._progress import amount

    assert (amount(1.6e6), amount(128_400), amount(950)) == ("1.6 M", "128 k", "950")
    run = copy_run(reach_run, tmp_path / "run")
    episodes = read_table(run / "01_ingest" / "episodes.parquet").to_pandas()
    seconds = float(episodes["duration_s"].sum())
    # the shipped thresholds (1 M samples, 50 k IK steps) lowered below the sample data's
    monkeypatch.setattr(extract_stage, "LARGE_SAMPLES", 1000.0)
    res = runner.invoke(
        app, ["extract", str(CONFIGS / "reach.toml"), "--run-dir", str(run), "--force"]
    )
    assert res.exit_code == 0, res.stderr
    said = f"extract: 8 episodes at 50 Hz = {amount(seconds * 50)} samples (extract.rate_hz)"
    assert said in res.stderr
    two = ["--set", "reproduce.placements=2"]  # 2 placements, TP-GMM and world frame
    monkeypatch.setattr(frameskill_reproduce, "LARGE_TICKS", 10**9)
    res = runner.invoke(
        app, ["reproduce", str(CONFIGS / "reach.toml"), "--run-dir", str(run), *two]
    )
    assert res.exit_code == 0 and "IK steps" not in res.stderr  # below the threshold: silent
    monkeypatch.setattr(frameskill_reproduce, "LARGE_TICKS", 100)
    res = runner.invoke(
        app, ["reproduce", str(CONFIGS / "reach.toml"), "--run-dir", str(run), *two, "--force"]
    )
    assert res.exit_code == 0, res.stderr
    assert "reproduce: 4 runs at 50 Hz (extract.rate_hz) = " in res.stderr
    assert res.stderr.index("IK steps") < res.stderr.index("generalisation_autonomous")


def test_a_reach_that_ends_the_recording_still_moving_ends_at_its_last_sample() -> None:
    from lfdpipe.tasks.frameskill.config import Subtask
    from lfdpipe.tasks.frameskill.segment import RULE_FUNCTIONS, _Span

    # the tool comes to 0.4 mm of the target at 0.05 m/s, and the recording stops there
    x = np.linspace(0.2, 0.0004, 50)
    xyz = np.column_stack([x, np.zeros(50), np.zeros(50)])
    span = _Span(xyz, np.full(50, 0.05), np.zeros(3), np.zeros(50))
    reach = RULE_FUNCTIONS["reach"]
    assert reach(span, Subtask(distance_m=0.001)) == 49
    # not there at the end: the rule does not fire
    assert reach(span, Subtask(distance_m=0.0002)) is None
    # there and slow before the end: the first such sample, as before
    slow = np.where(x < 0.01, 0.001, 0.05)
    first = int(np.flatnonzero(x <= 0.01)[0])
    assert reach(_Span(xyz, slow, np.zeros(3), np.zeros(50)), Subtask(distance_m=0.01)) == first


def test_each_subtask_is_reproduced_as_long_as_its_demonstrations_last(reach_run: Path) -> None:
    """The median segmented duration, the last sub-task's too (not the rest after it)."""
    arrays, meta = load_model(reach_run / "models", "reach-tpgmm")
    segs = read_table(reach_run / "03_segment" / "segments.parquet").to_pandas()
    median = (segs["end_s"] - segs["start_s"]).groupby(segs["label"]).median()
    names = list(meta["subtasks"])
    np.testing.assert_allclose(arrays["durations"], median[names].to_numpy(), atol=1e-12)
    rate = load_config(CONFIGS / "reach.toml").extract.rate_hz
    # the plan at the demonstrated timing, before reach.toml's retiming (timing.demonstrated:
    # its ticks x the period, until the next sub-task begins)
    m = json.loads((reach_run / "05_reproduce" / "metrics.json").read_text())
    runs = [r for r in m["scenarios"] if r["mode"] == "autonomous" and "ablation" not in r]
    assert len(runs) == 10
    for name in names:
        got = [r["timing"][name]["demonstrated"] for r in runs]
        assert all(abs(g - median[name]) <= 1.0 / rate + 1e-9 for g in got), (name, got)


def _circle_tables(folder: Path, demos: int = 4, radius: float = 0.1) -> None:
    """Tables of tool poses drawing a circle round the origin: rest, a lap, rest (50 Hz)."""
    folder.mkdir()
    rng = np.random.default_rng(5)
    for d in range(demos):
        n_draw = int(round(50 * 3.0 * rng.uniform(0.95, 1.05)))
        s = np.linspace(0.0, 1.0, n_draw)
        angle = 2 * np.pi * (10 * s**3 - 15 * s**4 + 6 * s**5)  # minimum-jerk timing
        xy = radius * np.stack([np.cos(angle), np.sin(angle)], axis=1)
        xy = np.vstack([np.repeat(xy[:1], 25, axis=0), xy, np.repeat(xy[-1:], 25, axis=0)])
        xy = xy + rng.normal(0.0, 0.0003, xy.shape)
        n = len(xy)
        table = pd.DataFrame({"time": np.arange(n) / 50.0, "x": xy[:, 0], "y": xy[:, 1]})
        table["z"] = 0.0
        table[["qw", "qx", "qy", "qz"]] = [0.0, 1.0, 0.0, 0.0]  # the tool pointing down
        table.to_csv(folder / f"circle_{d}.csv", index=False)


def _circle_config(home: Path, origin: str) -> Path:
    pose = ["x", "y", "z", "qw", "qx", "qy", "qz"]
    cfg = home / "circle.toml"
    cfg.write_text(
        f"""task = "frameskill"
run_dir = "{home / "run"}"
[robot]
urdf = "franka_panda/panda.urdf"
ee_link = "panda_grasptarget"
home_joints = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785, 0.04, 0.04]
[skill]
{origin}
[skill.subtasks.draw]
rule = "rest"
offset_m = [0.1, 0.0, 0.0]
frames = ["world"]
k = 16
[scene]
table_z_m = 0.0
[ingest]
input = "{home / "csv"}"
required = ["table"]
[ingest.csv]
time = "time"
[ingest.csv.signals]
{chr(10).join(f'{c} = "{c}"' for c in pose)}
[extract]
rate_hz = 50.0
pose_signal = "table"
pose_columns = {pose}
[segment]
method = "subtasks"
[fit]
name = "circle"
reg_covar = 1e-6
[reproduce]
placements = 1
world_baseline = false
"""
    )
    return cfg


def test_a_shape_drawn_round_the_origin_is_placed_in_the_arms_workspace(
    tmp_path: Path, runner: CliRunner
) -> None:
    """skill.origin puts a table of poses recorded elsewhere where the arm reaches it."""
    _circle_tables(tmp_path / "csv")
    # as recorded: the circle round the arm's base, on the table top - refused, naming it
    cfg = _circle_config(tmp_path, "")
    res = runner.invoke(app, ["run", str(cfg)])
    assert res.exit_code == 1
    err = res.output.strip().splitlines()[-1]
    assert err.startswith("lfd: error: episode circle_0, sample 0: the arm cannot reach "), err
    assert "place the skill in the workspace with skill.origin (now [0.0, 0.0, 0.0, 0.0])" in err
    assert not (tmp_path / "run" / "05_reproduce").exists()
    # placed 0.5 m in front of the arm, 20 cm above the table, turned 30 deg
    cfg = _circle_config(tmp_path, "origin = [0.5, 0.0, 0.2, 30.0]")
    res = runner.invoke(app, ["run", str(cfg), "--json"])
    assert res.exit_code == 0, res.output
    m = json.loads((tmp_path / "run" / "05_reproduce" / "metrics.json").read_text())
    (run,) = [r for r in m["scenarios"] if r["mode"] == "autonomous"]
    assert run["success"] and run["collisions"] == 0 and run["deviation_warnings"] == 0
    # the executed circle, in the skill's frame, against the demonstrations' mean circle
    roll = pd.read_parquet(tmp_path / "run" / "05_reproduce" / "rollouts.parquet")
    done = roll[roll["mode"] == "autonomous"][["x", "y", "z"]].to_numpy()
    feats = read_table(tmp_path / "run" / "03_segment" / "features.parquet").to_pandas()
    segs = read_table(tmp_path / "run" / "03_segment" / "segments.parquet").to_pandas()
    draws = []
    for ei, g in feats.groupby("episode_index"):
        end = float(segs.loc[segs["episode_index"] == ei, "end_s"].iloc[0])
        t = g["timestamp"] - g["timestamp"].iloc[0]
        draws.append(g[t < end - 1e-9][["x", "y", "z"]].to_numpy())
    phase = np.linspace(0.0, 1.0, len(done))
    mean = np.mean(
        [
            np.stack([np.interp(phase, np.linspace(0, 1, len(d)), d[:, c]) for c in range(3)], 1)
            for d in draws
        ],
        axis=0,
    )
    rmse = float(np.sqrt(np.mean(np.sum((done - mean) ** 2, axis=1))))
    # measured 1.4 mm (the arm tracks its GMR targets within 0.85 mm; K = 8 drew the
    # circle 4.7 mm off)
    assert rmse < 0.002, rmse  # the 2 mm
    radius = np.linalg.norm(done[:, :2], axis=1)
    assert radius.max() == pytest.approx(0.1, abs=0.003) and np.ptp(done[:, 2]) < 0.003
    # lfd init on one of the tables writes a config that places the skill itself and runs
    starter = tmp_path / "starter" / "circle.toml"
    starter.parent.mkdir()
    res = runner.invoke(app, ["init", str(tmp_path / "csv" / "circle_0.csv"), "--family",
                              "frame-skill", "--out", str(starter)])  # fmt: skip
    assert res.exit_code == 0, res.output
    text = starter.read_text()
    assert (
        "origin = [0.5, 0.0, 0.25, 0.0]   # CHECK: the data's centre (0.000, 0.000, 0.000)" in text
    )
    assert 'pose_columns = ["x", "y", "z", "qw", "qx", "qy", "qz"]' in text
    res = runner.invoke(app, ["run", str(starter), "--json"])
    assert res.exit_code == 0, res.output
    run_dir = load_config(starter).run_dir
    m = json.loads((run_dir / "05_reproduce" / "metrics.json").read_text())
    assert m["summary"]["generalisation_autonomous"]["successes"] == 1
    assert m["summary"]["training_manual"]["successes"] == 4


@pytest.mark.slow
def test_the_demonstrations_replayed_in_their_own_frames_time_the_cycle(
    reach_run: Path, tmp_path: Path, runner: CliRunner
) -> None:
    """reproduce.training and replay: TP-GMM in the demonstrations' frames, each replayed there."""
    from lfdpipe.tasks.frameskill.report import frameskill_headline

    run = copy_run(reach_run, tmp_path / "run")
    args = ["reproduce", str(CONFIGS / "reach.toml"), "--run-dir", str(run)]
    sets = [
        "reproduce.placements=1", "reproduce.world_baseline=false", "reproduce.training=true",
        "reproduce.replay=true", "reproduce.training_scenes=3", "reproduce.manual_scenes=2",
    ]  # fmt: skip
    res = runner.invoke(app, [*args, *(a for s in sets for a in ("--set", s))])
    assert res.exit_code == 0, res.output
    m = json.loads((run / "05_reproduce" / "metrics.json").read_text())
    # the training scenes first, each with its autonomous run and (the first two) the replay
    assert [(r["name"], r["mode"]) for r in m["scenarios"]] == [
        ("demo_000", "autonomous"), ("demo_000", "manual"), ("demo_001", "autonomous"),
        ("demo_001", "manual"), ("demo_002", "autonomous"), ("unseen_00", "autonomous"),
    ]  # fmt: skip
    auto, man = m["summary"]["training_autonomous"], m["summary"]["training_manual"]
    # the demonstrations replayed on the arm end where the operator put the tool
    assert (auto["scenes"], man["scenes"], man["successes"]) == (3, 2, 2)
    assert man["end_error_m_max"] <= 0.01
    # TP-GMM in a demonstration's own frames keeps near it (measured 3.7-5.5 cm mean over the 8) and
    # is retimed faster than the operator moved (4.0 s against 6.4 s over the 8 scenes)
    near = [
        r["distance_to_demo_m"]
        for r in m["scenarios"]
        if r["name"] < "u" and r["mode"] == "autonomous"
    ]
    assert all(0.0 < d < 0.08 for d in near) and len(near) == 3
    assert auto["time_s_mean"] < man["time_s_mean"]
    roll = read_table(run / "05_reproduce" / "rollouts.parquet").to_pandas()
    assert set(roll.loc[roll["scenario"] == "demo_000", "mode"]) == {"autonomous", "manual"}
    row = next(
        r for r in frameskill_headline({"reproduce": m}) if r[0].startswith("time per cycle")
    )
    assert row[0] == "time per cycle approach+transport+place, autonomous vs manual"
    assert row[1] == f"{auto['time_s_mean']:.1f} s vs {man['time_s_mean']:.1f} s"
    assert "the demonstrations of 2 of the 3 training scenes replayed" in row[3]
    res = runner.invoke(app, ["report", str(CONFIGS / "reach.toml"), "--run-dir", str(run)])
    assert res.exit_code == 0, res.output
    report = (run / "06_report" / "report.md").read_text()
    assert row[0] in report and "subtask_times.png" in report  # the times per sub-task drawn
    # a replay needs the training scenes to replay in
    res = runner.invoke(app, [*args, "--set", "reproduce.replay=true"])
    assert res.exit_code == 1 and "reproduce.replay" in res.output and "training" in res.output


@pytest.mark.slow
def test_under_physics_the_motors_track_the_skill_and_lag_behind_it(
    reach_run: Path, tmp_path: Path, runner: CliRunner
) -> None:
    """reproduce.dynamics = "physics": the Panda's motors under gravity, not set joints."""
    tracking = {}
    for dynamics in ("kinematic", "physics"):
        run = copy_run(reach_run, tmp_path / dynamics)
        args = ["reproduce", str(CONFIGS / "reach.toml"), "--run-dir", str(run)]
        sets = ["reproduce.placements=3", "reproduce.world_baseline=false",
                f'reproduce.dynamics="{dynamics}"']  # fmt: skip
        res = runner.invoke(app, [*args, *(a for s in sets for a in ("--set", s))])
        assert res.exit_code == 0, res.output
        m = json.loads((run / "05_reproduce" / "metrics.json").read_text())
        unseen = m["summary"]["generalisation_autonomous"]
        # every sub-task still ends within the centimetre (measured up to 6.2 mm of 10)
        assert unseen["successes"] == 3 and unseen["end_error_m_max"] <= 0.01
        tracking[dynamics] = unseen["tracking_max_m"]
        roll = read_table(run / "05_reproduce" / "rollouts.parquet").to_pandas()
        tracking[dynamics + "_rows"] = len(roll)
    # the same commands (the same ticks), the motors a few millimetres behind them where
    # set joints are within IK's error (measured 8.0 against 4.9 mm over 10 placements)
    assert tracking["kinematic_rows"] == tracking["physics_rows"]
    assert tracking["kinematic"] < tracking["physics"] < 0.02


def test_the_demonstrators_hand_trembles_at_its_frequency(tmp_path: Path) -> None:
    """[operator] tremor_m: the recorded tool shakes by that much, near tremor_hz."""
    from dataclasses import replace

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from lfdpipe.tasks.frameskill.synth import record_frameskill_demo

    cfg = load_config(CONFIGS / "reach.toml")

    def tool(tremor_m: float) -> np.ndarray:
        op = replace(cfg.operator, position_noise_m=0.0, tremor_m=tremor_m, tremor_hz=6.0)
        path = tmp_path / f"{tremor_m}.mcap"
        record_frameskill_demo(replace(cfg, operator=op), 3, 0, path)
        with path.open("rb") as f:
            msgs = make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=["/ee_pose"]
            )
            return np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z]
                             for _, _, _, m in msgs])  # fmt: skip

    calm, shaky = tool(0.0), tool(0.002)
    d = shaky - calm  # the same moves (no white noise): the tremor, as the arm followed it
    assert calm.shape == shaky.shape
    assert float(np.sqrt(np.mean(d**2))) > 0.0005 and float(np.abs(d).max()) < 0.0025
    rate = cfg.operator.rate_hz
    for axis in range(3):
        power = np.abs(np.fft.rfft(d[:, axis] - d[:, axis].mean())) ** 2
        peak = np.fft.rfftfreq(len(d), 1.0 / rate)[int(np.argmax(power))]
        assert 0.7 * 6.0 - 0.5 <= peak <= 1.3 * 6.0 + 0.5, (axis, peak)


@pytest.mark.slow
def test_the_limit_sweep_measures_a_tool_limit_for_any_arm(
    reach_run: Path, tmp_path: Path, runner: CliRunner
) -> None:
    """Reach's transport speed swept in two demonstrations' placements; the largest passes."""
    run = copy_run(reach_run, tmp_path / "run")
    sets = [
        "reproduce.placements=2", "reproduce.world_baseline=false", "reproduce.sweep_scenes=2",
        'reproduce.sweep_limit="transport.speed_mps"', "reproduce.sweep_values=[1.6, 0.1, 0.4]",
    ]  # fmt: skip
    args = ["reproduce", str(CONFIGS / "reach.toml"), "--run-dir", str(run)]
    res = runner.invoke(app, [*args, *(a for s in sets for a in ("--set", s))])
    assert res.exit_code == 0, res.output
    m = json.loads((run / "05_reproduce" / "metrics.json").read_text())
    sweep = m["timing"]["sweep"]
    assert sweep["limit"] == "transport.speed_mps" and sweep["search"] == "every"
    assert sweep["scenes"] == {"swept": 2, "training": 8, "layouts": 1}
    rows = sweep["sweep"]
    assert [r["value"] for r in rows] == [0.1, 0.4, 1.6]  # ascending, the reference first
    assert all(r["passed"] and r["successes"] == 2 for r in rows)
    assert [s["name"] for s in rows[0]["scenes"]] == ["demo_000", "demo_001"]
    # a slower tool limit takes longer (measured: 8.6, 4.3, 4.0 s over the 8 scenes)
    times = [r["time_s_mean"] for r in rows]
    assert times[0] > times[1] >= times[2] and times[0] - times[2] > 2.0
    assert sweep["chosen"] == 1.6 and sweep["stopped_by"] is None
    assert m["timing"]["tool_limits"] == {"transport": {"speed_mps": 1.6}}
    # the placements run at the chosen value: no faster than it in transport
    roll = read_table(run / "05_reproduce" / "rollouts.parquet").to_pandas()
    for _, g in roll[roll["subtask"] == "transport"].groupby("scenario"):
        step = np.linalg.norm(np.diff(g[["gx", "gy", "gz"]].to_numpy(), axis=0), axis=1)
        assert step.max() * 50.0 <= 1.6 * 1.01  # the extract rate, 50 Hz
    # a limit that is not a sub-task's key is refused at load
    res = runner.invoke(app, [*args, "--set", 'reproduce.sweep_limit="transport.pace"'])
    assert res.exit_code == 1 and "reproduce.sweep_limit" in res.output


def test_a_family_refuses_another_familys_model(reach_run: Path) -> None:
    from lfdpipe.errors import ArtefactError
    from lfdpipe.tasks.frameskill.fit import frameskill_meta
    from lfdpipe.tasks.reactive.fit import reactive_meta

    _, meta = load_model(reach_run / "models", "reach-tpgmm")
    assert frameskill_meta(meta)["subtasks"]["approach"]["frames"] == ["world", "object"]
    with pytest.raises(
        ArtefactError,
        match=r"model reach-tpgmm v0001 is a frame-skill model \(tpgmm-per-subtask\), not a "
        r"reactive policy's per-action GMM",
    ):
        reactive_meta(meta)


def test_the_retimers_joint_limits_are_one_rule_for_the_family_and_the_cells() -> None:
    """``ArmControl.joint_limits``: the first joints' limits; a joint after them holds still."""
    t = np.linspace(0.0, 1.0, 5)
    still_finger = np.c_[t, 2 * t, np.full(5, 0.04)]  # two joints move, the finger holds
    urdf_vel = np.array([1.0, 2.0, 0.5])
    r = ArmControl(joint_accel_limits_dps2=(90.0, 180.0))
    vel, acc = r.joint_limits(still_finger, urdf_vel, "arm.urdf")
    assert vel.tolist() == [1.0, 2.0]  # the URDF's, for the joints the retimer sees
    assert np.allclose(acc, [np.pi / 2, np.pi])
    own = ArmControl(joint_accel_limits_dps2=(90.0, 180.0), joint_speed_limits_dps=(45.0, 90.0))
    assert np.allclose(
        own.joint_limits(still_finger, urdf_vel, "arm.urdf")[0], [np.pi / 4, np.pi / 2]
    )
    moving = still_finger.copy()
    moving[:, 2] = t
    with pytest.raises(InputError, match=r"arm\.urdf's 3 movable joints, and joint 2 after them"):
        r.joint_limits(moving, urdf_vel, "arm.urdf")
    short = ArmControl(joint_accel_limits_dps2=(90.0, 180.0), joint_speed_limits_dps=(45.0,))
    with pytest.raises(InputError, match=r"joint_speed_limits_dps: 1: give one per joint"):
        short.joint_limits(still_finger, urdf_vel, "arm.urdf")
    with pytest.raises(InputError, match=r"4 limits for arm\.urdf's 3 movable joints"):
        ArmControl(joint_accel_limits_dps2=(90.0,) * 4).joint_limits(
            still_finger, urdf_vel, "arm.urdf"
        )
