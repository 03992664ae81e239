from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lfdpipe.errors import ArtefactError
from lfdpipe.io.artefacts import list_models, load_model, parse_ref, save_model


def test_roundtrip_versions_and_dedup(tmp_path: Path) -> None:
    arrays = {"w": np.arange(3.0), "m": np.eye(2)}
    v1, d1, new1 = save_model(tmp_path, "m", arrays, {"kind": "test"}, "fp-a")
    v1b, _, new1b = save_model(tmp_path, "m", arrays, {"kind": "test"}, "fp-a")
    v2, _, new2 = save_model(tmp_path, "m", {"w": np.zeros(1)}, {"kind": "test"}, "fp-b")
    assert (v1, new1, v1b, new1b, v2, new2) == (1, True, 1, False, 2, True)
    got, meta = load_model(tmp_path, "m", 1)
    assert np.array_equal(got["w"], arrays["w"]) and np.array_equal(got["m"], arrays["m"])
    assert meta["kind"] == "test" and meta["version"] == 1
    assert load_model(tmp_path, "m")[1]["version"] == 2  # newest by default
    assert [r["version"] for r in list_models(tmp_path)] == [1, 2]
    assert d1.name == "v0001"


def test_tampered_and_future_artefacts_are_refused(tmp_path: Path) -> None:
    _, folder, _ = save_model(tmp_path, "m", {"w": np.arange(4.0)}, {"kind": "t"}, "fp")
    npz = folder / "model.npz"
    data = bytearray(npz.read_bytes())
    data[-10] ^= 0xFF
    npz.write_bytes(bytes(data))
    with pytest.raises(ArtefactError, match="does not match model.json .* refused"):
        load_model(tmp_path, "m", 1)
    _, folder2, _ = save_model(tmp_path, "m", {"w": np.arange(2.0)}, {"kind": "t"}, "fp2")
    doc = json.loads((folder2 / "model.json").read_text())
    doc["schema_version"] = 99
    (folder2 / "model.json").write_text(json.dumps(doc))
    with pytest.raises(ArtefactError, match="schema version 99, this lfdpipe reads up to 2"):
        load_model(tmp_path, "m", 2)


def test_no_pickle_and_refs(tmp_path: Path) -> None:
    with pytest.raises(ArtefactError, match="dtype object"):
        save_model(tmp_path, "m", {"bad": np.array([{"a": 1}], dtype=object)}, {}, "x")
    assert parse_ref("tunnel-gmm@3") == ("tunnel-gmm", 3)
    assert parse_ref("tunnel-gmm@v0003") == ("tunnel-gmm", 3)
    assert parse_ref("tunnel-gmm") == ("tunnel-gmm", None)
    with pytest.raises(ArtefactError, match="version must be a number"):
        parse_ref("x@latest")
    with pytest.raises(ArtefactError, match="no such model"):
        load_model(tmp_path, "nothing")
