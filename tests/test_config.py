from __future__ import annotations

import dataclasses
import re
import typing
from collections.abc import Iterator
from pathlib import Path

import pytest

from lfdpipe.errors import ConfigError
from lfdpipe.tasks import load_config
from lfdpipe.tasks.reactive.config import ReactiveConfig, ReactiveScene
from lfdpipe.tasks.skim.config import SkimScene
from lfdpipe.tasks.tunnel.demonstrator import TunnelRouteOperator
from tests.conftest import CONFIGS, ROOT


@pytest.mark.parametrize(("name", "task"), [("tunnel", "reactive"), ("skim", "frameskill")])
def test_shipped_configs_load(name: str, task: str) -> None:
    cfg = load_config(CONFIGS / f"{name}.toml")
    assert cfg.task == task
    assert cfg.run_dir == (ROOT / "runs" / name).resolve()
    # tunnel: both batches (the paper's model after its update); skim: the initial batch
    want = ROOT / "datasets" / name / ("" if name == "tunnel" else "initial")
    assert cfg.ingest.input == want.resolve()
    assert isinstance(cfg.scene, ReactiveScene if name == "tunnel" else SkimScene)


def test_paper_defaults_in_tunnel_config() -> None:
    cfg = load_config(CONFIGS / "tunnel.toml")
    assert isinstance(cfg, ReactiveConfig)
    assert isinstance(cfg.operator, TunnelRouteOperator)
    assert (cfg.operator.forward_speed_mps, cfg.operator.turn_rate_dps) == (1.5, 7.0)
    assert len(cfg.sensor.headings_deg) == 16
    assert (cfg.extract.rate_hz, cfg.extract.window) == (1.0, 10)  # 10 scans a 1 Hz decision


def reactive(text: str = "") -> str:
    """``text`` in the smallest config of the reactive family: one sector of a scan."""
    tables = (
        '[sensor]\nbeams = 181\n[actions]\nvocabulary = ["go", "turn"]\n[extract.sectors.front]\n'
    )
    return f'task = "reactive"\n{text}\n{tables}'


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "c.toml"
    p.write_text(text)
    return p


def test_unknown_key_names_key_and_file(tmp_path: Path) -> None:
    p = write(tmp_path, reactive("[synth]\ndemoz = 3\n"))
    with pytest.raises(ConfigError, match=r"c\.toml: unknown key 'synth\.demoz'"):
        load_config(p)


def test_unknown_section(tmp_path: Path) -> None:
    p = write(tmp_path, reactive("[fitt]\nk = 3\n"))
    with pytest.raises(ConfigError, match="unknown key 'fitt'"):
        load_config(p)


def test_wrong_type(tmp_path: Path) -> None:
    p = write(tmp_path, 'task = "frameskill"\n[synth]\ndemos = "eight"\n')
    with pytest.raises(ConfigError, match=r"key 'synth\.demos' expected int, got str"):
        load_config(p)


def test_out_of_range(tmp_path: Path) -> None:
    p = write(tmp_path, reactive("[scene]\ndropout = 1.5\n"))
    with pytest.raises(ConfigError, match=r"key 'scene\.dropout' must be <= 0\.9, got 1\.5"):
        load_config(p)


def test_bad_choice(tmp_path: Path) -> None:
    p = write(tmp_path, reactive('[ingest.csv]\ntime_unit = "h"\n'))
    with pytest.raises(ConfigError, match=r"'ingest\.csv\.time_unit' must be one of"):
        load_config(p)


def test_bad_task(tmp_path: Path) -> None:
    p = write(tmp_path, 'task = "dance"\n')
    with pytest.raises(
        ConfigError,
        match="key 'task' must be one of the registered tasks reactive, frameskill, got 'dance'",
    ):
        load_config(p)


