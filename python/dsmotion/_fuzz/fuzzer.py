"""The fuzzer: makes a case from ``(seed, index)``, runs it through its loader and the oracle
(see :mod:`dsmotion._fuzz`)."""

from __future__ import annotations

import json
import os
import random
import tempfile
import time
import warnings
from collections.abc import Callable, Iterable

import numpy as np

from dsmotion._fuzz.cases import TARGETS, Case, Outcome, Tripwire, classify
from dsmotion._fuzz.mutate import Mutations
from dsmotion._fuzz.oracle import demo_problems, model_problems
from dsmotion._fuzz.seeds import loader_seeds, model_seeds


# ---------------------------------------------------------------------------------------- fuzzer
class Fuzzer(Mutations):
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
        self.csv_seeds, self.npz_seeds = loader_seeds()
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
            out = classify(exc, "oracle")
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
            return classify(exc, "load")
        problems = model_problems(model, case.data)
        if problems:
            return Outcome("unstable", "; ".join(problems)[:2000])
        return Outcome("accepted", model.kind)

    def _judge_loader(self, case: Case) -> Outcome:
        from dsmotion.data import load_csv, load_npz

        path = self._path(case.suffix)
        with open(path, "wb") as fh:
            fh.write(case.data)
        before = Tripwire.count
        try:
            demos = load_csv(path) if case.target == "csv" else load_npz(path)
        except BaseException as exc:
            if Tripwire.count != before:
                return Outcome("unpickled", "the NPZ loader unpickled an object array")
            return classify(exc, "load")
        if Tripwire.count != before:
            return Outcome("unpickled", "the NPZ loader unpickled an object array")
        problems = demo_problems(demos)
        if problems:
            return Outcome("unstable", "invalid demonstrations accepted: " + "; ".join(problems))
        return Outcome("accepted", f"{demos.n_demos} demos")

    def close(self) -> None:
        import shutil

        shutil.rmtree(self._dir, ignore_errors=True)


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
