"""Every registered learner is a well-behaved estimator in the scikit-learn sense (issue 15, item 3):
``sklearn.base.clone`` rebuilds an equal, unfitted learner; ``get_params``/``set_params`` round-trip;
an invalid ``set_params`` raises :class:`InvalidParameterError` and changes nothing; and ``fit``
takes position arrays with ``dt`` or ``t`` as well as :class:`Demonstrations`, learning the same
model from both."""

from __future__ import annotations

import numpy as np
import pytest

from dsmotion.data import Demonstrations
from dsmotion.errors import InvalidInputError, InvalidParameterError, NotFittedError
from dsmotion.learners import available_methods, make_learner

sklearn_base = pytest.importorskip("sklearn.base")
# The small data sets here are for the API; whether a model passes its acceptance check is not.
pytestmark = pytest.mark.filterwarnings("ignore::dsmotion.errors.FitWarning")

METHODS = available_methods()
#: Small, quick settings per method for the fitting tests (the API is what is tested here).
FAST = {
    "seds": {"n_components": 2},
    "lmds": {"base_options": {"n_components": 2}},
}


def _same(a, b) -> bool:
    """Parameter values equal, arrays and nested containers included."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(map(_same, a, b))
    return type(a) is type(b) and a == b


def _same_params(p, q) -> bool:
    return p.keys() == q.keys() and all(_same(p[k], q[k]) for k in p)


def _positions(n_points: int = 60):
    s = np.linspace(0.0, 1.0, n_points)[:, None]
    a = np.hstack([10 * (1 - s), 4 * np.sin(np.pi * s) * (1 - s)])
    b = np.hstack([8 * (1 - s) ** 1.2, -3 * np.sin(np.pi * s) * (1 - s)])
    c = np.hstack([9 * (1 - s), 6 * (1 - s) ** 2])
    return [a, b, c]


def test_there_are_learners_to_test():
    assert {"linear", "seds", "diffeo", "lmds"} <= set(METHODS)


@pytest.mark.parametrize("name", METHODS)
def test_clone_gives_an_equal_unfitted_learner(name):
    learner = make_learner(name)
    twin = sklearn_base.clone(learner)
    assert type(twin) is type(learner) and twin is not learner
    assert _same_params(twin.get_params(), learner.get_params())
    assert set(learner.get_params()) == set(type(learner).parameter_names())
    assert repr(twin) == repr(learner)


def test_clone_of_a_fitted_learner_is_unfitted():
    learner = make_learner("linear", gain=2.0)
    learner.fit(_positions(), dt=0.01)
    twin = sklearn_base.clone(learner)
    assert twin.get_params() == learner.get_params()
    with pytest.raises((AttributeError, NotFittedError)):
        _ = twin.model_


@pytest.mark.parametrize("name", METHODS)
def test_get_params_set_params_round_trip(name):
    learner = make_learner(name)
    params = learner.get_params()
    other = type(learner)()
    assert other.set_params(**params) is other
    assert _same_params(other.get_params(), params)
    # deep=True is accepted (scikit-learn's signature) and changes nothing: no nested estimators.
    assert _same_params(learner.get_params(deep=True), learner.get_params(deep=False))


@pytest.mark.parametrize("name", METHODS)
def test_invalid_set_params_raises_and_changes_nothing(name):
    learner = make_learner(name)
    before = learner.get_params()
    bad = object()
    for key in before:
        with pytest.raises(InvalidParameterError, match=key):
            learner.set_params(**{key: bad})
        assert _same_params(learner.get_params(), before), key
    # Atomic: one valid and one invalid change together leave both unchanged.
    first = next(iter(before))
    with pytest.raises(InvalidParameterError):
        learner.set_params(**{first: before[first], "no_such_option": 1})
    with pytest.raises(InvalidParameterError, match="no_such_option"):
        learner.set_params(no_such_option=1)
    assert _same_params(learner.get_params(), before)


@pytest.mark.parametrize("name", METHODS)
def test_constructor_rejects_a_bad_value(name):
    cls = type(make_learner(name))
    key = next(iter(cls.parameter_names()))
    with pytest.raises(InvalidParameterError, match=key):
        cls(**{key: object()})


def _fast(name):
    return make_learner(name, **FAST.get(name, {}))


def _agree(m1, m2, points) -> None:
    np.testing.assert_allclose(m1.velocity_batch(points), m2.velocity_batch(points), rtol=1e-9)


@pytest.mark.parametrize("name", METHODS)
def test_fit_from_a_list_of_arrays_with_dt(name):
    pos = _positions()
    model = _fast(name).fit(pos, dt=0.02)
    reference = _fast(name).fit(Demonstrations.from_arrays(pos, dt=0.02))
    assert model.dim == 2
    _agree(model, reference, np.vstack(pos))


@pytest.mark.parametrize("name", METHODS)
def test_fit_from_one_array_with_times(name):
    a = _positions()[0]
    t = np.linspace(0.0, 1.5, a.shape[0]) ** 1.1  # uneven sampling
    learner = _fast(name)
    model = learner.fit(a, t=t)
    assert learner.model_ is not None
    reference = _fast(name).fit(Demonstrations.from_arrays([a], times_list=[t]))
    _agree(model, reference, a)


@pytest.mark.parametrize("name", ["linear", "seds"])
def test_fit_from_arrays_needs_dt_or_t(name):
    with pytest.raises(InvalidInputError, match="dt"):
        _fast(name).fit(_positions())
    with pytest.raises(InvalidInputError, match="not both"):
        _fast(name).fit(_positions(), dt=0.01, t=np.arange(60) * 0.01)
