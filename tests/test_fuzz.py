"""Mutation fuzzing in the normal test run (issue 11): a few thousand cases of
:mod:`dsmotion._fuzz` over model files of every type and the CSV / NPZ loaders.

Each case must be rejected with a :mod:`dsmotion.errors` class or load into something the oracle
accepts (a stable model, valid demonstrations). A failure lists the cases; rerun one with
``python scripts/fuzz.py --replay SEED:INDEX``. ``scripts/fuzz.py`` runs millions.
"""

from __future__ import annotations

import io
import json
import pickle
import time

import numpy as np
import pytest

import dsmotion as dm
from dsmotion import _fuzz
from dsmotion.errors import InvalidInputError, InvalidParameterError, ModelFileError
from dsmotion.reference.stability import stability_violations

SEED = 11
N_MODEL = 6000
N_LOADER = 1000


@pytest.fixture(scope="module")
def fuzzer():
    f = _fuzz.Fuzzer(SEED, fitted=True, weights=(1.0, 0.0, 0.0))
    yield f
    f.close()


def _run(fuzzer, indices):
    findings = []
    cats: dict[str, int] = {}
    kinds: set[str] = set()
    for i in indices:
        case = fuzzer.make_case(i)
        out = fuzzer.run_case(case)
        cats[out.category] = cats.get(out.category, 0) + 1
        kinds.add(case.kind)
        if out.seconds > 5.0:
            out = _fuzz.Outcome("hang", f"{out.seconds:.1f} s ({out.category}: {out.detail})")
        if out.is_finding:
            findings.append(
                f"{fuzzer.seed}:{i} {case.kind} {out.category}: {out.detail[:300]} "
                f"<- {case.mutations}"
            )
    return findings, cats, kinds


def test_model_files_of_every_type(fuzzer):
    t0 = time.perf_counter()
    findings, cats, kinds = _run(fuzzer, range(N_MODEL))
    assert not findings, f"{len(findings)} findings:\n" + "\n".join(findings[:30])
    assert (
        kinds
        == set(fuzzer.model_types)
        >= {"linear", "gmr", "seds", "diffeomorphic", "lmds", "speed_modulated", "speed_limited"}
    )
    # the mutations reach both sides of the parser: plenty rejected, plenty accepted
    assert cats.get("rejected", 0) > N_MODEL // 4 and cats.get("accepted", 0) > N_MODEL // 20
    assert time.perf_counter() - t0 < 60


def test_c2_a_tiny_scaling_is_judged_at_the_models_own_length():
    """C2 (fuzz run of 2026-12-16): ``scaling = 1e-290·I`` stretches the model's lengths by 1e290,
    so its equilibrium offset S⁻¹Φ(0) ≈ 1.9e192 is at rounding level of that length; the oracle
    probes at the model's own scale and accepts it, while the same offset in a model of unit
    length is still a finding (test_the_oracle_catches_an_offset_equilibrium). Past a length of
    1e300 (``scaling = 1e-300·I`` here) the field cannot be resolved at all, and the core refuses."""
    ch = dm.TranslationChain([[50.0, 0.0]], [[1.0, 0.0]], [0.3])
    m = dm.DiffeomorphicDS(ch, [0.0, 0.0], scaling=1e-290 * np.eye(2))
    np.testing.assert_allclose(m.velocity([0.0, 0.0]), m.velocity([1.0, 0.0]))  # unresolved at 1
    doc = json.loads(m.to_json())
    assert _fuzz.model_length(doc["model"]) == pytest.approx(1e290 * (50 + 1 / 0.3))
    assert _fuzz.model_problems(m, m.to_json().encode()) == []
    assert stability_violations(doc) == []
    # judged at absolute radii (the old probe), the same model looked unstable
    assert _fuzz.dynamic_problems(m, "lyapunov", 1, 6, True, 1.0)
    with pytest.raises(InvalidParameterError, match="scaling.*length"):
        dm.DiffeomorphicDS(ch, [0.0, 0.0], scaling=1e-300 * np.eye(2))
    doc["model"]["scaling"] = (1e-300 * np.eye(2)).tolist()
    with pytest.raises(ModelFileError, match="length"):
        dm.model_from_json(json.dumps(doc))
    assert any("length" in v for v in stability_violations(doc))


