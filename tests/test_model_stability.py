"""The independent stability oracle (dsmotion.reference.stability) and the core's load checks.

The oracle must flag every hand-made unstable model file, pass the models the learners
produce, and agree with the core: whatever the core constructs or loads passes the oracle
(issue 11, F1, F6, F8 and the size cap).
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import dsmotion as dm
from dsmotion.data import load_lasa
from dsmotion.errors import InvalidParameterError, ModelFileError
from dsmotion.reference.stability import INVERTIBILITY_BOUND, stability_violations


def doc(model: dict) -> dict:
    return {"format": "dsmotion-model", "schema_version": 1, "model": model, "metadata": None}


def linear(a, goal=(0.0, 0.0)) -> dict:
    return {"type": "linear", "a": [list(map(float, r)) for r in a], "goal": list(goal)}


def seds(a_list, goal=(0.0, 0.0)) -> dict:
    k = len(a_list)
    d = len(goal)
    return {
        "type": "seds",
        "priors": [1.0] * k,
        "means": [[float(i)] * d for i in range(k)],
        "covariances": [np.eye(d).tolist()] * k,
        "a": [np.asarray(a, float).tolist() for a in a_list],
        "goal": list(goal),
    }


def chain(centers, vectors, rhos) -> dict:
    return {"centers": centers, "vectors": vectors, "rhos": rhos}


def diffeo(ch=None, goal=(0.0, 0.0), scaling=None, base=None) -> dict:
    m = {"type": "diffeomorphic", "chain": ch or chain([], [], []), "goal": list(goal)}
    if scaling is not None:
        m["scaling"] = scaling
    if base is not None:
        m["base"] = base
    return m


def gp(d=2, m=1) -> dict:
    return {
        "inputs": [[0.5] * d, [1.0] * d],
        "outputs": [[0.1] * m, [0.2] * m],
        "length_scales": [1.0] * d,
        "signal_variance": 1.0,
        "noise_variance": 1e-4,
    }


def lmds(base, goal=(0.0, 0.0), **kw) -> dict:
    return {"type": "lmds", "base": base, "gp": gp(2, 1), "kind": "angle", "goal": list(goal), **kw}


def speed_mod(base, goal=(0.0, 0.0), **kw) -> dict:
    return {
        "type": "speed_modulated",
        "base": base,
        "speed": {"type": "constant", "value": 1.0},
        "goal": list(goal),
        **kw,
    }


STABLE = linear([[-1.0, 2.0], [-2.0, -1.0]])


# ---------------------------------------------------------------------------------------------
# 1. The oracle flags hand-made unstable files, naming the parameter
# ---------------------------------------------------------------------------------------------
UNSTABLE = {
    "linear positive": (linear([[1e308]], goal=[0.0]), "a:"),
    "linear overflowing sym part": (linear([[1.0, 1e308], [1e308, -1e308]]), "a:"),
    "linear zero": (linear([[0.0, 0.0], [0.0, 0.0]]), "a:"),
    "linear skew only": (linear([[0.0, 1.0], [-1.0, 0.0]]), "a:"),
    "linear marginal": (linear([[-1.0, 0.0], [0.0, 0.0]]), "a:"),
    "linear nan": (linear([[float("nan"), 0.0], [0.0, -1.0]]), "a:"),
    "seds one bad component": (seds([-np.eye(2), [[1e308, 0], [0, 1e308]]]), "a[1]"),
    "seds tiny positive": (seds([np.diag([-1.0, 1e-300])]), "a[0]"),
    "seds covariance indefinite": (
        {**seds([-np.eye(2)]), "covariances": [[[1.0, 0.0], [0.0, -1.0]]]},
        "covariances[0]",
    ),
    "seds prior negative": ({**seds([-np.eye(2)]), "priors": [-1.0]}, "priors"),
    "diffeo base unstable": (diffeo(base=[[-1e308, 0.0], [0.0, -1e308]]), "base"),
    "diffeo base indefinite": (diffeo(base=[[1.0, 0.0], [0.0, -1.0]]), "base"),
    "diffeo bound": (diffeo(chain([[3.0, 0.0]], [[1.2, 0.0]], [1.0])), "translation 0"),
    "diffeo bound underflowing norm": (
        diffeo(chain([[3.0, 0.0]], [[1e-200, 1e-200]], [1e200])),
        "translation 0",
    ),
    "diffeo rho zero": (diffeo(chain([[3.0, 0.0]], [[0.1, 0.0]], [0.0])), "translation 0"),
    "diffeo phi0": (diffeo(chain([[0.5, 0.0]], [[0.5, 0.0]], [1.0])), "Φ(0)"),
    "diffeo phi0 small": (diffeo(chain([[3.0, 0.0]], [[0.3, 0.0]], [1.0])), "Φ(0)"),
    "diffeo singular scaling": (diffeo(scaling=[[1.0, 2.0], [2.0, 4.0]]), "scaling"),
    "lmds goal": (lmds(STABLE, goal=[1.0, 0.0]), "goal"),
    "lmds unstable base": (lmds(linear([[1.0, 0.0], [0.0, -1.0]])), "base.a"),
    "lmds kappa_min": (lmds(STABLE, kappa_min=-1.0), "kappa_min"),
    "lmds wrong kind": ({**lmds(STABLE), "kind": "axis_angle"}, "kind"),
    "speed goal": (speed_mod(STABLE, goal=[0.0, 1e-3]), "goal"),
    "speed floor": (speed_mod(STABLE, floor=0.0), "floor"),
    "speed floor subnormal": (speed_mod(STABLE, floor=5e-324), "floor"),
    "speed epsilon": (speed_mod(STABLE, epsilon=-1.0), "epsilon"),
    "speed constant": (
        {**speed_mod(STABLE), "speed": {"type": "constant", "value": 0.0}},
        "speed.value",
    ),
    "speed nested unstable": (
        speed_mod(lmds(diffeo(base=[[-1.0, 0], [0, 1.0]]))),
        "base.base.base",
    ),
    "limited max_speed": ({"type": "speed_limited", "base": STABLE, "max_speed": 0.0}, "max_speed"),
    "limited unstable base": (
        {"type": "speed_limited", "base": linear([[1.0, 0], [0, 1.0]]), "max_speed": 1.0},
        "base.a",
    ),
    "lmds gmr base": (
        lmds(
            {
                "type": "gmr",
                "priors": [1.0],
                "means": [[0.0, 0.0]],
                "covariances": [np.eye(2).tolist()],
                "slopes": [(-np.eye(2)).tolist()],
                "offsets": [[0.0, 0.0]],
            }
        ),
        "base: has no goal",
    ),
    "speed gmr base": (
        speed_mod(
            {
                "type": "speed_limited",
                "max_speed": 1.0,
                "base": {
                    "type": "gmr",
                    "priors": [1.0],
                    "means": [[0.0, 0.0]],
                    "covariances": [np.eye(2).tolist()],
                    "slopes": [(-np.eye(2)).tolist()],
                    "offsets": [[0.0, 0.0]],
                },
            }
        ),
        "base: has no goal",
    ),
    "unknown type": ({"type": "spline"}, "malformed"),
    "missing field": ({"type": "linear", "goal": [0.0]}, "malformed"),
}


@pytest.mark.parametrize("case", sorted(UNSTABLE))
def test_oracle_flags_unstable_files(case):
    model, needle = UNSTABLE[case]
    v = stability_violations(doc(model))
    assert v, case
    assert any(needle in line for line in v), (case, v)


STABLE_DOCS = {
    "linear": STABLE,
    "linear huge": linear([[-1e308, 0.0], [0.0, -1e308]]),
    "linear tiny": linear([[-1e-300, 0.0], [0.0, -1e-300]]),
    "linear skew dominated": linear([[-1.0, 1e13], [-1e13, -1.0]]),
    "seds": seds([-np.eye(2), [[-1.0, 5.0], [-5.0, -1.0]]]),
    "gmr (no claim)": {
        "type": "gmr",
        "priors": [1.0],
        "means": [[0.0, 0.0]],
        "covariances": [np.eye(2).tolist()],
        "slopes": [[[1.0, 0.0], [0.0, 1.0]]],
        "offsets": [[1.0, 0.0]],
    },
    "diffeo empty": diffeo(),
    "diffeo far translation": diffeo(chain([[6.5, 0.0]], [[1.0, 0.0]], [1.0])),
    "diffeo corrected": diffeo(
        chain(
            [[0.5, 0.0], [0.5 * np.exp(-0.25), 0.0]],
            [[0.5, 0.0], [-0.5 * np.exp(-0.25), 0.0]],
            [1.0, 1.0],
        )
    ),
    "diffeo at the bound": diffeo(
        chain([[40.0, 0.0]], [[INVERTIBILITY_BOUND * 0.999, 0.0]], [1.0]),
        base=[[2.0, 1.0], [-1.0, 2.0]],
        scaling=[[1e-200, 0], [0, 1e-200]],
    ),
    "lmds": lmds(STABLE, goal_radius=0.1, blend_width=0.2),
    "speed": speed_mod(lmds(diffeo()), brake_radius=0.1),
    "limited": {"type": "speed_limited", "base": speed_mod(STABLE), "max_speed": 0.5},
}


@pytest.mark.parametrize("case", sorted(STABLE_DOCS))
def test_oracle_passes_stable_files(case):
    assert stability_violations(doc(STABLE_DOCS[case])) == []
    # a bare model tree is accepted too
    assert stability_violations(STABLE_DOCS[case]) == []


def test_oracle_never_raises_on_garbage():
    for junk in [
        {},
        {"model": None},
        {"model": {"type": "linear", "a": "x", "goal": [0]}},
        {"model": {"type": "seds", "priors": [True]}},
        {"model": {"type": "lmds", "base": {"type": "linear"}}},
        {"model": {"type": "speed_limited", "base": STABLE, "max_speed": "1"}},
        {"model": {"type": "linear", "a": [[1e400]], "goal": [0]}},
    ]:
        v = stability_violations(junk)
        assert v and all(isinstance(s, str) for s in v), junk


# ---------------------------------------------------------------------------------------------
# 2. The learners' real models pass the oracle
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def angle():
    return load_lasa("Angle")


@pytest.mark.parametrize("method", ["linear", "seds", "diffeo", "diffeo_learned", "lmds_linear"])
def test_fitted_models_pass_the_oracle(angle, method):
    from dsmotion.learners.diffeo import Diffeomorphic
    from dsmotion.learners.linear import LinearBaseline
    from dsmotion.learners.lmds import LMDS
    from dsmotion.learners.seds import SEDS

    learner = {
        "linear": lambda: LinearBaseline(),
        "seds": lambda: SEDS(),
        "diffeo": lambda: Diffeomorphic(),
        "diffeo_learned": lambda: Diffeomorphic(speed="learned"),
        "lmds_linear": lambda: LMDS(base="linear"),
    }[method]()
    model = learner.fit(angle)
    d = json.loads(model.to_json())
    assert stability_violations(d) == [], method
    # and the file loads back
    dm.model_from_json(json.dumps(d))


def test_oracle_module_does_not_import_the_core():
    import ast
    import pathlib

    import dsmotion.reference.stability as mod

    tree = ast.parse(pathlib.Path(mod.__file__).read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            names.add(node.module or "")
    assert names <= {"__future__", "math", "numpy"}, names


def test_nested_paths_name_the_parameter():
    bad = copy.deepcopy(speed_mod(lmds(seds([-np.eye(2), np.eye(2)]))))
    v = stability_violations(doc(bad))
    assert any(s.startswith("base.base.a[1]") for s in v), v


# ---------------------------------------------------------------------------------------------
# 3. Issue 11 regressions: each finding reproduced exactly, from the constructors and the loader
# ---------------------------------------------------------------------------------------------
def load_text(tmp_path, text: str, name: str = "m.json"):
    """Load ``text`` both ways: from a string and from a file."""
    errors = []
    for how in ("string", "file"):
        try:
            if how == "string":
                dm.model_from_json(text)
            else:
                path = tmp_path / name
                path.write_text(text)
                dm.load_model(path)
        except ModelFileError as exc:
            errors.append(str(exc))
    return errors


def test_f1_linear_overflowing_entries_are_rejected():
    with pytest.raises(InvalidParameterError, match="`a`.*not negative definite"):
        dm.LinearDS([[1e308]], [0.0])
    with pytest.raises(InvalidParameterError, match="`a`.*not negative definite"):
        dm.LinearDS([[1.0, 1e308], [1e308, -1e308]], [0.0, 0.0])


def test_f1_linear_file_with_overflowing_entries_is_rejected(tmp_path):
    text = json.dumps(doc(linear([[1.0, 1e308], [1e308, -1e308]])))
    errors = load_text(tmp_path, text)
    assert len(errors) == 2 and all("`a`" in e and "negative definite" in e for e in errors), errors


def test_f1_seds_overflowing_component_is_rejected(tmp_path):
    spec = seds([[[1e308, 0.0], [0.0, 1e308]]])
    params = {k: v for k, v in spec.items() if k != "type"}
    with pytest.raises(InvalidParameterError, match=r"`a\[0\]`.*not negative definite"):
        dm.SEDSModel(**params)
    errors = load_text(tmp_path, json.dumps(doc(spec)))
    assert len(errors) == 2 and all("a[0]" in e for e in errors), errors


def test_f1_diffeo_overflowing_base_is_rejected(tmp_path):
    chain = dm.TranslationChain(np.zeros((0, 2)), np.zeros((0, 2)), [], dim=2)
    with pytest.raises(InvalidParameterError, match="`base`.*not positive definite"):
        dm.DiffeomorphicDS(chain, [0.0, 0.0], base=-1e308 * np.eye(2))
    errors = load_text(tmp_path, json.dumps(doc(diffeo(base=(-1e308 * np.eye(2)).tolist()))))
    assert len(errors) == 2 and all("`base`" in e for e in errors), errors


def test_f1_diffeo_huge_scaling_is_stable_or_typed():
    """S = 1e308·I is well conditioned and the DS is f = −(x − x*): stable.  Far from the goal
    S(x − x*) overflows; that must be a typed error, never a wrong direction or a NaN."""
    chain = dm.TranslationChain(np.zeros((0, 2)), np.zeros((0, 2)), [], dim=2)
    m = dm.DiffeomorphicDS(chain, [0.0, 0.0], scaling=1e308 * np.eye(2))
    assert stability_violations(json.loads(m.to_json())) == []
    for r in [1e-300, 1e-10, 1.0, 1.5, 10.0, 1e100]:
        x = np.array([r, -0.5 * r])
        try:
            v = m.velocity(x)
        except dm.InvalidInputError:
            assert r > 1.0
            continue
        assert np.all(np.isfinite(v)) and float((v / r) @ (x / r)) < 0, (r, v)


def test_f6_diffeo_chain_moving_the_origin_is_rejected(tmp_path):
    tc = dm.TranslationChain([[0.5, 0.0]], [[0.5, 0.0]], [1.0])
    with pytest.raises(InvalidParameterError, match=r"`chain`.*Φ\(0\)"):
        dm.DiffeomorphicDS(tc, [0.0, 0.0])
    bad = diffeo(chain([[0.5, 0.0]], [[0.5, 0.0]], [1.0]))
    errors = load_text(tmp_path, json.dumps(doc(bad)))
    assert len(errors) == 2 and all("Φ(0)" in e for e in errors), errors
    # with the correction translation appended, the same chain is accepted, at the goal
    c = tc.forward(np.zeros(2))
    fixed = dm.TranslationChain(
        [[0.5, 0.0], c], [[0.5, 0.0], -c], [1.0, 0.5 * INVERTIBILITY_BOUND / np.linalg.norm(c)]
    )
    m = dm.DiffeomorphicDS(fixed, [0.0, 0.0])
    assert np.linalg.norm(m.velocity([0.0, 0.0])) < 1e-12  # Φ⁻¹(0) is a Newton solve


def test_f6_goal_of_a_modulated_model_must_be_its_base_goal(tmp_path):
    base = dm.LinearDS(-np.eye(2), [0.0, 0.0])
    gp_ = dm.GaussianProcess(**{k: v for k, v in gp(2, 1).items()})
    with pytest.raises(InvalidParameterError, match="`goal`.*base"):
        dm.LMDSModel(base, gp_, "angle", goal=[1.0, 0.0])
    with pytest.raises(InvalidParameterError, match="`goal`.*base"):
        dm.SpeedModulatedDS(base, 0.5, goal=[0.0, 1e-3])
    for model in (lmds(STABLE, goal=[1.0, 0.0]), speed_mod(STABLE, goal=[0.0, 1e-3])):
        errors = load_text(tmp_path, json.dumps(doc(model)))
        assert len(errors) == 2 and all("`goal`" in e and "base" in e for e in errors), errors
    # rounding-level differences are the same goal (and the base's is kept)
    base2 = dm.LinearDS(-np.eye(2), [2.0, 3.0])
    m = dm.SpeedModulatedDS(base2, 0.5, goal=[2.0 + 4e-16, 3.0])
    assert np.array_equal(m.goal, [2.0, 3.0])


@pytest.mark.parametrize("key", ["type", "schema_version", "format", "a", "metadata"])
def test_f8_duplicate_keys_are_rejected(tmp_path, key):
    good = json.dumps(doc(STABLE), indent=1)
    needle = {
        "type": '"type": "linear"',
        "schema_version": '"schema_version": 1',
        "format": '"format": "dsmotion-model"',
        "a": '"a": ',
        "metadata": '"metadata": null',
    }[key]
    i = good.index(needle)
    if key == "a":
        dup = '"a": [[1.0, 0.0], [0.0, 1.0]], '
    elif key == "type":
        dup = '"type": "seds", '
    elif key == "schema_version":
        dup = '"schema_version": 99, '
    else:
        dup = needle + ", "
    text = good[:i] + dup + good[i:]
    errors = load_text(tmp_path, text)
    assert len(errors) == 2 and all(f'duplicate key "{key}"' in e for e in errors), errors
    assert dm.model_from_json(good) is not None


def test_model_file_size_cap(tmp_path):
    cap = 32 << 20
    big = tmp_path / "big.json"
    good = json.dumps(doc(STABLE))
    big.write_text(good[:-1] + " " * (cap + 1 - len(good)) + "}")
    assert big.stat().st_size == cap + 1
    with pytest.raises(ModelFileError, match=f"{cap + 1} bytes.*cap of {cap} bytes"):
        dm.load_model(big)
    with pytest.raises(ModelFileError, match=f"cap of {cap} bytes"):
        dm.model_from_json(big.read_text())
    # exactly at the cap it loads
    big.write_text(good[:-1] + " " * (cap - len(good)) + "}")
    assert big.stat().st_size == cap
    assert dm.load_model(big).dim == 2


# ---------------------------------------------------------------------------------------------
# 4. Property: every model that constructs passes the oracle (hypothesis, extreme magnitudes)
# ---------------------------------------------------------------------------------------------
_mag = st.integers(-320, 308)


def _matrix(draw, d):
    e = draw(st.lists(_mag, min_size=d * d, max_size=d * d))
    sgn = draw(st.lists(st.sampled_from([-1.0, 1.0, 0.0, -1.0]), min_size=d * d, max_size=d * d))
    m = np.array([s * 10.0 ** min(x, 308) * (1.0 if x < 308 else 1.7976) for s, x in zip(sgn, e)])
    m = m.reshape(d, d)
    if draw(st.booleans()):
        # a stable core (−I scaled) plus the random part at a random relative size
        scale = 10.0 ** draw(st.integers(-300, 300))
        m = -scale * np.eye(d) + m * 10.0 ** draw(st.integers(-20, 0))
    return m


@st.composite
def model_docs(draw):
    d = draw(st.sampled_from([1, 2, 3]))
    kind = draw(st.sampled_from(["linear", "seds", "diffeo_base", "diffeo_scaling"]))
    a = _matrix(draw, d)
    goal = np.zeros(d)
    try:
        if kind == "linear":
            m = dm.LinearDS(a, goal)
        elif kind == "seds":
            m = dm.SEDSModel(
                [1.0, 2.0], [goal, goal + 1], [np.eye(d), np.eye(d)], [a, -np.eye(d)], goal
            )
        else:
            ch = dm.TranslationChain(np.zeros((0, d)), np.zeros((0, d)), [], dim=d)
            m = (
                dm.DiffeomorphicDS(ch, goal, base=-a)
                if kind == "diffeo_base"
                else dm.DiffeomorphicDS(ch, goal, scaling=a)
            )
    except InvalidParameterError:
        return None
    return json.loads(m.to_json())


@settings(max_examples=400, deadline=None)
@given(model_docs())
def test_every_constructed_model_passes_the_oracle(d):
    if d is not None:
        assert stability_violations(d) == [], d
        dm.model_from_json(json.dumps(d))


def test_gp_point_cap_bounds_the_memory_of_a_small_file(tmp_path):
    n = 2049
    g = {
        "inputs": np.linspace(0, 1, 2 * n).reshape(n, 2).tolist(),
        "outputs": [[0.0]] * n,
        "length_scales": [1.0, 1.0],
        "signal_variance": 1.0,
        "noise_variance": 0.1,
    }
    text = json.dumps(doc({**lmds(STABLE), "gp": g}))
    assert len(text) < 200_000
    errors = load_text(tmp_path, text)
    assert len(errors) == 2 and all("`gp.inputs`" in e and "2049 points" in e for e in errors), (
        errors
    )


def test_oracle_chain_with_overflowing_centres_is_checked_not_malformed():
    # a translation centred at 1e308 (its kernel at the origin underflows to 0): Φ(0) = 0
    far = diffeo(chain([[1e308, 0.0], [0.0, 0.0]], [[0.5, 0.0], [0.0, 0.0]], [1.0, 1.0]))
    assert stability_violations(doc(far)) == []
    dm.model_from_json(json.dumps(doc(far)))


def test_speed_modulation_keeps_its_speed_where_the_norm_overflows():
    """Fuzz finding: f_b finite but ‖f_b‖ > f64::MAX gave g = 0 (a false equilibrium)."""
    base = dm.LinearDS(-1e308 * np.eye(2), [0.0, 0.0])
    m = dm.SpeedModulatedDS(base, 0.3)
    g = m.velocity([1.5, 1.2])
    assert np.linalg.norm(g) == pytest.approx(0.3, rel=1e-12) and np.all(g < 0)
    with pytest.raises(InvalidParameterError, match="`floor`"):
        dm.SpeedModulatedDS(base, 0.3, floor=5e-324)


def test_numeric_model_tags_are_rejected(tmp_path):
    """Fuzz finding: a nested ``"type": 0`` was read as variant 0 (``linear``) and loaded."""
    b = {"type": 0, "a": [[-1.0]], "goal": [0.0]}
    for model in (
        {"type": "speed_limited", "base": b, "max_speed": 1.0},
        {**speed_mod(linear([[-1.0]], goal=[0.0]), goal=[0.0]), "speed": {"type": 1, "value": 1.0}},
        {**lmds(STABLE), "kind": 0},
    ):
        errors = load_text(tmp_path, json.dumps(doc(model)))
        assert len(errors) == 2 and all("not a string" in e for e in errors), errors
    ok = {**doc(linear([[-1.0]], goal=[0.0])), "metadata": {"type": 0}}
    assert dm.model_from_json(json.dumps(ok)).dim == 1


def test_modulated_models_need_a_stable_base(tmp_path):
    """Fuzz finding: an LMDS over a general GMR loaded (velocity at its goal 1.5, not 0)."""
    gmr = dm.GMRModel([1.0], [[0.0, 0.0]], [np.eye(2)], [np.eye(2)], [[1.0, 0.0]])
    gp_ = dm.GaussianProcess(**gp(2, 1))
    with pytest.raises(InvalidParameterError, match="`base`.*without a goal"):
        dm.LMDSModel(gmr, gp_, "angle", goal=[0.0, 0.0])
    with pytest.raises(InvalidParameterError, match="`base`.*without a goal"):
        dm.SpeedModulatedDS(dm.SpeedLimitedDS(gmr, 1.0), 0.5, goal=[0.0, 0.0])
    for case in ("lmds gmr base", "speed gmr base"):
        errors = load_text(tmp_path, json.dumps(doc(UNSTABLE[case][0])))
        assert len(errors) == 2 and all("`base`" in e and "without a goal" in e for e in errors)
