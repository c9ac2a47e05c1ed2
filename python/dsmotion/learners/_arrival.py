"""What criterion 1 of the acceptance check (:mod:`dsmotion.learners.acceptance`) allows: the time
from each demonstration's start, and the starts it is integrated from.

**Time.**  The check allows ``DEMO_TIME_FACTOR`` (2×) a demonstration's motion duration, but that
duration is measured (:func:`dsmotion.data.motion.motion_span_array`), and a measurement is
uncertain by what the data cannot resolve: about a sample period at either end, and an error that
grows with the position noise (the onset and the arrival are where the path leaves the noise
band of a rest).  On 1081 random minimum-jerk reaches through a via point (``benches/
random_recordings.py``'s generator, sets 10000–10399: 30 Hz–1 kHz, noise 0–2 % of the extent,
rests 0–1.5 s) the measured duration was at most 1.012× the true one for 95 % of noise-free
reaches, 1.044× at 0.2 % of noise, 1.069× at 1 % and 1.084× at 2 %.  A model that arrives at
1.98× a duration measured 6 % long arrives at 2.1× the true one, and the check passed such
models silently (``docs/realistic-data.md``, "Random recording sets").  So the time allowed is
``DEMO_TIME_FACTOR`` × the duration × (1 − m), with the margin

    m = min(MARGIN_CAP, MARGIN_FLOOR + SAMPLE_MARGIN · Δt / D + NOISE_MARGIN · σ / E),

Δt the median sample period, D the measured duration, σ the position noise of one coordinate
(:func:`dsmotion.data.motion.position_noise`) and E the demonstration's extent
(:func:`dsmotion.data.motion.relative_noise`).  It covers the measured duration's excess over the
true one on 90 % of those reaches (97.6 % without noise, 92 % at 1 %, 97.6 % at 2 %).  A LASA
demonstration (1000 samples, σ/E ≤ 1.5·10⁻⁵) gets m ≤ 0.7 %: 1.986× its duration.

**Starts.**  The arm is never put down exactly at a demonstration's start, and the recorded start
is itself off the true one by the noise.  A model can be slow on one side of a start (an LMDS fit
of two noisy 3-D reaches arrived at 1.66× from the recorded start and at 1.38–2.37× from twelve
starts within 1 % of the extent of it; from 1 % off LASA DoubleBendedLine[1]'s start an LMDS fit
was still 27 % of the extent away at 2× its duration).  So criterion 1 also integrates from the
``2 d`` points ``START_RADIUS`` (1 %, the goal tolerance) of the extent from each start, along ±
each axis (:func:`start_probes`), with the same allowed time: the model must arrive in time from
a start's neighbourhood, not from one point of it.  The learners' own demo-start checks
(:func:`dsmotion.learners.seds.frame._demo_check`: SEDS's repairs, LMDS's) integrate from the
same points with the same times, so that the repairs answer what the check asks.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dsmotion.data.motion import relative_noise

__all__ = [
    "MARGIN_CAP",
    "MARGIN_FLOOR",
    "NOISE_MARGIN",
    "SAMPLE_MARGIN",
    "START_RADIUS",
    "allowed_durations",
    "arrival_margins",
    "latest_probe_arrivals",
    "start_probes",
]

#: The margin's constant part (the noise-free measurement's own error, minimum-jerk law aside).
MARGIN_FLOOR = 0.005
#: Sample periods the measured duration may be long by (one at either end).
SAMPLE_MARGIN = 2.0
#: The margin per unit of relative position noise σ/E.
NOISE_MARGIN = 4.0
#: Distance of the probe starts from each demonstration's start, over the data's extent.
START_RADIUS = 0.01
#: Largest margin: at least 0.8 × the measured duration is always allowed twice.
MARGIN_CAP = 0.2


def arrival_margins(demos: Any, durations: np.ndarray) -> np.ndarray:
    """The margin m of each demonstration of ``demos`` (module docstring) given its measured
    motion duration ``durations[i]`` (seconds): criterion 1 allows ``2 · D · (1 − m)``."""
    out = np.empty(len(durations), dtype=np.float64)
    for i, (tr, dur) in enumerate(zip(demos, durations, strict=True)):
        period = float(np.median(np.diff(tr.times))) if tr.n_points > 1 else 0.0
        resolution = SAMPLE_MARGIN * period / float(dur) if dur > 0 else 0.0
        noise = NOISE_MARGIN * relative_noise(tr.times, tr.positions)
        out[i] = min(MARGIN_CAP, MARGIN_FLOOR + resolution + noise)
    return out


def allowed_durations(demos: Any, durations: np.ndarray) -> np.ndarray:
    """The durations criterion 1 allows ``DEMO_TIME_FACTOR`` times: each measured motion
    duration ``durations[i]`` less its margin, ``D (1 − m)`` (:func:`arrival_margins`)."""
    return np.asarray(durations, dtype=np.float64) * (1.0 - arrival_margins(demos, durations))


def start_probes(starts: np.ndarray, radius: float = START_RADIUS) -> tuple[np.ndarray, np.ndarray]:
    """``(points, owner)``: the ``2 d`` points ``radius`` from each row of ``starts`` (n, d) along
    ± each axis, in the order start 0 (+e₀, −e₀, +e₁, …), start 1, …, and the index of the start
    each belongs to.  ``starts`` and ``radius`` are in the same units."""
    starts = np.asarray(starts, dtype=np.float64)
    n, d = starts.shape
    steps = np.zeros((2 * d, d))
    steps[0::2][np.arange(d), np.arange(d)] = radius
    steps[1::2][np.arange(d), np.arange(d)] = -radius
    points = (starts[:, None, :] + steps[None, :, :]).reshape(n * 2 * d, d)
    return points, np.repeat(np.arange(n), 2 * d)


def latest_probe_arrivals(times: np.ndarray, owner: np.ndarray, n: int) -> list[float | None]:
    """Per start ``i < n``, the latest of the arrival ``times`` of its probes (``owner == i``,
    :func:`start_probes`), or None when one of them did not arrive (NaN)."""
    out: list[float | None] = []
    for i in range(n):
        t = times[owner == i]
        out.append(float(t.max(initial=0.0)) if np.all(np.isfinite(t)) else None)
    return out
