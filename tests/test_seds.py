"""SEDS training (dsmotion.learners.seds): objectives and gradients, the parametrisation's
constraints, scaling, initialisation, LASA quality, degenerate data and rejected options."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from scipy.stats import multivariate_normal

import dsmotion
from dsmotion.data import Demonstrations, load_lasa
from dsmotion.errors import (
    DemonstrationError,
    InvalidInputError,
    InvalidParameterError,
    NotFittedError,
)
from dsmotion.learners import make_learner
from dsmotion.learners._gmm import fit_gmm, gaussian_log_densities
from dsmotion.learners.seds import (
    LEARNER_TRIM,
    OBJECTIVES,
    SEDS,
    SEDSObjective,
    _split_responsibilities,
)
from dsmotion.metrics import convergence_rate, seds_error

# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------


def _problem(d, objective, K=3, n=60, seed=0, with_rate=False):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, d))
    V = -X @ rng.normal(size=(d, d)).T * 0.5 + 0.3 * rng.normal(size=(n, d))
    kw = {}
    if with_rate:
        U = 2.0 * rng.normal(size=(40, d))
        kw = dict(
            rate_points=U, min_rate=3.0, rate_weight=0.7, far=(rng.random(40) > 0.3).astype(float)
        )
    w = rng.random(n) + 0.5
    return SEDSObjective(X, V, K, objective, weights=w, **kw), rng


def _fd_error(prob, theta):
    """Smallest (over step sizes) max-abs difference between the analytic gradient and central
    finite differences, relative to the gradient's largest entry."""
    _, g = prob.value_and_grad(theta)
    best = np.inf
    for h in (1e-5, 1e-6, 1e-7):
        fd = np.empty_like(theta)
        for i in range(theta.size):
            e = np.zeros_like(theta)
            e[i] = h
            fd[i] = (prob(theta + e) - prob(theta - e)) / (2 * h)
        best = min(best, float(np.max(np.abs(fd - g)) / np.max(np.abs(g))))
    return best


def line_demos(n=200, start=(4.0, 3.0), dt=0.01):
    s = np.linspace(0.0, 1.0, n)[:, None]
    return Demonstrations.from_arrays([(1.0 - s) * np.asarray(start)], dt=dt)


def synthetic_demos(d, n_demos=4, n_points=250, seed=0):
    """Demonstrations of a nonlinear stable system in d dimensions: a rotating contraction whose
    rotation rate depends on the distance to the goal (0)."""
    rng = np.random.default_rng(seed)
    S = rng.normal(size=(d, d))
    S = 0.8 * (S - S.T)
    dt = 0.02
    out = []
    for _ in range(n_demos):
        x = rng.normal(size=d) * 2.0
        P = [x]
        for _ in range(n_points - 1):
            r = np.linalg.norm(x)
            x = x + dt * (-x + np.tanh(r) * (S @ x))
            P.append(x)
        out.append(np.array(P))
    return Demonstrations.from_arrays(out, dt=dt, goal=np.zeros(d), goal_tolerance=np.inf)


def _seds(model):
    """The SEDS model inside the speed limit the learner returns by default."""
    return model.base if isinstance(model, dsmotion.SpeedLimitedDS) else model


def _assert_stable(model):
    A = np.asarray(_seds(model).a)
    lam = np.linalg.eigvalsh(A + np.swapaxes(A, 1, 2))
    assert np.all(lam < 0), lam.max()


# ---------------------------------------------------------------------------------------------
# objectives and gradients
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("d", [2, 3, 7])
@pytest.mark.parametrize("objective", OBJECTIVES)
@pytest.mark.parametrize("with_rate", [False, True])
def test_gradient_matches_central_differences(d, objective, with_rate):
    prob, rng = _problem(d, objective, with_rate=with_rate, seed=d)
    theta = 0.5 * rng.normal(size=prob.size)
    assert _fd_error(prob, theta) < 1e-5


