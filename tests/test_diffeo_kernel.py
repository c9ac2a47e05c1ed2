"""The core kernels of the diffeomorphic refinement (``dsmotion._core.chain_cosine_value_and_grad``,
``chain_origin_walk``, ``chain_origin_adjoint``, rust/core/src/train_chain.rs) against the NumPy code
they replaced (kept here as the reference): the objective and every gradient agree to 1e-10 on
random chains (d = 1, 2, 3) and on a chain learnt from LASA; bad arguments are typed errors."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from dsmotion import INVERTIBILITY_BOUND, _core
from dsmotion.data import load_lasa
from dsmotion.errors import InvalidInputError
from dsmotion.learners.diffeo import Diffeomorphic, objective
from dsmotion.learners.diffeo.fdm import chain_from_arrays

FloatArray = np.ndarray


# --------------------------------------------------------------------------
# the NumPy reference (the code the kernels replaced, unchanged)
# --------------------------------------------------------------------------
def numpy_walk_origin(C: FloatArray, V: FloatArray, R: FloatArray) -> FloatArray:
    """o_0 = 0, o_j = ψ_j(o_{j−1}); shape (K + 1, d)."""
    K, d = V.shape
    o = np.zeros((K + 1, d))
    for j in range(K):
        q = o[j] - C[j]
        o[j + 1] = o[j] + math.exp(-(R[j] ** 2) * float(q @ q)) * V[j]
    return o


def numpy_origin_adjoint(
    C: FloatArray,
    V: FloatArray,
    R: FloatArray,
    o: FloatArray,
    ob: FloatArray,
    gC: FloatArray,
    gV: FloatArray,
    gR: FloatArray,
) -> None:
    """Add the reverse-mode gradient of ob·Φ_K(0) to gC, gV, gR (in place); o from :func:`numpy_walk_origin`."""
    ob = np.array(ob, dtype=np.float64)
    for j in range(V.shape[0] - 1, -1, -1):
        q = o[j] - C[j]
        a = float(q @ q)
        k = math.exp(-(R[j] ** 2) * a)
        al = 2.0 * R[j] ** 2 * k
        vo = float(V[j] @ ob)
        gV[j] += k * ob
        gC[j] += al * vo * q
        gR[j] += vo * (-2.0 * R[j] * a * k)
        ob = ob - al * vo * q


def numpy_value_and_grads(
    C: FloatArray, V: FloatArray, R: FloatArray, Z: FloatArray, E: FloatArray, s_inv: FloatArray
) -> tuple[float, FloatArray, FloatArray, FloatArray]:
    """−mean cos and its gradients with respect to the chain's centres, vectors and ρ."""
    K, d = V.shape
    N = Z.shape[0]
    Y0 = np.asarray(chain_from_arrays(C, V, R, d).inverse_batch(Z))
    rho2 = R * R
    # forward walk y_j = ψ_j(y_{j-1}), w_j = J_ψj(y_{j-1}) w_{j-1}; store q, a, s, w
    Q = np.empty((K, N, d))
    A = np.empty((K, N))
    S = np.empty((K, N))
    Ws = np.empty((K + 1, N, d))
    Y = Y0
    W = -Y0
    Ws[0] = W
    for j in range(K):
        q = Y - C[j]
        Q[j] = q
        A[j] = a = np.einsum("ij,ij->i", q, q)
        S[j] = s = np.einsum("ij,ij->i", q, W)
        k = np.exp(-rho2[j] * a)
        W = W - (2.0 * rho2[j] * k * s)[:, None] * V[j]
        Ws[j + 1] = W
        Y = Y + k[:, None] * V[j]
    Kk = np.exp(-rho2[:, None] * A)  # (K, N), the same values as in the walk
    alpha = 2.0 * rho2[:, None] * Kk  # α_j(y_{j-1})
    F = W * s_inv
    nf = np.maximum(np.linalg.norm(F, axis=1), 1e-300)
    Fh = F / nf[:, None]
    cos = np.einsum("ij,ij->i", Fh, E)
    value = -float(cos.mean())
    # reverse pass 1: the w recursion, w_j = w_{j-1} − α_j s_j v_j (y held fixed)
    Wb = (-(E - cos[:, None] * Fh) / (nf[:, None] * N)) * s_inv
    Wbs = np.empty((K, N, d))  # adjoint of w_j (output of step j)
    G = np.empty((K, N))  # v_j · w̄_j
    for j in range(K - 1, -1, -1):
        Wbs[j] = Wb
        G[j] = g = Wb @ V[j]
        Wb = Wb - (alpha[j] * g)[:, None] * Q[j]
    Wprev = Ws[:K]  # w_{j-1} for step j
    # explicit adjoint of y_{j-1} from step j: −g (s ∇α + α w), ∇α = −2ρ² α q
    ye = (G * 2.0 * rho2[:, None] * alpha * S)[:, :, None] * Q - (G * alpha)[:, :, None] * Wprev
    gV = -np.einsum("kn,knd->kd", alpha * S, Wbs)
    gC = -ye.sum(axis=1)
    gR = -np.sum(G * S * 4.0 * R[:, None] * Kk * (1.0 - rho2[:, None] * A), axis=1)
    # reverse pass 2: the implicit inverse steps y_{j-1} = ψ_j⁻¹(y_j); λ = J_ψj⁻ᵀ ȳ_{j-1}, Jᵀ = I − α q vᵀ
    VQ = np.einsum("knd,kd->kn", Q, V)
    den = 1.0 - alpha * VQ  # det J_ψj > 0
    Lam = np.empty((K, N, d))
    Yb = ye[0] - Wb  # w_0 = −y_0
    for j in range(K):
        lam = Yb + (alpha[j] * (Yb @ V[j]) / den[j])[:, None] * Q[j]
        Lam[j] = lam
        if j + 1 < K:
            Yb = ye[j + 1] + lam
    VL = np.einsum("knd,kd->kn", Lam, V)
    gV -= np.einsum("kn,knd->kd", Kk, Lam)
    gC -= np.einsum("kn,knd->kd", alpha * VL, Q)
    gR -= np.sum(VL * (-2.0 * R[:, None] * A * Kk), axis=1)
    return value, gC, gV, gR


