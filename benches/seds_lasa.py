"""SEDS on the LASA handwriting data set, shape by shape, for each training objective.

Protocols (DESIGN.md §6):

* ``all``: train on the 7 demonstrations of a shape and evaluate on the same 7: the SEDS error ē
  (Khansari-Zadeh & Billard, T-RO 2011, Eq. 23, :func:`dsmotion.metrics.seds_error`), the swept
  error area (RAS 2014, Eq. 14, mm²), the velocity RMSE at the demonstration points (mm/s), the
  cosine similarity (Ahonen 2018, Algorithm 2), the convergence rate from ``--n-starts`` random
  starts in the 1.5× bounding box (:func:`dsmotion.metrics.convergence_rate`), K, the check's
  repair rounds, the fits tried (``result_.n_candidates``), whether the acceptance check passed
  (``result_.accepted``) and the training time (wall and CPU of ``fit``);
* ``split``: train on demonstrations 0–3, evaluate on 4–6 (and on 0–3): velocity RMSE and the mean
  DTW distance between each reproduction and its demonstration (the LPV-DS evaluation's figures;
  published SEDS: 3.58 / 6.34 mm/s and DTW 2782 / 3954 on train / test), plus ē.

Every model is checked for stability (all A_k + A_kᵀ negative definite) before it is evaluated.
Prints Markdown: per-shape tables and a summary (means over the shapes).

Run: ``python benches/seds_lasa.py [--shapes Angle,Sshape] [--objectives seds_error,likelihood,mse]
[--protocols all,split] [--n-starts 1000] [--option key=value ...]``;
``--schedules serial,default,coarse [--repeats N]`` only times the default fit under the training
schedules of ``learners/seds/schedule.py``, side by side in one process.
It takes several minutes for all 26 single-pattern shapes; the machine's load average is printed,
since on a shared machine it inflates the training times.
"""

from __future__ import annotations

import argparse
import ast
import os
import platform
import sys
import time

import numpy as np
import scipy

from dsmotion import SpeedLimitedDS, metrics
from dsmotion.data import load_lasa, single_pattern_shapes, train_test_split
from dsmotion.learners.seds import OBJECTIVES, SEDS, _blas_single_thread, repair
from dsmotion.learners.seds.fitting import make_problem, minimize_lbfgs
from dsmotion.learners.seds.init import initial_guesses
from dsmotion.learners.seds.training import RateSpec, TrainingSet, training_data


