"""The one stage shell: up to date, atomic swap, every declared output checked."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from lfdpipe.errors import SchemaError
from lfdpipe.schemas import EVENTS, OutputSchema, check_file
from lfdpipe.stages._runner import StagePlan, run_stage

CONTRACT = OutputSchema(pa.schema([("scenario", pa.string()), ("t_s", pa.float64())]))


def plan(tmp_path: Path, config: dict[str, Any] | None = None) -> StagePlan:
    return StagePlan(
        "demo", tmp_path / "run" / "09_demo", [], config or {"k": 1}, {"out.parquet": CONTRACT}
    )


def writer(table: pa.Table, calls: list[int]) -> Any:
    def build(tmp: Path) -> dict[str, Any]:
        calls.append(1)
        pq.write_table(table, tmp / "out.parquet")
        return {"metrics": {"rows": table.num_rows}}

    return build


def test_a_stage_runs_once_then_is_up_to_date(tmp_path: Path) -> None:
    good = pa.table({"scenario": ["a", "b"], "t_s": [0.0, 0.1], "x": [1, 2]})
    calls: list[int] = []
    doc = run_stage(plan(tmp_path), writer(good, calls))
    assert doc["up_to_date"] is False and doc["metrics"] == {"rows": 2}
    assert doc["outputs"][0]["path"] == "out.parquet" and doc["outputs"][0]["rows"] == 2
    again = run_stage(plan(tmp_path), writer(good, calls))
    assert again["up_to_date"] is True and calls == [1]
    changed = run_stage(plan(tmp_path, {"k": 2}), writer(good, calls))
    assert changed["up_to_date"] is False and calls == [1, 1]
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == [".lock", "09_demo"]


def test_an_output_that_breaks_its_contract_is_refused(tmp_path: Path) -> None:
    good = pa.table({"scenario": ["a"], "t_s": [0.0]})
    run_stage(plan(tmp_path), writer(good, []))
    before = (tmp_path / "run" / "09_demo" / "out.parquet").read_bytes()
    bad = pa.table({"scenario": ["a"], "t": [0.0]})
    with pytest.raises(SchemaError, match=r"09_demo\.tmp/out\.parquet: missing column 't_s'"):
        run_stage(plan(tmp_path, {"k": 3}), writer(bad, []))
    # the earlier result is intact and no temporary folder is left
    assert (tmp_path / "run" / "09_demo" / "out.parquet").read_bytes() == before
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == [".lock", "09_demo"]
    wrong = pa.table({"scenario": ["a"], "t_s": ["0.0"]})
    with pytest.raises(SchemaError, match="column 't_s' is string, expected double"):
        run_stage(plan(tmp_path, {"k": 4}), writer(wrong, []))


def test_contracts_accept_empty_columns_and_large_strings(tmp_path: Path) -> None:
    empty = pa.table({c: pa.array([], pa.null()) for c in EVENTS.names})
    pq.write_table(empty, tmp_path / "events.parquet")
    check_file(tmp_path / "events.parquet", OutputSchema(EVENTS))
    big = pa.table({"scenario": pa.array(["a"], pa.large_string()), "t_s": [1.0]})
    pq.write_table(big, tmp_path / "r.parquet")
    check_file(tmp_path / "r.parquet", CONTRACT)
    with pytest.raises(SchemaError, match="unexpected column 'x'"):
        pq.write_table(big.append_column("x", pa.array([1])), tmp_path / "r.parquet")
        check_file(tmp_path / "r.parquet", OutputSchema(CONTRACT.schema, allow_extra=False))
    check_file(tmp_path / "nothing.parquet", OutputSchema(EVENTS, optional=True))
    with pytest.raises(SchemaError, match="nothing.parquet: missing output"):
        check_file(tmp_path / "nothing.parquet", OutputSchema(EVENTS))
