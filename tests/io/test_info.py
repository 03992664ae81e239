from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.writer import Writer
from typer.testing import CliRunner

from lfdpipe.cli import app
from lfdpipe.errors import InputError
from lfdpipe.io.info import info_from_mcap, info_from_mcap_summary
from tests.conftest import DATASETS


def write_mcap(path: Path, n_fast: int = 101, n_slow: int = 11, chunk: int = 1 << 20) -> None:
    """A JSON-encoded MCAP: /fast at 100 Hz and /slow at 10 Hz over 1 s."""
    with path.open("wb") as f:
        w = Writer(f, chunk_size=chunk)
        w.start(profile="", library="test")
        sid = w.register_schema("Num", "jsonschema", b'{"type":"object"}')
        fast = w.register_channel("/fast", "json", sid)
        slow = w.register_channel("/slow", "json", sid)
        w.register_channel("/silent", "json", sid)
        t0 = 1_700_000_000_000_000_000
        for i in range(n_fast):
            t = t0 + i * 10_000_000
            w.add_message(fast, log_time=t, publish_time=t, data=json.dumps({"v": i}).encode())
        for i in range(n_slow):
            t = t0 + i * 100_000_000
            w.add_message(slow, log_time=t, publish_time=t, data=b'{"v":0}')
        w.finish()


def test_info_counts_rates(tmp_path: Path) -> None:
    p = tmp_path / "a.mcap"
    write_mcap(p)
    info = info_from_mcap(p)
    by = {t.topic: t for t in info.topics}
    assert by["/fast"].count == 101 and by["/slow"].count == 11 and by["/silent"].count == 0
    assert by["/fast"].rate_hz == pytest.approx(100.0)
    assert by["/slow"].rate_hz == pytest.approx(10.0)
    assert info.duration_s == pytest.approx(1.0)
    assert info.messages == 112
    assert not info.truncated


def test_info_truncated(tmp_path: Path) -> None:
    p = tmp_path / "a.mcap"
    write_mcap(p, n_fast=5000, chunk=4096)
    data = p.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    info = info_from_mcap(cut)
    assert info.truncated
    assert 1000 < info.messages < 5011


def test_not_mcap(tmp_path: Path) -> None:
    p = tmp_path / "x.mcap"
    p.write_bytes(b"PK\x03\x04garbage")
    with pytest.raises(InputError, match=r"x\.mcap: not an MCAP file"):
        info_from_mcap(p)
    e = tmp_path / "empty.mcap"
    e.write_bytes(b"")
    with pytest.raises(InputError, match="empty file"):
        info_from_mcap(e)


