"""Tests of dsmotion.rollout with tiny pure-NumPy models (no compiled core)."""

from __future__ import annotations

import numpy as np
import pytest

from dsmotion.errors import InvalidInputError
from dsmotion.rollout import (
    BatchRollout,
    Rollout,
    rollout,
    rollout_at_times_batch,
    rollout_batch,
    time_agnostic_rollout,
    time_agnostic_rollout_batch,
)
from dsmotion.typing import VectorField
from tests.fields import Constant, Linear


class Quadratic:
    """f(x) = x², blows up in finite time (t = 1 from x = 1)."""

    def velocity(self, x):
        return x * x

    def velocity_batch(self, X):
        return X * X


STABLE = Linear(-np.eye(2))
UNSTABLE = Linear(np.eye(2))


def test_models_satisfy_protocol():
    assert isinstance(STABLE, VectorField)
    assert not isinstance(object(), VectorField)


def test_rk4_matches_exponential():
    x0 = np.array([3.0, -1.0])
    r = rollout(STABLE, x0, dt=0.01, n_steps=200)
    assert isinstance(r, Rollout)
    assert (
        r.positions.shape == (201, 2) and r.times.shape == (201,) and r.velocities.shape == (201, 2)
    )
    exact = x0[None, :] * np.exp(-r.times)[:, None]
    assert np.max(np.abs(r.positions - exact)) < 1e-8
    np.testing.assert_allclose(r.velocities, -r.positions)
    assert r.reached_goal is None
    assert not r.positions.flags.writeable


def test_euler_is_geometric():
    r = rollout(STABLE, [1.0, 2.0], dt=0.1, n_steps=10, method="euler")
    expected = np.array([1.0, 2.0])[None, :] * (0.9 ** np.arange(11))[:, None]
    np.testing.assert_allclose(r.positions, expected, rtol=1e-13)


def test_t_max_sets_number_of_steps():
    r = rollout(STABLE, [1.0, 0.0], dt=0.1, t_max=1.0)
    assert r.positions.shape[0] == 11
    assert r.times[-1] == pytest.approx(1.0)


def test_goal_stops_rollout():
    r = rollout(STABLE, [1.0, 1.0], dt=0.01, n_steps=10_000, goal=[0.0, 0.0], tol=1e-2)
    assert r.reached_goal is True
    assert np.linalg.norm(r.final) <= 1e-2
    assert np.linalg.norm(r.positions[-2]) > 1e-2
    assert r.n_points < 10_001


def test_default_tolerance_is_relative_to_start():
    r = rollout(STABLE, [100.0, 0.0], dt=0.01, n_steps=5000, goal=[0.0, 0.0])
    assert r.reached_goal is True
    assert np.linalg.norm(r.final) <= 1e-3 * 100.0


def test_unstable_never_reaches_goal():
    r = rollout(UNSTABLE, [0.1, 0.0], dt=0.01, n_steps=500, goal=[0.0, 0.0], tol=1e-3)
    assert r.reached_goal is False
    assert r.n_points == 501


def test_divergence_stops_before_non_finite():
    r = rollout(Quadratic(), [1.0], dt=0.01, n_steps=1000)
    assert np.all(np.isfinite(r.positions))
    assert r.n_points < 1001


def test_adaptive_matches_exponential_and_stops_at_event():
    x0 = np.array([2.0, 0.5])
    r = rollout(STABLE, x0, dt=0.05, n_steps=100, method="adaptive", rtol=1e-10, atol=1e-12)
    exact = x0[None, :] * np.exp(-r.times)[:, None]
    assert np.max(np.abs(r.positions - exact)) < 1e-7
    r = rollout(STABLE, x0, dt=0.05, t_max=50.0, method="adaptive", goal=[0, 0], tol=1e-2)
    assert r.reached_goal is True
    assert np.linalg.norm(r.final) == pytest.approx(1e-2, rel=1e-4)
    assert r.times[-1] == pytest.approx(np.log(np.linalg.norm(x0) / 1e-2), rel=1e-3)


def test_times_sampling_and_step_cap():
    t = np.array([0.0, 0.1, 0.3, 0.35, 1.0])
    x0 = np.array([1.0, -2.0])
    exact = x0[None, :] * np.exp(-t)[:, None]
    r = rollout(STABLE, x0, times=t)
    assert r.positions.shape == (5, 2)
    np.testing.assert_array_equal(r.times, t)
    coarse = np.max(np.abs(r.positions - exact))
    fine = np.max(np.abs(rollout(STABLE, x0, dt=0.01, times=t).positions - exact))
    assert fine < coarse and fine < 1e-9
    ad = rollout(STABLE, x0, times=t, method="adaptive", rtol=1e-10, atol=1e-12)
    assert np.max(np.abs(ad.positions - exact)) < 1e-8
    # With times, a goal only sets the flag; all samples are returned.
    r = rollout(STABLE, x0, times=t, goal=[0, 0], tol=10.0)
    assert r.reached_goal is True and r.n_points == 5


