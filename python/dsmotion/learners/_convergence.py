"""Finite-time convergence checks shared by the learners (SEDS's repair, LMDS's base repair)."""

from __future__ import annotations

import inspect
import math
import os

import numpy as np

from dsmotion import _core
from dsmotion._core import DynamicalSystem
from dsmotion.errors import InvalidInputError

from ._box import EVALUATION_SCALE, KnownBox, rk4_step, scaled_box

__all__ = [
    "InvalidStepBudgetError",
    "arrivals",
    "box_starts",
    "check_max_steps",
    "reach_arrival_times",
    "reach_goal",
]

#: Integrate core models with the core's batch kernels (``_core.integrate_rk4_to_goal``,
#: ``_core.integrate_dp_arrivals``); False: always the NumPy reference implementation below (for
#: parity tests and side-by-side timings).
USE_CORE = True
#: Integrate a diffeomorphic DS under scalar speed layers in its latent coordinates
#: (``_core.integrate_rk4_latent``, ``_core.integrate_dp_latent``: ẏ = −c(x) B y, one chain
#: inverse per row, the same schemes, steps and goal test; ``docs/diffeo.md`` §7); other core
#: models go to the same ``x``-space kernels either way. False: the ``x``-space kernels for every
#: model (the reference, for parity tests and side-by-side timings); ``DSMOTION_LATENT=0`` in the
#: environment sets it False at import (for whole-benchmark comparisons).
USE_LATENT = os.environ.get("DSMOTION_LATENT", "1") != "0"
#: Smallest half-width of the check box per dimension, as a fraction of the data's largest side
#: (before the 1.5× scaling): a flat dimension is still probed 15 % of the extent off the data.
#: No LASA shape has a side below 0.34 of its largest, so LASA's boxes are unchanged.
FLAT_BOX_FRACTION = 0.1


def core_kernels(core: DynamicalSystem):
    """``(rk4, dp)``: the core's batch integrators for the core model ``core``, with the
    signatures of ``_core.integrate_rk4_to_goal`` and ``_core.integrate_dp_arrivals``: the latent
    ones when :data:`USE_LATENT` is set and the model is a diffeomorphic DS under scalar speed
    layers (``_core.latent_form``), else the ``x``-space ones."""
    if USE_LATENT and _core.latent_form(core) is not None:
        return _core.integrate_rk4_latent, _core.integrate_dp_latent
    return _core.integrate_rk4_to_goal, _core.integrate_dp_arrivals


def _core_frame(model):
    """``(core model, centre, scale)`` when ``model`` is a core :class:`DynamicalSystem` (centre
    None) or a view of one in other coordinates exposing ``core_frame()`` (the acceptance check's
    units of the data), when :data:`USE_CORE` is set; else None (the NumPy path)."""
    if not USE_CORE:
        return None
    if isinstance(model, DynamicalSystem):
        return model, None, 1.0
    frame = getattr(model, "core_frame", None)
    return frame() if callable(frame) else None


def box_starts(demos, n: int, rng: np.random.Generator, n_faces: int = 0) -> np.ndarray:
    """``n`` starts uniform in the demonstrations' bounding box scaled 1.5× about its centre (the
    box of :func:`dsmotion.metrics.convergence_rate`), then ``n_faces`` uniform on that box's
    faces, both drawn from ``rng``; those within 1 % of the diagonal of the goal are dropped.

    The far field of a learned DS is often slowest at the box's rim, where a small slow region is
    easy for interior samples to miss (SEDS on LASA LShape: one start of the metric's 1000, 0.7 mm
    inside the top edge, crept at 0.8 mm/s): the face starts are for that.

    A dimension in which the data hardly move (a planar motion in 3-D, a coordinate that only
    carries sensor noise) gets a half-width of at least :data:`FLAT_BOX_FRACTION` of the data's
    largest side before the 1.5× scaling: the demonstrations say nothing about the field off
    their plane, so the check must go there (a SEDS fit of a planar reach whose off-plane rate was
    ten times slower than the motion passed a check that stayed in the plane)."""
    lo, hi = demos.bounding_box()
    diag = float(np.linalg.norm(hi - lo))
    floor = FLAT_BOX_FRACTION * float(np.max(np.asarray(hi) - np.asarray(lo)))
    centre, half = scaled_box(KnownBox(None, (lo, hi)), EVALUATION_SCALE, floor=floor)
    S = centre + half * rng.uniform(-1.0, 1.0, size=(n, demos.dim))
    if n_faces:
        U = rng.uniform(-1.0, 1.0, size=(n_faces, demos.dim))
        U[np.arange(n_faces), rng.integers(0, demos.dim, n_faces)] = rng.choice(
            [-1.0, 1.0], n_faces
        )
        S = np.vstack([S, centre + half * U])
    return S[np.linalg.norm(S - demos.goal, axis=1) > 0.01 * diag]


