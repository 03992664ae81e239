"""lfd improve with a person as the supervisor: export the failures, hand corrections in.

The test plays the person on the reach example: ``--export-failures`` lists where the
weak start's model fails among four unseen placements (the loop's first four); the
person demonstrates each listed placement (recorded as ``lfd synth`` records, in that
placement's frames) into the folder beside the sidecar, and ``--corrections`` takes the
batch: a new version whose parent is the one corrected, re-evaluated in ``rounds.json``.
And a loop killed mid-round: its model versions stay whole, and the rerun finds them.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from lfdpipe.cli import app
from lfdpipe.io.artefacts import load_model
from lfdpipe.stages._manifest import is_up_to_date
from lfdpipe.stages.improve import plan, taken_corrections
from lfdpipe.tasks import load_config
from lfdpipe.tasks.frameskill.synth import record_frameskill_demo
from tests.conftest import CONFIGS

FEW = ["--set", "improve.scenes=4"]


@pytest.mark.slow
@pytest.mark.loops
def test_a_person_corrects_the_listed_failures_and_the_model_learns_them(tmp_path: Path) -> None:
    cfg_path = str(CONFIGS / "reach.toml")
    run, batch = tmp_path / "run", tmp_path / "batch_1"
    runner = CliRunner()
    res = runner.invoke(
        app, ["improve", cfg_path, "--run-dir", str(run), *FEW, "--export-failures", str(batch),
              "--json"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    listed = json.loads((batch / "failures.json").read_text())
    assert listed == json.loads(res.stdout)
    # the weak start (both frames at one placement) misses all four, at the approach
    assert listed["model"] == "reach-tpgmm-improve@1" and listed["scenes"] == 4
    assert [f["subtask"] for f in listed["failures"]] == ["approach"] * 4
    assert not (run / "07_improve").exists()  # the export writes the sidecar only
    cfg = load_config(CONFIGS / "reach.toml")
    for k, f in enumerate(listed["failures"]):
        poses = {name: np.asarray(p, dtype=np.float64) for name, p in f["frames"].items()}
        poses["world"] = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
        record_frameskill_demo(cfg, 500 + k, k, batch / f"{f['scene']}.mcap", poses=poses)

    # a batch for another version than the current one (here, after the first batch's
    # update) is refused in one line; the loop's folder is not written
    stale = tmp_path / "stale"
    stale.mkdir()
    (stale / "failures.json").write_text(json.dumps(listed | {"model": "reach-tpgmm-improve@7"}))
    (stale / "a.mcap").write_bytes((batch / f"{listed['failures'][0]['scene']}.mcap").read_bytes())
    args = ["improve", cfg_path, "--run-dir", str(run), *FEW]
    res = runner.invoke(app, [*args, "--corrections", str(batch), "--corrections", str(stale)])
    assert res.exit_code == 1
    err = [ln for ln in res.output.splitlines() if "error" in ln]
    assert len(err) == 1 and "stale/failures.json: the corrections are for " in err[0], err
    assert "reach-tpgmm-improve@7, the current model is reach-tpgmm-improve@2" in err[0]
    assert not (run / "07_improve").exists()

    res = runner.invoke(app, [*args, "--corrections", str(batch), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    first, again = doc["rounds"]
    assert first["model"] == "reach-tpgmm-improve@1" and first["successes"] == 0
    assert [c["supervisor"] for c in first["corrections"]] == ["person"] * 4
    assert {c["corrects"] for c in first["corrections"]} == {"reach-tpgmm-improve@1"}
    _, meta = load_model(run / "models", "reach-tpgmm-improve", 2)
    assert meta["parent"]["version"] == 1 and first["new_model"] == "reach-tpgmm-improve@2"
    # the re-evaluation: the new version completes every placement the person showed
    assert again["model"] == "reach-tpgmm-improve@2" and again["successes"] == 4
    assert doc["success"] and (run / "07_improve" / "corrections" / "person_01").is_dir()
    # nothing changed: up to date
    res = runner.invoke(app, [*args, "--corrections", str(batch), "--json"])
    assert res.exit_code == 0 and json.loads(res.stdout)["up_to_date"]
    # lfd run keeps the batches the loop took: with them the stage is up to date, and
    # without them it would be the simulated supervisor's loop
    few = dataclasses.replace(cfg, improve=dataclasses.replace(cfg.improve, scenes=4))
    assert taken_corrections(run) == [batch.resolve()]
    kept, bare = plan(few, run, corrections=taken_corrections(run)), plan(few, run)
    assert is_up_to_date(kept.folder, kept.inputs, kept.config)
    assert not is_up_to_date(bare.folder, bare.inputs, bare.config)


@pytest.mark.slow
@pytest.mark.loops
def test_a_loop_killed_after_an_update_keeps_its_versions_and_reruns_onto_them(
    tmp_path: Path,
) -> None:
    import os
    import signal
    import subprocess
    import sys
    import time

    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "lfdpipe", "improve", str(CONFIGS / "reach.toml"),
           "--run-dir", str(run), *FEW]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)  # fmt: skip
    v2 = run / "models" / "reach-tpgmm-improve" / "v0002" / "model.json"
    deadline = time.monotonic() + 300
    while not v2.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # mid-round: round 2 judges with the new version
    proc.wait()
    assert v2.exists() and not (run / "07_improve").exists()
    made = {p.parent.name: p.read_bytes() for p in run.glob("models/*-improve/v*/model.json")}
    for version in made:  # every version written is whole: its digest verifies
        load_model(run / "models", "reach-tpgmm-improve", int(version[1:]))
    res = CliRunner().invoke(
        app, ["improve", str(CONFIGS / "reach.toml"), "--run-dir", str(run), *FEW, "--json"]
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    # the rerun finds the versions the killed run made (same data, same fingerprint)
    assert doc["rounds"][0]["new_model"] == "reach-tpgmm-improve@2"
    after = {p.parent.name: p.read_bytes() for p in run.glob("models/*-improve/v*/model.json")}
    assert all(after[v] == made[v] for v in made)