@pytest.mark.parametrize("objective", OBJECTIVES)
def test_free_slope_gradient(objective):
    """∂J/∂A of the free-A entry point (used by the constrained-solver comparison)."""
    prob, rng = _problem(3, objective, with_rate=True, seed=11)
    theta = 0.5 * rng.normal(size=prob.size)
    A = -np.eye(3) + 0.4 * rng.normal(size=(prob.K, 3, 3))
    J, _, GA = prob.value_and_grad_free_a(theta, A)
    assert J == pytest.approx(prob.value_and_grad_free_a(theta, A)[0])
    fd = np.empty_like(A)
    h = 1e-6
    for idx in np.ndindex(A.shape):
        E = np.zeros_like(A)
        E[idx] = h
        fd[idx] = (
            prob.value_and_grad_free_a(theta, A + E)[0]
            - prob.value_and_grad_free_a(theta, A - E)[0]
        ) / (2 * h)
    assert np.max(np.abs(fd - GA)) <= 1e-6 * np.max(np.abs(GA))
    # with the A of θ itself the two entry points agree
    A_theta = prob.parameters(theta)["a"]
    assert prob.value_and_grad_free_a(theta, A_theta)[0] == pytest.approx(prob(theta), rel=1e-12)


def test_likelihood_value_matches_the_joint_gaussian_mixture():
    """J (thesis 3.16) against scipy's multivariate normal of the joint covariance built
    from (3.3): Σ_ẋx = AΣ, Σ_ẋẋ = AΣAᵀ + S, μ_ẋ = Aμ."""
    prob, rng = _problem(3, "likelihood", K=4)
    theta = 0.5 * rng.normal(size=prob.size)
    p = prob.parameters(theta)
    Z = np.hstack([prob.X, prob.V])
    dens = np.zeros(prob.n)
    for k in range(prob.K):
        A, S = p["a"][k], p["covariances"][k]
        cov = np.block([[S, S @ A.T], [A @ S, A @ S @ A.T + p["s"][k]]])
        mean = np.concatenate([p["means"][k], A @ p["means"][k]])
        dens += p["priors"][k] * multivariate_normal(mean, cov).pdf(Z)
    expected = -np.dot(prob.weights, np.log(dens))
    assert prob(theta) == pytest.approx(expected, rel=1e-10)
    assert np.allclose(prob.log_likelihoods(theta), np.log(dens), rtol=1e-10)


def test_regression_objectives_match_the_core_model():
    """MSE (T-RO Eq. 16) and the smoothed ē computed through the Rust SEDSModel."""
    rng = np.random.default_rng(3)
    X = rng.normal(size=(80, 2)) * 2
    V = -X + 0.2 * rng.normal(size=(80, 2))
    for objective in ("mse", "seds_error"):
        prob = SEDSObjective(X, V, 3, objective, tau=1e-12)
        theta = 0.4 * rng.normal(size=prob.size)
        p = prob.parameters(theta)
        model = dsmotion.SEDSModel(p["priors"], p["means"], p["covariances"], p["a"], np.zeros(2))
        F = model.velocity_batch(X)
        assert np.allclose(F, prob.velocities(theta), rtol=1e-10, atol=1e-12)
        if objective == "mse":
            assert prob(theta) == pytest.approx(np.mean(np.sum((F - V) ** 2, axis=1)), rel=1e-10)
        else:
            demos = Demonstrations.from_arrays(
                [X], velocities_list=[V], dt=0.01, goal_tolerance=np.inf
            )
            assert prob(theta) == pytest.approx(seds_error(model, demos), rel=1e-7)


def test_convergence_regulariser_value():
    prob, rng = _problem(2, "mse", with_rate=True)
    theta = 0.5 * rng.normal(size=prob.size)
    base = SEDSObjective(prob.X, prob.V, prob.K, "mse", weights=prob.weights)
    rate = prob.rate_points
    U = rate.points
    f = _velocities_at(prob, theta, U)
    rho = -np.sum(U * f, axis=1) / np.sum(U * U, axis=1)
    slack = np.maximum(prob.min_rate - rho, 0.0) * rate.mask
    expected = prob.rate_weight * np.mean((slack / prob.min_rate) ** 2)
    assert prob(theta) - base(theta) == pytest.approx(expected, rel=1e-10)


def _velocities_at(prob, theta, U):
    p = prob.parameters(theta)
    model = dsmotion.SEDSModel(p["priors"], p["means"], p["covariances"], p["a"], np.zeros(prob.d))
    return model.velocity_batch(U)


