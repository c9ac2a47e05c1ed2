"""SEDS's optimiser: L-BFGS-B (the package's) against a dense BFGS on the same problem, from the
same point: the continuation of a default fit's best screened guess, for each LASA shape
(docs/seds.md §11, session 13).

The default fit (``make_learner("seds").fit``) is run once per shape; its first continuation
problem (``fitting.minimize_lbfgs`` with a budget above 200 iterations: 350 by default, after the
50 of the screening) and starting θ are captured; then L-BFGS-B (``fitting.minimize_lbfgs``, the
package's loop, 20 correction pairs) runs that budget, and the dense BFGS below runs ``--iters``
iterations from the same θ.  Printed: the objective J (slope cap included), its data term, the
evaluations and the seconds of each run, one BLAS thread, with the load average.

The BFGS is Algorithm 6.1 of Nocedal & Wright, *Numerical Optimization* (2nd ed., 2006): the step
along p = −H g by their strong-Wolfe line search (Algorithms 3.5 and 3.6, safeguarded cubic
interpolation Eq. 3.59, c₁ = 1e-4, c₂ = 0.9), the first trial step from the last decrease
(Eq. 3.60), the inverse update of Eq. 6.17 as two rank-one updates (O(n²); θ has
K(1 + 2d + 2d²) = 208 numbers for K = 16 in 2-D), updates with yᵀs ≤ 0 skipped, H₀ = I
(``--scale-h0``: the scaled identity of Eq. 6.20, which did worse here), L-BFGS-B's stopping
tests.  It is not in the package: in the whole pipeline it did not keep the LASA numbers
(docs/seds.md §11, session 13).

Run::

    python benches/seds_optimizers.py [--shapes Angle,...] [--iters 100,150,200] [--scale-h0]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
import warnings
from collections.abc import Callable
from types import SimpleNamespace

import numpy as np

SHAPES = ("Angle", "BendedLine", "CShape", "GShape", "JShape", "Sshape")

Objective = Callable[[np.ndarray], tuple[float, np.ndarray]]

#: Sufficient decrease and curvature constants of the strong Wolfe conditions (N&W Eq. 3.7).
C1, C2 = 1e-4, 0.9
#: Most evaluations of one line search.
MAX_LINE_EVALS = 20
#: Most evaluations in all (SciPy's L-BFGS-B default ``maxfun``).
MAX_EVALS = 15000


def bfgs(
    fun: Objective,
    x0: np.ndarray,
    max_iter: int,
    ftol: float,
    gtol: float,
    scale_h0: bool = False,
    callback: Callable[[int, np.ndarray], None] | None = None,
) -> SimpleNamespace:
    """Minimise ``fun`` (returning J and ∇J) from ``x0`` by dense BFGS, at most
    ``max_iter`` iterations; ``scale_h0``: H₀ = (yᵀs / yᵀy) I (N&W Eq. 6.20) instead of I.
    ``callback(nit, x)`` is called with a copy of every new iterate.
    Returns ``x``, ``fun``, ``nit``, ``nfev``, ``success`` and ``message``, the fields of
    :func:`~dsmotion.learners.seds.lbfgsb.minimize`'s result (a line search that finds no
    acceptable step ends the run at the last iterate, not a success)."""
    x = np.array(x0, dtype=np.float64).ravel()
    f, g = _call(fun, x)
    nfev, nit = 1, 0
    f_prev = f + 0.5 * float(np.linalg.norm(g))  # SciPy's guess of the value before x0
    H: np.ndarray | None = None  # None: the scaled identity of the first step
    message, success = "STOP: TOTAL NO. OF ITERATIONS REACHED LIMIT", False
    while nit < max_iter:
        if not float(np.max(np.abs(g), initial=0.0)) > gtol:
            message, success = "CONVERGENCE: NORM OF PROJECTED GRADIENT <= PGTOL", True
            break
        p = -g if H is None else -(H @ g)
        slope = float(p @ g)
        if not slope < 0:  # not a descent direction (rounding in H): restart from −g
            H, p = None, -g
            slope = -float(g @ g)
        # the first trial step from the last decrease (N&W Eq. 3.60, as SciPy's BFGS), at most 1
        step0 = 1.01 * 2.0 * (f - f_prev) / slope
        step0 = min(1.0, step0) if step0 > 0 and math.isfinite(step0) else 1.0
        found = _line_search(fun, x, f, p, slope, step0)
        nfev += found[4]
        if found[0] is None:
            message = "ABNORMAL_TERMINATION_IN_LNSRCH"
            break
        _, f1, x1, g1, _ = found
        s, y = x1 - x, g1 - g
        sy = float(s @ y)
        if sy > 1e-10 * float(np.linalg.norm(s) * np.linalg.norm(y)):
            if H is None:
                H = np.eye(x.size) * (sy / float(y @ y) if scale_h0 else 1.0)
            _update(H, s, y, sy)
        fall = (f - f1) / max(abs(f), abs(f1), 1.0)
        f_prev, x, f, g = f, x1, f1, g1
        nit += 1
        if callback is not None:
            callback(nit, x.copy())
        if fall <= ftol:
            message, success = "CONVERGENCE: REL_REDUCTION_OF_F_<=_FACTR*EPSMCH", True
            break
        if nfev > MAX_EVALS:
            message = "STOP: TOTAL NO. OF F,G EVALUATIONS EXCEEDS LIMIT"
            break
    return SimpleNamespace(x=x, fun=float(f), nit=nit, nfev=nfev, success=success, message=message)


def _call(fun: Objective, x: np.ndarray) -> tuple[float, np.ndarray]:
    f, g = fun(x.copy())
    return float(f), np.asarray(g, dtype=np.float64).ravel()


def _update(H: np.ndarray, s: np.ndarray, y: np.ndarray, sy: float) -> None:
    """H ← (I − ρ s yᵀ) H (I − ρ y sᵀ) + ρ s sᵀ, ρ = 1/yᵀs (N&W Eq. 6.17), in place, as
    H − ρ (s wᵀ + w sᵀ) + (ρ² yᵀw + ρ) s sᵀ with w = H y (H symmetric)."""
    rho = 1.0 / sy
    w = H @ y
    c = rho * rho * float(y @ w) + rho
    H += np.outer(c * s - rho * w, s)
    H -= rho * np.outer(s, w)


def _line_search(fun: Objective, x: np.ndarray, f0: float, p: np.ndarray, d0: float, a1: float):
    """A step length a along ``p`` that satisfies the strong Wolfe conditions, from ``a1``
    (N&W Algorithm 3.5): ``(a, f, x + a p, g, evaluations)``, or ``(None, …)`` when none is
    found in :data:`MAX_LINE_EVALS` evaluations.  ``d0`` = pᵀ∇J(x) < 0."""
    evals = [0]

    def phi(a: float):
        xa = x + a * p
        fa, ga = _call(fun, xa)
        evals[0] += 1
        return fa, float(ga @ p), xa, ga

    lo = (0.0, f0, d0, x, None)
    a = a1
    first = True
    while evals[0] < MAX_LINE_EVALS:
        fa, da, xa, ga = phi(a)
        cur = (a, fa, da, xa, ga)
        if not math.isfinite(fa) or fa > f0 + C1 * a * d0 or (not first and fa >= lo[1]):
            return _zoom(phi, f0, d0, lo, cur, evals)
        if abs(da) <= -C2 * d0:
            return a, fa, xa, ga, evals[0]
        if da >= 0:
            return _zoom(phi, f0, d0, cur, lo, evals)
        lo, first = cur, False
        a *= 2.0
    return None, f0, x, None, evals[0]


def _zoom(phi, f0: float, d0: float, lo, hi, evals):
    """N&W Algorithm 3.6: shrink the bracket [lo, hi] (each ``(a, f, d, x, g)``; ``lo`` the end
    with the lower value that satisfies sufficient decrease) to a strong-Wolfe step."""
    while evals[0] < MAX_LINE_EVALS:
        a = _cubic(lo, hi)
        fa, da, xa, ga = phi(a)
        cur = (a, fa, da, xa, ga)
        if not math.isfinite(fa) or fa > f0 + C1 * a * d0 or fa >= lo[1]:
            hi = cur
        else:
            if abs(da) <= -C2 * d0:
                return a, fa, xa, ga, evals[0]
            if da * (hi[0] - lo[0]) >= 0:
                hi = lo
            lo = cur
        if abs(hi[0] - lo[0]) <= 1e-12 * max(abs(lo[0]), 1e-300):
            break
    if lo[4] is not None and lo[1] < f0:  # the best step met: sufficient decrease, not curvature
        return lo[0], lo[1], lo[3], lo[4], evals[0]
    return None, f0, lo[3], None, evals[0]


def _cubic(lo, hi) -> float:
    """The minimiser of the cubic interpolating f and f' at both ends (N&W Eq. 3.59), kept at
    least a tenth of the bracket from either end (bisection when it is not defined)."""
    a0, f0, d0 = lo[0], lo[1], lo[2]
    a1, f1, d1 = hi[0], hi[1], hi[2]
    width = a1 - a0
    lo_b, hi_b = min(a0, a1) + 0.1 * abs(width), max(a0, a1) - 0.1 * abs(width)
    if math.isfinite(f1) and math.isfinite(d1) and width != 0:
        e1 = d0 + d1 - 3.0 * (f0 - f1) / (a0 - a1)
        disc = e1 * e1 - d0 * d1
        if disc >= 0:
            e2 = math.copysign(math.sqrt(disc), a1 - a0)
            den = d1 - d0 + 2.0 * e2
            if den != 0:
                a = a1 - (a1 - a0) * (d1 + e2 - e1) / den
                if math.isfinite(a):
                    return min(max(a, lo_b), hi_b)
    return 0.5 * (a0 + a1)


def _captured(shape: str):
    """(problem, θ₀, budget, ftol, slope cap) of the first continuation of a default fit."""
    from dsmotion.data import load_lasa
    from dsmotion.learners import make_learner
    from dsmotion.learners.seds import fitting

    seen: list[tuple] = []
    real = fitting.minimize_lbfgs

    def spy(prob, theta0, max_iter, tol, max_slope=None, scale=None, callback=None):
        if max_iter > 200 and not seen:
            seen.append((prob, theta0.copy(), max_iter, tol, max_slope))
        return real(prob, theta0, max_iter, tol, max_slope, scale, callback)

    fitting.minimize_lbfgs = spy
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            make_learner("seds").fit(load_lasa(shape))
    finally:
        fitting.minimize_lbfgs = real
    return seen[0]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--shapes", default=",".join(SHAPES))
    p.add_argument("--iters", default="100,150,200")
    p.add_argument("--scale-h0", action="store_true")
    a = p.parse_args(argv)
    from threadpoolctl import threadpool_limits

    from dsmotion.learners.seds import fitting

    iters = [int(v) for v in a.iters.split(",")]
    load0 = os.getloadavg()
    print(
        "| shape | L-BFGS-B: iterations, J, data term, evaluations, s | "
        + " | ".join(f"BFGS {k}: J, data term, evaluations, s" for k in iters)
        + " |"
    )
    print("|---|---|" + "---|" * len(iters))
    with threadpool_limits(1):
        for shape in a.shapes.split(","):
            prob, th0, budget, tol, cap = _captured(shape)
            data = prob.data_term()

            def fun(th, prob=prob, cap=cap):
                J, g = prob.value_and_grad(th)
                if cap is not None:
                    r, gr = fitting.slope_penalty(prob, th, cap)
                    J, g = J + r, g + gr
                return J, g

            t = time.perf_counter()
            th, val, res = fitting.minimize_lbfgs(prob, th0, budget, tol, cap)
            cells = [
                f"{budget}, {val:.5f}, {data(th):.5f}, {res.nfev}, {time.perf_counter() - t:.2f}"
            ]
            for k in iters:
                t = time.perf_counter()
                r = bfgs(fun, th0, k, tol, 1e-7, scale_h0=a.scale_h0)
                dt = time.perf_counter() - t
                cells.append(f"{r.fun:.5f}, {data(r.x):.5f}, {r.nfev}, {dt:.2f}")
            print(f"| {shape} | " + " | ".join(cells) + " |", flush=True)
    print(f"\nload average {load0[0]:.2f} at the start, {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
