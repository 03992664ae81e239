"""Every key of every shipped config, mutated: refused at load naming the key, or loaded.

The mutants are :mod:`tests.mutants`' (1,700 of the four shipped configs). A refusal is
one line whose text - after the file or ``--set`` it blames - names the key (its last
part, or the bad name given to a table). No mutant may raise anything but a
ConfigError. Those that load are driven through ``lfd run`` by
``tests/test_mutant_runs.py`` (``make test-mutants``).
"""

from __future__ import annotations

import collections
import re
from pathlib import Path

import pytest

from lfdpipe.errors import ConfigError
from lfdpipe.tasks import load_config
from tests.conftest import CONFIGS
from tests.mutants import SHIPPED, Mutant, mutants

MUTANTS = mutants(CONFIGS)
#: the blame in front of a message: the file, or the --set that gave the key
_BLAME = re.compile(r"^--set \S+ \(values are TOML: .*?\}\): |^\S+\.toml: ")
#: mutants that are ordinary settings: they must load (and run, make test-mutants)
KNOWN_VALID = (
    "corridor:synth.seed:zero",
    "corridor:actions.commands.forward:negated",
    "corridor:extract.max_constant_s:zero",
    "corridor:operator.wheel_slip:zero",
    "corridor:scene.range_noise_m:zero",
    "corridor:fit.seed:huge",
    "reach:operator.position_noise_m:zero",
    "reach:operator.speed_jitter:zero",
    "reach:reproduce.seed:zero",
    "reach:fit.seed:zero",
)


def write_mutant(m: Mutant, folder: Path) -> Path:
    """Write the mutant's config into ``folder``, its relative paths made absolute."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{m.config}.toml"
    text = m.text
    for top in ("datasets", "runs"):  # the shipped configs' paths (not the mutated names)
        text = text.replace(f'"../{top}', f'"{CONFIGS.parent}/{top}')
    path.write_text(text)
    return path


def _outcome(m: Mutant, folder: Path) -> str:
    """Return "loads", "refused", or what is wrong with the refusal."""
    try:
        load_config(write_mutant(m, folder), list(m.sets))
    except ConfigError as exc:
        text = str(exc)
        if "\n" in text:
            return f"a refusal of more than one line: {text!r}"
        body = _BLAME.sub("", text, count=1)
        leaf = m.key.rsplit(".", 1)[-1]
        new_name = re.search(r'\[[\w.]+\."([^"]*)"', m.text) if m.kind.startswith("bad") else None
        if leaf in body or (new_name and repr(new_name.group(1)) in body):
            return "refused"
        return f"a refusal not naming {m.key}: {text!r}"
    return "loads"


def test_mutants_of_every_shipped_config_and_kind() -> None:
    per_config = collections.Counter(m.config for m in MUTANTS)
    assert set(per_config) == set(SHIPPED) and min(per_config.values()) >= 200
    kinds = {m.kind for m in MUTANTS}
    for kind in ("negated", "zero", "huge", "infinite", "nan", "reversed", "short", "empty",
                 "escape", "repeated", "emptied", "bad_name_1", "run_dir_input"):  # fmt: skip
        assert kind in kinds
    assert len({m.label for m in MUTANTS}) == len(MUTANTS)  # each one different


@pytest.mark.parametrize("config", SHIPPED)
def test_each_mutant_is_refused_naming_its_key_or_loads(config: str, tmp_path: Path) -> None:
    outcomes = {
        m.label: _outcome(m, tmp_path / str(i)) for i, m in enumerate(MUTANTS) if m.config == config
    }
    wrong = {k: v for k, v in outcomes.items() if v not in ("refused", "loads")}
    assert not wrong
    counts = collections.Counter(outcomes.values())
    assert counts["refused"] > 3 * counts["loads"]  # most of a mutant's kinds are nonsense
    for label in KNOWN_VALID:
        if label.startswith(f"{config}:"):
            assert outcomes[label] == "loads", label


@pytest.mark.parametrize(
    ("label", "message"),
    [
        ("corridor:operator.reaction_delay_s:reversed",
         r"key 'operator\.reaction_delay_s' is reversed: \[0\.3, 0\.1\] \(expected \[low, "),
        ("corridor:sensor.angle_min_deg:huge", r"\[sensor\] angle_min_deg -1\.2e\+11 .* within"),
        ("corridor:sensor.signal:escape", r"key 'sensor\.signal' names signal '\.\./\.\./evil'"),
        ("corridor:ingest.required:repeated", r"\[ingest\] required lists 'scan' twice"),
        ("corridor:ingest.topics.scan:empty", r"\[ingest\] topics\.scan is '': expected a topic"),
        ("corridor:operator.wall_distance_m:huge",
         r"key 'operator\.wall_distance_m': 8e\+08 m is beyond the sensor's 8 m range"),
        ("reach:skill.subtasks.place.frames:emptied",
         r"\[skill\.subtasks\.place\] frames is empty"),
        ("reach:skill.subtasks.place.target:escape",
         r"names frame '\.\./\.\./evil' \(subtasks\.place\.target\)"),
        ("reach:scene.frames.goal:bad_name_1",
         r"key 'scene\.frames\.\.\./\.\./evil': places no frame of \[skill\.frames\]"),
        ("reach:operator.lift_m:reversed", r"key 'operator\.lift_m' is reversed"),
        ("tunnel:reproduce.unseen_ranges.width_m:reversed",
         r"key 'reproduce\.unseen_ranges\.width_m': \[3\.5, 2\.5\] is not \[low, high\]"),
        ("skim:ingest.csv.time:empty", r"\[ingest\.csv\] time is empty"),
    ],
)  # fmt: skip
def test_named_mutants_get_the_message_that_explains_them(
    label: str, message: str, tmp_path: Path
) -> None:
    (m,) = [m for m in MUTANTS if m.label == label]
    with pytest.raises(ConfigError, match=message):
        load_config(write_mutant(m, tmp_path), list(m.sets))
