"""The mutations of numbers, matrices, structure and bytes (see :mod:`dsmotion._fuzz`), as a mixin
of :class:`dsmotion._fuzz.fuzzer.Fuzzer` and helpers."""

from __future__ import annotations

import copy
import io
import json
import random
import warnings
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from dsmotion._fuzz.cases import Tripwire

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


class Mutations:
    """The mutations of :class:`Fuzzer` (which holds the seeds they read: ``model_docs``,
    ``by_type``, ``csv_seeds``, ``npz_seeds``, ``npz_bytes``, ``_paths_cache``)."""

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
            what = _rename_key(rng, arrays, key)
        elif r < 0.3:
            del arrays[key]
            what = f"drop {key}"
        elif r < 0.45:
            what = _poke_value(rng, arrays, key)
        elif r < 0.6:
            what = _convert_array(rng, arrays, key)
        elif r < 0.7:
            arrays[key] = np.array([Tripwire()], dtype=object)
            what = f"{key} object array (pickle)"
        elif r < 0.8:
            what = _bad_dt(rng, arrays)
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


def _rename_key(rng: random.Random, arrays: dict, key: str) -> str:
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
    return what


def _poke_value(rng: random.Random, arrays: dict, key: str) -> str:
    a = np.asarray(arrays[key])
    v = rng.choice((np.nan, np.inf, -np.inf, 1e308, -1e308, 0.0, 5e-324))
    a = a.astype(np.float64, copy=True)
    if a.size:
        a.reshape(-1)[rng.randrange(a.size)] = v
    else:
        a = np.float64(v)
    arrays[key] = a
    what = f"{key} value {v!r}"
    return what


def _convert_array(rng: random.Random, arrays: dict, key: str) -> str:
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
    return what


def _bad_dt(rng: random.Random, arrays: dict) -> str:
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
    return what
