"""Work counts of a long stage ("reproduce 7/28 scenes"), for whoever shows progress.

A stage or task wraps the items it works through in :func:`counted`; the command line
listens (:func:`listening`) and draws a bar on a terminal, or a line now and then in a
log. Nobody listening costs nothing. The count is of items finished: the tick after an
item comes when the loop asks for the next one.
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Callable, Iterable, Iterator
from typing import TypeVar

__all__ = ["counted", "listening", "Sink"]

T = TypeVar("T")
#: what listens: (what is counted, done, total)
Sink = Callable[[str, int, int], None]

_SINK: contextvars.ContextVar[Sink | None] = contextvars.ContextVar(
    "lfdpipe_progress", default=None
)


@contextlib.contextmanager
def listening(sink: Sink) -> Iterator[None]:
    """Send the counts of every :func:`counted` loop inside the block to ``sink``."""
    token = _SINK.set(sink)
    try:
        yield
    finally:
        _SINK.reset(token)


def counted(items: Iterable[T], what: str, total: int | None = None) -> Iterator[T]:
    """Yield ``items``, telling the listener how many of them are done (``what``: "scenes").

    ``total`` is needed when ``items`` has no length (a pool's results).
    """
    sink = _SINK.get()
    n = total if total is not None else len(items)  # type: ignore[arg-type]
    if sink is not None:
        sink(what, 0, n)
    for i, item in enumerate(items):
        yield item
        if sink is not None:
            sink(what, i + 1, n)
