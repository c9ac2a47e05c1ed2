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

from dsmotion.rollout.batch import (
    BatchRollout,
    rollout_at_times_batch,
    rollout_batch,
    time_agnostic_rollout,
    time_agnostic_rollout_batch,
)
from dsmotion.rollout.checks import METHODS
from dsmotion.rollout.single import Rollout, rollout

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
