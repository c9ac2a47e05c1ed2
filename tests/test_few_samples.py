"""Demonstrations of a handful of samples (a slow logger, a key-framed teach-in): six samples
of a 1.5–1.8 s reach.  They are fitted, not refused for a wrong reason: the noise estimate
needs :data:`~dsmotion.data.velocity.MIN_NOISE_SAMPLES` samples (on fewer the second differences
are the motion's own), a stop needs :data:`~dsmotion.data.glitches.STOP_MIN_SAMPLES` samples,
and SEDS's default K is capped at what the data support (an explicit K is not)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from dsmotion.data import Demonstrations
from dsmotion.data.glitches import find_stop
from dsmotion.data.velocity import MIN_NOISE_SAMPLES, smoothed_speed_and_noise
from dsmotion.errors import DemonstrationWarning, InvalidParameterError
from dsmotion.learners import make_learner


def _reach(T: float, n: int, side: float) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0.0, T, n)
    s = t / T
    mj = 10 * s**3 - 15 * s**4 + 6 * s**5
    start, goal = np.array([0.75, 0.1 * side, 0.3]), np.array([0.5, 0.0, 0.12])
    bump = np.sin(np.pi * mj)[:, None] * np.array([0.0, 0.08 * side, 0.05])
    return t, start + mj[:, None] * (goal - start) + bump


def _demos(n: int = 6) -> list[tuple[np.ndarray, np.ndarray]]:
    return [_reach(T, n, side) for T, side in ((1.5, 1.0), (1.8, -1.0), (1.6, 0.3))]


def test_few_samples_estimate_no_noise_and_keep_their_motion() -> None:
    for t, x in _demos(6):
        speed, sigma = smoothed_speed_and_noise(t, x, 0.1)
        assert np.all(sigma == 0) and speed.max() > 0.1
    # from MIN_NOISE_SAMPLES on, the noise is estimated again
    t, x = _reach(1.5, MIN_NOISE_SAMPLES, 1.0)
    assert smoothed_speed_and_noise(t, x, 0.1)[1].max() > 0


def test_no_stop_is_drawn_between_a_few_samples() -> None:
    for t, x in _demos(6):
        assert find_stop(t, x, (t[0], t[-1]), 0.3) is None
    # a real stop, densely sampled, is still found
    t1, x1 = _reach(1.5, 151, 1.0)
    hold = np.repeat(x1[75:76], 60, axis=0)
    t = np.r_[t1[:76], t1[75] + 0.01 * np.arange(1, 61), t1[76:] + 0.6]
    x = np.r_[x1[:76], hold, x1[76:]]
    assert find_stop(t, x, (t[0], t[-1]), 0.3) is not None


@pytest.mark.parametrize("method", ["linear", "diffeo", "seds"])
def test_six_samples_per_demonstration_are_fitted(method: str) -> None:
    demos = Demonstrations.from_arrays([x for _, x in _demos()], [t for t, _ in _demos()])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a poor shape may warn: six samples of a curve
        warnings.simplefilter("error", DemonstrationWarning)  # but no stop drawn between them
        learner = make_learner(method)
        model = learner.fit(demos)
    v = model.velocity_batch(np.array([[0.7, 0.05, 0.25]]))
    assert np.all(np.isfinite(v)) and np.linalg.norm(v) > 0
    if method == "seds":
        K = learner.result_.n_components
        assert 1 <= K <= 9  # 18 distinct training points: at most 9 components


def test_an_explicit_k_the_data_cannot_support_is_refused() -> None:
    demos = Demonstrations.from_arrays([x for _, x in _demos()], [t for t, _ in _demos()])
    with pytest.raises(InvalidParameterError, match=r"n_components.*at most 9"):
        make_learner("seds", n_components=12).fit(demos)
