"""The training schedule of issue 14 (learners/seds/schedule.py, docs/seds.md §11): the further
candidates on threads, the EM's per-component products (both the same numbers as before, bit for
bit), and the opt-in coarse first phase with the full-data polish."""

import threading

import numpy as np
import pytest

from dsmotion.data import load_lasa
from dsmotion.learners import _gmm
from dsmotion.learners.seds import SEDS, fitting, schedule
from dsmotion.learners.seds import learner as seds_learner


def _stacked_log_densities(Z, means, covs):
    """gaussian_log_densities as it was: one stacked (K, n, D) product."""
    chol = np.linalg.cholesky(covs)
    inv_chol = np.linalg.inv(chol)
    logdet = 2.0 * np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1)
    W = np.matmul(Z[None, :, :] - means[:, None, :], np.swapaxes(inv_chol, 1, 2))
    maha = np.einsum("knd,knd->kn", W, W)
    return -0.5 * (Z.shape[1] * _gmm._LOG_2PI + logdet[:, None] + maha)


def _stacked_covariances(Z, resp):
    """weighted_moments' covariances as they were (before the ridge and symmetrisation)."""
    safe = np.maximum(resp.sum(axis=1), 1e-12)
    means = (resp @ Z) / safe[:, None]
    E = Z[None, :, :] - means[:, None, :]
    return np.matmul(np.swapaxes(E * resp[:, :, None], 1, 2), E) / safe[:, None, None]


@pytest.mark.parametrize("n, D, K", [(1200, 4, 16), (37, 2, 3), (500, 6, 7), (5, 1, 2)])
def test_em_steps_are_the_stacked_products_bit_for_bit(n, D, K):
    rng = np.random.default_rng(n + D + K)
    Z = rng.standard_normal((n, D)) * rng.uniform(0.1, 10.0, D)
    resp = rng.random((K, n)) ** 3
    resp /= resp.sum(axis=0)
    _, means, covs, _ = _gmm.weighted_moments(Z, resp, 1e-3)
    raw = _stacked_covariances(Z, resp)
    want = 0.5 * (raw + np.swapaxes(raw, 1, 2)) + 1e-3 * np.eye(D)
    assert np.array_equal(covs, want)
    assert np.array_equal(
        _gmm.gaussian_log_densities(Z, means, covs), _stacked_log_densities(Z, means, covs)
    )


def test_run_seeds_keeps_the_order_and_raises():
    seen = []
    out = schedule.run_seeds(
        lambda s: (s, threading.get_ident()), [5, 6, 7], 2, lambda: seen.append(1)
    )
    assert [s for s, _ in out] == [5, 6, 7] and len(seen) == 3
    assert threading.get_ident() not in {t for _, t in out}

    def boom(s):
        if s == 6:
            raise ValueError("seed 6")
        return s

    with pytest.raises(ValueError, match="seed 6"):
        schedule.run_seeds(boom, [5, 6, 7], 2)
    assert schedule.run_seeds(boom, [5], 2) == [5]


def test_screen_threads_default_to_one(monkeypatch):
    monkeypatch.delenv(schedule.SCREEN_THREADS_ENV, raising=False)
    assert schedule.screen_threads() == 1
    monkeypatch.setenv(schedule.SCREEN_THREADS_ENV, "2")
    assert schedule.screen_threads() == 2
    monkeypatch.setenv(schedule.SCREEN_THREADS_ENV, "x")
    assert schedule.screen_threads() == 1


def test_candidate_threads_follow_the_environment(monkeypatch):
    monkeypatch.setenv(schedule.THREADS_ENV, "1")
    assert schedule.candidate_threads() == 1
    monkeypatch.setenv(schedule.THREADS_ENV, "3")
    assert schedule.candidate_threads() == 3
    for bad in ("0", "-2", "two", ""):
        monkeypatch.setenv(schedule.THREADS_ENV, bad)
        assert 1 <= schedule.candidate_threads() <= 2


