"""convergence_rate integrates core models in the core (``_core.integrate_rk4_to_goal``) and
anything else, or a run the core stops (a velocity turns non-finite), with NumPy: the rate is the
same number either way (results.json must not change)."""

from __future__ import annotations

import numpy as np
import pytest

from dsmotion import _core
from dsmotion.data import Demonstrations, Trajectory
from dsmotion.errors import InvalidInputError
from dsmotion.metrics import convergence as conv
from dsmotion.metrics import convergence_rate
from tests.fields import Linear


def _demos():
    t = np.linspace(0.0, 2.0, 101)
    trs = []
    for i, x0 in enumerate(((2.0, 1.0), (-1.0, 3.0))):
        P = np.asarray(x0)[None, :] * np.exp(-t)[:, None]
        trs.append(Trajectory(t, P, -P, f"exp{i}"))
    return Demonstrations(trs, goal=[0.0, 0.0], goal_tolerance=np.inf)


def _gmr(slope):
    """f(x) = slope · x, a one-component GMR (the core does not require it to be stable)."""
    A = np.asarray(slope, dtype=float)
    return _core.GMRModel([1.0], [[0.0, 0.0]], [np.eye(2)], [A], [[0.0, 0.0]])


def _numpy_rate(monkeypatch, model, demos, **kw):
    with monkeypatch.context() as m:
        m.setattr(conv, "_reached_in_core", lambda *a, **k: None)
        return convergence_rate(model, demos, **kw)


@pytest.mark.parametrize(
    "A",
    [
        [[-1.0, 0.0], [0.0, -1.0]],  # every start arrives
        [[-1.0, 0.0], [0.0, -0.3]],  # the slow axis: some arrive within the horizon, some not
        [[-1.0, 4.0], [-4.0, -0.4]],  # a spiral
        [[-1.0, 0.0], [0.0, 0.2]],  # a saddle: almost none arrive, none overflow
    ],
)
@pytest.mark.parametrize("adaptive", [True, False])
def test_core_and_numpy_give_the_same_rate(monkeypatch, A, adaptive):
    demos = _demos()
    model = _gmr(A)
    calls = []
    kernel = "integrate_dp_arrivals" if adaptive else "integrate_rk4_to_goal"
    real = getattr(_core, kernel)

    def spy(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(conv, "ADAPTIVE_REACH", adaptive)
    monkeypatch.setattr(_core, kernel, spy)
    got = convergence_rate(model, demos, n_starts=300, seed=3)
    assert calls, "the core kernel was not used for a core model"
    assert got == _numpy_rate(monkeypatch, model, demos, n_starts=300, seed=3)


def test_the_adaptive_reach_counts_the_flows_arrivals(monkeypatch):
    """f(x) = -a x arrives from x0 at t* = ln(‖x0‖/tol)/a exactly: with the horizon among those
    times, the adaptive reach counts exactly the starts with t* <= t_max (the ones within 1e-3 of
    it aside), as the fixed RK4 steps do."""
    demos, a, tol, t_max = _demos(), 0.7, 0.03, 6.0
    model = _gmr([[-a, 0.0], [0.0, -a]])
    starts = conv._random_starts(demos, 400, 1.5, tol, 5)
    t_star = np.log(np.linalg.norm(starts - demos.goal, axis=1) / tol) / a
    assert 0.2 < np.mean(t_star <= t_max) < 0.8  # the horizon splits the starts
    clear = np.abs(t_star - t_max) > 1e-3 * t_max
    for adaptive in (True, False):
        monkeypatch.setattr(conv, "ADAPTIVE_REACH", adaptive)
        got = conv._reached_in_core(model, starts, demos.goal, tol, t_max / 20, 20, "rk4")
        assert np.array_equal(got[clear], (t_star <= t_max)[clear]), adaptive


def test_mixed_rates_are_really_mixed():
    rate = convergence_rate(_gmr([[-1.0, 0.0], [0.0, -0.3]]), _demos(), n_starts=300, seed=3)
    assert 0.0 < rate < 1.0


def test_a_field_that_overflows_falls_back_to_the_numpy_definition(monkeypatch):
    model = _gmr([[-1.0, 0.0], [0.0, 200.0]])  # every start off the x axis overflows
    demos = _demos()
    starts = conv._random_starts(demos, 50, 1.5, 0.03, 0)
    with pytest.raises(InvalidInputError):
        _core.integrate_rk4_to_goal(model, starts, demos.goal, 0.03, 0.005, 2000, n_samples=1)
    got = convergence_rate(model, demos, n_starts=50)
    assert got == _numpy_rate(monkeypatch, model, demos, n_starts=50)
    assert got == 0.0


def test_python_models_and_euler_use_numpy(monkeypatch):
    def boom(*args, **kwargs):
        raise AssertionError("the core kernel must not be called")

    monkeypatch.setattr(_core, "integrate_rk4_to_goal", boom)
    assert convergence_rate(Linear(-np.eye(2)), _demos(), n_starts=20) == 1.0
    assert convergence_rate(_gmr(-np.eye(2)), _demos(), n_starts=20, method="euler") == 1.0
