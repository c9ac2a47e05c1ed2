#!/usr/bin/env python
"""Fuzz the model-file parser and the CSV / NPZ loaders with millions of mutated files.

Cases come from :mod:`dsmotion._fuzz` (seeds, mutations and the oracle are described there); case
``i`` of seed ``s`` is a deterministic function of ``(s, i)``. Worker processes run chunks of
cases; the parent watches every worker's current case and kills a worker whose case runs longer
than ``--timeout`` seconds (a *hang*), records a worker that dies (a *crash*: a segfault, an
abort, an out-of-memory kill under the ``--memory-mb`` address-space limit), and restarts the rest
of the chunk in a fresh worker.

Examples::

    python scripts/fuzz.py --cases 1000000 --workers 1 --save fuzz-findings
    python scripts/fuzz.py --replay 0:761 --save /tmp/case       # rebuild and rerun one case
    python scripts/fuzz.py --cases 20000 --weights model=0,csv=1,npz=1 --json summary.json

Prints a summary table (cases, findings by category, by target and model type) and exits 1 when
there is any finding.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("RAYON_NUM_THREADS", "1")

import argparse
import json
import multiprocessing as mp
import queue
import resource
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from dsmotion import _fuzz

_COLUMNS = ("cases", "rejected", "accepted") + _fuzz.FINDINGS


def _parse_weights(text: str) -> tuple[float, float, float]:
    w = {"model": 0.0, "csv": 0.0, "npz": 0.0}
    for item in text.split(","):
        key, _, val = item.partition("=")
        if key.strip() not in w:
            raise SystemExit(f"--weights: unknown target {key!r} (model, csv, npz)")
        w[key.strip()] = float(val)
    if sum(w.values()) <= 0:
        raise SystemExit("--weights: at least one weight must be positive")
    return (w["model"], w["csv"], w["npz"])


# ------------------------------------------------------------------------------------- worker
def _worker(
    wid: int,
    fuzzer: _fuzz.Fuzzer,
    tasks: Any,
    results: Any,
    current: Any,
    started: Any,
    chunk_lo: Any,
    chunk_hi: Any,
    memory_mb: int,
) -> None:
    if memory_mb > 0:
        limit = memory_mb * 2**20
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    fuzzer._dir = tempfile.mkdtemp(
        prefix=f"dsmotion-fuzz-w{wid}-", dir="/dev/shm" if os.path.isdir("/dev/shm") else None
    )
    try:
        while True:
            task = tasks.get()
            if task is None:
                return
            lo, hi = task
            chunk_lo[wid], chunk_hi[wid] = lo, hi
            counts: dict[tuple, int] = {}
            findings: list[tuple] = []
            slowest = (0.0, -1)
            for i in range(lo, hi):
                started[wid] = time.monotonic()
                current[wid] = i
                case = fuzzer.make_case(i)
                out = fuzzer.run_case(case)
                key = (case.target, case.kind, out.category)
                counts[key] = counts.get(key, 0) + 1
                if out.seconds > slowest[0]:
                    slowest = (out.seconds, i)
                if out.category == "unstable" or out.is_finding:
                    findings.append(
                        (i, case.target, case.kind, out.category, out.detail, case.mutations)
                    )
            current[wid] = -1
            results.put((wid, lo, hi, counts, findings, slowest))
    finally:
        fuzzer.close()


# ------------------------------------------------------------------------------------- parent
class Runner:
    def __init__(self, args: argparse.Namespace, fuzzer: _fuzz.Fuzzer) -> None:
        self.args = args
        self.fuzzer = fuzzer
        # spawn, not fork: the parent fitted the seed models, and a forked child of a process whose
        # thread pools ran could deadlock; the Fuzzer (seed files only) is pickled to each worker.
        self.ctx = mp.get_context("spawn")
        n = args.workers
        self.tasks = self.ctx.Queue()
        self.results = self.ctx.Queue()
        self.current = self.ctx.Array("q", [-1] * n, lock=False)
        self.started = self.ctx.Array("d", [0.0] * n, lock=False)
        self.chunk_lo = self.ctx.Array("q", [0] * n, lock=False)
        self.chunk_hi = self.ctx.Array("q", [0] * n, lock=False)
        self.procs: list[Any] = [None] * n
        self.counts: dict[tuple, int] = {}
        self.findings: list[tuple] = []
        self.slowest = (0.0, -1)
        self.pending = 0
        self.idle_deaths = 0

    def _spawn(self, wid: int) -> None:
        p = self.ctx.Process(
            target=_worker,
            args=(
                wid,
                self.fuzzer,
                self.tasks,
                self.results,
                self.current,
                self.started,
                self.chunk_lo,
                self.chunk_hi,
                self.args.memory_mb,
            ),
            daemon=True,
        )
        self.current[wid] = -1
        p.start()
        self.procs[wid] = p

    def _requeue(self, lo: int, hi: int) -> None:
        if hi > lo:
            self.tasks.put((lo, hi))
            self.pending += 1

    def _record(self, index: int, category: str, detail: str) -> None:
        case = self.fuzzer.make_case(index)
        key = (case.target, case.kind, category)
        self.counts[key] = self.counts.get(key, 0) + 1
        self.findings.append((index, case.target, case.kind, category, detail, case.mutations))

    def _check_workers(self) -> None:
        now = time.monotonic()
        for wid, p in enumerate(self.procs):
            cur = self.current[wid]
            if p.is_alive():
                if cur >= 0 and now - self.started[wid] > self.args.timeout:
                    p.kill()
                    p.join()
                    self._lost(wid, cur, "hang", f"case ran over {self.args.timeout:g} s")
                continue
            code = p.exitcode
            if cur >= 0:  # died in a case
                self._lost(wid, cur, "crash", f"worker exit code {code}")
            else:  # died outside a case: at start-up (an import failing) or between tasks
                self.idle_deaths += 1
                if self.idle_deaths > 3:
                    raise SystemExit(
                        f"dsmotion fuzz: worker {wid} died outside a case "
                        f"{self.idle_deaths} times (exit code {code}); "
                        "is the package importable?"
                    )
                self._spawn(wid)

    def _lost(self, wid: int, cur: int, category: str, detail: str) -> None:
        lo, hi = self.chunk_lo[wid], self.chunk_hi[wid]
        self.pending -= 1
        self._record(cur, category, detail)
        self._requeue(lo, cur)  # the killed worker's results for [lo, cur) never arrived
        self._requeue(cur + 1, hi)
        self._spawn(wid)

    def run(self) -> float:
        a = self.args
        t0 = time.perf_counter()
        for lo in range(a.start, a.start + a.cases, a.chunk):
            self._requeue(lo, min(lo + a.chunk, a.start + a.cases))
        for wid in range(a.workers):
            self._spawn(wid)
        done = 0
        last = time.perf_counter()
        while self.pending > 0:
            try:
                wid, lo, hi, counts, findings, slowest = self.results.get(timeout=0.25)
            except queue.Empty:
                self._check_workers()
                continue
            self.pending -= 1
            done += hi - lo
            for k, n in counts.items():
                self.counts[k] = self.counts.get(k, 0) + n
            self.findings.extend(findings)
            self.slowest = max(self.slowest, slowest)
            self._check_workers()
            if a.progress and time.perf_counter() - last > 30:
                last = time.perf_counter()
                rate = done / (last - t0)
                nf = sum(1 for f in self.findings if f[3] in _fuzz.FINDINGS)
                print(
                    f"  {done}/{a.cases} cases, {rate:.0f}/s, {nf} findings",
                    file=sys.stderr,
                    flush=True,
                )
        for _ in self.procs:
            self.tasks.put(None)
        for p in self.procs:
            p.join(timeout=5)
            if p.is_alive():
                p.kill()
        return time.perf_counter() - t0


# ------------------------------------------------------------------------------------- report
def summary_rows(counts: dict[tuple, int]) -> list[tuple[str, dict[str, int]]]:
    rows: dict[str, dict[str, int]] = {}
    for (target, kind, cat), n in counts.items():
        label = f"model:{kind}" if target == "model" else target
        for lab in (label, "all"):
            r = rows.setdefault(lab, {c: 0 for c in _COLUMNS})
            r["cases"] += n
            r[cat] += n
    order = sorted(k for k in rows if k != "all") + (["all"] if "all" in rows else [])
    return [(k, rows[k]) for k in order]


def print_table(rows: list[tuple[str, dict[str, int]]]) -> str:
    head = "| input | " + " | ".join(_COLUMNS) + " |"
    lines = [head, "|" + "---|" * (len(_COLUMNS) + 1)]
    for label, r in rows:
        lines.append(f"| {label} | " + " | ".join(str(r[c]) for c in _COLUMNS) + " |")
    return "\n".join(lines)


def _replay_command(fuzzer: _fuzz.Fuzzer, index: int) -> str:
    w = ",".join(f"{t}={x:g}" for t, x in zip(_fuzz.TARGETS, fuzzer.weights))
    return f"python scripts/fuzz.py --replay {fuzzer.seed}:{index} --weights {w}" + (
        " --no-fitted" if not getattr(fuzzer, "fitted", True) else ""
    )


def save_case(fuzzer: _fuzz.Fuzzer, folder: Path, index: int, category: str, detail: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    case = fuzzer.make_case(index)
    stem = f"{category}-seed{fuzzer.seed}-case{index}"
    path = folder / (stem + case.suffix)
    path.write_bytes(case.data)
    (folder / (stem + ".txt")).write_text(
        f"seed {fuzzer.seed} case {index} ({case.target}, {case.kind})\n"
        f"mutations: {case.mutations}\noutcome: {category}: {detail}\n"
        f"replay: {_replay_command(fuzzer, index)}\n"
    )
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--cases", type=int, default=1_000_000, help="number of cases (default 1e6)")
    ap.add_argument("--start", type=int, default=0, help="first case index (default 0)")
    ap.add_argument("--seed", type=int, default=0, help="fuzzing seed (default 0)")
    ap.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    ap.add_argument("--timeout", type=float, default=5.0, help="per-case hang limit, s (default 5)")
    ap.add_argument("--chunk", type=int, default=2000, help="cases per worker task")
    ap.add_argument(
        "--memory-mb",
        type=int,
        default=6144,
        help="address-space limit of a worker, MiB (0: none; default 6144)",
    )
    ap.add_argument(
        "--weights",
        default="model=0.9,csv=0.05,npz=0.05",
        help="share of each target (default model=0.9,csv=0.05,npz=0.05)",
    )
    ap.add_argument("--no-fitted", action="store_true", help="hand-made seed models only")
    ap.add_argument("--save", type=Path, default=None, help="folder for failing inputs")
    ap.add_argument("--json", type=Path, default=None, help="write the summary as JSON")
    ap.add_argument(
        "--replay",
        default=None,
        metavar="SEED:INDEX",
        help="rebuild one case, print it and its outcome",
    )
    ap.add_argument("--quiet", action="store_true", help="no progress lines")
    a = ap.parse_args(argv)
    if a.replay:
        seed_s, _, idx_s = a.replay.partition(":")
        a.seed, index = int(seed_s), int(idx_s)
    t_seed = time.perf_counter()
    fuzzer = _fuzz.Fuzzer(a.seed, fitted=not a.no_fitted, weights=_parse_weights(a.weights))
    seed_secs = time.perf_counter() - t_seed
    if a.replay:
        case = fuzzer.make_case(index)
        print(f"case {a.seed}:{index}: {case.target} ({case.kind}), mutations {case.mutations}")
        print(f"input ({len(case.data)} bytes): {case.data[:600]!r}")
        out = fuzzer.run_case(case)
        print(f"outcome: {out.category} in {out.seconds:.3f} s: {out.detail}")
        if a.save:
            print(f"saved {save_case(fuzzer, a.save, index, out.category, out.detail)}")
        fuzzer.close()
        return 1 if out.is_finding else 0
    a.progress = not a.quiet
    print(
        f"dsmotion fuzz: seed {a.seed}, cases {a.start}..{a.start + a.cases - 1}, "
        f"{a.workers} worker(s), timeout {a.timeout:g} s, seeds built in {seed_secs:.1f} s "
        f"({len(fuzzer.models)} model files of types {', '.join(fuzzer.model_types)}; "
        f"{len(fuzzer.csv_seeds)} CSV, {len(fuzzer.npz_seeds)} NPZ)",
        flush=True,
    )
    runner = Runner(a, fuzzer)
    secs = runner.run()
    rows = summary_rows(runner.counts)
    total = dict(rows)["all"] if rows else {c: 0 for c in _COLUMNS}
    print(
        f"\n{total['cases']} cases in {secs:.0f} s ({total['cases'] / max(secs, 1e-9):.0f}/s); "
        f"slowest case {runner.slowest[0]:.3f} s (index {runner.slowest[1]})\n"
    )
    print(print_table(rows))
    found = [f for f in runner.findings if f[3] in _fuzz.FINDINGS]
    if found:
        print(f"\n{len(found)} findings (first 50):")
        for index, target, kind, cat, detail, muts in found[:50]:
            print(f"  {a.seed}:{index} {target}/{kind} {cat}: {detail[:300]} <- {muts}")
        print(f"replay one: {_replay_command(fuzzer, found[0][0])}")
    if a.save:
        for index, _t, _k, cat, detail, _m in found[:1000]:
            save_case(fuzzer, a.save, index, cat, detail)
        if found:
            print(f"saved {min(len(found), 1000)} failing inputs to {a.save}")
    if a.json:
        a.json.write_text(
            json.dumps(
                {
                    "seed": a.seed,
                    "start": a.start,
                    "cases": total["cases"],
                    "seconds": secs,
                    "workers": a.workers,
                    "timeout": a.timeout,
                    "rows": {k: v for k, v in rows},
                    "findings": [
                        {
                            "index": f[0],
                            "target": f[1],
                            "kind": f[2],
                            "category": f[3],
                            "detail": f[4],
                            "mutations": f[5],
                        }
                        for f in found[:1000]
                    ],
                },
                indent=1,
            )
        )
    fuzzer.close()
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
