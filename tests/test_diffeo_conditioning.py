"""The diffeomorphic learner's conditioning at the goal (unseen finding: ``spiral_2d``).

A demonstration set that spirals into the goal makes the greedy matching wind the source line
round the goal; the chain's Jacobian at the goal became ill-conditioned (cond 4.8e5 on the
unseen case).  The matching now bounds it (``goal_condition_bound``, default 3e3) without a worse
match; without the bound the learner says so (:class:`ConditioningWarning`, naming the number).
Motions it fits well are untouched (LASA's worst chain has cond 442)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from dsmotion.data import Demonstrations, Trajectory, load_lasa
from dsmotion.learners import make_learner
from dsmotion.learners.diffeo import GOAL_CONDITION_LIMIT, ConditioningWarning
from dsmotion.learners.diffeo.conditioning import (
    GOAL_CONDITION_BOUND,
    goal_condition,
    warn_conditioning,
)


def _spiral(turns: float, r0s=(0.15, 0.12), phases=(0.0, 0.5), rate=100.0) -> Demonstrations:
    """Demonstrations spiralling ``turns`` times into the origin under a minimum-jerk law."""
    trajs = []
    for k, (r0, ph) in enumerate(zip(r0s, phases)):
        T = 2.5 + 0.3 * k
        t = np.arange(int(T * rate) + 1) / rate
        u = t / T
        s = 10 * u**3 - 15 * u**4 + 6 * u**5
        r, a = r0 * (1 - s), 2 * np.pi * turns * s + ph
        x = np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
        trajs.append(Trajectory(t, x, np.gradient(x, t, axis=0)))
    return Demonstrations(trajs)


def _fit(demos, method="diffeo", **options):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        learner = make_learner(method, **options)
        learner.fit(demos)
    return learner, [w for w in caught if issubclass(w.category, ConditioningWarning)]


def _jacobian_at_origin(chain) -> np.ndarray:
    """J_Φ(0) as the product of the translations' Jacobians along the origin's images (NumPy)."""
    C, V, R = (np.asarray(a, dtype=float) for a in (chain.centers, chain.vectors, chain.rhos))
    d = C.shape[1]
    y, J = np.zeros(d), np.eye(d)
    for p, v, r in zip(C, V, R):
        k = np.exp(-(r**2) * np.sum((y - p) ** 2))
        J = (np.eye(d) + np.outer(v, -2 * r**2 * (y - p) * k)) @ J
        y = y + k * v
    return J


#: Spirals whose chain is ill-conditioned at the goal (cond 4.6e5, 3.3e5, 6.5e5).  The figure is
#: erratic in the number of turns and the phase (1.5 turns: 272 to 4.6e5 over five phases; one
#: turn: 130-413; half a turn: 7-11): the greedy matching's choices decide it.
ILL = [(1.5, (0.0, 0.5)), (2.0, (0.5, 1.0)), (3.0, (0.5, 1.0))]


@pytest.mark.parametrize(("turns", "phases"), ILL)
def test_spiral_chain_is_bounded_without_a_worse_match(turns, phases):
    demos = _spiral(turns, phases=phases)
    free, told = _fit(demos, goal_condition_bound=None)
    bounded, quiet = _fit(demos)
    cond = bounded.result_.goal_condition
    assert cond <= GOAL_CONDITION_BOUND * (1 + 1e-9) and quiet == []
    assert free.result_.goal_condition > GOAL_CONDITION_LIMIT
    # the match is hardly worse (the turns cannot be followed by either: largest error about half
    # the extent; 1.5 turns: RMS 0.224 -> 0.230, 2 and 3 turns: it falls)
    assert bounded.result_.rms_error <= 1.05 * free.result_.rms_error
    assert bounded.result_.max_error <= 1.02 * free.result_.max_error
    assert bounded.result_.acceptance.accepted
    J = _jacobian_at_origin(bounded.diffeo_model_.chain)
    assert np.linalg.cond(J) == pytest.approx(cond, rel=1e-6)


@pytest.mark.parametrize(("turns", "phases"), ILL)
def test_unbounded_spiral_warns_with_the_condition_number(turns, phases):
    learner, caught = _fit(_spiral(turns, phases=phases), goal_condition_bound=None)
    cond = learner.result_.goal_condition
    assert cond > GOAL_CONDITION_LIMIT
    assert len(caught) == 1
    msg = str(caught[0].message)
    assert f"{cond:.3g}" in msg and "condition number" in msg
    assert f"{learner.result_.goal_smin:.2g}" in msg
    # the figure is that of the chain's Jacobian at the goal, computed independently
    J = _jacobian_at_origin(learner.diffeo_model_.chain)
    assert np.linalg.cond(J) == pytest.approx(cond, rel=1e-6)
    assert learner.metadata_["goal_condition"] == pytest.approx(cond)


@pytest.mark.parametrize("shape", ["GShape", "Angle"])
def test_lasa_chains_are_untouched_and_do_not_warn(shape):
    learner, caught = _fit(load_lasa(shape))
    free, _ = _fit(load_lasa(shape), goal_condition_bound=None)
    assert caught == []
    for a, b in zip(learner.diffeo_model_.chain.vectors, free.diffeo_model_.chain.vectors):
        assert np.array_equal(a, b)
    assert np.array_equal(learner.diffeo_model_.chain.rhos, free.diffeo_model_.chain.rhos)
    assert 1.0 <= learner.result_.goal_condition < GOAL_CONDITION_LIMIT
    J = _jacobian_at_origin(learner.diffeo_model_.chain)
    assert np.linalg.cond(J) == pytest.approx(learner.result_.goal_condition, rel=1e-6)


def test_half_a_turn_does_not_warn():
    learner, caught = _fit(_spiral(0.5))
    assert caught == []
    assert learner.result_.goal_condition < GOAL_CONDITION_LIMIT


def test_goal_condition_of_a_singular_or_identity_jacobian():
    class _Chain:
        dim = 2

        def __init__(self, J):
            self.J = J

        def jacobian(self, x):
            return self.J

    assert goal_condition(_Chain(np.eye(2))) == (1.0, 1.0)
    assert goal_condition(_Chain(np.array([[1.0, 0.0], [0.0, 0.0]]))) == (float("inf"), 0.0)
    assert goal_condition(_Chain(np.full((2, 2), np.nan))) == (float("inf"), 0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warn_conditioning(GOAL_CONDITION_LIMIT, 1e-4, 10)  # at the limit: quiet
    with pytest.warns(ConditioningWarning, match="condition number inf"):
        warn_conditioning(float("inf"), 0.0, 10)


@pytest.mark.parametrize("bad", [0.5, 1.0, -3.0, float("nan"), "1e3"])
def test_bad_bound_is_refused(bad):
    with pytest.raises(ValueError, match="goal_condition_bound"):
        make_learner("diffeo", goal_condition_bound=bad)
