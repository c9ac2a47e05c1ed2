"""LMDS's parameter table (dsmotion.learners.lmds.params) and the estimator interface it shares
with the other learners (dsmotion.learners._base.Learner): every bad value of every parameter is
an InvalidParameterError naming that parameter, at construction and in set_params; the
constructor stores its arguments as given, so get_params / clone / set_params round-trip."""

from __future__ import annotations

import inspect
import re

import numpy as np
import pytest

import dsmotion
from dsmotion.errors import InvalidParameterError
from dsmotion.learners.lmds import LMDS
from dsmotion.learners.lmds.params import PARAMETER_CONSTRAINTS

#: parameter -> values that must be rejected (each of a different kind of mistake)
BAD = {
    "base": [42, None, object()],
    "base_options": ["gain=2", [("gain", 2)]],
    "kind": ["quaternion", 2],
    "learn_speed": ["yes", 1],
    "selection": ["random", None],
    "order": ["random", 0],
    "max_points": [0, 2.5, True, "200"],
    "angle_threshold": [0.0, -1.0, float("nan"), float("inf"), "0.1"],
    "speed_threshold": [0.0, -0.3],
    "min_gain": [1.0, -0.1, None],
    "n_passes": [0, 1.0],
    "n_average": [0, -5],
    "max_candidates": [1, 0],
    "length_scale": [-1.0, "wide", 0.0, [], [[1.0, 2.0]], [1.0, float("nan")]],
    "signal_variance": [0.0, -1.0, float("nan")],
    "noise_variance": [0.0, float("nan"), "small"],
    "optimize": ["no", 0],
    "min_length_scale": [0.0, -0.1],
    "max_length_scale": [0.0, None],
    "max_noise_ratio": [1e-4, 0.0, -1.0],
    "hp_points": [1, 2.0],
    "goal_radius": [-1.0, float("inf")],
    "blend_width": [-0.5, "wide"],
    "goal_fraction": [-0.01, None],
    "blend_fraction": [-0.01, float("nan")],
    "kappa_min": [-1.0, 0.2, None],
    "kappa_max": [-0.1, float("inf")],
    "min_speed": [1.0, -0.1],
    "max_overshoot": [0.5, 0.0],
    "check_convergence": ["yes", 1],
    "n_check": [0, 10.5],
    "check_horizon": [0.0, -4.0],
    "max_repairs": [-1, 1.5],
    "trim_rest": [1, "yes", None],
    "speed_limit_factor": [0.0, "fast", -1.25],
}


def test_the_table_covers_every_constructor_parameter():
    assert set(PARAMETER_CONSTRAINTS) == set(LMDS.parameter_names())
    assert set(BAD) == set(LMDS.parameter_names())  # and so do the bad values below


@pytest.mark.parametrize(
    "name, value", [(n, v) for n, values in BAD.items() for v in values], ids=repr
)
def test_each_bad_parameter_is_rejected_by_name(name, value):
    with pytest.raises(InvalidParameterError, match=rf"`{re.escape(name)}`"):
        LMDS(**{"base": "linear", name: value})
    learner = LMDS(base="linear")
    before = learner.get_params()
    with pytest.raises(InvalidParameterError, match=rf"`{re.escape(name)}`"):
        learner.set_params(**{name: value})
    assert learner.get_params().keys() == before.keys()
    for k, v in learner.get_params().items():  # set_params is atomic
        assert v is before[k]


@pytest.mark.parametrize(
    "options, name",
    [
        (dict(min_length_scale=0.5, max_length_scale=0.1), "max_length_scale"),
        (dict(base="no_such_method"), "base"),
        (
            dict(base=dsmotion.LinearDS(-np.eye(2), np.zeros(2)), base_options={"k": 2}),
            "base_options",
        ),
    ],
)
def test_cross_parameter_rules(options, name):
    with pytest.raises(InvalidParameterError, match=rf"`{name}`"):
        LMDS(**options)


def test_unknown_base_lists_the_known_methods():
    with pytest.raises(InvalidParameterError, match=r"seds.*diffeo"):
        LMDS(base="no_such_method")


def test_good_values_are_accepted_and_stored_as_given():
    ls = [1.0, 2.0]
    learner = LMDS(
        base="linear",
        length_scale=ls,
        kappa_max=None,
        max_overshoot=None,
        goal_radius=0,
        trim_rest={"end_relative_threshold": 0.05},
        max_points=np.int64(50),
        kappa_min=np.float32(-0.5),
    )
    params = learner.get_params()
    assert params["length_scale"] is ls  # not a normalised copy
    assert params["max_points"] == 50 and isinstance(params["max_points"], np.int64)
    p = learner._validate_params()  # the normalised values the fit uses
    assert isinstance(p.length_scale, np.ndarray) and p.length_scale.tolist() == ls
    assert type(p.max_points) is int and type(p.kappa_min) is float and p.goal_radius == 0.0


def test_get_params_clone_and_set_params():
    sklearn_base = pytest.importorskip("sklearn.base")
    learner = LMDS(base="diffeo", base_options={"refine": True}, max_points=80, kind=None)
    params = learner.get_params()
    sig = inspect.signature(LMDS.__init__)
    assert list(params) == [n for n in sig.parameters if n != "self"]
    assert params["base"] == "diffeo" and params["max_points"] == 80
    copy = sklearn_base.clone(learner)
    assert copy is not learner and type(copy) is LMDS
    assert copy.get_params() == params
    assert copy.base_options is not learner.base_options  # clone copies the dict
    assert copy.set_params(angle_threshold=0.2, n_passes=3) is copy
    assert copy.angle_threshold == 0.2 and copy.n_passes == 3
    assert learner.angle_threshold == 0.15  # the original is untouched
    with pytest.raises(InvalidParameterError, match="no_such_option"):
        copy.set_params(no_such_option=1)
    assert "max_points=80" in repr(learner) and "angle_threshold" not in repr(learner)
    json_params = learner.params_jsonable()
    assert json_params["base_options"] == {"refine": True}
