"""Recordings of minutes at 1 kHz: the speed's smoothing window, a fraction of the duration, is
capped at :data:`~dsmotion.data.velocity.MAX_SPEED_WINDOW` samples (a 100 s recording asked for
10 001, whose filter gains took 1.6 GB; a 1000 s one would not have fitted in memory)."""

from __future__ import annotations

import numpy as np

from dsmotion.data.velocity import MAX_SPEED_WINDOW, smoothed_speed_and_noise
from dsmotion.learners import make_learner


def _slow_reach(
    T: float, rate: float, rest: float, seed: int
) -> tuple[np.ndarray, np.ndarray, float]:
    t = np.arange(int(round((T + 2 * rest) * rate)) + 1) / rate
    s = np.clip((t - rest) / T, 0.0, 1.0)
    mj = 10 * s**3 - 15 * s**4 + 6 * s**5
    start, goal = np.array([0.75, 0.1, 0.3]), np.array([0.5, 0.0, 0.12])
    x = start + mj[:, None] * (goal - start)
    x = x + np.random.default_rng(seed).normal(0, 2e-4, x.shape)
    peak = 1.875 * float(np.linalg.norm(goal - start)) / T
    return t, x, peak


def test_a_300_s_recording_at_1_khz_is_smoothed_within_the_cap() -> None:
    t, x, peak = _slow_reach(290.0, 1000.0, 5.0, 0)  # 300 001 samples: 30 001 asked
    speed, sigma = smoothed_speed_and_noise(t, x, 0.1)
    assert speed.shape == (t.size,) and np.all(np.isfinite(sigma))
    assert abs(speed.max() / peak - 1) < 0.02
    assert np.all(speed[t < 4.0] < 0.05 * peak)  # the rest is a rest (the window is 2.4 s)
    assert MAX_SPEED_WINDOW < 0.1 * t.size


def test_minutes_long_demonstrations_are_fitted() -> None:
    demos = [_slow_reach(T, 1000.0, 2.0, k)[:2] for k, T in enumerate((100.0, 90.0))]
    model = make_learner("linear").fit([x for _, x in demos], t=[t for t, _ in demos])
    v = model.velocity(np.array([0.7, 0.08, 0.25]))
    assert np.all(np.isfinite(v)) and np.linalg.norm(v) > 0
