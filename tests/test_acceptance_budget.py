"""The acceptance check's step budget (``acceptance.STEP_BUDGET``, the ``max_steps`` of
``_convergence.arrivals`` and of ``_core.integrate_dp_arrivals`` / ``integrate_dp_latent``): a
field so stiff that the Dormand–Prince rows crawl at the shortest step fails the check after a
bounded number of attempts, with a message naming the demonstration; the core's kernels (``x``-space
and latent) and the NumPy reference stop the same rows; bad budgets are typed errors."""

from __future__ import annotations

import time

import numpy as np
import pytest

from dsmotion import _core
from dsmotion.core import LinearDS
from dsmotion.data import Demonstrations
from dsmotion.data.lasa import load_lasa
from dsmotion.errors import InvalidInputError
from dsmotion.learners import _convergence as conv
from dsmotion.learners import acceptance, make_learner
from dsmotion.learners.acceptance import STEP_BUDGET, check_acceptance


def _two_reaches() -> Demonstrations:
    """Two minimum-jerk reaches of 1 s at 100 Hz to the origin, along the axes."""
    t = np.linspace(0.0, 1.0, 101)
    s = 10 * t**3 - 15 * t**4 + 6 * t**5
    pos = [np.outer(1 - s, [1.0, 0.0]), np.outer(1 - s, [0.0, 1.0])]
    return Demonstrations.from_arrays(pos, times_list=[t, t], goal=np.zeros(2))


def _stiff(omega: float = 2000.0) -> LinearDS:
    """ẋ = A x, A = [[−3, −ω], [ω, −3]]: stable (A + Aᵀ = −6 I), arriving in ~1.5 s, but it
    turns ω rad/s, so the steps of the check's integration fall to the shortest and crawl."""
    return LinearDS(np.array([[-3.0, -omega], [omega, -3.0]]), np.zeros(2))


class _Python:
    """A core model seen only through ``velocity_batch`` (so ``arrivals`` takes the NumPy
    reference), each row evaluated on its own through the single-point path."""

    def __init__(self, model) -> None:
        self.model = model

    def velocity_batch(self, X):
        return np.array([self.model.velocity(x) for x in np.asarray(X)]).reshape(X.shape)


def _unit_rows(n: int = 24, seed: int = 5):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.5, 1.5, size=(n, 2))


def test_a_stiff_field_fails_on_the_budget_naming_the_demonstration(monkeypatch):
    demos = _two_reaches()
    model = _stiff()
    t0 = time.perf_counter()
    report = check_acceptance(model, demos)
    seconds = time.perf_counter() - t0
    assert not report.accepted
    assert report.arrival_times == (None, None)
    for i, label in enumerate(demos.labels):
        msg = report.failures[i]
        assert msg.startswith(
            f"from the start of {label!r} the integration needed more than {STEP_BUDGET} steps "
            "before reaching the goal: the field is stiff near ["
        ), msg
        # the point named is where the row stopped: at the distance the report gives
        at = np.array([float(v) for v in msg.split("near [")[1].split("]")[0].split(",")])
        assert np.linalg.norm(at - demos.goal) == pytest.approx(report.final_distances[i], 1e-3)
    conv_msg = [f for f in report.failures if "random starts" in f]
    assert conv_msg and f"stopped after {STEP_BUDGET} integration steps" in conv_msg[0]
    assert seconds < 30.0
    # the check's own rows stay within the budget; without it they need more (and arrive)
    seen = []
    real = conv.arrivals

    def spy(*args, **kwargs):
        out = real(*args, **kwargs)
        seen.append((kwargs.get("max_steps"), out[-3].max(), out[-2].copy(), out[0]))
        return out

    monkeypatch.setattr(acceptance, "arrivals", spy)
    check_acceptance(model, demos)
    budget, most, exhausted, _ = seen[-1]
    assert budget == STEP_BUDGET and most == STEP_BUDGET and exhausted[:2].all()
    monkeypatch.setattr(acceptance, "STEP_BUDGET", None)
    free = check_acceptance(model, demos)
    _, most, exhausted, times = seen[-1]
    assert most > STEP_BUDGET and not exhausted.any()
    assert all(t is not None for t in free.arrival_times) and np.isfinite(times[:2]).all()
    assert not any("steps" in f for f in free.failures)


