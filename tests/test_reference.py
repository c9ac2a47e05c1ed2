"""Tests of the NumPy reference evaluators (python/dsmotion/reference).

Every test checks the reference against something that does not share its
code: an independent library (gmr, scikit-learn, scipy.linalg.expm,
scipy.stats), a finite-difference derivative, an algebraic identity, or a
small case worked out by hand.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.linalg import expm
from scipy.stats import multivariate_normal

from dsmotion.errors import InvalidInputError, InvalidParameterError
from dsmotion.reference import (
    INVERTIBILITY_BOUND,
    SERIES_THRESHOLD,
    DiffeomorphicDS,
    GaussianProcess,
    GMRModel,
    LinearDS,
    LMDSModel,
    LocalTranslation,
    SEDSModel,
    SpeedModulatedDS,
    TranslationChain,
    logistic_start,
    matrix_from_angle,
    matrix_from_compact_axis_angle,
    skew,
    smoothstep,
)
from dsmotion.reference.rotation import _rodrigues_coefficients

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
seeds = st.integers(min_value=0, max_value=2**32 - 1)


# ---------------------------------------------------------------- helpers
def random_spd(rng, d, scale=1.0):
    a = rng.normal(size=(d, d))
    return scale * (a @ a.T / d + 0.2 * np.eye(d))


def random_stable(rng, d):
    """A with A + Aᵀ negative definite: −(SPD) + skew."""
    s = rng.normal(size=(d, d))
    return -random_spd(rng, d) + (s - s.T)


def random_pd_base(rng, d):
    """B with B + Bᵀ positive definite."""
    return -random_stable(rng, d)


def central_jacobian(f, x, h=1e-6):
    x = np.asarray(x, float)
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h
        cols.append((f(x + e) - f(x - e)) / (2 * h))
    return np.stack(cols, axis=-1)


def random_translation(rng, d, frac_hi=0.99, spread=1.0):
    p = rng.normal(size=d) * spread
    v = rng.normal(size=d)
    v /= np.linalg.norm(v)
    rho = rng.uniform(0.2, 2.0)
    norm_v = rng.uniform(0.05, frac_hi) * INVERTIBILITY_BOUND / rho
    return p, norm_v * v, rho


def random_chain(rng, d, K, frac_hi=0.95):
    parts = [random_translation(rng, d, frac_hi) for _ in range(K)]
    return TranslationChain(
        np.array([q[0] for q in parts]),
        np.array([q[1] for q in parts]),
        np.array([q[2] for q in parts]),
    )


def chain_through_origin(rng, d, K):
    """A chain with Φ(0) = 0: K−1 random translations, then one that moves Φ_{K−1}(0) back
    to 0 (centre z = Φ_{K−1}(0), vector −z, ρ small enough for the bound)."""
    first = random_chain(rng, d, K - 1)
    z = first.forward(np.zeros(d))
    centers = [t.center for t in first.translations] + [z]
    vectors = [t.vector for t in first.translations] + [-z]
    rho_last = 0.9 * INVERTIBILITY_BOUND / max(np.linalg.norm(z), 1e-12)
    rho_last = min(rho_last, 3.0)
    rhos = [t.rho for t in first.translations] + [rho_last]
    return TranslationChain(np.array(centers), np.array(vectors), np.array(rhos))


def random_joint_gmm(rng, K, d, m):
    D = d + m
    priors = rng.uniform(0.2, 1.0, size=K)
    priors /= priors.sum()
    means = rng.normal(size=(K, D)) * 2.0
    covs = np.stack([random_spd(rng, D) for _ in range(K)])
    return priors, means, covs


# ---------------------------------------------------------------- linear
def test_linear_hand_case():
    ds = LinearDS(-np.eye(2), [1.0, 2.0])
    np.testing.assert_array_equal(ds.velocity([3.0, 5.0]), [-2.0, -3.0])
    assert ds.lyapunov([3.0, 5.0]) == pytest.approx(0.5 * (4 + 9))
    np.testing.assert_array_equal(ds.jacobian([0.0, 0.0]), -np.eye(2))
    assert ds.dim == 2
    np.testing.assert_array_equal(ds.goal, [1.0, 2.0])
    X = np.array([[3.0, 5.0], [1.0, 2.0]])
    np.testing.assert_array_equal(ds.velocity_batch(X), [[-2.0, -3.0], [0.0, 0.0]])
    np.testing.assert_allclose(ds.lyapunov_batch(X), [6.5, 0.0])


def test_linear_rejects_unstable_and_bad_shapes():
    with pytest.raises(InvalidParameterError):
        LinearDS(np.array([[0.1, 0.0], [0.0, -1.0]]), [0.0, 0.0])
    # eigenvalues of A are stable but A + Aᵀ is not negative definite
    with pytest.raises(InvalidParameterError):
        LinearDS(np.array([[-1.0, 10.0], [0.0, -1.0]]), [0.0, 0.0])
    with pytest.raises(InvalidParameterError):
        LinearDS(-np.eye(3), [0.0, 0.0])
    ds = LinearDS(-np.eye(2), [0.0, 0.0])
    with pytest.raises(InvalidInputError):
        ds.velocity([1.0, 2.0, 3.0])
    with pytest.raises(InvalidInputError):
        ds.velocity([np.nan, 0.0])


# ---------------------------------------------------------------- GMR
@pytest.mark.parametrize("d", [2, 3, 5])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gmr_matches_gmr_package(d, seed):
    import gmr

    rng = np.random.default_rng(100 * d + seed)
    K, m = 4, d
    priors, means, covs = random_joint_gmm(rng, K, d, m)
    ref = GMRModel.from_joint(priors, means, covs, input_dim=d)
    oracle = gmr.GMM(n_components=K, priors=priors, means=means, covariances=covs)
    X = rng.normal(size=(40, d)) * 2.5
    expected = oracle.predict(np.arange(d), X)
    got = ref.velocity_batch(X)
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(ref.velocity(X[3]), expected[3], rtol=1e-9, atol=1e-10)


def test_gmr_output_dim_differs_from_input_dim():
    import gmr

    rng = np.random.default_rng(7)
    d, m, K = 3, 2, 3
    priors, means, covs = random_joint_gmm(rng, K, d, m)
    ref = GMRModel.from_joint(priors, means, covs, input_dim=d)
    assert ref.dim == d and ref.output_dim == m and ref.goal is None
    X = rng.normal(size=(20, d))
    expected = gmr.GMM(K, priors, means, covs).predict(np.arange(d), X)
    np.testing.assert_allclose(ref.velocity_batch(X), expected, rtol=1e-9, atol=1e-10)
    assert ref.jacobian(X[0]).shape == (m, d)


def test_gmr_responsibilities_match_scipy_stats():
    rng = np.random.default_rng(3)
    K, d = 3, 2
    priors = np.array([1.0, 2.0, 3.0])  # unnormalised on purpose
    means = rng.normal(size=(K, d))
    covs = np.stack([random_spd(rng, d) for _ in range(K)])
    model = GMRModel(priors, means, covs, np.zeros((K, d, d)), np.zeros((K, d)))
    x = rng.normal(size=d)
    dens = np.array([priors[k] * multivariate_normal(means[k], covs[k]).pdf(x) for k in range(K)])
    np.testing.assert_allclose(model.responsibilities(x), dens / dens.sum(), rtol=1e-12)
    logw = [
        np.log(priors[k] / priors.sum()) + multivariate_normal(means[k], covs[k]).logpdf(x)
        for k in range(K)
    ]
    np.testing.assert_allclose(model.log_weights_batch(x[None])[0], logw, rtol=1e-12)
    np.testing.assert_allclose(model.priors, priors / priors.sum())


@SETTINGS
@given(seed=seeds, d=st.sampled_from([2, 3, 5]))
def test_gmr_jacobian_matches_finite_differences(seed, d):
    rng = np.random.default_rng(seed)
    priors, means, covs = random_joint_gmm(rng, 3, d, d)
    model = GMRModel.from_joint(priors, means, covs, input_dim=d)
    x = rng.normal(size=d) * 1.5
    J = model.jacobian(x)
    J_fd = central_jacobian(model.velocity, x)
    np.testing.assert_allclose(J, J_fd, rtol=1e-6, atol=1e-6 * max(1.0, np.abs(J).max()))


def test_gmr_hand_cases():
    # one component, 1-D input, 1-D output: joint N([1; 2], [[2, 1], [1, 3]])
    model = GMRModel.from_joint([1.0], [[1.0, 2.0]], [[[2.0, 1.0], [1.0, 3.0]]], input_dim=1)
    # A = 1/2, b = 2 − 1/2 · 1 = 1.5
    np.testing.assert_allclose(model.slopes, [[[0.5]]])
    np.testing.assert_allclose(model.offsets, [[1.5]])
    np.testing.assert_allclose(model.velocity([3.0]), [3.0])
    np.testing.assert_allclose(model.jacobian([3.0]), [[0.5]])
    # two symmetric components, midpoint: equal weights, average of the two affine maps
    model = GMRModel(
        [1.0, 1.0], [[-1.0], [1.0]], [[[1.0]], [[1.0]]], [[[1.0]], [[3.0]]], [[0.0], [1.0]]
    )
    np.testing.assert_allclose(model.velocity([0.0]), [0.5])
    np.testing.assert_allclose(model.responsibilities([0.0]), [0.5, 0.5])


def test_gmr_rejects_non_spd_covariance():
    with pytest.raises(InvalidParameterError):
        GMRModel([1.0], [[0.0, 0.0]], [[[1.0, 2.0], [2.0, 1.0]]], [np.eye(2)], [[0.0, 0.0]])
    with pytest.raises(InvalidParameterError):
        GMRModel([1.0], [[0.0, 0.0]], [[[1.0, 0.5], [0.0, 1.0]]], [np.eye(2)], [[0.0, 0.0]])
    with pytest.raises(InvalidParameterError):
        GMRModel([0.0], [[0.0, 0.0]], [np.eye(2)], [np.eye(2)], [[0.0, 0.0]])


# ---------------------------------------------------------------- SEDS
def random_seds(rng, K, d):
    priors = rng.uniform(0.2, 1.0, size=K)
    means = rng.normal(size=(K, d))
    covs = np.stack([random_spd(rng, d) for _ in range(K)])
    a = np.stack([random_stable(rng, d) for _ in range(K)])
    goal = rng.normal(size=d)
    return SEDSModel(priors, means, covs, a, goal), (priors, means, covs, a, goal)


@pytest.mark.parametrize("d", [2, 3, 5])
def test_seds_far_points_follow_the_dominant_component(d):
    rng = np.random.default_rng(11 + d)
    K = 4
    model, (priors, means, covs, a, goal) = random_seds(rng, K, d)
    for _ in range(20):
        u = rng.normal(size=d)
        x = means.mean(axis=0) + 1e6 * u / np.linalg.norm(u)
        assert np.min(np.linalg.norm(x - means, axis=1)) > 0.99e6
        v = model.velocity(x)
        assert np.all(np.isfinite(v))
        logw = [
            np.log(priors[k] / priors.sum()) + multivariate_normal(means[k], covs[k]).logpdf(x)
            for k in range(K)
        ]
        k_star = int(np.argmax(logw))
        np.testing.assert_allclose(v, a[k_star] @ (x - goal), rtol=1e-12)
        assert (x - goal) @ v < 0.0


@SETTINGS
@given(seed=seeds, d=st.sampled_from([2, 3, 5]))
def test_seds_lyapunov_decreases_along_f(seed, d):
    rng = np.random.default_rng(seed)
    model, (*_, goal) = random_seds(rng, 3, d)
    X = goal + rng.normal(size=(20, d)) * rng.uniform(0.01, 10.0)
    F = model.velocity_batch(X)
    # dV/dt = ∇V · f = (x − x*) · f(x) < 0
    assert np.all(np.einsum("ni,ni->n", X - goal, F) < 0.0)
    # and the finite-difference derivative of V along f agrees
    h = 1e-6
    for x, f in zip(X[:5], F[:5]):
        dv = (model.lyapunov(x + h * f) - model.lyapunov(x - h * f)) / (2 * h)
        assert dv == pytest.approx((x - goal) @ f, rel=1e-6, abs=1e-9)
    np.testing.assert_allclose(model.velocity(goal), np.zeros(d), atol=1e-14)


def test_seds_equals_gmr_with_offsets_and_jacobian():
    rng = np.random.default_rng(5)
    model, (priors, means, covs, a, goal) = random_seds(rng, 3, 3)
    gmr_model = GMRModel(priors, means, covs, a, -np.einsum("kij,j->ki", a, goal))
    X = rng.normal(size=(10, 3)) * 3
    np.testing.assert_allclose(
        model.velocity_batch(X), gmr_model.velocity_batch(X), rtol=1e-10, atol=1e-12
    )
    x = X[0]
    np.testing.assert_allclose(
        model.jacobian(x), central_jacobian(model.velocity, x), rtol=1e-6, atol=1e-7
    )
    np.testing.assert_allclose(model.lyapunov_batch(X), 0.5 * np.sum((X - goal) ** 2, axis=1))


def test_seds_rejects_unstable_component():
    a = np.stack([-np.eye(2), np.array([[-1.0, 0.0], [0.0, 0.5]])])
    with pytest.raises(InvalidParameterError):
        SEDSModel([1.0, 1.0], np.zeros((2, 2)), np.stack([np.eye(2)] * 2), a, [0.0, 0.0])


# ---------------------------------------------------------------- local translation
def test_translation_hand_case():
    p, v, rho = np.array([1.0, 2.0]), np.array([0.5, -0.25]), 1.0
    t = LocalTranslation(p, v, rho)
    np.testing.assert_allclose(t.forward(p), p + v)
    np.testing.assert_allclose(t.jacobian(p), np.eye(2))
    np.testing.assert_allclose(t.inverse(p + v), p, atol=1e-14)
    x = p + np.array([1.0, 0.0])
    k = np.exp(-1.0)
    np.testing.assert_allclose(t.forward(x), x + k * v)
    np.testing.assert_allclose(t.jacobian(x), np.eye(2) - 2 * k * np.outer(v, [1.0, 0.0]))
    assert t.jacobian_det(x) == pytest.approx(1 - 2 * k * 0.5)
    # far away: the identity
    far = p + 1e3
    np.testing.assert_array_equal(t.forward(far), far)
    np.testing.assert_array_equal(t.inverse(far), far)


@SETTINGS
@given(seed=seeds, d=st.sampled_from([1, 2, 3, 5]))
def test_translation_inverse_and_jacobian(seed, d):
    rng = np.random.default_rng(seed)
    p, v, rho = random_translation(rng, d, frac_hi=0.999)
    t = LocalTranslation(p, v, rho)
    X = p + rng.normal(size=(15, d)) / rho
    for x in X:
        xi = t.inverse(x)
        np.testing.assert_allclose(t.forward(xi), x, rtol=1e-12, atol=1e-12)
        J = t.jacobian(x)
        np.testing.assert_allclose(J, central_jacobian(t.forward, x), rtol=1e-6, atol=1e-6)
        det = np.linalg.det(J)
        assert det > 0.0
        assert t.jacobian_det(x) == pytest.approx(det, rel=1e-9, abs=1e-12)
    np.testing.assert_allclose(t.forward_batch(t.inverse_batch(X)), X, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(
        t.forward_batch(X), np.array([t.forward(x) for x in X]), rtol=0, atol=0
    )
    # away from the bound the root is well conditioned: ψ⁻¹(ψ(x)) = x as well
    if rho * np.linalg.norm(v) < 0.8 * INVERTIBILITY_BOUND:
        np.testing.assert_allclose(t.inverse_batch(t.forward_batch(X)), X, rtol=1e-10, atol=1e-10)


def test_translation_bound_is_strict():
    rho = 2.0
    v = np.array([INVERTIBILITY_BOUND / rho, 0.0])
    with pytest.raises(InvalidParameterError):
        LocalTranslation([0.0, 0.0], v, rho)
    LocalTranslation([0.0, 0.0], v * (1 - 1e-9), rho)
    with pytest.raises(InvalidParameterError):
        LocalTranslation([0.0, 0.0], [0.1, 0.0], 0.0)
    assert INVERTIBILITY_BOUND == pytest.approx(np.exp(0.5) / np.sqrt(2.0))
    # at the bound the Jacobian determinant reaches 0 at x = p + v/(√2 ρ‖v‖)·(‖v‖ unit) …
    # just below it stays positive along the worst line x = p + s v/‖v‖
    t = LocalTranslation([0.0, 0.0], v * (1 - 1e-6), rho)
    s = np.linspace(-3, 3, 2001)
    dets = [t.jacobian_det(si * np.array([1.0, 0.0])) for si in s]
    assert min(dets) > 0.0


@SETTINGS
@given(seed=seeds, d=st.sampled_from([2, 3]), K=st.integers(1, 6))
def test_chain_inverse_and_jacobian(seed, d, K):
    rng = np.random.default_rng(seed)
    chain = random_chain(rng, d, K)
    assert len(chain) == K and chain.len() == K and chain.dim == d
    X = rng.normal(size=(8, d)) * 1.5
    Z = chain.inverse_batch(X)
    np.testing.assert_allclose(chain.forward_batch(Z), X, rtol=1e-12, atol=1e-12)
    for x, z in zip(X[:4], Z[:4]):
        np.testing.assert_allclose(chain.inverse(x), z, rtol=0, atol=1e-15)
        np.testing.assert_allclose(chain.forward(chain.inverse(x)), x, rtol=1e-12, atol=1e-12)
        J = chain.jacobian(x)
        np.testing.assert_allclose(J, central_jacobian(chain.forward, x), rtol=1e-6, atol=1e-6)
        assert np.linalg.det(J) > 0.0
        # det J_Φ = Π_j det J_ψj along the chain
        prod, y = 1.0, x.copy()
        for t in chain.translations:
            prod *= t.jacobian_det(y)
            y = t.forward(y)
        assert chain.jacobian_determinant(x) == pytest.approx(prod, rel=1e-10)
    assert chain.max_bound_ratio < INVERTIBILITY_BOUND
    np.testing.assert_allclose(
        chain.rhos * np.linalg.norm(chain.vectors, axis=1),
        [t.rho * np.linalg.norm(t.vector) for t in chain.translations],
    )


def test_chain_order_matters():
    # ψ_1 first: Φ(x) = ψ_2(ψ_1(x)); built by hand from two translations
    t1 = LocalTranslation([0.0, 0.0], [0.5, 0.0], 1.0)
    t2 = LocalTranslation([0.5, 0.0], [0.0, 0.5], 1.0)
    chain = TranslationChain([[0.0, 0.0], [0.5, 0.0]], [[0.5, 0.0], [0.0, 0.5]], [1.0, 1.0])
    x = np.array([0.1, -0.2])
    np.testing.assert_allclose(chain.forward(x), t2.forward(t1.forward(x)), rtol=1e-15)
    assert not np.allclose(chain.forward(x), t1.forward(t2.forward(x)))
    np.testing.assert_allclose(
        chain.jacobian(x), t2.jacobian(t1.forward(x)) @ t1.jacobian(x), rtol=1e-15
    )
    np.testing.assert_allclose(chain.inverse(x), t1.inverse(t2.inverse(x)), rtol=1e-15)
    with pytest.raises(InvalidParameterError):
        TranslationChain([[0.0, 0.0]], [[2.0, 0.0]], [1.0])


# ---------------------------------------------------------------- diffeomorphic DS
@SETTINGS
@given(seed=seeds, d=st.sampled_from([2, 3]), K=st.integers(1, 5))
def test_diffeo_lyapunov_decreases_along_f(seed, d, K):
    rng = np.random.default_rng(seed)
    chain = random_chain(rng, d, K)
    S = np.eye(d) + 0.3 * rng.normal(size=(d, d))
    B = random_pd_base(rng, d)
    goal = rng.normal(size=d)
    ds = DiffeomorphicDS(chain, goal, scaling=S, base=B)
    X = goal + rng.normal(size=(6, d))
    F = ds.velocity_batch(X)
    h = 1e-6
    for x, f in zip(X, F):
        np.testing.assert_allclose(ds.velocity(x), f, rtol=1e-13, atol=1e-15)
        y = ds.latent(x)
        dv = (ds.lyapunov(x + h * f) - ds.lyapunov(x - h * f)) / (2 * h)
        expected = -y @ B @ y
        assert expected < 0.0
        assert dv < 0.0
        assert dv == pytest.approx(expected, rel=1e-5, abs=1e-9)
        # f is the push-forward of ẏ = −B y: x = x* + S⁻¹ Φ(y)
        ydot = -B @ y
        dphi = chain.forward(y + h * ydot) - chain.forward(y - h * ydot)
        push = np.linalg.solve(S, dphi) / (2 * h)
        np.testing.assert_allclose(f, push, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(ds.lyapunov_batch(X), [ds.lyapunov(x) for x in X], rtol=1e-14)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_diffeo_goal_is_equilibrium_when_phi_fixes_origin(seed):
    rng = np.random.default_rng(seed)
    d = 2 + seed % 2
    chain = chain_through_origin(rng, d, 4)
    np.testing.assert_allclose(chain.forward(np.zeros(d)), np.zeros(d), atol=1e-15)
    goal = rng.normal(size=d)
    ds = DiffeomorphicDS(
        chain, goal, scaling=np.diag(rng.uniform(0.5, 2, size=d)), base=random_pd_base(rng, d)
    )
    np.testing.assert_allclose(ds.velocity(goal), np.zeros(d), atol=1e-14)
    assert ds.lyapunov(goal) == pytest.approx(0.0, abs=1e-28)


def test_diffeo_hand_cases():
    # empty chain: f(x) = −S⁻¹ B S (x − x*)
    S = np.array([[2.0, 0.0], [1.0, 1.0]])
    B = np.array([[1.0, 1.0], [-1.0, 1.0]])
    chain = TranslationChain(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))
    assert len(chain) == 0 and chain.dim == 2
    assert TranslationChain([], [], [], dim=2).dim == 2
    with pytest.raises(InvalidParameterError):
        TranslationChain([], [], [])
    goal = np.array([1.0, -1.0])
    ds = DiffeomorphicDS(chain, goal, scaling=S, base=B)
    x = np.array([2.0, 0.5])
    np.testing.assert_allclose(ds.velocity(x), -np.linalg.inv(S) @ B @ S @ (x - goal), rtol=1e-14)
    # defaults: S = B = I, one translation: f(x) = −J_ψ(y) y
    chain = TranslationChain([[0.3, 0.0]], [[0.4, 0.2]], [1.0])
    ds = DiffeomorphicDS(chain, [0.0, 0.0])
    x = np.array([0.5, 0.5])
    y = chain.inverse(x)
    np.testing.assert_allclose(ds.velocity(x), -chain.jacobian(y) @ y, rtol=1e-14)
    with pytest.raises(InvalidParameterError):
        DiffeomorphicDS(chain, [0.0, 0.0], base=-np.eye(2))
    with pytest.raises(InvalidParameterError):
        DiffeomorphicDS(chain, [0.0, 0.0], scaling=np.zeros((2, 2)))


# ---------------------------------------------------------------- GP
@pytest.mark.parametrize("d,m", [(1, 1), (2, 1), (2, 3), (3, 4)])
@pytest.mark.parametrize("seed", [0, 1])
def test_gp_matches_sklearn(d, m, seed):
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel

    rng = np.random.default_rng(10 * seed + d + m)
    N = 25
    X = rng.uniform(-2, 2, size=(N, d))
    Y = rng.normal(size=(N, m))
    ell = rng.uniform(0.5, 2.0, size=d)
    sf2, sn2 = rng.uniform(0.5, 2.0), rng.uniform(1e-4, 1e-1)
    gp = GaussianProcess(X, Y, ell, sf2, sn2)
    assert (gp.input_dim, gp.output_dim, gp.n_points) == (d, m, N)
    sk = GaussianProcessRegressor(
        kernel=ConstantKernel(sf2, "fixed") * RBF(ell, "fixed"),
        alpha=sn2,
        optimizer=None,
        normalize_y=False,
    )
    sk.fit(X, Y if m > 1 else Y[:, 0])
    Xq = rng.uniform(-3, 3, size=(30, d))
    mean_sk, std_sk = sk.predict(Xq, return_std=True)
    mean_sk = mean_sk.reshape(30, m)
    var_sk = np.asarray(std_sk).reshape(30, -1)[:, 0] ** 2
    np.testing.assert_allclose(gp.predict_batch(Xq), mean_sk, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(gp.predict(Xq[0]), mean_sk[0], rtol=1e-9, atol=1e-10)
    # sklearn's std is latent (the noise sits in alpha): same convention as ours
    np.testing.assert_allclose(gp.variance_batch(Xq), var_sk, rtol=1e-8, atol=1e-10)
    # ... and not the predictive variance σ_f² − … + σ_n²
    assert not np.allclose(gp.variance_batch(Xq), var_sk + sn2, rtol=1e-6, atol=0)


def test_gp_hand_cases():
    # one training point: mean(x0) = σ_f² y / (σ_f² + σ_n²), var(x0) = σ_f² σ_n² / (σ_f² + σ_n²)
    sf2, sn2 = 2.0, 0.5
    gp = GaussianProcess([[1.0, 1.0]], [[3.0, -1.0]], [1.0, 2.0], sf2, sn2)
    np.testing.assert_allclose(gp.predict([1.0, 1.0]), np.array([3.0, -1.0]) * sf2 / (sf2 + sn2))
    assert gp.variance([1.0, 1.0]) == pytest.approx(sf2 * sn2 / (sf2 + sn2))
    # off the point: k = σ_f² exp(−½ (1² + (2/2)²)) = σ_f² e^{−1}
    k = sf2 * np.exp(-1.0)
    np.testing.assert_allclose(gp.predict([2.0, 3.0]), np.array([3.0, -1.0]) * k / (sf2 + sn2))
    assert gp.variance([2.0, 3.0]) == pytest.approx(sf2 - k * k / (sf2 + sn2))
    # noise-free interpolation, far away: prior mean 0 and variance σ_f²
    gp = GaussianProcess([[0.0], [1.0]], [1.0, 2.0], [0.5], 1.5, 0.0)
    np.testing.assert_allclose(gp.predict_batch([[0.0], [1.0]])[:, 0], [1.0, 2.0], rtol=1e-12)
    np.testing.assert_allclose(gp.variance_batch([[0.0], [1.0]]), [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(gp.predict([100.0]), [0.0])
    assert gp.variance([100.0]) == pytest.approx(1.5)
    with pytest.raises(InvalidParameterError):
        GaussianProcess([[0.0], [0.0]], [1.0, 2.0], [1.0], 1.0, 0.0)  # singular K
    with pytest.raises(InvalidParameterError):
        GaussianProcess([[0.0]], [1.0], [0.0], 1.0, 0.1)


# ---------------------------------------------------------------- rotations
@pytest.mark.parametrize("theta", [0.0, 1e-9, 1e-5, 1e-4, 1e-3, 1.0, np.pi, 3.0])
def test_rodrigues_matches_expm(theta):
    rng = np.random.default_rng(int(theta * 1e6) % 1000)
    for _ in range(5):
        u = rng.normal(size=3)
        omega = theta * u / np.linalg.norm(u)
        R = matrix_from_compact_axis_angle(omega)
        np.testing.assert_allclose(R, expm(skew(omega)), rtol=0, atol=1e-12)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-13)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-13)
        # R rotates about ω: R ω = ω
        np.testing.assert_allclose(R @ omega, omega, atol=1e-14)


def test_rodrigues_series_is_continuous_at_threshold():
    u = np.array([1.0, 2.0, -2.0]) / 3.0
    below = matrix_from_compact_axis_angle((1e-4 * (1 - 1e-12)) * u)
    above = matrix_from_compact_axis_angle((1e-4 * (1 + 1e-12)) * u)
    np.testing.assert_allclose(below, above, rtol=0, atol=1e-15)


def test_rodrigues_coefficients_series_branch():
    theta = np.array([0.0, 1e-6, 5e-5, 0.999 * SERIES_THRESHOLD])
    a, b = _rodrigues_coefficients(theta)
    safe = np.where(theta == 0, 1.0, theta)
    a_exact = np.where(theta == 0, 1.0, np.sin(safe) / safe)
    b_exact = np.where(theta == 0, 0.5, 0.5 * (np.sin(safe / 2) / (safe / 2)) ** 2)
    np.testing.assert_allclose(a, a_exact, rtol=2e-16)
    np.testing.assert_allclose(b, b_exact, rtol=2e-16)
    # closed-form branch against the textbook (1 − cos θ)/θ² where that is accurate
    theta = np.array([0.5, 1.0, np.pi, 3.0])
    a, b = _rodrigues_coefficients(theta)
    np.testing.assert_allclose(b, (1 - np.cos(theta)) / theta**2, rtol=1e-14)
    np.testing.assert_allclose(a, np.sin(theta) / theta, rtol=1e-15)


def test_rotation_hand_cases():
    np.testing.assert_allclose(matrix_from_angle(np.pi / 2), [[0, -1], [1, 0]], atol=1e-16)
    np.testing.assert_allclose(
        matrix_from_angle(0.3), expm(np.array([[0, -0.3], [0.3, 0]])), atol=1e-15
    )
    np.testing.assert_allclose(
        matrix_from_compact_axis_angle([0, 0, np.pi / 2]),
        [[0, -1, 0], [1, 0, 0], [0, 0, 1]],
        atol=1e-15,
    )
    np.testing.assert_array_equal(matrix_from_compact_axis_angle([0, 0, 0]), np.eye(3))
    np.testing.assert_allclose(
        skew([1, 2, 3]) @ np.array([4, 5, 6]), np.cross([1, 2, 3], [4, 5, 6])
    )


# ---------------------------------------------------------------- LMDS
def lmds_gp(rng, d, m, n=12, scale=1.0):
    X = rng.uniform(-2, 2, size=(n, d))
    Y = rng.normal(size=(n, m)) * scale
    return GaussianProcess(X, Y, np.full(d, 0.8), 1.0, 1e-3)


@pytest.mark.parametrize(
    "kind,d,m",
    [
        ("angle", 2, 1),
        ("angle", 2, 2),
        ("axis_angle", 3, 3),
        ("axis_angle", 3, 4),
        ("axis_gamma", 3, 4),
        ("axis_gamma", 3, 5),
    ],
)
def test_lmds_identity_inside_goal_radius_and_rotation_is_proper(kind, d, m):
    rng = np.random.default_rng(d * 10 + m)
    goal = rng.normal(size=d) * 0.1
    base = LinearDS(random_stable(rng, d), goal)
    gp = lmds_gp(rng, d, m, scale=2.0)
    r0, w = 0.5, 0.3
    model = LMDSModel(base, gp, kind, goal_radius=r0, blend_width=w)
    np.testing.assert_array_equal(model.goal, goal)
    u = rng.normal(size=(30, d))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    inside = goal + u * rng.uniform(0, r0, size=(30, 1))
    for x in inside:
        np.testing.assert_array_equal(model.modulation_matrix(x), np.eye(d))
        np.testing.assert_array_equal(model.velocity(x), base.velocity(x))
    X = rng.uniform(-2, 2, size=(30, d))
    R = model.rotation_batch(X)
    M = model.modulation_matrix_batch(X)
    kap = model.kappa_batch(X)
    for Ri, Mi, ki in zip(R, M, kap):
        np.testing.assert_allclose(Ri @ Ri.T, np.eye(d), atol=1e-13)
        assert np.linalg.det(Ri) == pytest.approx(1.0, abs=1e-13)
        np.testing.assert_allclose(Mi, (1 + ki) * Ri, rtol=1e-15)
    assert np.all(kap >= -0.9)
    has_kappa = m == {"angle": 2, "axis_angle": 4, "axis_gamma": 5}[kind]
    assert model.has_kappa == has_kappa
    if not has_kappa:
        np.testing.assert_array_equal(kap, 0.0)
    np.testing.assert_allclose(
        model.velocity_batch(X), np.einsum("nij,nj->ni", M, base.velocity_batch(X)), rtol=1e-14
    )
    # the speed of the base is scaled by exactly 1 + κ̃
    np.testing.assert_allclose(
        np.linalg.norm(model.velocity_batch(X), axis=1),
        (1 + kap) * np.linalg.norm(base.velocity_batch(X), axis=1),
        rtol=1e-12,
    )


def test_smoothstep():
    np.testing.assert_allclose(
        smoothstep([-1.0, 0.0, 0.25, 0.5, 0.75, 1.0, 2.0]),
        [0.0, 0.0, 5 / 32, 0.5, 27 / 32, 1.0, 1.0],
        rtol=1e-15,
    )


def test_lmds_hand_case_angle():
    # noise-free GP through one point x0 with outputs φ = π/2, κ = 1 (so ξ(x0) is exact)
    x0 = np.array([2.0, 0.0])
    gp = GaussianProcess([x0], [[np.pi / 2, 1.0]], [1.0, 1.0], 1.0, 0.0)
    base = LinearDS(-np.eye(2), [0.0, 0.0])
    model = LMDSModel(base, gp, "angle")
    # f(x0) = (−2, 0); rotated by 90°: (0, −2); scaled by 1 + 1 = 2: (0, −4)
    np.testing.assert_allclose(model.velocity(x0), [0.0, -4.0], atol=1e-14)
    # with a blend of width 4 from r0 = 0, ‖x0‖ = 2 gives s = smoothstep(0.5) = 0.5
    model = LMDSModel(base, gp, "angle", goal_radius=0.0, blend_width=4.0)
    assert smoothstep(0.5) == 0.5
    expected = 1.5 * matrix_from_angle(np.pi / 4) @ np.array([-2.0, 0.0])
    np.testing.assert_allclose(model.velocity(x0), expected, atol=1e-14)
    # r0 = 1, w = 4: t = (2 − 1)/4 = 1/4, s = 3/16 − 2/64 = 5/32
    model = LMDSModel(base, gp, "angle", goal_radius=1.0, blend_width=4.0)
    np.testing.assert_allclose(model.locality_batch([x0]), [5 / 32], rtol=1e-15)
    expected = (1 + 5 / 32) * matrix_from_angle(5 / 32 * np.pi / 2) @ np.array([-2.0, 0.0])
    np.testing.assert_allclose(model.velocity(x0), expected, atol=1e-14)
    # hard switch (w = 0): identity at ‖x‖ ≤ r0, full modulation beyond
    model = LMDSModel(base, gp, "angle", goal_radius=2.0)
    np.testing.assert_array_equal(model.modulation_matrix(x0), np.eye(2))
    model = LMDSModel(base, gp, "angle", goal_radius=1.999)
    np.testing.assert_allclose(model.velocity(x0), [0.0, -4.0], atol=1e-14)


def test_lmds_hand_case_axis_gamma_equals_axis_angle():
    x0 = np.array([1.0, 0.0, 0.0])
    v, gamma = np.array([0.0, 0.6, 0.8]), 0.7
    base = LinearDS(-np.eye(3), [0.0, 0.0, 0.0])
    g1 = GaussianProcess([x0], [np.r_[v, gamma]], [1.0] * 3, 1.0, 0.0)
    g2 = GaussianProcess([x0], [gamma * v], [1.0] * 3, 1.0, 0.0)
    a = LMDSModel(base, g1, "axis_gamma").velocity(x0)
    b = LMDSModel(base, g2, "axis_angle").velocity(x0)
    np.testing.assert_allclose(a, b, atol=1e-14)
    np.testing.assert_allclose(a, expm(skew(gamma * v)) @ -x0, atol=1e-14)


def test_lmds_kappa_clipping():
    X = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    kappas = np.array([-5.0, 0.25, 7.0])
    gp = GaussianProcess(X, np.c_[np.zeros(3), kappas], [0.3, 0.3], 1.0, 0.0)
    base = LinearDS(-np.eye(2), [0.0, 0.0])
    model = LMDSModel(base, gp, "angle", kappa_min=-0.5, kappa_max=2.0)
    np.testing.assert_allclose(model.kappa_batch(X), [-0.5, 0.25, 2.0], rtol=1e-9)
    model = LMDSModel(base, gp, "angle")
    np.testing.assert_allclose(model.kappa_batch(X), [-0.9, 0.25, 7.0], rtol=1e-9)
    np.testing.assert_allclose(model.velocity(X[0]), 0.1 * base.velocity(X[0]), rtol=1e-9)
    for bad in (-1.0, 0.1):
        with pytest.raises(InvalidParameterError):
            LMDSModel(base, gp, "angle", kappa_min=bad)
    with pytest.raises(InvalidParameterError):
        LMDSModel(base, gp, "axis_angle")
    with pytest.raises(InvalidParameterError):
        LMDSModel(base, gp, "spin")
    # a goal-less base (a plain GMR) needs an explicit goal
    gmr_base = GMRModel([1.0], [[0.0, 0.0]], [np.eye(2)], [-np.eye(2)], [[0.0, 0.0]])
    with pytest.raises(InvalidParameterError):
        LMDSModel(gmr_base, gp, "angle")
    model = LMDSModel(gmr_base, gp, "angle", goal=[0.0, 0.0])
    np.testing.assert_allclose(model.velocity(X[1]), 1.25 * gmr_base.velocity(X[1]), rtol=1e-9)
    assert model.lyapunov(X[1]) is None and gmr_base.lyapunov(X[1]) is None
    np.testing.assert_array_equal(model.modulation(X[1]), model.modulation_matrix(X[1]))


# ---------------------------------------------------------------- speed modulation
def test_speed_constant_hand_case():
    base = LinearDS(-np.eye(2), [1.0, 0.0])
    ds = SpeedModulatedDS(base, 2.0, epsilon=1e-6)
    x = np.array([4.0, 4.0])
    f = base.velocity(x)  # (−3, −4), ‖f‖ = 5
    np.testing.assert_allclose(ds.velocity(x), 2.0 * f / (5.0 + 1e-6), rtol=1e-15)
    np.testing.assert_array_equal(ds.velocity([1.0, 0.0]), [0.0, 0.0])
    # brake: at distance r_b, μ = c tanh(1)
    ds = SpeedModulatedDS(base, 2.0, brake_radius=5.0)
    np.testing.assert_allclose(
        np.linalg.norm(ds.velocity(x)), 2.0 * np.tanh(1.0) * 5 / (5 + 1e-6), rtol=1e-14
    )
    for kw in ({"floor": 0.0}, {"epsilon": 0.0}, {"brake_radius": -1.0}):
        with pytest.raises(InvalidParameterError):
            SpeedModulatedDS(base, 1.0, **kw)
    with pytest.raises(InvalidParameterError):
        SpeedModulatedDS(base, -1.0)
    gmr_base = GMRModel([1.0], [[0.0, 0.0]], [np.eye(2)], [-np.eye(2)], [[0.0, 0.0]])
    with pytest.raises(InvalidParameterError):
        SpeedModulatedDS(gmr_base, 1.0)
    assert SpeedModulatedDS(gmr_base, 1.0, goal=[0.0, 0.0]).lyapunov(x) is None
    assert SpeedModulatedDS(base, 1.0).lyapunov(x) == base.lyapunov(x)


def test_speed_from_gp_and_gmr_with_floor():
    base = LinearDS(-np.eye(2), [0.0, 0.0])
    X = np.array([[1.0, 0.0], [0.0, 1.0]])
    gp = GaussianProcess(X, [[0.5, 9.0], [-3.0, 9.0]], [0.2, 0.2], 1.0, 0.0)
    ds = SpeedModulatedDS(base, gp, floor=0.1, epsilon=1e-9)
    np.testing.assert_allclose(np.linalg.norm(ds.velocity_batch(X), axis=1), [0.5, 0.1], rtol=1e-8)
    # GMR speed: a single component with A = 0, b = [1.7]: constant speed 1.7
    gmr_speed = GMRModel([1.0], [[0.0, 0.0]], [np.eye(2)], [[[0.0, 0.0]]], [[1.7]])
    ds = SpeedModulatedDS(base, gmr_speed, epsilon=1e-9)
    np.testing.assert_allclose(
        np.linalg.norm(ds.velocity([3.0, 4.0])), 1.7 * 5 / (5 + 1e-9), rtol=1e-14
    )


@SETTINGS
@given(seed=seeds)
def test_speed_modulation_keeps_direction_and_lyapunov(seed):
    rng = np.random.default_rng(seed)
    d = 3
    model, (*_, goal) = random_seds(rng, 3, d)
    gp = lmds_gp(rng, d, 1)
    ds = SpeedModulatedDS(model, gp, floor=0.05, brake_radius=0.3)
    X = goal + rng.normal(size=(20, d)) * 2
    G, F = ds.velocity_batch(X), model.velocity_batch(X)
    cos = np.einsum("ni,ni->n", G, F) / (np.linalg.norm(G, axis=1) * np.linalg.norm(F, axis=1))
    np.testing.assert_allclose(cos, 1.0, rtol=1e-12)
    assert np.all(np.einsum("ni,ni->n", X - goal, G) < 0.0)
    assert np.all(np.linalg.norm(G, axis=1) <= np.maximum(gp.predict_batch(X)[:, 0], 0.05) + 1e-12)


def test_logistic_start():
    assert logistic_start(2.0, 3.0, 5.0, 2.0) == pytest.approx(1.5)
    assert logistic_start(1e6, 3.0, 5.0, 2.0) == pytest.approx(3.0)
    assert logistic_start(-1e6, 3.0, 5.0, 2.0) == 0.0
    assert logistic_start(0.5) == pytest.approx(0.5)  # defaults m = 1, k = 10, t0 = 0.5
    assert logistic_start(0.6) == pytest.approx(1 / (1 + np.exp(-1.0)))
    t = np.array([0.0, 1.0, 2.5])
    np.testing.assert_allclose(
        logistic_start(t, 2.0, 1.5, 1.0), 2.0 / (1 + np.exp(-1.5 * (t - 1.0))), rtol=1e-15
    )
