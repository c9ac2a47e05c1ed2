"""dsmotion.data.velocity.savgol_filter_array against its oracle, scipy.signal.savgol_filter
(mode "interp"): the same values bit for bit, so that no velocity, speed or fit moved when the
package stopped importing scipy.signal (0.6-1.6 s of a process's first fit)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.signal import savgol_filter

from dsmotion.data.velocity import savgol_filter_array, savgol_velocity_array

CELLS = [
    (n, w, p)
    for n, w, p in itertools.product([5, 7, 16, 40, 1001], [5, 7, 15, 21, 101], [2, 3, 4])
    if w <= n and p < w
]


@pytest.mark.parametrize("n,w,p", CELLS)
def test_the_values_are_scipys_bit_for_bit(n: int, w: int, p: int) -> None:
    rng = np.random.default_rng(n * 1000 + w * 10 + p)
    for shape in ((n,), (n, 1), (n, 3)):
        x = rng.normal(size=shape).cumsum(axis=0) * 10.0 ** rng.uniform(-3, 3)
        for deriv, delta in ((0, 1.0), (1, 1.0), (1, 0.01), (1, 0.0137), (2, 0.01)):
            if deriv > p:
                continue
            ours = savgol_filter_array(x, w, p, deriv=deriv, delta=delta)
            ref = savgol_filter(x, w, p, deriv=deriv, delta=delta, axis=0, mode="interp")
            assert ours.shape == ref.shape
            assert np.array_equal(ours, ref), (shape, deriv, delta, np.max(np.abs(ours - ref)))


def test_the_velocities_on_uniform_and_jittered_times() -> None:
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.008, 0.012, 300))
    x = np.c_[np.sin(t), np.cos(2 * t), t**2]
    # jittered: the chain rule through the index derivatives of both filters
    dx = savgol_filter(x, 15, 3, deriv=1, axis=0, mode="interp")
    dt = savgol_filter(t, 15, 3, deriv=1, mode="interp")
    assert np.array_equal(savgol_velocity_array(t, x, 15, 3), dx / dt[:, None])
    tu = np.arange(300) * 0.01
    ref = savgol_filter(x, 15, 3, deriv=1, delta=0.01, axis=0, mode="interp")
    assert np.array_equal(savgol_velocity_array(tu, x, 15, 3), ref)
    # and they are velocities: d/dt sin(t) = cos(t) inside the window's accuracy
    v = savgol_velocity_array(tu, np.sin(tu)[:, None], 15, 3)[:, 0]
    assert np.max(np.abs(v - np.cos(tu))) < 1e-4


def test_the_filter_does_not_touch_its_input() -> None:
    x = np.arange(20.0).reshape(10, 2) ** 2
    keep = x.copy()
    savgol_filter_array(x, 5, 2, deriv=1)
    assert np.array_equal(x, keep)
