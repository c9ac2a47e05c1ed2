"""The acceptance check (dsmotion.learners.acceptance, issue 10): every criterion flags a model built
to fail it, good models pass, the failure is a FitWarning with the numbers and result_.accepted is
False, and the check is cheap, deterministic and unit-free."""

from __future__ import annotations

import math
import time
import warnings

import numpy as np
import pytest

import dsmotion
from dsmotion import FitWarning, LinearDS, SpeedLimitedDS
from dsmotion.data import Demonstrations
from dsmotion.errors import InvalidInputError, ShapeWarning
from dsmotion.learners import acceptance, make_learner
from dsmotion.learners._prepare import data_scale, peak_speed
from dsmotion.learners.acceptance import (
    SPEED_FACTOR,
    AcceptanceReport,
    check_acceptance,
    finish_fit,
    motion_durations,
    speed_bound,
)
from dsmotion.learners.linear import LinearBaseline


def reach_demos(
    scale: float = 1.0,
    hz: float = 100.0,
    n: int = 3,
    d: int = 2,
    rest: float = 0.5,
    noise: float = 0.0,
    seed: int = 0,
) -> Demonstrations:
    """Minimum-jerk reaches of 1.5 s to the origin that rest ``rest`` s before and after moving."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 1.5 + 2 * rest + 1e-9, 1.0 / hz)
    tau = np.clip((t - rest) / 1.5, 0.0, 1.0)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    pos = []
    for i in range(n):
        x0 = np.zeros(d)
        x0[0], x0[1] = 0.4 + 0.05 * i, 0.3 - 0.04 * i
        P = np.outer(1 - s, x0)
        if noise:
            P = P + noise * 0.4 * rng.standard_normal(P.shape)
        pos.append(P * scale)
    return Demonstrations.from_arrays(pos, times_list=[t] * n, goal=np.zeros(d))


class Radial:
    """ẋ = −k (r − ρ)/r (x − x*) · r: a stable circle of radius ρ about the goal, the goal itself
    unstable: it diverges from the goal near the data and is stable (inward) far away."""

    def __init__(self, rho: float, k: float = 3.0, goal=(0.0, 0.0)) -> None:
        self.rho, self.k, self.goal = float(rho), float(k), np.asarray(goal, float)

    def velocity_batch(self, X):
        Y = np.asarray(X, float) - self.goal
        r = np.linalg.norm(Y, axis=1, keepdims=True)
        return -self.k * Y * (r - self.rho) / self.rho


@pytest.fixture(scope="module")
def demos():
    return reach_demos()


def limited(model, demos, factor=1.25):
    return SpeedLimitedDS(model, factor * peak_speed(demos))


# ------------------------------------------------------------------ each criterion
def test_a_good_model_passes(demos):
    model = limited(LinearDS(-4.0 * np.eye(2), np.zeros(2)), demos)
    rep = check_acceptance(model, demos)
    assert isinstance(rep, AcceptanceReport)
    assert rep.accepted and rep.failures == ()
    assert all(t is not None and t <= 2 * d for t, d in zip(rep.arrival_times, rep.demo_durations))
    assert max(rep.final_distances) <= rep.goal_tolerance
    assert rep.goal_tolerance == pytest.approx(0.01 * data_scale(demos))
    assert rep.convergence_rate == 1.0 and rep.n_random_starts >= 45
    assert rep.peak_speed_ratio <= 1.25 + 1e-9
    assert rep.labels == demos.labels


def test_too_slow_is_flagged(demos):
    """ẋ = −0.3 x: stable, converges eventually, but from the demo starts it is still ~55 % of the
    way out after 2 x 1.5 s."""
    rep = check_acceptance(LinearDS(-0.3 * np.eye(2), np.zeros(2)), demos)
    assert not rep.accepted
    assert all(t is None for t in rep.arrival_times)
    start_dist = np.linalg.norm(demos.starts(), axis=1)
    horizon = 2 * np.asarray(rep.allowed_durations)
    assert np.all(horizon < 2 * np.asarray(rep.demo_durations))
    # the exact solution e^{-0.3 t}, to the RK4 step's accuracy
    assert np.asarray(rep.final_distances) == pytest.approx(
        start_dist * np.exp(-0.3 * horizon), rel=1e-3
    )
    assert any("from the start of 'demo_0'" in f and "still" in f for f in rep.failures)
    assert rep.peak_speed_ratio < SPEED_FACTOR


def test_diverging_near_the_data_but_stable_far_is_flagged(demos):
    rho = 0.5 * data_scale(demos)
    rep = check_acceptance(Radial(rho), demos)
    assert not rep.accepted
    assert rep.convergence_rate < 0.5  # every start ends on the circle, none at the goal
    assert all(t is None for t in rep.arrival_times)
    assert any("random starts" in f and "convergence rate" in f for f in rep.failures)


def test_too_fast_is_flagged_and_the_speed_limit_fixes_it(demos):
    fast = LinearDS(-20.0 * np.eye(2), np.zeros(2))
    rep = check_acceptance(fast, demos)
    assert not rep.accepted
    assert all(t is not None for t in rep.arrival_times) and rep.convergence_rate == 1.0
    # the largest speed of −20 x in the 2x box is at a corner of the box
    lo, hi = demos.bounding_box()
    c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
    corners = np.array(
        [[c[0] + sx * 2 * h[0], c[1] + sy * 2 * h[1]] for sx in (-1, 1) for sy in (-1, 1)]
    )
    vmax = 20.0 * np.linalg.norm(corners, axis=1).max()
    assert rep.peak_speed_ratio <= vmax / peak_speed(demos) * (1 + 1e-12)
    assert rep.peak_speed_ratio > 0.9 * vmax / peak_speed(demos)
    assert [f for f in rep.failures if f.startswith("speed")]
    assert check_acceptance(limited(fast, demos), demos).accepted


def test_a_speed_limit_above_the_allowed_speed_is_still_sampled_and_flagged(demos):
    # −20 x limited to 2x the peak speed: the limit proves nothing (2 > 1.5), so the box is sampled
    model = limited(LinearDS(-20.0 * np.eye(2), np.zeros(2)), demos, factor=2.0)
    rep = check_acceptance(model, demos)
    assert not rep.accepted and math.isnan(rep.speed_bound)
    assert rep.peak_speed_ratio == pytest.approx(2.0, rel=1e-9)
    assert [f for f in rep.failures if f.startswith("speed")]


@pytest.mark.parametrize("factor", [1.25, 1.5 * (1 - 2e-9)])
def test_the_speed_limit_certificate_is_sound(demos, monkeypatch, factor):
    """A core SpeedLimitedDS with a limit of at most 1.5x skips the box sample; with the sample
    taken (USE_SPEED_BOUND off) the verdict is the same and no sampled speed exceeds the bound."""
    model = limited(LinearDS(-20.0 * np.eye(2), np.zeros(2)), demos, factor=factor)
    on = check_acceptance(model, demos)
    assert on.speed_bound == pytest.approx(factor, rel=1e-12)
    assert on.peak_speed_ratio <= on.speed_bound * (1 + 1e-12)
    monkeypatch.setattr(acceptance, "USE_SPEED_BOUND", False)
    off = check_acceptance(model, demos)
    assert math.isnan(off.speed_bound)
    assert on.accepted == off.accepted and on.failures == off.failures
    assert on.arrival_times == off.arrival_times and on.convergence_rate == off.convergence_rate
    assert on.peak_speed_ratio <= off.peak_speed_ratio <= on.speed_bound * (1 + 1e-12)


def test_the_certificate_needs_a_core_limit_within_the_allowed_speed(demos):
    fast = LinearDS(-20.0 * np.eye(2), np.zeros(2))
    vpeak = peak_speed(demos)
    assert speed_bound(fast, vpeak) is None  # no limit
    assert speed_bound(limited(fast, demos, factor=1.5 * (1 + 1e-12)), vpeak) is None

    class View:  # a Python wrapper of a limited model: its structure is not known, so sampled
        goal = np.zeros(2)

        def __init__(self, m):
            self.velocity_batch = m.velocity_batch

    assert speed_bound(View(limited(fast, demos)), vpeak) is None
    rep = check_acceptance(View(limited(fast, demos)), demos)
    assert math.isnan(rep.speed_bound) and rep.peak_speed_ratio == pytest.approx(1.25, rel=1e-9)


def test_non_finite_velocities_are_a_speed_failure(demos):
    class Nan:
        goal = np.zeros(2)

        def velocity_batch(self, X):
            F = -np.asarray(X, float)
            F[np.asarray(X)[:, 0] > 0.6] = np.nan
            return F

    rep = check_acceptance(Nan(), demos)
    assert not rep.accepted and rep.peak_speed_ratio == math.inf


# ------------------------------------------------------------------ the warning and result_
def test_finish_fit_warns_with_the_numbers_and_records_the_report(demos):
    class Result:
        pass

    class Learner:
        result_ = Result()

    learner = Learner()
    with pytest.warns(
        FitWarning,
        match=r"Learner: the fitted model failed the acceptance check: from the start "
        r"of 'demo_0' the model is still 0\.\d+ from the goal after 2\.9\d+ s = 2x the "
        r"demonstration's 1\.5\d+ s less 1\.8 % for the duration's uncertainty "
        r"\(tolerance 0\.005, 1 % of the extent 0\.5\)",
    ):
        rep = finish_fit(learner, LinearDS(-0.3 * np.eye(2), np.zeros(2)), demos)
    assert learner.result_.accepted is False and learner.result_.acceptance is rep
    with warnings.catch_warnings():
        warnings.simplefilter("error", FitWarning)
        rep = finish_fit(learner, limited(LinearDS(-4.0 * np.eye(2), np.zeros(2)), demos), demos)
    assert learner.result_.accepted is True and rep.accepted


def test_the_fit_warning_points_at_the_callers_fit(demos):
    """However deep the learner's own calls (Learner.fit -> _fit -> finish_fit), the FitWarning
    is attributed to the line of user code that called fit (it pointed at _base.py); so is the
    ShapeWarning of the same fit (its reproductions cover a fraction of the path in time)."""
    with pytest.warns(FitWarning) as rec:
        LinearBaseline(gain=1e-3, speed_limit_factor=None).fit(demos)  # far too slow: fails
    fit = [w for w in rec if issubclass(w.category, FitWarning)]
    assert [w.category for w in fit] == [FitWarning, ShapeWarning]
    assert [w.filename for w in fit] == [__file__, __file__]


def test_a_learner_marked_skip_acceptance_is_not_checked(demos):
    """LMDS marks the base learner it fits; the shared finish_fit honours the mark for every
    learner (linear included) and returns None without a report."""
    learner = LinearBaseline(gain=1e-3)
    learner._skip_acceptance = True
    with warnings.catch_warnings():
        warnings.simplefilter("error", FitWarning)
        learner.fit(demos)
    assert learner.result_.accepted is None and learner.result_.acceptance is None


@pytest.mark.parametrize("method", ["linear", "diffeo"])
def test_learners_record_the_check_and_wrap_the_speed_limit(method, demos):
    learner = make_learner(method)
    with warnings.catch_warnings():
        warnings.simplefilter("error", FitWarning)
        model = learner.fit(demos)
    assert isinstance(model, SpeedLimitedDS)
    assert model.max_speed == pytest.approx(1.25 * peak_speed(demos))
    assert learner.result_.accepted is True
    assert learner.result_.acceptance.accepted is True


def test_a_learner_that_cannot_reach_warns_and_returns(demos):
    learner = make_learner("linear", gain=0.3)
    with pytest.warns(FitWarning, match=r"still \d"):
        model = learner.fit(demos)
    assert model is learner.model_
    assert learner.result_.accepted is False
    assert learner.result_.acceptance.failures


def test_fit_warning_is_exported():
    assert dsmotion.FitWarning is FitWarning and issubclass(FitWarning, UserWarning)
    assert "FitWarning" in dsmotion.__all__


# ------------------------------------------------------------------ cost, determinism, units
def test_cheap_and_deterministic(demos):
    model = limited(LinearDS(-4.0 * np.eye(2), np.zeros(2)), demos)
    check_acceptance(model, demos)
    t0 = time.perf_counter()
    a = check_acceptance(model, demos)
    assert time.perf_counter() - t0 < 1.0  # well under 0.2 s on an idle core
    b = check_acceptance(model, demos)
    assert a.arrival_times == b.arrival_times and a.peak_speed_ratio == b.peak_speed_ratio
    assert a.final_distances == b.final_distances


@pytest.mark.parametrize("scale", [1e-3, 1e3, 1e200, 1e-200])
def test_the_verdict_does_not_depend_on_the_unit(scale):
    ref_demos = reach_demos()
    big = reach_demos(scale=scale)
    for k in (0.3, 4.0, 20.0):
        a = check_acceptance(LinearDS(-k * np.eye(2), np.zeros(2)), ref_demos)
        b = check_acceptance(LinearDS(-k * np.eye(2), np.zeros(2)), big)
        assert a.accepted == b.accepted
        assert [t is None for t in a.arrival_times] == [t is None for t in b.arrival_times]
        ta = [t for t in a.arrival_times if t is not None]
        assert ta == pytest.approx([t for t in b.arrival_times if t is not None], rel=1e-9)
        assert np.asarray(b.final_distances) / scale == pytest.approx(a.final_distances, rel=1e-9)
        assert b.peak_speed_ratio == pytest.approx(a.peak_speed_ratio, rel=1e-9)


def test_durations_do_not_count_the_rest():
    d = reach_demos(rest=1.0)
    assert motion_durations(d) == pytest.approx([1.5] * 3, abs=0.1)
    noisy = reach_demos(rest=1.0, noise=0.003, hz=1000.0)
    assert motion_durations(noisy) == pytest.approx([1.5] * 3, abs=0.25)


def test_bad_arguments(demos):
    with pytest.raises(InvalidInputError, match="velocity_batch"):
        check_acceptance(object(), demos)
    with pytest.raises(InvalidInputError, match="demonstrations"):
        check_acceptance(LinearDS(-np.eye(2), np.zeros(2)), np.zeros((3, 2)))
    with pytest.raises(InvalidInputError, match="goal"):
        check_acceptance(LinearDS(-np.eye(3), np.zeros(3)), demos)
    with pytest.raises(InvalidInputError, match="seed"):
        check_acceptance(LinearDS(-np.eye(2), np.zeros(2)), demos, seed=1.5)


def test_a_given_peak_speed_is_the_computed_one_and_is_checked(demos):
    model = limited(LinearDS(-4.0 * np.eye(2), np.zeros(2)), demos)
    a = check_acceptance(model, demos)
    b = check_acceptance(model, demos, vpeak=peak_speed(demos))
    assert a.to_dict() | {"seconds": 0} == b.to_dict() | {"seconds": 0}
    # a wrong peak changes the speed ratio, so the given value is really used
    c = check_acceptance(model, demos, vpeak=0.5 * peak_speed(demos))
    assert c.peak_speed_ratio == pytest.approx(2 * a.peak_speed_ratio)
    for bad in (0.0, -1.0, math.nan, math.inf, "1", True):
        with pytest.raises(InvalidInputError, match="`vpeak`"):
            check_acceptance(model, demos, vpeak=bad)


def test_the_diffeo_fit_records_the_report_of_the_check(demos):
    learner = make_learner("diffeo")
    model = learner.fit(demos)
    rep = check_acceptance(model, demos, seed=0)
    got = learner.result_.acceptance
    assert got.to_dict() | {"seconds": 0} == rep.to_dict() | {"seconds": 0}


def test_a_steep_approach_to_the_goal_is_integrated_stably(demos):
    """Constant speed until a braking radius of 0.2 % of the extent: near the goal the rate
    v/r_b is ~50/dt.  A fixed-step RK4 jumped about the goal and never met the tolerance (this
    model failed every criterion); the check shortens the step where one step would cover more
    than a quarter of the remaining distance."""
    v = peak_speed(demos)
    model = dsmotion.SpeedModulatedDS(
        LinearDS(-np.eye(2), np.zeros(2)),
        v,
        goal=np.zeros(2),
        floor=0.5 * v,
        brake_radius=0.002 * data_scale(demos),
    )
    rep = check_acceptance(model, demos)
    assert rep.accepted, rep.failures
    dist = np.linalg.norm(demos.starts(), axis=1) - rep.goal_tolerance
    assert rep.arrival_times == pytest.approx(dist / v, rel=0.05)


# --------------------------------------------------------------------------- the integrator


class _Counting:
    """ẋ = −k x (or a field given as a function), counting the points evaluated."""

    def __init__(self, k: float = 1.0, field=None) -> None:
        self.k, self.field, self.points = k, field, 0

    def velocity_batch(self, X):
        X = np.asarray(X, dtype=np.float64)
        self.points += X.shape[0]
        return self.field(X) if self.field is not None else -self.k * X


def test_arrival_time_is_that_of_the_flow_not_of_the_step_grid():
    """ẋ = −x from ‖x₀‖ = r₀ enters the ball ‖x‖ ≤ tol at t = ln(r₀/tol).  The reported time is
    the crossing inside the last step (Hermite interpolation), not the end of a step (steps near
    the ball are still ~0.05 s at this tolerance, so step-end times would be off by up to that).
    At the check's own tolerance the error is that of the integration, ~step_tol / ‖f‖."""
    from dsmotion.learners._convergence import arrivals

    r0 = np.linspace(0.05, 1.0, 10)
    starts = np.stack([r0, np.zeros(10), np.zeros(10)], axis=1)
    times, final = arrivals(
        _Counting(), starts, np.zeros(3), 0.01, np.full(10, 20.0), 0.5, step_tol=1e-9
    )
    assert np.allclose(times, np.log(r0 / 0.01), rtol=0, atol=5e-4), times - np.log(r0 / 0.01)
    assert np.all(final <= 0.01 + 1e-12)