# ---------------------------------------------------------------------------------------------
# the parametrisation
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("d", [1, 2, 7])
def test_every_parameter_vector_is_feasible(d):
    """Constraints (3.18) hold by construction, even for wild θ, and the core accepts them."""
    prob = SEDSObjective(np.ones((5, d)), np.ones((5, d)), 4, "likelihood", eps_a=1e-2)
    rng = np.random.default_rng(d)
    for scale in (1e-3, 1.0, 30.0):
        theta = scale * rng.normal(size=prob.size)
        p = prob.parameters(theta)
        A = p["a"]
        assert np.all(np.linalg.eigvalsh(A + np.swapaxes(A, 1, 2)) <= -2e-2 * (1 - 1e-9))
        assert np.all(np.linalg.eigvalsh(p["covariances"]) >= 1e-4 * (1 - 1e-9))
        assert np.all(np.linalg.eigvalsh(p["s"]) >= 1e-4 * (1 - 1e-9))
        assert p["priors"].sum() == pytest.approx(1.0) and np.all(p["priors"] > 0)
        model = dsmotion.SEDSModel(p["priors"], p["means"], p["covariances"], A, np.zeros(d))
        assert model.dim == d


def test_parameters_round_trip_and_projection():
    prob = SEDSObjective(np.ones((5, 3)), np.ones((5, 3)), 2, "likelihood")
    rng = np.random.default_rng(1)
    theta = rng.normal(size=prob.size)
    p = prob.parameters(theta)
    back = prob.parameters(
        prob.blocks_from_parameters(p["priors"], p["means"], p["covariances"], p["a"], p["s"])
    )
    for key in p:
        assert np.allclose(back[key], p[key], atol=1e-9), key
    # an unstable A is projected just inside the constraint set
    A_bad = np.stack([np.eye(3), np.diag([1.0, -2.0, 0.0])])
    q = prob.parameters(
        prob.blocks_from_parameters(p["priors"], p["means"], p["covariances"], A_bad, p["s"])
    )
    assert np.all(np.linalg.eigvalsh(q["a"] + np.swapaxes(q["a"], 1, 2)) < 0)


def test_model_is_mapped_back_to_data_units_exactly():
    """f_data(x) = s_v f'((x − x*)/s_x) with A = (s_v/s_x)A', μ = s_x μ' + x*, Σ = s_x² Σ'."""
    demos = load_lasa("Angle").shifted([30.0, -20.0])
    learner = SEDS(
        n_components=4, n_restarts=1, max_iter=20, check_convergence=False, speed_limit_factor=None
    )
    model = learner.fit(demos)
    r = learner.result_
    assert np.allclose(model.goal, demos.goal)
    X, _ = demos.stacked()
    prob = SEDSObjective((X - demos.goal) / r.position_scale, np.zeros_like(X), 4, "mse")
    # rebuild θ from the model itself in normalised units and compare velocities
    p_norm = dict(
        priors=np.asarray(model.priors),
        means=(np.asarray(model.means) - demos.goal) / r.position_scale,
        covariances=np.asarray(model.covariances) / r.position_scale**2,
        a=np.asarray(model.a) * r.position_scale / r.velocity_scale,
    )
    theta = prob.blocks_from_parameters(**p_norm)
    assert np.allclose(
        model.velocity_batch(X), r.velocity_scale * prob.velocities(theta), rtol=1e-8, atol=1e-9
    )
    assert np.allclose(model.velocity(demos.goal), 0.0, atol=1e-9)


# ---------------------------------------------------------------------------------------------
# initialisation
# ---------------------------------------------------------------------------------------------
def test_em_matches_sklearn():
    sklearn_mixture = pytest.importorskip("sklearn.mixture")
    rng = np.random.default_rng(0)
    Z = np.vstack([rng.normal(size=(150, 3)) * 0.3 + c for c in ([0, 0, 0], [3, 0, 1], [0, 4, -2])])
    ours = max(
        (
            fit_gmm(Z, 3, np.random.default_rng(s), reg=1e-6, max_iter=300, tol=1e-9)
            for s in range(3)
        ),
        key=lambda g: g.mean_log_likelihood,
    )
    ref = sklearn_mixture.GaussianMixture(
        3, reg_covar=1e-6, n_init=3, random_state=0, tol=1e-9
    ).fit(Z)
    assert ours.mean_log_likelihood == pytest.approx(ref.score(Z), abs=1e-4)
    ll = np.log(ours.weights)[:, None] + gaussian_log_densities(Z, ours.means, ours.covariances)
    assert np.allclose(ours.responsibilities.sum(axis=0), 1.0)
    assert np.all(np.isfinite(ll))


def test_em_survives_duplicated_and_collinear_data():
    Z = np.repeat(np.c_[np.linspace(0, 1, 10), np.zeros(10)], 5, axis=0)
    g = fit_gmm(Z, 4, np.random.default_rng(0), reg=1e-3)
    assert np.all(np.isfinite(g.covariances)) and np.all(np.linalg.eigvalsh(g.covariances) > 0)


