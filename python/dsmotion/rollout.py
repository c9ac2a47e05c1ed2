"""Rollouts (reproductions) of a dynamical system ẋ = f(x).

A model is any :class:`~dsmotion.typing.VectorField` (``velocity(x)`` and
``velocity_batch(X)``).  Three ways to integrate:

* fixed step, ``method="rk4"`` (classical 4th-order Runge-Kutta) or
  ``"euler"`` (explicit Euler)::

      euler:  x_{k+1} = x_k + h f(x_k)
      rk4:    k1 = f(x_k), k2 = f(x_k + h/2 k1), k3 = f(x_k + h/2 k2),
              k4 = f(x_k + h k3),  x_{k+1} = x_k + h/6 (k1 + 2 k2 + 2 k3 + k4)

* ``method="adaptive"``: :func:`scipy.integrate.solve_ivp` (RK45, Dormand-
  Prince) with a terminal event when the goal tolerance is reached;
* time-agnostic stepping along given step lengths (Ahonen 2018, Algorithm 1):
  ``x_{k+1} = x_k + s_k f(x_k)/‖f(x_k)‖``.

Goal and tolerance: with ``goal`` given, a rollout has *reached the goal* once
‖x − goal‖ <= ``tol``; the default ``tol`` is 1e-3 times the start's distance
to the goal.  A state that becomes NaN/Inf ends the rollout (single) or
freezes the row (batch) at its last finite value, never reaching the goal.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from scipy.integrate import solve_ivp

from dsmotion.errors import InvalidInputError

if TYPE_CHECKING:
    from dsmotion.typing import BoolArray, FloatArray, VectorField

__all__ = [
    "METHODS",
    "BatchRollout",
    "Rollout",
    "rollout",
    "rollout_at_times_batch",
    "rollout_batch",
    "time_agnostic_rollout",
    "time_agnostic_rollout_batch",
]

#: Integration methods accepted by :func:`rollout`.
METHODS = ("rk4", "euler", "adaptive")
_FIXED = ("rk4", "euler")
_TOL_FRACTION = 1e-3
_TINY = 1e-12


@dataclass(frozen=True, eq=False)
class Rollout:
    """One integrated trajectory.

    Attributes
    ----------
    times : ndarray, shape (T,)
    positions : ndarray, shape (T, d)
    velocities : ndarray, shape (T, d)
        f(positions), from one ``velocity_batch`` call.
    reached_goal : bool or None
        Whether ‖x − goal‖ <= tol was reached; ``None`` when no goal was given.
    """

    times: FloatArray
    positions: FloatArray
    velocities: FloatArray
    reached_goal: bool | None

    @property
    def n_points(self) -> int:
        """Number of samples T."""
        return int(self.times.shape[0])

    @property
    def final(self) -> FloatArray:
        """Last position, shape (d,)."""
        return self.positions[-1]


class BatchRollout(NamedTuple):
    """Result of :func:`rollout_batch` (unpacks as ``positions, reached``).

    Attributes
    ----------
    positions : ndarray, shape (n, n_steps + 1, d)
        Row i is the trajectory from ``X0[i]``; rows frozen after reaching the
        goal (or diverging) repeat their last state.
    reached : ndarray of bool, shape (n,), or None
        Which rows reached the goal tolerance; ``None`` when no goal was given.
    """

    positions: FloatArray
    reached: BoolArray | None


# --------------------------------------------------------------------------
# argument checks
# --------------------------------------------------------------------------
def _check_model(model: Any) -> None:
    for name in ("velocity", "velocity_batch"):
        if not callable(getattr(model, name, None)):
            raise InvalidInputError(
                f"model must have velocity(x) and velocity_batch(X) methods; {type(model).__name__} has no {name}"
            )


def _as_point(x: Any, name: str, d: int | None = None) -> FloatArray:
    try:
        a = np.array(x, dtype=np.float64, copy=True)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} must be numeric") from None
    if a.ndim != 1 or a.shape[0] == 0:
        raise InvalidInputError(f"{name} must have shape (d,), got {a.shape}")
    if d is not None and a.shape[0] != d:
        raise InvalidInputError(f"{name} must have shape ({d},), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InvalidInputError(f"{name} contains NaN or Inf")
    return a


def _as_points(X: Any, name: str) -> FloatArray:
    try:
        a = np.array(X, dtype=np.float64, copy=True)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} must be numeric") from None
    if a.ndim != 2 or a.shape[0] == 0 or a.shape[1] == 0:
        raise InvalidInputError(f"{name} must have shape (n, d) with n, d >= 1, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InvalidInputError(f"{name} contains NaN or Inf")
    return a


def _check_positive(v: Any, name: str) -> float:
    if isinstance(v, (bool, np.bool_)):
        raise InvalidInputError(f"{name} must be a positive number, got {v!r}")
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} must be a positive number, got {v!r}") from None
    if not (math.isfinite(f) and f > 0):
        raise InvalidInputError(f"{name} must be a positive finite number, got {v!r}")
    return f


def _check_steps(n_steps: Any) -> int:
    if (
        isinstance(n_steps, (bool, np.bool_))
        or not isinstance(n_steps, (int, np.integer))
        or n_steps < 0
    ):
        raise InvalidInputError(f"n_steps must be an int >= 0, got {n_steps!r}")
    return int(n_steps)


def _check_method(method: Any, allowed: tuple[str, ...]) -> str:
    if method not in allowed:
        raise InvalidInputError(f"method must be one of {allowed}, got {method!r}")
    return str(method)


def _check_times(times: Any) -> FloatArray:
    try:
        t = np.array(times, dtype=np.float64, copy=True)
    except (TypeError, ValueError):
        raise InvalidInputError("times must be numeric") from None
    if t.ndim != 1 or t.shape[0] == 0:
        raise InvalidInputError(f"times must have shape (T,) with T >= 1, got {t.shape}")
    if not np.all(np.isfinite(t)):
        raise InvalidInputError("times contain NaN or Inf")
    if not np.all(np.diff(t) > 0):
        raise InvalidInputError("times must be strictly increasing")
    return t


def _check_tol(tol: Any) -> float:
    if isinstance(tol, (bool, np.bool_)):
        raise InvalidInputError(f"tol must be a number >= 0, got {tol!r}")
    try:
        f = float(tol)
    except (TypeError, ValueError):
        raise InvalidInputError(f"tol must be a number >= 0, got {tol!r}") from None
    if not (math.isfinite(f) and f >= 0):
        raise InvalidInputError(f"tol must be a finite number >= 0, got {tol!r}")
    return f


def _goal_and_tol(
    goal: Any, tol: Any, X0: FloatArray
) -> tuple[FloatArray | None, FloatArray | None]:
    """Goal (d,) and a per-row tolerance (n,) for starts X0 (n, d)."""
    if goal is None:
        if tol is not None:
            raise InvalidInputError("tol was given without a goal")
        return None, None
    g = _as_point(goal, "goal", X0.shape[1])
    if tol is None:
        t = np.maximum(_TOL_FRACTION * np.linalg.norm(X0 - g, axis=1), _TINY)
    else:
        t = np.full(X0.shape[0], _check_tol(tol))
    return g, t


def _velocity_fn(model: Any, d: int) -> Callable[[FloatArray], FloatArray]:
    def f(x: FloatArray) -> FloatArray:
        return np.asarray(model.velocity(x), dtype=np.float64)

    return f


def _batch_fn(model: Any, d: int) -> Callable[[FloatArray], FloatArray]:
    def f(X: FloatArray) -> FloatArray:
        F = np.asarray(model.velocity_batch(X), dtype=np.float64)
        if F.shape != X.shape:
            raise InvalidInputError(
                f"model.velocity_batch returned shape {F.shape} for input of shape {X.shape}"
            )
        return F

    return f


def _step(f: Callable[[FloatArray], FloatArray], x: FloatArray, h: Any, method: str) -> FloatArray:
    """One explicit step; ``h`` is a scalar or a column (m, 1) for a batch."""
    k1 = f(x)
    if method == "euler":
        return x + h * k1
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


# --------------------------------------------------------------------------
# single rollout
# --------------------------------------------------------------------------
def rollout(
    model: VectorField,
    x0: Any,
    dt: float | None = None,
    n_steps: int | None = None,
    t_max: float | None = None,
    method: str = "rk4",
    goal: Any = None,
    tol: float | None = None,
    times: Any = None,
    *,
    rtol: float = 1e-6,
    atol: float = 1e-9,
) -> Rollout:
    """Integrate ẋ = f(x) from ``x0``.

    Parameters
    ----------
    model : VectorField
    x0 : array_like, shape (d,)
        Start.
    dt : float
        Time step (fixed-step methods) or output spacing (``"adaptive"``).
        With ``times`` given it is optional and caps the step: each interval
        of ``times`` is split into ``ceil(Δt/dt)`` equal steps.
    n_steps, t_max : int or float
        Horizon, exactly one of them unless ``times`` is given; ``t_max`` gives
        ``n_steps = ceil(t_max/dt)``.
    method : {"rk4", "euler", "adaptive"}
    goal : array_like, shape (d,), optional
        Stop when ‖x − goal‖ <= tol (the last sample is the first one inside;
        for ``"adaptive"`` it is the event point).  Not with ``times``: there
        all samples are returned and only ``reached_goal`` is set.
    tol : float, optional
        Goal tolerance; default 1e-3 · ‖x0 − goal‖.
    times : array_like, shape (T,), optional
        Return the solution at these strictly increasing times, starting from
        ``x0`` at ``times[0]``.
    rtol, atol : float
        Tolerances of ``solve_ivp`` (``"adaptive"`` only).

    Returns
    -------
    Rollout
        ``times (T,)``, ``positions (T, d)``, ``velocities (T, d)``,
        ``reached_goal``.  Without ``times``, times start at 0.

    Raises
    ------
    InvalidInputError
        Bad shapes, non-finite values, missing or conflicting horizon
        arguments, an unknown method, or a model without the two methods.
    """
    _check_model(model)
    method = _check_method(method, METHODS)
    x = _as_point(x0, "x0")
    d = x.shape[0]
    g, tol_arr = _goal_and_tol(goal, tol, x[None, :])
    tol_f = 0.0 if tol_arr is None else float(tol_arr[0])  # unused without a goal
    f = _velocity_fn(model, d)
    f0 = f(x)
    if f0.shape != (d,):
        raise InvalidInputError(
            f"model.velocity returned shape {f0.shape} for a point of shape ({d},)"
        )

    if times is not None:
        if n_steps is not None or t_max is not None:
            raise InvalidInputError("give either times or n_steps/t_max, not both")
        t = _check_times(times)
        max_step = None if dt is None else _check_positive(dt, "dt")
        if method == "adaptive":
            P = _adaptive(f, x, t, None, 0.0, rtol, atol, max_step)[1]
        else:
            P = _fixed_at_times(f, x, t, method, max_step)
        reached = None if g is None else bool(np.linalg.norm(P[-1] - g) <= tol_f)
        return _finish(model, t[: P.shape[0]], P, reached, d)

    dt_f = _check_positive(dt, "dt") if dt is not None else None
    if dt_f is None:
        raise InvalidInputError("dt is required unless times is given")
    if (n_steps is None) == (t_max is None):
        raise InvalidInputError("give exactly one of n_steps and t_max")
    if n_steps is not None:
        n = _check_steps(n_steps)
    else:
        n = max(int(math.ceil(_check_positive(t_max, "t_max") / dt_f - 1e-9)), 1)
    if method == "adaptive":
        t_eval = dt_f * np.arange(n + 1, dtype=np.float64)
        t_out, P, hit = _adaptive(f, x, t_eval, g, tol_f, rtol, atol, None)
        reached = None if g is None else hit
        return _finish(model, t_out, P, reached, d)

    P = np.empty((n + 1, d))
    P[0] = x
    k = 0
    reached_b = g is not None and float(np.linalg.norm(x - g)) <= tol_f
    with np.errstate(over="ignore", invalid="ignore"):
        while k < n and not reached_b:
            x_new = _step(f, x, dt_f, method)
            if not np.all(np.isfinite(x_new)):
                break
            k += 1
            P[k] = x = x_new
            if g is not None and float(np.linalg.norm(x - g)) <= tol_f:
                reached_b = True
    P = P[: k + 1]
    return _finish(
        model, dt_f * np.arange(k + 1, dtype=np.float64), P, None if g is None else reached_b, d
    )


def _finish(model: Any, t: FloatArray, P: FloatArray, reached: bool | None, d: int) -> Rollout:
    with np.errstate(over="ignore", invalid="ignore"):
        V = _batch_fn(model, d)(P)
    for a in (t, P, V):
        a.setflags(write=False)
    return Rollout(times=t, positions=P, velocities=V, reached_goal=reached)


def _fixed_at_times(
    f: Callable[[FloatArray], FloatArray],
    x: FloatArray,
    t: FloatArray,
    method: str,
    max_step: float | None,
) -> FloatArray:
    P = np.empty((t.shape[0], x.shape[0]))
    P[0] = x
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(t.shape[0] - 1):
            span = t[k + 1] - t[k]
            m = 1 if max_step is None else max(int(math.ceil(span / max_step - 1e-9)), 1)
            h = span / m
            y = x
            for _ in range(m):
                y = _step(f, y, h, method)
            if np.all(np.isfinite(y)):
                x = y
            P[k + 1] = x  # a non-finite step freezes the state (shape kept)
    return P


def _adaptive(
    f: Callable[[FloatArray], FloatArray],
    x: FloatArray,
    t_eval: FloatArray,
    g: FloatArray | None,
    tol: float,
    rtol: float,
    atol: float,
    max_step: float | None,
) -> tuple[FloatArray, FloatArray, bool]:
    """solve_ivp over t_eval; a terminal event at ‖x − g‖ = tol when g given."""
    if t_eval.shape[0] == 1:
        hit = g is not None and float(np.linalg.norm(x - g)) <= tol
        return t_eval.copy(), x[None, :].copy(), hit
    if g is not None and float(np.linalg.norm(x - g)) <= tol:
        return t_eval[:1].copy(), x[None, :].copy(), True

    def rhs(_t: float, y: FloatArray) -> FloatArray:
        return f(y)

    events = None
    if g is not None:

        def reach(_t: float, y: FloatArray) -> float:
            return float(np.linalg.norm(y - g)) - tol

        reach.terminal = True  # type: ignore[attr-defined]
        reach.direction = -1  # type: ignore[attr-defined]
        events = [reach]
    kwargs: dict[str, Any] = {}
    if max_step is not None:
        kwargs["max_step"] = max_step
    with np.errstate(over="ignore", invalid="ignore"):
        sol = solve_ivp(
            rhs,
            (float(t_eval[0]), float(t_eval[-1])),
            x,
            method="RK45",
            t_eval=t_eval,
            events=events,
            rtol=rtol,
            atol=atol,
            **kwargs,
        )
    t_out = np.asarray(sol.t, dtype=np.float64)
    P = np.asarray(sol.y, dtype=np.float64).T
    hit = False
    if g is not None and sol.t_events is not None and len(sol.t_events[0]) > 0:
        hit = True
        te = float(sol.t_events[0][0])
        ye = np.asarray(sol.y_events[0][0], dtype=np.float64)
        if t_out.shape[0] == 0 or te > t_out[-1]:
            t_out = np.append(t_out, te)
            P = np.vstack([P, ye[None, :]])
    if t_out.shape[0] == 0:
        t_out, P = t_eval[:1].copy(), x[None, :].copy()
    finite = np.all(np.isfinite(P), axis=1)
    if not np.all(finite):
        last = int(np.argmin(finite))
        t_out, P = t_out[:last], P[:last]
    return t_out, P, hit


# --------------------------------------------------------------------------
# batch rollouts
# --------------------------------------------------------------------------
def _integrate_batch(
    model: Any,
    X0: FloatArray,
    dt: float,
    n_steps: int,
    method: str,
    g: FloatArray | None,
    tol: FloatArray | None,
    record: bool,
) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Fixed-step batch integration; returns (path or None, final states, reached)."""
    n, d = X0.shape
    f = _batch_fn(model, d)
    X = X0.copy()
    tol_rows = np.zeros(n) if tol is None else tol
    path = np.empty((n, n_steps + 1, d)) if record else np.empty((0, 0, d))
    if record:
        path[:, 0] = X
    if g is not None:
        reached = np.linalg.norm(X - g, axis=1) <= tol_rows
    else:
        reached = np.zeros(n, dtype=bool)
    active = ~reached
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(1, n_steps + 1):
            idx = np.flatnonzero(active)
            if idx.size == 0:
                if record:
                    path[:, k:] = X[:, None, :]
                break
            Y = _step(f, X[idx], dt, method)
            ok = np.all(np.isfinite(Y), axis=1)
            good = idx[ok]
            X[good] = Y[ok]
            active[idx[~ok]] = False  # diverged: frozen at the last finite state
            if g is not None and good.size:
                hit = good[np.linalg.norm(X[good] - g, axis=1) <= tol_rows[good]]
                reached[hit] = True
                active[hit] = False
            if record:
                path[:, k] = X
    return path, X, reached


