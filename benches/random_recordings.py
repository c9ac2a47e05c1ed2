"""Random recording sets a user might bring, fitted by every learner and judged like the unseen
suite (``benches/unseen_suite.py``: arrival from the true starts within 2x the motion duration,
random starts, speed, shape).

Each set draws its dimension (2 or 3), unit (m or mm), rate (30 Hz to 1 kHz), number of
demonstrations (1, 2, 3 or 5), rests before and after (0-1.5 s), white noise (0, 0.2, 1 or 2 % of
the extent), extent (0.1-0.6 m) and, per demonstration, a minimum-jerk reach through a via point
from a start in a cone about one direction (0.8-4 s).  Seeded: set ``k`` of ``--seed S`` is always
the same data.  Prints one line a cell and, last, the count of each verdict; cells that break the
promise (``SILENT``, ``poor-shape``, ``BUG``) and false alarms (``shape-warned-ok``) are marked.

Run: ``python benches/random_recordings.py --seed 1000 --sets 12`` (about 4 minutes here).
"""

from __future__ import annotations

import argparse
import collections
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import unseen_suite
from unseen_cases import Case, _case, _segment

LEARNERS = ["linear", "seds", "diffeo", "diffeo_refined", "lmds", "lmds_diffeo"]
#: Verdicts that keep the promise (the user is told, or the model is good).
KEPT = {"good", "warned", "warned-ok", "poor-shape-warned", "typed-error", "borderline-shape"}


def make_set(seed: int) -> tuple[Case, dict]:
    """Random set ``seed`` (module docstring) and what was drawn."""
    rng = np.random.default_rng(seed)
    d = int(rng.choice([2, 3]))
    unit = float(rng.choice([1.0, 1000.0]))
    rate = float(rng.choice([30, 60, 100, 250, 500, 1000]))
    n = int(rng.choice([1, 2, 3, 5]))
    noise = float(rng.choice([0, 0.002, 0.01, 0.02]))
    rest0, rest1 = float(rng.uniform(0, 1.5)), float(rng.uniform(0, 1.5))
    goal = rng.uniform(-0.3, 0.6, d)
    ext = float(rng.uniform(0.1, 0.6))
    axis = rng.normal(0, 1, d)
    axis /= np.linalg.norm(axis)
    paths, motion = [], []
    for _ in range(n):
        u = axis + rng.normal(0, 0.4, d)
        s = goal + ext * u / np.linalg.norm(u)
        via = 0.5 * (s + goal) + rng.normal(0, 0.15 * ext, d)
        T = float(rng.uniform(0.8, 4.0))
        t, x, v = _segment(s, goal, [via], [0.5], T=T, rate=rate, rest0=rest0, rest1=rest1)
        paths.append((t, unit * x, unit * v))
        motion.append(T)
    data = [x + rng.normal(0, noise * ext * unit, x.shape) for _, x, _ in paths]
    name = f"r{seed}_d{d}_{'mm' if unit > 1 else 'm'}_{int(rate)}Hz_n{n}_noise{noise}"
    drawn = {"d": d, "unit": unit, "rate": rate, "n": n, "noise": noise, "ext": ext}
    return _case(name, "random", paths, motion, data=data, kw={"dt": 1.0 / rate}), drawn


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--sets", type=int, default=12)
    ap.add_argument("--methods", default=",".join(LEARNERS))
    args = ap.parse_args(argv)
    counts: collections.Counter[str] = collections.Counter()
    for k in range(args.sets):
        case, _ = make_set(args.seed + k)
        for m in args.methods.split(","):
            t0 = time.time()
            row = unseen_suite.run_cell(m, case, timeout=300)
            v = row["verdict"]
            counts[v] += 1
            mark = "" if v in KEPT else "  <<<"
            note = (row.get("error") or "; ".join(row.get("fails", [])))[:120]
            dtw = row.get("dtw_per_pt")
            dtw_s = "—" if dtw is None else f"{dtw:.3f}"
            print(
                f"{case.name:34s} {m:15s} {v:18s} {time.time() - t0:6.1f} s  DTW/pt {dtw_s} "
                f"{note}{mark}",
                flush=True,
            )
    print("verdicts:", dict(sorted(counts.items())))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
