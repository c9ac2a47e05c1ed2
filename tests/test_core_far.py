"""Far from the data the core returns the true finite value, or a typed error — never a silent
NaN or inf (issue 11, F9). Each case below reproduces an observed failure exactly."""

from __future__ import annotations

import numpy as np
import pytest

import dsmotion as dm
from dsmotion.errors import InvalidInputError

I2 = np.eye(2)
A2 = [[-1.0, 2.0], [-2.0, -1.0]]


def seds():
    return dm.SEDSModel(
        priors=[0.5, 0.5],
        means=[[0.0, 0.0], [1.0, 1.0]],
        covariances=[I2, 2 * I2],
        a=[-I2, A2],
        goal=[0.0, 0.0],
    )


def test_seds_jacobian_far_away_is_finite():
    # was NaN: the responsibilities overflowed and the product dy (g − ḡ) overflowed
    m = seds()
    J = m.jacobian([1e200, 1e200])
    # component 2 (Σ = 2I) has the smaller quadratic form there: h = (0, 1), J = A_2 exactly
    assert np.array_equal(J, np.array(A2))


def test_seds_responsibilities_far_away_are_finite():
    # was NaN (log-sum-exp of −inf − (−inf)); the true value is one-hot here
    m = seds()
    assert np.array_equal(m.responsibilities([1e160, 1e160]), [0.0, 1.0])
    assert np.array_equal(m.responsibilities([-1e250, 3e250]), [0.0, 1.0])


def test_responsibility_ties_far_away_keep_the_priors():
    # equal quadratic forms (same covariance, x equidistant from both means): the weights are the
    # normalised priors even where ‖x − μ‖² overflows
    m = dm.SEDSModel(
        priors=[0.25, 0.75],
        means=[[1.0, 0.0], [-1.0, 0.0]],
        covariances=[I2, I2],
        a=[-I2, -I2],
        goal=[0.0, 0.0],
    )
    for y in (1.0, 1e100, 1e160, 1e300):
        assert m.responsibilities([0.0, y]) == pytest.approx([0.25, 0.75], rel=1e-12)


@pytest.mark.parametrize("scale", [1e155, 1e160, 1e200, 1e300])
def test_seds_velocity_far_away_is_the_true_value(scale):
    # raised "velocity overflows" at |x| >= 1e160, although f = A_2 x is finite
    m = seds()
    x = np.array([1.0, 1.0]) * scale
    assert np.allclose(m.velocity(x), np.array(A2) @ x, rtol=1e-15)
    assert np.allclose(m.velocity_batch(x[None])[0], np.array(A2) @ x, rtol=1e-15)


@pytest.mark.parametrize("dim", [2, 3, 5])
def test_general_mixture_far_away(dim):
    # the fixed-size (2, 3) and the general path of the mixture both take the far-away branch
    rng = np.random.default_rng(dim)
    k = 3
    a = np.stack([-np.eye(dim) * (i + 1) for i in range(k)])
    covs = np.stack([np.eye(dim) * (i + 1) for i in range(k)])
    m = dm.SEDSModel(np.ones(k), rng.normal(size=(k, dim)), covs, a, np.zeros(dim))
    x = np.ones(dim) * 1e170
    # the widest component (Σ = 3I, A = −3I) wins
    assert np.allclose(m.velocity(x), -3.0 * x, rtol=1e-15)
    assert np.array_equal(m.responsibilities(x), [0.0, 0.0, 1.0])


def test_lmds_velocity_far_away():
    # LMDS over SEDS raised "velocity overflows" at 1e160; far from the GP data M = I
    base = seds()
    gp = dm.GaussianProcess([[0.5, 0.5], [1.0, 0.0]], [[0.3], [-0.2]], [0.5, 0.5], 1.0, 1e-4)
    m = dm.LMDSModel(base, gp, "angle")
    for s in (1e160, 1e200, 1e300):
        x = np.array([1.0, 1.0]) * s
        assert np.allclose(m.velocity(x), base.velocity(x), rtol=1e-15)


def linear():
    return dm.LinearDS(-I2, [0.0, 0.0])


def test_lyapunov_is_finite_where_representable():
    # ½‖x‖² = 1.125e308 is representable although ‖x‖² = 2.25e308 overflows (was inf)
    for m in (
        linear(),
        seds(),
        dm.SpeedLimitedDS(seds(), 1.0),
        dm.SpeedModulatedDS(linear(), 1.0),
    ):
        assert m.lyapunov([1.5e154, 0.0]) == pytest.approx(1.125e308, rel=1e-15)
        assert m.lyapunov_batch([[1.5e154, 0.0], [3.0, 4.0]]) == pytest.approx([1.125e308, 12.5])


@pytest.mark.parametrize("x", [[1e160, 1e160], [1e200, 0.0], [1e308, -1e308]])
def test_lyapunov_beyond_the_float_range_is_a_typed_error(x):
    # was inf, for every model type that has a Lyapunov function
    chain = dm.TranslationChain([[0.0, 0.0]], [[0.1, 0.0]], [1.0])
    chain = dm.TranslationChain(
        [[0.0, 0.0], chain.forward([0.0, 0.0]).tolist()],
        [[0.1, 0.0], (-chain.forward([0.0, 0.0])).tolist()],
        [1.0, 1.0],
    )
    diffeo = dm.DiffeomorphicDS(chain, [0.0, 0.0])
    models = [
        linear(),
        seds(),
        diffeo,
        dm.SpeedLimitedDS(seds(), 1.0),
        dm.SpeedModulatedDS(linear(), 1.0),
    ]
    for m in models:
        with pytest.raises(InvalidInputError, match="`x`.*Lyapunov function exceeds"):
            m.lyapunov(x)
        with pytest.raises(InvalidInputError, match=r"`xs\[1\]`.*Lyapunov function exceeds"):
            m.lyapunov_batch([[1.0, 1.0], x])
    # a diffeomorphic DS far away: finite where representable
    assert diffeo.lyapunov([1e150, 0.0]) == pytest.approx(0.5e300, rel=1e-12)


