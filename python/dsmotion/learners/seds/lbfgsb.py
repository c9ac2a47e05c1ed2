"""L-BFGS-B (Byrd, Lu, Nocedal & Zhu 1995; Zhu, Byrd, Lu & Nocedal 1997) without bounds, driven
here: SciPy's ``setulb`` step by step, the loop of ``scipy.optimize.minimize(method="L-BFGS-B")``
without its ``ScalarFunction`` wrapper.

A SEDS fit spends about a quarter of its optimisation outside the objective, much of it in that
wrapper's per-evaluation copies, comparisons and checks (docs/seds.md §11). :func:`minimize`
asks ``setulb`` for the same points in the same order, so it returns the same iterate, value,
iteration and evaluation counts and message as ``scipy.optimize.minimize`` bit for bit
(``tests/test_seds_precondition.py``). Where SciPy's private interface is not as expected (an
other SciPy version), it falls back to ``scipy.optimize.minimize``.
"""

from __future__ import annotations

from collections.abc import Callable
from types import SimpleNamespace

import numpy as np
from scipy.optimize import minimize as _scipy_minimize

try:  # pragma: no cover - depends on the SciPy version
    from scipy.optimize import _lbfgsb
    from scipy.optimize._lbfgsb_py import status_messages, task_messages

    _HAVE_SETULB = hasattr(_lbfgsb, "setulb")
except ImportError:  # pragma: no cover
    _HAVE_SETULB = False

__all__ = ["LEAN", "minimize"]

#: Drive ``setulb`` here (False: ``scipy.optimize.minimize``, the reference).
LEAN = True

_MAXLS = 20  # SciPy's defaults
_MAXFUN = 15000

Objective = Callable[[np.ndarray], tuple[float, np.ndarray]]


def minimize(
    fun: Objective,
    x0: np.ndarray,
    max_iter: int,
    ftol: float,
    gtol: float,
    maxcor: int,
    callback: Callable[[int, np.ndarray], None] | None = None,
) -> SimpleNamespace:
    """Minimise ``fun`` (returning J and ∇J) from ``x0`` by unbounded L-BFGS-B with SciPy's
    options ``maxiter``, ``ftol``, ``gtol``, ``maxcor``.  Returns ``x``, ``fun``, ``nit``,
    ``nfev``, ``success`` and ``message`` as SciPy's result has them.  ``callback(nit, x)`` is
    called with a copy of every new iterate (it cannot change the run: the same iterates with
    or without it)."""
    if not (LEAN and _HAVE_SETULB):
        return _reference(fun, x0, max_iter, ftol, gtol, maxcor, callback)
    try:
        return _drive(fun, x0, int(max_iter), ftol, gtol, int(maxcor), callback)
    except TypeError:  # pragma: no cover - another setulb signature
        return _reference(fun, x0, max_iter, ftol, gtol, maxcor, callback)


def _reference(fun, x0, max_iter, ftol, gtol, maxcor, callback=None) -> SimpleNamespace:
    options = {"maxiter": int(max_iter), "ftol": ftol, "gtol": gtol, "maxcor": int(maxcor)}
    count = [0]

    def each(x: np.ndarray) -> None:
        count[0] += 1
        if callback is not None:
            callback(count[0], np.array(x, dtype=np.float64))

    res = _scipy_minimize(fun, x0, jac=True, method="L-BFGS-B", options=options, callback=each)
    return SimpleNamespace(
        x=res.x,
        fun=float(res.fun),
        nit=int(res.nit),
        nfev=int(res.nfev),
        success=bool(res.success),
        message=str(res.message),
    )


def _drive(fun, x0, max_iter, ftol, gtol, m, callback=None) -> SimpleNamespace:
    """SciPy's loop (``scipy/optimize/_lbfgsb_py.py``, ``_minimize_lbfgsb``) without bounds."""
    x = np.array(x0, dtype=np.float64).ravel()
    n = x.size
    f, g = fun(x.copy())
    f, g = float(f), np.asarray(g, dtype=np.float64)
    seen, nfev = x.copy(), 1
    nbd = np.zeros(n, np.int32)
    low, up = np.zeros(n), np.zeros(n)
    wa = np.zeros(2 * m * n + 5 * n + 11 * m * m + 8 * m)
    iwa = np.zeros(3 * n, np.int32)
    task, ln_task = np.zeros(2, np.int32), np.zeros(2, np.int32)
    lsave, isave, dsave = np.zeros(4, np.int32), np.zeros(44, np.int32), np.zeros(29)
    factr = ftol / np.finfo(float).eps
    nit = 0
    while True:
        g = g.astype(np.float64)
        _lbfgsb.setulb(
            m, x, low, up, nbd, f, g, factr, gtol, wa, iwa, task, lsave, isave, dsave, _MAXLS,
            ln_task,
        )  # fmt: skip
        if task[0] == 3:  # f and g at x
            if not np.array_equal(x, seen):
                seen = x.copy()
                f, g = fun(x.copy())
                f, g = float(f), np.asarray(g, dtype=np.float64)
                nfev += 1
        elif task[0] == 1:  # a new iterate
            nit += 1
            if callback is not None:
                callback(nit, x.copy())
            if nit >= max_iter:
                task[0], task[1] = 5, 504
            elif nfev > _MAXFUN:
                task[0], task[1] = 5, 502
        else:
            break
    success = task[0] == 4
    message = status_messages[task[0]] + ": " + task_messages[task[1]]
    return SimpleNamespace(x=x, fun=f, nit=nit, nfev=nfev, success=success, message=message)
