"""Where per-episode work runs: this machine's process pool, or a Dask cluster.

``[executor]`` (or ``--executor``, ``--scheduler`` on the command line) chooses:

- ``kind = "local"`` (the default): a process pool of ``workers`` processes on this
  machine (``workers = 1``: in the calling process);
- ``kind = "dask"``: tasks submitted to a ``dask.distributed`` cluster - the scheduler at
  ``scheduler`` (``tcp://host:8786``), or, when none is given, a ``LocalCluster`` of
  ``workers`` single-threaded worker processes started for the stage and stopped after.

Results come back in submission order whichever executor ran them, and each task is a
pure function of its inputs, so the outputs are byte-identical (tested on the sample
data). A worker that dies mid-task has its task run again elsewhere (the scheduler
reschedules the work of a lost worker, up to ``distributed.scheduler.allowed-failures``
times); the work functions write only under the stage's temporary folder and clear their
own part of it before they start, so a retried episode keeps nothing of the attempt that
died. The workers must see the run folder at the same path (a ``LocalCluster`` does; on a
cluster, a shared volume - see docs/fleet.md).

Which executor ran a stage is not part of its up-to-date check: it changes where the
work runs, not what it computes.
"""

from __future__ import annotations

import atexit
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from typing import Any, TypeVar

from lfdpipe._procs import die_with_parent
from lfdpipe._progress import counted
from lfdpipe.errors import InputError
from lfdpipe.sections import ExecutorConfig

__all__ = ["ExecutorConfig", "map_ordered", "EXECUTORS"]

T = TypeVar("T")
R = TypeVar("R")

EXECUTORS = ("local", "dask")


def map_ordered(
    fn: Callable[[T], R],
    items: Sequence[T],
    ex: ExecutorConfig,
    what: str,
    workers: int | None = None,
) -> list[R]:
    """Return ``[fn(x) for x in items]``, run by ``ex``; progress counted as ``what``.

    ``workers`` overrides ``ex.workers`` for the local pool (a stage's own setting, such
    as ``ingest.workers``). ``fn`` and the items must pickle (module-level functions,
    dataclasses).

    Raises
    ------
    InputError
        When the dask executor is asked for and ``distributed`` is not installed, or its
        scheduler cannot be reached.
    """
    if ex.kind == "dask":
        return _dask_map(fn, items, ex, what)
    n = ex.workers if workers is None else workers
    if n <= 1 or len(items) <= 1:
        return [fn(x) for x in counted(list(items), what)]
    with ProcessPoolExecutor(max_workers=n, initializer=die_with_parent) as pool:
        return list(counted(pool.map(fn, items), what, len(items)))


#: The LocalCluster this process started, by worker count: reused by every stage of a
#: run (starting one takes seconds), closed when the process exits.
_LOCAL: dict[int, tuple[Any, Any]] = {}


def _close_local() -> None:
    for cluster, client in _LOCAL.values():
        client.close()
        cluster.close()
    _LOCAL.clear()


@contextmanager
def _client(ex: ExecutorConfig) -> Iterator[Any]:
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise InputError(
            "executor.kind = 'dask' needs dask.distributed (pip install 'lfdpipe[dask]')"
        ) from None
    if ex.scheduler:
        try:
            client = Client(ex.scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise InputError(
                f"executor.scheduler = {ex.scheduler!r}: cannot reach the dask scheduler ({exc})"
            ) from None
        with client:
            yield client
        return
    if ex.workers not in _LOCAL:
        # one thread per worker (the numerical code is single-threaded by policy); no
        # dashboard: the cluster listens on the loopback only
        keep = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
        env = {k: os.environ[k] for k in keep if k in os.environ}
        try:
            cluster = LocalCluster(
                n_workers=ex.workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                dashboard_address=None, silence_logs=40, env=env or None,
            )  # fmt: skip
        except (RuntimeError, OSError) as exc:
            raise InputError(f"executor: cannot start a dask LocalCluster ({exc})") from None
        if not _LOCAL:
            atexit.register(_close_local)
        _LOCAL[ex.workers] = (cluster, Client(cluster))
    yield _LOCAL[ex.workers][1]


def _dask_map(fn: Callable[[T], R], items: Sequence[T], ex: ExecutorConfig, what: str) -> list[R]:
    from dask.distributed import as_completed

    if not items:
        return []
    with _client(ex) as client:
        futures = client.map(fn, list(items), pure=False)
        order = {f.key: i for i, f in enumerate(futures)}
        out: list[Any] = [None] * len(futures)
        for fut in counted(as_completed(futures), what, len(futures)):
            out[order[fut.key]] = fut.result()
        return out
