"""Atomic file writing shared by every module that writes files (data, plots, benchmark results).

The content goes to a temporary file in the target's folder, is flushed and fsync'ed, then moved
over the target with :func:`os.replace`; on any error the temporary file is removed and the previous
target, if any, is left untouched. (Model files are written the same way by the Rust core.)

Permissions: :func:`tempfile.mkstemp` creates its file with mode 0600, which :func:`os.replace`
would carry over to the target. The written file instead gets the mode a plain
``open(path, "w")`` gives: ``0666 & ~umask`` for a new file, the previous file's mode when it
replaces one.
"""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO


def current_umask() -> int:
    """The process's umask, read without changing it where the OS allows (Linux ``/proc``)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    old = os.umask(0o022)  # elsewhere: set and restore (not thread-safe, but brief)
    os.umask(old)
    return old


def _target_mode(path: Path) -> int:
    try:
        st = os.stat(path)
    except OSError:
        return 0o666 & ~current_umask()
    if stat.S_ISREG(st.st_mode):
        return stat.S_IMODE(st.st_mode)
    return 0o666 & ~current_umask()


def atomic_write(path: Path, write: Callable[[IO[bytes]], None]) -> None:
    """Call ``write(fh)`` on a binary temporary file, then move it to ``path``.

    The folder must exist (callers decide whether to create it). The file gets mode
    ``0666 & ~umask``, or the mode of the file it replaces."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    mode = _target_mode(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), mode)
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def atomic_write_text(path: Path, text: str) -> None:
    """Write UTF-8 text atomically (see :func:`atomic_write`)."""
    data = text.encode("utf-8")
    atomic_write(path, lambda fh: fh.write(data))
