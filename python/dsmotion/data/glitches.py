"""Recording defects a learner must not fit: jumps no arm makes, velocities that are not the
positions' (:func:`velocity_mismatch`), a recording that leaves the goal it reached
(:func:`left_goal`); and one it fits but cannot reproduce: a stop away from the goal
(:func:`find_stop`).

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
does not make jumps: it raises the median step speed as much as any step's.  A dropout of the
recorder whose timestamps are kept (a time gap) is not one either: the speed across the gap is
the motion's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.ndimage import maximum_filter1d, minimum_filter1d

from dsmotion.data.motion import motion_span_array, position_noise
from dsmotion.data.preprocess import equal_arc_points
from dsmotion.data.velocity import DEFAULT_POLYORDER, DEFAULT_WINDOW, savgol_velocity_array

__all__ = [
    "JUMP_FLOOR",
    "JUMP_MULTIPLE",
    "LOCAL_MULTIPLE",
    "SCALE_LIMIT",
    "Jump",
    "angle_wrap",
    "find_jumps",
    "find_stop",
    "left_goal",
    "own_estimate",
    "velocity_mismatch",
]

#: A jump is faster than this multiple of the median step speed inside the motion ...
JUMP_MULTIPLE = 10.0
#: ... and than this multiple of the faster of the two steps beside it ...
LOCAL_MULTIPLE = 5.0
#: ... and longer than this fraction of the extent.
JUMP_FLOOR = 0.02


def _median(y: np.ndarray) -> float:
    """``numpy.median`` of a finite 1-D array, by ``numpy.partition`` (a tenth of the cost on the
    few hundred values here; the same value: the middle one, or the mean of the two)."""
    n = y.shape[0]
    k = n // 2
    if n % 2:
        return float(np.partition(y, k)[k])
    p = np.partition(y, (k - 1, k))
    return float((p[k - 1] + p[k]) / 2.0)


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


def find_jumps(times: Any, positions: Any, span: tuple[float, float] | None = None) -> list[Jump]:
    """The jumps of one trajectory (module docstring), in the order of the samples; none for
    fewer than 5 samples or a trajectory that does not move.

    Parameters
    ----------
    times : array_like, shape (T,)
        Strictly increasing.
    positions : array_like, shape (T, d)
    span : (float, float), optional
        The motion's span, if the caller has it
        (``dsmotion.data.motion.motion_span_array(times, positions, 0.1)``).
    """
    t = np.ascontiguousarray(times, dtype=np.float64)
    x = np.ascontiguousarray(positions, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if t.shape[0] < 5:
        return []
    d = np.diff(x, axis=0)
    steps = np.sqrt(np.einsum("ij,ij->i", d, d))
    speed = steps / np.diff(t)
    a, b = motion_span_array(t, x, 0.1) if span is None else span
    inside = speed[(t[1:] > a) & (t[:-1] < b)]
    ref = _median(inside if inside.size >= 3 else speed)
    if not (ref > 0 and float(np.max(speed)) > JUMP_MULTIPLE * ref):
        return []  # (the common case: no step is fast enough, nothing more to measure)
    ext = float(np.max(np.ptp(x, axis=0)))
    if not (ext > 0 and np.isfinite(ext)):
        return []
    near = np.maximum(np.r_[0.0, speed[:-1]], np.r_[speed[1:], 0.0])  # the steps beside it
    fast = (speed > JUMP_MULTIPLE * ref) & (speed > LOCAL_MULTIPLE * near)
    hits = np.flatnonzero(fast & (steps > JUMP_FLOOR * ext))
    return [
        Jump(int(i), float(steps[i]), float(steps[i] / ext), float(speed[i] / ref))
        for i in hits
        if not _spike_step(x, int(i), float(steps[i]))
    ]


def _spike_step(u: np.ndarray, i: int, step: float) -> bool:
    """Whether the step from sample i to i + 1 goes into or out of a one-sample spike: without
    sample i, or without sample i + 1, the path moves less than half the step."""
    n = u.shape[0]
    skip_i = np.linalg.norm(u[i + 1] - u[i - 1]) if i >= 1 else np.inf
    skip_next = np.linalg.norm(u[i + 2] - u[i]) if i + 2 < n else np.inf
    return bool(min(skip_i, skip_next) < 0.5 * step)


#: Given velocities whose typical speed is more than this factor from that of the positions'
#: own derivative are not the positions' (a unit: cm/s or mm/s with m, per millisecond, per
#: minute; velocities estimated from noisy positions are up to 9x, the noise's).
SCALE_LIMIT = 30.0
#: The derivative is a central difference over this fraction of the duration (a baseline long
#: against the noise of a 1 kHz recording, short against the motion).
BASELINE_FRACTION = 0.04
#: ... on at most this many samples of the motion, those faster than this fraction of its
#: fastest.
PROBE_SAMPLES, PROBE_SPEED = 200, 0.2


def velocity_mismatch(
    times: Any, positions: Any, velocities: Any, span: tuple[float, float] | None = None
) -> tuple[float, float] | None:
    """(scale, cosine) of given ``velocities`` against the positions' own derivative, or None
    when there is too little motion to tell: ``scale`` the median given speed over the median
    derivative speed, ``cosine`` the median cosine of the angle between them, over the samples
    of the motion (:func:`dsmotion.data.motion.motion_span_array`) whose derivative is above
    :data:`PROBE_SPEED` of its largest.  The derivative is (x_{i+h} − x_{i−h}) / (t_{i+h} −
    t_{i−h}), h :data:`BASELINE_FRACTION` of the duration: velocities that are the positions'
    give a scale near 1 and a cosine near 1 (LASA's: 0.95–1.0 and 1.0), velocities in another
    unit a scale far from 1, velocities of the wrong sign or of a reversed recording a cosine
    near −1.  ``span``: as in :func:`find_jumps`."""
    t = np.ascontiguousarray(times, dtype=np.float64)
    x = np.ascontiguousarray(positions, dtype=np.float64)
    v = np.ascontiguousarray(velocities, dtype=np.float64)
    if x.ndim == 1:
        x, v = x[:, None], v.reshape(-1, 1)
    n = t.shape[0]
    if n < 5:
        return None
    h = max(1, int(round(BASELINE_FRACTION * (n - 1))))
    if 2 * h >= n:
        return None
    a, b = motion_span_array(t, x, 0.1) if span is None else span
    lo, hi = max(h, int(np.searchsorted(t, a))), min(n - h, int(np.searchsorted(t, b, "right")))
    if hi - lo < 3:
        return None
    idx = np.arange(lo, hi, (hi - lo) // PROBE_SAMPLES + 1)
    ahead, behind = idx + h, idx - h
    est = (np.take(x, ahead, axis=0) - np.take(x, behind, axis=0)) / (
        np.take(t, ahead) - np.take(t, behind)
    )[:, None]
    e = np.sqrt(np.einsum("ij,ij->i", est, est))
    top = float(np.max(e))
    if not (top > 0 and np.isfinite(top)):
        return None
    keep = e >= PROBE_SPEED * top
    if np.count_nonzero(keep) < 3:
        return None
    e, g, est = e[keep], np.take(v, idx[keep], axis=0), est[keep]
    gn = np.sqrt(np.einsum("ij,ij->i", g, g))
    if not np.all(np.isfinite(gn)):
        return None  # (the containers refuse non-finite velocities)
    scale = _median(gn) / _median(e)
    cos = np.einsum("ij,ij->i", g, est) / np.maximum(gn * e, np.finfo(float).tiny)
    return scale, _median(cos)


def own_estimate(times: Any, positions: Any, velocities: Any) -> bool:
    """Whether ``velocities`` are the package's own estimate from the positions (the default
    Savitzky-Golay differentiation of :meth:`Demonstrations.from_arrays`, or ``numpy.gradient``),
    tested at three interior samples to 1e-9: such velocities are the positions' by construction
    (on a noisy 1 kHz recording their median speed is up to 9x the motion's: the noise's)."""
    t = np.ascontiguousarray(times, dtype=np.float64)
    x = np.ascontiguousarray(positions, dtype=np.float64)
    v = np.ascontiguousarray(velocities, dtype=np.float64)
    if x.ndim == 1:
        x, v = x[:, None], v.reshape(-1, 1)
    n, h = t.shape[0], DEFAULT_WINDOW // 2
    if n < DEFAULT_WINDOW + 2:
        return True  # too short to tell, and too short to matter
    lo, hi = h, n - h - 1  # samples whose window is whole
    probes = (lo + (hi - lo) // 4, (lo + hi) // 2, hi - (hi - lo) // 4)
    scale = float(np.max(np.abs(v))) + np.finfo(float).tiny

    def close(est: np.ndarray, i: int) -> bool:
        return bool(np.all(np.abs(est - v[i]) <= 1e-9 * scale))

    sg = all(
        close(
            savgol_velocity_array(
                t[i - h : i + h + 1], x[i - h : i + h + 1], DEFAULT_WINDOW, DEFAULT_POLYORDER
            )[h],
            i,
        )
        for i in probes
    )
    if sg:
        return True
    return all(close(np.gradient(x[i - 1 : i + 2], t[i - 1 : i + 2], axis=0)[1], i) for i in probes)


#: A demonstration within this fraction of the extent of the goal has reached it (the acceptance
#: check's goal tolerance), or within :data:`NOISE_MULTIPLE` √d σ of it (σ the position noise) ...
ARRIVE_FRACTION = 0.01
#: ... and has left it again when a run of at least :data:`LEAVE_SAMPLES` later samples (and
#: 5 % of them) is farther than this fraction of the extent from it, and than twice
#: :data:`NOISE_MULTIPLE` √d σ (a spike, or white noise at the goal, is no departure).
LEAVE_FRACTION, LEAVE_SAMPLES = 0.1, 3
NOISE_MULTIPLE = 4.0
#: With times given, it has reached the goal only when it slows there, between its arrival and
#: its departure, below this fraction of its peak speed (central differences over
#: :data:`PASS_WINDOW` of its duration on each side): a path that passes near the goal at speed
#: and comes back (an overshoot) is one a dynamical system can follow.
PASS_SPEED, PASS_WINDOW = 0.25, 0.02


def left_goal(
    positions: Any,
    goal: Any,
    extent: float,
    noise: float | None = None,
    times: Any = None,
) -> tuple[int, int, float] | None:
    """``(i, j, r)`` when a demonstration reaches the goal and leaves it again: i its first sample
    within the arrival radius of ``goal``, j its farthest sample after i, at distance r, in a run
    of samples beyond the departure radius (:data:`ARRIVE_FRACTION`, :data:`LEAVE_FRACTION`);
    else None.

    A dynamical system ẋ = f(x) with its equilibrium at the goal cannot leave it (f(x*) = 0):
    the part after i is one that no such model reproduces (a recording of two reaches in one,
    start-goal-start-goal, was fitted to the first reach and judged against it alone).  ``noise``
    is the position noise σ (:func:`~dsmotion.data.motion.position_noise`), estimated when None.
    With ``times``, a pass near the goal at speed is no arrival (:data:`PASS_SPEED`)."""
    x = np.ascontiguousarray(positions, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if not (extent > 0 and np.isfinite(extent)) or x.shape[0] < 5:
        return None
    sigma = position_noise(x) if noise is None else float(noise)
    noise = NOISE_MULTIPLE * math.sqrt(x.shape[1]) * sigma
    d = x - np.asarray(goal, dtype=np.float64)
    dist = np.sqrt(np.einsum("ij,ij->i", d, d))
    near = dist <= max(ARRIVE_FRACTION * extent, noise)
    t = None if times is None else np.asarray(times, dtype=np.float64)
    start = 0
    while True:
        arrived = np.flatnonzero(near[start:])
        if arrived.size == 0:
            return None
        i = start + int(arrived[0])
        far = dist[i:] > max(LEAVE_FRACTION * extent, 2.0 * noise)
        if np.count_nonzero(far) < LEAVE_SAMPLES:
            return None
        # the longest run of departed samples
        edges = np.flatnonzero(np.diff(np.r_[0, far.astype(np.int8), 0]))
        runs = edges[1::2] - edges[::2]
        if int(np.max(runs)) < max(LEAVE_SAMPLES, int(0.05 * far.size)):
            return None
        if t is None or _slows_between(t, x, i, i + int(edges[0])):
            j = i + int(np.argmax(dist[i:]))
            return i, j, float(dist[j])
        start = i + int(edges[1])  # a pass at speed: the next arrival after its first departure


def _slows_between(t: np.ndarray, x: np.ndarray, i: int, j: int) -> bool:
    """Whether the speed from sample i to j (its arrival and its first departed sample) falls
    below :data:`PASS_SPEED` of the peak, both by central differences over :data:`PASS_WINDOW`
    of the duration on each side (noise averages out over the window)."""
    n = t.size
    h = max(1, int(round(PASS_WINDOW * (n - 1))))
    if n < 2 * h + 1:
        return True
    step = np.linalg.norm(x[2 * h :] - x[: -2 * h], axis=1) / (t[2 * h :] - t[: -2 * h])
    lo, hi = max(i - h, 0), min(max(j - h, i - h + 1), step.size)  # centres i..j-1
    if hi <= lo:
        return True
    return bool(np.min(step[lo:hi]) <= PASS_SPEED * np.max(step))


#: A stop is a stretch of at least this fraction of the motion's duration ...
STOP_FRACTION = 0.15
#: ... inside a box whose sides are at most this fraction of the extent (or :data:`STOP_NOISE`
#: σ/√m, σ the position noise and m the samples of the running mean below) ...
STOP_BOX, STOP_NOISE = 0.02, 6.0
#: ... at least this fraction of the extent from the demonstration's end and from its start.
STOP_AWAY = 0.1
#: The motion is resampled at this many times, evenly, to look for stops, after a running mean
#: over this fraction of its duration.
STOP_GRID, STOP_SMOOTH = 400, 0.05
#: A stop is seen in at least this many samples: on fewer (a motion of a few samples, where
#: :data:`STOP_FRACTION` of it holds fewer), interpolation alone would draw one.
STOP_MIN_SAMPLES = 5


def find_stop(
    times: Any,
    positions: Any,
    span: tuple[float, float],
    extent: float,
    noise: float | None = None,
) -> tuple[float, float, float] | None:
    """``(t0, t1, r)`` when a demonstration stops on its way: from ``t0`` to ``t1`` (at least
    :data:`STOP_FRACTION` of its motion ``span``, rests excluded) its running mean over
    :data:`STOP_SMOOTH` of the span stays inside a box of sides :data:`STOP_BOX` × ``extent`` (or
    :data:`STOP_NOISE` σ/√m, ``noise`` the position noise σ, estimated when None, m the samples
    averaged), at distance ``r`` (at least :data:`STOP_AWAY` × ``extent``) from its
    last sample and as far from its first; else None.  The first such stop.

    A dynamical system ẋ = f(x) has one equilibrium, the goal: it passes a point where the
    demonstration stopped without stopping there.  A recording of a reach, a grasp and a
    retreat ends at the retreat, whose end becomes the goal; the grasp is such a stop.  Resampled
    at :data:`STOP_GRID` times (interpolated), so the cost does not grow with the rate."""
    t = np.asarray(times, dtype=np.float64)
    x = np.ascontiguousarray(positions, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    a, b = float(span[0]), float(span[1])
    if not (extent > 0 and np.isfinite(extent) and b > a):
        return None
    if STOP_FRACTION * np.count_nonzero((t >= a) & (t <= b)) < STOP_MIN_SAMPLES:
        return None
    if noise is None:
        noise = position_noise(x)
    # a running mean over STOP_SMOOTH of the motion first: its noise is σ/√m
    step = (t[-1] - t[0]) / (t.size - 1)  # the mean step: m need not be exact
    m = int(min(x.shape[0], max(1, round(STOP_SMOOTH * (b - a) / step))))
    if m > 1:
        c = np.zeros((x.shape[0] + 1, x.shape[1] + 1))
        np.cumsum(np.column_stack([t - t[0], x]), axis=0, out=c[1:])
        s = (c[m:] - c[:-m]) / m
        t_s, x_s = s[:, 0] + t[0], s[:, 1:]
    else:
        x_s, t_s = x, t
    w = math.ceil(STOP_FRACTION * (STOP_GRID - 1)) + 1
    tg = np.linspace(a, b, STOP_GRID)
    xg = np.column_stack([np.interp(tg, t_s, x_s[:, k]) for k in range(x.shape[1])])
    box = max(STOP_BOX * extent, STOP_NOISE * float(noise) / math.sqrt(m))
    # the box of the window of w samples from k: a running max and min centred at k + w // 2
    hi = maximum_filter1d(xg, w, axis=0, mode="nearest")[w // 2 : w // 2 + STOP_GRID - w + 1]
    lo = minimum_filter1d(xg, w, axis=0, mode="nearest")[w // 2 : w // 2 + STOP_GRID - w + 1]
    side = np.max(hi - lo, axis=1)
    still = side <= box
    if not still.any():
        return None
    centre = xg[w // 2 : w // 2 + still.size]
    away = STOP_AWAY * extent
    r_end = np.linalg.norm(centre - x[-1], axis=1)
    r_start = np.linalg.norm(centre - x[0], axis=1)
    hit = np.flatnonzero(still & (r_end > away) & (r_start > away))
    if hit.size == 0:
        return None
    k0 = k1 = int(hit[0])
    while k1 + 1 < still.size and still[k1 + 1]:
        k1 += 1
    return float(tg[k0]), float(tg[k1 + w - 1]), float(r_end[k0])


#: A jump is an angle's wrap when one coordinate's step is within this fraction of a turn
#: (2π rad or 360°) and carries this share of the step's length.
WRAP_TOLERANCE, WRAP_SHARE = 0.05, 0.95


def angle_wrap(step: Any) -> tuple[int, str] | None:
    """``(k, unit)`` when the step ``step`` (x_{i+1} − x_i, shape (d,)) of a jump is an angle
    wrapping at ±π or ±180°: its coordinate k moves by a turn (2π rad or 360°, within
    :data:`WRAP_TOLERANCE`) and carries :data:`WRAP_SHARE` of its length; ``unit`` is
    ``"rad"`` or ``"deg"``.  Else None.  An orientation recorded as an angle (a yaw, Euler
    angles) jumps by a turn where it wraps, and a dynamical system cannot follow that."""
    v = np.asarray(step, dtype=np.float64).reshape(-1)
    k = int(np.argmax(np.abs(v)))
    a = abs(float(v[k]))
    if not a >= WRAP_SHARE * float(np.linalg.norm(v)):
        return None
    for turn, unit in ((2.0 * math.pi, "rad"), (360.0, "deg")):
        if abs(a - turn) <= WRAP_TOLERANCE * turn:
            return k, unit
    return None


#: Two demonstrations start together when their starts are within this fraction of the extent,
#: and part when their paths are then farther apart than this fraction (symmetric Hausdorff).
TOGETHER_FRACTION, PARTING_FRACTION = 0.02, 0.25
#: Points of each path (by arc length) for the Hausdorff distance.
PARTING_POINTS = 100


def parting_paths(
    starts: Any, paths: list[Any], extent: float
) -> tuple[int, int, float, float] | None:
    """``(a, b, r, h)`` for the pair of demonstrations that start together (``starts`` within
    :data:`TOGETHER_FRACTION` × ``extent``, r apart) and whose paths part farthest, by h (the
    symmetric Hausdorff distance of the paths, at least :data:`PARTING_FRACTION` × ``extent``);
    else None.  A dynamical system has one path from each point: from a start shared by
    demonstrations that go different ways (a home pose, left in three directions) its
    reproduction follows one of them or passes between them.  Only pairs whose starts are close
    are compared, so the cost is that of the starts for most sets."""
    S = np.asarray(starts, dtype=np.float64)
    if not (extent > 0 and np.isfinite(extent)) or S.shape[0] < 2:
        return None
    gap = np.linalg.norm(S[:, None, :] - S[None, :, :], axis=2)
    best = None
    for a, b in zip(*np.nonzero(np.triu(gap <= TOGETHER_FRACTION * extent, 1)), strict=True):
        A = equal_arc_points(np.asarray(paths[a], dtype=np.float64), PARTING_POINTS)
        B = equal_arc_points(np.asarray(paths[b], dtype=np.float64), PARTING_POINTS)
        D = np.linalg.norm(A[:, None, :] - B[None, :, :], axis=2)
        h = float(max(D.min(axis=1).max(), D.min(axis=0).max()))
        if h >= PARTING_FRACTION * extent and (best is None or h > best[3]):
            best = (int(a), int(b), float(gap[a, b]), h)
    return best
