"""Process hygiene: pool workers that die with their parent, and stale temporaries of dead PIDs.

After ``kill -9`` of an ``lfd`` process its process-pool workers would be reparented to
init and run on; :func:`die_with_parent`, the pools' initializer, asks Linux to kill a
worker when its parent dies (``PR_SET_PDEATHSIG``). :func:`remove_stale` removes the
temporaries (``.v0003.tmp1234``, ``.02_extract.old-1234``) an interrupted process left,
once that process is gone.
"""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import signal
import sys
from pathlib import Path

__all__ = ["die_with_parent", "pid_alive", "remove_stale"]

_PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """Make the calling process receive SIGKILL when its parent dies (Linux; else nothing)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    except (OSError, AttributeError):  # pragma: no cover - no prctl: workers may outlive
        return


def pid_alive(pid: int) -> bool:
    """Whether a process with this PID exists."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, another user's
        return True
    return True


def remove_stale(folder: Path, pattern: str) -> list[Path]:
    """Remove the entries of ``folder`` matching ``pattern`` whose PID (group 1) is dead.

    ``pattern`` is a regular expression over the entry's name with the PID as its first
    group. Returns what was removed.
    """
    rx = re.compile(pattern)
    removed: list[Path] = []
    try:
        entries = list(folder.iterdir())
    except OSError:
        return removed
    for p in entries:
        m = rx.fullmatch(p.name)
        if m and int(m.group(1)) != os.getpid() and not pid_alive(int(m.group(1))):
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed
