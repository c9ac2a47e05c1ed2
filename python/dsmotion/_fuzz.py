"""Mutation fuzzing of the model-file parser and the CSV / NPZ demonstration loaders.

Used by ``tests/test_fuzz.py`` (a few thousand cases in the normal test run) and by
``scripts/fuzz.py`` (millions of cases in worker processes, with a per-case hang watchdog).
It lives in the package, not in ``tests/``, so that the script and its worker processes import it
by name from any folder, with the installed (editable) package, and no ``sys.path`` edits.

A *case* is a deterministic function of ``(seed, index)``: :meth:`Fuzzer.make_case` rebuilds it
exactly, so a finding is reproduced by its two numbers (``scripts/fuzz.py --replay SEED:INDEX``).

Seeds
    Model files of every model type (``linear``, ``gmr``, ``seds``, ``diffeomorphic``, ``lmds``,
    ``speed_modulated``, ``speed_limited``), constructed by hand and, with ``fitted=True``, fitted
    by the learners on a LASA shape; small CSV and NPZ demonstration files in every layout.
Mutations
    numbers (±1e308, ±9e307, strings ``"nan"``/``"inf"``, 1e400, 0, -0, subnormals, sign flips,
    scalings); matrices (scaled by 1e308, a huge skew part, transposed, sign-flipped, rank
    deficient); structure (keys dropped, duplicated in the text, renamed, types swapped, arrays
    truncated, grown or nested, huge arrays within a bound, subtrees from other seeds spliced in);
    bytes (bit flips, truncation, deleted / repeated ranges, inserted tokens, two files spliced).
Oracle
    A model case passes when loading raises a :mod:`dsmotion.errors` class, or the model loads and
    :func:`dsmotion.reference.stability.stability_violations` returns ``[]``, a few velocities are
    finite (or raise a typed error), the velocity at the goal is zero, and, where the model type
    claims global stability, the velocity points downhill (``(x - x*)·f(x) < 0`` for the models
    with the Lyapunov function ½‖x − x*‖², ``V(x + h f) < V(x)`` with the core's ``lyapunov``
    otherwise). A loader case passes when it raises a :mod:`dsmotion.errors` class or returns
    valid demonstrations. Anything else is a finding: ``panic`` (a Rust panic), ``untyped``
    (another exception), ``unstable`` (accepted, but a check above fails), ``unpickled`` (the
    NPZ loader ran pickled code); ``hang``, ``crash`` and ``memory`` are detected by the script.
"""

from __future__ import annotations

import copy
import io
import json
import os
import random
import tempfile
import time
import warnings
import zlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "FINDINGS",
    "OUTCOMES",
    "Case",
    "Fuzzer",
    "Outcome",
    "model_seeds",
]

#: Every outcome category; the first two are passes.
OUTCOMES = (
    "rejected",
    "accepted",
    "panic",
    "untyped",
    "unstable",
    "unpickled",
    "hang",
    "crash",
    "memory",
)
#: The categories that are findings.
FINDINGS = OUTCOMES[2:]
TARGETS = ("model", "csv", "npz")

_SPECIAL_NUMBERS: tuple[Any, ...] = (
    1e308,
    -1e308,
    9e307,
    -9e307,
    1.7976931348623157e308,
    5e-324,
    -5e-324,
    1e-300,
    0.0,
    -0.0,
    1.0,
    -1.0,
    2.0,
    1e16,
    -1e16,
    1e154,
    1e160,
    1e200,
    0.5,
    3,
    -3,
    0,
    10**400,
    -(10**400),
)
_SPECIAL_STRINGS = ("nan", "NaN", "inf", "-inf", "Infinity", "", "1e400", "0x10", "1", "linear")
_TOKENS = (
    b"NaN",
    b"Infinity",
    b"-Infinity",
    b"1e999",
    b"-",
    b"{",
    b"}",
    b"[",
    b"]",
    b",",
    b":",
    b'"',
    b"null",
    b"true",
    b"0",
    b"-0",
    b"1e308",
    b"9e307",
    b"\x00",
    b"\xff",
    b"\\u0000",
    b'"type":"linear",',
    b'"schema_version":1,',
    b"[[1e308,0],[0,1e308]]",
)


@dataclass
class Case:
    """One generated input: ``data`` is the file's bytes, ``kind`` the seed's model type (or
    ``csv`` / ``npz``), ``mutations`` the steps that made it (for the report)."""

    seed: int
    index: int
    target: str
    kind: str
    data: bytes
    mutations: list[str] = field(default_factory=list)

    @property
    def suffix(self) -> str:
        return {"model": ".json", "csv": ".csv", "npz": ".npz"}[self.target]


@dataclass
class Outcome:
    """The oracle's verdict: ``category`` is one of :data:`OUTCOMES`."""

    category: str
    detail: str = ""
    seconds: float = 0.0

    @property
    def is_finding(self) -> bool:
        return self.category in FINDINGS


# ---------------------------------------------------------------------------------------- seeds
def _spd(rng: np.random.Generator, d: int, scale: float = 1.0) -> np.ndarray:
    q = rng.normal(size=(d, d))
    return scale * (q @ q.T / d + 0.2 * np.eye(d))


def _stable(rng: np.random.Generator, d: int) -> np.ndarray:
    s = rng.normal(size=(d, d))
    return -_spd(rng, d) + 0.7 * (s - s.T)