def test_adaptive_steps_cost_fewer_evaluations_than_the_fixed_rk4_grid():
    """A smooth field needs far fewer stage evaluations than 4 per fixed step of ``dt``."""
    from dsmotion.learners._convergence import arrivals

    rng = np.random.default_rng(3)
    starts = rng.uniform(-1, 1, size=(40, 2))
    model = _Counting(field=lambda X: -X + 0.5 * np.stack([-X[:, 1], X[:, 0]], axis=1))
    dt = 0.05
    times, _ = arrivals(model, starts, np.zeros(2), 0.01, np.full(40, 30.0), dt)
    assert np.all(np.isfinite(times))
    fixed = 4 * np.ceil(times / dt).sum()  # what RK4 at dt needs up to the same arrivals
    assert model.points < 0.5 * fixed, (model.points, fixed)


def test_a_row_that_goes_non_finite_never_arrives_and_keeps_its_last_state():
    """A field that is NaN beyond x₁ > 2 (a row pushed out there) fails that row only."""
    from dsmotion.learners._convergence import arrivals

    def field(X):
        V = -X.copy()
        V[:, 0] = np.where(X[:, 0] > 0.5, 1.0, V[:, 0])  # pushes rows with x₁ > 0.5 outwards
        V[X[:, 0] > 2.0] = np.nan
        return V

    starts = np.array([[0.3, 0.2], [0.8, 0.0]])
    times, final = arrivals(
        _Counting(field=field), starts, np.zeros(2), 0.01, np.full(2, 10.0), 0.1
    )
    assert np.isfinite(times[0]) and np.isnan(times[1])
    assert 0.5 < final[1] < 2.5


