"""Progress reports from long work (fits, evaluations, simulations) to whoever displays them.

Library code reports; it never prints.  A long step opens a task and advances it::

    from dsmotion import _progress

    with _progress.task("refining the chain", total=maxiter) as t:
        for i in range(maxiter):
            ...
            t.advance()

Without a display (the default, e.g. in a user's script or a test) a task costs one attribute
lookup per call and shows nothing.  The command line installs a display for the duration of a
command with :func:`displaying`, which draws tasks as a rich progress bar on stderr, nested tasks
included, so stdout keeps only the results.  A display is any object with ``start(description,
total) -> handle``, ``advance(handle, n)``, ``update(handle, description)`` and ``stop(handle)``.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator
from typing import Any

__all__ = ["Task", "displaying", "task"]

_state = threading.local()


def _display() -> Any:
    return getattr(_state, "display", None)


class Task:
    """A running task: :meth:`advance` by steps, :meth:`describe` to change the text."""

    __slots__ = ("_display", "_handle")

    def __init__(self, display: Any, handle: Any) -> None:
        self._display = display
        self._handle = handle

    def advance(self, n: float = 1) -> None:
        if self._display is not None:
            self._display.advance(self._handle, n)

    def describe(self, description: str) -> None:
        if self._display is not None:
            self._display.update(self._handle, description)


@contextlib.contextmanager
def task(description: str, total: float | None = None) -> Iterator[Task]:
    """A task shown by the active display (if any) while the ``with`` block runs."""
    display = _display()
    if display is None:
        yield Task(None, None)
        return
    handle = display.start(description, total)
    try:
        yield Task(display, handle)
    finally:
        display.stop(handle)


@contextlib.contextmanager
def displaying(display: Any) -> Iterator[None]:
    """Make ``display`` receive the tasks of this thread while the block runs (``None``: none)."""
    previous = _display()
    _state.display = display
    try:
        yield
    finally:
        _state.display = previous