def test_split_initialisation_cuts_by_arc_length():
    fr = [np.linspace(0, 1, 9), np.array([0.0, 0.1, 0.9, 1.0])]
    resp = _split_responsibilities(fr, 3)
    assert resp.shape == (3, 13) and np.all(resp.sum(axis=0) == 1)
    assert resp[:, :9].argmax(axis=0).tolist() == [0, 0, 0, 1, 1, 1, 2, 2, 2]
    assert resp[:, 9:].argmax(axis=0).tolist() == [0, 0, 2, 2]


# ---------------------------------------------------------------------------------------------
# training on LASA
# ---------------------------------------------------------------------------------------------
def test_angle_defaults_reach_the_targets():
    demos = load_lasa("Angle")
    learner = SEDS(seed=0)
    model = learner.fit(demos)
    assert isinstance(model, dsmotion.SpeedLimitedDS) and isinstance(model.base, dsmotion.SEDSModel)
    assert np.array_equal(model.base.a, learner.seds_model_.a)
    _assert_stable(model)
    assert seds_error(model, demos) <= 0.25
    assert convergence_rate(model, demos, n_starts=200) == 1.0
    r = learner.result_
    assert r.n_components == 16 and r.n_restarts == 2 and len(r.restart_values) == 2
    assert r.objective_value <= min(r.restart_values) + 1e-12
    assert r.convergence_check["reached"] == 1.0
    meta = learner.metadata_
    assert json.loads(json.dumps(meta)) == meta and meta["method"] == "seds"
    # the model file round-trips with the metadata
    again = dsmotion.model_from_json(model.to_json(metadata=meta))
    assert np.allclose(
        again.velocity_batch(demos.stacked()[0][:50]), model.velocity_batch(demos.stacked()[0][:50])
    )


@pytest.mark.parametrize("objective", ["likelihood", "mse"])
def test_paper_objectives_train_and_improve(objective):
    demos = load_lasa("Sine")
    learner = SEDS(n_components=5, objective=objective, n_restarts=2, max_iter=120, screen_iter=20)
    model = learner.fit(demos)
    _assert_stable(model)
    r = learner.result_
    assert np.isfinite(r.objective_value) and r.n_iter > 0
    assert seds_error(model, demos) < 0.6
    assert convergence_rate(model, demos, n_starts=100) == 1.0


def test_convergence_check_repairs_slow_regions():
    """Without regulariser points and with a tiny ε_A, some starts on Line do not reach the goal
    in time; the check finds them and the repair fixes them."""
    demos = load_lasa("Line")
    kw = dict(
        n_components=6,
        n_restarts=1,
        max_iter=150,
        eps_a=1e-3,
        n_rate_points=0,
        n_check=200,
        trim_rest=False,
    )
    plain = SEDS(check_convergence=False, **kw).fit(demos)
    learner = SEDS(**kw)
    repaired = learner.fit(demos)
    assert convergence_rate(plain, demos, n_starts=200) < 1.0
    assert learner.result_.convergence_check["rounds"] >= 1
    assert convergence_rate(repaired, demos, n_starts=200) == 1.0
    _assert_stable(repaired)


def _min_rate_about(model, goal, radius, n=360):
    """Least contraction rate −(x−x*)ᵀf(x)/‖x−x*‖² on a circle of the given radius about the goal."""
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    X = goal + radius * np.column_stack([np.cos(a), np.sin(a)])
    E = X - goal
    return float(np.min(-np.sum(model.velocity_batch(X) * E, axis=1) / radius**2))