def parse_options(items: list[str]) -> dict:
    out = {}
    for item in items:
        key, _, value = item.partition("=")
        try:
            out[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[key] = value
    return out


def check_stable(model) -> None:
    while isinstance(model, SpeedLimitedDS):  # the learner's default output: SEDS, speed-limited
        model = model.base
    A = np.asarray(model.a)
    worst = float(np.max(np.linalg.eigvalsh(A + np.swapaxes(A, 1, 2))))
    if not worst < 0:
        raise SystemExit(f"unstable model: largest eigenvalue of A_k + A_kᵀ is {worst}")


def fit(demos, objective: str, options: dict):
    learner = SEDS(objective=objective, **options)
    model = learner.fit(demos)
    check_stable(model)
    return model, learner.result_


def run_all(shape: str, objective: str, options: dict, n_starts: int) -> dict:
    demos = load_lasa(shape)
    model, r = fit(demos, objective, options)
    reps = metrics.reproduce(model, demos)
    return {
        "shape": shape,
        "ebar": metrics.seds_error(model, demos),
        "area": metrics.swept_error_area(model, demos, reproductions=reps),
        "vrmse": metrics.velocity_rmse(model, demos),
        "cosine": metrics.cosine_similarity(model, demos),
        "conv": metrics.convergence_rate(model, demos, n_starts=n_starts),
        "K": r.n_components,
        "iters": r.n_iter,
        "repairs": r.convergence_check.get("rounds", 0),
        "fits": r.n_candidates,
        "accepted": float(bool(r.accepted)),
        "wall": r.train_time_s,
        "cpu": r.cpu_time_s,
    }


def run_split(shape: str, objective: str, options: dict, n_starts: int) -> dict:
    demos = load_lasa(shape)
    train, test = train_test_split(demos)
    model, r = fit(train, objective, options)
    rep_train = metrics.reproduce(model, train)
    rep_test = metrics.reproduce(model, test)
    return {
        "shape": shape,
        "ebar_test": metrics.seds_error(model, test),
        "vrmse_train": metrics.velocity_rmse(model, train),
        "vrmse_test": metrics.velocity_rmse(model, test),
        "dtw_train": metrics.dtw_to_demos(model, train, reproductions=rep_train),
        "dtw_test": metrics.dtw_to_demos(model, test, reproductions=rep_test),
        "conv": metrics.convergence_rate(model, demos, n_starts=n_starts),
        "wall": r.train_time_s,
        "cpu": r.cpu_time_s,
    }


ALL_COLUMNS = [
    ("shape", "shape", "{}"),
    ("ebar", "ē", "{:.3f}"),
    ("area", "swept area (mm²)", "{:.0f}"),
    ("vrmse", "vRMSE (mm/s)", "{:.2f}"),
    ("cosine", "cosine", "{:.4f}"),
    ("conv", "conv. (%)", "{:.1%}"),
    ("K", "K", "{}"),
    ("iters", "iters", "{}"),
    ("repairs", "repairs", "{}"),
    ("fits", "fits", "{}"),
    ("accepted", "accepted", "{:.0%}"),
    ("wall", "train (s)", "{:.2f}"),
    ("cpu", "CPU (s)", "{:.2f}"),
]
SPLIT_COLUMNS = [
    ("shape", "shape", "{}"),
    ("ebar_test", "ē test", "{:.3f}"),
    ("vrmse_train", "vRMSE train", "{:.2f}"),
    ("vrmse_test", "vRMSE test", "{:.2f}"),
    ("dtw_train", "DTW train", "{:.0f}"),
    ("dtw_test", "DTW test", "{:.0f}"),
    ("conv", "conv. (%)", "{:.1%}"),
    ("wall", "train (s)", "{:.2f}"),
    ("cpu", "CPU (s)", "{:.2f}"),
]


def table(rows: list[dict], columns) -> str:
    head = "| " + " | ".join(c[1] for c in columns) + " |"
    sep = "|" + "|".join("---" if c[0] == "shape" else "---:" for c in columns) + "|"
    lines = [head, sep]
    for row in rows:
        lines.append("| " + " | ".join(fmt.format(row[key]) for key, _, fmt in columns) + " |")
    mean = {
        key: ("**mean**" if key == "shape" else float(np.mean([r[key] for r in rows])))
        for key, _, _ in columns
    }
    cells = []
    for key, _, fmt in columns:
        if key == "shape":
            cells.append("**mean**")
        elif key in ("K", "iters", "repairs", "fits"):
            cells.append(f"{mean[key]:.1f}")
        else:
            cells.append(fmt.format(mean[key]))
    lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def solver_comparison(shape: str, objective: str, K: int, max_iter: int) -> list[dict]:
    """The same problem (objective, K, data, split initial guess, no regulariser) solved two ways:
    L-BFGS-B on the unconstrained parametrisation (A_k = −(B_kB_kᵀ + εI) + C_k − C_kᵀ), and
    SLSQP with A_k a free matrix under the K constraints λ_max(A_k + A_kᵀ) <= −2ε (gradient
    2 v vᵀ of the top eigenvector v).  Time of the optimisation only."""
    from scipy.optimize import minimize

    from dsmotion.core import SEDSModel

    demos = load_lasa(shape)
    goal = demos.goal
    learner = SEDS(
        n_components=K,
        objective=objective,
        n_restarts=1,
        init="split",
        rate_weight=0.0,
        check_convergence=False,
        max_iter=max_iter,
    )
    p = learner._validate_params()
    X, V, W, segs, _ = training_data(demos, goal, p)
    sx = float(np.sqrt(np.mean((X - X.mean(axis=0)) ** 2)))
    sv = float(np.sqrt(np.mean(V**2)))
    data = TrainingSet(X / sx, V / sv, W, [g / sx for g in segs], RateSpec(None, 0.0, None))
    prob = make_problem(data, K, p)
    p0 = initial_guesses(data, K, np.random.SeedSequence(0), 1, "split", p.reg, p.eps_a)[0][1]
    theta0 = prob.blocks_from_parameters(
        p0["priors"], p0["means"], p0["covariances"], p0["a"], p0["s"]
    )
    d, eps = prob.d, prob.eps_a
    rows = []

    def evaluate(params, name, seconds, value, iters, feasible):
        model = (
            SEDSModel(
                params["priors"],
                sx * params["means"] + goal,
                sx * sx * params["covariances"],
                (sv / sx) * params["a"],
                goal,
            )
            if feasible
            else None
        )
        rows.append(
            {
                "shape": shape,
                "solver": name,
                "J": value,
                "iters": iters,
                "time": seconds,
                "ebar": metrics.seds_error(model, demos) if model is not None else float("nan"),
                "feasible": feasible,
            }
        )

    t = time.perf_counter()
    theta, val, res = minimize_lbfgs(prob, theta0, max_iter, p.tol)
    evaluate(
        prob.parameters(theta),
        "L-BFGS-B, parametrised",
        time.perf_counter() - t,
        val,
        int(res.nit),
        True,
    )

    keep = np.ones(prob.size, dtype=bool)
    keep[prob.slices["B"]] = False
    keep[prob.slices["C"]] = False
    nk = int(keep.sum())

    def split_phi(phi):
        th = np.zeros(prob.size)
        th[keep] = phi[:nk]
        return th, phi[nk:].reshape(K, d, d)

    def fun(phi):
        th, A = split_phi(phi)
        J, g, GA = prob.value_and_grad_free_a(th, A)
        return J, np.concatenate([g[keep], GA.reshape(-1)])

    def cons(phi):
        A = split_phi(phi)[1]
        return -np.linalg.eigvalsh(A + np.swapaxes(A, 1, 2))[:, -1] - 2.0 * eps

    def cons_jac(phi):
        A = split_phi(phi)[1]
        _, U = np.linalg.eigh(A + np.swapaxes(A, 1, 2))
        v = U[:, :, -1]
        J = np.zeros((K, phi.size))
        for k in range(K):
            J[k, nk + k * d * d : nk + (k + 1) * d * d] = (-2.0 * np.outer(v[k], v[k])).reshape(-1)
        return J

    p = prob.parameters(theta0)
    phi0 = np.concatenate([theta0[keep], p["a"].reshape(-1)])
    t = time.perf_counter()
    res = minimize(
        fun,
        phi0,
        jac=True,
        method="SLSQP",
        constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
        options={"maxiter": max_iter, "ftol": 1e-12},
    )
    seconds = time.perf_counter() - t
    th, A = split_phi(res.x)
    q = prob.parameters(th)
    q["a"] = A
    feasible = bool(np.all(np.linalg.eigvalsh(A + np.swapaxes(A, 1, 2)) < 0))
    evaluate(q, "SLSQP, A free + constraints", seconds, float(res.fun), int(res.nit), feasible)
    return rows


def lower_bound(shape: str) -> dict:
    """What any field with xᵀf(x) <= 0 (the SEDS Lyapunov condition, goal at 0) can reach on ē,
    point by point: at a sample moving away from the goal (xᵀẋ > 0) the best such f is a scaled
    projection of ẋ onto the tangent plane {f : xᵀf = 0}; elsewhere f = ẋ (e = 0)."""
    demos = load_lasa(shape)
    X, V = demos.stacked()
    X = X - demos.goal
    keep = np.any(V != 0, axis=1)
    X, V = X[keep], V[keep]
    xv = np.sum(X * V, axis=1)
    away = xv > 0
    P = V - (xv / np.maximum(np.sum(X * X, axis=1), 1e-300))[:, None] * X
    nv = np.linalg.norm(V, axis=1)
    best = np.full(len(X), np.inf)
    for c in np.linspace(0.02, 1.5, 75):
        F = np.where(away[:, None], c * P, V)
        nf = np.linalg.norm(F, axis=1)
        e = np.sqrt(
            0.6 * (1 - np.sum(V * F, axis=1) / (nv * nf + 1e-20)) ** 2
            + 0.4 * np.sum((V - F) ** 2, axis=1) / nv**2
        )
        best = np.minimum(best, e)
    return {"shape": shape, "away": float(np.mean(away)), "bound": float(np.mean(best))}


#: ``--schedules`` variants: the environment each one sets (learners/seds/schedule.py).
SCHEDULES = {
    "serial": {"DSMOTION_SEDS_THREADS": "1"},
    "default": {},
    "coarse": {"DSMOTION_SEDS_SCHEDULE": "coarse"},
    "kernel2": {"DSMOTION_SEDS_KERNEL_THREADS": "2"},
    "screen2": {"DSMOTION_SEDS_SCREEN_THREADS": "2"},
    # the check's RK4 from every start, the further seeds after the first fit: 446c230's schedule
    "old": {"DSMOTION_SEDS_DP_SCREEN": "0", "DSMOTION_SEDS_EARLY": "0"},
    "late": {"DSMOTION_SEDS_EARLY": "0"},
    "raised": {"DSMOTION_SEDS_CANDIDATES": "raised"},
}


def schedule_timing(shapes: list[str], variants: list[str], repeats: int) -> None:
    """Time ``SEDS().fit`` (the defaults, acceptance check included) per shape under each
    schedule of :data:`SCHEDULES`, the variants alternating in this process (the order reversed
    from shape to shape); prints the median per shape, the means, the ratios to the first
    variant, whether each variant's model equals the first's bit for bit, and ē."""
    keys = (
        "DSMOTION_SEDS_THREADS",
        "DSMOTION_SEDS_SCHEDULE",
        "DSMOTION_SEDS_KERNEL_THREADS",
        "DSMOTION_SEDS_SCREEN_THREADS",
        "DSMOTION_SEDS_DP_SCREEN",
        "DSMOTION_SEDS_EARLY",
        "DSMOTION_SEDS_CANDIDATES",
    )
    saved = {k: os.environ.get(k) for k in keys}
    times: dict[str, dict[str, list[float]]] = {v: {} for v in variants}
    print(f"load average at the start: {os.getloadavg()}", flush=True)
    print("| shape | " + " | ".join(f"{v} (s)" for v in variants) + " | same model | ē |")
    print("|---|" + "---:|" * len(variants) + "---|---|")
    for i, shape in enumerate(shapes):
        demos = load_lasa(shape)
        models: dict[str, dict] = {}
        errors: dict[str, float] = {}
        for r in range(repeats):
            for v in variants if (i + r) % 2 == 0 else variants[::-1]:
                for k in keys:
                    os.environ.pop(k, None)
                os.environ.update(SCHEDULES[v])
                repair.DP_SCREEN = os.environ.get("DSMOTION_SEDS_DP_SCREEN", "1") != "0"
                learner = SEDS()
                t = time.perf_counter()
                model = learner.fit(demos)
                times[v].setdefault(shape, []).append(time.perf_counter() - t)
                models[v] = learner._fit_params
                errors[v] = metrics.seds_error(model, demos)
        first = models[variants[0]]
        same = [all(np.array_equal(first[k], models[v][k]) for k in first) for v in variants[1:]]
        med = [float(np.median(times[v][shape])) for v in variants]
        print(
            f"| {shape} | "
            + " | ".join(f"{m:.3f}" for m in med)
            + " | "
            + "/".join("yes" if x else "no" for x in same)
            + " | "
            + "/".join(f"{errors[v]:.4f}" for v in variants)
            + " |",
            flush=True,
        )
    for k, val in saved.items():
        os.environ.pop(k, None)
        if val is not None:
            os.environ[k] = val
    repair.DP_SCREEN = os.environ.get("DSMOTION_SEDS_DP_SCREEN", "1") != "0"
    means = [float(np.mean([np.median(t) for t in times[v].values()])) for v in variants]
    print("| **mean** | " + " | ".join(f"**{m:.3f}**" for m in means) + " | | |")
    print(
        "ratios to "
        + variants[0]
        + ": "
        + ", ".join(f"{v} {means[0] / m:.2f}x" for v, m in zip(variants[1:], means[1:]))
    )
    print(f"load average at the end: {os.getloadavg()}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--shapes",
        default="",
        help="comma-separated LASA shapes (default: the 26 single-pattern ones)",
    )
    ap.add_argument("--objectives", default=",".join(OBJECTIVES))
    ap.add_argument("--protocols", default="all,split")
    ap.add_argument("--n-starts", type=int, default=1000)
    ap.add_argument(
        "--option", action="append", default=[], help="SEDS option key=value (repeatable)"
    )
    ap.add_argument(
        "--solver-comparison",
        action="store_true",
        help="only compare L-BFGS-B (parametrised) with SLSQP (constrained) on --shapes",
    )
    ap.add_argument("--components", type=int, default=16, help="K of --solver-comparison")
    ap.add_argument(
        "--lower-bound",
        action="store_true",
        help="only print, per shape, the fraction of samples moving away from the goal and the "
        "pointwise lower bound on ē of any field with xᵀf <= 0",
    )
    ap.add_argument(
        "--schedules",
        default="",
        help="only time the default fit per shape under these schedules, alternating in one "
        f"process (from {','.join(SCHEDULES)}; e.g. serial,default)",
    )
    ap.add_argument("--repeats", type=int, default=1, help="fits per shape of --schedules")
    args = ap.parse_args(argv)
    shapes = [s for s in args.shapes.split(",") if s] or list(single_pattern_shapes())
    if args.schedules:
        variants = [v for v in args.schedules.split(",") if v]
        if not variants or any(v not in SCHEDULES for v in variants):
            ap.error(f"--schedules: a comma-separated subset of {','.join(SCHEDULES)}")
        schedule_timing(shapes, variants, args.repeats)
        return 0
    objectives = [o for o in args.objectives.split(",") if o]
    protocols = [p for p in args.protocols.split(",") if p]
    options = parse_options(args.option)
    if args.lower_bound:
        rows = [lower_bound(shape) for shape in shapes]
        print("| shape | samples moving away from the goal | lower bound on ē |")
        print("|---|---:|---:|")
        for r in rows:
            print(f"| {r['shape']} | {r['away']:.1%} | {r['bound']:.3f} |")
        print(
            f"| **mean** | {np.mean([r['away'] for r in rows]):.1%} | {np.mean([r['bound'] for r in rows]):.3f} |"
        )
        return 0
    if args.solver_comparison:
        print("| shape | objective | solver | J | iters | time (s) | ē | feasible |")
        print("|---|---|---|---:|---:|---:|---:|---|")
        for objective in objectives:
            for shape in shapes:
                with _blas_single_thread():
                    rows = solver_comparison(
                        shape, objective, args.components, int(options.get("max_iter", 400))
                    )
                for r in rows:
                    print(
                        f"| {shape} | {objective} | {r['solver']} | {r['J']:.4f} | {r['iters']} | {r['time']:.2f} | "
                        f"{r['ebar']:.3f} | {r['feasible']} |",
                        flush=True,
                    )
        return 0
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    print("# SEDS on LASA\n")
    print(
        f"python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
        f"{os.cpu_count()} CPUs, load average at start {load0[0]:.2f} / {load0[1]:.2f} / {load0[2]:.2f}; "
        f"options {options or 'defaults'}; convergence from {args.n_starts} starts.\n"
    )
    summary = []
    for objective in objectives:
        for protocol in protocols:
            rows = []
            for shape in shapes:
                row = (run_all if protocol == "all" else run_split)(
                    shape, objective, options, args.n_starts
                )
                rows.append(row)
                print(
                    f"  {objective:10s} {protocol:5s} {shape:18s} done", file=sys.stderr, flush=True
                )
            cols = ALL_COLUMNS if protocol == "all" else SPLIT_COLUMNS
            print(f"## objective `{objective}`, protocol `{protocol}`\n")
            print(table(rows, cols))
            print()
            summary.append((objective, protocol, rows))
    print("## summary (means over the shapes)\n")
    print(
        "| objective | protocol | ē | swept area | vRMSE | cosine | conv. min | DTW test | train (s) | CPU (s) |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for objective, protocol, rows in summary:

        def m(k: str, rows: list[dict] = rows) -> float:
            return float(np.mean([r[k] for r in rows]))

        conv_min = min(r["conv"] for r in rows)
        if protocol == "all":
            print(
                f"| {objective} | all | {m('ebar'):.3f} | {m('area'):.0f} | {m('vrmse'):.2f} | {m('cosine'):.4f} | "
                f"{conv_min:.1%} | | {m('wall'):.2f} | {m('cpu'):.2f} |"
            )
        else:
            print(
                f"| {objective} | split (test) | {m('ebar_test'):.3f} | | {m('vrmse_test'):.2f} | | {conv_min:.1%} | "
                f"{m('dtw_test'):.0f} | {m('wall'):.2f} | {m('cpu'):.2f} |"
            )
    load1 = os.getloadavg()
    print(
        f"\n{len(shapes)} shapes; total {time.perf_counter() - t0:.0f} s; "
        f"load average at end {load1[0]:.2f} / {load1[1]:.2f} / {load1[2]:.2f}."
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
