"""The diagonal preconditioner of a SEDS fit's continuation and repairs
(learners/seds/fitting.py ``diagonal_scale``) and the rule for the further candidates
(``schedule.further_candidates``); issue 14, docs/seds.md §11."""

import numpy as np
import pytest

from dsmotion.data import load_lasa
from dsmotion.learners.seds import SEDS, fitting, lbfgsb, schedule
from dsmotion.learners.seds.objective import SEDSObjective


def _problem(K=4, seed=0):
    demos = load_lasa("Angle")
    X = np.vstack([tr.positions[::10] for tr in demos]) - demos.goal
    V = np.vstack([tr.velocities[::10] for tr in demos])
    X, V = X / X.std(), V / np.sqrt(np.mean(V**2))
    prob = SEDSObjective(X, V, K, "seds_error")
    rng = np.random.default_rng(seed)
    theta = 0.3 * rng.standard_normal(prob.size)
    theta[prob.slices["mu"]] = X[rng.choice(X.shape[0], K)].ravel()
    return prob, theta


def _exact_diagonal(prob, theta, h=1e-5):
    out = np.empty(theta.size)
    for i in range(theta.size):
        e = np.zeros(theta.size)
        e[i] = h
        out[i] = (prob.value_and_grad(theta + e)[1][i] - prob.value_and_grad(theta - e)[1][i]) / (
            2 * h
        )
    return out


def test_the_scale_follows_the_hessian_diagonal_and_is_deterministic():
    prob, theta = _problem()
    D, n_eval = fitting.diagonal_scale(prob, theta)
    per_component = prob.size // prob.K
    assert n_eval == 1 + fitting.SCALE_PROBES * per_component
    assert D.shape == theta.shape and np.all(D > 0) and np.median(D) == pytest.approx(1.0)
    exact = np.abs(_exact_diagonal(prob, theta))
    exact = np.maximum(exact, fitting.SCALE_FLOOR * np.median(exact))
    want = 1.0 / np.sqrt(exact)
    # the curvatures span orders of magnitude; the estimate gets them to a small factor
    assert np.ptp(np.log10(want)) > 1.5
    assert np.corrcoef(np.log(D), np.log(want))[0, 1] > 0.9
    again, _ = fitting.diagonal_scale(prob, theta)
    assert np.array_equal(D, again)


def test_a_non_finite_objective_gives_no_scale(monkeypatch):
    prob, theta = _problem()
    monkeypatch.setattr(prob, "value_and_grad", lambda th: (np.inf, np.zeros_like(th)))
    D, n_eval = fitting.diagonal_scale(prob, theta)
    assert D is None and n_eval == 1


def test_the_scaled_run_returns_theta_and_its_value():
    prob, theta = _problem()
    D, _ = fitting.diagonal_scale(prob, theta)
    th, val, res = fitting.minimize_lbfgs(prob, theta, 30, 1e-9, None, D)
    assert np.array_equal(res.x, th)
    assert val == pytest.approx(prob.value_and_grad(th)[0], rel=1e-12)
    assert val < prob.value_and_grad(theta)[0]


def _fit_value(monkeypatch, on, **kw):
    monkeypatch.setenv(schedule.PRECONDITION_ENV, "1" if on else "0")
    learner = SEDS(check_convergence=False, n_candidates=1, **kw)
    learner.fit(load_lasa("Angle"))
    return learner.result_.objective_value


def test_the_preconditioned_continuation_gets_further_in_the_same_iterations(monkeypatch):
    # Angle, the default K = 16: after the same 50 + 50 screening iterations, 150 further
    # iterations reach a lower J preconditioned than plain ones (docs/seds.md §11)
    plain = _fit_value(monkeypatch, False, max_iter=200)
    scaled = _fit_value(monkeypatch, True, max_iter=200)
    assert scaled < plain - 1e-3


def test_the_environment_switches_the_preconditioner_off(monkeypatch):
    scales = []
    original = fitting.minimize_lbfgs

    def recording(prob, theta0, max_iter, tol, max_slope=None, scale=None, callback=None):
        scales.append(scale is not None)
        return original(prob, theta0, max_iter, tol, max_slope, scale, callback)

    monkeypatch.setattr(fitting, "minimize_lbfgs", recording)
    kw = dict(n_components=3, max_iter=30, screen_iter=10)
    _fit_value(monkeypatch, True, **kw)
    assert scales == [False, False, True]  # screening plain, continuation scaled
    scales.clear()
    _fit_value(monkeypatch, False, **kw)
    assert scales == [False, False, False]
    assert schedule.preconditioned() is False


def test_further_candidates_follow_the_rule_and_the_environment(monkeypatch):
    monkeypatch.delenv(schedule.CANDIDATES_ENV, raising=False)
    assert schedule.further_candidates(1, True) and schedule.further_candidates(0, False)
    assert not schedule.further_candidates(0, True)
    monkeypatch.setenv(schedule.CANDIDATES_ENV, "rejected")  # measured, not the default (§11)
    assert not schedule.further_candidates(2, True)
    assert schedule.further_candidates(0, False) and schedule.further_candidates(3, False)


@pytest.mark.parametrize("case", ["seds", "quadratic"])
def test_the_lean_lbfgsb_loop_takes_scipys_iterates_bit_for_bit(monkeypatch, case):
    if case == "seds":
        prob, x0 = _problem()
        fun, budget = prob.value_and_grad, 60  # ends at the iteration cap
    else:
        rng = np.random.default_rng(3)
        Q = rng.standard_normal((30, 30))
        Q = Q @ Q.T / 30 + np.diag(np.logspace(-3, 2, 30))
        b = rng.standard_normal(30)

        def fun(x):
            g = Q @ x - b
            return 0.5 * float(x @ (g - b)), g

        x0, budget = np.zeros(30), 1000  # converges before the cap
    runs = {}
    for lean in (True, False):
        monkeypatch.setattr(lbfgsb, "LEAN", lean)
        runs[lean] = lbfgsb.minimize(fun, x0, budget, 1e-12, 1e-9, 20)
    a, b = runs[True], runs[False]
    assert np.array_equal(a.x, b.x) and a.fun == b.fun
    assert (a.nit, a.nfev, a.success, a.message) == (b.nit, b.nfev, b.success, b.message)
    assert a.success == (case == "quadratic")
