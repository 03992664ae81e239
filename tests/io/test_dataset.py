"""The ingested signals of a run as one partitioned dataset per signal (pyarrow.dataset)."""

from __future__ import annotations

import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from lfdpipe.errors import InputError
from lfdpipe.io.dataset import signal_dataset, signals_of


def test_one_signal_of_every_episode_reads_as_one_dataset(tunnel_run):
    assert {"sonar", "cmd_vel", "pose"} <= set(signals_of(tunnel_run))
    data = signal_dataset(tunnel_run, "sonar")
    files = sorted((tunnel_run / "01_ingest").glob("*/sonar.parquet"))
    assert data.count_rows() == sum(pq.read_metadata(f).num_rows for f in files)
    one = files[3]
    eid = one.parent.name
    got = data.to_table(columns=["t_ns", "range_m"], filter=pc.field("episode_id") == eid)
    want = pq.read_table(one, columns=["t_ns", "range_m"])
    assert got.schema.names == ["t_ns", "range_m"]
    assert got.num_rows == want.num_rows > 0
    assert got.to_pandas().equals(want.to_pandas())  # NaN where a transducer heard nothing
    ids = data.to_table(columns=["episode_id"]).column("episode_id").unique().to_pylist()
    assert sorted(ids) == [f.parent.name for f in files]
    assert data.schema.metadata is None  # no one episode's source speaks for the rest


def test_a_signal_no_episode_has_is_named(tunnel_run):
    with pytest.raises(InputError, match=r"no episode has signal 'scan' \(signals: annotation"):
        signal_dataset(tunnel_run, "scan")
