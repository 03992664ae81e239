"""``lfd view``: a run as a Rerun recording (``view.rrd``), to scrub through in the viewer.

What a run folder holds, on one ``time`` timeline (seconds from each episode's or
scene's start):

- ``demos/<episode>/``: each demonstration's path (a static strip) and the tool or robot
  moving along it (``tool``), its feature columns as plots (``features/<column>``), its
  segment labels as a text log (``segment``), its task frames as transforms
  (``frames/<name>``, with axes), and for a ring of range transducers (a reactive
  ``pointcloud`` sensor with ``positions_m``) every scan's rays from the transducers to
  their echoes (``sonar``);
- ``reproduce/<run>/<scene>/`` (``<run>``: the mode, with its ablation): what the robot
  did (``path``, ``tool``), what the learned model commanded (``commanded``), the GMR
  covariance envelope (``envelope``: 2-sigma ellipsoids every ``ENVELOPE_EVERY_S``),
  the scene's task frames, and the safety events as a text log (``events``: collision
  stops as errors, deviation warnings as warnings).

Quaternions in lfdpipe are wxyz; Rerun takes xyzw. The recording is deterministic in
content; its bytes differ between writes (Rerun's row ids are time-based).
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lfdpipe.errors import InputError

__all__ = ["write_view", "ENVELOPE_EVERY_S"]

#: One envelope ellipsoid per this many seconds of a reproduction.
ENVELOPE_EVERY_S = 0.25
_INDEX = {"episode_index", "frame_index", "index", "t_ns", "timestamp"}
_LEVELS = {"collision_stop": "ERROR", "deviation_warning": "WARN"}


def _require_rerun() -> Any:
    try:
        import rerun as rr
    except ImportError:
        raise InputError(
            "lfd view needs rerun-sdk (pip install 'lfdpipe[viewer]'; "
            "in this repository: make setup-viewer)"
        ) from None
    return rr


def _manifest(run_dir: Path) -> dict[str, Any]:
    path = run_dir / "01_ingest" / "_manifest.json"
    try:
        return dict(json.loads(path.read_text()))
    except FileNotFoundError:
        raise InputError(f"{run_dir}: not a run folder (no 01_ingest/_manifest.json)") from None
    except ValueError as exc:
        raise InputError(f"{path}: not a manifest ({exc})") from None


def _read(path: Path) -> pd.DataFrame | None:
    return pd.read_parquet(path) if path.is_file() else None


def _position(df: pd.DataFrame, prefixes: tuple[str, ...]) -> np.ndarray | None:
    """Return (n, 3) positions from the first of ``prefixes`` whose x and y columns exist."""
    for p in prefixes:
        if f"{p}x" in df and f"{p}y" in df:
            z = df[f"{p}z"].to_numpy(float) if f"{p}z" in df else np.zeros(len(df))
            return np.column_stack([df[f"{p}x"].to_numpy(float), df[f"{p}y"].to_numpy(float), z])
    return None


def _xyzw(q_wxyz: np.ndarray) -> list[float]:
    w, x, y, z = (float(v) for v in q_wxyz)
    return [x, y, z, w]


def _frame_pose(values: list[float]) -> tuple[list[float], list[float]]:
    """Return a stored frame's translation and xyzw quaternion (xyz, xyz + yaw, or 7)."""
    v = [float(a) for a in values]
    if len(v) == 7:
        return v[:3], _xyzw(np.asarray(v[3:]))
    if len(v) == 4:
        return v[:3], [0.0, 0.0, float(np.sin(v[3] / 2)), float(np.cos(v[3] / 2))]
    return v[:3], [0.0, 0.0, 0.0, 1.0]


def _matrix_quaternion(R: np.ndarray) -> list[float]:
    """Return the xyzw quaternion of a rotation matrix (Shepperd's method)."""
    tr = float(np.trace(R))
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, s / 4]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 1e-12))
        q = [0.0, 0.0, 0.0, (R[k, j] - R[j, k]) / s]
        q[i] = s / 4
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
    return [float(a) for a in q]