def _line_with_repairs():
    """LASA Line with a tiny ε_A and no regulariser points: the first fit needs repair rounds,
    so the further candidates run (test_seds.py::test_convergence_check_repairs_slow_regions)."""
    kw = dict(n_components=4, n_restarts=1, max_iter=80, eps_a=1e-3, n_rate_points=0)
    return load_lasa("Line"), dict(kw, n_check=100, trim_rest=False, repair_iter=40)


def test_further_candidates_run_on_threads_with_the_same_models(monkeypatch):
    demos, kw = _line_with_repairs()
    threads: list[int] = []
    original = seds_learner.SEDS._candidate

    def recording(self, *a, **k):
        threads.append(threading.get_ident())
        return original(self, *a, **k)

    monkeypatch.setattr(seds_learner.SEDS, "_candidate", recording)
    fits = _fit_each(monkeypatch, schedule.THREADS_ENV, ("1", "2"), demos, kw, threads)
    main = threading.get_ident()
    assert set(fits["1"][1]) == {main}
    assert fits["2"][1][0] == main and main not in fits["2"][1][1:]
    assert len(set(fits["2"][1][1:])) == 2  # the two further seeds, side by side
    a, b = fits["1"][0], fits["2"][0]
    for key in a._fit_params:
        assert np.array_equal(a._fit_params[key], b._fit_params[key]), key
    _assert_same_models(a, b, demos)


def _fit_each(monkeypatch, env, values, demos, kw, log):
    """One fit of ``demos`` per value of the environment variable ``env`` (3 candidates each):
    ``{value: (learner, what ``log`` recorded)}``."""
    fits = {}
    for v in values:
        monkeypatch.setenv(env, v)
        log.clear()
        learner = SEDS(**kw)
        learner.fit(demos)
        assert learner.result_.n_candidates == 3
        fits[v] = (learner, list(log))
    return fits


def _assert_same_models(a, b, demos):
    assert a.result_.seed == b.result_.seed
    X = np.vstack([tr.positions for tr in demos])
    assert np.array_equal(a.seds_model_.velocity_batch(X), b.seds_model_.velocity_batch(X))


def test_further_candidates_start_when_the_first_fit_begins_its_repairs(monkeypatch):
    """The further seeds train beside the first fit's repair rounds (schedule.run_candidates),
    and the kept model is the one of starting them after the first fit, bit for bit."""
    demos, kw = _line_with_repairs()
    events: list[tuple[str, int]] = []
    original = seds_learner.SEDS._candidate

    def recording(self, raw, p, trim, v_max, seed, *a, **k):
        events.append(("begin", seed))
        out = original(self, raw, p, trim, v_max, seed, *a, **k)
        events.append(("end", seed))
        return out

    monkeypatch.setattr(seds_learner.SEDS, "_candidate", recording)
    monkeypatch.setenv(schedule.THREADS_ENV, "2")
    fits = _fit_each(monkeypatch, schedule.EARLY_ENV, ("0", "1"), demos, kw, events)
    late, soon = fits["0"][1], fits["1"][1]
    assert late.index(("end", 0)) < late.index(("begin", 1))
    assert soon.index(("begin", 1)) < soon.index(("end", 0))
    assert soon.index(("begin", 2)) < soon.index(("end", 0))
    _assert_same_models(fits["0"][0], fits["1"][0], demos)