# --------------------------------------------------------------------------
# parity
# --------------------------------------------------------------------------
def random_chain(rng, K, d):
    C = rng.normal(size=(K, d)) * 0.6
    V = rng.normal(size=(K, d)) * 0.2
    R = np.exp(rng.uniform(-1.0, 1.2, size=K))
    nv = np.linalg.norm(V, axis=1)
    V *= np.minimum(1.0, 0.9 * INVERTIBILITY_BOUND / (R * nv))[:, None]  # ρ‖v‖ < B
    return C, V, R


def unit_rows(rng, N, d):
    E = rng.normal(size=(N, d))
    return E / np.linalg.norm(E, axis=1, keepdims=True)


def close(a, b, tol=1e-10):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b), initial=0.0)) <= tol * max(
        1.0, float(np.max(np.abs(b), initial=0.0))
    )


def assert_parity(C, V, R, Z, E, s_inv):
    ref = numpy_value_and_grads(C, V, R, Z, E, s_inv)
    steps = np.full((Z.shape[0], len(R)), np.nan)
    # the core chain's inverse, then the warm-started Newton inverse cold and warm
    for st in (None, steps, steps):
        new = objective._chain_value_and_grads(C, V, R, Z, E, s_inv, st)
        assert abs(new[0] - ref[0]) <= 1e-12
        for name, a, b in zip(("centres", "vectors", "rhos"), new[1:], ref[1:]):
            assert a.shape == b.shape
            assert close(a, b), (name, float(np.max(np.abs(a - b))), float(np.max(np.abs(b))))
    assert np.all((steps >= 0) & (steps <= 1))


