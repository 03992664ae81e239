"""LeRobot v3 datasets: written from a segmented run, read as one more input format.

The layout is LeRobot's ``codebase_version`` v3.0 (``lerobot.datasets``), without
videos::

    meta/info.json                       fps, features (dtype, shape, names), paths
    meta/tasks.parquet                   task text (the index) -> task_index
    meta/stats.json                      min, max, mean, std, count, q01..q99 per feature
    meta/episodes/chunk-000/file-000.parquet   one row per episode: length, data file,
                                         dataset_from_index/to_index, stats/<feature>/...
    data/chunk-000/file-000.parquet      one row per frame: observation.state, action,
                                         [observation.environment_state], timestamp,
                                         frame_index, episode_index, index, task_index

Vectors are ``fixed_size_list<float32>`` columns, as ``datasets`` writes them. An episode
never spans two data files; a file is closed past ``data_files_size_in_mb`` and a chunk
holds ``chunks_size`` files. Each frame's task is its sub-task or action label, so a
policy trainer can condition on it.

Reading (:func:`read_episode`) flattens every numeric feature into columns
``<feature>.<name>`` (``observation.state.x``; ``<feature>.<i>`` without names, the bare
key for a scalar), with ``timestamp``, ``frame_index`` and ``task`` (the text), so
``[ingest.csv]`` maps them to signals as it maps a table's columns. Only the episode
asked for is read from its data file. Timestamps within LeRobot's sync tolerance of
``frame_index / fps`` are read as exactly that (float32 seconds lose microseconds).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from lfdpipe.errors import InputError

__all__ = [
    "CODEBASE_VERSION",
    "POSE",
    "LeRobotFeatures",
    "export_dataset",
    "is_dataset",
    "dataset_episodes",
    "read_episode",
    "flat_columns",
    "dataset_info",
]

CODEBASE_VERSION = "v3.0"
#: A pose's columns in lfdpipe's tables (quaternion wxyz).
POSE = ("x", "y", "z", "qw", "qx", "qy", "qz")
CHUNKS_SIZE = 1000
DATA_FILE_SIZE_MB = 100
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
#: The per-frame index columns every LeRobot dataset has.
INDEX_FEATURES = {
    "timestamp": "float32",
    "frame_index": "int64",
    "episode_index": "int64",
    "index": "int64",
    "task_index": "int64",
}
#: A timestamp this close to frame_index / fps is on the dataset's clock (LeRobot's value).
SYNC_TOLERANCE_S = 1e-4
_QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
_NUMERIC = ("float16", "float32", "float64", "int8", "int16", "int32", "int64", "bool")


@dataclass(frozen=True)
class LeRobotFeatures:
    """What a task exports: the columns of its segmented table behind each feature.

    Attributes
    ----------
    robot_type : str
        ``info.json``'s robot type.
    state : tuple of str
        Columns of ``observation.state`` (each element named after its column).
    action : tuple of str
        Columns of ``action``.
    environment : tuple of str
        Columns of ``observation.environment_state`` (task frames), or none.
    label : str
        The column whose text is each frame's task.
    """

    robot_type: str
    state: tuple[str, ...]
    action: tuple[str, ...]
    environment: tuple[str, ...] = ()
    label: str = "segment"

    def groups(self) -> dict[str, tuple[str, ...]]:
        """Return LeRobot feature key -> columns, the empty ones left out."""
        out = {"observation.state": self.state, "action": self.action}
        if self.environment:
            out["observation.environment_state"] = self.environment
        return out


def _stats(values: np.ndarray, integer: bool) -> dict[str, list[Any]]:
    """LeRobot's per-feature statistics of ``values`` (n_frames, dim)."""
    v = values.astype(np.float64)
    q = np.quantile(v, _QUANTILES, axis=0) if len(v) else np.full((5, v.shape[1]), np.nan)
    lo, hi = v.min(axis=0), v.max(axis=0)
    out: dict[str, list[Any]] = {
        "min": (lo.astype(np.int64) if integer else lo).tolist(),
        "max": (hi.astype(np.int64) if integer else hi).tolist(),
        "mean": v.mean(axis=0).tolist(),
        "std": v.std(axis=0).tolist(),
        "count": [len(v)],
    }
    for name, row in zip(("q01", "q10", "q50", "q90", "q99"), q, strict=True):
        out[name] = row.tolist()
    return out


