"""The PyO3 binding layer (`rust/python`): one class per model variant, parameter getters that
read the core directly, one finiteness check, and `load_model` with a single return type."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

import dsmotion as dm
from dsmotion import _core
from dsmotion.errors import InvalidInputError

I2 = np.eye(2)


def _seds():
    return dm.SEDSModel(
        [0.5, 0.25],
        [[0.0, 0.0], [1.0, 1.0]],
        [I2, 2 * I2],
        [-I2, [[-1.0, 2.0], [-2.0, -1.0]]],
        [0.1, 0.2],
    )


def _linear():
    return dm.LinearDS([[-1.0, 0.3], [-0.2, -2.0]], [1.0, 2.0])


def _gp():
    return dm.GaussianProcess([[0.5, 0.5], [0.2, 0.1]], [[0.1], [0.2]], [1.0, 1.0], 1.0, 1e-3)


def _diffeo():
    p0 = dm.LocalTranslation([0.5, 0.5], [0.3, 0.1], 1.0).forward([0.0, 0.0])
    chain = dm.TranslationChain([[0.5, 0.5], p0], [[0.3, 0.1], -p0], [1.0, 2.0])
    return dm.DiffeomorphicDS(chain, [0.0, 0.0], scaling=[[2.0, 0.0], [0.0, 1.0]])


def _gmr():
    return dm.GMRModel(
        [1.0, 2.0],
        [[0.0, 0.0], [1.0, 1.0]],
        [I2, 2 * I2],
        [-I2, -2 * I2],
        [[0.5, 0.1], [0.25, 0.3]],
    )


def _one_of_each():
    return {
        "linear": _linear(),
        "gmr": _gmr(),
        "seds": _seds(),
        "diffeomorphic": _diffeo(),
        "lmds": dm.LMDSModel(_seds(), _gp(), "angle"),
        "speed_modulated": dm.SpeedModulatedDS(_linear(), 0.3),
        "speed_limited": dm.SpeedLimitedDS(_seds(), 0.5),
    }


CLASS_OF_KIND = {
    "linear": dm.LinearDS,
    "gmr": dm.GMRModel,
    "seds": dm.SEDSModel,
    "diffeomorphic": dm.DiffeomorphicDS,
    "lmds": dm.LMDSModel,
    "speed_modulated": dm.SpeedModulatedDS,
    "speed_limited": dm.SpeedLimitedDS,
}


def test_every_model_type_comes_back_as_its_own_class(tmp_path):
    subclasses = {
        v
        for v in vars(_core).values()
        if isinstance(v, type) and issubclass(v, dm.DynamicalSystem) and v is not dm.DynamicalSystem
    }
    # one class per model type, and every class reachable from a model file
    assert subclasses == set(CLASS_OF_KIND.values())
    models = _one_of_each()
    assert set(models) == set(CLASS_OF_KIND)
    for kind, m in models.items():
        assert m.kind == kind and type(m) is CLASS_OF_KIND[kind]
        assert type(dm.model_from_json(m.to_json())) is CLASS_OF_KIND[kind]
        m.save(tmp_path / f"{kind}.json")
        assert type(dm.load_model(tmp_path / f"{kind}.json")) is CLASS_OF_KIND[kind]
        if hasattr(m, "base"):
            assert type(m.base) is CLASS_OF_KIND[m.params["base"]["type"]]


def test_parameter_getters_do_not_go_through_json(monkeypatch):
    m, lin = _seds(), _linear()
    expected = {k: np.asarray(v, dtype=np.float64) for k, v in m.params.items() if k != "type"}
    expected_a = np.asarray(lin.params["a"], dtype=np.float64)

    def no_json(*args, **kwargs):
        raise AssertionError("a parameter getter parsed JSON")

    # The getters used to serialise the whole model and call json.loads on it.
    monkeypatch.setattr(json, "loads", no_json)
    for name in ("priors", "means", "covariances", "a"):
        got = getattr(m, name)
        assert got.dtype == np.float64 and got.flags.c_contiguous
        assert np.array_equal(got, expected[name]) and got.shape == expected[name].shape
        got[...] = 7.0  # a fresh copy: the model is immutable
        assert np.array_equal(getattr(m, name), expected[name])
    assert np.array_equal(lin.a, expected_a) and lin.a.shape == (2, 2)
    assert m.n_components == 2


def _saved(tmp_path, metadata=None):
    path = tmp_path / "m.json"
    _seds().save(path, metadata)
    return path


def test_load_model_has_one_return_type(tmp_path):
    path = _saved(tmp_path, {"seed": 3})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = dm.load_model(path)
        model, meta = dm.load_model_with_metadata(path)
        assert dm.core.load_model_with_metadata is dm.load_model_with_metadata
    assert type(m) is dm.SEDSModel and type(model) is dm.SEDSModel
    assert meta == {"seed": 3}
    assert dm.load_model_with_metadata(_saved(tmp_path))[1] is None


@pytest.mark.parametrize("flag", [True, False])
def test_with_metadata_still_works_but_is_deprecated(tmp_path, flag):
    path = _saved(tmp_path, {"seed": 3})
    with pytest.warns(DeprecationWarning, match="load_model_with_metadata") as rec:
        got = dm.load_model(path, with_metadata=flag)
    assert rec[0].filename == __file__  # attributed to the caller
    if flag:
        model, meta = got
        assert type(model) is dm.SEDSModel and meta == {"seed": 3}
    else:
        assert type(got) is dm.SEDSModel
    with pytest.raises(InvalidInputError, match="`with_metadata`"):
        dm.load_model(path, with_metadata=1)


def test_metadata_comes_back_as_json_loads_gives_it(tmp_path):
    meta = {
        "z": 1,
        "a": [1.5, 2, -3, 2**63 + 5, 1e-300, None, True, "é☃"],
        "n": {"x": {"y": []}},
        "f": 1.0,
    }
    path = _saved(tmp_path, meta)
    _, got = dm.load_model_with_metadata(path)
    assert got == meta == json.loads(path.read_text())["metadata"]
    assert [type(v) for v in got["a"]] == [type(v) for v in meta["a"]]
    assert type(got["f"]) is float and type(got["z"]) is int


def test_one_finiteness_check_for_every_query_point():
    bad = np.array([0.5, np.nan])
    models = _one_of_each()
    calls = [
        models["seds"].lyapunov,
        models["seds"].jacobian,
        models["seds"].responsibilities,
        models["gmr"].predict,
        models["gmr"].jacobian,
        models["gmr"].responsibilities,
        models["diffeomorphic"].latent,
        models["lmds"].modulation,
        models["speed_modulated"].speed,
        models["speed_limited"].jacobian,
        _gp().predict,
        dm.LocalTranslation([0.5, 0.5], [0.3, 0.1], 1.0).forward,
    ]
    for f in calls:
        with pytest.raises(InvalidInputError) as e:
            f(bad)
        assert str(e.value) == "invalid input `x`: entry 1 is NaN (must be finite)", f
    xs = np.array([[0.1, 0.2], [0.3, np.inf]])
    # lyapunov_batch used its own wording ("`xs`: entry 1 of row 1 is not finite")
    for f in (models["seds"].lyapunov_batch, _gp().predict_batch, _gp().variance_batch):
        with pytest.raises(InvalidInputError) as e:
            f(xs)
        assert str(e.value) == "invalid input `xs[1]`: entry 1 is inf (must be finite)", f