def envelope(cov: np.ndarray, sigmas: float = 2.0) -> tuple[np.ndarray, list[list[float]]]:
    """Return half sizes (n, 3) and xyzw rotations of the ``sigmas`` ellipsoids of (n, 3, 3)."""
    values, vectors = np.linalg.eigh(cov)
    half = sigmas * np.sqrt(np.clip(values, 0.0, None))
    quats = []
    for V in vectors:
        if np.linalg.det(V) < 0:  # a rotation, not a reflection
            V = V.copy()
            V[:, 2] *= -1
        quats.append(_matrix_quaternion(V))
    return half, quats


def _covariances(df: pd.DataFrame) -> np.ndarray | None:
    cols = ("cov_xx", "cov_xy", "cov_xz", "cov_yy", "cov_yz", "cov_zz")
    if not all(c in df for c in cols):
        return None
    xx, xy, xz, yy, yz, zz = (df[c].to_numpy(float) for c in cols)
    cov = np.stack(
        [np.stack([xx, xy, xz], -1), np.stack([xy, yy, yz], -1), np.stack([xz, yz, zz], -1)], 1
    )
    return None if np.isnan(cov).all() else cov


class _View:
    """The recording being written, with the helpers every part shares."""

    def __init__(self, rr: Any, out: Path, run_id: str) -> None:
        self.rr = rr
        self.rec = rr.RecordingStream("lfdpipe", recording_id=run_id, send_properties=False)
        self.rec.save(str(out))
        self.entities: dict[str, int] = {}

    def _count(self, path: str, n: int) -> None:
        self.entities[path] = self.entities.get(path, 0) + n

    def static(self, path: str, archetype: Any, n: int = 1) -> None:
        self.rec.log(path, archetype, static=True)
        self._count(path, n)

    def columns(self, path: str, t: np.ndarray, columns: Any) -> None:
        index = self.rr.TimeColumn("time", duration=np.asarray(t, dtype=np.float64))
        self.rec.send_columns(path, indexes=[index], columns=columns)
        self._count(path, len(t))

    def scalars(self, path: str, t: np.ndarray, values: np.ndarray) -> None:
        ok = np.isfinite(values)
        if ok.any():
            self.columns(path, t[ok], self.rr.Scalars.columns(scalars=values[ok]))

    def moving(self, path: str, t: np.ndarray, xyz: np.ndarray, radius: float) -> None:
        """Log a strip of the whole path (static) and a point moving along it."""
        ok = np.isfinite(xyz).all(axis=1)
        if not ok.any():
            return
        rr = self.rr
        self.static(f"{path}/path", rr.LineStrips3D([xyz[ok]], radii=radius / 3))
        self.columns(
            f"{path}/tool",
            t[ok],
            rr.Points3D.columns(positions=xyz[ok], radii=[radius] * int(ok.sum())),
        )

    def frame(self, path: str, values: list[float], axis: float) -> None:
        rr = self.rr
        translation, q = _frame_pose(values)
        self.static(path, rr.Transform3D(translation=translation, quaternion=rr.Quaternion(xyzw=q)))
        self.static(path, rr.TransformAxes3D(axis_length=axis))

    def text(self, path: str, t: np.ndarray, texts: list[str], levels: list[str]) -> None:
        if texts:
            self.columns(path, t, self.rr.TextLog.columns(text=texts, level=levels))


def _groups(df: pd.DataFrame, keys: list[str]) -> Iterator[tuple[tuple[Any, ...], pd.DataFrame]]:
    for key, part in df.groupby(keys, sort=True):
        yield (key if isinstance(key, tuple) else (key,)), part


def _run_name(mode: Any, ablation: Any) -> str:
    """Name one driven run: its mode, with its ablation when the mode does not say it."""
    mode, ab = str(mode), "" if ablation is None or pd.isna(ablation) else str(ablation)
    return mode if not ab or mode.endswith(ab) else f"{mode}_{ab}"


def _with_run(df: pd.DataFrame) -> pd.DataFrame:
    ablation = df["ablation"] if "ablation" in df else pd.Series([None] * len(df), index=df.index)
    runs = [_run_name(m, a) for m, a in zip(df["mode"], ablation, strict=True)]
    return df.assign(run=runs)


