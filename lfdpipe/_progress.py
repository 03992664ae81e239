"""Work counts of a long stage ("reproduce 7/28 scenes"), for whoever shows progress.

A stage or task wraps the items it works through in :func:`counted`; the command line
listens (:func:`listening`) and draws a bar on a terminal, or a line now and then in a
log. Nobody listening costs nothing. The count is of items finished: the tick after an
item comes when the loop asks for the next one.

Before work that a setting made large, a stage says how large with :func:`announce`
("extract: 8 episodes at 1000 Hz = 1.6 M samples"), so a slow run is explained at its
start rather than discovered at its end.
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Callable, Iterable, Iterator
from typing import TypeVar

__all__ = ["counted", "listening", "announce", "amount", "Sink", "Note"]

T = TypeVar("T")
#: what listens: (what is counted, done, total)
Sink = Callable[[str, int, int], None]

#: what hears an announcement: one line of text
Note = Callable[[str], None]

_SINK: contextvars.ContextVar[Sink | None] = contextvars.ContextVar(
    "lfdpipe_progress", default=None
)
_NOTE: contextvars.ContextVar[Note | None] = contextvars.ContextVar(
    "lfdpipe_announce", default=None
)


@contextlib.contextmanager
def listening(sink: Sink, note: Note | None = None) -> Iterator[None]:
    """Send the counts of every :func:`counted` loop inside the block to ``sink``.

    ``note`` hears every :func:`announce` inside the block.
    """
    token, note_token = _SINK.set(sink), _NOTE.set(note)
    try:
        yield
    finally:
        _SINK.reset(token)
        _NOTE.reset(note_token)


def announce(text: str) -> None:
    """Tell the listener, if any, of the large work a stage is about to do."""
    note = _NOTE.get()
    if note is not None:
        note(text)


def amount(n: float) -> str:
    """Return a count for a person: ``1.6 M``, ``130 k``, ``950``."""
    if n >= 1e6:
        return f"{n / 1e6:.1f} M"
    if n >= 1e4:
        return f"{n / 1e3:.0f} k"
    return f"{n:.0f}"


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