def test_goal_rate_points_make_the_last_millimetres_fast(monkeypatch):
    """DoubleBendedLine (seed 1): without rate points about the goal, the fit contracts at
    0.03/s across the direction the demonstrations arrive from, and 28 % of the starts are not
    within 0.2 % of the diagonal after the metric's horizon; with them (the default) the rate there
    is above λ/2 and every start arrives."""
    from dsmotion.learners.seds import objective

    demos = load_lasa("DoubleBendedLine")
    lo, hi = demos.bounding_box()
    diag = float(np.linalg.norm(hi - lo))
    lam = 2.0 / float(np.mean(demos.durations()))  # λ of the regulariser (min_rate = 2)
    # (the plain fit without the check either: the check's demo-start reproductions repair it too)
    # The slow local optimum is one L-BFGS trajectory: the Rust objective kernel agrees with the
    # NumPy objective to 1e-14 but 400 iterations end elsewhere, so the plain fit takes NumPy's.
    model = SEDS(seed=1).fit(demos)
    for r in (0.002 * diag, 0.01 * diag):
        assert _min_rate_about(model, demos.goal, r) > 0.5 * lam
    assert convergence_rate(model, demos, n_starts=300, tol=0.002 * diag) == 1.0
    _assert_stable(model)
    # The counterfactual, where this machine's floating point reproduces it: the slow optimum is
    # the end of one L-BFGS trajectory, and another CPU's BLAS and SIMD exp (an AMD EPYC against
    # the Intel Xeon it was found on) end the same 400 iterations elsewhere, fast at the goal.
    with monkeypatch.context() as m:
        m.setattr(objective, "USE_KERNEL", False)
        plain = SEDS(seed=1, n_goal_rate_points=0, check_convergence=False, jitter=0.0).fit(demos)
    rates = [_min_rate_about(plain, demos.goal, r) for r in (0.002 * diag, 0.01 * diag)]
    if not all(rate < 0.25 * lam for rate in rates):
        pytest.skip(
            f"the plain fit is not in the slow optimum here (rates {rates} against λ {lam})"
        )
    assert convergence_rate(plain, demos, n_starts=300, tol=0.002 * diag) < 0.9


def test_check_starts_on_the_faces_find_a_slow_rim():
    """LShape with the defaults: with interior check starts only, one of the metric's 1000 starts
    (0.7 mm inside the box's top edge) crept at 0.8 mm/s and missed the horizon; the check's starts
    on the faces find that strip and every start arrives."""
    demos = load_lasa("LShape")
    learner = SEDS()
    model = learner.fit(demos)
    assert (
        learner.metadata_["convergence_check"]["n_starts"] >= 700
    )  # 500 inside + 250 on the faces
    assert convergence_rate(model, demos, n_starts=1000) == 1.0
    _assert_stable(model)


def test_extra_rate_points_are_used_and_checked():
    """40 rate points beyond Angle's start, where the plain fit contracts at 0.26–0.32 λ: asked
    for λ there, the fit contracts faster at all of them."""
    demos = load_lasa("Angle")
    kw = dict(n_components=4, n_restarts=1, max_iter=150, check_convergence=False, trim_rest=False)
    far = np.array([-45.0, 10.0]) + np.random.default_rng(0).uniform(-2.0, 2.0, (40, 2))
    plain, learner = SEDS(**kw).fit(demos), SEDS(extra_rate_points=far, **kw)
    model = learner.fit(demos)
    assert learner.metadata_["n_extra_rate_points"] == 40
    lam = 2.0 / float(np.mean(demos.durations()))
    E = far - demos.goal
    rate = lambda m: -np.sum(m.velocity_batch(far) * E, axis=1) / np.sum(E * E, axis=1)
    assert rate(plain).max() < 0.4 * lam
    assert rate(model).min() > 0.35 * lam and np.median(rate(model)) > 0.6 * lam
    _assert_stable(model)
    with pytest.raises(InvalidParameterError, match="extra_rate_points.*3-D points for 2-D"):
        SEDS(extra_rate_points=np.zeros((2, 3)) + 1.0, **kw).fit(demos)


def test_bic_selects_the_argmin():
    demos = load_lasa("Sine")[0:2]
    learner = SEDS(
        n_components="bic",
        k_range=(1, 3),
        objective="likelihood",
        n_restarts=1,
        max_iter=40,
        check_convergence=False,
    )
    learner.fit(demos)
    bic = learner.result_.bic
    assert sorted(bic) == [1, 2, 3]
    assert learner.result_.n_components == min(bic, key=bic.get)
    assert json.dumps(learner.metadata_["bic"])


def test_registry_and_trajectory_input():
    demos = load_lasa("Line")
    model = make_learner("seds", n_components=3, max_iter=30, n_restarts=1).fit(demos[0])
    _assert_stable(model)
    assert np.allclose(model.goal, demos[0].end)


def test_fixed_seed_is_reproducible():
    demos = load_lasa("Worm")[0:3]
    kw = dict(n_components=4, n_restarts=2, max_iter=60, screen_iter=10, seed=5)
    a, b = SEDS(**kw).fit(demos), SEDS(**kw).fit(demos)
    assert np.array_equal(np.asarray(_seds(a).a), np.asarray(_seds(b).a))


