"""Stability properties of the core models, on hypothesis-generated models.

- SEDS: V(x) = ½‖x − x*‖² strictly decreases along f (∇V·f < 0 for x ≠ x*).
- Diffeomorphic DS: V(x) = ½‖Φ⁻¹(S(x − x*))‖² strictly decreases along f; its rate is exactly −yᵀBy.
- LMDS keeps M = I near the goal; speed modulation keeps the base's V.
- Rollouts from random starts converge to the goal.
- Jacobians against central finite differences; Φ(Φ⁻¹(x)) = x.
"""

from __future__ import annotations

import threading

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import dsmotion as dm
from tests._helpers import chain_params, gp_params, seds_params, spd, zero_corrected

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
seeds = st.integers(0, 2**32 - 1)


def rk4_converges(model, x0, goal, dt, steps, tol):
    x = np.array(x0, dtype=float)
    for _ in range(steps):
        if np.linalg.norm(x - goal) <= tol:
            return True
        k1 = model.velocity(x)
        k2 = model.velocity(x + 0.5 * dt * k1)
        k3 = model.velocity(x + 0.5 * dt * k2)
        k4 = model.velocity(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.linalg.norm(x - goal) <= tol


def fd_jacobian(f, x, h=1e-6):
    cols = []
    for j in range(x.size):
        e = np.zeros_like(x)
        e[j] = h
        cols.append((f(x + e) - f(x - e)) / (2 * h))
    return np.stack(cols, axis=1)


@SETTINGS
@given(seed=seeds, d=st.sampled_from([2, 3, 4, 7]), k=st.integers(1, 7))
def test_seds_lyapunov_strictly_decreases(seed, d, k):
    rng = np.random.default_rng(seed)
    p = seds_params(rng, k, d)
    m = dm.SEDSModel(**p)
    X = p["goal"] + rng.normal(scale=3.0, size=(300, d))
    F = m.velocity_batch(X)
    vdot = np.einsum("ij,ij->i", X - p["goal"], F)
    assert np.all(vdot < 0)
    x = X[0]
    assert np.allclose(m.jacobian(x), fd_jacobian(m.velocity, x), rtol=1e-5, atol=1e-6)


@SETTINGS
@given(seed=seeds, d=st.sampled_from([2, 3, 5]), k=st.integers(1, 60))
def test_diffeomorphic_lyapunov_strictly_decreases(seed, d, k):
    rng = np.random.default_rng(seed)
    chain = dm.TranslationChain(**zero_corrected(chain_params(rng, k, d, frac=(0.3, 0.99))))
    goal = rng.normal(size=d)
    base = spd(rng, d) if seed % 2 else None
    m = dm.DiffeomorphicDS(chain, goal, scaling=np.diag(rng.uniform(0.5, 2, d)), base=base)
    X = goal + rng.normal(scale=2.0, size=(60, d))
    F = m.velocity_batch(X)
    h = 1e-6
    for x, f in zip(X, F):
        vdot = (m.lyapunov(x + h * f) - m.lyapunov(x - h * f)) / (2 * h)
        y = m.latent(x)
        expect = -y @ (base if base is not None else np.eye(d)) @ y
        assert vdot < 0
        assert abs(vdot - expect) <= 1e-5 * (1 + abs(expect))
    # invertibility: Φ(Φ⁻¹(x)) = x and det J_Φ > 0
    Z = rng.normal(scale=2.0, size=(200, d))
    assert np.allclose(chain.forward_batch(chain.inverse_batch(Z)), Z, rtol=0, atol=1e-10)
    assert np.all(chain.jacobian_determinant_batch(Z) > 0)
    z = Z[0]
    assert np.allclose(chain.jacobian(z), fd_jacobian(chain.forward, z), rtol=1e-5, atol=1e-6)


@settings(max_examples=8, deadline=None)
@given(seed=seeds)
def test_rollouts_converge_from_random_starts(seed):
    rng = np.random.default_rng(seed)
    p = seds_params(rng, 4, 2)
    seds = dm.SEDSModel(**p)
    chain_spec = zero_corrected(chain_params(rng, 20, 2, frac=(0.3, 0.9)))
    chain = dm.TranslationChain(**chain_spec)
    # the chain ends with the Φ(0) = 0 correction (Eq. 3.54), so the equilibrium is the goal
    diffeo = dm.DiffeomorphicDS(chain, np.zeros(2))
    eq = np.zeros(2)
    for x0 in rng.uniform(-4, 4, size=(6, 2)):
        assert rk4_converges(seds, x0, p["goal"], 0.02, 20000, 1e-3)
        assert rk4_converges(diffeo, x0, eq, 0.02, 20000, 1e-3)


def test_lmds_identity_near_goal_and_stable_rollouts():
    rng = np.random.default_rng(3)
    base = dm.LinearDS(-np.eye(2), [0.0, 0.0])
    g = gp_params(rng, 40, 2, 2)
    g["inputs"] = g["inputs"] * 0.5 + 1.5
    gp = dm.GaussianProcess(**g)
    m = dm.LMDSModel(base, gp, "angle", goal_radius=0.3, blend_width=0.3)
    assert np.array_equal(m.modulation([0.1, -0.2]), np.eye(2))
    assert np.allclose(m.modulation([50.0, -50.0]), np.eye(2), atol=1e-12)
    for x0 in rng.uniform(-3, 3, size=(10, 2)):
        assert rk4_converges(m, x0, np.zeros(2), 0.02, 20000, 1e-3)


def test_speed_modulation_keeps_the_lyapunov_function():
    rng = np.random.default_rng(4)
    p = seds_params(rng, 3, 3)
    base = dm.SEDSModel(**p)
    m = dm.SpeedModulatedDS(base, 0.3, floor=0.01, brake_radius=0.2)
    X = p["goal"] + rng.normal(size=(200, 3))
    F = m.velocity_batch(X)
    assert np.all(np.einsum("ij,ij->i", X - p["goal"], F) < 0)
    assert np.allclose(m.lyapunov_batch(X), base.lyapunov_batch(X))
    far = X[np.linalg.norm(X - p["goal"], axis=1) > 1.5]
    assert np.allclose(
        np.linalg.norm(m.velocity_batch(far), axis=1),
        0.3 * np.tanh(np.linalg.norm(far - p["goal"], axis=1) / 0.2),
        rtol=1e-4,
    )


def test_batches_release_the_gil():
    """While one thread evaluates a long batch, another Python thread keeps running."""
    rng = np.random.default_rng(5)
    m = dm.DiffeomorphicDS(
        dm.TranslationChain(**zero_corrected(chain_params(rng, 150, 3))), np.zeros(3)
    )
    X = rng.normal(size=(15000, 3))
    ticks = []
    done = threading.Event()

    def count():
        while not done.is_set():
            ticks.append(1)

    t = threading.Thread(target=count)
    t.start()
    before = len(ticks)
    m.velocity_batch(X)  # ~0.1–0.2 s of Rust work
    during = len(ticks) - before
    done.set()
    t.join()
    assert during > 1000, f"the counting thread advanced only {during} times during the batch"
