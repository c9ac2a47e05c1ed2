"""Argument checks and the step functions shared by the rollouts of :mod:`dsmotion.rollout`."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from dsmotion.errors import InvalidInputError
from dsmotion.learners._box import rk4_step

if TYPE_CHECKING:
    from dsmotion.typing import FloatArray


#: Integration methods accepted by :func:`rollout`.
METHODS = ("rk4", "euler", "adaptive")


FIXED = ("rk4", "euler")


TOL_FRACTION = 1e-3


TINY = 1e-12


# --------------------------------------------------------------------------
# argument checks
# --------------------------------------------------------------------------
def check_model(model: Any) -> None:
    for name in ("velocity", "velocity_batch"):
        if not callable(getattr(model, name, None)):
            raise InvalidInputError(
                f"model must have velocity(x) and velocity_batch(X) methods; {type(model).__name__} has no {name}"
            )


def as_point(x: Any, name: str, d: int | None = None) -> FloatArray:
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


def as_points(X: Any, name: str) -> FloatArray:
    try:
        a = np.array(X, dtype=np.float64, copy=True)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} must be numeric") from None
    if a.ndim != 2 or a.shape[0] == 0 or a.shape[1] == 0:
        raise InvalidInputError(f"{name} must have shape (n, d) with n, d >= 1, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InvalidInputError(f"{name} contains NaN or Inf")
    return a


def check_positive(v: Any, name: str) -> float:
    if isinstance(v, (bool, np.bool_)):
        raise InvalidInputError(f"{name} must be a positive number, got {v!r}")
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} must be a positive number, got {v!r}") from None
    if not (math.isfinite(f) and f > 0):
        raise InvalidInputError(f"{name} must be a positive finite number, got {v!r}")
    return f


def check_steps(n_steps: Any) -> int:
    if (
        isinstance(n_steps, (bool, np.bool_))
        or not isinstance(n_steps, (int, np.integer))
        or n_steps < 0
    ):
        raise InvalidInputError(f"n_steps must be an int >= 0, got {n_steps!r}")
    return int(n_steps)


def check_method(method: Any, allowed: tuple[str, ...]) -> str:
    if method not in allowed:
        raise InvalidInputError(f"method must be one of {allowed}, got {method!r}")
    return str(method)


def check_times(times: Any) -> FloatArray:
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


def check_tol(tol: Any) -> float:
    if isinstance(tol, (bool, np.bool_)):
        raise InvalidInputError(f"tol must be a number >= 0, got {tol!r}")
    try:
        f = float(tol)
    except (TypeError, ValueError):
        raise InvalidInputError(f"tol must be a number >= 0, got {tol!r}") from None
    if not (math.isfinite(f) and f >= 0):
        raise InvalidInputError(f"tol must be a finite number >= 0, got {tol!r}")
    return f


def goal_and_tol(
    goal: Any, tol: Any, X0: FloatArray
) -> tuple[FloatArray | None, FloatArray | None]:
    """Goal (d,) and a per-row tolerance (n,) for starts X0 (n, d)."""
    if goal is None:
        if tol is not None:
            raise InvalidInputError("tol was given without a goal")
        return None, None
    g = as_point(goal, "goal", X0.shape[1])
    if tol is None:
        t = np.maximum(TOL_FRACTION * np.linalg.norm(X0 - g, axis=1), TINY)
    else:
        t = np.full(X0.shape[0], check_tol(tol))
    return g, t


def velocity_fn(model: Any, d: int) -> Callable[[FloatArray], FloatArray]:
    def f(x: FloatArray) -> FloatArray:
        return np.asarray(model.velocity(x), dtype=np.float64)

    return f


def batch_fn(model: Any, d: int) -> Callable[[FloatArray], FloatArray]:
    def f(X: FloatArray) -> FloatArray:
        F = np.asarray(model.velocity_batch(X), dtype=np.float64)
        if F.shape != X.shape:
            raise InvalidInputError(
                f"model.velocity_batch returned shape {F.shape} for input of shape {X.shape}"
            )
        return F

    return f


def explicit_step(
    f: Callable[[FloatArray], FloatArray], x: FloatArray, h: Any, method: str
) -> FloatArray:
    """One explicit step; ``h`` is a scalar or a column (m, 1) for a batch."""
    if method == "euler":
        return x + h * f(x)
    return rk4_step(f, x, h)