def test_rotation_of_a_huge_axis_angle_is_a_rotation():
    # matrix_from_compact_axis_angle([1e308, 1e308, 0]) returned NaN (θ² overflowed)
    w = np.array([1e308, 1e308, 0.0])
    R = dm.matrix_from_compact_axis_angle(w)
    assert np.all(np.isfinite(R))
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-15) and np.linalg.det(R) == pytest.approx(
        1.0, abs=1e-15
    )
    # the axis is fixed, and the angle is θ = ‖w‖ (computed without overflow) mod 2π
    u = w / np.linalg.norm(w / 1e308) / 1e308
    assert np.allclose(R @ u, u, atol=1e-15)
    theta = 1e308 * np.sqrt(2.0)
    K = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    expected = np.eye(3) + np.sin(theta) * K + (1 - np.cos(theta)) * (K @ K)
    assert np.allclose(R, expected, atol=1e-15)
    # continuity with the ordinary path at the switch (θ = 1e150)
    for t in (0.999e150, 1.001e150):
        v = np.array([0.6, 0.0, 0.8]) * t
        R = dm.matrix_from_compact_axis_angle(v)
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-14)


def test_non_finite_results_are_errors_not_values():
    # every binding checks its result: an overflow is a typed error naming the argument
    m = dm.LinearDS(-I2 * 1e300, [0.0, 0.0])
    with pytest.raises(InvalidInputError, match="`x`.*overflows"):
        m.velocity([1e10, 0.0])
    g = dm.GMRModel([1.0], [[0.0, 0.0]], [I2], [[[1e300, 0.0]]], [[0.0]])
    with pytest.raises(InvalidInputError, match="`x`.*overflows"):
        g.predict([1e10, 0.0])
    s = dm.SEDSModel([1.0], [[0.0, 0.0]], [I2], [-I2 * 1e300], [0.0, 0.0])
    with pytest.raises(InvalidInputError, match="`x`.*Jacobian overflows"):
        dm.SEDSModel(
            [0.5, 0.5],
            [[0.0, 0.0], [1.0, 0.0]],
            [I2, I2],
            [-I2 * 1e300, -I2],
            [0.0, 0.0],
        ).jacobian([0.5, 1e150])
    assert np.all(np.isfinite(s.jacobian([1.0, 1.0])))


def test_speed_modulation_far_away_keeps_the_speed():
    # ‖f‖² overflowed at |f| >= 1.3e154 and g = μ f/(‖f‖ + ε) came out as 0: the arm would
    # stop
    m = dm.SpeedModulatedDS(linear(), 0.5)
    for s in (
        1e10,
        1e150,
        1e200,
        1e300,
    ):  # (ε = 1e-6 in ‖f‖ + ε is negligible from 1e10 on)
        assert np.allclose(m.velocity([s, 0.0]), [-0.5, 0.0], rtol=1e-15)
    ml = dm.SpeedLimitedDS(linear(), 0.5)
    for s in (1e150, 1e200, 1e300):
        assert np.allclose(ml.velocity([0.0, -s]), [0.0, 0.5], rtol=1e-15)


def test_speed_modulation_is_equivariant_at_tiny_and_huge_units():
    """At 1e-200 units ‖x − x*‖² underflowed to 0 (tanh(0) = 0: the DS stopped everywhere) and
    ‖f‖ underflowed too; at 1e200 the braking distance overflowed (braking switched off). Both
    norms are now taken after dividing by the largest entry."""
    x = np.array([[0.3, -0.2], [0.05, 0.01], [1.0, 2.0]])

    def field(s):
        base = dm.LinearDS(-np.eye(2), [0.0, 0.0])
        m = dm.SpeedModulatedDS(
            base, 2.0 * s, floor=1e-3 * s, epsilon=1e-6 * s, brake_radius=0.1 * s
        )
        return m.velocity_batch(x * s) / s

    ref = field(1.0)
    for s in (1e-200, 1e200):
        np.testing.assert_allclose(field(s), ref, rtol=1e-12)


def test_speed_modulation_over_an_overflowing_base_is_a_typed_error():
    """Fuzz run 2029 (11 cases): where the base's velocity overflowed to ±inf, the batch path of
    speed modulation normalised it into 0 (a false equilibrium) while the one-point path raised.
    Both now raise InvalidInputError."""
    m = dm.SpeedModulatedDS(dm.LinearDS(-1e308 * np.eye(2), [0.0, 0.0]), 1.0)
    with pytest.raises(InvalidInputError, match="overflows"):
        m.velocity_batch(np.array([[5.0, 5.0], [0.5, 0.5]]))
    with pytest.raises(InvalidInputError, match="overflows"):
        m.velocity([5.0, 5.0])
    np.testing.assert_allclose(m.velocity([1e-300, 0.0]), [-1.0, 0.0])
