"""The report as one document of blocks, rendered to Markdown and to a self-contained HTML.

Every task's report has the same parts after its headline table and figures: a table of
every scene run (success, time, events, tracking error, the failure's first deviation,
the scene's parameters), the safety events, the task's own tables, and a provenance
block (lfdpipe version and commit, dependency versions, the config as resolved, the
sha256 of every input). Every cell is formatted from a number this run measured.
"""

from __future__ import annotations

import base64
import html
import json
import re
import subprocess
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import pandas as pd

from lfdpipe import __version__
from lfdpipe.report.metrics import Correction, RoundsDoc
from lfdpipe.report.scenarios import GroupCounts, first_deviation

__all__ = [
    "Table", "Document", "scene_table", "event_table", "confusion_table", "provenance", "of",
    "plural", "table_markdown",
]  # fmt: skip

#: packages whose versions decide the numbers (the provenance block lists them)
_PACKAGES = ("numpy", "scipy", "scikit-learn", "pandas", "pyarrow", "pybullet", "mcap")


@dataclass
class Table:
    """A titled table: header, rows of strings, and a line under it."""

    title: str
    header: tuple[str, ...]
    rows: Sequence[tuple[str, ...]]
    note: str = ""


@dataclass
class Document:
    """A report: headline rows, figures, further tables and the provenance block."""

    title: str
    model: str
    headline: list[tuple[str, str, str, str]]
    figures: list[tuple[str, str]]
    tables: list[Table] = field(default_factory=list)
    provenance: list[tuple[str, str]] = field(default_factory=list)
    config: dict[str, Any] = field(default_factory=dict)
    inputs: list[tuple[str, str]] = field(default_factory=list)

    def markdown(self) -> str:
        """GitHub-flavoured Markdown, figures linked from ``figures/``."""
        md = _md_cell
        lines = [f"# {self.title}", "", f"Model: `{self.model}`.", ""]
        lines += ["| quantity | ours | seed document | comment |", "|---|---|---|---|"]
        lines += ["| " + " | ".join(md(c) for c in r) + " |" for r in self.headline]
        lines.append("")
        for name, caption in self.figures:
            lines += [f"![{md(_alt(caption))}](figures/{name})", "", caption, ""]
        for t in self.tables:
            lines += table_markdown(t)
        lines += ["## Provenance", ""]
        lines += [f"- {k}: {v}" for k, v in self.provenance]
        lines += ["", "Inputs (sha256):", ""]
        lines += [f"- `{p}` `{h}`" for p, h in self.inputs]
        lines += ["", "<details><summary>Config as resolved</summary>", "", "```json"]
        lines += [json.dumps(self.config, indent=2, sort_keys=True, default=str), "```"]
        lines += ["", "</details>"]
        return "\n".join(lines) + "\n"

    def html(self, figdir: Path) -> str:
        """One HTML file, figures embedded as data URIs (no external resource)."""
        e = html.escape
        parts = [
            "<!doctype html><html lang='en'><head><meta charset='utf-8'>",
            f"<title>{e(self.title)}</title>",
            "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto;}"
            "table{border-collapse:collapse;margin-bottom:1em}"
            "td,th{border:1px solid #ccc;padding:4px 8px}img{max-width:100%}"
            "figcaption{color:#444;margin-bottom:2em}pre{background:#f6f6f6;padding:1em;"
            "overflow:auto}</style></head><body>",
            f"<h1>{e(self.title)}</h1>",
            f"<p>Model: <code>{e(self.model)}</code></p>",
            _html_table(("quantity", "ours", "seed document", "comment"), self.headline),
        ]
        for name, caption in self.figures:
            data = base64.b64encode((figdir / name).read_bytes()).decode()
            parts.append(
                f"<figure><img alt='{e(_alt(caption))}' src='data:image/png;base64,{data}'>"
                f"<figcaption>{e(caption)}</figcaption></figure>"
            )
        for t in self.tables:
            parts.append(f"<h2>{e(t.title)}</h2>")
            if t.rows:
                parts.append(_html_table(t.header, t.rows))
            if t.note:
                parts.append(f"<p>{e(t.note)}</p>")
        parts.append("<h2>Provenance</h2><ul>")
        parts += [f"<li>{e(k)}: {e(v)}</li>" for k, v in self.provenance]
        parts.append("</ul><p>Inputs (sha256):</p><ul>")
        parts += [f"<li><code>{e(p)}</code> <code>{e(h)}</code></li>" for p, h in self.inputs]
        parts.append("</ul><details><summary>Config as resolved</summary><pre>")
        parts.append(e(json.dumps(self.config, indent=2, sort_keys=True, default=str)))
        parts.append("</pre></details></body></html>")
        return "\n".join(parts) + "\n"


def table_markdown(t: Table) -> list[str]:
    """Return a table as Markdown lines: its title as a section, the rows, the note."""
    lines = [f"## {t.title}", ""]
    if t.rows:
        lines += ["| " + " | ".join(t.header) + " |", "|" + "---|" * len(t.header)]
        lines += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in t.rows]
        lines.append("")
    if t.note:
        lines += [t.note, ""]
    return lines