def test_not_toml(tmp_path: Path) -> None:
    p = write(tmp_path, "task = \n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(p)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="config file not found"):
        load_config(tmp_path / "nope.toml")


def test_fixed_length_tuple(tmp_path: Path) -> None:
    p = write(tmp_path, 'task = "frameskill"\n[scene]\nkind = "dross_bath"\ntp1 = [0.1, 0.2]\n')
    with pytest.raises(ConfigError, match=r"'scene\.tp1' expected 3 values, got 2"):
        load_config(p)


def test_check_hook(tmp_path: Path) -> None:
    p = write(tmp_path, reactive('[extract.sectors."a b"]\n'))
    with pytest.raises(ConfigError, match=r"\[extract\] sector name 'a b': "):
        load_config(p)


def test_paths_relative_to_config(tmp_path: Path) -> None:
    sub = tmp_path / "cfg"
    sub.mkdir()
    p = sub / "c.toml"
    p.write_text(reactive('run_dir = "out"\n[ingest]\ninput = "../logs"\n'))
    cfg = load_config(p)
    assert cfg.run_dir == (sub / "out").resolve()
    assert cfg.ingest.input == (tmp_path / "logs").resolve()


def test_set_overrides_and_is_validated() -> None:
    cfg = load_config(
        CONFIGS / "tunnel.toml",
        ["synth.demos=7", "operator.reaction_delay_s=[0.1, 0.2]", "ingest.topics.sonar=/s"],
    )
    assert cfg.synth.demos == 7
    assert cfg.operator.reaction_delay_s == (0.1, 0.2)
    assert cfg.ingest.topics["sonar"] == "/s"
    with pytest.raises(ConfigError, match=r"'synth\.demos' must be >= 1"):
        load_config(CONFIGS / "tunnel.toml", ["synth.demos=0"])
    with pytest.raises(ConfigError, match="expected section.key=value"):
        load_config(CONFIGS / "tunnel.toml", ["synth.demos"])
    with pytest.raises(ConfigError, match=r"unknown key 'synth\.nope'"):
        load_config(CONFIGS / "tunnel.toml", ["synth.nope=1"])


def test_string_override_without_quotes() -> None:
    cfg = load_config(CONFIGS / "skim.toml", ["ingest.input=/tmp/logs"])
    assert cfg.ingest.input == Path("/tmp/logs")


def test_every_key_documented() -> None:
    # Every key line in the shipped configs carries a comment (the brief: "every key
    # documented"); a table header line is exempt.
    for name in ("tunnel", "skim"):
        lines = (CONFIGS / f"{name}.toml").read_text().splitlines()
        table = ""
        for i, line in enumerate(lines, 1):
            s = line.strip()
            above = lines[i - 2].strip() if i > 1 else ""
            if s.startswith("["):
                table = s.split("]")[0] + "]"
            if not s or s.startswith("#") or s.startswith("[") or table == "[report.claims]":
                continue  # a claim's key is the headline row it stands beside, its value the claim
            signal_keys = {"fd", "ld", "rd", "lsp", "asp", "x", "y", "z"}
            in_signal_map = s.split("=")[0].strip() in signal_keys
            in_topic_map = s.split("=")[1].strip().startswith('"/')
            if in_signal_map or in_topic_map:
                continue
            assert "#" in s or above.startswith("#"), f"{name}.toml:{i} key without a comment: {s}"


@pytest.mark.parametrize(
    ("task", "section", "key"),
    [
        ("skim", "fit", "gmr_k_range"),  # the reactive family's speeds GMR
        ("skim", "extract", "flag_close_m"),
        ("skim", "operator", "wall_distance_m"),
        ("reactive", "fit", "tp_init"),  # the skim's TP-GMM initialisation
        ("reactive", "extract", "smoother"),
        ("reactive", "reproduce", "speed_factor"),
    ],
)
def test_a_key_of_another_task_is_refused(
    tmp_path: Path, task: str, section: str, key: str
) -> None:
    body = f"[{section}]\n{key} = 1\n"
    skim = 'task = "frameskill"\n[scene]\nkind = "dross_bath"\n'
    p = write(tmp_path, reactive(body) if task == "reactive" else skim + body)
    with pytest.raises(ConfigError, match=rf"unknown key '{section}\.{key}'"):
        load_config(p)


def test_each_task_gets_its_own_config_class() -> None:
    from lfdpipe.tasks import get_task

    for name, task_name in (("tunnel", "reactive"), ("reach", "frameskill")):
        cfg = load_config(CONFIGS / f"{name}.toml")
        task = get_task(task_name)
        assert type(cfg) is task.config_class
        assert task.config(cfg) is cfg
    other = load_config(CONFIGS / "skim.toml")
    with pytest.raises(ConfigError, match="task 'reactive' got a config of task 'frameskill'"):
        get_task("reactive").config(other)
    with pytest.raises(ConfigError, match="task 'frameskill' got a config of task 'reactive'"):
        get_task("frameskill").config(load_config(CONFIGS / "tunnel.toml"))


def test_the_scene_kind_picks_the_frame_skill_cell(tmp_path: Path) -> None:
    from lfdpipe.tasks import get_task
    from lfdpipe.tasks.skim.config import SkimConfig

    family = get_task("frameskill")
    skim, reach = load_config(CONFIGS / "skim.toml"), load_config(CONFIGS / "reach.toml")
    assert (skim.task, reach.task) == ("frameskill", "frameskill")
    assert isinstance(skim, SkimConfig) and type(reach) is family.config_class
    assert (family.cell(skim).name, family.cell(reach).name) == ("dross_bath", "tabletop")
    assert family.config(skim) is skim
    # both cells have a supervisor loop; one that starts from no MCAP logs has none
    assert family.supports("improve", skim) and family.supports("improve", reach)
    lerobot = load_config(CONFIGS / "reach-lerobot.toml")
    assert not family.supports("improve", lerobot)
    assert "improve" in family.stages
    p = write(tmp_path, 'task = "frameskill"\n[scene]\nkind = "kitchen"\n')
    with pytest.raises(
        ConfigError,
        match=r"c\.toml: key 'scene\.kind': scene 'kitchen' is not a registered frame-skill "
        r"cell \(tabletop, dross_bath\)",
    ):
        load_config(p)
    # a key of the bath's [scene] in the family's own cell is unknown there
    p = write(tmp_path, 'task = "frameskill"\n[scene]\ntp1 = [0.5, 0.0, 0.2]\n')
    with pytest.raises(ConfigError, match=r"unknown key 'scene\.tp1'"):
        load_config(p)
    p = write(tmp_path, 'task = "frameskill"\n[scene]\nkind = 3\n')
    with pytest.raises(ConfigError, match=r"key 'scene\.kind': expected the name of a frame"):
        load_config(p)


@pytest.mark.parametrize(
    ("config", "sets", "message"),
    [
        ("tunnel", ['fit.name="/elsewhere"'], r"\[fit\] name '/elsewhere' must be 1-64 letters"),
        ("tunnel", ['fit.name="../../x"'], r"name '\.\./\.\./x' must be"),
        ("tunnel", ['fit.name=""'], r"name '' must be"),
        ("tunnel", ['fit.name="a/b"'], r"name 'a/b' must be"),
        (
            "tunnel",
            ["extract.sectors.front.heading_deg=[-1000, 1000]"],
            r"\[extract\.sectors\.front\] heading_deg \[-1000, 1000\] must be \[low, high\]",
        ),
        ("tunnel", ["extract.sectors.left.heading_deg=[105, 75]"], r"\[105, 75\] must be"),
        ("tunnel", ["fit.reg_covar=1e300"], r"'fit\.reg_covar' must be <= 1\.0"),
        ("tunnel", ["fit.gmr_k_range=[14, 4]"], r"'fit\.gmr_k_range' is reversed: \[14, 4\]"),
        ("tunnel", ['run_dir="/"'], r"key 'run_dir' is /: a run folder of its own"),
        ("skim", ["skill.subtasks.T1.k=100000"], r"'skill\.subtasks\.T1\.k' must be <= 32"),
        ("skim", ['skill.subtasks.T2.rule="end"'], r"sub-task 'T2' has rule 'end'.*only the last"),
        ("skim", ['skill.subtasks.T1.rule="grab"'], r"'skill\.subtasks\.T1\.rule' must be one of"),
        ("skim", ["segment.cutoff_hz=-1"], r"'segment\.cutoff_hz' must be >= 0\.0"),
        ("skim", ['skill.frames.tp3={signal = "bucket"}'], r"logs its task frames on /tf_static"),
        (
            "corridor",
            ["extract.sectors.front.heading_deg=[15, -15]"],
            r"heading_deg \[15, -15\] must be",
        ),
        ("reach", ["fit.reg_covar=2.0"], r"'fit\.reg_covar' must be <= 1\.0"),
        (
            "reach",
            ["fit.world_frame=false"],
            r"world_baseline': compares with the world-frame models",
        ),
        ("skim", ["reproduce.rate_hz=1e9"], r"'reproduce\.rate_hz' must be <= 1000\.0"),
        ("tunnel", ["scene.layout_params={main_length_m=1e7}"], r"a drift longer than 1000 m"),
        ("corridor", ["scene.time_limit_s=1e9"], r"'scene\.time_limit_s' must be <= 3600\.0"),
    ],
)
def test_nonsense_is_refused_at_load_naming_the_key(
    config: str, sets: list[str], message: str
) -> None:
    with pytest.raises(ConfigError, match=message):
        load_config(CONFIGS / f"{config}.toml", sets)


def test_the_package_declares_its_license_as_an_spdx_expression() -> None:
    import tomllib

    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    # the table form ({text = ...}) is deprecated: setuptools warns on every install
    assert meta["project"]["license"] == "MIT"
    req = next(r for r in meta["build-system"]["requires"] if r.startswith("setuptools"))
    assert int(req.split(">=")[1].split(".")[0]) >= 77  # SPDX expressions need 77


@pytest.mark.parametrize(
    ("sets", "message"),
    [
        (
            ["fit.k_mx=3"],
            r"^--set fit\.k_mx=3 \(values are TOML: .*\): "
            r"unknown key 'fit\.k_mx' \(did you mean 'fit\.k_max'\?\)",
        ),
        (["fitt.k_max=3"], r"^--set fitt\.k_max=3 .*unknown key 'fitt' \(did you mean 'fit'\?\)"),
        (
            ["fit.k_max=abc"],
            r"^--set fit\.k_max=abc \(values are TOML: 3, 0\.5, true, .*\): key 'fit\.k_max' "
            "expected int",
        ),
        (
            ["fit.gmr_k_range=[4]"],
            r"^--set fit\.gmr_k_range=\[4\] .*key 'fit\.gmr_k_range' expected 2 values",
        ),
    ],
)
def test_set_errors_blame_the_set_argument_with_a_hint(sets: list[str], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_config(CONFIGS / "tunnel.toml", sets)


def test_an_unknown_key_in_the_file_names_the_file_and_the_nearest_key(tmp_path: Path) -> None:
    p = write(tmp_path, reactive("[fit]\nreg_covr = 0.1\n"))
    with pytest.raises(
        ConfigError,
        match=r"c\.toml: unknown key 'fit\.reg_covr' \(did you mean 'fit\.reg_covar'\?\)",
    ):
        load_config(p)


#: numeric keys whose value multiplies into an array size or a loop count
_SIZE_KEY = re.compile(
    r"(rate_hz|decision_hz|scenes|iterations|max_iter|_n|window|rows|budget_s|time_limit_s|duration_s|length_m)$"
)


def _numeric_fields(cls: type, prefix: str = "") -> Iterator[tuple[str, dataclasses.Field]]:
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        args = typing.get_args(tp)
        if dataclasses.is_dataclass(tp):
            yield from _numeric_fields(tp, f"{prefix}{f.name}.")
        elif typing.get_origin(tp) in (dict, tuple) and args and dataclasses.is_dataclass(args[-1]):
            yield from _numeric_fields(args[-1], f"{prefix}{f.name}.*.")
        elif tp in (int, float) or (args and args[0] in (int, float)):
            yield f"{prefix}{f.name}", f


@pytest.mark.parametrize("config", ["tunnel", "skim", "corridor", "reach"])
def test_every_size_that_can_exhaust_memory_is_bounded_at_load(config: str) -> None:
    cfg = load_config(CONFIGS / f"{config}.toml")
    unbounded = [
        key
        for key, f in _numeric_fields(type(cfg))
        if _SIZE_KEY.search(key) and not {"le", "lt"} & set(f.metadata)
    ]
    assert unbounded == []


def test_an_evaluation_profile_lays_its_keys_over_the_file_and_set_wins(tmp_path: Path) -> None:
    text = (
        "[reproduce]\ncomparison_scenes = 1\nknn_k = 7\n"
        "[evaluate.full.reproduce]\ncomparison_scenes = 9\n"
        '[evaluate.full.fit]\nname = "wide"\n'
    )
    text = reactive(text)
    p = write(tmp_path, text)
    everyday, full = load_config(p), load_config(p, evaluate="full")
    assert everyday.reproduce.comparison_scenes == 1 and everyday.fit.name != "wide"
    assert full.reproduce.comparison_scenes == 9 and full.fit.name == "wide"
    assert full.reproduce.knn_k == 7  # the keys the profile leaves keep the file's
    over = load_config(p, ["reproduce.comparison_scenes=4"], evaluate="full")
    assert over.reproduce.comparison_scenes == 4  # --set after the profile
    assert dataclasses.replace(full, reproduce=everyday.reproduce, fit=everyday.fit) == everyday


def test_the_shipped_full_evaluations_drive_more_than_the_everyday_ones() -> None:
    tunnel, tunnel_full = (load_config(CONFIGS / "tunnel.toml", evaluate=e) for e in (None, "full"))
    assert tunnel.reproduce.variants == ("paper",)  # the paper's policy: a headline row
    assert set(tunnel.reproduce.variants) < set(tunnel_full.reproduce.variants)
    # every comparison in every scene
    assert (tunnel.reproduce.comparison_scenes, tunnel_full.reproduce.comparison_scenes) == (2, 0)
    skim, skim_full = (load_config(CONFIGS / "skim.toml", evaluate=e) for e in (None, "full"))
    # the same sweep in every training scene: the quick search stops at the first failure
    assert (skim.reproduce.sweep_search, skim_full.reproduce.sweep_search) == (
        "until_failure", "every",
    )  # fmt: skip
    assert skim.reproduce.sweep_values == skim_full.reproduce.sweep_values
    assert skim.reproduce.sweep_scenes == skim_full.reproduce.sweep_scenes == 0
    assert skim.reproduce.budget_scenes < skim_full.reproduce.budget_scenes


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "[evaluate.full.reproduce]\ncomparison_scenez = 9\n",
            r"c\.toml: \[evaluate\.full\]: unknown key 'reproduce\.comparison_scenez' "
            r"\(did you mean 'reproduce\.comparison_scenes'\?\)",
        ),
        (
            "[evaluate.full.reproduce]\ncomparison_scenes = -1\n",
            r"c\.toml: \[evaluate\.full\]: key 'reproduce\.comparison_scenes'",
        ),
        (
            '[evaluate.full]\ntask = "reactive"\n',
            r"c\.toml: \[evaluate\.full\]: key 'task' cannot change with the evaluation",
        ),
        ("evaluate = 3\n", r"c\.toml: key 'evaluate' expected tables \[evaluate\.NAME\]"),
    ],
)
def test_a_bad_profile_is_refused_at_any_load_naming_it(
    tmp_path: Path, text: str, message: str
) -> None:
    p = write(tmp_path, reactive(text))
    with pytest.raises(ConfigError, match=message):
        load_config(p)  # the profile is not in force: still checked