def test_cli_inspect_json(runner: CliRunner, tmp_path: Path) -> None:
    p = tmp_path / "a.mcap"
    write_mcap(p)
    res = runner.invoke(app, ["inspect", str(p), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    topics = {t["topic"]: t for t in doc["topics"]}
    assert topics["/fast"]["count"] == 101
    assert topics["/slow"]["rate_hz"] == pytest.approx(10.0)
    res = runner.invoke(app, ["inspect", str(p)])
    assert res.exit_code == 0
    assert "/fast" in res.stdout and "100.00" in res.stdout


def _records(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, start, end) of every top-level record after the magic."""
    import struct

    out, pos = [], 8
    while pos < len(data) - 8:
        op, n = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        out.append((op, pos, pos + 9 + n))
        pos += 9 + n
    return out


def test_inspect_flags_a_duplicated_chunk_and_calls_a_damaged_file_damaged(
    tmp_path: Path, runner: CliRunner
) -> None:
    src = tmp_path / "a.mcap"
    write_mcap(src, chunk=256)
    data = src.read_bytes()
    op, a, b = next(r for r in _records(data) if r[0] == 0x06)  # the first chunk
    dup = tmp_path / "dup.mcap"
    dup.write_bytes(data[:b] + data[a:b] + data[b:])
    info = info_from_mcap(dup)
    assert not info.damaged and info.count_mismatches
    topic, got, want = info.count_mismatches[0]
    assert got > want
    res = runner.invoke(app, ["inspect", str(dup)])
    assert (
        f"Counts:        {topic}: {got} messages read, the summary announces {want}" in res.stdout
    )
    # a bit flipped inside a chunk of a complete file: damaged, not truncated
    bad = bytearray(data)
    bad[a + 60] ^= 0xFF
    (tmp_path / "bad.mcap").write_bytes(bytes(bad))
    res = runner.invoke(app, ["inspect", str(tmp_path / "bad.mcap"), "--json", "--verify"])
    doc = json.loads(res.stdout)
    assert doc["damaged"] is True and doc["truncated"] is False and doc["source"] == "messages"
    res = runner.invoke(app, ["inspect", str(tmp_path / "bad.mcap"), "--verify"])
    assert "Damaged:" in res.stdout and "Truncated" not in res.stdout
    # the intact summary answers without --verify, and says where its counts come from
    res = runner.invoke(app, ["inspect", str(tmp_path / "bad.mcap")])
    assert "Damaged:" not in res.stdout and "Read from:     the summary section" in res.stdout


def _logs() -> list[Path]:
    return sorted(DATASETS.glob("*/*/*.mcap"))[::7]


@pytest.mark.parametrize("log", _logs(), ids=lambda p: f"{p.parent.parent.name}-{p.stem}")
def test_the_summary_answers_as_the_full_pass_does(log: Path) -> None:
    fast = info_from_mcap_summary(log)
    assert fast is not None and fast.source == "summary"
    full = info_from_mcap(log).to_dict()
    assert fast.to_dict() == full | {"source": "summary"}


@pytest.mark.parametrize("chunk", [256, 1 << 20], ids=["many-chunks", "one-chunk"])
def test_per_topic_spans_from_the_message_indexes(tmp_path: Path, chunk: int) -> None:
    p = tmp_path / "a.mcap"
    write_mcap(p, chunk=chunk)
    fast = info_from_mcap_summary(p)
    assert fast is not None
    assert fast.to_dict() == info_from_mcap(p).to_dict() | {"source": "summary"}
    by = {t.topic: t for t in fast.topics}
    assert by["/slow"].end_ns - by["/slow"].start_ns == 1_000_000_000 and by["/silent"].count == 0


def test_a_truncated_file_is_read_message_by_message(tmp_path: Path) -> None:
    p = tmp_path / "a.mcap"
    write_mcap(p)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(p.read_bytes()[:-200])
    assert info_from_mcap_summary(cut) is None


def test_inspect_a_csv_honours_the_configs_time_column(tmp_path: Path, runner: CliRunner) -> None:
    csv = tmp_path / "log.csv"
    csv.write_text("stamp_ms,front\n" + "".join(f"{i * 100},{3.0}\n" for i in range(51)))
    # the only column that increases is time, in ms by its rows' period (100)
    res = runner.invoke(app, ["inspect", str(csv)])
    assert res.exit_code == 0 and "Duration:      5.000 s" in res.stdout, res.stdout
    csv.write_text("a,b\n" + "".join(f"{i},{i}\n" for i in range(5)))
    res = runner.invoke(app, ["inspect", str(csv)])
    assert res.exit_code == 0 and "Time:          which column is time? a, b" in res.stdout
    csv.write_text("stamp_ms,front\n" + "".join(f"{i * 100},{3.0}\n" for i in range(51)))
    cfg = tmp_path / "c.toml"
    cfg.write_text(
        'task = "reactive"\n[sensor]\nkind = "table"\ncolumns = ["front"]\nheadings_deg = [0.0]\n'
        '[actions]\nvocabulary = ["a", "b"]\n[ingest.csv]\ntime = "stamp_ms"\ntime_unit = "ms"\n'
        "[extract.sectors.front]\nheading_deg = [-1.0, 1.0]\n"
    )
    res = runner.invoke(app, ["inspect", str(csv), "--config", str(cfg), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["duration_s"] == pytest.approx(5.0) and doc["messages"] == 51
