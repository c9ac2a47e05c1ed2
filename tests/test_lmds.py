"""Tests of LMDS training (python/dsmotion/learners/lmds/ and learners/_gp.py).

Independent checks: the GP helpers against the core's GaussianProcess and scikit-learn, the
marginal-likelihood gradient against finite differences, the fitted models against the NumPy
reference evaluator, rotations against their defining identities, and locality / stability claims
against rollouts and evaluations far from, near and at the goal.
"""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

import dsmotion
import dsmotion.reference as ref
from dsmotion import metrics
from dsmotion.data import Demonstrations, load_lasa
from dsmotion.errors import (
    DemonstrationError,
    InvalidInputError,
    InvalidParameterError,
    NotFittedError,
)
from dsmotion.learners import make_learner
from dsmotion.learners._gp import (
    Hyperparameters,
    SequentialGP,
    fit_hyperparameters,
    log_marginal_likelihood,
)
from dsmotion.learners._prepare import peak_speed
from dsmotion.learners.lmds import LMDS, modulation_data, update
from dsmotion.rollout import rollout_batch


# ------------------------------------------------------------------------------------------------
# data
# ------------------------------------------------------------------------------------------------
def _lmds(model):
    """The LMDS model inside the speed limit the learner returns by default."""
    return model.base if isinstance(model, dsmotion.SpeedLimitedDS) else model


def spiral_demos_3d(n_demos=4, T=300, seed=0):
    """A family of 3-D curves spiralling down to the origin, at rest at both ends."""
    rng = np.random.default_rng(seed)
    u = np.linspace(0.0, 1.0, T)
    s = 3 * u**2 - 2 * u**3
    trajs = []
    for _ in range(n_demos):
        R = rng.uniform(9.0, 11.0)
        th = rng.uniform(-0.2, 0.2)
        H = rng.uniform(5.0, 7.0)
        w = 1.5 * math.pi
        P = (1 - s)[:, None] * np.stack(
            [R * np.cos(w * s + th), R * np.sin(w * s + th), H * (1 - s)], axis=1
        )
        trajs.append(P)
    return Demonstrations.from_arrays(trajs, dt=0.01, goal=np.zeros(3))


def seds_2d():
    """A hand-built stable 2-D SEDS model (two components, goal at the origin)."""
    return dsmotion.SEDSModel(
        priors=[0.5, 0.5],
        means=[[-30.0, 10.0], [-10.0, 25.0]],
        covariances=[[[150.0, 20.0], [20.0, 100.0]], [[120.0, -10.0], [-10.0, 90.0]]],
        a=[[[-1.0, 0.6], [-0.6, -1.0]], [[-0.8, -0.3], [0.3, -1.2]]],
        goal=[0.0, 0.0],
    )


def seds_3d():
    return dsmotion.SEDSModel(
        priors=[0.6, 0.4],
        means=[[8.0, 3.0, 5.0], [2.0, 6.0, 2.0]],
        covariances=[np.diag([20.0, 20.0, 10.0]), np.diag([15.0, 25.0, 8.0])],
        a=[[[-1.0, 0.8, 0.0], [-0.8, -1.0, 0.1], [0.0, -0.1, -1.0]], -np.eye(3)],
        goal=[0.0, 0.0, 0.0],
    )


@pytest.fixture(scope="module")
def angle():
    return load_lasa("Angle")


@pytest.fixture(scope="module")
def sshape():
    return load_lasa("Sshape")


def reference_base(model):
    p = model.params
    if p["type"] == "linear":
        return ref.LinearDS(p["a"], p["goal"])
    if p["type"] == "seds":
        return ref.SEDSModel(p["priors"], p["means"], p["covariances"], p["a"], p["goal"])
    raise AssertionError(f"no reference for {p['type']}")


def reference_lmds(model):
    p = model.params
    gp = model.gp
    rgp = ref.GaussianProcess(
        gp.inputs, gp.outputs, gp.length_scales, gp.signal_variance, gp.noise_variance
    )
    return ref.LMDSModel(
        reference_base(model.base),
        rgp,
        p["kind"],
        goal=p["goal"],
        goal_radius=p["goal_radius"],
        blend_width=p["blend_width"],
        kappa_min=p["kappa_min"],
        kappa_max=p.get("kappa_max"),
    )


def box_points(demos, n, scale=1.5, seed=1):
    lo, hi = demos.bounding_box()
    c, h = 0.5 * (lo + hi), 0.5 * scale * (hi - lo)
    return c + h * np.random.default_rng(seed).uniform(-1, 1, size=(n, demos.dim))


# ------------------------------------------------------------------------------------------------
# GP helpers
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("d,m", [(2, 1), (2, 2), (3, 4)])
def test_lml_gradient_matches_finite_differences(d, m):
    rng = np.random.default_rng(d + m)
    X = rng.normal(size=(40, d)) * 3.0
    Y = np.sin(X[:, :1]) * np.arange(1, m + 1) + 0.1 * rng.normal(size=(40, m))
    theta = np.concatenate([np.log(rng.uniform(1.0, 3.0, d)), [math.log(1.3), math.log(0.05)]])
    val, grad = log_marginal_likelihood(theta, X, Y)
    h = 1e-5
    fd = np.empty_like(theta)
    for i in range(theta.size):
        e = np.zeros_like(theta)
        e[i] = h
        fd[i] = (
            log_marginal_likelihood(theta + e, X, Y, False)
            - log_marginal_likelihood(theta - e, X, Y, False)
        ) / (2 * h)
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-6 * max(1.0, abs(val)))