def test_a_fit_warns_of_the_budget_on_a_small_budget(monkeypatch):
    """On a normal fitted model a budget below what its rows need fails the check on it (the
    learner warns), and the warning names a demonstration."""
    monkeypatch.setattr(acceptance, "STEP_BUDGET", 3)
    demos = load_lasa("Angle")
    with pytest.warns(Warning, match=r"from the start of '[^']+' the integration needed more "):
        learner = make_learner("diffeo")
        learner.fit(demos)
    assert learner.result_.accepted is False


@pytest.mark.parametrize("latent", [False, True])
def test_the_kernels_and_the_numpy_reference_stop_the_same_rows(monkeypatch, latent):
    monkeypatch.setattr(conv, "USE_LATENT", latent)
    fitted = make_learner("diffeo").fit(load_lasa("Angle"))
    goal = np.asarray(fitted.goal, dtype=np.float64)
    L = float(np.ptp(load_lasa("Angle").starts(), axis=0).max()) or 1.0
    for model, g, X, dt in [
        (_stiff(), np.zeros(2), _unit_rows(), 0.025),
        (fitted, goal, goal + L * _unit_rows(seed=7), 0.05),
    ]:
        hz = np.full(len(X), 12.0)
        tol = 0.01 * (1.0 if model is not fitted else L)
        free = conv.arrivals(model, X, g, tol, hz, dt, return_steps=True)
        budget = int(np.sort(free[2])[len(X) // 2])
        got = conv.arrivals(model, X, g, tol, hz, dt, max_steps=budget, return_steps=True)
        over = free[2] > budget
        assert over.any() and not over.all()
        np.testing.assert_array_equal(got[3], over)
        np.testing.assert_array_equal(got[2], np.minimum(free[2], budget))
        np.testing.assert_array_equal(got[4][~over], free[4][~over])
        np.testing.assert_allclose(np.linalg.norm(got[4] - g, axis=1), got[1], rtol=1e-12)
        assert np.isnan(got[0][over]).all()
        np.testing.assert_array_equal(got[0][~over], free[0][~over])
        if latent and model is fitted:
            continue  # the latent kernel integrates in other coordinates than the reference
        ref = conv._arrivals_numpy(
            _Python(model), X, g, tol, hz, dt, max_steps=budget, return_steps=True
        )
        np.testing.assert_array_equal(ref[3], got[3])
        np.testing.assert_array_equal(ref[2], got[2])
        np.testing.assert_allclose(ref[0], got[0], rtol=1e-9, equal_nan=True)
        np.testing.assert_allclose(ref[4], got[4], rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "10", np.float64(4.0)])
def test_a_bad_budget_is_a_typed_error_naming_it(bad):
    model, X = _stiff(10.0), _unit_rows(4)
    args = (X, np.zeros(2), 0.01, np.ones(4), 0.05)
    for kernel in (_core.integrate_dp_arrivals, _core.integrate_dp_latent):
        with pytest.raises(InvalidInputError, match="max_steps") as e:
            kernel(model, *args, max_steps=bad)
        assert isinstance(e.value, ValueError)
    for m in (model, _Python(model)):
        with pytest.raises(conv.InvalidStepBudgetError, match="max_steps") as e:
            conv.arrivals(m, *args, max_steps=bad)
        assert isinstance(e.value, ValueError)


def test_without_a_budget_the_kernels_return_what_they_did():
    model, X = _stiff(10.0), _unit_rows(6)
    args = (model, X, np.zeros(2), 0.01, np.full(6, 3.0), 0.05)
    old = _core.integrate_dp_arrivals(*args)
    new = _core.integrate_dp_arrivals(*args, max_steps=None, return_steps=True)
    assert len(old) == 5 and len(new) == 8 and new[7].shape == (6, 2)
    for a, b in zip(old, new):
        np.testing.assert_array_equal(a, b)
    assert not new[6].any() and (new[5] > 0).all()