def _demos(v: _View, run_dir: Path, manifest: dict[str, Any], scale: float) -> None:
    feats = _read(run_dir / "03_segment" / "features.parquet")
    if feats is None:
        feats = _read(run_dir / "02_extract" / "features.parquet")
    if feats is None:
        return
    eps = _read(run_dir / "01_ingest" / "episodes.parquet")
    ids = dict(zip(eps["episode_index"], eps["episode_id"], strict=True)) if eps is not None else {}
    frames = _read(run_dir / "02_extract" / "frames.parquet")
    sensor = manifest.get("config", {}).get("sensor") or {}
    # a ring of transducers at their places on the body (a mobile robot's sonar)
    ring = sensor.get("positions_m") if sensor.get("kind") == "pointcloud" else None
    for (e,), part in _groups(feats, ["episode_index"]):
        eid = str(ids.get(e, f"episode_{int(e):06d}"))
        base = f"demos/{eid}"
        t = part["timestamp"].to_numpy(float)
        xyz = _position(part, ("", "odom_"))
        if xyz is not None:
            v.moving(base, t, xyz, 0.01 * scale)
        for col in part.columns:
            if col in _INDEX or "." in col or col in ("x", "y", "z", "odom_x", "odom_y"):
                continue
            if part[col].dtype.kind in "fi":
                v.scalars(f"{base}/features/{col}", t, part[col].to_numpy(float))
        if "segment" in part:
            labels = part["segment"].astype(str).to_numpy()
            change = np.r_[True, labels[1:] != labels[:-1]]
            v.text(f"{base}/segment", t[change], list(labels[change]), ["INFO"] * int(change.sum()))
        if frames is not None:
            for _, row in frames[frames["episode_index"] == e].iterrows():
                if row["frame"] == "world":
                    continue
                pose = [row[a] for a in ("x", "y", "z", "qw", "qx", "qy", "qz")]
                v.frame(f"{base}/frames/{row['frame']}", pose, 0.1 * scale)
        if ring:
            signal = str(sensor.get("signal", "sonar"))
            t0 = float(part["t_ns"].iloc[0])
            _sonar(v, run_dir / "01_ingest" / eid, base, signal, ring, t0)


def _yaw(df: pd.DataFrame) -> np.ndarray:
    w, x, y, z = (df[f"pose.orientation.{a}"].to_numpy(float) for a in "wxyz")
    yaw: np.ndarray = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return yaw


def _sonar(
    v: _View, ep_dir: Path, base: str, signal: str, ring: list[list[float]], t0_ns: float
) -> None:
    """Every scan's rays, transducer to echo, in the world (the odometry pose at the scan).

    ``ring``: each transducer's [x, y] on the body (m), in the order of ``sensor_index``.
    """
    sonar, pose = _read(ep_dir / f"{signal}.parquet"), _read(ep_dir / "pose.parquet")
    if sonar is None or pose is None or pose.empty:
        return
    sonar = sonar[sonar["valid"]]
    if sonar.empty:
        return
    tp = pose["t_ns"].to_numpy(float)
    t = sonar["t_ns"].to_numpy(float)
    px = np.interp(t, tp, pose["pose.position.x"].to_numpy(float))
    py = np.interp(t, tp, pose["pose.position.y"].to_numpy(float))
    yaw = np.interp(t, tp, np.unwrap(_yaw(pose)))
    k = sonar["sensor_index"].to_numpy(int)
    at = np.asarray(ring, dtype=float)
    sx, sy = at[k, 0], at[k, 1]
    ex, ey = sonar["x_m"].to_numpy(float), sonar["y_m"].to_numpy(float)
    c, s = np.cos(yaw), np.sin(yaw)

    def world(ax: np.ndarray, ay: np.ndarray) -> np.ndarray:
        return np.column_stack([px + c * ax - s * ay, py + s * ax + c * ay, np.zeros(len(ax))])

    a, b = world(sx, sy), world(ex, ey)
    strips = np.stack([a, b], axis=1)
    scans, counts = np.unique(t, return_counts=True)
    cols = v.rr.LineStrips3D.columns(strips=list(strips)).partition(lengths=counts)
    v.columns(f"{base}/sonar", (scans - t0_ns) / 1e9, cols)


