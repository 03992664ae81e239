"""The ``lfd`` command line: parse, load the config, call a stage, map errors to exit codes.

Exit codes: 0 ok, 1 bad input or failure (one line on stderr), 2 usage error, 3 finished
with some inputs skipped (``--keep-going``).
"""

from __future__ import annotations

import functools
import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, ParamSpec, TypeVar

import typer
from rich.console import Console
from rich.table import Table

from lfdpipe import __version__, _threads  # noqa: F401  (the thread policy, before numpy)
from lfdpipe._progress import listening
from lfdpipe.config import Config
from lfdpipe.errors import InputError, LfdError
from lfdpipe.report.document import of, plural
from lfdpipe.tasks import ALL_STAGES, get_task, load_config, registered_tasks

__all__ = ["app", "main"]

P = ParamSpec("P")
R = TypeVar("R")

EXIT_FAILURE = 1
EXIT_PARTIAL = 3

app = typer.Typer(
    name="lfd",
    help="lfdpipe: robot demonstration logs -> learned skills, proven in simulation.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def console(to_stderr: bool = False) -> Console:
    """Return a console: the terminal's width, or no wrapping (nor cut cells) when piped."""
    c = Console(stderr=to_stderr, highlight=False)
    if not c.is_terminal:
        c = Console(stderr=to_stderr, highlight=False, width=4096)
    return c


stderr = console(to_stderr=True)


def _absolute(path: Path | None) -> Path | None:
    """Make a path typed on the command line absolute (symlinks kept, ``..`` folded)."""
    return None if path is None else Path(os.path.abspath(path))


def _say(text: str) -> None:
    """Print a stage's announcement of large work ahead on stderr."""
    stderr.print(text, soft_wrap=True, markup=False)


def _ignore(what: str, done: int, total: int) -> None:
    """Listen to no counts (a stage whose spinner says enough)."""


def _counts_to(show: Callable[[str], None], stage: str) -> Callable[[str, int, int], None]:
    """Return a progress listener that shows ``stage done/total what``."""

    def count(what: str, done: int, total: int) -> None:
        show(f"{stage} {done}/{total} {what}")

    return count


def fail(message: str, code: int = EXIT_FAILURE) -> typer.Exit:
    """Print ``lfd: error: message`` as one line on stderr and return the exit to raise."""
    stderr.print(f"lfd: error: {message}", soft_wrap=True, markup=False)
    return typer.Exit(code)


def handle_errors(fn: Callable[P, R]) -> Callable[P, R]:
    """Turn every LfdError (and any unexpected error) into one stderr line and exit 1."""

    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        try:
            return fn(*args, **kwargs)
        except typer.Exit:
            raise
        except LfdError as exc:
            raise fail(str(exc)) from None
        except KeyboardInterrupt:
            raise fail("interrupted; earlier outputs are intact", 130) from None
        except Exception as exc:
            if os.environ.get("LFD_DEBUG"):
                raise
            raise fail(
                f"internal error ({type(exc).__name__}: {exc}); rerun with LFD_DEBUG=1 "
                "for the traceback"
            ) from None

    return wrapper


def print_json(obj: Any) -> None:
    """Write ``obj`` as JSON on stdout (machine-readable output of ``--json``)."""
    sys.stdout.write(json.dumps(obj, indent=2, sort_keys=False) + "\n")


def _version(value: bool) -> None:
    if value:
        sys.stdout.write(f"lfd {__version__}\n")
        raise typer.Exit(0)


@app.callback()
def root(
    version: Annotated[
        bool,
        typer.Option("--version", callback=_version, is_eager=True, help="Show the version."),
    ] = False,
) -> None:
    """Robot demonstration logs -> learned skills (GMM/GMR, TP-GMM), proven in PyBullet."""


JsonOpt = Annotated[bool, typer.Option("--json", help="Machine-readable output on stdout.")]


@app.command()
@handle_errors
def inspect(
    path: Annotated[
        Path,
        typer.Argument(
            help="A log: .mcap, rosbag2 folder, ROS 1 .bag, .csv or .parquet.",
            show_default=False,
            callback=_absolute,
        ),
    ],
    config: Annotated[
        Path | None,
        typer.Option(
            "--config",
            help="A config whose [ingest.csv] names a table's time column.",
            callback=_absolute,
        ),
    ] = None,
    verify: Annotated[
        bool,
        typer.Option(
            "--verify",
            help="Read every message and check its CRC instead of answering from an MCAP "
            "file's summary section (finds damaged chunks and counts that differ).",
        ),
    ] = False,
    as_json: JsonOpt = False,
) -> None:
    """Show what a log holds: topics, types, counts, rates, start, end, duration.

    An MCAP file with a summary section is answered from its index in milliseconds;
    --verify reads every message.
    """
    from rich.markup import escape

    from lfdpipe.io.info import info_from_path

    info = info_from_path(path, load_config(config).ingest.csv if config else None, verify)
    if as_json:
        print_json(info.to_dict())
        return
    out = console()
    out.print(f"Files:         {info.path}")
    out.print(
        f"Format:        {info.format} (profile {info.profile or '-'}, {info.library or '-'})"
    )
    out.print(f"Duration:      {info.duration_s:.3f} s")
    out.print(f"Start:         {info.start_ns / 1e9:.6f} s")
    out.print(f"End:           {info.end_ns / 1e9:.6f} s")
    out.print(f"Messages:      {info.messages}")
    if info.source == "summary":
        out.print("Read from:     the summary section (--verify reads every message)")
    if info.error and info.format in ("csv", "parquet"):
        out.print(f"[yellow]Time:          {escape(info.error)}[/yellow]")
    if info.damaged:
        out.print(
            f"[red]Damaged:       {escape(info.error)} (a complete file with a bad chunk: "
            "lfd ingest refuses it; counts up to the damage)[/red]"
        )
    elif info.truncated:
        out.print(
            f"[yellow]Truncated:     {escape(info.error)} (messages up to the break)[/yellow]"
        )
    summary = "metadata.yaml" if info.format.startswith("rosbag2") else "the summary"
    for topic, got, want in info.count_mismatches:
        out.print(
            f"[yellow]Counts:        {topic}: {got} messages read, {summary} announces "
            f"{want}[/yellow]"
        )
    for title, rows in (
        ("topic", [t for t in info.topics if not t.is_service]),
        ("service", [t for t in info.topics if t.is_service]),
    ):
        if not rows and title == "service":
            continue
        table = Table(title, "type", "encoding", "count", "rate (Hz)", box=None)
        for t in rows:
            name = t.topic.removesuffix("/_service_event") if title == "service" else t.topic
            table.add_row(name, t.msgtype, t.encoding, str(t.count), f"{t.rate_hz:.2f}")
        out.print(table)


#: paths given on the command line are made absolute, so every message names files alike
ConfigArg = Annotated[
    Path, typer.Argument(help="Config file.", show_default=False, callback=_absolute)
]
ExecutorOpt = Annotated[
    str | None,
    typer.Option(
        "--executor", metavar="local|dask",
        help="Where per-episode work runs (default: [executor] kind, local).",
    ),
]  # fmt: skip
SchedulerOpt = Annotated[
    str | None,
    typer.Option(
        "--scheduler", metavar="ADDRESS",
        help="A running dask scheduler (tcp://host:8786); none: a LocalCluster.",
    ),
]  # fmt: skip


def placement(set_: list[str] | None, executor: str | None, scheduler: str | None) -> list[str]:
    """Return the --set overrides with --executor and --scheduler added."""
    out = list(set_ or [])
    if executor is not None:
        out.append(f"executor.kind={json.dumps(executor)}")
    if scheduler is not None:
        out.append(f"executor.scheduler={json.dumps(scheduler)}")
        if executor is None:
            out.append('executor.kind="dask"')
    return out


SetOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        metavar="KEY=VALUE",
        help="Override a config key: section.key=value (repeatable).",
    ),
]


