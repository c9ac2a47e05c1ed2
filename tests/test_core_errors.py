"""Every input the core rejects gives a typed exception naming the argument and the reason —
never a panic, a segfault, a silent NaN, or a half-written file."""

from __future__ import annotations

import json

import numpy as np
import pytest

import dsmotion as dm
from dsmotion.errors import (
    ConvergenceError,
    DsmotionError,
    InvalidInputError,
    InvalidParameterError,
    ModelFileError,
)

I2 = np.eye(2)


def seds(**over):
    p = dict(
        priors=[0.5, 0.5],
        means=[[0.0, 0.0], [1.0, 1.0]],
        covariances=[I2, 2 * I2],
        a=[-I2, [[-1.0, 2.0], [-2.0, -1.0]]],
        goal=[0.0, 0.0],
    )
    p.update(over)
    return dm.SEDSModel(**p)


def test_error_hierarchy():
    for cls in (InvalidParameterError, InvalidInputError, ModelFileError):
        assert issubclass(cls, ValueError) and issubclass(cls, DsmotionError)
    assert issubclass(ConvergenceError, RuntimeError)


@pytest.mark.parametrize(
    "over, name, reason",
    [
        (dict(a=[-I2, [[0.1, 0.0], [0.0, -1.0]]]), "a[1]", "not negative definite"),
        (dict(a=[-I2, np.zeros((2, 2))]), "a[1]", "not negative definite"),
        (dict(priors=[0.5, -0.5]), "priors", "positive"),
        (dict(priors=[0.5, np.nan]), "priors", "finite"),
        (dict(priors=[]), "priors", "empty"),
        (dict(covariances=[I2, [[1.0, 2.0], [2.0, 1.0]]]), "covariances[1]", "positive definite"),
        (dict(covariances=[I2, [[1.0, 0.5], [0.0, 1.0]]]), "covariances[1]", "symmetric"),
        (dict(covariances=[I2, np.full((2, 2), np.inf)]), "covariances[1]", "finite"),
        (dict(means=[[0.0, 0.0]]), "means", "expected 2"),
        (dict(goal=[0.0, np.nan]), "goal", "finite"),
        (dict(goal=[0.0, 0.0, 0.0]), "goal", "length 3"),
        (dict(a=np.ones((2, 2))), "a", "dimension"),
        (dict(means=np.ones((2, 2, 2))), "means", "dimension"),
        (dict(priors=["a", "b"]), "priors", "dtype"),
        (dict(priors=[1 + 1j, 1.0]), "priors", "dtype"),
    ],
)
def test_seds_rejects(over, name, reason):
    with pytest.raises(InvalidParameterError) as e:
        seds(**over)
    assert f"`{name}`" in str(e.value) and reason in str(e.value), str(e.value)


def test_linear_and_gmr_reject():
    with pytest.raises(InvalidParameterError, match="`a`.*not negative definite"):
        dm.LinearDS(np.eye(2), [0, 0])
    with pytest.raises(InvalidParameterError, match="`goal`.*empty"):
        dm.LinearDS(np.zeros((0, 0)), [])
    with pytest.raises(InvalidParameterError, match=r"`offsets\[0\]`.*expected 2"):
        dm.GMRModel([1.0], [[0.0, 0.0]], [I2], [-I2], [[0.0, 0.0, 0.0]])


@pytest.mark.parametrize(
    "args, name, reason",
    [
        (([0.0, 0.0], [1.0, 0.0], dm.INVERTIBILITY_BOUND), "rho", "invertibility bound"),
        (([0.0, 0.0], [1.0, 0.0], 2.0), "rho", "invertibility bound"),
        (([0.0, 0.0], [1.0, 0.0], 0.0), "rho", "positive"),
        (([0.0, 0.0], [1.0, 0.0], -0.5), "rho", "positive"),
        (([0.0, 0.0], [1.0, 0.0], float("nan")), "rho", "finite"),
        (([0.0, np.inf], [1.0, 0.0], 0.5), "center", "finite"),
        (([0.0, 0.0], [1.0], 0.5), "vector", "length"),
    ],
)
def test_local_translation_rejects(args, name, reason):
    with pytest.raises(InvalidParameterError) as e:
        dm.LocalTranslation(*args)
    assert f"`{name}`" in str(e.value) and reason in str(e.value), str(e.value)
    with pytest.raises(InvalidParameterError, match="`rho`.*real number"):
        dm.LocalTranslation([0.0, 0.0], [1.0, 0.0], True)