@pytest.mark.parametrize("d", [1, 2, 3])
def test_latent_points_match_the_core_inverse(d):
    rng = np.random.default_rng(30 + d)
    C, V, R = random_chain(rng, 80, d)
    Z = rng.normal(size=(300, d))  # 300 x 80: above the threshold for threads
    ref = np.asarray(chain_from_arrays(C, V, R, d).inverse_batch(Z))
    steps = np.full((300, 80), np.nan)
    cold = _core.chain_latent_points(C, V, R, Z, steps)
    assert close(cold, ref, 1e-12)
    warm = _core.chain_latent_points(C, V, R, Z, steps)
    assert close(warm, ref, 1e-12)
    # a moved chain from the old steps: still its own exact inverse
    V2 = V * 0.97
    moved = _core.chain_latent_points(C, V2, R, Z, steps)
    assert close(moved, np.asarray(chain_from_arrays(C, V2, R, d).inverse_batch(Z)), 1e-12)
    assert close(np.asarray(chain_from_arrays(C, V2, R, d).forward_batch(moved)), Z, 1e-12)


def test_bad_latent_point_arguments_are_input_errors():
    C, V, R, Z = kernel_args()[:4]
    for steps, name in [
        (np.zeros((4, 2)), "steps"),  # K = 3
        (np.zeros((4, 3), dtype=np.float32), "steps"),
        ([[0.0] * 3] * 4, "steps"),
        (np.zeros((3, 4)).T, "steps"),
    ]:
        with pytest.raises(InvalidInputError, match=name):
            _core.chain_latent_points(C, V, R, Z, steps)
    ro = np.zeros((4, 3))
    ro.flags.writeable = False
    with pytest.raises(InvalidInputError, match="steps"):
        _core.chain_latent_points(C, V, R, Z, ro)
    with pytest.raises(InvalidInputError, match="z"):
        _core.chain_latent_points(C, V, R, np.zeros((4, 3)), np.zeros((4, 3)))
    bad = Z.copy()
    bad[1, 0] = np.inf
    with pytest.raises(InvalidInputError, match="z"):
        _core.chain_latent_points(C, V, R, bad, np.zeros((4, 3)))


@pytest.mark.parametrize("d", [1, 2, 3])
@pytest.mark.parametrize("K", [1, 7, 60])
def test_value_and_gradient_match_numpy(d, K):
    rng = np.random.default_rng(100 * d + K)
    C, V, R = random_chain(rng, K, d)
    Z = rng.normal(size=(50, d))
    assert_parity(C, V, R, Z, unit_rows(rng, 50, d), rng.uniform(0.5, 2.0, size=d))


def test_value_and_gradient_match_numpy_on_a_lasa_chain():
    demos = load_lasa("Angle")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        learner = Diffeomorphic(speed=None)
        learner.fit(demos)
    ch = learner.diffeo_model_.chain
    C, V, R = (np.asarray(a) for a in (ch.centers, ch.vectors, ch.rhos))
    S = np.diag(np.asarray(learner.diffeo_model_.params["scaling"]))
    X, Xd = demos.stacked()
    idx = np.arange(0, X.shape[0], 7)
    Z = (X[idx] - np.asarray(demos.goal)) * S  # the chain's scaled coordinates
    E = Xd[idx] / np.maximum(np.linalg.norm(Xd[idx], axis=1, keepdims=True), 1e-12)
    scale = 1.0 / (S / S.max())
    assert len(R) > 100 and Z.shape[0] > 100
    assert_parity(C, V, R, Z, E, scale)


@pytest.mark.parametrize("d", [1, 2, 3])
def test_origin_walk_and_adjoint_match_numpy(d):
    rng = np.random.default_rng(d)
    C, V, R = random_chain(rng, 40, d)
    o_ref = numpy_walk_origin(C, V, R)
    o = objective._walk_origin(C, V, R)
    assert close(o, o_ref, 1e-13)
    ob = rng.normal(size=d)
    g_ref = [np.full_like(C, 0.5), np.full_like(V, -0.25), np.full_like(R, 2.0)]
    g_new = [g.copy() for g in g_ref]
    numpy_origin_adjoint(C, V, R, o_ref, ob, *g_ref)
    objective._origin_adjoint((C, V, R), o, ob, tuple(g_new))
    for a, b in zip(g_new, g_ref):
        assert close(a, b)


