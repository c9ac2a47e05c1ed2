"""The benchmark's progress: jobs done out of jobs to do, and what just finished.

Under the command line (a :mod:`dsmotion._progress` display is active) the benchmark reports
through :func:`dsmotion._progress.task`, like every other long step, so there is one display;
called from a script with ``progress=True`` and no display, it draws its own rich progress bar on
stderr (or on the ``console`` given).
"""

from __future__ import annotations

import contextlib
from typing import Any

from dsmotion import _progress

__all__ = ["BenchProgress"]


class BenchProgress:
    """Progress of ``total`` steps: :meth:`advance` one with a text, :meth:`note` a text,
    :meth:`close` at the end (also as a context manager)."""

    def __init__(self, enabled: bool, total: int, console: Any = None, label: str = "LASA") -> None:
        self._bar: Any = None
        self._bar_task: Any = None
        self._stack = contextlib.ExitStack()
        self._task: _progress.Task | None = None
        if not enabled or total == 0:
            return
        if _progress._display() is not None:
            self._task = self._stack.enter_context(_progress.task(f"{label}: starting", total))
            self._label = label
            return
        self._start_bar(total, console, label)

    def _start_bar(self, total: int, console: Any, label: str) -> None:
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self._bar = Progress(
            TextColumn(f"[bold]{label}[/bold]"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TextColumn("eta"),
            TimeRemainingColumn(),
            TextColumn("{task.description}"),
            console=console if console is not None else Console(stderr=True),
            transient=False,
        )
        self._bar.start()
        self._bar_task = self._bar.add_task("starting", total=total)

    def advance(self, text: str) -> None:
        """One step done; ``text`` says which."""
        if self._task is not None:
            self._task.describe(f"{self._label}: {text}")
            self._task.advance()
        elif self._bar is not None:
            self._bar.update(self._bar_task, advance=1, description=text)

    def note(self, text: str) -> None:
        """Say what is going on, without a step."""
        if self._task is not None:
            self._task.describe(f"{self._label}: {text}")
        elif self._bar is not None:
            self._bar.update(self._bar_task, description=text)

    def close(self) -> None:
        """Stop showing the progress."""
        self._stack.close()
        self._task = None
        if self._bar is not None:
            self._bar.stop()
            self._bar = None

    def __enter__(self) -> BenchProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
