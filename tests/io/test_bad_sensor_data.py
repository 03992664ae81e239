"""Bad sensor data never becomes a model: clock jumps, dead transducers, a blind sensor.

The broken inputs are made in the tests: an MCAP written with the real writer, and the
sample runs' ingested signals with readings removed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from lfdpipe.cli import app
from lfdpipe.io.ros2write import Ros2McapWriter
from tests.conftest import CONFIGS, copy_run

T0 = 1_767_225_600_000_000_000


def _labels(path: Path, times_s: list[float]) -> None:
    with Ros2McapWriter(path) as w:
        for t in times_s:
            w.write(
                "/teleop/action", "std_msgs/msg/String", {"data": "forward"}, T0 + round(t * 1e9)
            )


def _ingest(runner: CliRunner, data: Path, run: Path, *sets: str):
    args = ["ingest", str(CONFIGS / "corridor.toml"), "--input", str(data), "--run-dir", str(run)]
    base = ["ingest.required=[]", 'ingest.topics={action = "/teleop/action"}', *sets]
    flags = [a for a in sets if a.startswith("--")]
    base = [s for s in base if not s.startswith("--")]
    return runner.invoke(app, [*args, *flags, *(a for s in base for a in ("--set", s))])


def test_a_clock_jump_is_an_error_naming_the_log_signal_and_time(
    tmp_path: Path, runner: CliRunner
) -> None:
    data = tmp_path / "logs"
    data.mkdir()
    times = [i / 10 for i in range(601)] + [10 + i / 10 for i in range(600)]  # -50 s at 60 s
    _labels(data / "jump.mcap", times)
    res = _ingest(runner, data, tmp_path / "run")
    assert res.exit_code == 1
    line = res.stderr.strip()
    assert "\n" not in line and "jump.mcap: signal action" in line
    assert "log time jumps back 50.00 s at t = 60.00 s" in line and "max_time_back_s = 1" in line
    assert not (tmp_path / "run" / "01_ingest").exists()
    # transport reordering within the tolerance is sorted and reported, not refused
    _labels(data / "jump.mcap", [0.0, 0.2, 0.1, 0.3, 0.5, 0.4] + [1 + i / 10 for i in range(20)])
    res = _ingest(runner, data, tmp_path / "run")
    assert res.exit_code == 0, res.output
    man = json.loads((tmp_path / "run" / "01_ingest" / "_manifest.json").read_text())
    assert man["timestamps"]["reordered"] == {"jump/action": 2}


def _break(path: Path, column: str, mask_of) -> None:
    table = pq.read_table(path)
    df = table.to_pandas()
    df.loc[mask_of(df), column] = np.nan
    if "valid" in df.columns:
        df["valid"] = df[column].notna()
    pq.write_table(
        pa.Table.from_pandas(df, preserve_index=False).replace_schema_metadata(
            table.schema.metadata
        ),
        path,
    )


@pytest.mark.slow
def test_a_dead_sonar_transducer_fails_its_episode(
    tunnel_run: Path, tmp_path: Path, runner: CliRunner
) -> None:
    run = copy_run(tunnel_run, tmp_path / "run")
    sonar = run / "01_ingest" / "initial__loop_002" / "sonar.parquet"
    t0 = pq.read_table(sonar, columns=["t_ns"]).column(0)[0].as_py()
    # transducer 7 (the right side) silent from 10 s on: most of the scans, for 2 minutes
    _break(sonar, "range_m", lambda d: (d["sensor_index"] == 7) & (d["t_ns"] > t0 + 10e9))
    res = runner.invoke(app, ["extract", str(CONFIGS / "tunnel.toml"), "--run-dir", str(run)])
    assert res.exit_code == 1
    line = res.stderr.strip()
    assert "\n" not in line and "loop_002.mcap: beam 7 (-90 deg): no valid reading in 9" in line
    assert "max_invalid_fraction = 0.5, max_invalid_s = 15): a dead sensor" in line
    # --keep-going skips the episode, lists it and exits 3
    res = runner.invoke(
        app, ["extract", str(CONFIGS / "tunnel.toml"), "--run-dir", str(run), "--keep-going"]
    )
    assert (
        res.exit_code == 3
        and "lfd: skipped: " in res.stderr
        and "loop_002.mcap: beam 7 (-90 deg)" in res.stderr
    )
    man = json.loads((run / "02_extract" / "_manifest.json").read_text())
    assert len(man["skipped"]) == 1 and "initial__loop_002" not in man["metrics"]["episodes"]
    assert len(man["metrics"]["episodes"]) == 9
    # the manifest of the intact run records the counts
    stats = json.loads((tunnel_run / "02_extract" / "_manifest.json").read_text())["metrics"][
        "episodes"
    ]
    ep = stats["initial__loop_002"]
    assert ep["beams"] == 16 and 0 < ep["no_echo_share_max_beam"] < 0.5
