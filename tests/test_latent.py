"""Chain models integrated in their latent coordinates (``_core.integrate_rk4_latent``,
``_core.integrate_dp_latent``; ``docs/diffeo.md`` §7) against the ``x``-space kernels, on
LASA-learnt models: the same reached decisions, arrival steps within the ``x``-space RK4's own
error, the same acceptance verdicts with arrival times to the integrators' accuracy; models that
are not chains under scalar speed layers keep the ``x``-space kernel bit for bit; a start that
cannot be mapped and a non-finite speed are reported exactly as before."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from dsmotion import _core
from dsmotion.core import SpeedLimitedDS, SpeedModulatedDS
from dsmotion.data.lasa import load_lasa
from dsmotion.errors import InvalidInputError
from dsmotion.learners import _convergence as conv
from dsmotion.learners import acceptance, make_learner
from dsmotion.learners.acceptance import check_acceptance
from dsmotion.metrics import convergence as mc
from dsmotion.metrics import convergence_rate
from dsmotion.metrics.common import prepare_demos

WRAPPED = "speed_limited(speed_modulated(diffeomorphic))"


def _fit(method: str, demos, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        learner = make_learner(method, **options)
        return learner, learner.fit(demos)


@pytest.fixture(scope="module")
def fitted():
    """(name, model, demos): heuristic chains on four shapes, their plain chain, a refined one,
    the learned speed without the limit, and the limit without the speed."""
    out = []
    for shape in ("Angle", "GShape", "Sine", "WShape"):
        demos = load_lasa(shape)
        learner, model = _fit("diffeo", demos)
        out.append((f"{shape}-diffeo", model, demos))
        if shape == "Angle":
            plain = learner.diffeo_model_
            out.append((f"{shape}-plain", plain, demos))
            out.append((f"{shape}-modulated", model.base, demos))
            out.append((f"{shape}-limited", SpeedLimitedDS(plain, 0.5 * model.max_speed), demos))
    demos = load_lasa("CShape")
    out.append(("CShape-refined", _fit("diffeo_refined", demos)[1], demos))
    return out


def _metric_starts(model, demos, n):
    d = prepare_demos(model, demos)
    lo, hi = d.bounding_box()
    tol = 0.01 * float(np.linalg.norm(hi - lo))
    starts = mc._random_starts(d, n, 1.5, tol, 0)
    return d, starts, tol, 5.0 * float(d.durations().max()) / 2000


def test_the_chain_models_are_detected_and_nothing_else(fitted):
    forms = {name: _core.latent_form(m) for name, m, _ in fitted}
    assert forms["Angle-diffeo"] == WRAPPED
    assert forms["Angle-plain"] == "diffeomorphic"
    assert forms["Angle-modulated"] == "speed_modulated(diffeomorphic)"
    assert forms["Angle-limited"] == "speed_limited(diffeomorphic)"
    assert forms["CShape-refined"] == WRAPPED
    demos = load_lasa("Angle")
    for method in ("seds", "lmds_diffeo"):
        model = _fit(method, demos)[1]
        assert _core.latent_form(model) is None, method
        assert _core.latent_form(model.base) is None or method == "lmds_diffeo"


@pytest.mark.parametrize("i", range(8))
def test_reach_goal_decisions_and_steps_agree(fitted, i):
    name, model, demos = fitted[i]
    d, starts, tol, dt = _metric_starts(model, demos, 200)
    ra, _, sa = _core.integrate_rk4_to_goal(
        model, starts, d.goal, tol, dt, 2000, 1, return_steps=True
    )
    rb, _, sb = _core.integrate_rk4_latent(
        model, starts, d.goal, tol, dt, 2000, 1, return_steps=True
    )
    assert np.array_equal(ra, rb), name
    # the x-space RK4 itself is off by up to 2 steps from a dt/8 reference on GShape (the latent
    # adaptive arrival is within 1 of it there): measured |Δ| <= 2, exact on 94-100 % of rows
    assert np.abs(sa - sb).max() <= 2, (name, np.abs(sa - sb).max())
    assert np.mean(sa == sb) >= 0.9, (name, np.mean(sa == sb))


def test_the_latent_rk4_scheme_tracks_the_x_space_one(fitted):
    name, model, demos = fitted[1]  # the plain chain: y' = -c y is integrated almost exactly
    d, starts, _, dt = _metric_starts(model, demos, 100)
    _, xa = _core.integrate_rk4_to_goal(model, starts, d.goal, 0.0, dt, 200, 4)
    _, xb = _core.integrate_rk4_latent(model, starts, d.goal, 0.0, dt, 200, 4, scheme="rk4")
    _, xr = _core.integrate_rk4_to_goal(model, starts, d.goal, 0.0, dt / 8, 1600, 4)
    err_x = np.abs(xa - xr).max()
    assert np.abs(xb - xr).max() <= 1.01 * err_x + 1e-9 * np.abs(xr).max(), name
    with pytest.raises(InvalidInputError, match="scheme"):
        _core.integrate_rk4_latent(model, starts, d.goal, 0.0, dt, 2, scheme="euler")


def test_reach_goal_and_the_convergence_rate_use_it_behind_the_switch(fitted, monkeypatch):
    name, model, demos = fitted[0]
    d, starts, tol, dt = _metric_starts(model, demos, 100)
    calls = []
    real = _core.integrate_rk4_latent

    def spy(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(_core, "integrate_rk4_latent", spy)
    on = conv.reach_goal(model, starts, d.goal, tol, dt, 2000)
    rate_on = convergence_rate(model, demos, n_starts=100)
    assert len(calls) == 2
    monkeypatch.setattr(conv, "USE_LATENT", False)
    off = conv.reach_goal(model, starts, d.goal, tol, dt, 2000)
    assert len(calls) == 2
    assert np.array_equal(on[0], off[0])
    assert rate_on == convergence_rate(model, demos, n_starts=100) == 1.0


@pytest.mark.parametrize("i", [0, 1, 2, 3, 7])
def test_the_acceptance_report_agrees(fitted, monkeypatch, i):
    name, model, demos = fitted[i]
    # the box sample taken both ways, so that the peak speed ratios compare the integrators' only
    # where the rollouts are faster (the speed-limit certificate skips it: test_acceptance.py)
    monkeypatch.setattr(acceptance, "USE_SPEED_BOUND", False)
    on = check_acceptance(model, demos)
    monkeypatch.setattr(conv, "USE_LATENT", False)
    off = check_acceptance(model, demos)
    assert on.accepted == off.accepted, name
    assert on.failures == () or len(on.failures) == len(off.failures)
    assert on.convergence_rate == off.convergence_rate
    ta = np.array([np.nan if t is None else t for t in on.arrival_times])
    tb = np.array([np.nan if t is None else t for t in off.arrival_times])
    assert np.array_equal(np.isnan(ta), np.isnan(tb))
    # both are within ~6e-3 of a step_tol = 1e-8 reference (Angle: latent 4.9e-3, x-space
    # 6.1e-3; test_both_converge_to_the_same_arrival_times): they agree to 1e-2 relative
    np.testing.assert_allclose(ta, tb, rtol=1.2e-2)
    assert on.peak_speed_ratio == pytest.approx(off.peak_speed_ratio, rel=1e-2)


@pytest.mark.parametrize("i", [0, 2])
def test_both_converge_to_the_same_arrival_times(fitted, monkeypatch, i):
    """The acceptance integration from the demonstrations' starts at a tight local error: the
    latent and x-space arrival times meet (the same flow; measured 2.7e-7 and 4.4e-7 relative
    at 1e-8 on Angle and GShape), and at the check's 1e-4 the latent is as close to that
    reference as the x-space one."""
    from dsmotion.learners._prepare import data_scale
    from dsmotion.learners.acceptance import STEPS_PER_DURATION, _Unit, motion_durations

    name, model, demos = fitted[i]
    goal = np.asarray(model.goal, dtype=np.float64)
    scale, dur = data_scale(demos), motion_durations(demos)
    unit = _Unit(model, goal, scale)
    args = (unit, (demos.starts() - goal) / scale, np.zeros(2), 0.01, 2.0 * dur)
    dt = float(dur.min()) / STEPS_PER_DURATION

    def run(latent, step_tol):
        monkeypatch.setattr(conv, "USE_LATENT", latent)
        return conv.arrivals(*args, dt, step_tol=step_tol)[0]

    ref = run(False, 1e-8)
    assert np.max(np.abs(run(True, 1e-8) - ref) / ref) < 5e-6, name
    err_x = np.max(np.abs(run(False, 1e-4) - ref) / ref)
    assert np.max(np.abs(run(True, 1e-4) - ref) / ref) <= 2.0 * err_x + 1e-3, name


def test_lmds_over_a_chain_keeps_the_x_space_kernel_bit_for_bit(monkeypatch):
    demos = load_lasa("Angle")
    model = _fit("lmds_diffeo", demos)[1]

    def boom(*args, **kwargs):
        raise AssertionError("an LMDS model must not be integrated in latent form")

    d, starts, tol, dt = _metric_starts(model, demos, 60)
    monkeypatch.setattr(_core, "integrate_rk4_latent", boom)
    monkeypatch.setattr(_core, "integrate_dp_latent", boom)
    on = conv.reach_goal(model, starts, d.goal, tol, dt, 2000)
    report = check_acceptance(model, demos)
    monkeypatch.undo()
    # the latent binding itself hands it to the x-space kernel: the same bits
    a = _core.integrate_rk4_latent(model, starts, d.goal, tol, dt, 2000, return_steps=True)
    b = _core.integrate_rk4_to_goal(model, starts, d.goal, tol, dt, 2000, return_steps=True)
    for u, v in zip(a, b, strict=True):
        assert np.array_equal(u, v)
    assert np.array_equal(on[0], a[0])
    hz = np.full(len(starts), 5.0 * float(demos.durations().max()))
    a = _core.integrate_dp_latent(model, starts, d.goal, tol, hz, dt * 10)
    b = _core.integrate_dp_arrivals(model, starts, d.goal, tol, hz, dt * 10)
    assert np.array_equal(a[0], b[0], equal_nan=True) and a[2:] == b[2:]
    monkeypatch.setattr(conv, "USE_LATENT", False)
    assert check_acceptance(model, demos).arrival_times == report.arrival_times


def _same_error(model, starts, goal, run_x, run_latent):
    with pytest.raises(InvalidInputError) as ex:
        run_x(model, starts, goal)
    with pytest.raises(InvalidInputError) as el:
        run_latent(model, starts, goal)
    assert str(ex.value) == str(el.value)
    return str(ex.value)


def _rk4(fn):
    return lambda m, s, g: fn(m, s, g, 0.01, 0.01, 100)


def _dp(fn):
    return lambda m, s, g: fn(m, s, g, 0.01, np.full(len(s), 5.0), 0.05)


@pytest.mark.parametrize("wrapped", [False, True])
def test_a_start_that_cannot_be_mapped_is_reported_as_before(fitted, wrapped):
    """S(x − x*) of a start near the float range's end maps to a non-finite latent velocity:
    the row goes to the x-space kernel, which reports it as it always did."""
    _, model, _ = fitted[0 if wrapped else 1]
    goal = np.asarray(model.goal, dtype=np.float64)
    starts = np.vstack([goal + 1.0, [1.7e308, -1.7e308]])
    msg = _same_error(
        model,
        starts,
        goal,
        _rk4(_core.integrate_rk4_to_goal),
        _rk4(_core.integrate_rk4_latent),
    )
    assert "starts[1]" in msg
    _same_error(
        model, starts, goal, _dp(_core.integrate_dp_arrivals), _dp(_core.integrate_dp_latent)
    )


def test_a_non_finite_speed_is_reported_as_before(fitted):
    """A speed layer whose factor overflows (μ = 1.5e308 over a slow base) makes the velocity
    non-finite on the way: the x-space kernel's error, from either binding."""
    _, plain, demos = fitted[1]
    model = SpeedModulatedDS(plain, 1.5e308, epsilon=1e-6)
    assert _core.latent_form(model) == "speed_modulated(diffeomorphic)"
    goal = np.asarray(model.goal, dtype=np.float64)
    starts = goal + 0.01 * (demos.starts() - goal)
    msg = _same_error(
        model, starts, goal, _rk4(_core.integrate_rk4_to_goal), _rk4(_core.integrate_rk4_latent)
    )
    assert "overflows" in msg or "finite" in msg
    _same_error(
        model, starts, goal, _dp(_core.integrate_dp_arrivals), _dp(_core.integrate_dp_latent)
    )