def test_lml_value_matches_scikit_learn():
    sk = pytest.importorskip("sklearn.gaussian_process")
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    rng = np.random.default_rng(3)
    X = rng.normal(size=(30, 2))
    Y = np.stack([np.sin(X[:, 0]), np.cos(X[:, 1])], axis=1) + 0.05 * rng.normal(size=(30, 2))
    ell, sf2, sn2 = np.array([0.7, 1.4]), 0.8, 0.02
    kernel = ConstantKernel(sf2) * RBF(ell) + WhiteKernel(sn2)
    gpr = sk.GaussianProcessRegressor(
        kernel=kernel, alpha=0.0, optimizer=None, normalize_y=False
    ).fit(X, Y)
    theta = np.concatenate([np.log(ell), [math.log(sf2), math.log(sn2)]])
    assert log_marginal_likelihood(theta, X, Y, False) == pytest.approx(
        gpr.log_marginal_likelihood_value_, rel=1e-10
    )


def test_hyperparameter_fit_improves_likelihood_within_bounds():
    rng = np.random.default_rng(4)
    X = rng.uniform(-5, 5, size=(80, 2))
    Y = np.stack([np.sin(X[:, 0] / 1.5), np.cos(X[:, 1] / 2.0)], axis=1) + 0.05 * rng.normal(
        size=(80, 2)
    )
    init = Hyperparameters(np.array([5.0, 5.0]), 1.0, 0.2)
    bounds = [(math.log(0.5), math.log(20.0))] * 2 + [
        (math.log(1e-3), math.log(10.0)),
        (math.log(1e-6), math.log(1.0)),
    ]
    h, info = fit_hyperparameters(
        X, Y, init, bounds, noise_ratio_bounds=(math.log(1e-4), math.log(0.25))
    )
    assert info["lml"] > info["lml_initial"] + 10
    assert np.all(h.length_scales >= 0.5 - 1e-9) and np.all(h.length_scales <= 20 + 1e-9)
    assert h.noise_variance / h.signal_variance <= 0.25 * (1 + 1e-9)
    assert h.noise_variance < 0.01  # the noise is small (σ = 0.05) and found so
    # the faster-varying coordinate gets the shorter length scale
    y = (np.sin(X[:, 0]) + np.cos(X[:, 1] / 3.0) + 0.05 * rng.normal(size=80))[:, None]
    h1, _ = fit_hyperparameters(X, y, init, bounds)
    assert h1.length_scales[0] < 3.0 and h1.length_scales[1] > 1.5 * h1.length_scales[0]
    # a tight ratio bound is active
    h2, _ = fit_hyperparameters(
        X, Y, init, bounds, noise_ratio_bounds=(math.log(0.1), math.log(0.2))
    )
    assert h2.noise_variance / h2.signal_variance >= 0.1 * (1 - 1e-9)
    # everything fixed: nothing moves
    h3, info3 = fit_hyperparameters(X, Y, init, bounds, free=np.zeros(4, dtype=bool))
    assert h3 == init and info3["n_iterations"] == 0