VerifyOpt = Annotated[
    bool,
    typer.Option(
        "--verify",
        help="Hash every stage output (otherwise only those whose size or mtime changed).",
    ),
]


EvaluateOpt = Annotated[
    str | None,
    typer.Option(
        "--evaluate",
        metavar="NAME",
        help="Evaluate with the config's [evaluate.NAME] profile (full: every scene).",
    ),
]


def load(config: Path, set_: list[str] | None, evaluate: str | None = None) -> Config:
    """Load the config every stage command takes, with its profile and ``--set`` overrides."""
    return load_config(config, list(set_ or []), evaluate)


def resolve_config(arg: str) -> Path:
    """Map a shipped config's or a task's name (``tunnel``) to ``configs/<name>.toml``."""
    shipped = Path("configs") / f"{arg}.toml"
    plain = "/" not in arg and not arg.endswith(".toml")
    if plain and not Path(arg).exists() and (arg in registered_tasks() or shipped.exists()):
        return shipped
    return Path(arg)


@app.command()
@handle_errors
def synth(
    config: Annotated[
        str,
        typer.Argument(
            help="Config file, or the name of one in configs/ (tunnel, skim, corridor, reach).",
            show_default=False,
        ),
    ],
    demos: Annotated[
        int | None, typer.Option(min=1, metavar="N", help="Demonstrations in the initial batch.")
    ] = None,
    update_demos: Annotated[
        int | None, typer.Option(min=0, metavar="N", help="Demonstrations in the update batch.")
    ] = None,
    seed: Annotated[
        int | None, typer.Option(min=0, metavar="N", help="Seed of the first demonstration.")
    ] = None,
    out: Annotated[
        Path | None, typer.Option(help="Output folder (default from config).", callback=_absolute)
    ] = None,
    workers: Annotated[
        int, typer.Option(min=1, max=64, metavar="N", help="Parallel simulations.")
    ] = 2,
    set_: SetOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Record simulated teleoperation demonstrations as ROS 2 MCAP logs."""
    from rich.progress import Progress

    from lfdpipe.stages.synth import plan_jobs
    from lfdpipe.stages.synth import synth as run_synth

    overrides = list(set_ or [])
    options = []
    batches: tuple[str, ...] | None = None  # every batch the task records
    if demos is not None:
        overrides.append(f"synth.demos={demos}")
        # --demos N records N demonstrations: no update batch unless asked for one, and
        # none of the task's other batches (the skim's weak start)
        update_demos = 0 if update_demos is None else update_demos
        batches = ("initial", "update")
        options.append(f"--demos {demos}")
    if update_demos is not None:
        overrides.append(f"synth.update_demos={update_demos}")
        options.append(f"--update-demos {update_demos}")
    if seed is not None:
        overrides.append(f"synth.seed={seed}")
        options.append(f"--seed {seed}")
    options += [f"--set {s}" for s in set_ or []]
    cfg = load_config(resolve_config(config), overrides)
    dest = out if out is not None else cfg.synth.out
    n = len(plan_jobs(cfg, dest, batches))
    with Progress(console=stderr, transient=True) as progress:
        bar = progress.add_task(f"synth {cfg.task}", total=n)
        results = run_synth(
            cfg, dest, workers, on_done=lambda r: progress.advance(bar), options=options,
            batches=batches,
        )  # fmt: skip
    summary = [
        {
            "file": str(r.job.path),
            "batch": r.job.batch,
            "seed": r.job.seed,
            "duration_s": r.duration_s,
            "messages": r.messages,
            "collisions": r.collisions,
            "size_bytes": r.size_bytes,
            "sha256": r.sha256,
            **r.detail,
        }
        for r in results
    ]
    if as_json:
        print_json({"task": cfg.task, "out": str(dest), "demonstrations": summary})
    else:
        total = sum(r.size_bytes for r in results)
        stderr.print(f"wrote {len(results)} demonstrations ({total / 1e6:.2f} MB) to {dest}")


RunDirOpt = Annotated[
    Path | None,
    typer.Option(
        "--run-dir", help="Output root (default: the config's run_dir).", callback=_absolute
    ),
]


@app.command()
@handle_errors
def ingest(
    config: ConfigArg,
    input_path: Annotated[
        Path | None,
        typer.Option(
            "--input", help="Log file or folder (default from config).", callback=_absolute
        ),
    ] = None,
    run_dir: RunDirOpt = None,
    force: Annotated[bool, typer.Option("--force", help="Rerun even if up to date.")] = False,
    keep_going: Annotated[
        bool, typer.Option("--keep-going", help="Skip bad files, exit 3 listing them.")
    ] = False,
    set_: SetOpt = None,
    executor: ExecutorOpt = None,
    scheduler: SchedulerOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Ingest logs (MCAP, rosbag2, ROS 1 bag, CSV/Parquet, LeRobot v3) into 01_ingest/."""
    from rich.progress import Progress

    from lfdpipe.stages.ingest import find_logs
    from lfdpipe.stages.ingest import ingest as run_ingest

    cfg = load(config, placement(set_, executor, scheduler))
    src = input_path or cfg.ingest.input
    n = len(find_logs(src))
    with Progress(console=stderr, transient=True) as progress:
        bar = progress.add_task("ingest", total=n)

        def count(what: str, done: int, total: int) -> None:
            progress.update(bar, completed=done, total=total)

        with listening(count):
            res = run_ingest(cfg, run_dir or cfg.run_dir, src, force=force, keep_going=keep_going)
    for w in res.warnings:
        stderr.print(f"lfd: warning: {w}", soft_wrap=True, markup=False)
    if as_json:
        print_json(
            {
                "stage": "ingest",
                "out": str(res.out),
                "up_to_date": res.up_to_date,
                "episodes": res.episodes,
                "skipped": res.skipped,
                "warnings": res.warnings,
            }
        )
    else:
        state = "up to date" if res.up_to_date else f"{len(res.episodes)} episodes"
        stderr.print(f"ingest: {state} -> {res.out}", markup=False)
    if res.skipped:
        for s in res.skipped:
            stderr.print(f"lfd: skipped: {s}", soft_wrap=True, markup=False)
        raise typer.Exit(EXIT_PARTIAL)


ForceOpt = Annotated[bool, typer.Option("--force", help="Rerun even if up to date.")]
ModelOpt = Annotated[
    str | None,
    typer.Option(metavar="NAME[@V]", help="The model version (default: the one the config fits)."),
]


@app.command()
@handle_errors
def extract(
    config: ConfigArg,
    run_dir: RunDirOpt = None,
    force: ForceOpt = False,
    keep_going: Annotated[
        bool, typer.Option("--keep-going", help="Skip bad episodes, exit 3 listing them.")
    ] = False,
    set_: SetOpt = None,
    executor: ExecutorOpt = None,
    scheduler: SchedulerOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Smooth, resample to the task clock and extract features into 02_extract/."""
    from lfdpipe.stages.extract import extract as run_extract

    cfg = load(config, placement(set_, executor, scheduler))
    with stderr.status("extract"), listening(_ignore, _say):
        manifest = run_extract(cfg, run_dir or cfg.run_dir, force=force, keep_going=keep_going)
    skipped = manifest.get("skipped", [])
    warnings = [str(w) for w in manifest.get("warnings", [])]  # what it did with bad data
    for w in warnings:
        stderr.print(f"lfd: warning: extract: {w}", soft_wrap=True, markup=False)
    for s in skipped:
        stderr.print(f"lfd: skipped: {s}", soft_wrap=True, markup=False)
    if as_json:
        keys = ("stage", "outputs", "metrics", "up_to_date")
        print_json({k: manifest[k] for k in keys} | {"skipped": skipped, "warnings": warnings})
        if skipped:
            raise typer.Exit(EXIT_PARTIAL)
        return
    state = "up to date" if manifest["up_to_date"] else "done"
    amb = manifest["metrics"].get("ambiguity", {})
    if "with_flag" in amb:
        stderr.print(
            "extract: action accuracy (k-NN) "
            f"{amb['without_flag']['knn_accuracy']:.3f} without the flag, "
            f"{amb['with_flag']['knn_accuracy']:.3f} with it "
            f"({amb['with_flag'].get('knn_accuracy_within_action', float('nan')):.3f} "
            "away from action changes)",
            markup=False,
        )
    stderr.print(f"extract: {state} -> {(run_dir or cfg.run_dir) / '02_extract'}", markup=False)
    if skipped:
        raise typer.Exit(EXIT_PARTIAL)


@app.command()
@handle_errors
def segment(
    config: ConfigArg,
    run_dir: RunDirOpt = None,
    force: ForceOpt = False,
    set_: SetOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Split every episode into sub-tasks or actions (skim T1-T3, the families' actions)."""
    from lfdpipe.stages.segment import segment as run_segment

    cfg = load(config, set_)
    with stderr.status("segment"):
        manifest = run_segment(cfg, run_dir or cfg.run_dir, force=force)
    if as_json:
        print_json({k: manifest[k] for k in ("stage", "outputs", "metrics", "up_to_date")})
        return
    summary = manifest["metrics"]["summary"]
    if summary.get("agreement_min") is not None:
        stderr.print(
            f"segment: agreement with the annotation >= {summary['agreement_min']:.4f}, "
            f"largest boundary error {summary['max_boundary_error_s']} s",
            markup=False,
        )
    state = "up to date" if manifest["up_to_date"] else "done"
    stderr.print(f"segment: {state} -> {(run_dir or cfg.run_dir) / '03_segment'}", markup=False)


@app.command()
@handle_errors
def fit(
    config: ConfigArg,
    run_dir: RunDirOpt = None,
    update: Annotated[
        str | None,
        typer.Option(
            metavar="NAME[@V]",
            help="Warm-start from this stored model, NAME[@VERSION] (incremental update).",
        ),
    ] = None,
    set_: SetOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Fit the task's model (GMM/GMR, a per-action GMM, TP-GMMs) into models/<name>/vNNNN/."""
    from lfdpipe.stages.fit import fit as run_fit

    cfg = load(config, set_)
    with stderr.status("fit"):
        doc = run_fit(cfg, run_dir or cfg.run_dir, update=update)
    if as_json:
        print_json(doc)
        return
    state = "new version" if doc["created"] else "unchanged inputs: existing version"
    stderr.print(
        f"fit: {doc['name']}@v{doc['version']:04d} ({state}) -> {doc['path']}", markup=False
    )


models_app = typer.Typer(
    help="List and inspect stored models.",
    no_args_is_help=True,
    context_settings={"help_option_names": ["-h", "--help"]},
)
app.add_typer(models_app, name="models")

ModelsDirOpt = Annotated[
    Path, typer.Option("--run-dir", help="Run folder holding models/.", callback=_absolute)
]


@models_app.command("list")
@handle_errors
def models_list(
    run_dir: Annotated[
        Path | None,
        typer.Option(
            "--run-dir",
            help="Run folder holding models/ (default: every runs/*/).",
            callback=_absolute,
        ),
    ] = None,
    as_json: JsonOpt = False,
) -> None:
    """List every stored model version (of one run folder, or of every one under runs/)."""
    from lfdpipe.io.artefacts import list_models

    roots = [run_dir] if run_dir else sorted(p.parent for p in Path("runs").glob("*/models"))
    rows = [r | {"run": str(root)} for root in roots for r in list_models(root / "models")]
    if as_json:
        print_json(rows)
        return
    table = Table("run", "name", "version", "kind", "parent", "samples", box=None)
    for r in rows:
        parent = f"{r['parent']['name']}@v{r['parent']['version']:04d}" if r["parent"] else "-"
        table.add_row(
            r["run"], r["name"], f"v{r['version']:04d}", r["kind"], parent, str(r["samples"])
        )
    console().print(table)


@models_app.command("show")
@handle_errors
def models_show(
    ref: Annotated[str, typer.Argument(help="NAME or NAME@VERSION.", show_default=False)],
    run_dir: ModelsDirOpt = Path("runs"),
    as_json: JsonOpt = False,
) -> None:
    """Show one model version (verified: the arrays' sha256, the digest, the schema)."""
    from lfdpipe.io.artefacts import load_model, parse_ref

    name, version = parse_ref(ref)
    arrays, meta = load_model(run_dir / "models", name, version)
    if as_json:
        print_json(meta | {"verified": True})
        return
    out = console()
    kind = meta.get("kind", meta.get("family", "?"))
    out.print(f"{meta['name']}@v{meta['version']:04d}  kind {kind}  (sha256 and digest verified)")
    features = meta.get("features")
    out.print(f"features: {', '.join(map(str, features)) if isinstance(features, list) else '-'}")
    out.print(
        f"trained on {meta['training']['samples']} samples, episodes {meta['training']['episodes']}"
    )
    parent = meta.get("parent")
    if parent:
        out.print(f"parent: {parent['name']}@v{parent['version']:04d}")
    out.print("metrics: " + json.dumps(meta.get("metrics", {})))
    out.print("arrays: " + ", ".join(f"{k} {list(v.shape)}" for k, v in arrays.items()))


export_app = typer.Typer(
    help="Write a run's segmented demonstrations in another tool's format.",
    no_args_is_help=True,
    context_settings={"help_option_names": ["-h", "--help"]},
)
app.add_typer(export_app, name="export")


@export_app.command("lerobot")
@handle_errors
def export_lerobot(
    config: ConfigArg,
    out: Annotated[
        Path,
        typer.Option(
            "--out",
            help="The dataset folder to create (never overwritten).",
            callback=_absolute,
            show_default=False,
        ),
    ],
    run_dir: RunDirOpt = None,
    set_: SetOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Write 03_segment's demonstrations as a LeRobot v3 dataset (labels as tasks)."""
    from lfdpipe.stages.export import export_lerobot as run_export

    cfg = load(config, set_)
    with stderr.status("export lerobot"):
        info = run_export(cfg, run_dir or cfg.run_dir, out)
    if as_json:
        print_json({"out": str(out)} | info)
        return
    feats = info["features"]
    shapes = ", ".join(
        f"{k} {feats[k]['shape'][0]}" for k in feats if k.startswith(("observation", "action"))
    )
    n_ep, n_fr, n_tasks = info["total_episodes"], info["total_frames"], info["total_tasks"]
    stderr.print(
        f"export: {n_ep} {plural(n_ep, 'episode')}, {n_fr} {plural(n_fr, 'frame')} at "
        f"{info['fps']} fps, {n_tasks} {plural(n_tasks, 'task')}; {shapes} -> {out}",
        markup=False,
    )


@app.command()
@handle_errors
def reproduce(
    config: ConfigArg,
    run_dir: RunDirOpt = None,
    model: ModelOpt = None,
    force: ForceOpt = False,
    gui: Annotated[bool, typer.Option("--gui", help="Open the PyBullet window to watch.")] = False,
    set_: SetOpt = None,
    evaluate: EvaluateOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Run the learned skill in simulation behind the safety monitor and score it.

    Skim and frame-skill: TP-GMR trajectories on the arm (PyBullet). Tunnel: the sonar
    policy in closed loop, with the no-flag ablation. Reactive: leave-one-episode-out
    against k-NN and RandomForest, and the 2-D closed loop when a scene is given.
    """
    from lfdpipe.stages.reproduce import reproduce as run_reproduce

    if (
        gui
        and sys.platform.startswith("linux")
        and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    ):
        raise fail("--gui needs a display, and DISPLAY is not set (run without --gui)")
    cfg = load(config, set_, evaluate)
    with (
        stderr.status("reproduce") as status,
        listening(_counts_to(status.update, "reproduce"), _say),
    ):
        metrics = run_reproduce(cfg, run_dir or cfg.run_dir, model, force=force or gui, gui=gui)
    if as_json:
        print_json(metrics)
        return
    ev = metrics.get("evaluation", {})
    if "policy" in ev:  # the reactive family's offline evaluation
        stderr.print(
            "leave-one-episode-out action accuracy, policy vs k-NN vs RandomForest: "
            f"{ev['policy']['accuracy']} vs {ev['knn']['accuracy']} vs "
            f"{ev['random_forest']['accuracy']}",
            markup=False,
        )
    for key, s in metrics.get("summary", {}).items():  # closed-loop runs, when driven
        t = s["time_s_mean"]
        warn = f"warnings {s['deviation_warnings']}, " if "deviation_warnings" in s else ""
        stderr.print(
            f"{key}: {of(s)} succeeded, collisions {s['collisions']}, "
            f"{warn}time {t['total'] if isinstance(t, dict) else t} s",
            markup=False,
        )


@app.command()
@handle_errors
def improve(
    config: ConfigArg,
    run_dir: RunDirOpt = None,
    model: Annotated[
        str | None,
        typer.Option(
            metavar="NAME[@V]",
            help="Start from NAME[@VERSION] (default: fit on the loop's initial data).",
        ),
    ] = None,
    max_rounds: Annotated[
        int | None,
        typer.Option(
            "--max-rounds", min=1, metavar="N", help="Rounds at most (improve.max_rounds)."
        ),
    ] = None,
    corrections: Annotated[
        list[Path] | None,
        typer.Option(
            "--corrections",
            metavar="DIR",
            help="A person is the supervisor: a folder of correction logs (any format lfd "
            "ingest reads) beside the failures.json that --export-failures wrote, naming "
            "the model version they correct; repeat for later batches, in order.",
        ),
    ] = None,
    export_failures: Annotated[
        Path | None,
        typer.Option(
            "--export-failures",
            metavar="DIR",
            help="Judge the current model's scenes and write where it fails to "
            "DIR/failures.json, for an operator to record corrections beside it.",
        ),
    ] = None,
    force: Annotated[
        bool,
        typer.Option(
            "--force",
            help="Rerun even when up to date; take corrections made for another model version.",
        ),
    ] = False,
    set_: SetOpt = None,
    evaluate: EvaluateOpt = None,
    executor: ExecutorOpt = None,
    scheduler: SchedulerOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Run the supervisor loop: drive, correct where it fails, update, repeat."""
    from lfdpipe.stages import improve as stage

    cfg = load(config, placement(set_, executor, scheduler), evaluate)
    with stderr.status("improve") as status:

        def progress(msg: str) -> None:
            status.update(f"improve: {msg}")
            stderr.print(f"improve: {msg}", markup=False)

        if export_failures is not None:
            out = stage.export_failures(
                cfg, run_dir or cfg.run_dir, export_failures, model, progress
            )
        else:
            batches = [p.resolve() for p in corrections or ()]
            doc = stage.improve(
                cfg, run_dir or cfg.run_dir, model, max_rounds, force, progress, batches
            )
    if export_failures is not None:
        _say_failures(out, export_failures / stage.FAILURES, as_json)
    else:
        _say_rounds(doc, as_json)


def _say_failures(out: dict[str, Any], path: Path, as_json: bool) -> None:
    """Print where the current model fails (``lfd improve --export-failures``)."""
    if as_json:
        print_json(out)
        return
    n, scenes = len(out["failures"]), out["scenes"]
    stderr.print(f"improve: {n} of {scenes} scenes fail with {out['model']}: {path}", markup=False)


def _say_rounds(doc: dict[str, Any], as_json: bool) -> None:
    """Print the supervisor loop's rounds, or its document with ``--json``."""
    if as_json:
        print_json(doc)
        return
    for row in doc["learning_curve"]:
        n = row["interventions"]
        line = (
            f"round {row['round']}: {row['model']}, {row['successes']} of {row['scenes']} "
            f"scenes succeeded, {n} intervention{'' if n == 1 else 's'}"
        )
        if row["samples"] is not None:  # a round that updated the model
            line += f", {row['samples']} samples after the update"
        stderr.print(line, markup=False)
    stderr.print(f"improve: {'success' if doc['success'] else 'not yet successful'}", markup=False)


@app.command()
@handle_errors
def act(
    config: ConfigArg,
    input_path: Annotated[
        Path,
        typer.Option(
            "--input",
            help="New logs to run the policy along (file or folder).",
            callback=_absolute,
        ),
    ],
    model: ModelOpt = None,
    run_dir: RunDirOpt = None,
    force: ForceOpt = False,
    set_: SetOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Shadow mode: run the policy along new logs as if it drove, beside the operator.

    Writes 08_act/: decisions.parquet (per decision, what the policy would have done and
    what the operator did), shadow.json (the agreement per action or sub-task and where
    they part) and shadow.md (the section lfd report adds).
    """
    from lfdpipe.stages.act import act as run_act

    cfg = load(config, set_)
    out = run_dir or cfg.run_dir
    with stderr.status("act"), listening(_ignore, _say):
        doc = run_act(cfg, out, input_path, model, force=force)
    if as_json:
        print_json(doc)
        return
    m = doc["model"]
    where = f"{m['name']} v{m['version']:04d} along {len(doc['logs'])} logs"
    if "agreement" in doc:
        stderr.print(
            f"act: {where}: {doc['decisions']} decisions, the operator's action "
            f"({doc['operator']}) at {100 * doc['agreement']:.1f} %, "
            f"{doc['deviation_warnings']} deviation warnings",
            markup=False,
        )
        for a, v in doc["per_action"].items():
            stderr.print(f"  {a}: {v['agreed']} of {v['decisions']}", markup=False)
    else:
        stderr.print(
            f"act: {where}: {doc['samples']} samples against the skill's path",
            markup=False,
        )
        for sub, v in doc["per_subtask"].items():
            stderr.print(
                f"  {sub}: the operator's tool {1000 * v['median_distance_m']:.1f} mm from the "
                f"skill's path (median; p95 {1000 * v['p95_distance_m']:.1f} mm), "
                f"{v['warnings']} beyond the monitor's limit",
                markup=False,
            )
    stderr.print(f"act: {out / '08_act'}", markup=False)


@app.command()
@handle_errors
def report(
    config: ConfigArg,
    run_dir: RunDirOpt = None,
    force: ForceOpt = False,
    set_: SetOpt = None,
    evaluate: EvaluateOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Write 06_report/: report.md, a self-contained report.html, figures, metrics.json."""
    from lfdpipe.stages.report import report as run_report

    cfg = load(config, set_, evaluate)
    out = run_dir or cfg.run_dir
    with stderr.status("report"):
        metrics = run_report(cfg, out, force=force)
    if as_json:
        print_json(metrics)
        return
    stderr.print(f"report: {out / '06_report' / 'report.html'}", markup=False)


@app.command()
@handle_errors
def view(
    run_dir: Annotated[
        Path,
        typer.Argument(
            help="Run folder (a config's run_dir).", show_default=False, callback=_absolute
        ),
    ],
    out: Annotated[
        Path | None,
        typer.Option(
            "--out", help="Recording to write (default: RUN_DIR/view.rrd).", callback=_absolute
        ),
    ] = None,
    open_viewer: Annotated[
        bool | None,
        typer.Option(
            "--open/--no-open", help="Open the Rerun viewer (default: when a display exists)."
        ),
    ] = None,
    as_json: JsonOpt = False,
) -> None:
    """Write the run as a Rerun recording: demonstrations, reproductions, frames, events."""
    from lfdpipe.report.view import write_view

    target = out or run_dir / "view.rrd"
    with stderr.status("view"):
        doc = write_view(run_dir, target)
    entities = doc["entities"]
    if as_json:
        print_json(doc)
    else:
        parts = sorted({e.split("/")[0] for e in entities} - {""})
        stderr.print(
            f"view: {len(entities)} entities ({', '.join(parts)}) -> {target}", markup=False
        )
    display = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if open_viewer if open_viewer is not None else display:
        import subprocess

        subprocess.Popen(  # the viewer outlives lfd
            [sys.executable, "-m", "rerun", str(target)], start_new_session=True,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip


def _stage_name(value: str | None) -> str | None:
    """Check ``--from``: a usage error (exit 2) unless it names a stage."""
    if value is not None and value not in ALL_STAGES:
        raise typer.BadParameter(f"{value!r} is no stage; expected one of {', '.join(ALL_STAGES)}")
    return value


@app.command("run")
@handle_errors
def run_all(
    config: ConfigArg,
    run_dir: RunDirOpt = None,
    input_path: Annotated[
        Path | None,
        typer.Option("--input", help="Raw logs (default from config).", callback=_absolute),
    ] = None,
    force: ForceOpt = False,
    from_stage: Annotated[
        str | None,
        typer.Option(
            "--from",
            metavar="STAGE",
            callback=_stage_name,
            help="Rerun from this stage on: ingest|extract|segment|fit|reproduce|improve|report.",
        ),
    ] = None,
    set_: SetOpt = None,
    evaluate: EvaluateOpt = None,
    executor: ExecutorOpt = None,
    scheduler: SchedulerOpt = None,
    verify: VerifyOpt = False,
    strict: Annotated[
        bool,
        typer.Option("--strict", help="Stop with exit 1 at the first stage with warnings."),
    ] = False,
    as_json: JsonOpt = False,
) -> None:
    """Run every stage in order, skipping those whose inputs, config and code are unchanged."""
    from rich.progress import Progress

    from lfdpipe.stages._manifest import set_full_verify
    from lfdpipe.stages.run import run as run_stages

    set_full_verify(verify)
    cfg = load(config, placement(set_, executor, scheduler), evaluate)
    out = run_dir or cfg.run_dir
    label = cfg.source.stem
    started = time.perf_counter()
    # outside a terminal a live bar draws nothing but a stray blank line: plain lines there
    with Progress(console=stderr, transient=True, disable=not stderr.is_terminal) as progress:
        shown = _RunProgress(progress, label, cfg.task, started)
        with listening(shown.count, shown.note):
            results = run_stages(
                cfg, out, force, from_stage, input_path, on_stage=shown.step, strict=strict
            )
    # every line starts with the config's name: make pipeline shows two runs' lines together
    for r in results:
        for w in r["warnings"]:
            stderr.print(f"{label}: warning: {r['stage']}: {w}", soft_wrap=True, markup=False)
    improved = any(r["stage"] == "improve" for r in results)
    source = get_task(cfg.task).improve_source(cfg) if improved else None
    if as_json:
        doc = {"task": cfg.task, "run_dir": str(out), "stages": results}
        print_json(doc | ({"improve_initial_data": source} if source else {}))
        return
    done = ", ".join(f"{r['stage']} {'ran' if r['ran'] else 'up to date'}" for r in results)
    task = "" if label == cfg.task else f" ({cfg.task})"
    stderr.print(f"{label}: run{task}: {done}", soft_wrap=True, markup=False)
    if input_path is not None and source:
        # --input is the data of ingest; the supervisor loop has its own starting point
        stderr.print(
            f"{label}: note: --input feeds ingest only; improve started from {source}",
            soft_wrap=True, markup=False,
        )  # fmt: skip
    for row in _headline(out):
        stderr.print(f"{label}: {row['quantity']}: {row['ours']}", soft_wrap=True, markup=False)
    stderr.print(f"{label}: report: {out / '06_report' / 'report.html'}", markup=False)


class _RunProgress:
    """``lfd run``'s progress: a bar in a terminal; in a log, a line per stage and counts.

    In a log (make's output) a count is printed at most every 10 s, and when complete.
    """

    def __init__(self, progress: Any, label: str, task: str, started: float) -> None:
        from lfdpipe.stages.run import STAGES

        self.progress, self.label, self.started = progress, label, started
        self.first = STAGES[0]
        self.stage = self.first
        self.last_line = 0.0
        self.bar = progress.add_task(f"run {task}", total=len(STAGES))

    def step(self, stage: str) -> None:
        """Show that ``stage`` starts."""
        self.stage = stage
        self.progress.update(self.bar, description=f"{self.label}: {stage}")
        self.progress.advance(self.bar, 0 if stage == self.first else 1)
        if not stderr.is_terminal:  # a log or make's output: one line per stage
            at = time.perf_counter() - self.started
            stderr.print(f"{self.label}: {stage} ... (at {at:.0f} s)", markup=False)

    def note(self, text: str) -> None:
        """Print a stage's announcement of large work ahead, with the config's name."""
        self.progress.console.print(f"{self.label}: {text}", soft_wrap=True, markup=False)

    def count(self, what: str, done: int, total: int) -> None:
        """Show that ``done`` of ``total`` items of the current stage are finished."""
        text = f"{self.label}: {self.stage} {done}/{total} {what}"
        self.progress.update(self.bar, description=text)
        at = time.perf_counter() - self.started
        if not stderr.is_terminal and done and (done == total or at - self.last_line >= 10):
            self.last_line = at
            stderr.print(f"{text} (at {at:.0f} s)", markup=False)


def _headline(run_dir: Path) -> list[dict[str, str]]:
    """Return the report's headline rows (what this run measured), or [] before a report."""
    try:
        doc = json.loads((run_dir / "06_report" / "metrics.json").read_text())
    except (OSError, ValueError):
        return []
    return [r for r in doc.get("headline", []) if isinstance(r, dict) and "ours" in r]


@app.command()
@handle_errors
def status(
    config: ConfigArg,
    run_dir: RunDirOpt = None,
    input_path: Annotated[
        Path | None,
        typer.Option("--input", help="Raw logs (default from config).", callback=_absolute),
    ] = None,
    check: Annotated[
        bool, typer.Option("--check", help="Exit 1 when anything is stale or missing.")
    ] = False,
    set_: SetOpt = None,
    evaluate: EvaluateOpt = None,
    verify: VerifyOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Show each stage as up to date, stale (and why) or missing."""
    from lfdpipe.stages._manifest import set_full_verify
    from lfdpipe.stages.run import status as stage_status

    set_full_verify(verify)
    cfg = load(config, set_, evaluate)
    states = stage_status(cfg, run_dir or cfg.run_dir, input_path)
    if as_json:
        print_json([s.to_dict() for s in states])
    else:
        table = Table("stage", "state", "why", box=None)
        for s in states:
            table.add_row(
                s.stage, s.state, "; ".join(s.reasons[:4]) + (" ..." if len(s.reasons) > 4 else "")
            )
        console().print(table)
    if check and any(s.state not in ("up to date", "n/a") for s in states):
        raise typer.Exit(EXIT_FAILURE)


@app.command()
@handle_errors
def tasks(as_json: JsonOpt = False) -> None:
    """List the registered tasks (built in and from the lfdpipe.tasks entry points).

    Under each, the plugins its configs pick by name (the frame-skill family's cells,
    the reactive family's sensor kinds, layouts and demonstrators).
    """
    rows: list[dict[str, Any]] = []
    for name, target in registered_tasks().items():
        task = get_task(name)
        rows.append(
            {"task": name, "plugin": target, "stages": list(task.stages),
             "description": task.description, "plugins": task.plugins()}
        )  # fmt: skip
    if as_json:
        print_json(rows)
        return
    # plain lines: a plugin's module path is never cut to a terminal's width
    wide = max(len(r["task"]) for r in rows), max(len(r["plugin"]) for r in rows)
    for r in rows:
        sys.stdout.write(f"{r['task']:<{wide[0]}}  {r['plugin']:<{wide[1]}}  {r['description']}\n")
        for key, names in r["plugins"].items():
            sys.stdout.write(f"{'':<{wide[0]}}  {key}: {', '.join(names)}\n")


@app.command()
@handle_errors
def init(
    log: Annotated[
        Path,
        typer.Argument(
            help="A log of your robot (.mcap, rosbag2 folder, .bag, .csv).",
            show_default=False,
            callback=_absolute,
        ),
    ],
    family: Annotated[
        str,
        typer.Option(
            "--family", help="Task family: reactive (a mobile robot) or frame-skill (an arm)."
        ),
    ] = "reactive",
    out: Annotated[
        Path,
        typer.Option(
            "--out", help="The config file to write (never overwritten).", callback=_absolute
        ),
    ] = Path("my-robot.toml"),
    time: Annotated[
        str | None,
        typer.Option(
            "--time",
            help="A table's time column (default: one named time, t, timestamp, t_s, time_s "
            "or stamp, else the only column that increases row by row).",
            show_default=False,
        ),
    ] = None,
) -> None:
    """Write a commented starter config from what a log holds (topics by message type)."""
    from lfdpipe.tasks.frameskill import starter as frame_skill
    from lfdpipe.tasks.reactive import starter as reactive

    starters = {"reactive": reactive.starter_config, "frame-skill": frame_skill.starter_config}
    if family not in starters:
        raise fail(f"--family: unknown family {family!r}; known: {', '.join(starters)}", 2)
    if out.exists():
        raise InputError(f"{out}: exists; lfd init never overwrites a config (choose --out)")
    if time is not None and family != "reactive":
        raise fail("--time: only the reactive family's starter reads a table's time column", 2)
    text = reactive.starter_config(log, out, time) if time else starters[family](log, out)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    try:
        load_config(tmp)  # what is written must load
    except LfdError as exc:
        tmp.unlink()
        raise type(exc)(f"{str(exc).replace(str(tmp), str(out))} (not written)") from None
    tmp.replace(out)
    sys.stderr.write(f"wrote {out}: check the lines marked CHECK, then lfd run {out}\n")


def main() -> None:
    """Console-script entry point."""
    app()
