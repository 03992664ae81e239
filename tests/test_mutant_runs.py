"""The config mutants that load, driven through ``lfd run``: each runs, or stops with a
one-line error - never an internal error (``make test-mutants``; marker ``mutants``).

Every loading mutant of the two family examples (corridor, reach) starts from a copy of
the shipped config's finished sample run, so ``lfd run`` reruns only the stages the
mutation touches, as it would for a user who changed that key. The mutants known to be
ordinary settings (``KNOWN_VALID``) must run to exit 0.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from lfdpipe.cli import app
from lfdpipe.errors import ConfigError
from lfdpipe.tasks import load_config
from tests.conftest import CONFIGS, copy_run
from tests.mutants import Mutant, mutants
from tests.test_config_mutants import KNOWN_VALID, write_mutant

pytestmark = pytest.mark.mutants

FAMILIES = ("corridor", "reach")


def _loading(tmp: Path) -> list[Mutant]:
    out = []
    for i, m in enumerate(mutants(CONFIGS, FAMILIES)):
        try:
            load_config(write_mutant(m, tmp / str(i)), list(m.sets))
        except ConfigError:
            continue
        out.append(m)
    return out


def _collect() -> list[Mutant]:
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        return _loading(Path(tmp))


LOADING = _collect()


def test_the_campaign_drives_every_known_valid_mutant() -> None:
    labels = {m.label for m in LOADING}
    assert set(KNOWN_VALID) <= labels
    assert len(LOADING) >= 40


@pytest.mark.parametrize("m", LOADING, ids=[m.label for m in LOADING])
def test_a_loading_mutant_runs_or_stops_with_one_line(
    m: Mutant,
    tmp_path: Path,
    corridor_run: Path,
    reach_run: Path,
) -> None:
    base = {"corridor": corridor_run, "reach": reach_run}[m.config]
    out = copy_run(base, tmp_path / "run")
    config = write_mutant(m, tmp_path / "config")
    args = ["run", str(config), "--run-dir", str(out)]
    for s in m.sets:
        args += ["--set", s]
    res = CliRunner().invoke(app, args)
    err = res.stderr.strip().splitlines()
    if m.label in KNOWN_VALID:
        assert res.exit_code == 0, res.stderr
    if res.exit_code != 0:
        assert res.exit_code == 1, res.stderr
        last = err[-1]
        assert last.startswith("lfd: error: ") and "internal error" not in last, last
        # what ran before the error printed its own progress lines, never a traceback
        assert not any("Traceback" in line for line in err)