def _constructed_models(dm: Any) -> list[Any]:
    """Hand-made models of every type (2-D and 3-D), valid by construction."""
    rng = np.random.default_rng(20261216)
    out: list[Any] = []
    for d in (2, 3):
        g = rng.normal(size=d)
        lin = dm.LinearDS(_stable(rng, d), g)
        out.append(lin)
        k = 3
        means = rng.normal(size=(k, d)) * 3 + g
        covs = np.stack([_spd(rng, d) for _ in range(k)])
        priors = rng.random(k) + 0.1
        priors /= priors.sum()
        seds = dm.SEDSModel(priors, means, covs, np.stack([_stable(rng, d) for _ in range(k)]), g)
        out.append(seds)
        gmr = dm.GMRModel(priors, means, covs, rng.normal(size=(k, d, d)), rng.normal(size=(k, d)))
        out.append(gmr)
        diffeo = _diffeo(dm, rng, d, g)
        out.append(diffeo)
        gp_in = rng.normal(size=(6, d)) * 2 + g
        if d == 2:
            gp = dm.GaussianProcess(gp_in, rng.normal(size=(6, 1)) * 0.3, [1.0, 1.5], 0.5, 1e-3)
            lmds = dm.LMDSModel(lin, gp, "angle")
        else:
            gp = dm.GaussianProcess(
                gp_in, rng.normal(size=(6, 3)) * 0.2, [1.0, 1.5, 2.0], 0.5, 1e-3
            )
            lmds = dm.LMDSModel(seds, gp, "axis_angle", kappa_min=-0.5)
        out.append(lmds)
        out.append(dm.SpeedModulatedDS(seds, 2.0, brake_radius=0.1))
        gp_s = dm.GaussianProcess(gp_in, rng.random(size=(6, 1)) + 0.5, [1.0] * d, 0.3, 1e-3)
        out.append(dm.SpeedModulatedDS(lin, gp_s))
        out.append(dm.SpeedModulatedDS(diffeo, 1.0))
        out.append(dm.SpeedLimitedDS(seds, 3.0))
        out.append(dm.SpeedLimitedDS(lmds, 1.5))
        out.append(dm.SpeedLimitedDS(diffeo, 1.5))
    return out


def _diffeo(dm: Any, rng: np.random.Generator, d: int, g: np.ndarray) -> Any:
    """A diffeomorphic DS whose translations leave the latent origin (the goal) in place."""
    n = 3
    vec = rng.normal(size=(n, d))
    rho = 0.5 / np.linalg.norm(vec, axis=1)
    centers = rng.normal(size=(n, d)) * 2
    centers[:, 0] += 50.0  # far from the origin, so Φ(0) = 0 to rounding
    chain = dm.TranslationChain(centers, vec, rho)
    return dm.DiffeomorphicDS(chain, g, scaling=np.diag(rng.random(d) + 0.5), base=_spd(rng, d))


def _fitted_models() -> list[Any]:
    """Models fitted by the learners on a small LASA set (three demonstrations, 60 points)."""
    from dsmotion.data import load_lasa
    from dsmotion.learners import available_methods, make_learner

    demos = load_lasa("Angle")[:3]
    if hasattr(demos, "resample"):
        demos = demos.resample(60)
    out = []
    for method, opts in (
        ("linear", {}),
        ("seds", {"n_components": 3}),
        ("diffeo", {"n_translations": 15}),
        ("lmds", {"base": "linear", "max_points": 15}),
    ):
        if method not in available_methods():
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                learner = make_learner(method, **opts)
            except TypeError:  # an option this version does not take (small seeds are faster)
                learner = make_learner(method)
            out.append(learner.fit(demos))
    return out


def model_seeds(fitted: bool = True) -> list[tuple[str, str]]:
    """``(model type, JSON text)`` of every seed model file."""
    import dsmotion as dm

    seeds = []
    for m in _constructed_models(dm):
        text = m.to_json(metadata={"seed": True})
        seeds.append((json.loads(text)["model"]["type"], text))
    for m in _fitted_models() if fitted else []:
        # the fitted file, and the model trees it wraps (a fitted SEDS under its speed limit, ...)
        doc = json.loads(m.to_json(metadata={"seed": "fitted"}))
        spec = doc["model"]
        while isinstance(spec, dict):
            seeds.append((spec["type"], json.dumps({**doc, "model": spec})))
            spec = spec.get("base") if spec.get("type") in _WRAPPERS | {"lmds"} else None
    return seeds


def _demo_arrays(rng: np.random.Generator, n: int, d: int, t_len: int) -> list[np.ndarray]:
    out = []
    for _ in range(n):
        start = rng.normal(size=d) * 5
        s = np.linspace(0.0, 1.0, t_len)[:, None]
        out.append(start * (1 - s) ** 2 + rng.normal(size=(t_len, d)) * 0.01 * (1 - s))
    return out


def _loader_seeds() -> tuple[list[bytes], list[dict[str, Any]]]:
    """CSV files (bytes) and NPZ array dicts in the layouts the loaders accept."""
    from dsmotion.data import Demonstrations, Trajectory, save_csv

    rng = np.random.default_rng(7)
    csvs: list[bytes] = []
    npzs: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for d, n, t_len in ((2, 2, 8), (3, 1, 6), (1, 3, 5)):
            pos = _demo_arrays(rng, n, d, t_len)
            trajs = []
            for i, x in enumerate(pos):
                t = np.linspace(0.0, 1.0, t_len)
                trajs.append(Trajectory(t, x, np.gradient(x, t, axis=0), f"d{i}"))
            demos = Demonstrations(trajs)
            for kw in (
                {},
                {"include_velocity": False},
                {"include_time": False},
                {"include_goal": False},
            ):
                p = Path(tmp) / "s.csv"
                save_csv(demos, p, **kw)
                csvs.append(p.read_bytes())
            arrays: dict[str, Any] = {f"positions_{i}": x for i, x in enumerate(pos)}
            npzs.append({**arrays, "dt": np.float64(0.1)})
            npzs.append(
                {
                    **arrays,
                    **{f"times_{i}": np.linspace(0, 1, t_len) for i in range(n)},
                    "goal": np.zeros(d),
                    "labels": np.array([f"L{i}" for i in range(n)]),
                }
            )
            npzs.append(
                {
                    **arrays,
                    **{f"velocities_{i}": np.zeros_like(x) for i, x in enumerate(pos)},
                    "dt": np.float64(0.05),
                }
            )
    return csvs, npzs


