"""One rollout of ẋ = f(x) from one start (:func:`rollout`): fixed step, at given times, or
adaptive (:func:`scipy.integrate.solve_ivp`); see :mod:`dsmotion.rollout`."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from dsmotion.errors import InvalidInputError
from dsmotion.rollout.checks import (
    METHODS,
    as_point,
    batch_fn,
    check_method,
    check_model,
    check_positive,
    check_steps,
    check_times,
    explicit_step,
    goal_and_tol,
    velocity_fn,
)

if TYPE_CHECKING:
    from dsmotion.typing import FloatArray, VectorField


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
    check_model(model)
    method = check_method(method, METHODS)
    x = as_point(x0, "x0")
    d = x.shape[0]
    g, tol_arr = goal_and_tol(goal, tol, x[None, :])
    tol_f = 0.0 if tol_arr is None else float(tol_arr[0])  # unused without a goal
    f = velocity_fn(model, d)
    f0 = f(x)
    if f0.shape != (d,):
        raise InvalidInputError(
            f"model.velocity returned shape {f0.shape} for a point of shape ({d},)"
        )

    if times is not None:
        if n_steps is not None or t_max is not None:
            raise InvalidInputError("give either times or n_steps/t_max, not both")
        return _rollout_at_times(model, f, x, times, dt, method, g, tol_f, rtol, atol)

    dt_f, n = _horizon(dt, n_steps, t_max)
    if method == "adaptive":
        t_eval = dt_f * np.arange(n + 1, dtype=np.float64)
        t_out, P, hit = _adaptive(f, x, t_eval, g, tol_f, rtol, atol, None)
        reached = None if g is None else hit
        return _finish(model, t_out, P, reached, d)

    return _rollout_fixed(model, f, x, dt_f, n, method, g, tol_f)


def _horizon(dt: Any, n_steps: Any, t_max: Any) -> tuple[float, int]:
    """The step and the number of steps of a fixed-horizon :func:`rollout`."""
    dt_f = check_positive(dt, "dt") if dt is not None else None
    if dt_f is None:
        raise InvalidInputError("dt is required unless times is given")
    if (n_steps is None) == (t_max is None):
        raise InvalidInputError("give exactly one of n_steps and t_max")
    if n_steps is not None:
        return dt_f, check_steps(n_steps)
    return dt_f, max(int(math.ceil(check_positive(t_max, "t_max") / dt_f - 1e-9)), 1)


def _rollout_at_times(
    model: Any,
    f: Callable[[FloatArray], FloatArray],
    x: FloatArray,
    times: Any,
    dt: Any,
    method: str,
    g: FloatArray | None,
    tol_f: float,
    rtol: float,
    atol: float,
) -> Rollout:
    """:func:`rollout` sampled at given ``times`` (``dt`` caps the step)."""
    d = x.shape[0]
    t = check_times(times)
    max_step = None if dt is None else check_positive(dt, "dt")
    if method == "adaptive":
        P = _adaptive(f, x, t, None, 0.0, rtol, atol, max_step)[1]
    else:
        P = _fixed_at_times(f, x, t, method, max_step)
    reached = None if g is None else bool(np.linalg.norm(P[-1] - g) <= tol_f)
    return _finish(model, t[: P.shape[0]], P, reached, d)


def _rollout_fixed(
    model: Any,
    f: Callable[[FloatArray], FloatArray],
    x: FloatArray,
    dt_f: float,
    n: int,
    method: str,
    g: FloatArray | None,
    tol_f: float,
) -> Rollout:
    """:func:`rollout` with ``n`` fixed steps, stopping inside the goal tolerance."""
    d = x.shape[0]
    P = np.empty((n + 1, d))
    P[0] = x
    k = 0
    reached_b = g is not None and float(np.linalg.norm(x - g)) <= tol_f
    with np.errstate(over="ignore", invalid="ignore"):
        while k < n and not reached_b:
            x_new = explicit_step(f, x, dt_f, method)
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
        V = batch_fn(model, d)(P)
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
                y = explicit_step(f, y, h, method)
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
    from scipy.integrate import solve_ivp  # here: a slow import that few runs need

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