def _feature_info(groups: dict[str, tuple[str, ...]]) -> dict[str, Any]:
    info: dict[str, Any] = {
        key: {"dtype": "float32", "shape": [len(cols)], "names": list(cols)}
        for key, cols in groups.items()
    }
    for key, dtype in INDEX_FEATURES.items():
        info[key] = {"dtype": dtype, "shape": [1], "names": None}
    return info


def _hf_features(info: dict[str, Any]) -> str:
    """Return the ``huggingface`` schema metadata ``datasets`` writes for these features."""
    feats: dict[str, Any] = {}
    for key, f in info.items():
        value = {"dtype": f["dtype"], "_type": "Value"}
        feats[key] = (
            value if key in INDEX_FEATURES else
            {"feature": value, "length": f["shape"][0], "_type": "List"}
        )  # fmt: skip
    return json.dumps({"info": {"features": feats}})


def _vector(values: np.ndarray) -> pa.FixedSizeListArray:
    flat = pa.array(np.ascontiguousarray(values, dtype=np.float32).ravel())
    return pa.FixedSizeListArray.from_arrays(flat, values.shape[1])


def export_dataset(
    table: pd.DataFrame,
    spec: LeRobotFeatures,
    fps: int,
    out: Path,
    file_size_mb: float = DATA_FILE_SIZE_MB,
    provenance: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Write ``table`` (one row per frame) as a LeRobot v3 dataset.

    ``table`` has ``episode_index``, ``frame_index``, ``timestamp``, the columns ``spec``
    names and its label column; its episodes are written in ``episode_index`` order.
    ``provenance`` (what the frames came from) is written to ``meta/lfdpipe.json``, a file
    LeRobot ignores. The dataset is built in a temporary folder beside ``out`` and
    renamed, so ``out`` appears whole or not at all.

    Returns
    -------
    dict
        ``info.json``'s content.

    Raises
    ------
    InputError
        When ``out`` exists, a column is missing, not numeric or not finite.
    """
    if out.exists():
        raise InputError(f"{out}: exists (an export is never overwritten; choose another --out)")
    groups = spec.groups()
    wanted = [c for cols in groups.values() for c in cols] + [spec.label]
    missing = [c for c in wanted if c not in table.columns]
    if missing:
        raise InputError(f"export: the segmented table has no column {missing[0]!r}")
    if not table["episode_index"].is_monotonic_increasing:
        table = table.sort_values("episode_index", kind="stable", ignore_index=True)
    labels = table[spec.label].fillna("").astype(str).to_numpy()
    tasks = list(dict.fromkeys(labels))  # first appearance order
    lookup = {t: i for i, t in enumerate(tasks)}
    task_index = np.array([lookup[t] for t in labels], dtype=np.int64)
    arrays = _arrays(table, groups)
    info_features = _feature_info(groups)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        frame_cols, spans = _frame_columns(table, task_index)
        ep_rows = _write_data(tmp, arrays, frame_cols, spans, info_features, file_size_mb)
        for row, span in zip(ep_rows, spans, strict=True):
            row["tasks"] = list(dict.fromkeys(labels[span]))
            row |= _stat_columns(arrays, frame_cols, span, info_features)
            row["meta/episodes/chunk_index"] = 0
            row["meta/episodes/file_index"] = 0
        ep_path = tmp / EPISODES_PATH.format(chunk_index=0, file_index=0)
        ep_path.parent.mkdir(parents=True)
        pq.write_table(pa.Table.from_pylist(ep_rows), ep_path, compression="snappy")
        stats = {
            key: _stats(values, info_features[key]["dtype"] == "int64")
            for key, values in _all_values(arrays, frame_cols, slice(None)).items()
        }
        (tmp / "meta" / "stats.json").write_text(json.dumps(stats, indent=4))
        pd.DataFrame({"task_index": np.arange(len(tasks), dtype=np.int64)}, index=tasks).to_parquet(
            tmp / "meta" / "tasks.parquet"
        )
        info = _info_json(spec, fps, len(spans), len(table), len(tasks), file_size_mb)
        info["features"] = info_features
        (tmp / "meta" / "info.json").write_text(json.dumps(info, indent=4))
        if provenance is not None:
            (tmp / "meta" / "lfdpipe.json").write_text(json.dumps(provenance, indent=2))
        (tmp / "README.md").write_text(_card(info, tasks))
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return info


def _arrays(table: pd.DataFrame, groups: dict[str, tuple[str, ...]]) -> dict[str, np.ndarray]:
    """Return each feature's columns as a float array; refuse text and non-finite values."""
    arrays = {}
    for key, cols in groups.items():
        try:
            arrays[key] = table[list(cols)].to_numpy(dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(f"export: {key}: columns {list(cols)} are not all numeric") from None
        bad = np.argwhere(~np.isfinite(arrays[key]))
        if bad.size:  # a trainer would learn NaN: refuse, naming the first
            i, j = (int(v) for v in bad[0])
            raise InputError(
                f"export: {key} column {cols[j]!r}: {len(bad)} non-finite values (first at "
                f"episode_index {table['episode_index'].iloc[i]}, frame_index "
                f"{table['frame_index'].iloc[i]}: {arrays[key][i, j]})"
            )
    return arrays


def _stat_columns(
    arrays: dict[str, np.ndarray], frame_cols: dict[str, np.ndarray], span: slice,
    info_features: dict[str, Any],
) -> dict[str, list[Any]]:  # fmt: skip
    """Return one episode's ``stats/<feature>/<stat>`` columns."""
    out = {}
    for key, values in _all_values(arrays, frame_cols, span).items():
        integer = info_features[key]["dtype"] == "int64"
        for stat, v in _stats(values, integer).items():
            out[f"stats/{key}/{stat}"] = v
    return out


def _info_json(
    spec: LeRobotFeatures, fps: int, episodes: int, frames: int, tasks: int, file_mb: float
) -> dict[str, Any]:
    """Return ``info.json`` up to its features (which follow, in LeRobot's key order)."""
    return {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": spec.robot_type,
        "total_episodes": episodes,
        "total_frames": frames,
        "total_tasks": tasks,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": file_mb,
        "video_files_size_in_mb": 200,
        "fps": fps,
        "splits": {"train": f"0:{episodes}"},
        "data_path": DATA_PATH,
        "video_path": None,
    }


def _card(info: dict[str, Any], tasks: list[str]) -> str:
    """Return the dataset's README: what each feature holds, the tasks, how to load it."""
    rows = [
        f"| `{key}` | {f['dtype']} | {f['shape'][0]} | "
        + (", ".join(f"`{n}`" for n in f["names"]) if f["names"] else "-")
        + " |"
        for key, f in info["features"].items()
    ]
    return "\n".join([
        "# LeRobot dataset written by lfdpipe",
        "",
        f"LeRobot {info['codebase_version']}: {info['total_episodes']} episodes, "
        f"{info['total_frames']} frames at {info['fps']} fps, robot `{info['robot_type']}`. "
        "Written by `lfd export lerobot` from a run's segmented demonstrations "
        "(`meta/lfdpipe.json` names the table and its sha256); each frame's task is its "
        "sub-task or action label. Quaternions are wxyz.",
        "",
        "| feature | dtype | size | names |",
        "|---|---|---|---|",
        *rows,
        "",
        "Tasks: " + ", ".join(f"`{t}`" for t in tasks) + ".",
        "",
        "```python",
        "from lerobot.datasets.lerobot_dataset import LeRobotDataset",
        'ds = LeRobotDataset("local/dataset", root="path/to/this/folder")',
        "```",
        "",
    ])  # fmt: skip


def _frame_columns(
    table: pd.DataFrame, task_index: np.ndarray
) -> tuple[dict[str, np.ndarray], list[slice]]:
    """Return the index columns (episodes renumbered 0..n-1) and each episode's rows.

    ``table`` is sorted by ``episode_index``: an episode is one run of rows.
    """
    old = table["episode_index"].to_numpy()
    _, starts, new = np.unique(old, return_index=True, return_inverse=True)
    ends = np.r_[starts[1:], len(old)]
    cols = {
        "timestamp": table["timestamp"].to_numpy(dtype=np.float64),
        "frame_index": table["frame_index"].to_numpy(dtype=np.int64),
        "episode_index": new.astype(np.int64),
        "index": np.arange(len(table), dtype=np.int64),
        "task_index": task_index.astype(np.int64),
    }
    return cols, [slice(int(a), int(b)) for a, b in zip(starts, ends, strict=True)]


def _all_values(
    arrays: dict[str, np.ndarray], frame_cols: dict[str, np.ndarray], sel: slice
) -> dict[str, np.ndarray]:
    """Return every feature's rows ``sel`` (row-major: the statistics' summation order)."""
    out = {key: np.ascontiguousarray(v[sel]) for key, v in arrays.items()}
    for key, v in frame_cols.items():
        out[key] = (v.astype(np.float32) if key == "timestamp" else v)[sel][:, None]
    return out


def _write_data(
    root: Path,
    arrays: dict[str, np.ndarray],
    frame_cols: dict[str, np.ndarray],
    spans: list[slice],
    info_features: dict[str, Any],
    file_size_mb: float,
) -> list[dict[str, Any]]:
    """Write the frames, whole episodes per file; return each episode's meta row start."""
    width = sum(v.shape[1] for v in arrays.values())
    row_bytes = 4 * width + 4 + 8 * 4
    limit = file_size_mb * 1024 * 1024
    meta = {b"huggingface": _hf_features(info_features).encode()}
    rows: list[dict[str, Any]] = []
    chunk = file = 0
    size = 0.0
    writer: pq.ParquetWriter | None = None
    try:
        for i, span in enumerate(spans):
            n = span.stop - span.start
            if writer is not None and size + row_bytes * n > limit:
                writer.close()
                writer, size = None, 0.0
                file += 1
                if file >= CHUNKS_SIZE:
                    chunk, file = chunk + 1, 0
            cols: dict[str, pa.Array] = {k: _vector(v[span]) for k, v in arrays.items()}
            cols["timestamp"] = pa.array(frame_cols["timestamp"][span].astype(np.float32))
            for key in ("frame_index", "episode_index", "index", "task_index"):
                cols[key] = pa.array(frame_cols[key][span])
            batch = pa.table(cols).replace_schema_metadata(meta)
            if writer is None:
                path = root / DATA_PATH.format(chunk_index=chunk, file_index=file)
                path.parent.mkdir(parents=True, exist_ok=True)
                writer = pq.ParquetWriter(path, batch.schema, compression="snappy")
            writer.write_table(batch)
            size += row_bytes * n
            rows.append({
                "episode_index": i,
                "tasks": [],
                "length": n,
                "data/chunk_index": chunk,
                "data/file_index": file,
                "dataset_from_index": span.start,
                "dataset_to_index": span.stop,
            })  # fmt: skip
    finally:
        if writer is not None:
            writer.close()
    return rows


# reading ---------------------------------------------------------------------------
def is_dataset(path: Path) -> bool:
    """Whether ``path`` is a LeRobot dataset folder (``meta/info.json``)."""
    return path.is_dir() and (path / "meta" / "info.json").is_file()


def dataset_info(path: Path) -> dict[str, Any]:
    """Return the dataset's ``meta/info.json``, checked: version v3, fps, features, paths.

    Raises
    ------
    InputError
        Naming the file, for another version or a missing key.
    """
    f = path / "meta" / "info.json"
    try:
        info = json.loads(f.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"{f}: not a LeRobot info.json ({exc})") from None
    version = str(info.get("codebase_version", "?"))
    if not version.startswith("v3"):
        raise InputError(
            f"{f}: LeRobot dataset version {version}, expected {CODEBASE_VERSION} (convert it "
            "with lerobot's convert_dataset_v21_to_v30)"
        )
    for key in ("fps", "features", "data_path"):
        if key not in info:
            raise InputError(f"{f}: no {key!r} (expected a LeRobot v3 info.json)")
    return dict(info)


def _episodes_table(path: Path, episode: int | None = None) -> pa.Table:
    """Return the episodes' metadata (index, data file, length); one episode's, given one."""
    files = sorted((path / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    if not files:
        where = path / "meta" / "episodes"
        raise InputError(f"{where}: no episode metadata (chunk-*/file-*.parquet)")
    cols = ["episode_index", "data/chunk_index", "data/file_index", "length"]
    only = None if episode is None else [("episode_index", "=", episode)]
    try:
        return pa.concat_tables(pq.read_table(f, columns=cols, filters=only) for f in files)
    except (OSError, pa.ArrowException) as exc:
        raise InputError(f"{path / 'meta' / 'episodes'}: cannot read ({exc})") from None


def dataset_episodes(path: Path) -> list[int]:
    """Return the dataset's episode indices, in order.

    Raises
    ------
    InputError
        For a dataset of another version, or without episode metadata.
    """
    dataset_info(path)
    return sorted(int(e) for e in _episodes_table(path).column("episode_index").to_pylist())


def flat_columns(key: str, feature: dict[str, Any]) -> list[str]:
    """Return the columns a feature is read into ([] for images, videos, matrices)."""
    shape = feature.get("shape", [1])
    if feature.get("dtype") not in _NUMERIC or len(shape) != 1:
        return []
    if int(shape[0]) == 1 and not feature.get("names"):
        return [key]
    return _names(key, feature, int(shape[0]))


def _names(key: str, feature: dict[str, Any], dim: int) -> list[str]:
    names = feature.get("names")
    if isinstance(names, dict):  # older datasets: {"motors": [...]}
        names = next(iter(names.values()), None)
    if isinstance(names, list) and len(names) == dim and all(isinstance(n, str) for n in names):
        return [f"{key}.{n}" for n in names]
    return [f"{key}.{i}" for i in range(dim)]


def read_episode(path: Path, episode: int) -> pd.DataFrame:
    """Return one episode's frames, numeric features flattened into columns.

    Raises
    ------
    InputError
        Naming the file for a missing or unreadable data file, or an episode it lacks.
    """
    info = dataset_info(path)
    rows = _episodes_table(path, episode).to_pylist()  # only this episode's row
    row = rows[0] if rows else None
    if row is None:
        raise InputError(f"{path}: no episode_index {episode}")
    rel = str(info["data_path"]).format(
        chunk_index=row["data/chunk_index"], file_index=row["data/file_index"]
    )
    f = path / rel
    where = f"{f}: episode_index {episode}"
    features: dict[str, Any] = info["features"]
    names = {k: flat_columns(k, v) for k, v in features.items()}
    wanted = [k for k, n in names.items() if n]
    try:
        t = pq.read_table(f, columns=wanted, filters=[("episode_index", "=", episode)])
    except (OSError, pa.ArrowException) as exc:
        raise InputError(f"{where}: cannot read ({exc})") from None
    if t.num_rows == 0:
        raise InputError(f"{where}: no frames")
    cols: dict[str, Any] = {}
    for key in wanted:
        col = t.column(key).combine_chunks()
        if pa.types.is_fixed_size_list(col.type) or pa.types.is_list(col.type):
            dim = len(names[key])
            values = np.asarray(col.flatten().to_numpy(zero_copy_only=False)).reshape(-1, dim)
            for j, name in enumerate(names[key]):
                cols[name] = values[:, j]
        else:
            cols[key] = col.to_numpy(zero_copy_only=False)
    df = pd.DataFrame(cols)
    if "timestamp" in df:
        # float32 seconds are ~1 us off at 10 s: on the fps clock (LeRobot's own sync
        # tolerance, 1e-4 s) the exact frame time is frame_index / fps
        ts = df["timestamp"].to_numpy(dtype=np.float64)
        if "frame_index" in df:
            exact = df["frame_index"].to_numpy(dtype=np.float64) / float(info["fps"])
            if len(ts) and np.max(np.abs(ts - exact)) < SYNC_TOLERANCE_S:
                ts = exact
        df["timestamp"] = ts
    if "task_index" in df:
        tasks_file = path / "meta" / "tasks.parquet"
        try:
            tasks = pd.read_parquet(tasks_file)
        except (OSError, ValueError) as exc:
            raise InputError(f"{tasks_file}: cannot read ({exc})") from None
        by_index = pd.Series(tasks.index.astype(str), index=tasks["task_index"].to_numpy())
        unknown = set(df["task_index"]) - set(by_index.index)
        if unknown:
            raise InputError(f"{where}: task_index {min(unknown)} is not in {tasks_file}")
        df["task"] = by_index.loc[df["task_index"].to_numpy()].to_numpy()
    return df.sort_values("frame_index", kind="stable").reset_index(drop=True)