def test_chain_and_diffeo_reject():
    with pytest.raises(InvalidParameterError, match="`translation 1`.*invertibility bound"):
        dm.TranslationChain([[0, 0], [1, 1]], [[0.1, 0], [3.0, 0]], [1.0, 1.0])
    with pytest.raises(InvalidParameterError, match="`vectors`"):
        dm.TranslationChain([[0, 0], [1, 1]], [[0.1, 0]], [1.0, 1.0])
    with pytest.raises(InvalidParameterError, match="`dim`.*empty chain"):
        dm.TranslationChain(np.zeros((0, 2)), np.zeros((0, 2)), [])
    chain = dm.TranslationChain([[0, 0]], [[0.1, 0]], [1.0])
    with pytest.raises(InvalidParameterError, match="`scaling`.*singular"):
        dm.DiffeomorphicDS(chain, [0, 0], scaling=[[1.0, 2.0], [2.0, 4.0]])
    with pytest.raises(InvalidParameterError, match="`base`.*not stable"):
        dm.DiffeomorphicDS(chain, [0, 0], base=-np.eye(2))
    with pytest.raises(InvalidParameterError, match="`chain`.*TranslationChain"):
        dm.DiffeomorphicDS("not a chain", [0, 0])
    with pytest.raises(InvalidParameterError, match="`goal`.*chain acts on dimension 2"):
        dm.DiffeomorphicDS(chain, [0, 0, 0])


def gp(**over):
    p = dict(
        inputs=[[0.0, 0.0], [1.0, 0.0]],
        outputs=[[0.1], [0.2]],
        length_scales=[1.0, 1.0],
        signal_variance=1.0,
        noise_variance=1e-3,
    )
    p.update(over)
    return dm.GaussianProcess(**p)


@pytest.mark.parametrize(
    "over, name",
    [
        (dict(length_scales=[1.0, 0.0]), "length_scales"),
        (dict(length_scales=[1.0]), "length_scales"),
        (dict(signal_variance=0.0), "signal_variance"),
        (dict(noise_variance=-1e-3), "noise_variance"),
        (dict(noise_variance=np.inf), "noise_variance"),
        (dict(inputs=[[0.0, 0.0], [0.0, 0.0]], noise_variance=0.0), "noise_variance"),
        (dict(outputs=[[0.1]]), "outputs"),
        (dict(inputs=np.zeros((0, 2)), outputs=np.zeros((0, 1))), "inputs"),
        (dict(inputs=[[0.0, np.nan], [1.0, 0.0]]), "inputs"),
    ],
)
def test_gp_rejects(over, name):
    with pytest.raises(InvalidParameterError) as e:
        gp(**over)
    assert f"`{name}`" in str(e.value), str(e.value)


def test_lmds_and_speed_reject():
    base = dm.LinearDS(-np.eye(2), [0, 0])
    g2 = gp(outputs=[[0.1, 0.0], [0.2, 0.0]])
    with pytest.raises(InvalidParameterError, match="`kind`"):
        dm.LMDSModel(base, g2, "quaternion")
    with pytest.raises(InvalidParameterError, match="`base`.*dimension 2.*needs 3"):
        dm.LMDSModel(base, g2, "axis_angle")
    with pytest.raises(InvalidParameterError, match="`gp`.*3 outputs"):
        dm.LMDSModel(base, gp(outputs=[[0.1, 0, 0], [0.2, 0, 0]]), "angle")
    with pytest.raises(InvalidParameterError, match="`kappa_min`"):
        dm.LMDSModel(base, g2, "angle", kappa_min=-1.0)
    with pytest.raises(InvalidParameterError, match="`goal_radius`"):
        dm.LMDSModel(base, g2, "angle", goal_radius=-1.0)
    with pytest.raises(InvalidParameterError, match="`base`.*DynamicalSystem"):
        dm.LMDSModel(object(), g2, "angle")
    with pytest.raises(InvalidParameterError, match="`gp`.*GaussianProcess"):
        dm.LMDSModel(base, [1, 2], "angle")
    with pytest.raises(InvalidParameterError, match="`speed`.*positive"):
        dm.SpeedModulatedDS(base, -1.0)
    with pytest.raises(InvalidParameterError, match="`floor`"):
        dm.SpeedModulatedDS(base, 1.0, floor=0.0)
    with pytest.raises(InvalidParameterError, match="`speed`.*dimension"):
        dm.SpeedModulatedDS(base, gp(inputs=[[0.0], [1.0]], length_scales=[1.0]))
    with pytest.raises(InvalidParameterError, match="`speed`.*GMRModel"):
        dm.SpeedModulatedDS(base, base)


