"""The ``lfd`` command line: parse, load the config, call a stage, map errors to exit codes.

Exit codes: 0 ok, 1 bad input or failure (one line on stderr), 2 usage error, 3 finished
with some inputs skipped (``--keep-going``).
"""

from __future__ import annotations

import functools
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, ParamSpec, TypeVar

import typer
from rich.console import Console
from rich.table import Table

from lfdpipe import __version__
from lfdpipe.errors import LfdError

__all__ = ["app", "main"]

P = ParamSpec("P")
R = TypeVar("R")

EXIT_FAILURE = 1
EXIT_PARTIAL = 3

app = typer.Typer(
    name="lfd",
    help="lfdpipe: robot demonstration logs -> learned skills, proven in PyBullet.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)

stderr = Console(stderr=True, highlight=False)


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
    path: Annotated[Path, typer.Argument(help="A log file (.mcap).", show_default=False)],
    as_json: JsonOpt = False,
) -> None:
    """Show what a log holds: topics, types, counts, rates, start, end, duration."""
    from lfdpipe.io.info import info_from_path

    info = info_from_path(path)
    if as_json:
        print_json(info.to_dict())
        return
    out = Console(highlight=False)
    out.print(f"Files:         {info.path}")
    out.print(
        f"Format:        {info.format} (profile {info.profile or '-'}, {info.library or '-'})"
    )
    out.print(f"Duration:      {info.duration_s:.3f} s")
    out.print(f"Start:         {info.start_ns / 1e9:.6f} s")
    out.print(f"End:           {info.end_ns / 1e9:.6f} s")
    out.print(f"Messages:      {info.messages}")
    if info.truncated:
        out.print(f"[yellow]Truncated:     {info.error} (messages up to the break)[/yellow]")
    table = Table("topic", "type", "encoding", "count", "rate (Hz)", box=None)
    for t in info.topics:
        table.add_row(t.topic, t.msgtype, t.encoding, str(t.count), f"{t.rate_hz:.2f}")
    out.print(table)


def main() -> None:
    """Console-script entry point."""
    app()
