"""Tiny pure-NumPy vector fields shared by the metric and rollout tests (no compiled core involved)."""

from __future__ import annotations

import numpy as np


class Linear:
    """f(x) = A x."""

    def __init__(self, A):
        self.A = np.asarray(A, dtype=float)

    def velocity(self, x):
        return self.A @ x

    def velocity_batch(self, X):
        return X @ self.A.T


class Constant:
    """f(x) = c."""

    def __init__(self, c):
        self.c = np.asarray(c, dtype=float)

    def velocity(self, x):
        return self.c.copy()

    def velocity_batch(self, X):
        return np.tile(self.c, (X.shape[0], 1))
