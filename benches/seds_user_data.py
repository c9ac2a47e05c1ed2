"""SEDS fit time on a user's recordings (benches/unseen_cases.py), with and without the check's
massive-failure rule (``dsmotion.learners.seds.repair.MASSIVE_FAILURE``, docs/seds.md §11,
session 10), side by side in one process: for every repeat, the fit without the rule and the fit
with it, alternately (off-on, then on-off), default options, the acceptance check inside the
time.  Prints a Markdown table with the load average; the models are compared too (the largest
velocity difference at the demonstrations' samples, over the peak speed).

Run::

    python benches/seds_user_data.py [--cases joints_7d,d4,...] [--repeats 2]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import unseen_cases

from dsmotion.learners import make_learner
from dsmotion.learners._base import to_demonstrations
from dsmotion.learners.seds import repair

CASES = ("joints_7d", "d4", "depth_noise_1mm", "opposite_3d", "line_3d", "pick_place_3d")


def _fit(case, massive: float):
    repair.MASSIVE_FAILURE = massive
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = make_learner("seds").fit(case.data, **case.fit_kwargs)
    return time.perf_counter() - t0, model


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cases", default=",".join(CASES))
    p.add_argument("--repeats", type=int, default=2)
    a = p.parse_args()
    on = repair.MASSIVE_FAILURE
    load0 = os.getloadavg()
    rows = []
    for name in a.cases.split(","):
        case = unseen_cases.make(name)
        demos = to_demonstrations(case.data, **case.fit_kwargs)
        X = np.vstack([tr.positions for tr in demos])
        t_off, t_on = [], []
        for r in range(a.repeats):
            order = (2.0, on) if r % 2 == 0 else (on, 2.0)
            for m in order:
                s, model = _fit(case, m)
                (t_off if m == 2.0 else t_on).append(s)
                if m == 2.0:
                    v_off = model.velocity_batch(X)
                else:
                    v_on = model.velocity_batch(X)
        peak = float(np.max(np.linalg.norm(v_off, axis=1)))
        diff = float(np.max(np.linalg.norm(v_on - v_off, axis=1))) / peak
        off, new = statistics.median(t_off), statistics.median(t_on)
        rows.append((name, demos.dim, off, new, off / new, diff))
        print(f"{name}: {off:.2f} s -> {new:.2f} s", file=sys.stderr, flush=True)
    repair.MASSIVE_FAILURE = on
    load1 = os.getloadavg()
    print(f"load average {load0[0]:.2f} (start) / {load1[0]:.2f} (end), {a.repeats} repeats")
    print()
    print("| case | d | without the rule (s) | with it (s) | ratio | max field difference / peak |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, d, off, new, ratio, diff in rows:
        print(f"| {name} | {d} | {off:.2f} | {new:.2f} | {ratio:.2f}× | {diff:.3g} |")


if __name__ == "__main__":
    main()