# ---------------------------------------------------------------------------------------------
# degenerate data
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("objective", OBJECTIVES)
def test_single_straight_demo(objective):
    demos = line_demos()
    model = SEDS(n_components=3, objective=objective, max_iter=100).fit(demos)
    _assert_stable(model)
    x0 = demos[0].start
    f = model.velocity(x0)
    assert np.all(np.isfinite(f)) and np.dot(f, -x0) > 0.9 * np.linalg.norm(f) * np.linalg.norm(x0)
    assert convergence_rate(model, demos, n_starts=100) == 1.0


def test_duplicated_points_and_demos():
    P = np.repeat(np.linspace(1, 0, 100)[:, None] * np.array([[3.0, -1.0]]), 2, axis=0)
    demos = Demonstrations.from_arrays([P, P, P], dt=0.01)
    model = SEDS(n_components=4, max_iter=80).fit(demos)
    _assert_stable(model)
    assert seds_error(model, demos) < 0.3


def test_too_many_components_is_a_clear_error():
    demos = line_demos(n=12)
    with pytest.raises(InvalidParameterError, match="n_components"):
        SEDS(n_components=50).fit(demos)
    with pytest.raises(InvalidParameterError, match="k_range"):
        SEDS(n_components="bic", k_range=(40, 50)).fit(demos)
    # K that the data just support works
    _assert_stable(SEDS(n_components=6, max_iter=30).fit(demos))


def test_no_motion_is_a_demonstration_error():
    still = Demonstrations.from_arrays([np.zeros((20, 2))], dt=0.1)
    with pytest.raises(DemonstrationError):
        SEDS().fit(still)
    P = np.linspace(1, 0, 20)[:, None] * np.ones((1, 2))
    frozen = Demonstrations.from_arrays([P], velocities_list=[np.zeros_like(P)], dt=0.1)
    with pytest.raises(DemonstrationError):
        SEDS().fit(frozen)


@pytest.mark.parametrize("d", [3, 7])
def test_higher_dimensions(d):
    demos = synthetic_demos(d)  # exponential approach, no rest to trim: its 5 % tail is data
    learner = SEDS(n_components=4, n_restarts=1, max_iter=150, trim_rest=False)
    model = learner.fit(demos)
    assert model.dim == d
    _assert_stable(model)
    assert seds_error(model, demos) < 0.3
    assert convergence_rate(model, demos, n_starts=100) == 1.0


# ---------------------------------------------------------------------------------------------
# rejected options and inputs
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs",
    [
        dict(n_components=0),
        dict(n_components=-2),
        dict(n_components=2.5),
        dict(n_components=True),
        dict(n_components="auto"),
        dict(objective="maximum"),
        dict(objective=None),
        dict(n_restarts=0),
        dict(max_iter=0),
        dict(max_iter=10.0),
        dict(seed=-1),
        dict(subsample=0),
        dict(subsample="every"),
        dict(subsample=1.5),
        dict(init="kmeans"),
        dict(k_range=(0, 3)),
        dict(k_range=(4, 2)),
        dict(k_range=5),
        dict(tol=0.0),
        dict(tol=float("nan")),
        dict(eps_a=0.0),
        dict(eps_a=-1e-3),
        dict(eps_a=float("inf")),
        dict(reg=1e-5),
        dict(eps_sigma="small"),
        dict(rate_weight=-1.0),
        dict(min_rate=float("nan")),
        dict(n_rate_points=-1),
        dict(n_goal_rate_points=-3),
        dict(extra_rate_points=[[np.nan, 0.0]]),
        dict(extra_rate_points="here"),
        dict(extra_rate_points=np.zeros((0, 2))),
        dict(n_goal_rate_points=2.5),
        dict(goal_rate_radius=0.0),
        dict(goal_rate_radius=float("inf")),
        dict(slow_fraction=-0.1),
        dict(check_convergence="yes"),
        dict(trim_rest="yes"),
        dict(speed_limit_factor=0.0),
        dict(speed_limit_factor=float("inf")),
        dict(speed_limit_factor=True),
        dict(n_check=0),
        dict(check_horizon=0.0),
        dict(max_repairs=-1),
        dict(screen_iter=0),
    ],
)
def test_rejected_options(kwargs):
    with pytest.raises(InvalidParameterError) as info:
        SEDS(**kwargs)
    assert f"`{next(iter(kwargs))}`" in str(info.value)


