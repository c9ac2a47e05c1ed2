"""Rust core vs NumPy reference, side by side in one run.

For each evaluator of the issue's list it prints, as a Markdown table:
- Rust inside Rust: ns per single-point call with no Python in the loop (``_time_velocity_ns``);
- Rust from Python: µs per ``model.velocity(x)`` call (the Python call included; the points are
  separate 1-D arrays made beforehand, so NumPy's row views are not timed), and the overhead that
  the Python call adds over the pure-Rust figure (the loop's own ~40 ns per iteration included);
- NumPy reference from Python: µs per ``ref_model.velocity(x)`` call, and the speed-up;
- a batch of 10 000 points: ms for ``velocity_batch`` on each side, and the speed-up (the core splits
  large batches over the machine's cores; ``DSMOTION_NUM_THREADS`` sets the number of threads).

Before/after columns (issue 14), measured side by side in the same run, alternating: "before" is the
path the landed code took (every translation of a chain solved, ``_time_velocity_ns(full=True)``; the
call through the general argument path with a NumPy borrow, ``_velocity_general``; a batch row by row
on one thread, ``_time_batch_ns(xs, "rows")``, for SEDS the structure-of-arrays kernel as landed
before the blocked one, ``_time_batch_ns(xs, "previous")``), "after" the current one (exact
translation skipping, the 1-D float64 fast path, the blocked structure-of-arrays kernel, on a CPU
with AVX2 and FMA compiled for them, split over the threads where the batch is large enough). The
results are the same bit for bit (tests/test_parity.py), but for the SEDS batch, whose AVX2 path's
weights differ from the portable kernel's by an ulp (tests/test_core_fast_paths.py). Below the
table, the SEDS batches in detail: every kernel in the same run, alternating, and the public
``velocity_batch`` (its argument conversion and output array included) against the NumPy twin. The
load average is printed beside the tables.
Correctness is asserted first (the two sides agree to 1e-10), so the timings are of the same maths.

Run: ``python benches/core_vs_numpy.py [--quick]``.
"""

from __future__ import annotations

import argparse
import gc
import os
import statistics
import sys
import time

import numpy as np

import dsmotion.core as core
import dsmotion.reference as ref


def spd(rng, d):
    m = rng.normal(size=(d, d))
    return m @ m.T + 0.1 * np.eye(d)


def stable(rng, d):
    c = rng.normal(size=(d, d))
    return -spd(rng, d) + (c - c.T)


def seds_pair(rng, k, d):
    p = dict(
        priors=rng.uniform(0.1, 1, k),
        means=rng.normal(scale=2, size=(k, d)),
        covariances=np.stack([spd(rng, d) for _ in range(k)]),
        a=np.stack([stable(rng, d) for _ in range(k)]),
        goal=np.zeros(d),
    )
    return core.SEDSModel(**p), ref.SEDSModel(**p)


def diffeo_pair(rng, k, d):
    v = rng.normal(scale=0.5, size=(k, d))
    p = dict(
        centers=rng.normal(size=(k, d)),
        vectors=v,
        rhos=0.9 * core.INVERTIBILITY_BOUND / np.linalg.norm(v, axis=1),
    )
    # end with the Φ(0) = 0 correction (Eq. 3.54) that every diffeomorphic DS needs
    c = ref.TranslationChain(**p).forward(np.zeros(d))
    p = dict(
        centers=np.vstack([p["centers"], c]),
        vectors=np.vstack([p["vectors"], -c]),
        rhos=np.append(p["rhos"], 0.5 * core.INVERTIBILITY_BOUND / np.linalg.norm(c)),
    )
    return (
        core.DiffeomorphicDS(core.TranslationChain(**p), np.zeros(d)),
        ref.DiffeomorphicDS(ref.TranslationChain(**p), np.zeros(d)),
    )


def lmds_pair(rng, n):
    sc, sr = seds_pair(rng, 7, 3)
    g = dict(
        inputs=rng.normal(size=(n, 3)),
        outputs=rng.normal(scale=0.3, size=(n, 4)),
        length_scales=rng.uniform(0.5, 1.5, 3),
        signal_variance=1.0,
        noise_variance=1e-2,
    )
    opts = dict(goal_radius=0.05, blend_width=0.1)
    return (
        core.LMDSModel(sc, core.GaussianProcess(**g), "axis_angle", **opts),
        ref.LMDSModel(sr, ref.GaussianProcess(**g), "axis_angle", **opts),
    )