def test_an_unknown_profile_names_the_ones_the_config_has(tmp_path: Path) -> None:
    p = write(tmp_path, reactive("[evaluate.full.reproduce]\nno_flag = false\n"))
    with pytest.raises(
        ConfigError, match=r"--evaluate quick: no \[evaluate\.quick\] table \(the config's "
        r"profiles: full\)"
    ):  # fmt: skip
        load_config(p, evaluate="quick")


@pytest.mark.parametrize(
    ("sets", "message"),
    [
        (["scene.frames.object.low_m=[0.6, -0.1, 0.03]",
          "scene.frames.object.high_m=[0.35, -0.4, 0.03]"],
         r"\[scene\.frames\.object\] low_m x 0\.6 exceeds high_m x 0\.35"),
        (["scene.frames.goal.yaw_deg=[60.0, -60.0]"],
         r"\[scene\.frames\.goal\] yaw_deg is reversed: \[60\.0, -60\.0\]"),
        (["skill.subtasks.approach.band_m=[0.01, -0.01]"],
         r"\[skill\.subtasks\.approach\] band_m is reversed"),
        (['skill.subtasks.approach.frames=["world", "object", "object"]'],
         r"\[skill\.subtasks\.approach\] frames lists 'object' twice"),
    ],
)  # fmt: skip
def test_ranges_that_cannot_be_meant_are_refused_at_load(sets: list[str], message: str) -> None:
    with pytest.raises(ConfigError, match=r"^--set .*" + message):
        load_config(CONFIGS / "reach.toml", sets)