@pytest.mark.parametrize(
    "x, reason",
    [
        (np.array([np.nan, 0.0]), "finite"),
        (np.array([0.0, np.inf]), "finite"),
        (np.array([1.0, 2.0, 3.0]), "length 3"),
        (np.zeros((2, 2, 2)), "dimension"),
        (np.array(["a", "b"]), "dtype"),
        (np.array([True, False]), "dtype"),
        ([1.0, "x"], "dtype"),
    ],
)
def test_bad_query_points(x, reason):
    m = seds()
    with pytest.raises(InvalidInputError) as e:
        m.velocity(x) if np.ndim(x) <= 1 else m(x)
    assert "`x`" in str(e.value) and reason in str(e.value), str(e.value)


def test_bad_batches_and_out_arrays():
    m = seds()
    with pytest.raises(InvalidInputError, match="`xs`.*empty"):
        m.velocity_batch(np.zeros((0, 2)))
    with pytest.raises(InvalidInputError, match=r"`xs`.*\(n, 2\)"):
        m.velocity_batch(np.zeros((4, 3)))
    X = np.zeros((5, 2))
    X[3, 1] = np.nan
    with pytest.raises(InvalidInputError, match=r"`x\[3\]`.*finite"):
        m.velocity_batch(X)
    with pytest.raises(InvalidInputError, match="`out`"):
        m.velocity_into(np.zeros(2), np.zeros(3))
    with pytest.raises(InvalidInputError, match="`out`"):
        m.velocity_into(np.zeros(2), np.zeros(2, dtype=np.float32))
    ro = np.zeros(2)
    ro.flags.writeable = False
    with pytest.raises(InvalidInputError, match="`out`.*writable"):
        m.velocity_into(np.zeros(2), ro)
    # ints and lists are accepted and converted exactly
    assert np.array_equal(m.velocity([1, 2]), m.velocity(np.array([1.0, 2.0])))
    assert np.array_equal(m.velocity_batch([[1, 2]]), m.velocity_batch(np.array([[1.0, 2.0]])))
    # non-contiguous input works
    big = np.arange(12.0).reshape(3, 4)
    assert np.array_equal(
        m.velocity_batch(big[:, ::2]), m.velocity_batch(np.ascontiguousarray(big[:, ::2]))
    )


def test_overflow_is_an_error_not_a_nan():
    m = dm.LinearDS(-np.eye(2) * 1e10, [0, 0])
    with pytest.raises(InvalidInputError, match="overflows"):
        m.velocity(np.array([1e300, 1e300]))