def test_batch_matches_single_rollouts_and_freezes():
    X0 = np.array([[1.0, 0.0], [0.0, 5.0], [-3.0, 2.0]])
    br = rollout_batch(STABLE, X0, dt=0.02, n_steps=300)
    assert isinstance(br, BatchRollout)
    P, reached = br
    assert P.shape == (3, 301, 2) and reached is None
    for i in range(3):
        np.testing.assert_allclose(
            P[i], rollout(STABLE, X0[i], dt=0.02, n_steps=300).positions, rtol=1e-12
        )
    P, reached = rollout_batch(STABLE, X0, dt=0.02, n_steps=300, goal=[0, 0], tol=0.5)
    assert reached.tolist() == [True, True, True]
    for i in range(3):
        k = int(np.argmax(np.linalg.norm(P[i], axis=1) <= 0.5))
        assert np.all(P[i, k:] == P[i, k])  # frozen after reaching


def test_batch_unstable_and_divergent_rows():
    P, reached = rollout_batch(
        UNSTABLE, [[0.1, 0.1], [1.0, 0.0]], dt=0.01, n_steps=200, goal=[0, 0], tol=1e-3
    )
    assert not reached.any()
    P, reached = rollout_batch(
        Quadratic(), [[1.0], [-1.0]], dt=0.01, n_steps=500, goal=[0.0], tol=1e-3
    )
    assert np.all(np.isfinite(P))
    assert not reached.any()


def test_rollout_at_times_batch_matches_single():
    times = [np.linspace(0, 1, 11), np.array([0.0, 0.2, 0.7])]
    X0 = np.array([[1.0, 1.0], [2.0, -1.0]])
    out = rollout_at_times_batch(STABLE, X0, times)
    assert [o.shape for o in out] == [(11, 2), (3, 2)]
    for o, t, x0 in zip(out, times, X0):
        np.testing.assert_allclose(o, rollout(STABLE, x0, times=t).positions, rtol=1e-12)


def test_time_agnostic_rollout_hand_computed():
    P = time_agnostic_rollout(Constant([3.0, 4.0]), [0.0, 0.0], [5.0, 10.0])
    np.testing.assert_allclose(P, [[0, 0], [3, 4], [9, 12]])
    # zero velocity: the state does not move
    P = time_agnostic_rollout(Constant([0.0, 0.0]), [1.0, 1.0], [1.0, 2.0])
    np.testing.assert_array_equal(P, [[1, 1], [1, 1], [1, 1]])
    P = time_agnostic_rollout_batch(
        Constant([1.0, 0.0]), [[0, 0], [1, 1]], [[1.0, 1.0], [2.0, 0.0]]
    )
    np.testing.assert_allclose(P[1], [[1, 1], [3, 1], [3, 1]])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(dt=0.1), "exactly one of n_steps and t_max"),
        (dict(dt=0.1, n_steps=3, t_max=1.0), "exactly one of n_steps and t_max"),
        (dict(n_steps=3), "dt is required"),
        (dict(dt=-1.0, n_steps=3), "dt must be a positive"),
        (dict(dt=0.1, n_steps=-1), "n_steps must be an int"),
        (dict(dt=0.1, n_steps=3, method="leapfrog"), "method must be one of"),
        (dict(dt=0.1, n_steps=3, tol=1e-3), "tol was given without a goal"),
        (dict(dt=0.1, n_steps=3, goal=[0.0, 0.0, 0.0]), r"goal must have shape \(2,\)"),
        (dict(times=[0.0, 0.2, 0.1]), "strictly increasing"),
        (dict(times=[0.0, 1.0], n_steps=3), "either times or n_steps"),
    ],
)
def test_rollout_bad_arguments(kwargs, match):
    with pytest.raises(InvalidInputError, match=match):
        rollout(STABLE, [1.0, 0.0], **kwargs)


def test_rollout_bad_start_and_model():
    with pytest.raises(InvalidInputError, match="x0 contains NaN"):
        rollout(STABLE, [np.nan, 0.0], dt=0.1, n_steps=2)
    with pytest.raises(InvalidInputError, match="object has no velocity"):
        rollout(object(), [1.0, 0.0], dt=0.1, n_steps=2)

    class OnlySingle:
        def velocity(self, x):
            return -x

    with pytest.raises(InvalidInputError, match="OnlySingle has no velocity_batch"):
        rollout(OnlySingle(), [1.0, 0.0], dt=0.1, n_steps=2)
    with pytest.raises(InvalidInputError, match=r"X0 must have shape \(n, d\)"):
        rollout_batch(STABLE, [1.0, 0.0], dt=0.1, n_steps=2)
    with pytest.raises(InvalidInputError, match="method must be one of"):
        rollout_batch(STABLE, [[1.0, 0.0]], dt=0.1, n_steps=2, method="adaptive")
    with pytest.raises(InvalidInputError, match="step_lengths must be finite and >= 0"):
        time_agnostic_rollout(STABLE, [1.0, 0.0], [1.0, -1.0])
