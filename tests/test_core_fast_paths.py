"""The fast paths of issue 14 against the NumPy reference (1e-10) and against the paths they
replace (bit for bit): the structure-of-arrays SEDS/GMR batch on several threads, the exact
skipping chain walk, and the argument fast path of ``velocity``/``velocity_into``."""

from __future__ import annotations

import numpy as np
import pytest

import dsmotion.core as core
import dsmotion.reference as ref
from dsmotion.errors import InvalidInputError


def _spd(rng, d):
    m = rng.normal(size=(d, d))
    return m @ m.T + 0.1 * np.eye(d)


def _seds_params(rng, k, d):
    a = []
    for _ in range(k):
        c = rng.normal(size=(d, d))
        a.append(-_spd(rng, d) + (c - c.T))
    return dict(
        priors=rng.uniform(0.1, 1, k),
        means=rng.normal(scale=2, size=(k, d)),
        covariances=np.stack([_spd(rng, d) for _ in range(k)]),
        a=np.stack(a),
        goal=rng.normal(size=d),
    )


@pytest.mark.parametrize("d", [2, 3, 4])
def test_large_seds_batch_matches_reference_and_single_points(d):
    rng = np.random.default_rng(d)
    p = _seds_params(rng, 7, d)
    mc, mr = core.SEDSModel(**p), ref.SEDSModel(**p)
    X = rng.normal(scale=2.0, size=(30_011, d))  # large enough for several threads, odd tail
    X[5] = 1e200  # the scale-safe far branch inside a block
    F = mc.velocity_batch(X)
    keep = np.arange(3000) != 5  # the NumPy twin has no far branch
    R = mr.velocity_batch(X[:3000][keep])
    scale = np.maximum(np.linalg.norm(R, axis=1, keepdims=True), 1.0)
    assert np.max(np.abs(F[:3000][keep] - R) / scale) < 1e-10
    assert np.all(np.isfinite(F[5]))
    for i in list(range(0, 30_011, 997)) + [5, 30_010]:
        # the block kernel's branch-free exponential is within an ulp of libm's (the single
        # point's): rows agree to rounding, not bit for bit
        v = mc.velocity(X[i])
        assert np.max(np.abs(F[i] - v)) <= 1e-13 * np.max(np.abs(v)), i
    # the batch paths of the benchmark run (the "libm" kernel: the landed one before the
    # branch-free exponential of the weights; "previous": the kernel before the blocked one;
    # "portable": the blocked kernel without its AVX2 path)
    for path in ("rows", "kernel", "parallel", "libm", "portable", "previous"):
        assert mc._time_batch_ns(X, path) > 0
    with pytest.raises(ValueError, match="libm"):
        mc._time_batch_ns(X, "simd")


def test_gmr_batch_matches_reference():
    rng = np.random.default_rng(3)
    p = _seds_params(rng, 5, 3)
    g = dict(
        priors=p["priors"],
        means=p["means"],
        covariances=p["covariances"],
        slopes=p["a"],
        offsets=rng.normal(size=(5, 3)),
    )
    mc, mr = core.GMRModel(**g), ref.GMRModel(**g)
    X = rng.normal(scale=2.0, size=(20_000, 3))
    np.testing.assert_allclose(
        mc.velocity_batch(X)[:2000], mr.velocity_batch(X[:2000]), rtol=1e-10, atol=1e-10
    )


def test_skipping_chain_matches_reference_far_and_near():
    rng = np.random.default_rng(11)
    k, d = 60, 3
    v = rng.normal(scale=0.05, size=(k, d))
    rho = 0.9 * core.INVERTIBILITY_BOUND / np.linalg.norm(v, axis=1)  # narrow translations
    p = dict(centers=rng.normal(size=(k, d)), vectors=v, rhos=rho)
    c = ref.TranslationChain(**p).forward(np.zeros(d))
    p = dict(
        centers=np.vstack([p["centers"], c]),
        vectors=np.vstack([p["vectors"], -c]),
        rhos=np.append(p["rhos"], 0.5 * core.INVERTIBILITY_BOUND / np.linalg.norm(c)),
    )
    mc = core.DiffeomorphicDS(core.TranslationChain(**p), np.zeros(d))
    mr = ref.DiffeomorphicDS(ref.TranslationChain(**p), np.zeros(d))
    X = np.vstack([rng.normal(size=(100, d)), rng.normal(scale=20.0, size=(50, d))])
    X[3, 0] = 0.0
    F, R = mc.velocity_batch(X), mr.velocity_batch(X)
    scale = np.maximum(np.linalg.norm(R, axis=1, keepdims=True), 1.0)
    assert np.max(np.abs(F - R) / scale) < 1e-10
    np.testing.assert_allclose(
        mc.chain.inverse_batch(X), mr.chain.inverse_batch(X), rtol=1e-10, atol=1e-12
    )
    np.testing.assert_allclose(
        mc.chain.forward_batch(X), mr.chain.forward_batch(X), rtol=1e-10, atol=1e-12
    )


def test_velocity_fast_path_equals_general_path():
    rng = np.random.default_rng(5)
    m = core.SEDSModel(**_seds_params(rng, 7, 3))
    A = rng.normal(size=(50, 6))
    for i in range(50):
        x = A[i, ::2]  # strided 1-D float64 view
        assert not x.flags.c_contiguous
        y = m.velocity(x)
        assert np.array_equal(y, m._velocity_general(x))
        assert np.array_equal(y, m.velocity(np.ascontiguousarray(x)))
        assert np.array_equal(y, m.velocity(list(x)))
        out = np.empty(3)
        m.velocity_into(x, out)
        assert np.array_equal(out, y)
    y = m.velocity(A[0, :3])
    assert y.base is None or y.base is not A  # a fresh array
    with pytest.raises(InvalidInputError, match="`x`.*length 4"):
        m.velocity(np.zeros(4))
    with pytest.raises(InvalidInputError, match="`x`.*entry 1 is NaN"):
        m.velocity(np.array([0.0, np.nan, 0.0]))
    np.testing.assert_array_equal(m.velocity(np.array([1, 2, 3])), m.velocity([1.0, 2.0, 3.0]))


def test_velocity_into_still_refuses_aliasing_and_readonly_output():
    m = core.LinearDS(-np.eye(3), np.zeros(3))
    buf = np.arange(6, dtype=float)
    with pytest.raises(InvalidInputError, match="`out`.*shares memory"):
        m.velocity_into(buf[:3], buf[:3])
    with pytest.raises(InvalidInputError, match="`out`.*shares memory"):
        m.velocity_into(buf[0:3], buf[2:5])  # overlapping views
    with pytest.raises(InvalidInputError, match="`out`.*shares memory"):
        m.velocity_into(buf[::2], buf[1:4])  # interleaved
    m.velocity_into(buf[:3], buf[3:])  # adjacent, not overlapping
    np.testing.assert_array_equal(buf[3:], [-0.0, -1.0, -2.0])
    ro = np.zeros(3)
    ro.flags.writeable = False
    with pytest.raises(InvalidInputError, match="`out`.*not writable"):
        m.velocity_into(np.zeros(3), ro)