def test_subnormal_speed_limit_is_rejected():
    """C4: a subnormal ``max_speed`` lost the direction of f (velocity ±5e-324 pointing out)."""
    base = dm.LinearDS([[-1.954, 1000.0], [-1000.0, -1.954]], [0.0, 0.0])
    with pytest.raises(InvalidParameterError, match="max_speed"):
        dm.SpeedLimitedDS(base, 5e-324)
    doc = {
        "format": "dsmotion-model",
        "schema_version": 1,
        "model": {
            "type": "speed_limited",
            "max_speed": 5e-324,
            "base": json.loads(base.to_json())["model"],
        },
    }
    with pytest.raises(ModelFileError, match="max_speed"):
        dm.model_from_json(json.dumps(doc))
    assert any("max_speed" in v for v in stability_violations(doc))


@pytest.mark.parametrize("target", ["csv", "npz"])
def test_loaders(target):
    weights = (0.0, 1.0, 0.0) if target == "csv" else (0.0, 0.0, 1.0)
    f = _fuzz.Fuzzer(SEED, fitted=False, weights=weights)
    try:
        findings, cats, kinds = _run(f, range(N_LOADER))
    finally:
        f.close()
    assert kinds == {target}
    assert not findings, f"{len(findings)} findings:\n" + "\n".join(findings[:30])
    assert cats.get("rejected", 0) > N_LOADER // 4 and cats.get("accepted", 0) > N_LOADER // 50


# ------------------------------------------------------------------ the harness itself
def test_cases_are_reproducible(fuzzer):
    for i in (0, 1, 17, 2999):
        a, b = fuzzer.make_case(i), fuzzer.make_case(i)
        assert a.data == b.data and a.mutations == b.mutations and a.kind == b.kind
    assert fuzzer.make_case(3).data != fuzzer.make_case(4).data


def test_unmutated_seeds_pass_the_oracle(fuzzer):
    for kind, text in fuzzer.models:
        model = dm.model_from_json(text)
        assert _fuzz.model_problems(model, text.encode()) == [], kind


class _Away:
    """A fake model that moves away from its goal (what an unstable file that loads would do)."""

    kind, dim, goal = "linear", 2, np.zeros(2)

    def velocity(self, x):
        return np.asarray(x, dtype=float)

    def velocity_batch(self, xs):
        return np.asarray(xs, dtype=float)

    def lyapunov_batch(self, xs):
        return np.sum(np.asarray(xs) ** 2, axis=1)


def test_the_oracle_catches_an_unstable_model():
    doc = json.loads(dm.LinearDS(-np.eye(2), [0.0, 0.0]).to_json())
    problems = _fuzz.model_problems(_Away(), json.dumps(doc).encode())
    assert any("moves away from the goal" in p for p in problems)
    chain = dm.TranslationChain([[50.0, 0.0]], [[1.0, 0.0]], [0.3])
    diffeo = json.loads(dm.DiffeomorphicDS(chain, [0.0, 0.0]).to_json())
    problems = _fuzz.model_problems(_Away(), json.dumps(diffeo).encode())  # claim via lyapunov
    assert any("V increases along f" in p for p in problems)
    doc["model"]["a"] = [[1.0, 0.0], [0.0, 1.0]]  # what the independent oracle sees
    problems = _fuzz.model_problems(_Away(), json.dumps(doc).encode())
    assert any(p.startswith("oracle:") for p in problems)


class _Offset(_Away):
    """A field whose equilibrium is not its goal (C2: a tiny diffeomorphic scaling did this)."""

    def velocity_batch(self, xs):
        return np.tile([2.8e234, -4.4e234], (len(xs), 1))


def test_the_oracle_catches_an_offset_equilibrium():
    chain = dm.TranslationChain([[50.0, 0.0]], [[1.0, 0.0]], [0.3])
    doc = dm.DiffeomorphicDS(chain, [0.0, 0.0]).to_json().encode()
    problems = _fuzz.model_problems(_Offset(), doc)
    assert any("the goal is not the equilibrium" in p for p in problems)
    assert _fuzz.model_problems(dm.model_from_json(doc.decode()), doc) == []


def test_outcome_classes():
    assert _fuzz.classify(InvalidInputError("x"), "load").category == "rejected"
    assert _fuzz.classify(ValueError("x"), "load").category == "untyped"
    panic = type("PanicException", (BaseException,), {})
    assert _fuzz.classify(panic("boom"), "load").category == "panic"
    assert _fuzz.classify(MemoryError(), "load").category == "memory"


def test_the_pickle_trap_is_armed():
    # The NPZ mutation that stores an object array really would run code if unpickled.
    buf = io.BytesIO()
    np.save(buf, np.array([_fuzz.Tripwire()], dtype=object), allow_pickle=True)
    before = _fuzz.Tripwire.count
    buf.seek(0)
    np.load(buf, allow_pickle=True)
    assert _fuzz.Tripwire.count == before + 1
    pickle.loads(pickle.dumps(_fuzz.Tripwire()))
    assert _fuzz.Tripwire.count == before + 2
