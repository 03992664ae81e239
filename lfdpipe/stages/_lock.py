"""One run folder, one writer: an advisory lock on ``<run_dir>/.lock`` while a stage writes.

Every command that writes a run folder (each stage, ``lfd fit``, ``lfd run``) holds an
exclusive ``flock`` on the folder's ``.lock`` file, which names the holder's PID. A
second writer exits at once with one line naming that PID, instead of the two
colliding on the stages' temporary folders. The lock is re-entrant within a process
(``lfd run`` holds it across its stages) and released when the command ends or its
process dies (the kernel drops a dead process's locks, so no stale lock survives).
"""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from lfdpipe.errors import InputError

__all__ = ["run_folder_lock", "LOCK_FILE"]

LOCK_FILE = ".lock"

_HELD: dict[Path, list[int]] = {}  # run folder -> [fd, depth]


@contextmanager
def run_folder_lock(run_dir: Path) -> Iterator[None]:
    """Hold the run folder's write lock for the duration of the block.

    Raises
    ------
    InputError
        When another process holds it, naming its PID.
    """
    key = run_dir.resolve()
    held = _HELD.get(key)
    if held is not None:
        held[1] += 1
        try:
            yield
        finally:
            held[1] -= 1
        return
    key.mkdir(parents=True, exist_ok=True)
    fd = os.open(key / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.read(fd, 32).decode(errors="replace").strip() or "?"
        os.close(fd)
        raise InputError(
            f"{key}: another lfd (PID {holder}) is writing this run folder; wait for it to "
            "finish or give this run its own --run-dir"
        ) from None
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    _HELD[key] = [fd, 1]
    try:
        yield
    finally:
        del _HELD[key]
        os.ftruncate(fd, 0)
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)