@pytest.mark.parametrize("name", ["../../evil", "", "a.b", "with space"])
def test_a_sub_task_or_frame_name_must_be_a_plain_label(tmp_path: Path, name: str) -> None:
    text = (
        (CONFIGS / "reach.toml")
        .read_text()
        .replace("[skill.frames.goal]", f'[skill.frames."{name}"]')
    )
    p = tmp_path / "c.toml"
    p.write_text(text)
    with pytest.raises(
        ConfigError, match=rf"\[skill\] frame name '{re.escape(name)}': expected letters"
    ):
        load_config(p)


@pytest.mark.parametrize(
    ("run_dir", "message"),
    [
        ('""', r"key 'run_dir' is empty"),
        ('"../datasets/corridor"', r"datasets/corridor: inside ingest\.input .*/datasets/corridor"),
        ('"../datasets/corridor/runs"', r"inside ingest\.input .*the run's outputs would be read"),
    ],
)
def test_a_run_folder_inside_the_logs_it_reads_is_refused(run_dir: str, message: str) -> None:
    with pytest.raises(ConfigError, match=r"^--set run_dir=.*" + message):
        load_config(CONFIGS / "corridor.toml", [f"run_dir={run_dir}"])


@pytest.mark.parametrize(
    ("sets", "message"),
    [
        (["scene.robot_radius_m=100"], r"key 'scene\.robot_radius_m' must be <= 3\.0"),
        (["scene.range_noise_m=1e6"], r"key 'scene\.range_noise_m' must be <= 1\.0"),
        (["scene.walls=[[0, 0, 12, 0], [3, 3, 3, 3]]"], r"\[scene\] walls\[1\] .* has no length"),
        (["scene.waypoints=[[6, 1, -0.5]]"], r"\[scene\] waypoints\[0\]: radius must be positive"),
        (["scene.starts=[[50, 1, 0]]"], r"\[scene\] starts\[0\] \(50\.0, 1\.0\) lies outside"),
        (["scene.starts=[[2, 0.1, 0]]"], r"starts\[0\] \(2\.0, 0\.1\) is 0\.10 m from walls\[0\]"),
    ],
)
def test_a_world_that_cannot_be_meant_is_refused_at_load(sets: list[str], message: str) -> None:
    with pytest.raises(ConfigError, match=r"^--set .*" + message):
        load_config(CONFIGS / "corridor.toml", sets)


