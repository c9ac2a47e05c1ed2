"""The probe of the first SEDS fit (repair.failure_probe, docs/seds.md §11 session 7): L-BFGS-B's
iterate callback, the early start of the further seeds, and the seeds dropped when the first fit
turns out not to want them."""

from __future__ import annotations

import numpy as np
import pytest

from dsmotion.data import load_lasa
from dsmotion.learners.seds import SEDS, lbfgsb, schedule
from dsmotion.learners.seds import learner as seds_learner


def _rosenbrock(x):
    a, b = x[:-1], x[1:]
    f = float(np.sum(100.0 * (b - a * a) ** 2 + (1.0 - a) ** 2))
    g = np.zeros_like(x)
    g[:-1] += -400.0 * a * (b - a * a) - 2.0 * (1.0 - a)
    g[1:] += 200.0 * (b - a * a)
    return f, g


@pytest.mark.parametrize("lean", [True, False])
def test_the_iterate_callback_sees_every_iterate_and_changes_nothing(monkeypatch, lean):
    monkeypatch.setattr(lbfgsb, "LEAN", lean)
    x0 = np.linspace(-1.2, 0.8, 6)
    plain = lbfgsb.minimize(_rosenbrock, x0, 40, 1e-12, 1e-9, 10)
    seen: list[tuple[int, np.ndarray]] = []
    watched = lbfgsb.minimize(
        _rosenbrock, x0, 40, 1e-12, 1e-9, 10, lambda k, x: seen.append((k, x))
    )
    assert np.array_equal(plain.x, watched.x) and plain.fun == watched.fun
    assert (plain.nit, plain.nfev) == (watched.nit, watched.nfev)
    assert [k for k, _ in seen] == list(range(1, plain.nit + 1))
    assert np.array_equal(seen[-1][1], watched.x)
    seen[-1][1][:] = 0.0  # a copy: the run's own iterate is untouched
    assert not np.array_equal(watched.x, 0.0)


def test_seeds_started_for_a_first_fit_that_does_not_want_them_are_dropped():
    fitted: list[int] = []

    def fit(s):
        fitted.append(s)
        if s == 2:
            raise RuntimeError("a dropped seed's error is not raised")
        return s

    def first(start):
        start()  # a probe's prediction
        return 0

    assert schedule.run_candidates(first, fit, [1, 2], 2, lambda r: False) == [0]
    assert sorted(fitted) == [1, 2]  # they ran (and were waited for), but are not results
    with pytest.raises(RuntimeError, match="dropped"):
        schedule.run_candidates(first, fit, [1, 2], 2, lambda r: True)


def test_dropped_seeds_stop_at_their_next_iterate():
    """A further seed started on a false alarm stops (schedule.Dropped) instead of fitting to the
    end: its L-BFGS run raises at the next iterate once the first fit does not want it."""
    from dsmotion.learners.seds import fitting
    from dsmotion.learners.seds.objective import SEDSObjective

    rng = np.random.default_rng(3)
    prob = SEDSObjective(rng.normal(size=(40, 2)), rng.normal(size=(40, 2)), 2, "mse")
    theta0 = 0.1 * rng.normal(size=prob.size)
    iterates: list[int] = []
    outcome: dict[str, object] = {}

    def fit(seed):
        def each(nit, theta):
            iterates.append(nit)
            if nit == 3:
                outcome["waiting"] = True
                while not schedule.stop_requested().is_set():  # the first fit decides
                    pass

        try:
            fitting.minimize_lbfgs(prob, theta0, 10_000, 0.0, callback=each)
        except schedule.Dropped:
            outcome["dropped"] = True
            raise
        return seed

    def first(start):
        start()
        while "waiting" not in outcome:
            pass
        return 0

    assert schedule.run_candidates(first, fit, [1], 2, lambda r: False) == [0]
    assert outcome.get("dropped") and iterates == [1, 2, 3]
    assert schedule.stop_requested() is None  # this thread's fits are never dropped


def _bended_line():
    """LASA BendedLine at K = 4, 150 iterations: a demonstration start of the first fit does not
    arrive at iteration 100 (the probe), and the fit needs repairs at the end."""
    kw = dict(n_components=4, n_restarts=2, max_iter=150, eps_a=1e-3, n_rate_points=0)
    return load_lasa("BendedLine"), dict(kw, n_check=100, trim_rest=False, repair_iter=40)


def test_the_probe_starts_the_seeds_before_the_first_check_with_the_same_models(monkeypatch):
    demos, kw = _bended_line()
    events: list[tuple[str, int]] = []
    original, check = seds_learner.SEDS._candidate, seds_learner.check_and_repair

    def recording(self, raw, p, trim, v_max, seed, *a, **k):
        events.append(("begin", seed))
        return original(self, raw, p, trim, v_max, seed, *a, **k)

    def checking(fit, model, demos, goal, sx, sv, p, setup):
        events.append(("check", setup.seed))
        return check(fit, model, demos, goal, sx, sv, p, setup)

    monkeypatch.setattr(seds_learner.SEDS, "_candidate", recording)
    monkeypatch.setattr(seds_learner, "check_and_repair", checking)
    monkeypatch.setenv(schedule.THREADS_ENV, "2")
    fits = {}
    for probe in ("0", "1"):
        monkeypatch.setenv(schedule.PROBE_ENV, probe)
        events.clear()
        learner = SEDS(**kw)
        learner.fit(demos)
        assert learner.result_.n_candidates == 3
        assert learner.result_.convergence_check["rounds"] >= 0
        fits[probe] = (learner, list(events))
    off, on = fits["0"][1], fits["1"][1]
    assert off.index(("check", 0)) < off.index(("begin", 1))
    assert on.index(("begin", 1)) < on.index(("check", 0))
    assert on.index(("begin", 2)) < on.index(("check", 0))
    a, b = fits["0"][0], fits["1"][0]
    assert a.result_.seed == b.result_.seed
    for key in a._fit_params:
        assert np.array_equal(a._fit_params[key], b._fit_params[key]), key
    X = np.vstack([tr.positions for tr in demos])
    assert np.array_equal(a.seds_model_.velocity_batch(X), b.seds_model_.velocity_batch(X))


def test_no_probe_without_seeds_to_start(monkeypatch):
    """A single candidate (or a seed's own fit) has nothing to start: no probe is built."""
    from dsmotion.learners.seds import repair

    demos, _ = _bended_line()
    setup = repair.CheckSetup(0, np.zeros((1, 2)), np.ones(1), None, None)
    assert repair.failure_probe(demos, np.zeros(2), 1.0, 1.0, setup) is None
    setup = repair.CheckSetup(0, np.zeros((1, 2)), np.ones(1), None, lambda: None)
    assert repair.failure_probe(demos, np.zeros(2), 1.0, 1.0, setup) is not None
    monkeypatch.setenv(schedule.PROBE_ENV, "0")
    assert repair.failure_probe(demos, np.zeros(2), 1.0, 1.0, setup) is None