def rollout_batch(
    model: VectorField,
    X0: Any,
    dt: float,
    n_steps: int,
    method: str = "rk4",
    goal: Any = None,
    tol: float | None = None,
) -> BatchRollout:
    """Integrate many starts at once through ``model.velocity_batch``.

    Parameters
    ----------
    model : VectorField
    X0 : array_like, shape (n, d)
        Starts.
    dt : float
        Time step.
    n_steps : int
        Number of steps (the output has ``n_steps + 1`` samples).
    method : {"rk4", "euler"}
    goal : array_like, shape (d,), optional
        Rows within ``tol`` of it are frozen (no longer evaluated) and marked
        reached.
    tol : float, optional
        Goal tolerance, default 1e-3 times each start's distance to the goal.

    Returns
    -------
    BatchRollout
        ``positions (n, n_steps + 1, d)`` and ``reached (n,)`` (None without a
        goal).  Sample k is at time ``k * dt``.
    """
    _check_model(model)
    method = _check_method(method, _FIXED)
    X = _as_points(X0, "X0")
    dt_f = _check_positive(dt, "dt")
    n = _check_steps(n_steps)
    g, tol_arr = _goal_and_tol(goal, tol, X)
    path, _, reached = _integrate_batch(model, X, dt_f, n, method, g, tol_arr, record=True)
    return BatchRollout(positions=path, reached=None if g is None else reached)


