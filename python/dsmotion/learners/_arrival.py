"""What criterion 1 of the acceptance check (:mod:`dsmotion.learners.acceptance`) allows: the time
from each demonstration's start.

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
demonstration (1000 samples, σ/E ≤ 1.5·10⁻⁵) gets m ≤ 0.7 %: 1.986× its duration; of the
LASA bench's 180 fits (seds, diffeo, lmds, both protocols) one LMDS fit arrives inside it and now
warns.  The learners' own demo-start checks (SEDS's repairs, LMDS's) still allow 2×.

Not done (measured, 17 Dec 2026): integrating also from the ``2 d`` points 1 % of the extent
about each start, where a model can be slow on one side of a start (an LMDS fit of two noisy
3-D reaches arrived at 1.66× from the recorded start and at up to 2.37× from points within 1 %
of it).  In the check alone it turned 4 more LASA LMDS fits into FitWarnings; in the learners'
own demo-start checks too (so the repairs answer it) it changed 41 of the 120 LASA SEDS/LMDS
entries, with 3 warnings fewer and mixed means; it needs its tests on LASA fits redone first
(``docs/realistic-data.md`` §7.6).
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
    "arrival_margins",
]

#: The margin's constant part (the noise-free measurement's own error, minimum-jerk law aside).
MARGIN_FLOOR = 0.005
#: Sample periods the measured duration may be long by (one at either end).
SAMPLE_MARGIN = 2.0
#: The margin per unit of relative position noise σ/E.
NOISE_MARGIN = 4.0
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