@pytest.mark.parametrize(
    ("config", "sets", "message"),
    [
        ("corridor", ["actions.commands.forward=[1e6, 0]"],
         r"^--set actions\.commands\.forward=.*key 'actions\.commands\.forward': 1e\+06 m/s "
         r"crosses the sensor's 8 m range"),
        ("corridor", ["actions.commands.turn_left=[0.15, 1e9]"],
         r"commands\.turn_left turns at 1e\+09 deg/s: a mobile base turns at most 360"),
        ("corridor", ["actions.commands.forward=[3, 0]"],
         r"key 'actions\.commands\.forward': 3 m/s moves the robot more than its radius"),
        # the check is of two keys: the --set of either one is blamed
        ("corridor", ["scene.scan_rate_hz=1"],
         r"^--set scene\.scan_rate_hz=1 .*key 'actions\.commands\.forward': 0\.5 m/s moves"),
        # the demonstrator's own speed, at the top of its jitter (1.05 x)
        ("tunnel", ["operator.forward_speed_mps=9"],
         r"key 'operator\.forward_speed_mps': 9\.45 m/s crosses the sensor's 5 m range"),
        ("tunnel", ["operator.forward_speed_mps=2.9"],
         r"'operator\.forward_speed_mps': 3\.045 m/s moves the robot more than its radius"),
        ("tunnel", ["operator.turn_rate_dps=1000"],
         r"key 'operator\.turn_rate_dps' must be <= 360"),
    ],
)  # fmt: skip
def test_a_speed_the_sensor_or_scene_cannot_keep_up_with_is_refused(
    config: str, sets: list[str], message: str
) -> None:
    with pytest.raises(ConfigError, match=message) as err:
        load_config(CONFIGS / f"{config}.toml", sets)
    assert "\n" not in str(err.value)