def test_run_candidates_order_policy_and_errors(monkeypatch):
    def first(start):
        start()
        start()  # a second call starts nothing more
        return 0

    fitted: list[int] = []

    def fit(s):
        fitted.append(s)
        return s

    got = schedule.run_candidates(first, fit, [1, 2], 2, lambda r: True)
    assert got == [0, 1, 2] and sorted(fitted) == [1, 2]
    # started, but the first fit does not want them: dropped (tests/test_seds_probe.py)
    assert schedule.run_candidates(first, fit, [1, 2], 2, lambda r: False) == [0]
    # without an early start, the policy decides after the first fit
    assert schedule.run_candidates(lambda start: 0, fit, [1, 2], 2, lambda r: False) == [0]
    assert schedule.run_candidates(lambda start: 0, fit, [1, 2], 2, lambda r: True) == [0, 1, 2]
    # one thread, or the early start off: start() does nothing, the seeds follow the first fit
    for threads, early in ((1, "1"), (2, "0")):
        monkeypatch.setenv(schedule.EARLY_ENV, early)
        fitted.clear()
        assert schedule.run_candidates(first, fit, [1, 2], threads, lambda r: False) == [0]
        assert fitted == []
    monkeypatch.delenv(schedule.EARLY_ENV)
    # under the "rejected" policy a repair round does not call for the seeds: no early start
    monkeypatch.setenv(schedule.CANDIDATES_ENV, "rejected")
    assert schedule.run_candidates(first, fit, [1, 2], 2, lambda r: False) == [0]
    monkeypatch.delenv(schedule.CANDIDATES_ENV)

    def boom(s):
        raise RuntimeError(f"seed {s}")

    with pytest.raises(RuntimeError, match="seed"):
        schedule.run_candidates(first, boom, [1, 2], 2, lambda r: True)


def test_the_raised_policy_skips_the_seeds_when_the_repairs_cost_no_data_fit(monkeypatch):
    f = schedule.further_candidates
    assert f(1, True, False) and f(1, True, True) and f(0, False) and not f(0, True)
    monkeypatch.setenv(schedule.CANDIDATES_ENV, "raised")
    assert f(1, True, True) and not f(1, True, False) and f(1, False, False) and f(0, False)
    assert not f(0, True, True)
    monkeypatch.setenv(schedule.CANDIDATES_ENV, "rejected")
    assert not f(2, True, True) and f(0, False)


def test_the_check_records_the_data_term_before_its_repairs():
    """``data_before_repairs`` is the data term of the fit the check found wanting: the value a
    fit without repairs ends with; the candidate compares the repaired value with it."""
    demos, kw = _line_with_repairs()
    kw = dict(kw, n_candidates=1)
    repaired, unrepaired = SEDS(**kw), SEDS(**dict(kw, max_repairs=0))
    repaired.fit(demos)
    unrepaired.fit(demos)
    check = repaired.result_.convergence_check
    assert check["rounds"] >= 1 and unrepaired.result_.convergence_check["rounds"] == 0
    assert unrepaired.result_.convergence_check["data_before_repairs"] is None
    assert check["data_before_repairs"] == unrepaired.result_.data_objective_value
    r = repaired.result_
    cand = seds_learner._Candidate((1.0, 1.0), None, r, {}, True, check["rounds"], 0.0)
    assert not cand.repairs_raised  # a data term of 0 after the repairs: lowered
    cand.data_value = check["data_before_repairs"] * 1.01
    assert cand.repairs_raised
    cand.rounds = 0
    assert not cand.repairs_raised


def _runs(monkeypatch):
    """Every L-BFGS run of a fit: (training rows of its problem, its iteration budget)."""
    runs: list[tuple[int, int]] = []
    original = fitting.minimize_lbfgs

    def recording(prob, theta0, max_iter, *a, **k):
        runs.append((prob.X.shape[0], int(max_iter)))
        return original(prob, theta0, max_iter, *a, **k)

    monkeypatch.setattr(fitting, "minimize_lbfgs", recording)
    return runs


