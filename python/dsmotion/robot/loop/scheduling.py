"""Real-time scheduling of a run: SCHED_FIFO priority, CPU affinity, the busy-wait window.

Applied only for ``realtime=True`` runs and restored afterwards; what could not be applied (no
permission, not Linux) is recorded as a ``scheduler`` event, never raised.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

from .config import ClockConfig

__all__ = ["enter_realtime", "leave_realtime", "spin_ns"]


def spin_ns(
    c: ClockConfig, period_ns: int, sched: tuple[Any, Any] | None, event: Callable[..., None]
) -> int:
    """The busy-wait window [ns]; under SCHED_FIFO capped at period − ``rt_min_sleep``."""
    spin = int(c.spin * 1e9)
    floor = period_ns - int(c.rt_min_sleep * 1e9)
    if sched is not None and sched[0] is not None and spin > floor:
        spin = max(0, floor)
        event("scheduler", f"spin capped at {spin * 1e-3:.0f} µs under SCHED_FIFO (rt_min_sleep)")
    return spin


def enter_realtime(c: ClockConfig, event: Callable[..., None]) -> tuple[Any, Any]:
    """Apply ``rt_priority`` (SCHED_FIFO) and ``cpu`` (affinity) for a real-time run; returns
    what to restore.  Failures (no permission, not Linux) are recorded as an event, not raised."""
    old_sched = old_aff = None
    if c.cpu is not None:
        try:
            old_aff = os.sched_getaffinity(0)
            os.sched_setaffinity(0, {int(c.cpu)})
            event("scheduler", f"pinned to CPU {c.cpu}")
        except (AttributeError, OSError, ValueError) as e:
            event("scheduler", f"could not pin to CPU {c.cpu}: {e}")
    if c.rt_priority is not None:
        try:
            old_sched = (os.sched_getscheduler(0), os.sched_getparam(0))
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(c.rt_priority)))
            event("scheduler", f"SCHED_FIFO priority {c.rt_priority}")
        except (AttributeError, OSError, ValueError) as e:
            old_sched = None
            event("scheduler", f"could not set SCHED_FIFO priority {c.rt_priority}: {e}")
    return (old_sched, old_aff)


def leave_realtime(saved: tuple[Any, Any]) -> None:
    """Restore the scheduler and the affinity saved by :func:`enter_realtime`."""
    old_sched, old_aff = saved
    try:
        if old_sched is not None:
            os.sched_setscheduler(0, old_sched[0], old_sched[1])
        if old_aff is not None:
            os.sched_setaffinity(0, old_aff)
    except (AttributeError, OSError, ValueError):
        pass