def rollout_at_times_batch(
    model: VectorField,
    X0: Any,
    times_list: list[Any],
    method: str = "rk4",
    max_step: float | None = None,
) -> list[FloatArray]:
    """Integrate N starts, each sampled at its own times, in one batch loop.

    Row i starts at ``X0[i]`` at ``times_list[i][0]``; at step k it advances
    by ``times_list[i][k+1] − times_list[i][k]`` (rows whose times are used up
    stop), so N trajectories of about T samples cost about T (rk4: 4T)
    ``velocity_batch`` calls.  Used for reproductions of demonstrations.

    Parameters
    ----------
    model : VectorField
    X0 : array_like, shape (N, d)
    times_list : list of N arrays, shape (T_i,)
        Strictly increasing.
    method : {"rk4", "euler"}
    max_step : float, optional
        Split step k into ``ceil(max_i Δt_{i,k} / max_step)`` equal sub-steps.

    Returns
    -------
    list of N ndarrays, shape (T_i, d)
        A row whose state turns NaN/Inf keeps its last finite state.
    """
    _check_model(model)
    method = _check_method(method, _FIXED)
    X = _as_points(X0, "X0")
    N, d = X.shape
    if len(times_list) != N:
        raise InvalidInputError(f"times_list has {len(times_list)} entries but X0 has {N} rows")
    ts = [_check_times(t) for t in times_list]
    cap = None if max_step is None else _check_positive(max_step, "max_step")
    lengths = np.array([t.shape[0] for t in ts])
    K = int(lengths.max()) - 1
    H = np.zeros((N, max(K, 0)))
    for i, t in enumerate(ts):
        H[i, : t.shape[0] - 1] = np.diff(t)
    f = _batch_fn(model, d)
    out = [np.empty((t.shape[0], d)) for t in ts]
    for i in range(N):
        out[i][0] = X[i]
    alive = np.ones(N, dtype=bool)
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(K):
            idx = np.flatnonzero((lengths - 1 > k) & alive)
            if idx.size:
                h = H[idx, k][:, None]
                m = 1 if cap is None else max(int(math.ceil(float(h.max()) / cap - 1e-9)), 1)
                Y = X[idx]
                for _ in range(m):
                    Y = _step(f, Y, h / m, method)
                ok = np.all(np.isfinite(Y), axis=1)
                X[idx[ok]] = Y[ok]
                alive[idx[~ok]] = False
            for j in np.flatnonzero(lengths - 1 > k):
                out[j][k + 1] = X[j]
    return out