def test_bad_model_files(tmp_path):
    good = seds()
    text = good.to_json()
    cases = {
        "empty.json": "",
        "truncated.json": text[: len(text) // 2],
        "garbage.json": "{not json",
        "list.json": "[1, 2]",
        "wrongformat.json": text.replace("dsmotion-model", "something-else"),
        "future.json": text.replace('"schema_version": 1', '"schema_version": 7'),
        "unknowntype.json": text.replace('"type": "seds"', '"type": "sedz"'),
    }
    doc = json.loads(text)
    doc["model"]["a"][0] = [[1.0, 0.0], [0.0, 1.0]]
    cases["unstable.json"] = json.dumps(doc)
    doc = json.loads(text)
    doc["model"]["covariances"][1] = [[1.0, 3.0], [3.0, 1.0]]
    cases["notspd.json"] = json.dumps(doc)
    messages = {}
    for name, content in cases.items():
        p = tmp_path / name
        p.write_text(content)
        with pytest.raises(ModelFileError) as e:
            dm.load_model(p)
        assert name in str(e.value)
        messages[name] = str(e.value)
    assert "truncated" in messages["truncated.json"]
    assert "schema_version 7" in messages["future.json"]
    assert "a[0]" in messages["unstable.json"] and "negative definite" in messages["unstable.json"]
    assert "covariances[1]" in messages["notspd.json"]
    with pytest.raises(ModelFileError, match="cannot read"):
        dm.load_model(tmp_path / "missing.json")
    with pytest.raises(ModelFileError, match="does not exist"):
        good.save(tmp_path / "no" / "such" / "dir.json")
    with pytest.raises(InvalidParameterError, match="`metadata`"):
        good.save(tmp_path / "m.json", metadata={"x": object()})
    assert not (tmp_path / "m.json").exists()
    with pytest.raises(ModelFileError):
        dm.model_from_json("nonsense")


def test_failed_save_keeps_the_previous_file(tmp_path):
    p = tmp_path / "m.json"
    seds().save(p)
    before = p.read_text()
    with pytest.raises(InvalidParameterError):
        seds().save(p, metadata={"bad": {1, 2}})
    assert p.read_text() == before


def test_base_class_is_not_constructible():
    with pytest.raises(TypeError):
        dm.DynamicalSystem()


# ----------------------------------------------------------------------------- speed limit
def test_speed_limit_rejects_bad_parameters():
    for v, reason in [
        (0.0, "smallest normal"),
        (-1.0, "smallest normal"),
        (np.nan, "finite"),
        (np.inf, "finite"),
        (5e-324, "smallest normal"),
    ]:
        with pytest.raises(InvalidParameterError, match="`max_speed`") as e:
            dm.SpeedLimitedDS(seds(), v)
        assert reason in str(e.value)
    for v in ("fast", True, [1.0]):
        with pytest.raises(InvalidParameterError, match="`max_speed`"):
            dm.SpeedLimitedDS(seds(), v)
    with pytest.raises(InvalidParameterError, match="`base`"):
        dm.SpeedLimitedDS(object(), 1.0)
    gmr_1d = dm.GMRModel([1.0], [[0.0, 0.0]], [I2], [[[1.0, 0.0]]], [[0.0]])  # R^2 -> R^1
    with pytest.raises(InvalidParameterError, match="`base`.*not a vector field"):
        dm.SpeedLimitedDS(gmr_1d, 1.0)


def test_speed_limited_model_files(tmp_path):
    m = dm.SpeedLimitedDS(seds(), 0.5)
    p = tmp_path / "m.json"
    m.save(p)
    back = dm.load_model(p)
    assert type(back) is dm.SpeedLimitedDS and back.max_speed == 0.5
    assert type(back.base) is dm.SEDSModel
    doc = json.loads(p.read_text())
    assert doc["model"]["type"] == "speed_limited"
    assert set(doc["model"]) == {"type", "base", "max_speed"}
    bad = {
        "zero": dict(doc["model"], max_speed=0.0),
        "negative": dict(doc["model"], max_speed=-2.0),
        "missing": {k: v for k, v in doc["model"].items() if k != "max_speed"},
        "extra": dict(doc["model"], floor=1.0),
        "unstable_base": dict(
            doc["model"], base=dict(doc["model"]["base"], a=[I2.tolist(), I2.tolist()])
        ),
    }
    for name, model in bad.items():
        q = tmp_path / f"{name}.json"
        q.write_text(json.dumps(dict(doc, model=model)))
        with pytest.raises(ModelFileError) as e:
            dm.load_model(q)
        assert name in str(e.value)
    q = tmp_path / "huge.json"
    q.write_text(p.read_text().replace('"max_speed": 0.5', '"max_speed": 1e400'))
    with pytest.raises(ModelFileError):
        dm.load_model(q)


# ----------------------------------------------------------------------------- F2: aliasing
def test_velocity_into_refuses_an_out_that_shares_memory_with_x():
    # velocity_into(x, x) raised pyo3_runtime.PanicException: AlreadyBorrowed
    for m in (seds(), dm.SpeedLimitedDS(seds(), 0.5), dm.LinearDS(-I2, [0.0, 0.0])):
        x = np.array([1.0, 2.0])
        with pytest.raises(InvalidInputError, match="`out`.*shares memory with `x`"):
            m.velocity_into(x, x)
        assert np.array_equal(x, [1.0, 2.0])  # untouched
        buf = np.array([1.0, 2.0, 3.0])
        with pytest.raises(InvalidInputError, match="`out`.*shares memory"):
            m.velocity_into(buf[:2], buf[1:])  # overlapping views
        with pytest.raises(InvalidInputError, match="`out`.*shares memory"):
            m.velocity_into(buf[::2], buf[1:])  # a strided x overlapping out
        assert np.array_equal(buf, [1.0, 2.0, 3.0])
        # disjoint views of one buffer are fine
        buf = np.array([1.0, 2.0, 0.0, 0.0])
        m.velocity_into(buf[:2], buf[2:])
        assert np.array_equal(buf[2:], m.velocity([1.0, 2.0]))
        # a list or an int array as x is copied first, so any out works
        out = np.zeros(2)
        m.velocity_into([1, 2], out)
        assert np.array_equal(out, m.velocity([1.0, 2.0]))


def test_no_binding_panics_on_a_borrowed_array():
    # every array argument is borrowed with try_readonly: a typed error, never a panic
    m = seds()
    x = np.array([1.0, 2.0])
    with pytest.raises(InvalidInputError, match="`out`.*not writable"):
        ro = x.copy()
        ro.flags.writeable = False
        m.velocity_into(x, ro)


# ----------------------------------------------------------------------------- untyped arguments
@pytest.mark.parametrize(
    "call, name",
    [
        (lambda: dm.TranslationChain([[0.0, 0.0]], [[0.1, 0.0]], [1.0], dim=-1), "dim"),
        (lambda: dm.TranslationChain([[0.0, 0.0]], [[0.1, 0.0]], [1.0], dim=2.5), "dim"),
        (lambda: dm.TranslationChain([[0.0, 0.0]], [[0.1, 0.0]], [1.0], dim=True), "dim"),
        (lambda: dm.TranslationChain(np.zeros((0, 2)), np.zeros((0, 2)), [], dim=0), "dim"),
        (lambda: dm.TranslationChain(np.zeros((0, 2)), np.zeros((0, 2)), [], dim=10**15), "dim"),
        (lambda: dm.TranslationChain(np.zeros((0, 2)), np.zeros((0, 2)), [], dim=10**30), "dim"),
        (lambda: dm.LMDSModel(seds(), _gp(), "angle", goal_radius="a"), "goal_radius"),
        (lambda: dm.LMDSModel(seds(), _gp(), "angle", blend_width=[1]), "blend_width"),
        (lambda: dm.LMDSModel(seds(), _gp(), "angle", kappa_min="x"), "kappa_min"),
        (lambda: dm.LMDSModel(seds(), _gp(), "angle", kappa_max="x"), "kappa_max"),
        (lambda: dm.LMDSModel(seds(), _gp(), 3), "kind"),
        (lambda: dm.SpeedModulatedDS(seds(), 1.0, floor="x"), "floor"),
        (lambda: dm.SpeedModulatedDS(seds(), 1.0, epsilon=True), "epsilon"),
        (lambda: dm.SpeedModulatedDS(seds(), 1.0, brake_radius="r"), "brake_radius"),
        (lambda: dm.logistic_start("a"), "t"),
        (lambda: dm.logistic_start(0.0, k="k"), "k"),
    ],
)
def test_bad_argument_types_are_invalid_parameter_errors(call, name):
    # dim=-1 gave OverflowError; float keywords gave a bare TypeError
    with pytest.raises(InvalidParameterError, match=f"`{name}`"):
        call()


@pytest.mark.parametrize(
    "call, name",
    [
        (lambda: seds()._time_velocity_ns(np.zeros((1, 2)), calls=-1), "calls"),
        (lambda: dm.load_model("m.json", with_metadata=1), "with_metadata"),
        (lambda: dm.load_model(3), "path"),
        (lambda: seds().save(3), "path"),
        (lambda: dm.model_from_json(3), "text"),
    ],
)
def test_bad_call_argument_types_are_invalid_input_errors(call, name):
    with pytest.raises(InvalidInputError, match=f"`{name}`"):
        call()


def _gp():
    return dm.GaussianProcess([[0.5, 0.5]], [[0.1]], [1.0, 1.0], 1.0, 1e-3)


def test_integer_like_arguments_still_work():
    c = dm.TranslationChain(np.zeros((0, 2)), np.zeros((0, 2)), [], dim=np.int64(2))
    assert c.dim == 2
    assert seds()._time_velocity_ns(np.zeros((1, 2)), calls=np.int32(10)) > 0
    assert dm.logistic_start(0.5, m=2, k=np.float32(3.0)) == pytest.approx(1.0)
    m = dm.LMDSModel(seds(), _gp(), "angle", goal_radius=0, blend_width=np.float64(0.1))
    assert m.dim == 2
