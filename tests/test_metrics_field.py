"""The field metrics (cosine similarity, ē, vRMSE) given the model's velocities at the
demonstration points (one evaluation, shared by :func:`dsmotion.metrics.evaluate`) equal the same
metrics evaluating the model themselves, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from dsmotion.data import load_lasa
from dsmotion.errors import InvalidInputError
from dsmotion.metrics import (
    FIELD_NAMES,
    cosine_similarity,
    evaluate,
    field_velocities,
    seds_error,
    velocity_rmse,
)
from tests.fields import Linear

FIELD_METRICS = {
    "cosine_similarity": cosine_similarity,
    "seds_error": seds_error,
    "vrmse": velocity_rmse,
}


class Swirl:
    """A nonlinear field f(x) = -x + 0.3 (−x₂, x₁) sin(‖x‖ / 40)."""

    def velocity(self, x):
        return self.velocity_batch(np.asarray(x)[None, :])[0]

    def velocity_batch(self, X):
        X = np.asarray(X, dtype=float)
        s = np.sin(np.linalg.norm(X, axis=1) / 40.0)[:, None]
        return -X + 0.3 * s * np.column_stack([-X[:, 1], X[:, 0]])


class Counting:
    """Wraps a model and counts the points its ``velocity_batch`` is asked for, call by call."""

    def __init__(self, model):
        self.model = model
        self.calls: list[int] = []

    def velocity(self, x):
        return self.model.velocity(x)

    def velocity_batch(self, X):
        self.calls.append(int(np.shape(X)[0]))
        return self.model.velocity_batch(X)


@pytest.fixture(scope="module")
def angle():
    return load_lasa("Angle")


@pytest.fixture(scope="module")
def chain_model(angle):
    from dsmotion.learners import make_learner

    return make_learner("diffeo").fit(angle[[0, 1, 2]])


def _models(chain_model):
    return {"linear": Linear(-0.05 * np.eye(2)), "swirl": Swirl(), "diffeo": chain_model}


@pytest.mark.parametrize("kind", ["linear", "swirl", "diffeo"])
def test_given_velocities_give_the_same_bits(angle, chain_model, kind):
    model = _models(chain_model)[kind]
    for demos in (angle, angle[[4, 5, 6]]):
        F = field_velocities(model, demos)
        X, _ = demos.stacked()
        assert F.shape == X.shape
        for name, metric in FIELD_METRICS.items():
            own = metric(model, demos)
            shared = metric(model, demos, velocities=F)
            assert np.isfinite(own), name
            assert own == shared, (kind, name, own, shared)  # exactly


def test_evaluate_evaluates_the_field_once(angle):
    model = Counting(Swirl())
    got = evaluate(model, angle, list(FIELD_NAMES))
    n = sum(tr.n_points for tr in angle)
    assert model.calls == [n]  # one batch for the three metrics (it was three before)
    plain = Swirl()
    for name, metric in FIELD_METRICS.items():
        assert got[name] == metric(plain, angle)


def test_evaluate_without_field_metrics_does_not_evaluate_them(angle):
    model = Counting(Swirl())
    evaluate(model, angle, ["cumulative_error"])
    assert sum(tr.n_points for tr in angle) not in model.calls


def test_velocities_are_checked(angle):
    model = Swirl()
    F = field_velocities(model, angle)
    for bad in (F[:-1], F[:, :1], F.ravel(), "fast"):
        for metric in FIELD_METRICS.values():
            with pytest.raises(InvalidInputError, match="velocities"):
                metric(model, angle, velocities=bad)


def test_given_velocities_are_used_as_given(angle):
    """The metrics read the velocities handed to them (a wrong field gives a worse score)."""
    model = Swirl()
    F = field_velocities(model, angle)
    assert cosine_similarity(model, angle, velocities=-F) < cosine_similarity(model, angle)
    assert velocity_rmse(model, angle, velocities=2 * F) != velocity_rmse(model, angle)
    assert seds_error(model, angle, velocities=-F) > seds_error(model, angle)