def per_call(fn, xs, repeats):
    """Median over `repeats` rounds of the mean seconds per call of fn(x) over the rows of xs."""
    samples = []
    for _ in range(repeats):
        t = time.perf_counter()
        for x in xs:
            fn(x)
        samples.append((time.perf_counter() - t) / len(xs))
    return statistics.median(samples)


def once(fn, arg, repeats, budget_s=20.0):
    """Median seconds of fn(arg) over up to `repeats` runs (fewer once `budget_s` is spent)."""
    samples = []
    start = time.perf_counter()
    for _ in range(repeats):
        t = time.perf_counter()
        fn(arg)
        samples.append(time.perf_counter() - t)
        if time.perf_counter() - start > budget_s:
            break
    return statistics.median(samples)


def alternating(fns, arg, repeats):
    """Median seconds per call of each of `fns` over the rows of `arg`, the functions taking turns
    round by round (so a change in the machine's load hits them alike)."""
    samples = [[] for _ in fns]
    for _ in range(repeats):
        for j, fn in enumerate(fns):
            t = time.perf_counter()
            for x in arg:
                fn(x)
            samples[j].append((time.perf_counter() - t) / len(arg))
    return [statistics.median(s) for s in samples]


def batch_times(mc, B, repeats, before_path="rows"):
    """Median ms of the batch before (``before_path``: row by row on one thread, or for SEDS the
    previous kernel) and after (what ``velocity_batch`` runs), alternating."""
    before, after = [], []
    for _ in range(repeats):
        before.append(mc._time_batch_ns(B, before_path) * 1e-6)
        after.append(mc._time_batch_ns(B, "parallel") * 1e-6)
    return statistics.median(before), statistics.median(after)


SEDS_PATHS = ("libm", "previous", "portable", "kernel", "parallel")


def seds_batch_detail(name, mc, mr, B, repeats):
    """One Markdown row: ms of every SEDS batch kernel (``_time_batch_ns``), the public
    ``velocity_batch`` and the NumPy twin, all taking turns round by round, and the speed-ups."""
    samples = {k: [] for k in SEDS_PATHS + ("public", "numpy")}
    for _ in range(repeats):
        for path in SEDS_PATHS:
            samples[path].append(mc._time_batch_ns(B, path) * 1e-6)
        for key, fn in (("public", mc.velocity_batch), ("numpy", mr.velocity_batch)):
            t = time.perf_counter()
            fn(B)
            samples[key].append((time.perf_counter() - t) * 1e3)
    m = {k: statistics.median(v) for k, v in samples.items()}
    cells = " | ".join(f"{m[k]:.3f}" for k in SEDS_PATHS + ("public", "numpy"))
    return (
        f"| {name} | {cells} | {m['numpy'] / m['previous']:.1f}× | {m['numpy'] / m['parallel']:.1f}× "
        f"| {m['numpy'] / m['public']:.1f}× |"
    )