def reach_goal(model, starts, goal, tol, dt, n_steps, n_samples=8):
    """RK4 from every start (rows frozen once within ``tol`` of ``goal``), ``n_steps`` steps of
    ``dt``: one step for all rows, or one per row (shape (n,)).

    A core model is integrated by the core's kernel (every row on its own, the GIL released;
    a chain model in latent form, :data:`USE_LATENT`); anything else with ``velocity_batch`` by
    :func:`_reach_goal_numpy`, the reference the ``x``-space kernel agrees with to rounding
    (``tests/test_integrate.py``; the latent one to the integrator's accuracy,
    ``tests/test_latent.py``).

    Returns
    -------
    reached : ndarray of bool, shape (n,)
    samples : ndarray, shape (n_failed, n_samples, d)
        Positions of the failed rows at ``n_samples`` evenly spaced times (the last is the end).

    Raises
    ------
    InvalidInputError
        A velocity met on the way is not finite (the field overflows).
    """
    frame = _core_frame(model)
    if frame is None:
        return _reach_goal_numpy(model, starts, goal, tol, dt, n_steps, n_samples)
    core, centre, scale = frame
    h = np.asarray(dt, dtype=np.float64)
    return core_kernels(core)[0](
        core,
        np.asarray(starts, dtype=np.float64),
        np.asarray(goal, dtype=np.float64),
        float(tol),
        h if h.ndim == 1 else float(h),
        int(n_steps),
        int(n_samples),
        centre,
        scale,
    )


def reach_arrival_times(model, starts, goal, tol, horizon, dt, step_tol=None):
    """When each start of the core model ``model`` first comes within ``tol`` of ``goal`` under
    the core's adaptive Dormand–Prince pair (``_core.integrate_dp_arrivals``, first step ``dt``)
    at the reach's local error (``step_tol``; default ``_core.REACH_STEP_TOL``), every row
    allowed ``horizon``: the times (NaN: not by then), or None when the field is not finite on
    the way (the core raises ``InvalidInputError``; the caller falls back to its fixed steps).
    The adaptive reach of the convergence-rate metric and of SEDS's check screen."""
    starts = np.asarray(starts, dtype=np.float64)
    try:
        times = _core.integrate_dp_arrivals(
            model,
            starts,
            np.asarray(goal, dtype=np.float64),
            float(tol),
            np.full(starts.shape[0], float(horizon)),
            float(dt),
            step_tol=_core.REACH_STEP_TOL if step_tol is None else float(step_tol),
        )[0]
    except InvalidInputError:
        return None
    return np.asarray(times)


def _reach_goal_numpy(model, starts, goal, tol, dt, n_steps, n_samples=8):
    """:func:`reach_goal` in NumPy, all rows one RK4 step at a time (the reference)."""
    X = np.array(starts, dtype=np.float64, copy=True)
    reached = np.linalg.norm(X - goal, axis=1) <= tol
    active = np.flatnonzero(~reached)
    at = set(np.linspace(0, n_steps, n_samples + 1).astype(int)[1:].tolist())
    rec = []
    f = model.velocity_batch
    h = np.asarray(dt, dtype=np.float64)
    per_row = h.ndim == 1
    if per_row:
        h = h[:, None]
    for k in range(1, n_steps + 1):
        if active.size == 0:
            break
        Y = rk4_step(f, X[active], h[active] if per_row else dt)
        X[active] = Y
        hit = np.linalg.norm(Y - goal, axis=1) <= tol
        reached[active[hit]] = True
        active = active[~hit]
        if k in at:
            rec.append(X.copy())
    failed = ~reached
    if not failed.any():
        return reached, np.empty((0, n_samples, X.shape[1]))
    while len(rec) < n_samples:
        rec.append(X.copy())
    samples = np.stack([r[failed] for r in rec], axis=1)
    return reached, samples


