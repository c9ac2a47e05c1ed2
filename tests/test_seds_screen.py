"""The convergence check's adaptive screen (learners/seds/repair.py, docs/seds.md §11): when the
core's Dormand–Prince pair brings every start to the goal well within the horizon, the RK4 run is
skipped; otherwise RK4 integrates every start, so the verdicts and the failed paths' samples are
those of RK4."""

import numpy as np
import pytest

from dsmotion import _core
from dsmotion.data import load_lasa
from dsmotion.learners import _convergence
from dsmotion.learners.seds import SEDS, repair
from dsmotion.learners.seds import learner as seds_learner


def _slow_axis_field():
    """ẋ = A x with rates 1 and 0.02: starts off the slow axis by more than a few tolerances do
    not arrive within the horizon of 20."""
    return _core.LinearDS(np.array([[-1.0, 0.0], [0.0, -0.02]]), np.zeros(2))


def _starts(n=200, seed=3):
    rng = np.random.default_rng(seed)
    S = rng.uniform(-1.0, 1.0, size=(n, 2))
    S[:40, 1] *= 1e-3  # near the fast axis: these arrive
    return S


@pytest.mark.parametrize("n_steps", [400, 2000, 8000])
def test_screened_reach_is_rk4_from_every_start_bit_for_bit(n_steps):
    model, S, goal = _slow_axis_field(), _starts(), np.zeros(2)
    tol, dt = 0.01, 20.0 / n_steps
    want_r, want_s = _convergence.reach_goal(model, S, goal, tol, dt, n_steps, n_samples=8)
    got_r, got_s = repair._box_reach(model, S, goal, tol, dt, n_steps)
    assert 0 < want_r.sum() < S.shape[0]  # the case under test: some arrive, some do not
    np.testing.assert_array_equal(got_r, want_r)
    assert got_s.shape == want_s.shape
    assert np.array_equal(got_s, want_s)


def test_late_arrivals_are_left_to_rk4(monkeypatch):
    """A start arriving after SCREEN_MARGIN × the horizon sends every start to RK4 (its verdict
    is RK4's); starts arriving well before it do not."""
    model, goal = _core.LinearDS(-np.eye(2), np.zeros(2)), np.zeros(2)
    tol = 0.01
    # ‖x(t)‖ = r0 e^{-t}: arrival at ln(r0/tol); horizon 10
    early = np.array([[tol * np.exp(2.0), 0.0], [0.0, tol * np.exp(5.0)]])
    late = np.vstack([early, [[tol * np.exp(9.5), 0.0]]])
    seen = []
    real = repair.reach_goal

    def spy(model, starts, *args, **kw):
        seen.append(np.array(starts))
        return real(model, starts, *args, **kw)

    monkeypatch.setattr(repair, "reach_goal", spy)
    reached, samples = repair._box_reach(model, early, goal, tol, 0.01, 1000)
    assert reached.tolist() == [True, True] and samples.shape == (0, 8, 2) and not seen
    reached, samples = repair._box_reach(model, late, goal, tol, 0.01, 1000)
    assert reached.tolist() == [True, True, True] and samples.shape == (0, 8, 2)
    assert len(seen) == 1 and np.array_equal(seen[0], late)


def test_the_screen_stops_at_a_failing_first_part_and_sees_one_in_the_rest(monkeypatch):
    """The first SCREEN_FIRST starts go to the pair first: a failing one there sends every start
    to RK4 without the rest being integrated by the pair; one failing only among the rest is
    seen too."""
    model, goal = _slow_axis_field(), np.zeros(2)
    S = _starts(40)[:40]  # near the fast axis: all arrive
    slow = np.array([[0.0, 0.9]])  # on the slow axis: does not arrive by the horizon of 20
    calls = []
    real = _core.integrate_dp_arrivals

    def spy(model, starts, *args, **kw):
        calls.append(np.asarray(starts).shape[0])
        return real(model, starts, *args, **kw)

    monkeypatch.setattr(repair._core, "integrate_dp_arrivals", spy)
    monkeypatch.setattr(repair, "SCREEN_FIRST", 10)
    for starts, want_calls in ((np.vstack([slow, S]), [10]), (np.vstack([S, slow]), [10, 31])):
        calls.clear()
        want = _convergence.reach_goal(model, starts, goal, 0.01, 0.01, 2000, n_samples=8)
        got = repair._box_reach(model, starts, goal, 0.01, 0.01, 2000)
        assert calls == want_calls
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
        assert not got[0].all()
    calls.clear()
    assert repair._box_reach(model, S, goal, 0.01, 0.01, 2000)[0].all() and calls == [10, 30]