# ---------------------------------------------------------------------------------------- paths
def _paths(node: Any, prefix: tuple = ()) -> Iterable[tuple[tuple, Any]]:
    yield prefix, node
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, prefix + (i,))


def _get(doc: Any, path: tuple) -> Any:
    for p in path:
        doc = doc[p]
    return doc


def _set(doc: Any, path: tuple, value: Any) -> Any:
    if not path:
        return value
    _get(doc, path[:-1])[path[-1]] = value
    return doc


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _is_matrix(v: Any) -> bool:
    return (
        isinstance(v, list)
        and len(v) > 0
        and all(isinstance(r, list) and r for r in v)
        and len({len(r) for r in v}) == 1
        and all(_is_number(x) for r in v for x in r)
    )


# ---------------------------------------------------------------------------------------- fuzzer
class Fuzzer:
    """Makes and judges cases. ``targets`` weights the three targets (model, csv, npz)."""

    def __init__(
        self,
        seed: int = 0,
        *,
        fitted: bool = True,
        weights: tuple[float, float, float] = (0.9, 0.05, 0.05),
        workdir: str | None = None,
    ) -> None:
        self.seed = int(seed)
        self.weights = weights
        self.fitted = fitted
        self.models = model_seeds(fitted=fitted)
        self.model_types = sorted({k for k, _ in self.models})
        self.by_type = {k: [t for kk, t in self.models if kk == k] for k in self.model_types}
        self.model_docs = [json.loads(t) for _, t in self.models]
        self.csv_seeds, self.npz_seeds = _loader_seeds()
        self.npz_bytes = [self._savez(a) for a in self.npz_seeds]
        self._dir = workdir or tempfile.mkdtemp(
            prefix="dsmotion-fuzz-", dir="/dev/shm" if os.path.isdir("/dev/shm") else None
        )
        self._paths_cache: dict[str, list[tuple]] = {}

    # ------------------------------------------------------------------------------ generation
    def _rng(self, index: int) -> random.Random:
        return random.Random(f"dsmotion-fuzz:{self.seed}:{index}")

    def make_case(self, index: int) -> Case:
        """The case of this index (deterministic in ``(seed, index)``)."""
        rng = self._rng(index)
        target = rng.choices(TARGETS, weights=self.weights)[0]
        if target == "model":
            kind = self.model_types[index % len(self.model_types)]
            text = rng.choice(self.by_type[kind])
            seed_bytes, others = text.encode(), [t.encode() for _, t in self.models]
            mutate: Callable[[], tuple[bytes, list[str]]] = lambda: self._mutate_model(rng, text)
        elif target == "csv":
            kind = "csv"
            seed_bytes, others = rng.choice(self.csv_seeds), self.csv_seeds
            mutate = lambda: self._mutate_csv(rng, seed_bytes)
        else:
            kind = "npz"
            seed_bytes, others = rng.choice(self.npz_bytes), self.npz_bytes
            mutate = lambda: self._mutate_npz(rng)
        try:
            data, muts = mutate()
        except (ValueError, TypeError, OverflowError, IndexError, KeyError, RecursionError):
            # A mutation that does not apply to what earlier steps made: bytes instead (still
            # deterministic: the same rng state follows).
            data, what = self._bytes(rng, seed_bytes, others)
            muts = ["(mutation failed)", what]
        return Case(self.seed, index, target, kind, data, muts)

    def _number(self, rng: random.Random, x: Any) -> tuple[Any, str]:
        r = rng.random()
        if r < 0.45:
            v = rng.choice(_SPECIAL_NUMBERS)
            return v, f"number {v!r}"
        if r < 0.55:
            v = rng.choice(_SPECIAL_STRINGS)
            return v, f"string {v!r}"
        if not _is_number(x):
            return 1e308, "number 1e308"
        if r < 0.65:
            return -x, "sign flip"
        if r < 0.85:
            f = rng.choice(
                (1e308, 1e300, 1e100, 1e10, 1e3, 2.0, 1e-3, 1e-10, 1e-300, -1.0, -1e10, 1.0 + 1e-15)
            )
            try:
                return x * f, f"scale x{f!r}"
            except OverflowError:
                return 1e308, "number 1e308"
        if r < 0.92:
            return x + rng.choice((1, -1, 1e-12, -1e-12)), "nudge"
        return rng.choice((None, True, [], {}, [x], {"v": x})), "type swap"

    def _matrix(self, rng: random.Random, m: list) -> tuple[Any, str]:
        try:
            a = np.array(m, dtype=np.float64)
        except OverflowError:  # an integer beyond float range, from an earlier mutation
            return 1e308, "number 1e308"
        r = rng.random()
        with np.errstate(all="ignore"):
            if r < 0.2:
                f = rng.choice((1e308, 1e300, 1e154, 1e-308, -1.0, 9e307))
                a = a * f
                what = f"matrix x{f!r}"
            elif r < 0.4 and a.shape[0] == a.shape[1] and a.shape[0] > 1:
                i, j = rng.sample(range(a.shape[0]), 2)
                s = rng.choice((1e308, 9e307, 1e200, 1e16, 1e3))
                a[i, j] += s
                a[j, i] -= s
                what = f"skew +-{s!r}"
            elif r < 0.5:
                a = a.T.copy()
                what = "transpose"
            elif r < 0.65:
                i = rng.randrange(a.shape[0])
                j = rng.randrange(a.shape[1])
                a[i, j] = rng.choice((1e308, -1e308, 9e307, 5e-324, 0.0, -a[i, j] * 1e6))
                what = f"entry [{i},{j}]"
            elif r < 0.75 and a.shape[0] > 1:
                a[1] = a[0]
                what = "rank deficient"
            elif r < 0.85 and a.shape[0] == a.shape[1]:
                i = rng.randrange(a.shape[0])
                a[i, i] = -a[i, i]
                what = f"diagonal sign [{i}]"
            else:
                a = np.diag(np.full(a.shape[0], rng.choice((-1e308, 1e308, -9e307, -1e-308))))
                what = "huge diagonal"
        vals = [[float(x) for x in row] for row in a]
        return vals, what

    def _structure(self, rng: random.Random, doc: Any, paths: list) -> tuple[Any, str]:
        path, node = rng.choice(paths)
        r = rng.random()
        if r < 0.15 and path and isinstance(_get(doc, path[:-1]), dict):
            del _get(doc, path[:-1])[path[-1]]
            return doc, f"drop {path[-1]!r}"
        if r < 0.25 and isinstance(node, list) and node:
            del node[rng.randrange(len(node))]
            return doc, "drop element"
        if r < 0.35 and isinstance(node, list) and node:
            node.append(copy.deepcopy(rng.choice(node)))
            return doc, "duplicate element"
        if r < 0.42:
            return _set(doc, path, [node]), "nest"
        if r < 0.5:
            repl = rng.choice((None, True, 0, -1, "", "x", [], {}, [[]], {"type": "linear"}))
            return _set(doc, path, repl), f"replace by {repl!r}"
        if r < 0.55 and isinstance(node, dict):
            node[rng.choice(("extra", "type", "goal", "a", "base", "max_speed"))] = 1.0
            return doc, "add key"
        if r < 0.62 and isinstance(node, dict) and "type" in node:
            node["type"] = rng.choice(
                (
                    "linear",
                    "gmr",
                    "seds",
                    "diffeomorphic",
                    "lmds",
                    "speed_modulated",
                    "speed_limited",
                    "constant",
                    "gp",
                    "LINEAR",
                    "",
                )
            )
            return doc, f"type -> {node['type']!r}"
        if r < 0.72 and isinstance(node, dict) and ("base" in node or "type" in node):
            other = rng.choice(self.model_docs)["model"]
            key = "base" if "base" in node else rng.choice(("base", None))
            if key is None:
                return _set(doc, path, copy.deepcopy(other)), "splice model"
            node[key] = copy.deepcopy(other)
            return doc, "splice base"
        if 0.725 <= r < 0.74 and isinstance(node, list) and node:
            n = rng.choice((1000, 1000, 10000, 10000, 50000))
            return _set(doc, path, [node[0]] * n), f"huge array {n}"  # shared items: dumps fast
        if r < 0.86 and _is_matrix(node):
            vals, what = self._matrix(rng, node)
            return _set(doc, path, vals), what
        if r < 0.9 and isinstance(doc, dict):
            key = rng.choice(("format", "schema_version", "metadata"))
            doc[key] = rng.choice((2, 0, "dsmotion-model", "x", None, 1.5, [1]))
            return doc, f"top-level {key}"
        v, what = self._number(rng, node)
        return _set(doc, path, v), what

    def _dump(self, rng: random.Random, doc: Any) -> bytes:
        # (no indent: the C encoder; the core's parser does not care about whitespace)
        text = json.dumps(doc, separators=(",", ":") if rng.random() < 0.5 else (", ", ": "))
        if rng.random() < 0.08:  # a duplicate key written into the text (json cannot make one)
            key = rng.choice(('"type"', '"schema_version"', '"goal"', '"a"', '"format"'))
            i = text.find(key + ":")
            if i < 0:
                i = text.find(key + ": ")
            if i >= 0:
                val = rng.choice(('"linear"', "1", "2", "[0, 0]", "[[1e308]]", '"x"'))
                text = text[:i] + f"{key}: {val}, " + text[i:]
        return text.encode("utf-8", "surrogatepass")

    def _bytes(self, rng: random.Random, data: bytes, others: list[bytes]) -> tuple[bytes, str]:
        b = bytearray(data)
        r = rng.random()
        n = len(b)
        if n == 0:
            return bytes(rng.choice(_TOKENS)), "token"
        i = rng.randrange(n)
        if r < 0.25:
            for _ in range(rng.choice((1, 1, 2, 8))):
                k = rng.randrange(n)
                b[k] ^= 1 << rng.randrange(8)
            return bytes(b), "bit flip"
        if r < 0.4:
            return bytes(b[:i]), f"truncate at {i}"
        if r < 0.55:
            j = min(n, i + rng.choice((1, 4, 32, 512)))
            del b[i:j]
            return bytes(b), "delete range"
        if r < 0.65:
            j = min(n, i + rng.choice((1, 8, 64)))
            b[i:i] = b[i:j] * rng.choice((2, 10, 1000))
            return bytes(b), "repeat range"
        if r < 0.85:
            tok = rng.choice(_TOKENS)
            b[i:i] = tok
            return bytes(b), f"insert {tok[:20]!r}"
        other = rng.choice(others)
        j = rng.randrange(len(other) + 1)
        return bytes(b[:i]) + other[j:], "splice"

    def _seed_paths(self, text: str) -> list[tuple]:
        cached = self._paths_cache.get(text)
        if cached is None:
            cached = [p for p, _ in _paths(json.loads(text)) if p[:1] == ("model",)]
            self._paths_cache[text] = cached
        return cached

    def _mutate_model(self, rng: random.Random, text: str) -> tuple[bytes, list[str]]:
        muts: list[str] = []
        if rng.random() < 0.2:
            data, what = self._bytes(rng, text.encode(), [t.encode() for _, t in self.models])
            return data, [what]
        doc = json.loads(text)
        for step in range(rng.choice((1, 1, 1, 2, 2, 3))):
            if step == 0:  # the seed's paths, cached; their nodes are looked up in this copy
                paths = [(p, _get(doc, p)) for p in self._seed_paths(text)]
            else:
                paths = [(p, n) for p, n in _paths(doc) if p[:1] == ("model",)]
                paths = paths or list(_paths(doc))
            if rng.random() < 0.55:
                nums = [(p, n) for p, n in paths if _is_number(n)]
                if nums:
                    path, node = rng.choice(nums)
                    v, what = self._number(rng, node)
                    doc = _set(doc, path, v)
                    muts.append(f"{'.'.join(map(str, path[1:]))}: {what}")
                    continue
            if rng.random() < 0.3:
                mats = [(p, n) for p, n in paths if _is_matrix(n)]
                if mats:
                    path, node = rng.choice(mats)
                    vals, what = self._matrix(rng, node)
                    doc = _set(doc, path, vals)
                    muts.append(f"{'.'.join(map(str, path[1:]))}: {what}")
                    continue
            doc, what = self._structure(rng, doc, paths)
            muts.append(what)
            if what.startswith("huge array"):
                break  # (walking a huge tree again costs more than the case)
        return self._dump(rng, doc), muts

    def _mutate_csv(self, rng: random.Random, data: bytes) -> tuple[bytes, list[str]]:
        if rng.random() < 0.45:
            out, what = self._bytes(rng, data, self.csv_seeds)
            return out, [what]
        text = data.decode()
        lines = text.split("\n")
        r = rng.random()
        i = rng.randrange(len(lines))
        if r < 0.5:
            cells = lines[i].split(",")
            j = rng.randrange(len(cells))
            cells[j] = rng.choice(
                (
                    "nan",
                    "inf",
                    "1e400",
                    "",
                    '"',
                    '"a\nb"',
                    "\ufeff",
                    "x1",
                    "1" * 400,
                    "-0",
                    "1_0",
                    "1e308",
                    "-1e308",
                    "demo",
                    "0x1",
                    " 1 ",
                    "\x00",
                    "#",
                    "v1",
                    "t",
                    "9" * 200000,
                    "x49486850611",
                    "x999999999",
                    "x01",
                    "x0",
                    "v9",
                    "v01",
                    "x" + "9" * 5000,
                )
            )
            lines[i] = ",".join(cells)
            what = f"cell {i},{j}"
        elif r < 0.65:
            lines.insert(i, lines[i])
            what = f"repeat line {i}"
        elif r < 0.8:
            del lines[i]
            what = f"drop line {i}"
        elif r < 0.9:
            lines = ["\ufeff" + lines[0]] + lines[1:] if rng.random() < 0.5 else lines * 3
            what = "bom or triple"
        else:
            lines[i] = lines[i].replace(",", rng.choice((";", "\t", ",,", '","')))
            what = f"delimiters line {i}"
        return "\n".join(lines).encode("utf-8", "surrogatepass"), [what]

    @staticmethod
    def _savez(arrays: dict[str, Any]) -> bytes:
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        return buf.getvalue()

    def _mutate_npz(self, rng: random.Random) -> tuple[bytes, list[str]]:
        k = rng.randrange(len(self.npz_seeds))
        if rng.random() < 0.45:
            out, what = self._bytes(rng, self.npz_bytes[k], self.npz_bytes)
            return out, [what]
        try:
            return self._mutate_npz_arrays(rng, k)
        except (ValueError, TypeError, OverflowError, IndexError):  # a mutation that does not apply
            out, what = self._bytes(rng, self.npz_bytes[k], self.npz_bytes)
            return out, [what]

    def _mutate_npz_arrays(self, rng: random.Random, k: int) -> tuple[bytes, list[str]]:
        arrays = dict(self.npz_seeds[k])
        keys = list(arrays)
        key = rng.choice(keys)
        r = rng.random()
        if r < 0.2:
            new = rng.choice(
                (
                    "positions_00",
                    "positions_1000000000000",
                    "positions_9999",
                    "positions_-1",
                    "positions_",
                    "goal",
                    "dt",
                    "labels",
                    "times_0",
                    "velocities_7",
                    "extra",
                    "positions_\u0663",
                    "positions_01",
                )
            )
            arrays[new] = arrays.pop(key)
            what = f"rename {key} -> {new}"
        elif r < 0.3:
            del arrays[key]
            what = f"drop {key}"
        elif r < 0.45:
            a = np.asarray(arrays[key])
            v = rng.choice((np.nan, np.inf, -np.inf, 1e308, -1e308, 0.0, 5e-324))
            a = a.astype(np.float64, copy=True)
            if a.size:
                a.reshape(-1)[rng.randrange(a.size)] = v
            else:
                a = np.float64(v)
            arrays[key] = a
            what = f"{key} value {v!r}"
        elif r < 0.6:
            a = np.asarray(arrays[key])
            repl = rng.choice(
                (
                    "shape0",
                    "shape1",
                    "3d",
                    "scalar",
                    "big",
                    "transpose",
                    "int",
                    "bool",
                    "complex",
                    "str",
                    "bytes",
                    "f16",
                )
            )
            with np.errstate(all="ignore"):
                conv: dict[str, Callable[[], Any]] = {
                    "shape0": lambda: a[:0],
                    "shape1": lambda: a[:1],
                    "3d": lambda: a[None],
                    "scalar": lambda: a.reshape(-1)[:1].reshape(()) if a.size else a,
                    "big": lambda: np.zeros((200000, 2)),
                    "transpose": lambda: a.T,
                    "int": lambda: a.astype(np.int64) if a.dtype.kind != "U" else a,
                    "bool": lambda: a.astype(bool) if a.dtype.kind != "U" else a,
                    "complex": lambda: a.astype(complex) if a.dtype.kind != "U" else a,
                    "str": lambda: np.array(["abc"] * max(a.size, 1)),
                    "bytes": lambda: np.array([b"xy"] * max(a.size, 1)),
                    "f16": lambda: a.astype(np.float16) if a.dtype.kind != "U" else a,
                }
                arrays[key] = conv[repl]()
            what = f"{key} {repl}"
        elif r < 0.7:
            arrays[key] = np.array([_Tripwire()], dtype=object)
            what = f"{key} object array (pickle)"
        elif r < 0.8:
            arrays["dt"] = rng.choice(
                (
                    np.array("abc"),
                    np.float64(-1),
                    np.float64(0),
                    np.array([0.1, 0.2]),
                    np.float64(np.nan),
                    np.int64(1),
                )
            )
            what = "dt"
        else:
            n = sum(1 for x in arrays if x.startswith("positions_"))
            for i in range(n, n + rng.choice((1, 2, 50))):
                arrays[f"positions_{i}"] = arrays["positions_0"]
            what = "more demos"
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                data = self._savez(arrays)
        except Exception:
            data, what = self._bytes(rng, self.npz_bytes[k], self.npz_bytes)
        if rng.random() < 0.15:
            data, w2 = self._bytes(rng, data, self.npz_bytes)
            return data, [what, w2]
        return data, [what]

    # ------------------------------------------------------------------------------ judging
    def run_case(self, case: Case) -> Outcome:
        """Run one case through its loader and the oracle."""
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings(), np.errstate(all="ignore"):
                warnings.simplefilter("ignore")
                if case.target == "model":
                    out = self._judge_model(case)
                else:
                    out = self._judge_loader(case)
        except BaseException as exc:
            if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                raise
            out = _classify(exc, "oracle")
        out.seconds = time.perf_counter() - t0
        return out

    def _path(self, suffix: str) -> str:
        return os.path.join(self._dir, f"case{suffix}")

    def _judge_model(self, case: Case) -> Outcome:
        import dsmotion as dm

        try:
            text = case.data.decode("utf-8")
        except UnicodeDecodeError:
            text = None
        try:
            if text is not None and case.index % 2 == 0:
                model = dm.model_from_json(text)
            else:
                path = self._path(".json")
                with open(path, "wb") as fh:
                    fh.write(case.data)
                model = dm.load_model(path)
        except BaseException as exc:
            return _classify(exc, "load")
        problems = model_problems(model, case.data)
        if problems:
            return Outcome("unstable", "; ".join(problems)[:2000])
        return Outcome("accepted", model.kind)

    def _judge_loader(self, case: Case) -> Outcome:
        from dsmotion.data import load_csv, load_npz

        path = self._path(case.suffix)
        with open(path, "wb") as fh:
            fh.write(case.data)
        before = _Tripwire.count
        try:
            demos = load_csv(path) if case.target == "csv" else load_npz(path)
        except BaseException as exc:
            if _Tripwire.count != before:
                return Outcome("unpickled", "the NPZ loader unpickled an object array")
            return _classify(exc, "load")
        if _Tripwire.count != before:
            return Outcome("unpickled", "the NPZ loader unpickled an object array")
        problems = demo_problems(demos)
        if problems:
            return Outcome("unstable", "invalid demonstrations accepted: " + "; ".join(problems))
        return Outcome("accepted", f"{demos.n_demos} demos")

    def close(self) -> None:
        import shutil

        shutil.rmtree(self._dir, ignore_errors=True)


