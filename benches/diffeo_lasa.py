"""Diffeomorphic DS on the LASA handwriting set ("all" protocol): the fast diffeomorphic-matching
heuristic and its cosine-similarity refinement, per shape.

Prints a Markdown table (one row per shape and method) and a summary:

* training time (the heuristic: median of ``--repeats`` fits after one warm-up fit);
* mean normalized cosine similarity (Ahonen 2018, Algorithm 2), SEDS error ē (T-RO 2011, Eq. 23),
  swept error area (RAS 2014, Eq. 14, mm²);
* stability checks: max ρ‖v‖/(e^{1/2}/√2), ‖Φ(0)‖, min det J_Φ on a 60^d grid over 1.5× the bounding
  box (at the grid points and at their latent images), and the fraction of ``--n-starts`` random starts
  in that box that reach the goal (:func:`dsmotion.metrics.convergence_rate`, ``--n-steps`` RK4 steps
  over 5× the longest demonstration, again with 4× the steps where some starts miss);
* ē and SEA of the same chain with the learned speed profile (``learner.with_speed(demos, "learned")``),
  and, for the refined model, its convergence too.

Usage::

    python benches/diffeo_lasa.py                      # all 30 shapes, heuristic + refined
    python benches/diffeo_lasa.py --shapes Angle,Sine  # a few shapes
    python benches/diffeo_lasa.py --no-refine          # heuristic only
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings

import numpy as np

from dsmotion import INVERTIBILITY_BOUND
from dsmotion.data import lasa_shapes, load_lasa
from dsmotion.learners import make_learner
from dsmotion.metrics import (
    convergence_rate,
    cosine_similarity,
    seds_error,
    swept_error_area,
    velocity_rmse,
)


def grid_det_min(model, demos, n: int = 60, box_scale: float = 1.5) -> tuple[float, float]:
    """min det J_Φ at the scaled grid points z and at their latent images Φ⁻¹(z)."""
    lo, hi = demos.bounding_box()
    c, h = 0.5 * (lo + hi), 0.5 * box_scale * (hi - lo)
    axes = [np.linspace(c[i] - h[i], c[i] + h[i], n) for i in range(demos.dim)]
    G = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, demos.dim)
    S = np.asarray(model.params["scaling"], dtype=float)
    Z = (G - np.asarray(model.goal)) @ S.T
    chain = model.chain
    d_z = float(np.min(chain.jacobian_determinant_batch(Z)))
    d_y = float(np.min(chain.jacobian_determinant_batch(np.asarray(chain.inverse_batch(Z)))))
    return d_z, d_y


def run_one(name: str, method: str, args) -> dict:
    demos = load_lasa(name)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        learner = make_learner(method)
        t0 = time.perf_counter()
        model = learner.fit(demos)
        fit_s = time.perf_counter() - t0
        if method == "diffeo":
            times = []
            for _ in range(args.repeats):
                learner = make_learner(method)
                t0 = time.perf_counter()
                model = learner.fit(demos)
                times.append(time.perf_counter() - t0)
            fit_s = statistics.median(times)
    res = learner.result_
    # the model is SpeedLimitedDS(SpeedModulatedDS(DiffeomorphicDS)) by default: the chain's checks
    # are on the diffeomorphic DS itself
    diffeo = learner.diffeo_model_
    chain = diffeo.chain
    d_z, d_y = grid_det_min(diffeo, demos)
    row = {
        "shape": name,
        "method": method,
        "fit_s": fit_s,
        "K": res.n_translations,
        "cos": cosine_similarity(model, demos),
        "seds": seds_error(model, demos),
        "sea": swept_error_area(model, demos),
        "ratio": chain.max_bound_ratio() / INVERTIBILITY_BOUND,
        "phi0": float(np.linalg.norm(chain.forward(np.zeros(demos.dim)))),
        "det": min(d_z, d_y),
        "conv": _conv(model, demos, args),
        "vrmse": velocity_rmse(model, demos),
        "accepted": bool(res.accepted),
        "seds_own": seds_error(diffeo, demos),
        "vrmse_own": velocity_rmse(diffeo, demos),
        "warn": "; ".join(sorted({str(w.message).split(":")[0] for w in caught})),
    }
    # the same chain with the learned speed profile (Def. 2.18)
    fast = learner.with_speed(demos, "learned")
    row["seds_speed"] = seds_error(fast, demos)
    row["sea_speed"] = swept_error_area(fast, demos)
    row["conv_speed"] = (
        _conv(fast, demos, args) if method == "diffeo_refined" or args.no_refine else float("nan")
    )
    return row


def _conv(model, demos, args) -> float:
    """Convergence rate with ``--n-steps`` RK4 steps; where some starts miss the goal, again with 4x the
    steps (a fixed-step integrator can stall on a strongly bent field, the flow itself cannot)."""
    if not args.n_starts:
        return float("nan")
    rate = convergence_rate(model, demos, n_starts=args.n_starts, n_steps=args.n_steps)
    if rate < 1.0:
        rate = convergence_rate(model, demos, n_starts=args.n_starts, n_steps=4 * args.n_steps)
    return rate


def _pct(x: float) -> str:
    return "–" if x != x else f"{100 * x:.1f} %"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument(
        "--shapes", default="", help="comma-separated LASA shape names (default: all 30)"
    )
    p.add_argument("--no-refine", action="store_true", help="only the heuristic")
    p.add_argument("--repeats", type=int, default=3, help="timed heuristic fits per shape (median)")
    p.add_argument(
        "--n-starts", type=int, default=1000, help="random starts of the convergence test (0: skip)"
    )
    p.add_argument(
        "--n-steps",
        type=int,
        default=500,
        help="RK4 steps of the convergence test (4x as many where starts miss at first)",
    )
    args = p.parse_args(argv)
    shapes = [s for s in args.shapes.split(",") if s] or list(lasa_shapes())
    methods = ["diffeo"] if args.no_refine else ["diffeo", "diffeo_refined"]
    rows = []
    print(
        "| shape | method | fit | K | cos sim | ē | SEA (mm²) | ē, learned speed | SEA, learned speed | "
        "max ρ‖v‖/B | ‖Φ(0)‖ | min det J | converged | converged, learned speed | note |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    for name in shapes:
        for method in methods:
            r = run_one(name, method, args)
            rows.append(r)
            fit = f"{r['fit_s'] * 1e3:.0f} ms" if r["fit_s"] < 1 else f"{r['fit_s']:.1f} s"
            print(
                f"| {r['shape']} | {r['method']} | {fit} | {r['K']} | {r['cos']:.4f} | {r['seds']:.3f} | "
                f"{r['sea']:.0f} | {r['seds_speed']:.3f} | {r['sea_speed']:.0f} | {r['ratio']:.3f} | "
                f"{r['phi0']:.1e} | {r['det']:.2e} | {_pct(r['conv'])} | {_pct(r['conv_speed'])} | {r['warn']} |",
                flush=True,
            )
    print()
    print(
        "| method | shapes | mean fit | max fit | mean cos sim | mean cos sim (26 single) | mean ē | mean SEA | "
        "mean ē, learned speed | mean SEA, learned speed | all converged | max ρ‖v‖/B | min det J |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    single = set(lasa_shapes()[:26])
    for method in methods:
        rs = [r for r in rows if r["method"] == method]
        sg = [r["cos"] for r in rs if r["shape"] in single]
        convs = [r["conv"] for r in rs] + [
            r["conv_speed"] for r in rs if r["conv_speed"] == r["conv_speed"]
        ]
        conv_all = all(c == 1.0 for c in convs)
        print(
            f"| {method} | {len(rs)} | {np.mean([r['fit_s'] for r in rs]) * 1e3:.0f} ms | "
            f"{np.max([r['fit_s'] for r in rs]) * 1e3:.0f} ms | {np.mean([r['cos'] for r in rs]):.4f} | "
            f"{np.mean(sg) if sg else float('nan'):.4f} | {np.mean([r['seds'] for r in rs]):.3f} | "
            f"{np.mean([r['sea'] for r in rs]):.0f} | {np.mean([r['seds_speed'] for r in rs]):.3f} | "
            f"{np.mean([r['sea_speed'] for r in rs]):.0f} | {'yes' if conv_all else 'NO'} | "
            f"{max(r['ratio'] for r in rs):.3f} | {min(r['det'] for r in rs):.2e} |"
        )
    print()
    print(
        "| method | mean vRMSE | mean ē, own speed (speed=None) | mean vRMSE, own speed | accepted |"
    )
    print("|---|---:|---:|---:|---:|")
    for method in methods:
        rs = [r for r in rows if r["method"] == method]
        print(
            f"| {method} | {np.mean([r['vrmse'] for r in rs]):.2f} | {np.mean([r['seds_own'] for r in rs]):.3f} | "
            f"{np.mean([r['vrmse_own'] for r in rs]):.2f} | {sum(r['accepted'] for r in rs)}/{len(rs)} |"
        )
    if not args.no_refine:
        h = {r["shape"]: r["cos"] for r in rows if r["method"] == "diffeo"}
        better = sum(
            1 for r in rows if r["method"] == "diffeo_refined" and r["cos"] > h[r["shape"]]
        )
        print()
        print(f"The refinement raised the cosine similarity on {better} of {len(h)} shapes.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
