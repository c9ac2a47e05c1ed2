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


def test_seds_thins_the_slow_samples_of_long_recordings_only() -> None:
    from types import SimpleNamespace

    from dsmotion.data import Demonstrations, load_lasa
    from dsmotion.learners.seds.training import SLOW_CAP, _blocks, training_data

    p = SimpleNamespace(subsample="auto", max_points=1000, slow_fraction=0.2)
    demos = [_slow_reach(T, 1000.0, 2.0, k) for k, T in enumerate((100.0, 90.0))]
    d = Demonstrations.from_arrays([x for _, x, _ in demos], [t for t, _, _ in demos])
    X, _, w, _, step = training_data(d, np.asarray(d.goal), p)
    assert X.shape[0] <= 1.02 * SLOW_CAP * p.max_points  # 121 157 before the cap
    # every sample is still represented: the raw weights are the samples' counts
    for tr in d:
        speed = np.linalg.norm(tr.velocities, axis=1)
        ii, wts = _blocks(speed, step, 0.2, int(SLOW_CAP * 1000 * tr.n_points / 194002))
        assert wts.sum() == tr.n_points and np.all(np.diff(ii) > 0)
        full_ii, full_w = _blocks(speed, step, 0.2)
        assert ii.size < full_ii.size and full_w.sum() == tr.n_points
    # LASA keeps what it kept: the cap does not bind
    lasa = load_lasa("Angle")
    Xa = training_data(lasa, np.asarray(lasa.goal), p)[0]
    q = SimpleNamespace(**{**vars(p), "subsample": 7})  # the auto step, with no cap
    assert Xa.shape == training_data(lasa, np.asarray(lasa.goal), q)[0].shape
