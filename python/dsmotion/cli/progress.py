"""The command line's progress display: the tasks of :mod:`dsmotion._progress` as rich progress bars
on stderr.

Library code opens tasks (``with _progress.task("refining", total=n) as t: t.advance()``); while a
command runs, :func:`command_display` makes a :class:`RichDisplay` receive them. Nested tasks are
indented under the task that opened them and disappear when they end; a top-level task that
finishes leaves one line with its elapsed time. The bars are drawn only while a task runs, so the
command's own output between its tasks is not mixed with them, and only on a terminal: stdout keeps
the results, and a log file or a pipe gets no control characters.
"""

from __future__ import annotations

import contextlib
import sys
import threading
from collections.abc import Iterator
from typing import Any

from dsmotion import _progress

__all__ = ["RichDisplay", "command_display"]


class RichDisplay:
    """A :mod:`dsmotion._progress` display drawing rich progress bars (module docstring).

    Parameters
    ----------
    console : rich.console.Console, optional
        Where to draw (default: a stderr console).
    """

    def __init__(self, console: Any = None) -> None:
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            Progress,
            SpinnerColumn,
            TextColumn,
            TimeElapsedColumn,
        )

        self.console = console if console is not None else Console(stderr=True)
        self._progress = Progress(
            SpinnerColumn(finished_text="✓"),
            TextColumn("{task.description}"),
            BarColumn(bar_width=24),
            TextColumn("{task.fields[count]}", justify="right"),
            TimeElapsedColumn(),
            console=self.console,
            transient=True,
        )
        self._lock = threading.Lock()
        self._depth: dict[Any, int] = {}
        self._open: list[Any] = []  # the running tasks, innermost last
        self._started = False

    # --- the display protocol of dsmotion._progress --------------------------------------------
    def start(self, description: str, total: float | None) -> Any:
        with self._lock:
            depth = len(self._open)
            if not self._started:
                self._progress.start()
                self._started = True
            handle = self._progress.add_task(
                self._text(description, depth), total=total, count=_count(0, total)
            )
            self._depth[handle] = depth
            self._open.append(handle)
            return handle

    def advance(self, handle: Any, n: float = 1) -> None:
        with self._lock:
            if handle in self._depth:
                self._progress.advance(handle, n)
                task = self._progress.tasks[self._task_index(handle)]
                self._progress.update(handle, count=_count(task.completed, task.total))

    def update(self, handle: Any, description: str) -> None:
        with self._lock:
            depth = self._depth.get(handle)
            if depth is not None:
                self._progress.update(handle, description=self._text(description, depth))

    def stop(self, handle: Any) -> None:
        with self._lock:
            depth = self._depth.pop(handle, None)
            if depth is None:
                return
            if handle in self._open:
                self._open.remove(handle)
            task = self._progress.tasks[self._task_index(handle)]
            line = f"[green]✓[/green] {task.description.strip()} ({task.elapsed or 0.0:.1f} s)"
            self._progress.remove_task(handle)
            if not self._open and self._started:
                # Nothing runs: stop drawing, so that other output (or another bar) has the screen.
                self._progress.stop()
                self._started = False
            # A task that ends by an exception (sys.exc_info() is set while the task's ``finally``
            # runs) leaves no line: the command's error message says what happened.
            if depth == 0 and sys.exc_info()[0] is None:
                self.console.print(line, highlight=False)

    # --- helpers -------------------------------------------------------------------------------
    @staticmethod
    def _text(description: str, depth: int) -> str:
        return ("  " * depth + ("└ " if depth else "")) + description

    def _task_index(self, handle: Any) -> int:
        for i, t in enumerate(self._progress.tasks):
            if t.id == handle:
                return i
        raise KeyError(handle)  # pragma: no cover - every handle was added by start

    def close(self) -> None:
        """Stop drawing (the finished top-level tasks are printed once, then the bars go)."""
        with self._lock:
            if self._started:
                self._progress.stop()
                self._started = False
            self._depth.clear()
            self._open.clear()


def _count(done: float, total: float | None) -> str:
    """``"3/10"``, or ``"3"`` for a task of unknown length (``""`` before its first step)."""
    if total is None:
        return f"{done:g}" if done else ""
    return f"{done:g}/{total:g}"


@contextlib.contextmanager
def command_display(enabled: bool = True, console: Any = None) -> Iterator[RichDisplay | None]:
    """Show the progress of the library's tasks while the block runs.

    Parameters
    ----------
    enabled : bool
        False (``--no-progress``): no display.
    console : rich.console.Console, optional
        Default: stderr; nothing is drawn unless it is a terminal.
    """
    if console is None:
        from rich.console import Console

        console = Console(stderr=True)
    if not enabled or not console.is_terminal:
        yield None
        return
    display = RichDisplay(console)
    try:
        with _progress.displaying(display):
            yield display
    finally:
        display.close()
