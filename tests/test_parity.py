"""Parity of the Rust core (``dsmotion.core``) with the NumPy reference (``dsmotion.reference``).

Both are built from the same randomly generated parameters (hypothesis draws the seeds) and
evaluated at points near the data, near the goal and very far away; they must agree to 1e-10
relative. The reference shares no code with the core: it forms J_Φ explicitly, inverts local
translations with Brent's method, uses scipy's Cholesky and logsumexp.
"""

from __future__ import annotations

import types

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import dsmotion.core as core
import dsmotion.reference as ref
import dsmotion.reference.saturation as ref_sat
from tests._helpers import chain_params, gp_params, seds_params, spd, stable, zero_corrected

SETTINGS = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
seeds = st.integers(min_value=0, max_value=2**32 - 1)
RTOL = 1e-10


def assert_close(a, b, rtol=RTOL, atol=0.0, what=""):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape, (what, a.shape, b.shape)
    assert np.all(np.isfinite(a)), what
    if a.ndim == 2 and b.ndim == 2 and a.shape[1] > 1:
        err = np.linalg.norm(a - b, axis=1)
        scale = np.linalg.norm(b, axis=1)
    else:
        err, scale = np.abs(a - b), np.abs(b)
    bad = err > rtol * scale + atol
    assert not np.any(bad), f"{what}: max rel err {np.max(err / np.maximum(scale, 1e-300)):.3e}"


# ----------------------------------------------------------------------------- random parameters
def query_points(rng, d, center, goal, n=40):
    """Near the data, near the goal, and very far away."""
    near = center + rng.normal(scale=1.5, size=(n, d))
    at_goal = goal + rng.normal(scale=1e-6, size=(5, d))
    far = rng.normal(size=(6, d))
    far *= np.array([1e3, 1e3, 1e4, 1e6, 1e6, 1e6])[:, None] / np.linalg.norm(
        far, axis=1, keepdims=True
    )
    return np.vstack([near, at_goal, goal[None, :], far])


def both(name, *args, **kwargs):
    return getattr(core, name)(*args, **kwargs), getattr(ref, name)(*args, **kwargs)


def compare_field(m_core, m_ref, X, what, atol=0.0):
    assert_close(m_core.velocity_batch(X), m_ref.velocity_batch(X), atol=atol, what=what + " batch")
    for x in X[::7]:
        assert_close(
            m_core.velocity(x)[None], m_ref.velocity(x)[None], atol=atol, what=what + " point"
        )


# A diffeomorphic DS has Φ(0) = 0 only up to rounding, so its velocity at the goal is rounding
# noise (Φ⁻¹(0) ~ 1e-16, times J_Φ and B: up to ~1e-12; speeds near the data are O(1-10)),
# so compare it absolutely there.
DIFFEO_ATOL = 1e-11


# ----------------------------------------------------------------------------- SEDS / GMR
@SETTINGS
@given(seed=seeds, d=st.sampled_from([1, 2, 3, 4, 7]), k=st.integers(1, 8))
def test_seds_parity(seed, d, k):
    rng = np.random.default_rng(seed)
    p = seds_params(rng, k, d)
    mc, mr = both("SEDSModel", **p)
    X = query_points(rng, d, p["means"].mean(axis=0), p["goal"])
    compare_field(mc, mr, X, "seds")
    for x in X[:10]:
        assert_close(mc.jacobian(x), mr.jacobian(x), what="seds jacobian")
        assert_close(
            mc.responsibilities(x), mr.responsibilities(x), atol=1e-15, what="responsibilities"
        )
        assert mc.lyapunov(x) == pytest.approx(mr.lyapunov(x), rel=1e-12)