def test_rejected_inputs_and_unfitted_use():
    learner = SEDS()
    with pytest.raises(NotFittedError):
        _ = learner.model_
    with pytest.raises(NotFittedError):
        _ = learner.metadata_
    with pytest.raises(InvalidInputError):
        learner.fit(np.zeros((10, 2)))
    with pytest.raises(InvalidParameterError):
        SEDSObjective(np.zeros((3, 2)), np.zeros((3, 2)), 2, "maximum")


# ---------------------------------------------------------------------------------------------
# a user's own recordings (issue 10): 3-D reaches at rest at both ends, any unit and rate
# ---------------------------------------------------------------------------------------------
def _reaches(rate_hz=100.0, scale=1.0, n_demos=5, noise=0.0, goal_spread=0.0, seed=1):
    from dsmotion.data.synthetic import reach_demonstrations

    return reach_demonstrations(
        n_demos=n_demos,
        rate_hz=rate_hz,
        scale=scale,
        noise=noise,
        goal_spread=goal_spread,
        seed=seed,
    )


def _accepted(learner, model, demos):
    """The acceptance report says: every demo start arrives within 2x its motion duration, the
    random starts converge, and the speed in the 2x box is at most 1.5x the demos' peak."""
    from dsmotion.learners._prepare import peak_speed

    rep = learner.result_.acceptance
    assert learner.result_.accepted and rep.accepted, rep.failures
    assert len(rep.arrival_times) == demos.n_demos
    assert all(
        t is not None and t <= 2.0 * d for t, d in zip(rep.arrival_times, rep.demo_durations)
    )
    assert rep.peak_speed_ratio <= 1.5 and rep.convergence_rate == 1.0
    assert isinstance(model, dsmotion.SpeedLimitedDS)
    assert model.max_speed == pytest.approx(1.25 * peak_speed(demos))


@pytest.mark.parametrize(
    "rate_hz, scale, n_demos, noise, goal_spread, seed",
    [
        (1000.0, 1.0, 5, 0.0, 0.0, 1),
        (100.0, 1000.0, 5, 0.0, 0.0, 1),
        (1000.0, 1000.0, 1, 0.0, 0.0, 2),
        (100.0, 1.0, 1, 0.0, 0.0, 2),
        (100.0, 1.0, 5, 0.01, 0.0, 3),
        (1000.0, 1000.0, 5, 0.002, 0.005, 5),
    ],
)
def test_reaches_arrive_from_every_demo_start(rate_hz, scale, n_demos, noise, goal_spread, seed):
    demos = _reaches(rate_hz, scale, n_demos, noise, goal_spread, seed)
    learner = SEDS()
    with warnings.catch_warnings():
        warnings.simplefilter("error", dsmotion.FitWarning)  # a failed check would warn
        model = learner.fit(demos)
    _accepted(learner, model, demos)
    _assert_stable(model)


def test_reaches_start_crawl_is_repaired_by_dropping_the_acceleration_phase(monkeypatch):
    """5 reaches at 100 Hz (issue 10): keeping the slow starts, the reproduction from reach_2's
    start (on the early paths of the others) crawled at 15-20 mm/s for 2 s and was still 7-9 mm
    from the goal after 2x its 1.74 s.  The check sees it; with one seed only
    (``n_candidates=1``) the repair refits with the start's acceleration phase trimmed, and
    every start arrives; by default further seeds are tried first and one of them arrives."""
    from dsmotion.learners.seds import objective

    demos = _reaches(100.0)
    # the mechanism, without the jittered copies (which remove the crawl: below), on the NumPy
    # objective's L-BFGS trajectory (the Rust kernel's, equal to 1e-14, ends in a fit that arrives)
    monkeypatch.setattr(objective, "USE_KERNEL", False)
    kept = SEDS(trim_rest=dict(LEARNER_TRIM), n_candidates=1, jitter=0.0)  # a dict: no fallback
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        kept.fit(demos)
    # The crawl is the end of one L-BFGS trajectory: where this machine's floating point (BLAS,
    # SIMD exp) ends it elsewhere and the kept fit arrives, there is nothing to repair.
    crawled = any(
        issubclass(w.category, dsmotion.FitWarning) and "reach_2" in str(w.message) for w in caught
    )
    learner = SEDS(n_candidates=1, jitter=0.0)
    model = learner.fit(demos)
    _accepted(learner, model, demos)
    if crawled:
        assert kept.result_.accepted is False and kept.result_.acceptance.arrival_times[2] is None
        assert learner.result_.trim_rest is True and learner.result_.n_candidates == 2
    else:
        assert kept.result_.accepted is True
    default = SEDS(jitter=0.0)
    model = default.fit(demos)
    if crawled:
        assert default.result_.n_candidates >= 3
    _accepted(default, model, demos)
    monkeypatch.undo()
    jittered = SEDS()  # the default jitter: the first fit arrives from every start
    model = jittered.fit(demos)
    _accepted(jittered, model, demos)