class _Tripwire:
    """Unpickling one of these counts; the NPZ loader must never unpickle."""

    count = 0

    def __reduce__(self) -> tuple:
        return (_trip, ())


def _trip() -> None:
    _Tripwire.count += 1


def _classify(exc: BaseException, where: str) -> Outcome:
    from dsmotion.errors import DsmotionError

    name = type(exc).__name__
    msg = " ".join(str(exc).split())[:500]
    if isinstance(exc, DsmotionError):
        return Outcome("rejected", f"{name}: {msg}"[:300])
    if name == "PanicException":
        return Outcome("panic", f"{where}: {name}: {msg}")
    if isinstance(exc, MemoryError):
        return Outcome("memory", f"{where}: MemoryError: {msg}")
    if isinstance(exc, RecursionError):
        return Outcome("untyped", f"{where}: RecursionError: {msg}")
    return Outcome("untyped", f"{where}: {type(exc).__module__}.{name}: {msg}")


# ---------------------------------------------------------------------------------------- oracle
_EUCLIDEAN = {"linear", "seds"}
_WRAPPERS = {"speed_modulated", "speed_limited"}


def _has_equilibrium(spec: Any) -> bool:
    """Whether the model tree claims its goal is an equilibrium: every tree does except one whose
    innermost base is a general GMR (which has no goal; LMDS and the speed layers over it then
    claim nothing about their ``goal`` field)."""
    while isinstance(spec, dict) and spec.get("type") in _WRAPPERS | {"lmds"}:
        spec = spec.get("base")
    return isinstance(spec, dict) and spec.get("type") in _EUCLIDEAN | {"diffeomorphic"}