def test_stage_points_count_for_the_speed_criterion():
    """The largest speed met on the way is reported with where it was, inside the speed box only."""
    from dsmotion.learners._convergence import arrivals

    fast = _Counting(field=lambda X: -X * (1.0 + 9.0 * (np.linalg.norm(X, axis=1) > 0.5))[:, None])
    box = (np.full(2, -0.6), np.full(2, 0.6))
    _, _, vmax, at = arrivals(fast, np.array([[0.55, 0.0]]), np.zeros(2), 0.01, [10.0], 0.05, box)
    assert vmax == pytest.approx(10 * np.linalg.norm(at), rel=1e-12)
    assert 0.5 < np.linalg.norm(at) <= 0.6 * math.sqrt(2)


def test_the_speed_cache_is_keyed_by_content_and_hands_out_copies():
    """smoothed_speed_and_noise keeps results per trajectory content: a changed array gives a new
    result, and changing a returned array does not change the next one."""
    from dsmotion.data.velocity import smoothed_speed_and_noise

    t = np.linspace(0.0, 1.0, 101)
    x = np.stack([np.sin(t), t**2], axis=1)
    s1, n1 = smoothed_speed_and_noise(t, x, 0.1)
    s1[:] = -1.0
    s2, _ = smoothed_speed_and_noise(t, x, 0.1)
    assert np.all(s2 >= 0)
    x2 = x.copy()
    x2[:, 1] *= 2.0
    s3, _ = smoothed_speed_and_noise(t, x2, 0.1)
    assert not np.allclose(s3, s2)
    assert np.all(smoothed_speed_and_noise(t, x, 0.1, noise=False)[1] == 0.0)


def test_a_slow_final_approach_is_timed_accurately():
    """ẋ = −‖x‖ x slows down near the goal: from ‖x₀‖ = 1 it enters ‖x‖ ≤ 0.01 at t = 1/0.01 − 1
    = 99 s, a time that a position error δ near the ball shifts by δ/0.01².  The step tolerance is
    relative to the distance to the goal, so the arrival time is still right to 0.1 %."""
    from dsmotion.learners._convergence import arrivals

    model = _Counting(field=lambda X: -np.linalg.norm(X, axis=1)[:, None] * X)
    starts = np.array([[1.0, 0.0], [0.0, -1.0], [0.6, 0.8]])
    times, _ = arrivals(model, starts, np.zeros(2), 0.01, np.full(3, 200.0), 1.0)
    assert np.allclose(times, 99.0, rtol=1e-3), times