def test_cshape_is_accepted_without_dropping_the_acceleration_phase():
    """LASA CShape: the first fit (seed 0) left three demo starts 36-40 mm from the goal after 2x
    their duration; the only repair was the refit with the acceleration phase trimmed, ē 0.379.
    With the default jittered copies a further seed (``n_candidates``) gives an accepted fit with
    the slow starts kept.  Without them (``jitter=0``) the third seed's fit was accepted until the
    check also integrated from the points 1 % about each start (dsmotion.learners._arrival): now
    none of the 3 seeds passes those, and the refit without the acceleration phase is kept."""
    demos = load_lasa("CShape")
    default = SEDS()
    model = default.fit(demos)
    r = default.result_
    assert r.trim_rest == dict(LEARNER_TRIM) and 1 < r.n_candidates <= 3 and r.seed != 0
    _accepted(default, model, demos)
    assert seds_error(model, demos) < 0.2
    bare = SEDS(jitter=0.0)
    model = bare.fit(demos)
    assert bare.result_.trim_rest is True and bare.result_.n_candidates == 4
    _accepted(bare, model, demos)
    assert seds_error(model, demos) < 0.4


def test_n_candidates_is_validated():
    for bad in (0, -1, 1.5, "3", True):
        with pytest.raises(InvalidParameterError, match="n_candidates"):
            SEDS(n_candidates=bad)


def test_reaches_far_field_is_fast_without_the_speed_limit():
    """The issue's 8-34 m/s far from 1 m/s demos: far from the data the widest component's
    A_k (x − x*) takes over (here |A| ~ 18/s: the component next to the goal, where the approach
    is fast relative to the distance); the speed limit bounds the returned model."""
    from dsmotion.learners._prepare import peak_speed

    demos = _reaches(1000.0)
    learner = SEDS()
    model = learner.fit(demos)
    lo, hi = demos.bounding_box()
    G = 0.5 * (lo + hi) + (hi - lo) * np.random.default_rng(0).uniform(-1.0, 1.0, (4000, 3))
    bare = np.linalg.norm(learner.seds_model_.velocity_batch(G), axis=1).max() / peak_speed(demos)
    limited = np.linalg.norm(model.velocity_batch(G), axis=1).max() / peak_speed(demos)
    assert bare > 3.0 and limited <= 1.25 + 1e-9
    unlimited = SEDS(speed_limit_factor=None).fit(demos)
    assert isinstance(unlimited, dsmotion.SEDSModel)


def test_reaches_millimetres_equal_metres():
    """1 kHz reaches in m and in mm: before the fit ran on the grid of the normalised coordinates
    the two models differed by 13 % (median) at the demo points; now by rounding only."""
    m = _reaches(1000.0)
    mm = _reaches(1000.0, 1000.0)
    a, b = SEDS().fit(m), SEDS().fit(mm)
    X = np.vstack([tr.positions for tr in m])
    Fa, Fb = a.velocity_batch(X), b.velocity_batch(1000.0 * X) / 1000.0
    na = np.linalg.norm(Fa, axis=1)
    rel = np.linalg.norm(Fa - Fb, axis=1)[na > 0] / na[na > 0]  # (0 at the goal itself)
    assert rel.max() <= 1e-6


def test_failed_acceptance_warns_with_the_numbers():
    """No repair possible (no check, two iterations): the fit returns, with a FitWarning that
    names the failing numbers and ``accepted`` False, never silently."""
    demos = _reaches(100.0, n_demos=2)
    learner = SEDS(
        n_components=3, max_iter=2, n_restarts=1, check_convergence=False, speed_limit_factor=None
    )
    with pytest.warns(dsmotion.FitWarning, match="acceptance check"):
        model = learner.fit(demos)
    assert learner.result_.accepted is False and learner.result_.acceptance.failures
    assert isinstance(model, dsmotion.SEDSModel)
