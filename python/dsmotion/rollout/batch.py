"""Rollouts of many starts at once through ``velocity_batch`` (fixed step, rows frozen once inside
the goal tolerance or when they diverge), and time-agnostic stepping (Ahonen 2018, Algorithm 1);
see :mod:`dsmotion.rollout`."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from dsmotion.errors import InvalidInputError
from dsmotion.rollout.checks import (
    FIXED,
    as_point,
    as_points,
    batch_fn,
    check_method,
    check_model,
    check_positive,
    check_steps,
    check_times,
    explicit_step,
    goal_and_tol,
)

if TYPE_CHECKING:
    from dsmotion.typing import BoolArray, FloatArray, VectorField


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
# batch rollouts
# --------------------------------------------------------------------------
def integrate_batch(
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
    f = batch_fn(model, d)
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
            Y = explicit_step(f, X[idx], dt, method)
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
    check_model(model)
    method = check_method(method, FIXED)
    X = as_points(X0, "X0")
    dt_f = check_positive(dt, "dt")
    n = check_steps(n_steps)
    g, tol_arr = goal_and_tol(goal, tol, X)
    path, _, reached = integrate_batch(model, X, dt_f, n, method, g, tol_arr, record=True)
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
    check_model(model)
    method = check_method(method, FIXED)
    X = as_points(X0, "X0")
    N, d = X.shape
    if len(times_list) != N:
        raise InvalidInputError(f"times_list has {len(times_list)} entries but X0 has {N} rows")
    ts = [check_times(t) for t in times_list]
    cap = None if max_step is None else check_positive(max_step, "max_step")
    lengths = np.array([t.shape[0] for t in ts])
    K = int(lengths.max()) - 1
    H = np.zeros((N, max(K, 0)))
    for i, t in enumerate(ts):
        H[i, : t.shape[0] - 1] = np.diff(t)
    f = batch_fn(model, d)
    return _step_at_times(f, X, lengths, H, method, cap)


def _step_at_times(
    f: Any, X: FloatArray, lengths: Any, H: FloatArray, method: str, cap: float | None
) -> list[FloatArray]:
    """The loop of :func:`rollout_at_times_batch`: row i takes the steps ``H[i, :lengths[i]-1]``
    (all rows at once while every row has steps left and none has diverged)."""
    N, d = X.shape
    K = H.shape[1]
    steps_left = lengths - 1
    common = int(steps_left.min())  # every row steps up to here, unless one diverges
    every = np.arange(N)
    alive = np.ones(N, dtype=bool)
    path = np.empty((N, K + 1, d))
    path[:, 0] = X
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(K):
            idx = every if k < common and alive.all() else np.flatnonzero((steps_left > k) & alive)
            if idx.size:
                h = H[idx, k][:, None]
                m = 1 if cap is None else max(int(math.ceil(float(h.max()) / cap - 1e-9)), 1)
                Y = X[idx]
                for _ in range(m):
                    Y = explicit_step(f, Y, h / m, method)
                ok = np.isfinite(Y).all(axis=1)
                X[idx[ok]] = Y[ok]
                alive[idx[~ok]] = False
            path[:, k + 1] = X  # a row's samples past its own times are not returned
    return [path[i, :n].copy() for i, n in enumerate(lengths)]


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
    x = as_point(x0, "x0")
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
    check_model(model)
    X = as_points(X0, "X0")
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
    f = batch_fn(model, d)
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