def _claim(spec: Any) -> str | None:
    """How a model tree proves global stability: 'euclidean' (V = ½‖x − x*‖²), 'lyapunov' (the
    core's lyapunov), or None (no claim: gmr, lmds)."""
    if not isinstance(spec, dict):
        return None
    t = spec.get("type")
    if t in _EUCLIDEAN:
        return "euclidean"
    if t == "diffeomorphic":
        return "lyapunov"
    if t in _WRAPPERS:
        return _claim(spec.get("base"))
    return None


def _model_length(spec: Any) -> float:
    """The length, in the model's own units, at which a model tree resolves its field: 1 for most
    trees, and ℓ = ‖S⁻¹‖₂ · L for a diffeomorphic node, where L = max_j(‖p_j‖ + 1/ρ_j) is the
    chain's latent extent. A diffeomorphic DS is defined through y = S(x − x*); a tiny ``scaling``
    (e.g. 1e-300·I) stretches every latent length by ‖S⁻¹‖, so its equilibrium offset
    S⁻¹Φ(0) ≤ ‖S⁻¹‖·1e-9·max‖v‖ is at rounding level of ℓ but can be astronomically large in
    absolute terms. Probing such a model at absolute radii (1e-7 … 1e3) asks it questions below
    its own floating-point resolution, so the probes are scaled by ℓ instead (this was the
    fuzzer's "C2"; docs/safety.md)."""
    if not isinstance(spec, dict):
        return 1.0
    t = spec.get("type")
    if t in _WRAPPERS or t == "lmds":
        return _model_length(spec.get("base"))
    if t != "diffeomorphic" or spec.get("scaling") is None:
        return 1.0
    try:
        s = np.asarray(spec["scaling"], dtype=np.float64)
        m = float(np.max(np.abs(s)))
        sig_min = float(np.linalg.svd(s / m, compute_uv=False)[-1]) * m
        chain = spec.get("chain") or {}
        ps = np.asarray(chain.get("centers") or np.zeros((0, s.shape[0])), dtype=np.float64)
        rhos = np.asarray(chain.get("rhos") or np.zeros(0), dtype=np.float64)
        with np.errstate(all="ignore"):
            lat = float(np.max(np.linalg.norm(ps, axis=1) + 1.0 / rhos)) if len(rhos) else 1.0
            length = max(1.0, lat) / sig_min
    except (TypeError, ValueError, KeyError, IndexError, np.linalg.LinAlgError):
        return 1.0
    # (the core rejects lengths above 1e300: docs/model-format.md)
    return float(min(length, 1e300)) if length > 1.0 else 1.0