def test_no_rk4_step_when_every_start_arrives(monkeypatch):
    model, goal = _core.LinearDS(-np.eye(2), np.zeros(2)), np.zeros(2)
    S = _starts(50)

    def fail(*args, **kw):
        raise AssertionError("RK4 should not run")

    monkeypatch.setattr(repair, "reach_goal", fail)
    reached, samples = repair._box_reach(model, S, goal, 0.01, 0.01, 2000)
    assert reached.all() and reached.dtype == bool and samples.shape == (0, 8, 2)


def test_screen_off_and_numpy_path_run_rk4_from_every_start(monkeypatch):
    model, S, goal = _slow_axis_field(), _starts(30), np.zeros(2)
    calls = []
    real = repair.reach_goal

    def spy(model, starts, *args, **kw):
        calls.append(starts.shape[0])
        return real(model, starts, *args, **kw)

    monkeypatch.setattr(repair, "reach_goal", spy)
    monkeypatch.setattr(repair, "DP_SCREEN", False)
    repair._box_reach(model, S, goal, 0.01, 0.01, 2000)
    monkeypatch.setattr(repair, "DP_SCREEN", True)
    monkeypatch.setattr(_convergence, "USE_CORE", False)
    repair._box_reach(model, S, goal, 0.01, 0.01, 2000)
    assert calls == [30, 30]


def test_a_fit_with_repairs_is_the_same_with_and_without_the_screen(monkeypatch):
    """A fit whose check fails (too few iterations for a clean field; one repair round) gives the
    same parameters bit for bit with the screen on and off."""
    demos = load_lasa("Line")
    X, _ = demos.stacked()
    rounds = []
    real = seds_learner.check_and_repair

    def spy(*args, **kw):
        model, check = real(*args, **kw)
        rounds.append(check["rounds"])
        return model, check

    monkeypatch.setattr(seds_learner, "check_and_repair", spy)
    out = []
    for flag in (False, True):
        monkeypatch.setattr(repair, "DP_SCREEN", flag)
        learner = SEDS(n_components=5, n_restarts=1, max_iter=60, repair_iter=30, n_candidates=1)
        out.append(np.asarray(learner.fit(demos).velocity_batch(X)))
    assert rounds[0] == rounds[1] and rounds[0] >= 1
    assert np.array_equal(out[0], out[1])


@pytest.mark.parametrize("n_steps", [400, 2000])
def test_a_massive_failure_repairs_from_the_first_starts_unless_final(n_steps):
    """When the pair finds at least MASSIVE_FAILURE of the first SCREEN_FIRST starts failing, a
    round that is not the last runs RK4 on those starts only: their verdicts and failed paths are
    RK4's from all of them, bit for bit.  The last round (``final``), and a round with fewer
    failures, integrate every start."""
    model, goal = _slow_axis_field(), np.zeros(2)
    tol, dt = 0.01, 20.0 / n_steps
    S = np.random.default_rng(4).uniform(-1.0, 1.0, size=(400, 2))  # most fail
    want_r, want_s = _convergence.reach_goal(model, S, goal, tol, dt, n_steps, n_samples=8)
    first = repair.SCREEN_FIRST
    assert np.mean(~want_r[:first]) >= repair.MASSIVE_FAILURE
    got_r, got_s = repair._box_reach(model, S, goal, tol, dt, n_steps, final=False)
    np.testing.assert_array_equal(got_r, want_r[:first])
    assert np.array_equal(got_s, want_s[: int(np.sum(~want_r[:first]))])
    full_r, full_s = repair._box_reach(model, S, goal, tol, dt, n_steps, final=True)
    np.testing.assert_array_equal(full_r, want_r)
    assert np.array_equal(full_s, want_s)
    # a few failures only among the first (10 of 150, the others near the fast axis): every start
    fast = _starts()[:40]
    few = np.vstack([fast, fast, fast, fast[:20], S[~want_r][:10], fast])
    r_few, _ = _convergence.reach_goal(model, few, goal, tol, dt, n_steps, n_samples=8)
    assert 0 < np.mean(~r_few[:first]) < repair.MASSIVE_FAILURE
    got_few, _ = repair._box_reach(model, few, goal, tol, dt, n_steps, final=False)
    np.testing.assert_array_equal(got_few, r_few)