def _md_cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _html_table(header: tuple[str, ...], rows: Sequence[tuple[str, ...]]) -> str:
    e = html.escape
    head = "".join(f"<th>{e(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{e(str(c))}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _alt(caption: str) -> str:
    """Alt text: the caption's first sentence (what the figure shows)."""
    first = re.split(r"\.\s+(?=[A-Z])", caption, maxsplit=1)[0].strip()
    return first if first.endswith(".") else f"{first}."


def of(group: GroupCounts) -> str:
    """``"22 of 24"`` from a summary group (successes of scenes)."""
    return f"{group['successes']} of {group['scenes']}"


def plural(n: int, word: str) -> str:
    """``word`` for one, ``word + "s"`` otherwise ("1 intervention", "2 interventions")."""
    return word if n == 1 else f"{word}s"


# scenes --------------------------------------------------------------------------------
#: A scenario record of any task (:class:`~lfdpipe.report.scenarios.ScenarioRecord` and the
#: task's own keys), read by name and checked by type
Record = Mapping[str, object]


def _get(d: object, key: str) -> object:
    """``d[key]`` when ``d`` is a dict holding it, else None."""
    return d.get(key) if isinstance(d, dict) else None


def _num(v: object, unit: str = "", digits: int = 3) -> str:
    return f"{v:.{digits}f}{unit}" if isinstance(v, int | float) else "-"


def _tracking(r: Record) -> str:
    """Return the scene's tracking or path error, whichever its task measures (m).

    The largest distance of the executed tool from the commanded one where measured
    (skim), else the distance to the demonstration or the path error.
    """
    track = r.get("tracking_m")
    if isinstance(track, dict) and isinstance(track.get("max"), int | float):
        return _num(track["max"], " m", 4)
    for key in ("distance_to_demo_m", "path_error_m"):
        if isinstance(r.get(key), int | float):
            return _num(r[key], " m")
    ends = r.get("end_error_m")
    if isinstance(ends, dict) and ends:
        sub, worst = max(ends.items(), key=lambda kv: kv[1])
        return f"{worst:.4f} m ({sub})"
    return "-"


def _outcome(r: Record) -> str:
    """Return why a run did not succeed (its first deviation) and what it measured besides."""
    why = r.get("failure") or ""
    ended = r.get("ended") or r.get("status")
    if not why and ended and ended != "done":
        why = str(ended)
    acts, expected = r.get("actions"), r.get("expected_actions")
    if isinstance(acts, list) and isinstance(expected, list) and not r.get("success"):
        deviation = first_deviation(acts, expected)
        why = f"{why}; {deviation}" if why and deviation else (deviation or why)
    ends = r.get("end_error_m")
    if not why and not r.get("success") and isinstance(ends, dict) and ends:
        sub, worst = max(ends.items(), key=lambda kv: kv[1])
        why = f"{sub} ended {worst * 1000:.1f} mm from its target"
    extra = []
    if isinstance(r.get("efficiency_pct"), int | float):
        d = r.get("dross")
        inb, spilled = (_get(d, k) for k in ("balls_in_bucket", "balls_spilled"))
        extra.append(
            f"dross {r['efficiency_pct']:.0f} % ({'-' if inb is None else inb} in, "
            f"{'-' if spilled is None else spilled} spilled)"
        )
        if isinstance(rep := r.get("replay"), dict):
            extra.append(f"replayed open loop {rep['efficiency_pct']:.0f} %")
    if isinstance(r.get("min_clearance_m"), int | float):
        extra.append(f"closest wall {r['min_clearance_m']:.2f} m")
    return "; ".join([w for w in [str(why)] if w] + extra) or "-"


def _params(r: Record) -> str:
    """Return the scene's parameters: tunnel geometry, or the task frames' positions."""
    scene = r.get("scene")
    if isinstance(scene, dict) and scene:
        return ", ".join(
            f"{k.removesuffix('_m').replace('_', ' ')} {v:.2f} m" for k, v in scene.items()
        )
    frames = r.get("frames")
    if isinstance(frames, dict) and frames:
        return "; ".join(
            f"{k} ({', '.join(f'{x:.3f}' for x in list(v)[:3])})" for k, v in frames.items()
        )
    return "-"


def scene_table(records: Sequence[Record]) -> Table:
    """Tabulate every scene run: success, time, events, tracking error, outcome, parameters."""
    rows = []
    for r in records:
        mode = str(r["mode"]) + (f" ({r['ablation']})" if r.get("ablation") else "")
        rows.append(
            (
                str(r["name"]),
                str(r["kind"]),
                mode,
                "yes" if r.get("success") else "no",
                _num(_get(r.get("time_s"), "total"), " s", 1),
                str(r.get("collisions", 0)),
                str(r.get("deviation_warnings", 0)),
                _tracking(r),
                _outcome(r),
                _params(r),
            )
        )
    done = sum(1 for r in records if r.get("success"))
    return Table(
        "Scenes",
        ("scene", "kind", "mode", "success", "time", "collisions", "deviation warnings",
         "tracking error", "outcome", "scene parameters"),
        rows,
        f"{done} of {len(records)} runs succeeded.",
    )  # fmt: skip


def event_table(events: pd.DataFrame | None, runs: int) -> Table:
    """Tabulate the safety and supervision events of every run, per scene in time order."""
    if events is None or events.empty:
        return Table("Safety events", (), [], f"No safety event in the {runs} runs.")
    rows = []
    for _, e in events.iterrows():
        mode, abl = str(e["mode"]), e.get("ablation")
        if isinstance(abl, str) and abl and not mode.endswith(abl):
            mode += f" ({abl})"
        rows.append(
            (
                str(e["scenario"]),
                mode,
                _num(e.get("t_s"), " s", 2),
                str(e["kind"]).replace("_", " "),
                str(e.get("subtask") or "-"),
                _num(e.get("distance_m"), " m", 4) if pd.notna(e.get("distance_m")) else "-",
                _num(e.get("mahalanobis"), "", 2) if pd.notna(e.get("mahalanobis")) else "-",
                str(e["note"]) if isinstance(e.get("note"), str) and e["note"] else "-",
            )
        )
    counts = events["kind"].value_counts().sort_index()
    note = ", ".join(f"{n} {plural(int(n), str(k).replace('_', ' '))}" for k, n in counts.items())
    return Table(
        "Safety events",
        ("scene", "mode", "time", "event", "sub-task", "distance", "Mahalanobis", "note"),
        rows,
        f"{note} in {runs} runs.",
    )


def _correction(c: Correction) -> str:
    """Say where a correction took over and how long the supervisor drove (when known)."""
    if c.get("supervisor") == "person":
        return f"{Path(str(c['episode'])).name} by a person"
    text = str(c["scene"])
    take = c.get("takeover") or {}
    if "takeover_subtask" in c:
        text += f" from the {c['takeover_subtask']}"
    if "t_s" in take:
        text += f" {'at' if 'takeover_subtask' in c else 'from'} {take['t_s']:g} s"
    if "supervised_s" in c:
        text += f" for {c['supervised_s']:g} s"
    return text


def rounds_table(doc: RoundsDoc) -> Table:
    """Tabulate the supervisor loop's rounds (``rounds.json``): model, scenes, corrections."""
    rows = []
    for r in doc["rounds"]:
        failed = [o["scene"] for o in r["outcomes"] if not o["success"]]
        corrected = [c for c in r["corrections"] if c.get("episode")]
        rows.append(
            (
                str(r["round"]),
                str(r["model"]),
                f"{r['successes']} of {r['scenes']}",
                ", ".join(failed[:6]) + (" ..." if len(failed) > 6 else "") or "-",
                "; ".join(_correction(c) for c in corrected) or "-",
                str(r.get("samples", "-")),
                str(r.get("new_model", "-")),
            )
        )
    last = doc["rounds"][-1] if doc["rounds"] else None
    if last is None:
        note = "No round was driven."
    elif doc["success"]:
        note = f"Every scene completed in round {last['round']}."
    else:
        note = f"Not every scene completed after {len(doc['rounds'])} rounds."
    if doc["initial_samples"] is not None:
        note += f" The loop started from {doc['initial_samples']} samples."
    return Table(
        "Supervisor loop",
        ("round", "model driven", "scenes completed", "failed", "corrections (takeover, driven)",
         "samples after the update", "new model"),
        rows,
        note,
    )  # fmt: skip


def confusion_table(
    title: str, actions: list[str], matrix: list[list[int]], note: str, head: str
) -> Table:
    """Tabulate a confusion matrix (rows: the truth, as ``head`` names it) with each recall."""
    rows = [
        (a, *(str(v) for v in row), f"{row[i] / max(sum(row), 1):.2f}")
        for i, (a, row) in enumerate(zip(actions, matrix, strict=True))
    ]
    return Table(title, (head, *actions, "recall"), rows, note)


# provenance ----------------------------------------------------------------------------
def _git_commit() -> str:
    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"],
            capture_output=True, text=True, timeout=10, check=True,
        ).stdout.strip()  # fmt: skip
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--", "lfdpipe"],
            capture_output=True, text=True, timeout=10, check=True,
        ).stdout.strip()  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return "not a git checkout"
    return head + (" (lfdpipe/ has uncommitted changes)" if dirty else "")


def provenance(code: str) -> list[tuple[str, str]]:
    """Return lfdpipe's version, commit and code fingerprint, Python and package versions."""
    versions = []
    for p in _PACKAGES:
        try:
            versions.append(f"{p} {metadata.version(p)}")
        except metadata.PackageNotFoundError:
            continue
    return [
        ("lfdpipe", __version__),
        ("commit", _git_commit()),
        ("code fingerprint", code or "-"),
        ("Python", sys.version.split()[0]),
        ("packages", ", ".join(versions)),
    ]