def _stability_oracle() -> Callable[[dict], list[str]] | None:
    try:
        from dsmotion.reference.stability import stability_violations
    except ImportError:  # pragma: no cover - the oracle ships with the package
        return None
    return stability_violations


def model_problems(model: Any, data: bytes, n_points: int = 6) -> list[str]:
    """Why an accepted model file is a finding ([] when it passes the oracle).

    ``data`` is the file's bytes: the independent NumPy oracle reads it with :mod:`json` (a file
    that the core accepts but :mod:`json` cannot parse is itself reported)."""
    problems: list[str] = []
    try:
        doc = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        return [f"the core accepted a file json cannot parse ({type(exc).__name__}: {exc})"[:300]]
    oracle = _stability_oracle()
    if oracle is not None:
        try:
            problems += [f"oracle: {v}" for v in oracle(doc)]
        except Exception as exc:
            problems.append(f"stability_violations raised {type(exc).__name__}: {exc}"[:300])
    spec = doc.get("model") if isinstance(doc, dict) else None
    with np.errstate(all="ignore"):
        problems += _dynamic_problems(
            model,
            _claim(spec),
            zlib.crc32(data),
            n_points,
            _has_equilibrium(spec),
            _model_length(spec),
        )
    return problems


def _units(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row-wise x / ‖x‖ and ‖x‖, without overflow (a norm may be inf for a finite row)."""
    m = np.max(np.abs(x), axis=1)
    ok = (m > 0) & np.isfinite(m)
    w = np.where(ok[:, None], x / np.where(ok, m, 1.0)[:, None], 0.0)
    n = np.linalg.norm(w, axis=1)
    u = np.where(ok[:, None], w / np.where(ok, n, 1.0)[:, None], 0.0)
    return u, np.where(ok, m * n, m)


def _velocities(model: Any, xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Velocities of the rows of ``xs`` and a mask of the rows that answered (a typed refusal,
    e.g. "velocity overflows", is an answer that excludes the row)."""
    from dsmotion.errors import DsmotionError

    try:
        return np.asarray(model.velocity_batch(xs), dtype=np.float64), np.ones(len(xs), bool)
    except DsmotionError:
        pass
    vs = np.zeros_like(xs)
    ok = np.ones(len(xs), bool)
    for i, x in enumerate(xs):
        try:
            vs[i] = model.velocity(x)
        except DsmotionError:
            ok[i] = False
    return vs, ok


def _dynamic_problems(
    model: Any,
    claim: str | None,
    seed: int,
    n_points: int,
    equilibrium: bool = True,
    length: float = 1.0,
) -> list[str]:
    """Velocities at points around the goal: finite, and downhill where stability is claimed.
    ``length`` is the model's own length scale (:func:`_model_length`)."""
    from dsmotion.errors import DsmotionError

    problems: list[str] = []
    goal = model.goal
    d = int(model.dim)
    g = np.zeros(d) if goal is None else np.asarray(goal, dtype=np.float64)
    scale = max(1.0 + float(np.max(np.abs(g))), length)
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n_points + 2, d))
    u /= np.linalg.norm(u, axis=1)[:, None]
    # Four points very near the goal (inward there: the equilibrium is the goal to 1e-7 of the
    # scale), then a spread of distances.
    radii = np.array(
        [1e-7, -1e-7, 1e-7, -1e-7]
        + [(0.01, 0.3, 1.0, 3.0, 30.0, 1e3)[k % 6] for k in range(n_points)]
    )
    dirs = np.vstack([u[0], u[0], u[1], u[1], u[2:]])
    xs = g + dirs * (radii * scale)[:, None]
    keep = np.all(np.isfinite(xs), axis=1) & np.any(xs != g, axis=1)
    xs = xs[keep]
    vs, ok = _velocities(model, xs)
    if vs.shape != xs.shape:
        return [f"velocity_batch returned shape {vs.shape} for {xs.shape} points"]
    bad = ok & ~np.all(np.isfinite(vs), axis=1)
    for i in np.flatnonzero(bad)[:2]:
        problems.append(f"non-finite velocity {vs[i].tolist()} at {xs[i].tolist()}")
    ok &= ~bad
    xs, vs = xs[ok], vs[ok]
    speeds = np.max(np.abs(vs), axis=1) if len(vs) else np.zeros(0)
    if goal is not None and claim is not None and len(xs):
        e_u, e_n = _units(xs - g)
        v_u, v_n = _units(vs)
        if claim == "euclidean":
            cos = np.sum(e_u * v_u, axis=1)
            for i in np.flatnonzero((v_n == 0.0) & (e_n > 0))[:2]:
                problems.append(f"second equilibrium: f = 0 at {xs[i].tolist()} away from the goal")
            for i in np.flatnonzero((v_n > 0.0) & (cos > 1e-9))[:2]:
                problems.append(
                    f"moves away from the goal at {xs[i].tolist()}: cos(x-x*, f) = "
                    f"{cos[i]:.3g}, f = {vs[i].tolist()}"
                )
        else:
            # V a step ahead along f vs a step behind: the curvature terms cancel, so a
            # difference beyond rounding means f goes uphill. (Not at the points next to the
            # goal, where V is as small as its own rounding error.)
            sel = (v_n > 0.0) & np.isfinite(e_n) & (e_n > 1e-3 * scale)
            step = (1e-4 * e_n[sel])[:, None] * v_u[sel]
            try:
                ahead = model.lyapunov_batch(xs[sel] + step)
                behind = model.lyapunov_batch(xs[sel] - step)
            except DsmotionError:
                ahead = behind = None
            if ahead is not None and behind is not None:
                a, b = np.asarray(ahead), np.asarray(behind)
                up = np.isfinite(a) & np.isfinite(b) & (a > b * (1 + 1e-9)) & (a - b > 1e-300)
                for i in np.flatnonzero(up)[:2]:
                    problems.append(
                        f"V increases along f at {xs[sel][i].tolist()}: "
                        f"{b[i]:.9g} (behind) -> {a[i]:.9g} (ahead)"
                    )
    if goal is not None and equilibrium:
        # The goal is the equilibrium: f(x*) is small against f at x* ± r·u (r = 1e-7 of the
        # scale). An equilibrium offset from the goal makes f nearly constant there, f(x*)
        # included (a field that vanishes at x* passes, however it turns nearby).
        near = g + np.vstack([u[0], -u[0], u[1], -u[1]]) * (1e-7 * scale)
        pts = np.vstack([g[None, :], near])
        if np.all(np.isfinite(pts)):
            fv, fok = _velocities(model, pts)
            good = fok & np.all(np.isfinite(fv), axis=1)
            if good[0] and np.any(good[1:]):
                dirs_f, n = _units(fv)
                top = float(np.max(n[1:][good[1:]]))
                # ... and points the same way on both sides (a field saturated by a speed limit
                # has |f| ≈ the limit everywhere, but still reverses across x*)
                same = any(
                    good[j]
                    and good[j + 1]
                    and float(np.linalg.norm(dirs_f[j] + dirs_f[j + 1])) > 1.0
                    for j in (1, 3)
                )
                if n[0] > 0.5 * top and n[0] > 1e-300 and same:
                    problems.append(
                        f"the goal is not the equilibrium: f(x*) = {fv[0].tolist()}, and at most "
                        f"|f| = {top:.3g} at distance {1e-7 * scale:.3g} from it"
                    )
    if goal is not None and equilibrium and claim is None:  # (a claim tests it near the goal)
        v0, ok0 = _velocities(model, g[None, :])
        top = max(1.0, float(np.max(speeds)) if len(speeds) else 1.0)
        if ok0[0] and not np.all(np.isfinite(v0)):
            problems.append(f"non-finite velocity {v0[0].tolist()} at the goal")
        elif ok0[0] and float(np.max(np.abs(v0))) > 1e-9 * top:
            problems.append(f"velocity at the goal is {v0[0].tolist()}, not zero")
    return problems


