"""Parameters of the diffeomorphic learner and the linear baseline: the constraint tables (each
bad value is an InvalidParameterError naming the parameter), the Learner interface (get_params,
set_params, clone) and the arguments stored as given."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sklearn.base import clone

from dsmotion.data import load_lasa
from dsmotion.errors import InvalidParameterError
from dsmotion.learners import make_learner
from dsmotion.learners.diffeo import Diffeomorphic
from dsmotion.learners.linear import LinearBaseline

BAD_DIFFEO = [
    ("n_translations", 0),
    ("n_translations", 2.5),
    ("n_translations", True),
    ("beta", 0.0),
    ("beta", (0.3, 1.5)),
    ("beta", (0.3,)),
    ("beta", "big"),
    ("safety", 1.0),
    ("safety", (0.9, -0.1)),
    ("n_points", 9),
    ("tol", 0.0),
    ("tol", float("nan")),
    ("rho_min", 0.0),
    ("rho_min", None),
    ("rho_max", 0.0),
    ("rho_max", math.inf),
    ("rho_max", 0.05),  # not above rho_min = 0.1 (the cross-parameter rule)
    ("mean_mode", "space"),
    ("time_law", None),
    ("scaling", "log"),
    ("time_scaling", "yes"),
    ("refine", 1),
    ("refine_safety", 0.0),
    ("refine_safety", 1.0),
    ("refine_maxiter", 0),
    ("refine_points", 1),
    ("refine_tol", -1e-9),
    ("refine_tol", 1.0),
    ("refine_penalty", -1e-3),
    ("refine_step", 0.0),
    ("speed", "fast"),
    ("speed", True),
    ("speed_floor", 0.0),
    ("brake_radius", -1.0),
    ("speed_points", 1),
    ("speed_length_scale", 0.0),
    ("on_bad_curve", "ignore"),
    ("trim_rest", "yes"),
    ("speed_limit_factor", 0.0),
    ("speed_limit_factor", -2.0),
]


@pytest.mark.parametrize(("name", "value"), BAD_DIFFEO)
def test_each_bad_diffeo_parameter_is_named(name, value):
    with pytest.raises(InvalidParameterError, match=f"`{name}`"):
        Diffeomorphic(**{name: value})
    learner = Diffeomorphic()
    before = learner.get_params()
    with pytest.raises(InvalidParameterError, match=f"`{name}`"):
        learner.set_params(**{name: value})
    assert learner.get_params() == before  # atomic: nothing changed


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("gain", 0.0),
        ("gain", -1.0),
        ("gain", float("inf")),
        ("gain", "1"),
        ("gain", True),
        ("trim_rest", 1),
        ("speed_limit_factor", 0.0),
        ("speed_limit_factor", "x"),
    ],
)
def test_each_bad_linear_parameter_is_named(name, value):
    with pytest.raises(InvalidParameterError, match=f"`{name}`"):
        LinearBaseline(**{name: value})
    with pytest.raises(InvalidParameterError, match=f"`{name}`"):
        LinearBaseline().set_params(**{name: value})


def test_unknown_options():
    with pytest.raises(TypeError, match="n_translation"):
        Diffeomorphic(n_translation=10)  # as Python does for any unknown keyword
    with pytest.raises(InvalidParameterError, match="n_translation"):
        Diffeomorphic().set_params(n_translation=10)
    with pytest.raises(InvalidParameterError, match="gains"):
        LinearBaseline().set_params(gains=1.0)
    assert "n_translations" in Diffeomorphic.parameter_names()
    assert LinearBaseline.parameter_names() == ["gain", "trim_rest", "speed_limit_factor"]


def test_arguments_are_stored_as_given():
    beta = [0.3, 0.6]
    learner = Diffeomorphic(beta=beta, rho_max=None, n_points=np.int64(50), trim_rest={"a": 1})
    params = learner.get_params()
    assert params["beta"] is beta and params["rho_max"] is None
    assert type(params["n_points"]) is np.int64
    p = learner._validate_params()  # the normalised copy the fit works with
    assert p.beta == (0.3, 0.6) and p.rho_max == math.inf and type(p.n_points) is int
    assert learner.params_jsonable()["rho_max"] is None
    assert repr(learner).startswith("Diffeomorphic(") and "rho_max=None" in repr(learner)
    assert repr(Diffeomorphic()) == "Diffeomorphic()"
    assert LinearBaseline(gain=2).get_params() == {
        "gain": 2,
        "trim_rest": True,
        "speed_limit_factor": 1.25,
    }


def test_set_params_and_clone():
    learner = make_learner("diffeo_refined", refine_maxiter=5)
    assert learner.get_params()["refine"] is True
    assert learner.set_params(tol=1e-3, speed=None) is learner
    copy = clone(learner)
    assert copy is not learner and copy.get_params() == learner.get_params()
    lin = clone(LinearBaseline(gain=3.0, speed_limit_factor=None))
    assert lin.get_params() == {"gain": 3.0, "trim_rest": True, "speed_limit_factor": None}


def test_clone_fits_the_same_model():
    demos = load_lasa("Angle")[[0, 1]]
    learner = Diffeomorphic(n_translations=30, speed=None)
    a = learner.fit(demos)
    b = clone(learner).fit(demos)
    assert a.to_json() == b.to_json()
    assert learner.training_metadata()["options"]["beta"] == [0.33, 0.9]
    lin = LinearBaseline()
    assert lin.fit(demos).to_json() == clone(lin).fit(demos).to_json()


def test_fit_from_arrays_matches_demonstrations():
    demos = load_lasa("Angle")[[0]]
    tr = demos[0]
    a = Diffeomorphic(n_translations=20, speed=None).fit(demos)
    b = Diffeomorphic(n_translations=20, speed=None).fit(tr.positions, t=tr.times)
    assert np.allclose(a.velocity(tr.positions[5]), b.velocity(tr.positions[5]), rtol=1e-6)


def test_many_demonstrations_share_the_speed_gps_points():
    """100 demonstrations of 30 speed points each (3000) overran the core's GP limit of 2048 and
    the fit raised about an internal `inputs`; each now gives SPEED_GP_MAX // n."""
    import warnings

    from dsmotion.learners.diffeo.speed import SPEED_GP_MAX

    rng = np.random.default_rng(3)
    s = np.linspace(0.0, 1.0, 60)
    mj = 10 * s**3 - 15 * s**4 + 6 * s**5
    xs = []
    for _ in range(100):
        start = rng.uniform(-1.0, 1.0, 2) + [3.0, 0.0]
        bend = np.sin(np.pi * mj)[:, None] * rng.normal(0, 0.3, 2)
        xs.append((1 - mj)[:, None] * start + bend)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scattered starts: the shape may warn
        learner = make_learner("diffeo")
        model = learner.fit(xs, dt=0.02)
    import json

    gp = json.loads(model.to_json())["model"]["base"]["speed"]["gp"]
    assert len(gp["inputs"]) == 100 * (SPEED_GP_MAX // 100) == 2000
    v = model.velocity_batch(np.array([[2.0, 0.5], [-0.5, 1.0]]))
    assert np.all(np.isfinite(v)) and np.all(np.linalg.norm(v, axis=1) > 0)