def test_the_objective_uses_the_kernel_and_matches_differences():
    """The whole objective (reparametrisation, Φ(0) correction, penalty) on the kernel path:
    central differences of J agree with its gradient."""
    rng = np.random.default_rng(7)
    C, V, R = random_chain(rng, 12, 2)
    Z = rng.normal(size=(40, 2)) * 0.8
    E = unit_rows(rng, 40, 2)
    obj = objective.CosineObjective(
        Z, E, np.array([1.0, 1.5]), 12, 0.9, correction_rho=1.0, correction_c0=0.3, penalty=0.1
    )
    th = obj.pack(C, V, R)
    _, g = obj.value_and_grad(th)
    h = 1e-6
    for i in rng.choice(th.size, 15, replace=False):
        e = np.zeros_like(th)
        e[i] = h
        fd = (obj.value_and_grad(th + e)[0] - obj.value_and_grad(th - e)[0]) / (2 * h)
        assert abs(fd - g[i]) <= 1e-6 * (1 + abs(g[i])), (i, fd, g[i])
    assert obj.n_rejected == 0


def test_a_refined_fit_uses_its_iterations_without_rejections():
    """Regression: the warm-started inverse failed on steps whose root is 0 (a point far from a
    narrow translation); the rejected evaluations ended L-BFGS-B after one iteration."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        learner = Diffeomorphic(refine=True, speed=None)
        learner.fit(load_lasa("Angle"))
    res = learner.result_
    assert res.refine_rejected == 0
    assert res.refine_iterations >= 20, res.refine_message
    assert res.refined and res.refine_cosine_after > res.refine_cosine_before + 0.01


# --------------------------------------------------------------------------
# bad arguments
# --------------------------------------------------------------------------
def kernel_args(K=3, d=2, N=4):
    rng = np.random.default_rng(0)
    C, V, R = random_chain(rng, K, d)
    return [C, V, R, rng.normal(size=(N, d)), unit_rows(rng, N, d), np.ones(d)]


@pytest.mark.parametrize(
    ("index", "value", "name"),
    [
        (0, np.zeros((3, 3)), "vectors"),  # centres (3, 3) vs vectors (3, 2)
        (1, np.zeros((2, 2)), "vectors"),
        (2, np.ones(4), "vectors"),
        (2, [1.0, 1.0, 1.0], "rhos"),  # a list, not an array
        (3, np.zeros((4, 3)), "latent"),
        (4, np.zeros((5, 2)), "latent"),
        (5, np.ones(3), "s_inv"),
        (3, np.zeros((4, 2), dtype=np.float32), "latent"),
        (3, np.zeros((2, 4)).T, "latent"),  # not C-contiguous
        (0, np.zeros(6), "centers"),
    ],
)
def test_bad_kernel_arguments_are_input_errors(index, value, name):
    args = kernel_args()
    args[index] = value
    with pytest.raises(InvalidInputError, match=name):
        _core.chain_cosine_value_and_grad(*args)


def test_non_finite_results_are_input_errors():
    args = kernel_args()
    args[3] = np.full((4, 2), 1e308)
    with pytest.raises(InvalidInputError, match="latent"):
        _core.chain_cosine_value_and_grad(*args)
    C, V, R = kernel_args()[:3]
    with pytest.raises(InvalidInputError, match="walk"):
        _core.chain_origin_adjoint(C, V, R, np.zeros((3, 2)), np.zeros(2))
    with pytest.raises(InvalidInputError, match="ob"):
        _core.chain_origin_adjoint(C, V, R, np.zeros((4, 2)), np.zeros(3))
    assert _core.chain_origin_walk(C, V, R).shape == (4, 2)
    assert math.isfinite(_core.chain_cosine_value_and_grad(*kernel_args())[0])