#: Dormand & Prince (1980) RK5(4)7FM: the stage coefficients a_ij (row i: stage i + 1), the
#: 5th-order weights (equal to the last row: "first same as last") and the error weights b − b̂.
_DP_A = (
    (),
    (1 / 5,),
    (3 / 40, 9 / 40),
    (44 / 45, -56 / 15, 32 / 9),
    (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
    (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
    (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84),
)
_DP_E = (71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40)
#: Largest local error of an accepted step, relative to the row's distance to the goal (at least
#: the goal tolerance; see :func:`arrivals`).
STEP_TOLERANCE = 1e-4


class _SpeedSeen:
    """The largest ‖f‖ met at evaluated points inside a box, and where (for the speed check)."""

    def __init__(self, box) -> None:
        self.box, self.vmax, self.at = box, 0.0, None

    def __call__(self, P: np.ndarray, F: np.ndarray) -> None:
        if self.box is None or P.shape[0] == 0:
            return
        inside = np.all((P >= self.box[0]) & (P <= self.box[1]), axis=1)
        if not inside.any():
            return
        s = np.linalg.norm(F[inside], axis=1)
        s = np.where(np.isfinite(s), s, np.inf)
        j = int(np.argmax(s))
        if s[j] > self.vmax:
            self.vmax, self.at = float(s[j]), P[inside][j].copy()


def _dp_step(f, Y: np.ndarray, k1: np.ndarray, h: np.ndarray, seen: _SpeedSeen):
    """One Dormand-Prince step of every row (its own ``h``, shape (n, 1)): the new states, f at
    them (the next step's k1) and the local error estimate (max-norm per row)."""
    K = np.empty((7, *Y.shape))
    P = np.empty((6, *Y.shape))
    K[0] = k1
    for i in range(1, 7):
        P[i - 1] = Y + h * _weighted(_DP_A[i], K)
        K[i] = f(P[i - 1])
    # the last stage point is the 5th-order solution, so K[6] = f(Y_new)
    seen(P.reshape(-1, Y.shape[1]), K[1:].reshape(-1, Y.shape[1]))
    err = h[:, 0] * np.max(np.abs(_weighted(_DP_E, K)), axis=1)
    return P[5], K[6], err


def _weighted(w, K: np.ndarray) -> np.ndarray:
    """Σ_j w_j K[j], summed in the order of j (as the core's kernel sums it: a BLAS product may
    sum in another order, and the adaptive steps then differ from the kernel's beyond rounding
    on steep fields)."""
    acc = w[0] * K[0]
    for j in range(1, len(w)):
        acc = acc + w[j] * K[j]
    return acc


def _libm_pow(x: np.ndarray, p: float) -> np.ndarray:
    """``x ** p`` by the C library's ``pow``, as the core computes it (NumPy's vectorised power
    differs from it in the last bit for some arguments)."""
    return np.array([math.pow(v, p) for v in x.tolist()], dtype=np.float64)


def _crossing(y0, f0, y1, f1, h, goal, tol) -> np.ndarray:
    """Fraction of the step (in [0, 1]) at which the cubic Hermite interpolant of each row's step
    first comes within ``tol`` of ``goal`` (the row's step ends inside): the first of 17 samples
    inside, refined by linear interpolation of the distance from the sample before it."""
    s = np.linspace(0.0, 1.0, 17)[None, :, None]
    h = h[:, None, None]
    P = (
        (2 * s**3 - 3 * s**2 + 1) * y0[:, None]
        + (s**3 - 2 * s**2 + s) * h * f0[:, None]
        + (-2 * s**3 + 3 * s**2) * y1[:, None]
        + (s**3 - s**2) * h * f1[:, None]
    )
    gap = np.linalg.norm(P - goal, axis=2) - tol
    gap[:, -1] = np.minimum(gap[:, -1], 0.0)
    j = np.argmax(gap <= 0, axis=1)
    s = s[0, :, 0]
    i = np.maximum(j - 1, 0)
    rows = np.arange(gap.shape[0])
    g0, g1 = gap[rows, i], gap[rows, j]
    den = g0 - g1
    w = np.where((j > 0) & (den > 0), g0 / np.where(den > 0, den, 1.0), 0.0)
    return s[i] + np.clip(w, 0.0, 1.0) * (s[j] - s[i])


def arrivals(model, *args, **kwargs):
    """Integrate from every start, each row up to its own horizon, until within ``tol`` of ``goal``
    (the arguments, results and method of :func:`_arrivals_numpy`): by the core's kernel for a
    core model (or a view of one with ``core_frame()``), which agrees with that NumPy reference to
    rounding, and stops the same rows on ``max_steps``; else by it."""
    bound = _ARRIVALS_SIGNATURE.bind(model, *args, **kwargs)
    bound.apply_defaults()
    a = bound.arguments
    frame = _core_frame(model)
    if frame is None:
        return _arrivals_numpy(**a)
    speed_box, max_steps = a["speed_box"], check_max_steps(a["max_steps"])
    core, centre, scale = frame
    box = None
    if speed_box is not None:
        box = tuple(np.asarray(b, dtype=np.float64) for b in speed_box)
    out = core_kernels(core)[1](
        core,
        np.asarray(a["starts"], dtype=np.float64),
        np.asarray(a["goal"], dtype=np.float64),
        float(a["tol"]),
        np.asarray(a["horizons"], dtype=np.float64),
        float(a["dt"]),
        float(a["step_tol"]),
        box,
        centre,
        scale,
        max_steps=max_steps,
        return_steps=True,
    )
    times, final, vmax, vat, _, steps, exhausted, ends = out
    res = (times, final) if speed_box is None else (times, final, vmax, vat)
    return (*res, steps, exhausted, ends) if a["return_steps"] else res


class InvalidStepBudgetError(InvalidInputError):
    """``max_steps`` of :func:`arrivals` is not None or an integer of at least 1."""


def check_max_steps(max_steps):
    """``max_steps`` as an int (or None), or :class:`InvalidStepBudgetError` naming it."""
    if max_steps is None:
        return None
    if isinstance(max_steps, (bool, np.bool_)) or not isinstance(max_steps, (int, np.integer)):
        raise InvalidStepBudgetError(
            f"invalid argument `max_steps`: expected an integer >= 1 or None, got {max_steps!r}"
        )
    if max_steps < 1:
        raise InvalidStepBudgetError(
            f"invalid argument `max_steps`: {int(max_steps)} is not >= 1 (most attempts per row)"
        )
    return int(max_steps)


def _arrivals_numpy(
    model,
    starts,
    goal,
    tol,
    horizons,
    dt,
    speed_box=None,
    step_tol=STEP_TOLERANCE,
    max_steps=None,
    return_steps=False,
):
    """Integrate from every start, each row up to its own horizon, until within ``tol`` of ``goal``.

    The integrator is Dormand & Prince's embedded RK5(4) pair (Hairer, Nørsett & Wanner, *Solving
    ODEs I*, Sec. II.5) with a step per row: a step is accepted when its local error estimate
    (max-norm) is at most ``step_tol`` times the row's distance to the goal (at least ``tol``): a
    relative error, so the steps are finest where a row nears the ball and its arrival time is
    decided (a slow final approach makes that time sensitive to position errors); the next step
    is h·clip(0.9 (allowed/err)^(1/5), 0.2, 5), and no step is shorter than ``dt``/64 (such a
    step is accepted whatever its error).  A step whose result is not finite is retried 4×
    shorter; at the shortest step the row stops there and never arrives.  All rows advance together
    through ``model.velocity_batch`` (6 calls per step for the rows still moving; arrived rows
    drop out), so the cost is that of the slowest row's steps.  A row arrives at the time its
    step's cubic Hermite interpolant first enters the tolerance ball, so a long step does not
    delay the arrival it reports.  Against the check's former fixed-step RK4 it needs fewer
    evaluations in all on fitted LASA and 3-D models (more for SEDS and LMDS), with arrival times
    closer to a 10× finer RK4 reference (``docs/design.md``, "The acceptance check's cost").

    Parameters
    ----------
    model : VectorField
    starts : ndarray, shape (n, d)
    goal : ndarray, shape (d,)
    tol : float
    horizons : ndarray, shape (n,)
        Time allowed to each row (s).
    dt : float
        The first step of every row, and 64× its shortest step (s).
    speed_box : (lo, hi) or None
        Also return the largest ‖f‖ met at the stage points inside this box, and where.
    step_tol : float
        Largest local error of an accepted step, relative to the distance to the goal.
    max_steps : int, optional
        Most attempts (accepted and rejected steps) per row; a row that has used them all before
        it arrives or reaches its horizon stops there and does not arrive (a budget, so that a
        stiff field, whose rows crawl at the shortest step, costs a bounded time).  Without it a
        row makes at most 4⌈max(horizons)/(dt/64)⌉ + 1 attempts.
    return_steps : bool
        Also return ``steps``, ``exhausted`` and ``ends``.

    Returns
    -------
    times : ndarray, shape (n,)
        Arrival time of each row (NaN: not within its horizon).
    final : ndarray, shape (n,)
        Distance to the goal at arrival, or at the horizon (at the last finite state if the
        row went non-finite: such a row never arrives).
    max_speed : float, max_at : ndarray (d,) or None
        Only with ``speed_box``.
    steps : ndarray of int64, shape (n,)
        Only with ``return_steps``: the attempts each row made.
    exhausted : ndarray of bool, shape (n,)
        Only with ``return_steps``: the rows that used up their attempts (``max_steps`` or the
        limit above) before they arrived or reached their horizon.
    ends : ndarray, shape (n, d)
        Only with ``return_steps``: where each row ended.
    """
    max_steps = check_max_steps(max_steps)
    st = _Rows(starts, goal, tol, horizons, dt, step_tol)
    f = model.velocity_batch
    seen = _SpeedSeen(speed_box)
    active = np.flatnonzero(np.isnan(st.times))
    if active.size:
        st.K1[active] = np.asarray(f(st.X[active]))
        seen(st.X[active], st.K1[active])
    steps, exhausted = st.run(f, active, seen, max_steps)
    final = np.linalg.norm(st.X - st.goal, axis=1)
    res = (st.times, final) if speed_box is None else (st.times, final, seen.vmax, seen.at)
    return (*res, steps, exhausted, st.X.copy()) if return_steps else res


class _Rows:
    """The state of :func:`arrivals`: positions, f there, time, next step, arrival per row."""

    def __init__(self, starts, goal, tol, horizons, dt, step_tol) -> None:
        self.X = np.array(starts, dtype=np.float64, copy=True)
        self.goal = np.asarray(goal, dtype=np.float64)
        self.tol, self.dt, self.hmin, self.step_tol = tol, float(dt), dt / 64.0, step_tol
        self.horizons = np.asarray(horizons, dtype=np.float64)
        n = self.X.shape[0]
        self.t, self.h, self.K1 = np.zeros(n), np.full(n, float(dt)), np.zeros_like(self.X)
        self.times = np.full(n, np.nan)
        self.times[np.linalg.norm(self.X - self.goal, axis=1) <= tol] = 0.0

    def run(self, f, active: np.ndarray, seen: _SpeedSeen, max_steps: int | None):
        """Up to ``max_steps`` attempts (and at most 4⌈max(horizons)/hmin⌉ + 1) of every row of
        ``active``: the attempts each row made, and the rows still moving after them (they used
        up their attempts)."""
        max_iter = (
            4 * int(np.ceil(float(self.horizons.max()) / self.hmin)) + 1 if active.size else 0
        )
        if max_steps is not None:
            max_iter = min(max_iter, max_steps)
        steps = np.zeros(self.X.shape[0], dtype=np.int64)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            for _ in range(max_iter):
                if active.size == 0:
                    break
                steps[active] += 1
                active = self.advance(f, active, seen)
        exhausted = np.zeros(self.X.shape[0], dtype=bool)
        exhausted[active] = True
        return steps, exhausted

    def advance(self, f, active: np.ndarray, seen: _SpeedSeen) -> np.ndarray:
        """One step (tried) of every active row; returns the rows still moving."""
        left = self.horizons[active] - self.t[active]
        hh = np.maximum(np.minimum(self.h[active], left), np.minimum(self.hmin, left))
        Y, k1 = self.X[active], self.K1[active]
        Yn, kn, err = _dp_step(f, Y, k1, hh[:, None], seen)
        ok = np.all(np.isfinite(Yn), axis=1) & np.all(np.isfinite(kn), axis=1)
        shortest = hh <= self.hmin * (1.0 + 1e-12)
        # relative to the distance to the goal (at least the tolerance): where a row nears the
        # ball its arrival time is decided, and a slow approach makes it sensitive to errors
        allowed = self.step_tol * np.maximum(np.linalg.norm(Y - self.goal, axis=1), self.tol)
        accept = ok & ((err <= allowed) | shortest)
        grow = np.clip(0.9 * _libm_pow(allowed / err, 0.2), 0.2, 5.0)
        self.h[active] = np.where(ok, hh * grow, 0.25 * hh)  # (grow is NaN only where not ok)
        a = active[accept]
        self.X[a], self.K1[a] = Yn[accept], kn[accept]
        self.t[a] += hh[accept]
        arrived = np.zeros(active.size, dtype=bool)
        arrived[accept] = np.linalg.norm(Yn[accept] - self.goal, axis=1) <= self.tol
        if arrived.any():
            i = np.flatnonzero(arrived)
            frac = _crossing(Y[i], k1[i], Yn[i], kn[i], hh[i], self.goal, self.tol)
            self.times[active[i]] = self.t[active[i]] - (1.0 - frac) * hh[i]
        out_of_time = accept & (self.t[active] >= self.horizons[active] - 1e-9 * self.dt)
        return active[~(arrived | out_of_time | (~ok & shortest))]


_ARRIVALS_SIGNATURE = inspect.signature(_arrivals_numpy)