def _batch_points(rng, p, n):
    """``n`` query points for the SEDS/GMR batch kernel: near the data, midway between two means
    (where two weights compete), near the goal, and a run of points so far from every Gaussian
    (1e3-1e6 away) that every unshifted log-weight is below exp's range, which fills whole
    blocks of the kernel."""
    k, d = p["means"].shape
    X = p["means"].mean(axis=0) + rng.normal(scale=1.5, size=(n, d))
    i, j = rng.integers(0, k, size=(2, n))
    mid = 0.5 * (p["means"][i] + p["means"][j]) + rng.normal(scale=1e-3, size=(n, d))
    X[1::5] = mid[1::5]
    X[2::7] = p["goal"] + rng.normal(scale=1e-6, size=(len(X[2::7]), d))
    far = rng.normal(size=(n, d))
    far *= rng.choice([1e3, 1e4, 1e6], size=(n, 1)) / np.linalg.norm(far, axis=1, keepdims=True)
    X[n // 2 : n // 2 + 70] = far[n // 2 : n // 2 + 70]
    return X


@pytest.mark.parametrize("d", [1, 2, 3, 4])
@pytest.mark.parametrize("k", [1, 7])
@pytest.mark.parametrize("n", [1, 31, 32, 33, 1000, 10_007])
def test_seds_and_gmr_batch_kernel_parity(d, k, n):
    """The blocked SEDS/GMR batch kernel (its AVX2 path where the CPU has one, the portable one
    elsewhere, threads for large batches): every row against the NumPy twin to 1e-10 and rows
    against the single-point path, for batches of one point, around a block's length (32) and
    not a multiple of it, one component, d = 1..4, and blocks of points far from every Gaussian.
    """
    rng = np.random.default_rng(1000 * d + 10 * k + n % 97)
    p = seds_params(rng, k, d)
    X = _batch_points(rng, p, n)
    g = dict(
        priors=p["priors"],
        means=p["means"],
        covariances=p["covariances"],
        slopes=p["a"],
        offsets=rng.normal(size=(k, d)),
    )
    for name, params in (("SEDSModel", p), ("GMRModel", g)):
        mc, mr = both(name, **params)
        F = mc.velocity_batch(X)
        assert_close(F, mr.velocity_batch(X), what=f"{name} batch d={d} k={k} n={n}")
        for r in sorted({0, n // 2, min(n // 2 + 1, n - 1), n - 1}):
            assert_close(F[r][None], mc.velocity(X[r])[None], rtol=1e-12, what=f"{name} row {r}")


@SETTINGS
@given(seed=seeds, d=st.sampled_from([2, 3, 5]), m=st.sampled_from([1, 2, 3]), k=st.integers(1, 6))
def test_gmr_parity_including_other_output_dimensions(seed, d, m, k):
    rng = np.random.default_rng(seed)
    p = dict(
        priors=rng.uniform(0.1, 1.0, k),
        means=rng.normal(size=(k, d)),
        covariances=np.stack([spd(rng, d) for _ in range(k)]),
        slopes=rng.normal(size=(k, m, d)),
        offsets=rng.normal(size=(k, m)),
    )
    mc, mr = both("GMRModel", **p)
    X = query_points(rng, d, p["means"].mean(axis=0), np.zeros(d))
    for x in X[::3]:
        assert_close(mc.predict(x), mr.predict(x), atol=1e-12, what="gmr predict")
        assert_close(mc.jacobian(x), mr.jacobian(x), atol=1e-12, what="gmr jacobian")
    if m == d:
        compare_field(mc, mr, X[:-6], "gmr")


def test_gmr_matches_the_gmr_package():
    gmr = pytest.importorskip("gmr")
    rng = np.random.default_rng(0)
    k, d = 4, 2
    means = rng.normal(size=(k, 2 * d))
    covs = np.stack([spd(rng, 2 * d) for _ in range(k)])
    priors = rng.uniform(0.2, 1.0, k)
    priors /= priors.sum()
    g = gmr.GMM(n_components=k, priors=priors, means=means, covariances=covs)
    slopes = np.stack([covs[i, d:, :d] @ np.linalg.inv(covs[i, :d, :d]) for i in range(k)])
    offsets = np.stack([means[i, d:] - slopes[i] @ means[i, :d] for i in range(k)])
    m = core.GMRModel(priors, means[:, :d], covs[:, :d, :d], slopes, offsets)
    X = rng.normal(size=(200, d))
    assert_close(m.velocity_batch(X), g.predict(np.arange(d), X), rtol=1e-9, what="vs gmr")


# ----------------------------------------------------------------------------- translations
@SETTINGS
@given(seed=seeds, d=st.sampled_from([1, 2, 3, 6]))
def test_local_translation_parity(seed, d):
    rng = np.random.default_rng(seed)
    p = chain_params(rng, 1, d, frac=(0.05, 0.999))
    args = (p["centers"][0], p["vectors"][0], float(p["rhos"][0]))
    tc, tr = both("LocalTranslation", *args)
    X = p["centers"][0] + rng.normal(scale=1.0, size=(30, d))
    assert_close(tc.forward_batch(X), tr.forward_batch(X), what="psi")
    assert_close(tc.inverse_batch(X), tr.inverse_batch(X), what="psi^-1")
    for x in X[:5]:
        assert_close(tc.jacobian(x), tr.jacobian(x), atol=1e-14, what="J_psi")
        assert tc.kernel(x) == pytest.approx(tr.kernel(x), rel=1e-13)


@SETTINGS
@given(seed=seeds, d=st.sampled_from([2, 3, 4]), k=st.integers(0, 40))
def test_chain_and_diffeomorphic_parity(seed, d, k):
    rng = np.random.default_rng(seed)
    p = zero_corrected(chain_params(rng, k, d))
    cc, cr = both("TranslationChain", dim=d, **p)
    X = rng.normal(size=(30, d))
    assert_close(cc.forward_batch(X), cr.forward_batch(X), what="phi")
    inv = cc.inverse_batch(X)
    assert_close(inv, cr.inverse_batch(X), what="phi^-1")
    assert_close(cc.forward_batch(inv), X, rtol=1e-10, atol=1e-12, what="phi(phi^-1(x)) = x")
    for x in X[:6]:
        assert_close(cc.jacobian(x), cr.jacobian(x), atol=1e-13, what="J_phi")
        assert cc.jacobian_determinant(x) == pytest.approx(cr.jacobian_determinant(x), rel=1e-10)
    goal = rng.normal(scale=0.3, size=d)
    scaling = np.diag(rng.uniform(0.5, 2.0, d)) if seed % 2 else None
    base = spd(rng, d) if seed % 3 == 0 else None
    dc = core.DiffeomorphicDS(cc, goal, scaling=scaling, base=base)
    dr = ref.DiffeomorphicDS(cr, goal, scaling=scaling, base=base)
    Q = query_points(rng, d, goal, goal)
    compare_field(dc, dr, Q, "diffeo", atol=DIFFEO_ATOL)
    for x in Q[:8]:
        assert dc.lyapunov(x) == pytest.approx(dr.lyapunov(x), rel=1e-10, abs=1e-300)


# ----------------------------------------------------------------------------- GP, rotations
@SETTINGS
@given(seed=seeds, d=st.sampled_from([1, 2, 3, 5]), n=st.integers(1, 60), m=st.integers(1, 5))
def test_gp_parity(seed, d, n, m):
    rng = np.random.default_rng(seed)
    p = gp_params(rng, n, d, m)
    gc, gr = both("GaussianProcess", **p)
    X = np.vstack([rng.normal(size=(30, d)), p["inputs"][:5], 1e3 * np.ones((1, d))])
    sf2 = p["signal_variance"]
    # The mean Σ α_i k(x, x_i) is compared against the size of its summands S(x) = Σ |α_i k(x, x_i)|,
    # not only against its value: many close 1-D inputs give |α| ≈ 1e3 that cancel to a mean near 0
    # (seed 2, d 1, n 53 differed by 8e-10 of the mean in CI, 2e-16 of S).
    Z = p["inputs"] / p["length_scales"]
    K = sf2 * np.exp(-0.5 * ((Z[:, None, :] - Z[None, :, :]) ** 2).sum(-1))
    alpha = np.linalg.solve(K + p["noise_variance"] * np.eye(n), p["outputs"])
    Zx = X / p["length_scales"]
    kx = sf2 * np.exp(-0.5 * ((Zx[:, None, :] - Z[None, :, :]) ** 2).sum(-1))
    S = np.abs(kx) @ np.abs(alpha)
    mc, mr = gc.predict_batch(X), gr.predict_batch(X)
    assert np.all(np.isfinite(mc))
    err = np.abs(mc - mr)
    bad = err > RTOL * np.abs(mr) + 1e-13 * S + 1e-12 * sf2
    assert not np.any(bad), f"gp mean: max err/S {np.max(err / np.maximum(S, 1e-300)):.3e}"
    assert_close(
        gc.variance_batch(X), np.maximum(gr.variance_batch(X), 0.0), atol=1e-12 * sf2, what="gp var"
    )
    for i, x in enumerate(X[:4]):
        assert_close(
            gc.predict(x), gr.predict(x), atol=1e-13 * S[i].max() + 1e-12 * sf2, what="gp point"
        )


def test_gp_matches_scikit_learn():
    sk = pytest.importorskip("sklearn.gaussian_process")
    kernels = pytest.importorskip("sklearn.gaussian_process.kernels")
    rng = np.random.default_rng(1)
    p = gp_params(rng, 80, 3, 4)
    kernel = kernels.ConstantKernel(p["signal_variance"], "fixed") * kernels.RBF(
        p["length_scales"], "fixed"
    )
    gpr = sk.GaussianProcessRegressor(
        kernel=kernel, alpha=p["noise_variance"], optimizer=None, normalize_y=False
    )
    gpr.fit(p["inputs"], p["outputs"])
    g = core.GaussianProcess(**p)
    X = rng.normal(size=(100, 3))
    mean, std = gpr.predict(X, return_std=True)
    assert_close(g.predict_batch(X), mean, rtol=1e-9, atol=1e-12, what="vs sklearn mean")
    var = g.variance_batch(X)
    assert np.allclose(var, (std[:, 0] if std.ndim == 2 else std) ** 2, rtol=1e-7, atol=1e-12)


@pytest.mark.parametrize(
    "theta",
    [
        0.0,
        1e-12,
        1e-9,
        1e-6,
        9.999e-5,
        1e-4,
        1.0001e-4,
        1e-3,
        0.5,
        1.0,
        np.pi - 1e-9,
        np.pi,
        3.0,
        10.0,
    ],
)
def test_rodrigues_matches_expm(theta):
    from scipy.linalg import expm

    rng = np.random.default_rng(int(theta * 1e6) % 1000)
    axis = rng.normal(size=3)
    w = theta * axis / np.linalg.norm(axis)
    W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    R = core.matrix_from_compact_axis_angle(w)
    assert np.max(np.abs(R - expm(W))) < 1e-13
    assert np.max(np.abs(R - ref.matrix_from_compact_axis_angle(w))) < 1e-15
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-14) and np.linalg.det(R) == pytest.approx(
        1.0, abs=1e-14
    )


def test_angle_rotation_and_logistic_start():
    for phi in [0.0, 0.3, -2.0, np.pi, 7.0]:
        assert np.max(np.abs(core.matrix_from_angle(phi) - ref.matrix_from_angle(phi))) == 0.0
    for t in [-1.0, 0.0, 0.5, 0.9, 3.0]:
        assert core.logistic_start(t, 2.0, 8.0, 0.5) == pytest.approx(
            ref.logistic_start(t, 2.0, 8.0, 0.5), rel=1e-15
        )


# ----------------------------------------------------------------------------- LMDS, speed modulation
def _lmds_pair(rng, kind, base_kind, has_kappa, radius):
    d = 2 if kind == "angle" else 3
    n_rot = {"angle": 1, "axis_angle": 3, "axis_gamma": 4}[kind]
    goal = rng.normal(scale=0.3, size=d)
    if base_kind == "seds":
        p = seds_params(rng, 3, d)
        p["goal"] = goal
        bc, br = both("SEDSModel", **p)
    elif base_kind == "diffeo":
        p = zero_corrected(chain_params(rng, 8, d))
        cc, cr = both("TranslationChain", **p)
        bc, br = core.DiffeomorphicDS(cc, goal), ref.DiffeomorphicDS(cr, goal)
    else:
        bc, br = both("LinearDS", stable(rng, d), goal)
    g = gp_params(rng, 25, d, n_rot + int(has_kappa))
    g["inputs"] = g["inputs"] + goal
    g["outputs"] = g["outputs"] * 2.0
    if has_kappa:
        g["outputs"][:, -1] = rng.uniform(-3.0, 2.0, 25)  # exercise both clips
    gc, gr = both("GaussianProcess", **g)
    opts = dict(
        goal_radius=radius, blend_width=radius, kappa_min=-0.8, kappa_max=1.5 if has_kappa else None
    )
    return d, goal, core.LMDSModel(bc, gc, kind, **opts), ref.LMDSModel(br, gr, kind, **opts)


@SETTINGS
@given(
    seed=seeds,
    kind=st.sampled_from(["angle", "axis_angle", "axis_gamma"]),
    base_kind=st.sampled_from(["linear", "seds", "diffeo"]),
    has_kappa=st.booleans(),
    radius=st.sampled_from([0.0, 0.2]),
)
def test_lmds_parity(seed, kind, base_kind, has_kappa, radius):
    rng = np.random.default_rng(seed)
    d, goal, mc, mr = _lmds_pair(rng, kind, base_kind, has_kappa, radius)
    X = query_points(rng, d, goal, goal)
    atol = DIFFEO_ATOL if base_kind == "diffeo" else 0.0
    compare_field(mc, mr, X, f"lmds {kind} over {base_kind}", atol=atol)
    for x in X[:6]:
        assert_close(mc.modulation(x), mr.modulation(x), atol=1e-13, what="M(x)")


@SETTINGS
@given(
    seed=seeds, source=st.sampled_from(["constant", "gp", "gmr"]), brake=st.sampled_from([0.0, 0.3])
)
def test_speed_modulation_parity(seed, source, brake):
    rng = np.random.default_rng(seed)
    d = 3
    p = seds_params(rng, 3, d)
    bc, br = both("SEDSModel", **p)
    if source == "constant":
        sc = sr = 0.7
    elif source == "gp":
        sc, sr = both("GaussianProcess", **gp_params(rng, 20, d, 1))
    else:
        k = 2
        gp = dict(
            priors=rng.uniform(0.2, 1, k),
            means=rng.normal(size=(k, d)),
            covariances=np.stack([spd(rng, d) for _ in range(k)]),
            slopes=rng.normal(size=(k, 1, d)),
            offsets=rng.uniform(0.1, 1.0, size=(k, 1)),
        )
        sc, sr = both("GMRModel", **gp)
    mc = core.SpeedModulatedDS(bc, sc, floor=0.05, epsilon=1e-6, brake_radius=brake)
    mr = ref.SpeedModulatedDS(br, sr, floor=0.05, epsilon=1e-6, brake_radius=brake)
    X = query_points(rng, d, p["means"].mean(axis=0), p["goal"])
    compare_field(mc, mr, X, f"speed {source}")


# ----------------------------------------------------------------------------- speed limit
def _base_pair(rng, base_kind, d):
    goal = rng.normal(scale=0.3, size=d)
    if base_kind == "seds":
        p = seds_params(rng, 3, d)
        p["goal"] = goal
        return both("SEDSModel", **p)
    if base_kind == "diffeo":
        p = zero_corrected(chain_params(rng, 6, d))
        cc, cr = both("TranslationChain", **p)
        return core.DiffeomorphicDS(cc, goal), ref.DiffeomorphicDS(cr, goal)
    if base_kind == "lmds":
        _, _, mc, mr = _lmds_pair(rng, "axis_angle", "seds", True, 0.2)
        return mc, mr
    return both("LinearDS", stable(rng, d), goal)


@SETTINGS
@given(
    seed=seeds,
    base_kind=st.sampled_from(["linear", "seds", "diffeo", "lmds"]),
    quantile=st.sampled_from([0.0, 0.3, 0.7, 1.0]),
)
def test_speed_limit_parity(seed, base_kind, quantile):
    rng = np.random.default_rng(seed)
    d = 3
    bc, br = _base_pair(rng, base_kind, d)
    goal = np.asarray(bc.goal)
    X = query_points(rng, d, goal, goal)
    speeds = np.linalg.norm(bc.velocity_batch(X), axis=1)
    # a limit below, inside and above the range of the base speeds at the query points
    v_max = float(np.quantile(speeds, quantile)) * (0.5 if quantile == 0.0 else 1.0) + 1e-9
    mc = core.SpeedLimitedDS(bc, v_max)
    mr = ref_sat.SpeedLimitedDS(br, v_max)
    assert isinstance(mc, core.DynamicalSystem) and mc.kind == "speed_limited"
    assert mc.max_speed == v_max and mc.dim == d and np.array_equal(mc.goal, goal)
    atol = DIFFEO_ATOL if base_kind == "diffeo" else 0.0
    compare_field(mc, mr, X, f"speed limit over {base_kind}", atol=atol)
    for x in X[:6]:
        v_ref = mr.lyapunov(x)
        assert mc.lyapunov(x) == (None if v_ref is None else pytest.approx(v_ref, rel=1e-10))
    if base_kind in ("linear", "seds"):
        for x in X[::5]:
            j_ref = mr.jacobian(x)
            assert_close(mc.jacobian(x), j_ref, atol=1e-13 * np.abs(j_ref).max(), what="J")
    else:
        with pytest.raises(core_errors().InvalidInputError, match="no closed-form Jacobian"):
            mc.jacobian(X[0])


def core_errors():
    import dsmotion.errors

    return dsmotion.errors


def test_speed_limit_jacobian_matches_finite_differences():
    rng = np.random.default_rng(3)
    p = seds_params(rng, 4, 3)
    m = core.SpeedLimitedDS(core.SEDSModel(**p), 0.5)
    for x in p["goal"] + rng.normal(scale=2.0, size=(10, 3)):
        h = 1e-6
        fd = np.column_stack(
            [(m.velocity(x + h * e) - m.velocity(x - h * e)) / (2 * h) for e in np.eye(3)]
        )
        assert np.allclose(m.jacobian(x), fd, rtol=1e-5, atol=1e-7)


@SETTINGS
@given(
    seed=seeds,
    base_kind=st.sampled_from(["linear", "seds", "diffeo", "lmds"]),
    v_max=st.floats(1e-6, 1e3),
)
def test_speed_never_exceeds_max_speed_and_equals_the_base_where_slower(seed, base_kind, v_max):
    rng = np.random.default_rng(seed)
    bc, _ = _base_pair(rng, base_kind, 3)
    m = core.SpeedLimitedDS(bc, v_max)
    goal = np.asarray(bc.goal)
    X = np.vstack([goal + rng.normal(scale=s, size=(30, 3)) for s in (1e-6, 0.1, 1.0, 10.0, 1e4)])
    # the limited batch runs the base point by point: compare with the base's single points
    # (its own batch kernel agrees with them to rounding, not bit for bit, for SEDS)
    F, Fb = m.velocity_batch(X), np.array([bc.velocity(x) for x in X])
    speed, base_speed = np.linalg.norm(F, axis=1), np.linalg.norm(Fb, axis=1)
    assert np.all(speed <= v_max * (1 + 1e-14))
    slower = base_speed <= v_max * (1 - 1e-12)
    assert np.array_equal(F[slower], Fb[slower])  # bit for bit
    faster = base_speed > v_max * (1 + 1e-12)
    assert np.allclose(speed[faster], v_max, rtol=1e-14)
    # same direction: a positive multiple of the base velocity
    cos = np.sum(F * Fb, axis=1)[faster] / (speed[faster] * base_speed[faster])
    assert np.all(cos > 1 - 1e-14)
    for x in X[::17]:
        assert np.array_equal(m.velocity(x), F[np.flatnonzero((X == x).all(axis=1))[0]])


def test_speed_limit_of_a_huge_base_velocity_does_not_overflow():
    # ‖f_b‖² overflows (1e300² = inf); the limited velocity is still exact.
    base = core.LinearDS(np.diag([-1e300, -2e300]), [0.0, 0.0])
    m = core.SpeedLimitedDS(base, 2.0)
    v = m.velocity([1.0, 1.0])
    assert np.allclose(v, -2.0 * np.array([1.0, 2.0]) / np.sqrt(5.0), rtol=1e-15, atol=0)
    twin = ref_sat.SpeedLimitedDS(ref.LinearDS(np.diag([-1e300, -2e300]), [0.0, 0.0]), 2.0)
    assert np.allclose(twin.velocity([1.0, 1.0]), v, rtol=1e-15)


def test_rollouts_accept_a_speed_limited_model():
    from dsmotion.rollout import rollout, rollout_batch

    goal = np.array([0.45, 0.1, 0.35])
    m = core.SpeedLimitedDS(core.LinearDS(-4.0 * np.eye(3), goal), 0.2)
    r = rollout(m, goal + [1.0, -0.5, 0.2], dt=0.01, n_steps=1500)
    steps = np.linalg.norm(np.diff(r.positions, axis=0), axis=1)
    assert np.max(steps) <= 0.2 * 0.01 * (1 + 1e-9)
    b = rollout_batch(m, goal + np.eye(3), dt=0.01, n_steps=1500, goal=goal, tol=1e-3)
    assert np.all(b.reached)


# ----------------------------------------------------------------------------- model files
def test_save_load_round_trip_is_bit_identical(tmp_path):
    rng = np.random.default_rng(5)
    _, goal, lmds, _ = _lmds_pair(rng, "axis_angle", "diffeo", True, 0.2)
    speed = core.GaussianProcess(**gp_params(rng, 15, 3, 1))
    model = core.SpeedModulatedDS(lmds, speed, floor=0.01, brake_radius=0.1)
    models = [
        model,
        lmds,
        core.SEDSModel(**seds_params(rng, 7, 2)),
        core.LinearDS(-np.eye(3), goal),
    ]
    models.append(core.SpeedLimitedDS(model, 0.3))
    X = rng.normal(size=(500, 3))
    for i, m in enumerate(models):
        path = tmp_path / f"m{i}.json"
        m.save(path, metadata={"i": i, "note": "round trip"})
        back, meta = core.load_model_with_metadata(path)
        assert type(back) is type(m) and meta == {"i": i, "note": "round trip"}
        Q = X[:, : m.dim]
        assert np.array_equal(back.velocity_batch(Q), m.velocity_batch(Q))
        assert back.to_json() == m.to_json()
        assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_pickle_round_trip_is_bit_identical():
    import pickle

    rng = np.random.default_rng(6)
    m = core.SEDSModel(**seds_params(rng, 5, 3))
    X = rng.normal(size=(100, 3))
    for model in (m, core.SpeedLimitedDS(m, 0.2)):
        back = pickle.loads(pickle.dumps(model))
        assert type(back) is type(model)
        assert np.array_equal(back.velocity_batch(X), model.velocity_batch(X))


def test_reference_module_is_independent_of_the_core():
    import ast
    import pathlib

    for path in pathlib.Path(ref.__file__).parent.glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [a.name for a in node.names] + [getattr(node, "module", "") or ""]
                assert not any("_core" in n or n.startswith("dsmotion.core") for n in names), (
                    path.name,
                    names,
                )
    assert isinstance(ref, types.ModuleType)