def load_average() -> str:
    try:
        return " ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:  # pragma: no cover
        return "unknown"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repetitions (for CI smoke runs)")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(7)
    lin = (-np.eye(3), np.zeros(3))
    cases = [
        ("linear d=3 (call overhead)", core.LinearDS(*lin), ref.LinearDS(*lin)),
        ("SEDS K=7, d=2", *seds_pair(rng, 7, 2)),
        ("SEDS K=7, d=3", *seds_pair(rng, 7, 3)),
        ("chain K=50, d=3", *diffeo_pair(rng, 50, 3)),
        ("chain K=150, d=3", *diffeo_pair(rng, 150, 3)),
        ("LMDS N=100 over SEDS, d=3", *lmds_pair(rng, 100)),
        ("LMDS N=200 over SEDS, d=3", *lmds_pair(rng, 200)),
    ]
    n_pts = 200 if args.quick else 1000
    rep = 3 if args.quick else 7
    batch_n = 10_000
    load0 = load_average()
    print(
        "| evaluator | Rust in Rust (ns) before / after | Rust from Python (µs) "
        "| Python call adds (µs) before / after | NumPy ref (µs) | speed-up, 1 point "
        "| batch 10k: Rust (ms) before / after | NumPy ref (ms) "
        "| speed-up, batch before / after |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    gc.disable()
    worst = {"point": np.inf, "batch": np.inf}
    overheads = []
    seds_rows = []
    for name, mc, mr in cases:
        d = mc.dim
        X = rng.normal(size=(n_pts, d))
        B = rng.normal(size=(batch_n, d))
        # correctness first (on a part of the batch: the NumPy chain inverse is slow)
        vb = mc.velocity_batch(B[:1000])
        rb = mr.velocity_batch(B[:1000])
        err = np.max(
            np.linalg.norm(vb - rb, axis=1) / np.maximum(np.linalg.norm(rb, axis=1), 1e-300)
        )
        assert err < 1e-10, f"{name}: Rust and NumPy disagree ({err:.2e})"
        calls = max(20_000, 20 * n_pts)
        ns_before, ns_after = [], []
        for _ in range(rep):
            ns_before.append(mc._time_velocity_ns(X, calls=calls, full=True))
            ns_after.append(mc._time_velocity_ns(X, calls=calls))
        rust_b, rust_a = statistics.median(ns_before), statistics.median(ns_after)
        # the rows as separate arrays made beforehand, so the call is timed and not NumPy's
        # making a row view of X per iteration (~20-30 ns on this machine)
        rows = list(X)
        py_general, py_rust = alternating((mc._velocity_general, mc.velocity), rows, rep)
        py_ref = per_call(mr.velocity, rows[: max(50, n_pts // 10)], max(2, rep // 2))
        before_path = "previous" if name.startswith("SEDS") else "rows"
        b_before, b_after = batch_times(mc, B, rep, before_path)
        if name.startswith("SEDS"):
            seds_rows.append(seds_batch_detail(name, mc, mr, B, max(rep, 9)))
        b_ref = once(mr.velocity_batch, B, max(2, rep // 2), budget_s=5.0 if args.quick else 20.0)
        over_b = py_general * 1e6 - rust_b * 1e-3
        over = py_rust * 1e6 - rust_a * 1e-3
        if not name.startswith("linear"):
            worst["point"] = min(worst["point"], py_ref / py_rust)
            worst["batch"] = min(worst["batch"], b_ref * 1e3 / b_after)
        overheads.append((over_b, over))
        print(
            f"| {name} | {rust_b:.0f} / {rust_a:.0f} | {py_rust * 1e6:.2f} "
            f"| {over_b:.2f} / {over:.2f} | {py_ref * 1e6:.1f} | {py_ref / py_rust:.0f}× "
            f"| {b_before:.2f} / {b_after:.2f} | {b_ref * 1e3:.1f} "
            f"| {b_ref * 1e3 / b_before:.1f}× / {b_ref * 1e3 / b_after:.1f}× |"
        )
    gc.enable()
    print(
        "\nSEDS batches of 10 000 points in detail (ms, medians, every column in turn): the kernel "
        "with libm's exp, the previous kernel (before), the blocked kernel's portable path, the "
        "blocked kernel as `velocity_batch` runs it on one thread and with its thread split (after), "
        "the public `velocity_batch` from Python, the NumPy twin\n"
    )
    print(
        "| evaluator | libm | previous | portable | kernel | parallel | public | NumPy "
        "| NumPy / previous | NumPy / parallel | NumPy / public |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for row in seds_rows:
        print(row)
    print()
    med_b = statistics.median(o[0] for o in overheads)
    med_a = statistics.median(o[1] for o in overheads)
    # what the timing loop itself costs per iteration (a call of the builtin id), for scale
    loop_us = per_call(id, list(rng.normal(size=(n_pts, 3))), rep) * 1e6
    print(
        f"load average before: {load0}; after: {load_average()} (os.getloadavg: 1, 5, 15 min)\n"
        f"smallest speed-up: {worst['point']:.0f}× for one point (target ≥ 30×), "
        f"{worst['batch']:.1f}× for a 10k batch (target ≥ 10×); Python-call overhead "
        f"before / after: {overheads[0][0]:.2f} / {overheads[0][1]:.2f} µs on the linear model "
        f"(target ≤ 0.25 µs), median {med_b:.2f} / {med_a:.2f} µs over the rows (on the slow "
        "rows the difference of two noisy timings is not a clean measure); the timing loop "
        f"alone (calling the builtin id): {loop_us:.3f} µs per iteration"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