def _reproductions(v: _View, run_dir: Path, scale: float) -> None:
    roll = _read(run_dir / "05_reproduce" / "rollouts.parquet")
    if roll is None:
        return
    metrics_path = run_dir / "05_reproduce" / "metrics.json"
    metrics = json.loads(metrics_path.read_text()) if metrics_path.is_file() else {}
    frames = {
        (_run_name(s["mode"], s.get("ablation")), s["name"]): s.get("frames")
        for s in metrics.get("scenarios", [])
    }
    for (mode, scene), part in _groups(_with_run(roll), ["run", "scenario"]):
        base = f"reproduce/{mode}/{scene}"
        t = part["t_s"].to_numpy(float)
        xyz = _position(part, ("exe_", ""))
        if xyz is not None:
            v.moving(base, t, xyz, 0.01 * scale)
        cmd = _position(part, ("cmd_", "g"))
        if cmd is not None and np.isfinite(cmd).all(axis=1).any():
            ok = np.isfinite(cmd).all(axis=1)
            v.static(f"{base}/commanded", v.rr.LineStrips3D([cmd[ok]], radii=0.002 * scale))
        cov = _covariances(part)
        if cov is not None and cmd is not None:
            _envelope(v, f"{base}/envelope", t, cmd, cov)
        if "mahalanobis" in part:
            v.scalars(f"{base}/mahalanobis", t, part["mahalanobis"].to_numpy(float))
        for name, pose in (frames.get((mode, scene)) or {}).items():
            v.frame(f"{base}/frames/{name}", pose, 0.1 * scale)
    _events(v, run_dir)


def _envelope(v: _View, path: str, t: np.ndarray, centre: np.ndarray, cov: np.ndarray) -> None:
    ok = np.isfinite(cov).all(axis=(1, 2)) & np.isfinite(centre).all(axis=1)
    if not ok.any():
        return
    dt = float(np.median(np.diff(t))) if len(t) > 1 else ENVELOPE_EVERY_S
    step = max(1, round(ENVELOPE_EVERY_S / max(dt, 1e-9)))
    idx = np.flatnonzero(ok)[::step]
    half, quats = envelope(cov[idx])
    rr = v.rr
    v.static(
        path,
        rr.Ellipsoids3D(
            centers=centre[idx],
            half_sizes=half,
            quaternions=[rr.Quaternion(xyzw=q) for q in quats],
        ),  # fmt: skip
        n=len(idx),
    )


def _events(v: _View, run_dir: Path) -> None:
    events = _read(run_dir / "05_reproduce" / "events.parquet")
    if events is None or events.empty:
        return
    for (mode, scene), part in _groups(_with_run(events), ["run", "scenario"]):
        kinds = part["kind"].astype(str).tolist()
        notes = part["note"].fillna("").astype(str).tolist()
        subs = part["subtask"].fillna("").astype(str).tolist()
        texts = [
            f"{k}" + (f" ({s})" if s else "") + (f": {n}" if n else "")
            for k, s, n in zip(kinds, subs, notes, strict=True)
        ]
        levels = [_LEVELS.get(k, "INFO") for k in kinds]
        v.text(f"reproduce/{mode}/{scene}/events", part["t_s"].to_numpy(float), texts, levels)


def write_view(run_dir: Path, out: Path) -> dict[str, Any]:
    """Write the run's Rerun recording to ``out`` (atomically); return what it holds.

    Returns
    -------
    dict
        ``task``, ``out`` and ``entities`` (entity path -> rows logged).

    Raises
    ------
    InputError
        When ``run_dir`` is not a run folder, or rerun-sdk is missing.
    """
    rr = _require_rerun()
    manifest = _manifest(run_dir)
    task = str(manifest.get("config", {}).get("task", "?"))
    scale = 10.0 if task in ("tunnel", "reactive") else 1.0  # metres of tunnel vs of a bath
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{out.name}.", dir=out.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        v = _View(rr, tmp, f"lfdpipe-{run_dir.name}")
        v.static("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP)
        _demos(v, run_dir, manifest, scale)
        _reproductions(v, run_dir, scale)
        v.rec.flush()
        v.rec.disconnect()
        tmp.chmod(0o644)
        os.replace(tmp, out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return {"task": task, "out": str(out), "entities": v.entities}