def test_the_shipped_speeds_pass_the_check_with_a_margin() -> None:
    cfg = load_config(CONFIGS / "corridor.toml")
    fastest = max(abs(v) for v, _ in cfg.actions.commands.values())  # type: ignore[attr-defined]
    assert fastest <= cfg.scene.robot_radius_m * cfg.scene.scan_rate_hz / 2  # type: ignore[attr-defined]


@pytest.mark.parametrize(
    ("sets", "message"),
    [
        (["robot.home_joints=[0, -0.3, 0, 100, 0, 2, 0.785, 0.04, 0.04]"],
         r"key 'robot\.home_joints': value 3 is 100 rad: panda_joint4 moves within "
         r"\[-3\.1416, 0\] rad \(franka_panda/panda\.urdf\)"),
        (["robot.home_joints=[0, -0.3, 0, -2.2, 0, 2, 0.785, 0.04, 0.5]"],
         r"value 8 is 0\.5 m: panda_finger_joint2 moves within \[0, 0\.04\] m"),
        (["robot.home_joints=[0.0, 0.0]"],
         r"key 'robot\.home_joints': 2 values, franka_panda/panda\.urdf has 9 movable joints "
         r"\(panda_joint1, "),
        (['robot.ee_link="hand"'], r"key 'robot\.ee_link': 'hand' is not a link of "),
        (['robot.urdf="reach.toml"'], r"key 'robot\.urdf': .*reach\.toml: not a URDF \(not XML"),
        (['robot.urdf="missing.urdf"'], r"key 'robot\.urdf': urdf 'missing\.urdf': no such file"),
    ],
)  # fmt: skip
def test_the_robot_is_checked_against_its_urdf_at_load(sets: list[str], message: str) -> None:
    with pytest.raises(ConfigError, match=r"^--set robot\..*" + message) as err:
        load_config(CONFIGS / "reach.toml", sets)
    assert "\n" not in str(err.value)
