"""Jumps that no arm makes: the tracking glitches a learner must not fit.

A motion-capture system that loses a marker writes zeros or holds the last pose and then jumps
to the true one; a recorder that drops frames without their timestamps does the same.  The
step is then tens of times faster than the motion: a model fitted to it inherits the speed (its
speed limit is the data's peak) and the detour, and every check that compares it with the data
passes, because the data contain the glitch.  :func:`find_jumps` finds such steps so that
``fit`` can refuse them with the sample named (``dsmotion.learners._base``).

A step from sample i to i + 1 is a *jump* when its speed ‖x_{i+1} − x_i‖ / (t_{i+1} − t_i) is
more than :data:`JUMP_MULTIPLE` times the median step speed inside the motion
(:func:`dsmotion.data.motion.motion_span_array`; under the minimum-jerk law of Flash & Hogan
1985 the median speed of a reach is about 0.6 of its peak, so 10× the median is 6× the peak),
more than :data:`LOCAL_MULTIPLE` times the faster of the two steps beside it (a glitch starts
and ends abruptly; the fast first steps of an exponential approach to the goal, 15x its median
speed, are as fast as their neighbours), and its length more than :data:`JUMP_FLOOR` of the
extent (the largest side of the bounding box).  A step into or out of a one-sample spike
(without that sample the path moves less than half the step) is not one: the learners' own
measurements remove such spikes (:func:`dsmotion.data.motion.remove_spikes`).  White noise
does not make jumps: it raises the median step speed as much as any step's.  A dropout of the recorder whose timestamps are kept (a time gap) is not one
either: the speed across the gap is the motion's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from dsmotion.data.motion import motion_span_array

__all__ = ["JUMP_FLOOR", "JUMP_MULTIPLE", "LOCAL_MULTIPLE", "Jump", "find_jumps"]

#: A jump is faster than this multiple of the median step speed inside the motion ...
JUMP_MULTIPLE = 10.0
#: ... and than this multiple of the faster of the two steps beside it ...
LOCAL_MULTIPLE = 5.0
#: ... and longer than this fraction of the extent.
JUMP_FLOOR = 0.02


@dataclass(frozen=True)
class Jump:
    """One jump: the step from sample ``index`` to ``index + 1``."""

    index: int
    #: Its length (data units).
    length: float
    #: Its length over the extent (the largest side of the bounding box).
    fraction: float
    #: Its speed over the median step speed inside the motion.
    ratio: float


def find_jumps(times: Any, positions: Any) -> list[Jump]:
    """The jumps of one trajectory (module docstring), in the order of the samples; none for
    fewer than 5 samples or a trajectory that does not move.

    Parameters
    ----------
    times : array_like, shape (T,)
        Strictly increasing.
    positions : array_like, shape (T, d)
    """
    t = np.ascontiguousarray(times, dtype=np.float64)
    x = np.ascontiguousarray(positions, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if t.shape[0] < 5:
        return []
    u = x - x[0]
    ext = float(np.max(np.ptp(u, axis=0)))
    if not (ext > 0 and np.isfinite(ext)):
        return []
    u = u / ext  # in units of the extent
    steps = np.linalg.norm(np.diff(u, axis=0), axis=1)
    speed = steps / np.diff(t)
    a, b = motion_span_array(t, x, 0.1)
    inside = (t[1:] > a) & (t[:-1] < b)
    ref = float(np.median(speed[inside] if np.count_nonzero(inside) >= 3 else speed))
    if not ref > 0:
        return []
    near = np.maximum(np.r_[0.0, speed[:-1]], np.r_[speed[1:], 0.0])  # the steps beside it
    fast = (speed > JUMP_MULTIPLE * ref) & (speed > LOCAL_MULTIPLE * near)
    hits = np.flatnonzero(fast & (steps > JUMP_FLOOR))
    return [
        Jump(int(i), float(steps[i] * ext), float(steps[i]), float(speed[i] / ref))
        for i in hits
        if not _spike_step(u, int(i), float(steps[i]))
    ]


def _spike_step(u: np.ndarray, i: int, step: float) -> bool:
    """Whether the step from sample i to i + 1 goes into or out of a one-sample spike: without
    sample i, or without sample i + 1, the path moves less than half the step."""
    n = u.shape[0]
    skip_i = np.linalg.norm(u[i + 1] - u[i - 1]) if i >= 1 else np.inf
    skip_next = np.linalg.norm(u[i + 2] - u[i]) if i + 2 < n else np.inf
    return bool(min(skip_i, skip_next) < 0.5 * step)
