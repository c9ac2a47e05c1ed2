"""Structural types shared by the Python side of dsmotion.

The central one is :class:`VectorField`: anything that maps a position to a
velocity, ``x (d,) -> f(x) (d,)``, and a batch of positions to a batch of
velocities, ``X (n, d) -> F (n, d)``.  Every model of the package (the
compiled core's models, the NumPy reference twins) satisfies it, and so does a
five-line class in a test file::

    class Linear:
        def __init__(self, A):
            self.A = np.asarray(A, float)
        def velocity(self, x):
            return self.A @ x
        def velocity_batch(self, X):
            return X @ self.A.T

Metrics (:mod:`dsmotion.metrics`) and rollouts (:mod:`dsmotion.rollout`) accept
any ``VectorField``; nothing there depends on the compiled core.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

__all__ = ["BoolArray", "FloatArray", "VectorField"]

#: A float64 NumPy array (shape stated where it is used).
FloatArray = NDArray[np.float64]
#: A boolean NumPy array.
BoolArray = NDArray[np.bool_]


@runtime_checkable
class VectorField(Protocol):
    """An autonomous dynamical system ẋ = f(x) that can be evaluated.

    Methods
    -------
    velocity(x)
        ``x`` of shape ``(d,)`` -> ``f(x)`` of shape ``(d,)``.
    velocity_batch(X)
        ``X`` of shape ``(n, d)`` -> ``F`` of shape ``(n, d)`` with
        ``F[i] = f(X[i])``.  Tools that evaluate many points (metrics, batch
        rollouts) call this one, so an implementation should make it fast.
    """

    def velocity(self, x: FloatArray, /) -> FloatArray:
        """Velocity at one point, ``(d,) -> (d,)``."""
        ...

    def velocity_batch(self, X: FloatArray, /) -> FloatArray:
        """Velocities at ``n`` points, ``(n, d) -> (n, d)``."""
        ...