# --------------------------------------------------------------------------
# time-agnostic stepping (Algorithm 1)
# --------------------------------------------------------------------------
def time_agnostic_rollout(model: VectorField, x0: Any, step_lengths: Any) -> FloatArray:
    """Step along the unit direction of f with given step lengths.

    Ahonen (2018), Algorithm 1: ``x_{k+1} = x_k + s_k f(x_k)/‖f(x_k)‖``, the
    time-agnostic reproduction used by the cumulative error measure.  Where
    f(x_k) = 0 (the algorithm assumes ‖f‖ ≠ 0) the state does not move.

    Parameters
    ----------
    model : VectorField
    x0 : array_like, shape (d,)
    step_lengths : array_like, shape (K,)
        Non-negative, finite (usually ‖q − p‖ of consecutive demo points).

    Returns
    -------
    ndarray, shape (K + 1, d)
        x_0 .. x_K.
    """
    x = _as_point(x0, "x0")
    return time_agnostic_rollout_batch(
        model, x[None, :], np.asarray(step_lengths, dtype=np.float64)[None, :]
    )[0]


def time_agnostic_rollout_batch(model: VectorField, X0: Any, step_lengths: Any) -> FloatArray:
    """:func:`time_agnostic_rollout` for N starts at once.

    Parameters
    ----------
    model : VectorField
    X0 : array_like, shape (N, d)
    step_lengths : array_like, shape (N, K)
        Row i's step lengths; pad shorter rows with zeros (a zero step does
        not move the state).

    Returns
    -------
    ndarray, shape (N, K + 1, d)
    """
    _check_model(model)
    X = _as_points(X0, "X0")
    try:
        S = np.asarray(step_lengths, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidInputError("step_lengths must be numeric") from None
    if S.ndim != 2 or S.shape[0] != X.shape[0]:
        raise InvalidInputError(f"step_lengths must have shape ({X.shape[0]}, K), got {S.shape}")
    if not np.all(np.isfinite(S)) or np.any(S < 0):
        raise InvalidInputError("step_lengths must be finite and >= 0")
    N, d = X.shape
    K = S.shape[1]
    f = _batch_fn(model, d)
    out = np.empty((N, K + 1, d))
    out[:, 0] = X
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(K):
            s = S[:, k]
            idx = np.flatnonzero(s > 0)
            if idx.size:
                F = f(X[idx])
                norm = np.linalg.norm(F, axis=1)
                move = norm > 0
                sel = idx[move]
                X[sel] = X[sel] + (s[sel] / norm[move])[:, None] * F[move]
            out[:, k + 1] = X
    return out
