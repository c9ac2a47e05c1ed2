"""The compiled SEDS objective (``dsmotion._core.SedsObjectiveKernel``) against the NumPy
reference (``SEDSObjective(kernel=False)``): the same J and ∇J to 1e-10 for every objective,
weights, rate points, d and K; the gradient against central differences; typed errors."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from dsmotion import _core
from dsmotion.errors import InvalidInputError, InvalidParameterError
from dsmotion.learners.seds import objective as objective_module
from dsmotion.learners.seds.objective import OBJECTIVES, SEDSObjective

pytestmark = pytest.mark.skipif(
    not hasattr(_core, "SedsObjectiveKernel"), reason="the core was built without the kernel"
)

RTOL = 1e-10


def _data(d, n, seed):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, d))
    V = -X @ rng.normal(size=(d, d)).T * 0.5 + 0.3 * rng.normal(size=(n, d))
    V[3] = 0.0  # a point at rest: weight 0 for seds_error
    return X, V, rng


def _pair(d, K, objective, weights, rate, n=80, seed=0):
    """The same problem evaluated by NumPy and by the kernel."""
    X, V, rng = _data(d, n, seed)
    kw = {}
    if weights:
        kw["weights"] = rng.random(n) + 0.2
    if rate:
        m = 37
        kw.update(
            rate_points=2.0 * rng.normal(size=(m, d)),
            min_rate=3.0,
            rate_weight=0.7,
            far=(rng.random(m) > 0.3).astype(float),
            rate_scale=0.5 + rng.random(m),
        )
    ref = SEDSObjective(X, V, K, objective, kernel=False, **kw)
    ker = SEDSObjective(X, V, K, objective, kernel=True, **kw)
    return ref, ker, rng


def _assert_same(ref, ker, theta):
    J0, g0 = ref.value_and_grad(theta)
    J1, g1 = ker.value_and_grad(theta)
    assert abs(J1 - J0) <= RTOL * abs(J0), (J0, J1)
    assert np.max(np.abs(g1 - g0)) <= RTOL * np.max(np.abs(g0)), np.max(np.abs(g1 - g0))


@pytest.mark.parametrize("objective", OBJECTIVES)
@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("K", [1, 3, 16])
@pytest.mark.parametrize("weights", [False, True])
@pytest.mark.parametrize("rate", [False, True])
def test_value_and_gradient_match_numpy(objective, d, K, weights, rate):
    ref, ker, rng = _pair(d, K, objective, weights, rate, seed=d * 100 + K)
    assert ker._kernel is not None and ref._kernel is None
    for _ in range(3):
        _assert_same(ref, ker, 0.5 * rng.normal(size=ref.size))


@pytest.mark.parametrize("objective", OBJECTIVES)
def test_match_numpy_in_higher_dimension_and_after_adding_rate_points(objective):
    """d = 7 takes the kernel's general-d loops; ``with_rate_points`` and ``data_term`` keep the
    backend and the scale of the added points."""
    ref, ker, rng = _pair(7, 4, objective, True, True, seed=3)
    theta = 0.3 * rng.normal(size=ref.size)
    _assert_same(ref, ker, theta)
    U = rng.normal(size=(9, 7))
    scale = 1.0 + rng.random(9)
    ref2, ker2 = ref.with_rate_points(U, scale), ker.with_rate_points(U, scale)
    assert ker2._kernel is not None and ref2._kernel is None
    _assert_same(ref2, ker2, theta)
    _assert_same(ref.data_term(), ker.data_term(), theta)
    assert ker2(theta) > ker.data_term()(theta)


def test_lasa_sized_problem_matches_numpy():
    """n = 1 200 points (several blocks of partial sums), K = 16."""
    for objective in OBJECTIVES:
        ref, ker, rng = _pair(2, 16, objective, True, True, n=1200, seed=5)
        _assert_same(ref, ker, 0.5 * rng.normal(size=ref.size))


def test_the_result_does_not_depend_on_the_number_of_threads():
    X, V, rng = _data(2, 1500, 1)
    U = rng.normal(size=(200, 2))
    args = (X, V, 7, "seds_error")
    kw = dict(rate_points=U, min_rate=1.0, rate_weight=0.5)
    one = _core.SedsObjectiveKernel(*args, threads=1, **kw)
    two = _core.SedsObjectiveKernel(*args, threads=2, **kw)
    theta = 0.5 * rng.normal(size=one.size)
    g1, g2 = np.empty(one.size), np.empty(one.size)
    assert one.value_and_grad(theta, g1) == two.value_and_grad(theta, g2)
    assert np.array_equal(g1, g2)


@pytest.mark.parametrize("objective", OBJECTIVES)
def test_gradient_matches_central_differences(objective):
    _, ker, rng = _pair(2, 3, objective, True, True, n=50, seed=9)
    theta = 0.5 * rng.normal(size=ker.size)
    _, g = ker.value_and_grad(theta)
    h = 1e-6
    fd = np.empty_like(theta)
    for i in range(theta.size):
        e = np.zeros_like(theta)
        e[i] = h
        fd[i] = (ker(theta + e) - ker(theta - e)) / (2 * h)
    assert np.max(np.abs(fd - g)) <= 1e-6 * np.max(np.abs(g))


def test_the_kernel_is_the_default_and_the_module_switch_forces_numpy(monkeypatch):
    X, V, _ = _data(2, 30, 2)
    assert SEDSObjective(X, V, 2, "mse")._kernel is not None
    monkeypatch.setattr(objective_module, "USE_KERNEL", False)
    prob = SEDSObjective(X, V, 2, "mse")
    assert prob._kernel is None and prob.data_term()._kernel is None
    assert SEDSObjective(X, V, 2, "mse", kernel=True)._kernel is not None


def test_the_weights_are_those_of_numpy():
    ref, ker, _ = _pair(2, 3, "seds_error", True, False)
    assert ker._kernel.weights[3] == 0.0
    np.testing.assert_allclose(ker._kernel.weights, ref.weights, rtol=1e-15, atol=0)


def test_bad_calls_raise_invalid_input():
    _, ker, rng = _pair(2, 3, "likelihood", False, True, n=40)
    k = ker._kernel
    theta = rng.normal(size=k.size)
    grad = np.empty(k.size)
    bad_calls = [
        (theta[:-1], grad),  # wrong length
        (theta.reshape(1, -1), grad),  # 2-D
        (theta.astype(np.float32), grad),  # wrong dtype
        (theta, np.empty(k.size - 1)),
        (theta, np.empty(k.size, dtype=np.float32)),
        (theta, np.empty((2, k.size))[:, 0]),  # not contiguous
    ]
    nan_theta = theta.copy()
    nan_theta[4] = np.nan
    bad_calls.append((nan_theta, grad))
    for th, g in bad_calls:
        with pytest.raises(InvalidInputError):
            k.value_and_grad(th, g)
    ro = np.empty(k.size)
    ro.flags.writeable = False
    with pytest.raises(InvalidInputError, match="grad_out"):
        k.value_and_grad(theta, ro)
    with pytest.raises(InvalidInputError, match="theta"):
        ker.value_and_grad(nan_theta)
    assert np.isfinite(k.value_and_grad(theta, grad)) and np.all(np.isfinite(grad))


def test_bad_problems_raise_invalid_parameter():
    X, V, rng = _data(2, 20, 4)
    K = _core.SedsObjectiveKernel
    U = rng.normal(size=(5, 2))
    bad = [
        dict(x=X, v=V[:-1]),
        dict(x=X, v=V[:, :1]),
        dict(x=X[:, 0], v=V),
        dict(x=X, v=V, objective="nll"),
        dict(x=X, v=V, weights=-np.ones(20)),
        dict(x=X, v=V, weights=np.ones(3)),
        dict(x=X, v=V, eps_sigma=0.0),
        dict(x=np.where(X > 1, np.nan, X), v=V),
        dict(x=X, v=V, rate_points=np.vstack([U, [[0.0, 0.0]]]), min_rate=1.0, rate_weight=1.0),
        dict(x=X, v=V, rate_points=U, min_rate=1.0, rate_weight=1.0, rate_scale=np.zeros(5)),
        dict(x=X, v=V, rate_points=U, min_rate=1.0, rate_weight=1.0, far=np.ones(4)),
        dict(x=X, v=V, threads=0),
    ]
    for kw in bad:
        with pytest.raises(InvalidParameterError):
            K(n_components=3, **kw)
    with pytest.raises(InvalidParameterError):
        K(X, V, 0)


def test_the_environment_variable_forces_numpy():
    code = "import dsmotion.learners.seds.objective as o; print(o.USE_KERNEL)"
    env = {**os.environ, "DSMOTION_SEDS_KERNEL": "0"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.strip() == "False", out.stderr