def test_sequential_gp_matches_core_gaussian_process():
    rng = np.random.default_rng(5)
    C = rng.uniform(-3, 3, size=(60, 2))
    Yc = np.stack([np.sin(C[:, 0]), C[:, 1] ** 2 / 9], axis=1)
    h = Hyperparameters(np.array([0.9, 1.3]), 0.7, 0.03)
    sgp = SequentialGP(C, h, capacity=25, m=2)
    sgp.start_with(C[:5], Yc[:5])
    for j in rng.permutation(np.arange(5, 60))[:20]:
        assert sgp.add(j, Yc[j])
    assert sgp.full
    X, Y = sgp.active()
    gp = dsmotion.GaussianProcess(X, Y, h.length_scales, h.signal_variance, h.noise_variance)
    np.testing.assert_allclose(sgp.mean, gp.predict_batch(C), rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(sgp.var, gp.variance_batch(C), rtol=1e-8, atol=1e-11)


# ------------------------------------------------------------------------------------------------
# modulation data
# ------------------------------------------------------------------------------------------------
def test_2d_angle_is_continuous_across_pi():
    # f = −x; the demo moves radially outward at t = 0 (angle from f to ẋ is exactly π) and curves
    # from below to above, so atan2 jumps between +π and −π there
    t = np.linspace(-1.0, 1.0, 401)
    P = np.stack([2.0 + t, 0.8 * t**2 / 2], axis=1)
    V = np.stack([np.ones_like(t), 0.8 * t], axis=1)
    demos = Demonstrations.from_arrays(
        [P], times_list=[t + 1.0], velocities_list=[V], goal_tolerance=np.inf, goal=np.zeros(2)
    )
    base = dsmotion.LinearDS(-np.eye(2), np.zeros(2))
    data = modulation_data(base, demos, learn_speed=False)
    phi = data.targets[0][:, 0]
    raw = np.arctan2(
        *(lambda F: (F[:, 0] * V[:, 1] - F[:, 1] * V[:, 0], np.einsum("ij,ij->i", F, V)))(-P)
    )
    assert np.max(np.abs(np.diff(raw))) > 6.0  # the raw angle jumps by ≈ 2π
    assert np.max(np.abs(np.diff(phi))) < 0.02  # the modulation data does not
    assert np.min(np.abs(phi)) < math.pi < np.max(np.abs(phi))  # and it does cross ±π
    # and φ really rotates f onto ẋ
    R = np.stack(
        [np.stack([np.cos(phi), -np.sin(phi)], 1), np.stack([np.sin(phi), np.cos(phi)], 1)], 1
    )
    G = np.einsum("nij,nj->ni", R, -P)
    cos = np.einsum("ij,ij->i", G, V) / np.linalg.norm(G, axis=1) / np.linalg.norm(V, axis=1)
    assert np.min(cos) > 1 - 1e-12


def test_3d_modulation_data_kinds_agree():
    demos = spiral_demos_3d()
    base = seds_3d()
    a = modulation_data(base, demos, kind="axis_angle", learn_speed=True)
    g = modulation_data(base, demos, kind="axis_gamma", learn_speed=True)
    Ya, Yg = np.concatenate(a.targets), np.concatenate(g.targets)
    axes, gamma = Yg[:, :3], Yg[:, 3]
    assert np.all((gamma >= 0) & (gamma <= math.pi))
    np.testing.assert_allclose(np.linalg.norm(axes, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(Ya[:, :3], gamma[:, None] * axes, atol=1e-12)
    np.testing.assert_allclose(Ya[:, 3], Yg[:, 4])
    # exp([ω]×) rotates f onto the direction of ẋ (Remark 3.57)
    X, _, F, V = a.stacked()
    Rm = ref.matrix_from_compact_axis_angle_batch(Ya[:, :3])
    G = np.einsum("nij,nj->ni", Rm, F)
    cos = np.einsum("ij,ij->i", G, V) / np.linalg.norm(G, axis=1) / np.linalg.norm(V, axis=1)
    assert np.min(cos) > 1 - 1e-10
    # κ = ‖ẋ‖/‖f‖ − 1, clipped at κ_min
    kappa = np.linalg.norm(V, axis=1) / np.linalg.norm(F, axis=1) - 1
    np.testing.assert_allclose(Ya[:, 3], np.clip(kappa, -0.9, None))


# ------------------------------------------------------------------------------------------------
# 2-D fits: locality, κ, convergence
# ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def angle_linear(angle):
    learner = LMDS(base="linear")
    model = _lmds(learner.fit(angle))
    return learner, model


def test_fit_improves_base_and_matches_reference(angle, angle_linear):
    learner, model = angle_linear
    assert isinstance(model, dsmotion.LMDSModel)
    assert isinstance(learner.model_, dsmotion.SpeedLimitedDS)
    assert learner.model_.max_speed == pytest.approx(1.25 * peak_speed(angle))
    np.testing.assert_array_equal(learner.lmds_model_.gp.inputs, model.gp.inputs)
    base = learner.base_model_
    assert metrics.cosine_similarity(model, angle) > metrics.cosine_similarity(base, angle) + 0.1
    assert metrics.cumulative_error(model, angle) < 0.5 * metrics.cumulative_error(base, angle)
    X = np.vstack([angle.stacked()[0][::50], box_points(angle, 200)])
    np.testing.assert_allclose(
        model.velocity_batch(X), reference_lmds(model).velocity_batch(X), rtol=1e-10, atol=1e-10
    )
    r = learner.result_
    assert r.n_points == model.gp.n_points <= 200
    # the linear base was fitted here, and its time is part of the base's, not the modulation's
    assert r.fit_time_s > 0 and r.base_fit_time_s > 0
    assert learner.metadata_["base_fit_time_s"] == r.base_fit_time_s
    assert r.hyperparameter_fit["lml"] >= r.hyperparameter_fit["lml_initial"]
    diag = angle.bounding_box_diagonal()
    assert np.all(model.gp.length_scales >= 0.04 * diag * (1 - 1e-9))


def test_identity_at_goal_and_far_away(angle, angle_linear):
    learner, model = angle_linear
    r0 = learner.result_.goal_radius
    assert r0 > 0 and learner.result_.blend_width > 0
    rng = np.random.default_rng(0)
    for _ in range(20):
        u = rng.normal(size=2)
        x = angle.goal + rng.uniform(0, r0) * u / np.linalg.norm(u)
        assert np.array_equal(model.modulation(x), np.eye(2))
        assert np.array_equal(model.velocity(x), learner.base_model_.velocity(x))
    assert np.array_equal(model.modulation(angle.goal), np.eye(2))
    diag = angle.bounding_box_diagonal()
    for _ in range(20):
        u = rng.normal(size=2)
        x = angle.goal + rng.uniform(3, 30) * diag * u / np.linalg.norm(u)
        np.testing.assert_allclose(model.modulation(x), np.eye(2), atol=1e-9)
    # near the data it is not the identity
    X, _ = angle.stacked()
    assert max(np.linalg.norm(model.modulation(x) - np.eye(2)) for x in X[100:900:100]) > 0.1


def test_kappa_stays_above_minus_one(angle):
    # LASA demonstrations start at rest, so ‖ẋ‖/‖f‖ − 1 ≈ −1 at their first points
    for kmin in (-0.9, -0.5):
        learner = LMDS(base="linear", kappa_min=kmin, selection="all", learn_speed=True)
        model = _lmds(learner.fit(angle))
        kappa_targets = model.gp.outputs[:, 1]
        assert kappa_targets.min() == pytest.approx(kmin)  # the clip is active on the data
        X = np.vstack([angle.stacked()[0], box_points(angle, 3000)])
        M = np.stack([model.modulation(x) for x in X[::3]])
        scale = np.sqrt(np.linalg.det(M))  # M = (1 + κ̃) R, det R = 1
        assert np.all(scale >= 1 + kmin - 1e-12)
        np.testing.assert_allclose(
            np.einsum("nji,njk->nik", M, M), scale[:, None, None] ** 2 * np.eye(2), atol=1e-9
        )
        assert scale.max() <= 1 + learner.kappa_max + 1e-12


def test_rollouts_converge(sshape):
    model = _lmds(LMDS(base="linear").fit(sshape))
    assert metrics.convergence_rate(model, sshape, n_starts=150, seed=2) == 1.0
    # inside the goal ball M = I: the base's exponential convergence, no overshoot
    r0 = model.params["goal_radius"]
    X0 = sshape.goal + 0.9 * r0 * np.array([[1.0, 0.0], [0.0, -1.0], [-0.7, 0.7]])
    P, reached = rollout_batch(model, X0, dt=0.01, n_steps=1000, goal=sshape.goal, tol=1e-3 * r0)
    assert reached.all()
    assert np.all(np.diff(np.linalg.norm(P - sshape.goal, axis=2), axis=1) <= 1e-12)


def test_convergence_check_repairs_the_base_where_the_modulation_steers():
    """LASA CShape over SEDS: the modulation sends box starts to places next to the data where
    the SEDS base is slow (its own check never goes there).  The LMDS check finds them, the base is
    refitted with rate points on their paths, and more starts arrive.  (The base here has no
    regulariser points of its own and no check, so only LMDS's points act.  BendedLine was the
    example until the SEDS changes of issue 14, after which its bare base no longer stalls under
    the modulation (99 % of 400 starts); CShape's bare LMDS reaches 97 % of 400 starts, 98 %
    after the default 2 rounds and 100 % after 3: the motion durations measured from the rests
    (session 7) moved CShape's by up to 0.3 %, and with them the check's horizons and its
    repair points.)"""
    demos = load_lasa("CShape")
    bare = {"check_convergence": False, "n_rate_points": 0, "n_goal_rate_points": 0, "eps_a": 1e-3}
    plain = _lmds(LMDS(check_convergence=False, trim_rest=False, base_options=bare).fit(demos))
    learner = LMDS(trim_rest=False, base_options=bare, max_repairs=3)
    model = _lmds(learner.fit(demos))
    before = metrics.convergence_rate(plain, demos, n_starts=400)
    assert before < 0.98  # here 12 of 400 starts stall; after the repair none
    check = learner.result_.convergence_check
    assert check["rounds"] >= 1 and check["reached"] > 0.97
    assert learner.metadata_["convergence_check"] == check
    assert learner.base_learner_.extra_rate_points.shape[1] == 2
    after = metrics.convergence_rate(model, demos, n_starts=400)
    # (99 %: since the probes about the demonstration starts of dsmotion.learners._arrival, the
    # repair rounds also answer those; 100 % before them)
    assert after >= 0.99 and after >= before + 0.02
    assert metrics.cosine_similarity(model, demos) > metrics.cosine_similarity(
        learner.base_model_, demos
    )
    # a fitted base cannot be refitted: the check only reports
    fixed = LMDS(base=plain.base)
    fixed.fit(demos)
    assert (
        fixed.result_.convergence_check["repaired"] is False
        and fixed.result_.convergence_check["rounds"] == 0
    )


def test_selection_rules_and_caps(angle):
    diag = angle.bounding_box_diagonal()
    X, _ = angle.stacked()
    far = np.linalg.norm(X - angle.goal, axis=1) > 0.05 * diag
    for sel in ("sparse", "all", "average"):
        learner = LMDS(base="linear", selection=sel, max_points=30, n_average=25)
        model = _lmds(learner.fit(angle))
        n = model.gp.n_points
        assert n <= (25 if sel == "average" else 30)
        assert learner.result_.n_points == n
        S = model.gp.inputs
        if sel != "sparse":  # every usable demo point is near a selected point
            dmin = np.min(np.linalg.norm(X[far][:, None, :] - S[None, :, :], axis=2), axis=1)
            assert dmin.max() < 0.25 * diag, sel
        else:  # the error-driven points come from several demos and from the whole motion
            nearest = np.argmin(np.linalg.norm(S[:, None, :] - X[None, :, :], axis=2), axis=1)
            demo, phase = nearest // 1000, (nearest % 1000) / 999
            assert len(set(demo.tolist())) >= 3 and np.ptp(phase) > 0.3
    # the error-driven rule under a tight cap raises its thresholds (and says so)
    learner = LMDS(
        base="linear", selection="sparse", max_points=20, angle_threshold=0.01, speed_threshold=0.01
    )
    learner.fit(angle)
    info = learner.result_.selection_info
    assert info["coverage_threshold_scale"] > 1 and info["n_restarts"] >= 1
    assert learner.result_.n_points == 20
    # with loose thresholds it adds few points (the base is already good where the error is small)
    loose = LMDS(base="linear", selection="sparse", angle_threshold=1.0, speed_threshold=10.0)
    loose.fit(angle)
    assert loose.result_.n_points < 60
    # average: the points lie on the average trajectory
    avg = LMDS(base="linear", selection="average", n_average=40)
    m = _lmds(avg.fit(angle))
    mean_traj = np.mean([tr.positions for tr in angle], axis=0)
    d_avg = np.min(np.linalg.norm(m.gp.inputs[:, None, :] - mean_traj[None], axis=2), axis=1)
    assert d_avg.max() < 0.01 * diag


def test_fixed_and_partially_fixed_hyperparameters(angle):
    learner = LMDS(base="linear", length_scale=4.0, signal_variance=0.5, noise_variance=0.02)
    gp = _lmds(learner.fit(angle)).gp
    np.testing.assert_array_equal(gp.length_scales, [4.0, 4.0])
    assert gp.signal_variance == 0.5 and gp.noise_variance == 0.02
    assert learner.result_.hyperparameter_fit["n_iterations"] == 0
    part = LMDS(base="linear", length_scale=[3.0, 6.0])
    gp2 = _lmds(part.fit(angle)).gp
    np.testing.assert_array_equal(gp2.length_scales, [3.0, 6.0])
    assert part.result_.hyperparameter_fit["n_iterations"] > 0
    no_opt = _lmds(LMDS(base="linear", optimize=False, trim_rest=False).fit(angle)).gp
    # (rtol: the fit's normalised coordinates lie on a grid of 2⁻²⁰ of the extent)
    ell = math.sqrt(0.04 * 0.08) * angle.bounding_box_diagonal()
    np.testing.assert_allclose(no_opt.length_scales, ell, rtol=1e-5)


def test_overshoot_guard(angle):
    # a nearly noise-free GP on conflicting neighbours extrapolates to huge angles between them
    diag = angle.bounding_box_diagonal()
    opts = dict(
        base="linear",
        selection="all",
        length_scale=0.04 * diag,
        signal_variance=1.0,
        noise_variance=1e-6,
    )
    G = box_points(angle, 20000, seed=7)
    raw = _lmds(LMDS(max_overshoot=None, **opts).fit(angle))
    target = np.abs(raw.gp.outputs[:, 0]).max()
    assert raw.gp.noise_variance == 1e-6
    assert np.abs(raw.gp.predict_batch(G)[:, 0]).max() > 3 * target
    learner = LMDS(**opts)
    guarded = _lmds(learner.fit(angle))
    info = learner.result_.hyperparameter_fit["overshoot_guard"]
    assert info["noise_raises"] >= 1 and guarded.gp.noise_variance == pytest.approx(
        1e-6 * 4 ** info["noise_raises"]
    )
    assert info["peak_rad_after"] <= info["limit_rad"] == pytest.approx(1.5 * target + 0.05)
    assert (
        np.abs(guarded.gp.predict_batch(G)[:, 0]).max() <= 1.1 * info["limit_rad"]
    )  # also on other points
    np.testing.assert_array_equal(guarded.gp.inputs, raw.gp.inputs)  # same points, more noise


def test_slow_points_can_be_dropped(angle):
    base = dsmotion.LinearDS(-np.eye(2), np.zeros(2))
    all_pts = modulation_data(base, angle)
    fast = modulation_data(base, angle, min_speed=0.05)
    assert fast.n_dropped_slow > 0 and fast.n_points == all_pts.n_points - fast.n_dropped_slow
    for V, tr in zip(fast.velocities, angle):
        assert np.linalg.norm(V, axis=1).min() >= 0.05 * np.linalg.norm(tr.velocities, axis=1).max()


def test_without_speed(angle):
    model = _lmds(LMDS(base="linear", learn_speed=False).fit(angle))
    assert model.gp.output_dim == 1
    X = box_points(angle, 200)
    M = np.stack([model.modulation(x) for x in X])
    np.testing.assert_allclose(np.linalg.det(M), 1.0, atol=1e-12)
    np.testing.assert_allclose(
        np.linalg.norm(model.velocity_batch(X), axis=1),
        np.linalg.norm(model.base.velocity_batch(X), axis=1),
        rtol=1e-12,
    )


def test_hand_built_seds_base_and_model_file(tmp_path, angle):
    base = seds_2d()
    learner = LMDS(base=base)
    model = _lmds(learner.fit(angle))
    assert learner.base_model_ is base
    assert learner.result_.base_fit_time_s == 0.0  # a fitted base is used as it is
    assert metrics.cosine_similarity(model, angle) > metrics.cosine_similarity(base, angle)
    meta = learner.metadata_
    json.dumps(meta)
    assert meta["method"] == "lmds" and meta["n_points"] == model.gp.n_points
    path = tmp_path / "lmds.json"
    model.save(path, metadata=meta)
    loaded, meta2 = dsmotion.load_model_with_metadata(path)
    assert meta2["kind"] == "angle"
    X = box_points(angle, 100)
    np.testing.assert_array_equal(loaded.velocity_batch(X), model.velocity_batch(X))
    np.testing.assert_allclose(
        model.velocity_batch(X), reference_lmds(model).velocity_batch(X), rtol=1e-10, atol=1e-10
    )


# ------------------------------------------------------------------------------------------------
# incremental learning
# ------------------------------------------------------------------------------------------------
def test_incremental_update_is_local(angle):
    old_demos = angle[[0, 1, 2]]
    mirrored = Demonstrations.from_arrays(
        [tr.positions * [-1.0, 1.0] for tr in angle[[3, 4]]],
        times_list=[tr.times for tr in angle[[3, 4]]],
        velocities_list=[tr.velocities * [-1.0, 1.0] for tr in angle[[3, 4]]],
        goal=angle.goal,
    )
    learner = LMDS(base="linear", max_points=150, max_length_scale=0.05, trim_rest=False)
    old = _lmds(learner.fit(old_demos))
    ell = float(np.max(old.gp.length_scales))
    diag = angle.bounding_box_diagonal()
    far = angle.goal + np.array([[1.0, 1.0], [-1.0, 0.3], [0.2, -1.0]]) * 20 * diag
    near_new = np.vstack([tr.positions[50:700:50] for tr in mirrored])
    Xold, _ = old_demos.stacked()
    Xnew, _ = mirrored.stacked()
    dist_new = np.min(np.linalg.norm(Xold[:, None, :] - Xnew[None, ::10, :], axis=2), axis=1)
    old_far = Xold[dist_new > 8 * ell]
    assert old_far.shape[0] > 100
    probe = np.vstack([far, near_new, old_far])
    v_before = old.velocity_batch(probe)
    base_params = json.dumps(old.base.params)

    limited = learner.update(mirrored, max_points=400)
    new = _lmds(limited)

    assert learner.model_ is limited and new is not old
    np.testing.assert_array_equal(learner.lmds_model_.gp.inputs, new.gp.inputs)
    assert limited.max_speed == pytest.approx(1.25 * peak_speed(old_demos))
    np.testing.assert_array_equal(old.velocity_batch(probe), v_before)  # the old model is unchanged
    assert json.dumps(new.base.params) == base_params  # the base is not retrained
    np.testing.assert_array_equal(new.gp.length_scales, old.gp.length_scales)  # nor the kernel
    assert (
        new.gp.signal_variance == old.gp.signal_variance
        and new.gp.noise_variance == old.gp.noise_variance
    )
    n0 = old.gp.n_points
    assert new.gp.n_points > n0
    np.testing.assert_array_equal(new.gp.inputs[:n0], old.gp.inputs)

    v_after = new.velocity_batch(probe)
    k = far.shape[0]
    scale = np.linalg.norm(v_before, axis=1, keepdims=True)
    np.testing.assert_allclose(v_after[:k], v_before[:k], rtol=1e-9, atol=0)  # far from all data
    kk = k + near_new.shape[0]
    # on the old data far from the new: a change that decays with the posterior correlation along
    # the (dense) data, so it is small but not at rounding level
    change_old_far = np.linalg.norm(v_after[kk:] - v_before[kk:], axis=1) / scale[kk:, 0]
    assert change_old_far.max() < 1e-3
    change_near = np.linalg.norm(v_after[k:kk] - v_before[k:kk], axis=1) / scale[k:kk, 0]
    assert np.median(change_near) > 0.1  # near the new data: changed
    # and the update taught the model the new demonstrations
    assert (
        metrics.cosine_similarity(new, mirrored) > metrics.cosine_similarity(old, mirrored) + 0.05
    )
    assert (
        learner.result_.n_updates == 1
        and learner.result_.updates[0]["n_added"] == new.gp.n_points - n0
    )

    # the module-level function does the same from the model alone
    again = update(old, mirrored, max_points=400)
    np.testing.assert_allclose(again.velocity_batch(probe), v_after, rtol=1e-12, atol=1e-12)
    # other selections, and the cap
    for sel in ("all", "average"):
        with pytest.warns(RuntimeWarning, match="cap"):
            m = update(old, mirrored, selection=sel, max_points=n0 + 10)
        assert n0 < m.gp.n_points <= n0 + 10
    with pytest.warns(RuntimeWarning, match="cap"):
        same = update(old, mirrored, max_points=n0)  # no room left
    np.testing.assert_array_equal(same.velocity_batch(probe), v_before)


# ------------------------------------------------------------------------------------------------
# 3-D
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["axis_angle", "axis_gamma"])
@pytest.mark.parametrize("learn_speed", [True, False])
def test_3d_rotation_is_proper_and_matches_reference(kind, learn_speed):
    demos = spiral_demos_3d()
    base = seds_3d()
    learner = LMDS(base=base, kind=kind, learn_speed=learn_speed)
    model = _lmds(learner.fit(demos))
    assert model.params["kind"] == kind
    assert model.gp.output_dim == (3 if kind == "axis_angle" else 4) + int(learn_speed)
    X = np.vstack([demos.stacked()[0][::7], box_points(demos, 300, scale=2.0)])
    M = np.stack([model.modulation(x) for x in X])
    c = np.cbrt(np.linalg.det(M))  # M = (1 + κ̃) R
    assert np.all(c > 0.1 - 1e-12)
    R = M / c[:, None, None]
    np.testing.assert_allclose(
        np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-10
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-10)
    if not learn_speed:
        np.testing.assert_allclose(c, 1.0, atol=1e-12)
    np.testing.assert_allclose(
        model.velocity_batch(X), reference_lmds(model).velocity_batch(X), rtol=1e-10, atol=1e-10
    )
    assert metrics.cosine_similarity(model, demos) > metrics.cosine_similarity(base, demos) + 0.02
    assert np.array_equal(model.modulation(np.zeros(3)), np.eye(3))
    np.testing.assert_allclose(
        model.modulation(np.array([500.0, -400.0, 300.0])), np.eye(3), atol=1e-9
    )
    assert metrics.convergence_rate(model, demos, n_starts=60, seed=3) == 1.0


def test_3d_incremental_update():
    demos = spiral_demos_3d(n_demos=5)
    learner = LMDS(base="linear", max_points=80)
    old = _lmds(learner.fit(demos[[0, 1, 2]]))
    new = _lmds(learner.update(demos[[3, 4]], max_points=160))
    assert new.gp.n_points >= old.gp.n_points
    assert metrics.cosine_similarity(new, demos) >= metrics.cosine_similarity(old, demos) - 1e-3


# ------------------------------------------------------------------------------------------------
# learned bases through the registry
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("base_name", ["seds", "diffeo"])
def test_learned_bases_by_name(base_name, sshape):
    pytest.importorskip(f"dsmotion.learners.{base_name}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        learner = make_learner("lmds" if base_name == "seds" else "lmds_diffeo")
        model = _lmds(learner.fit(sshape))
    base = learner.base_model_
    assert learner.result_.base == base_name and learner.result_.base_fit_time_s > 0
    assert metrics.cosine_similarity(model, sshape) > metrics.cosine_similarity(base, sshape)
    assert metrics.cosine_similarity(model, sshape) > 0.975
    X = box_points(sshape, 100)
    assert np.all(np.isfinite(model.velocity_batch(X)))
    assert json.dumps(learner.metadata_)


# ------------------------------------------------------------------------------------------------
# bad input
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "options, match",
    [
        (dict(selection="random"), "selection"),
        (dict(max_points=0), "max_points"),
        (dict(max_points=2.5), "max_points"),
        (dict(angle_threshold=0.0), "angle_threshold"),
        (dict(speed_threshold=-1.0), "speed_threshold"),
        (dict(min_gain=1.0), "min_gain"),
        (dict(kappa_min=-1.0), "kappa_min"),
        (dict(kappa_min=0.2), "kappa_min"),
        (dict(kappa_max=-0.1), "kappa_max"),
        (dict(kind="quaternion"), "kind"),
        (dict(length_scale=-1.0), "length_scale"),
        (dict(length_scale="wide"), "length_scale"),
        (dict(noise_variance=float("nan")), "noise_variance"),
        (dict(min_length_scale=0.5, max_length_scale=0.1), "max_length_scale"),
        (dict(goal_radius=-1.0), "goal_radius"),
        (dict(learn_speed="yes"), "learn_speed"),
        (dict(min_speed=1.0), "min_speed"),
        (dict(max_overshoot=0.5), "max_overshoot"),
        (dict(order="random"), "order"),
        (dict(check_convergence="yes"), "check_convergence"),
        (dict(n_check=0), "n_check"),
        (dict(check_horizon=0.0), "check_horizon"),
        (dict(max_repairs=-1), "max_repairs"),
        (dict(base="no_such_method"), "method"),
        (dict(base=42), "base"),
        (
            dict(base=dsmotion.LinearDS(-np.eye(2), np.zeros(2)), base_options={"gain": 2.0}),
            "base_options",
        ),
        (dict(base_options="gain=2"), "base_options"),
    ],
)
def test_bad_options_are_rejected(options, match):
    with pytest.raises(InvalidParameterError, match=match):
        LMDS(**{"base": "linear", **options})


def test_bad_fit_and_update_inputs_are_rejected(angle):
    with pytest.raises(InvalidInputError, match="dt"):  # position arrays need their times
        LMDS(base="linear").fit(np.zeros((10, 2)))
    with pytest.raises(InvalidInputError, match="demonstrations"):
        LMDS(base="linear").fit("demos.csv")
    with pytest.raises(InvalidParameterError, match="kind"):
        LMDS(base="linear", kind="axis_angle").fit(angle)
    with pytest.raises(InvalidParameterError, match="kind"):
        LMDS(base="linear", kind="angle").fit(spiral_demos_3d(n_demos=2))
    with pytest.raises(InvalidParameterError, match="base"):
        LMDS(base=dsmotion.LinearDS(-np.eye(3), np.zeros(3))).fit(angle)
    with pytest.raises(InvalidParameterError, match="goal"):
        LMDS(base=dsmotion.LinearDS(-np.eye(2), np.array([30.0, 30.0]))).fit(angle)
    four = Demonstrations.from_arrays(
        [np.outer(np.linspace(1, 0, 50), [1.0, 2.0, 3.0, 4.0])], dt=0.1
    )
    with pytest.raises(DemonstrationError, match="2-D and 3-D"):
        LMDS(base="linear").fit(four)
    with pytest.raises(DemonstrationError, match="goal"):
        LMDS(base="linear", goal_radius=1e4).fit(angle)
    learner = LMDS(base="linear")
    with pytest.raises(NotFittedError):
        learner.update(angle)
    with pytest.raises(NotFittedError):
        _ = learner.metadata_
    model = _lmds(learner.fit(angle))
    with pytest.raises(DemonstrationError, match="3-D"):
        learner.update(spiral_demos_3d(n_demos=2))
    shifted = angle.shifted(np.array([10.0, 0.0]))
    with pytest.raises(DemonstrationError, match="goal"):
        update(model, shifted)
    with pytest.raises(InvalidParameterError, match="model"):
        update(learner.base_model_, angle)
    with pytest.raises(InvalidParameterError, match="max_points"):
        update(model, angle, max_points=model.gp.n_points - 1)
    with pytest.raises(InvalidParameterError, match="selection"):
        update(model, angle, selection="best")


# ------------------------------------------------------------------------------------------------
# a user's own recordings (issue 10): 3-D reaches at rest at both ends, any unit and rate
# ------------------------------------------------------------------------------------------------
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


@pytest.mark.parametrize(
    "method, rate_hz, scale, n_demos, noise, goal_spread, seed",
    [
        ("lmds", 100.0, 1.0, 5, 0.0, 0.0, 1),
        ("lmds", 1000.0, 1000.0, 1, 0.0, 0.0, 2),
        ("lmds", 100.0, 1.0, 5, 0.01, 0.0, 3),
        ("lmds", 1000.0, 1000.0, 5, 0.002, 0.005, 5),
        ("lmds_diffeo", 100.0, 1000.0, 1, 0.0, 0.0, 2),
        ("lmds_diffeo", 1000.0, 1.0, 5, 0.0, 0.0, 1),
    ],
)
def test_reaches_arrive_from_every_demo_start(
    method, rate_hz, scale, n_demos, noise, goal_spread, seed
):
    demos = _reaches(rate_hz, scale, n_demos, noise, goal_spread, seed)
    learner = make_learner(method)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # e.g. the diffeo base's CurveWarning
        warnings.simplefilter("error", dsmotion.FitWarning)  # a failed check would warn
        model = learner.fit(demos)
    rep = learner.result_.acceptance
    assert learner.result_.accepted and rep.accepted, rep.failures
    assert all(
        t is not None and t <= 2.0 * d for t, d in zip(rep.arrival_times, rep.demo_durations)
    )
    assert rep.peak_speed_ratio <= 1.5 and rep.convergence_rate == 1.0
    assert isinstance(model, dsmotion.SpeedLimitedDS) and isinstance(model.base, dsmotion.LMDSModel)
    assert model.max_speed == pytest.approx(1.25 * peak_speed(demos))
    # the base was fitted on the prepared demonstrations, unlimited and without its own check
    assert not isinstance(learner.base_model_, dsmotion.SpeedLimitedDS)


def test_reaches_millimetres_equal_metres():
    """LMDS over SEDS on 1 kHz reaches in m and in mm: the GP is fitted in the normalised
    coordinates, so the two models agree to rounding (and their acceptance verdicts)."""
    m, mm = _reaches(1000.0), _reaches(1000.0, 1000.0)
    la, lb = LMDS(), LMDS()
    a, b = la.fit(m), lb.fit(mm)
    X = np.vstack([tr.positions for tr in m])
    Fa, Fb = a.velocity_batch(X), b.velocity_batch(1000.0 * X) / 1000.0
    na = np.linalg.norm(Fa, axis=1)
    assert (np.linalg.norm(Fa - Fb, axis=1)[na > 0] / na[na > 0]).max() <= 1e-6
    np.testing.assert_allclose(
        _lmds(b).gp.length_scales, 1000.0 * _lmds(a).gp.length_scales, rtol=1e-12
    )
    np.testing.assert_array_equal(_lmds(b).gp.outputs, _lmds(a).gp.outputs)
    assert la.result_.accepted == lb.result_.accepted


def test_speed_limit_and_trim_options():
    demos = _reaches(100.0, n_demos=2)
    bare = LMDS(base="linear", speed_limit_factor=None, trim_rest=False, check_convergence=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", dsmotion.FitWarning)
        model = bare.fit(demos)
    assert isinstance(model, dsmotion.LMDSModel) and bare.result_.accepted is not None
    for bad in (dict(speed_limit_factor=0.0), dict(speed_limit_factor="fast"), dict(trim_rest=1)):
        with pytest.raises(InvalidParameterError, match=next(iter(bad))):
            LMDS(**bad)
