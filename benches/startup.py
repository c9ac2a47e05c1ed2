"""A process's start-up: the import of ``dsmotion.learners`` and its first fit, in fresh processes.

A user's script, the CLI and every benchmark worker pay both once: the first fit imports what the
learners import lazily (it was where SciPy's signal module, 0.6-1.6 s here, was paid).  The fit is
on two 2-D minimum-jerk strokes given as positions (so velocities are estimated).

    python benches/startup.py [--runs 5] [--methods diffeo,seds] [--baseline-python PATH]

With ``--baseline-python`` (another environment's interpreter, e.g. one built by
``scripts/lasa_equivalence.py --build-only``) the runs of the two alternate, and the table has both.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
from pathlib import Path

CHILD = """
import time; t0 = time.perf_counter()
import sys, warnings, numpy as np
from dsmotion.learners import make_learner
t1 = time.perf_counter()
t = np.linspace(0, 2, 201); s = 10*(t/2)**3 - 15*(t/2)**4 + 6*(t/2)**5
x = [np.c_[(1 - s) * a, (1 - s) * b + 0.1 * np.sin(np.pi * s)] for a, b in ((0.3, 0.1), (0.28, 0.14))]
warnings.simplefilter("ignore")
make_learner(sys.argv[1]).fit(x, dt=0.01)
print(t1 - t0, time.perf_counter() - t1)
"""


def _load() -> str:
    return Path("/proc/loadavg").read_text().split()[0] if Path("/proc/loadavg").exists() else "?"


def _run(python: str, method: str) -> tuple[float, float]:
    out = subprocess.run(
        [python, "-c", CHILD, method], capture_output=True, text=True, check=True, cwd="/"
    )
    a, b = out.stdout.split()
    return float(a), float(b)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--methods", default="diffeo,seds")
    ap.add_argument("--baseline-python", default=None)
    args = ap.parse_args(argv)
    pythons = {"this": sys.executable}
    if args.baseline_python:
        pythons = {"baseline": args.baseline_python, **pythons}
    start = _load()
    rows: dict[tuple[str, str], list[tuple[float, float]]] = {}
    for method in args.methods.split(","):
        for _ in range(args.runs):
            for name, py in pythons.items():
                rows.setdefault((method, name), []).append(_run(py, method))
    print(f"load average (1 min) {start} at the start, {_load()} at the end; {args.runs} runs each")
    print()
    print(
        "| method | environment | import (median) | first fit (median) | sum, range | sum (median) |"
    )
    print("|---|---|---:|---:|---:|---:|")
    for (method, name), r in rows.items():
        sums = [a + b for a, b in r]
        print(
            f"| {method} | {name} | {statistics.median(a for a, _ in r):.2f} s "
            f"| {statistics.median(b for _, b in r):.2f} s | {min(sums):.2f}–{max(sums):.2f} s "
            f"| {statistics.median(sums):.2f} s |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