def demo_problems(demos: Any) -> list[str]:
    """Why accepted demonstrations are invalid ([] when they are fine)."""
    problems = []
    if demos.n_demos < 1:
        problems.append("no demonstrations")
    d = demos.dim
    for i, tr in enumerate(demos):
        t, x, v = (np.asarray(a) for a in (tr.times, tr.positions, tr.velocities))
        if x.ndim != 2 or x.shape[1] != d or x.shape[0] < 2:
            problems.append(f"demo {i}: positions shape {x.shape}")
            continue
        if t.shape != (x.shape[0],) or v.shape != x.shape:
            problems.append(f"demo {i}: shapes t {t.shape} x {x.shape} v {v.shape}")
            continue
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(x)) and np.all(np.isfinite(v))):
            problems.append(f"demo {i}: non-finite values")
        if not np.all(np.diff(t) > 0):
            problems.append(f"demo {i}: times not increasing")
    if not np.all(np.isfinite(np.asarray(demos.goal))):
        problems.append("non-finite goal")
    return problems


def run_range(
    fuzzer: Fuzzer,
    indices: Iterable[int],
    on_outcome: Callable[[Case, Outcome], None] | None = None,
) -> dict[tuple, int]:
    """Run cases in-process; returns counts keyed by ``(target, kind, category)``."""
    counts: dict[tuple, int] = {}
    for i in indices:
        case = fuzzer.make_case(i)
        out = fuzzer.run_case(case)
        key = (case.target, case.kind, out.category)
        counts[key] = counts.get(key, 0) + 1
        if on_outcome is not None:
            on_outcome(case, out)
    return counts
