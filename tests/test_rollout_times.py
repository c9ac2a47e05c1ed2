"""``rollout_at_times_batch`` steps all rows at once while they all have steps left (no per-row
bookkeeping): the samples are those of the row-by-row loop it replaces, bit for bit, for rows of
different lengths, a row that diverges, and sub-steps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dsmotion.data import load_lasa
from dsmotion.rollout import rollout_at_times_batch
from dsmotion.rollout.checks import batch_fn, explicit_step
from tests.fields import Linear


def reference(model, X0, times_list, method="rk4", max_step=None):
    """The former loop: each row's sample written one row at a time."""
    X = np.array(X0, dtype=float)
    N, d = X.shape
    lengths = np.array([len(t) for t in times_list])
    K = int(lengths.max()) - 1
    H = np.zeros((N, max(K, 0)))
    for i, t in enumerate(times_list):
        H[i, : len(t) - 1] = np.diff(t)
    f = batch_fn(model, d)
    out = [np.empty((len(t), d)) for t in times_list]
    for i in range(N):
        out[i][0] = X[i]
    alive = np.ones(N, dtype=bool)
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(K):
            idx = np.flatnonzero((lengths - 1 > k) & alive)
            if idx.size:
                h = H[idx, k][:, None]
                m = 1 if max_step is None else max(int(math.ceil(h.max() / max_step - 1e-9)), 1)
                Y = X[idx]
                for _ in range(m):
                    Y = explicit_step(f, Y, h / m, method)
                ok = np.all(np.isfinite(Y), axis=1)
                X[idx[ok]] = Y[ok]
                alive[idx[~ok]] = False
            for j in np.flatnonzero(lengths - 1 > k):
                out[j][k + 1] = X[j]
    return out


class Blowup:
    """f(x) = x², component-wise: rows far enough out overflow to inf within the horizon."""

    def velocity_batch(self, X):
        return np.asarray(X) ** 2

    def velocity(self, x):
        return np.asarray(x) ** 2


def _same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.shape == y.shape
        assert np.array_equal(x, y, equal_nan=True)


@pytest.mark.parametrize("method", ["rk4", "euler"])
@pytest.mark.parametrize("max_step", [None, 0.004])
def test_the_same_samples_as_the_row_by_row_loop(method, max_step):
    demos = load_lasa("Angle")[[0, 1, 2]]
    model = Linear(np.array([[-1.0, 2.0], [-2.0, -1.0]]))
    times = [tr.times for tr in demos]
    times[1] = times[1][:600]  # rows of different lengths
    times[2] = times[2][:1] if max_step else times[2]  # and one with a single sample
    X0 = demos.starts()
    got = rollout_at_times_batch(model, X0, times, method, max_step)
    _same(got, reference(model, X0, times, method, max_step))


def test_a_diverging_row_keeps_its_last_finite_state_as_before():
    X0 = np.array([[0.1, 0.1], [3.0, 2.0], [-0.5, 0.2]])
    times = [np.linspace(0.0, 2.0, 200)] * 3
    got = rollout_at_times_batch(Blowup(), X0, times)
    _same(got, reference(Blowup(), X0, times))
    assert np.all(np.isfinite(got[1])) and not np.array_equal(got[1][-1], got[0][-1])