def test_the_coarse_schedule_runs_the_first_iterations_on_every_other_point(monkeypatch):
    demos = load_lasa("Sshape")
    runs = _runs(monkeypatch)
    kw = dict(check_convergence=False, n_candidates=1)
    monkeypatch.delenv(schedule.SCHEDULE_ENV, raising=False)  # the default: the full set only
    SEDS(**kw).fit(demos)
    old = list(runs)
    full = old[0][0]
    assert full >= schedule.COARSE_MIN_POINTS
    assert old == [(full, 50), (full, 50), (full, 350)]
    runs.clear()
    monkeypatch.setenv(schedule.SCHEDULE_ENV, "coarse")
    learner = SEDS(**kw)
    learner.fit(demos)
    half = (full + 1) // 2
    assert runs == [(half, 50), (half, 50), (half, 200), (full, 150)]
    assert learner.result_.n_iter <= 400


def test_small_sets_and_short_budgets_train_on_every_point(monkeypatch):
    monkeypatch.setenv(schedule.SCHEDULE_ENV, "coarse")
    assert schedule.coarse_iterations(schedule.COARSE_MIN_POINTS - 1, 400) == 0
    assert schedule.coarse_iterations(5000, 300) == 0  # a polish under a quarter of the budget
    assert schedule.coarse_iterations(5000, 400) == schedule.COARSE_ITER
    monkeypatch.setenv(schedule.SCHEDULE_ENV, "old")
    assert schedule.coarse_iterations(5000, 400) == 0


def test_kernel_threads_follow_the_environment_with_the_same_numbers(monkeypatch):
    from dsmotion.learners.seds import features
    from dsmotion.learners.seds.objective import SEDSObjective

    if not features.HAVE_KERNEL:
        pytest.skip("this build of the core has no compiled objective")
    rng = np.random.default_rng(3)
    X = rng.standard_normal((300, 2))
    V = -X + 0.1 * rng.standard_normal((300, 2))
    U = rng.uniform(-2.0, 2.0, (40, 2))
    kw = dict(rate_points=U, min_rate=0.5, rate_weight=1.0)
    monkeypatch.delenv(features.KERNEL_THREADS_ENV, raising=False)
    one = SEDSObjective(X, V, 3, "seds_error", **kw)
    monkeypatch.setenv(features.KERNEL_THREADS_ENV, "2")
    two = SEDSObjective(X, V, 3, "seds_error", **kw)
    assert one._kernel.threads == 1 and two._kernel.threads == 2
    theta = 0.3 * rng.standard_normal(one.size)
    J1, g1 = one.value_and_grad(theta)
    J2, g2 = two.value_and_grad(theta)
    assert J1 == J2 and np.array_equal(g1, g2)


def test_initial_guesses_are_screened_on_worker_threads_with_the_same_fit(monkeypatch):
    """With DSMOTION_SEDS_SCREEN_THREADS=2 the EM guess is computed while the split guess is
    screened (schedule.run_lazily); the screening runs leave this thread and the fit is the one
    of the serial schedule (the default)."""
    demos = load_lasa("Sshape")
    calls: list[tuple[int, int]] = []
    original = fitting.minimize_lbfgs

    def recording(prob, theta0, max_iter, *a, **k):
        calls.append((threading.get_ident(), int(max_iter)))
        return original(prob, theta0, max_iter, *a, **k)

    monkeypatch.setattr(fitting, "minimize_lbfgs", recording)
    kw = dict(n_components=4, max_iter=60, screen_iter=20, check_convergence=False)
    fits = {}
    for n in ("1", "2"):
        monkeypatch.setenv(schedule.SCREEN_THREADS_ENV, n)
        calls.clear()
        learner = SEDS(n_candidates=1, **kw)
        learner.fit(demos)
        fits[n] = (learner._fit_params, list(calls))
    main = threading.get_ident()
    assert [it for _, it in fits["1"][1]] == [20, 20, 40]
    assert {t for t, _ in fits["1"][1]} == {main}
    screens = [t for t, it in fits["2"][1] if it == 20]
    assert len(screens) == 2 and main not in screens
    assert [t for t, it in fits["2"][1] if it == 40] == [main]  # the continuation stays here
    for key, value in fits["1"][0].items():
        assert np.array_equal(value, fits["2"][0][key]), key
