"""Linear dynamical system (docs/math.md §1).

``f(x) = A (x − x*)`` with ``A + Aᵀ`` negative definite, so that
``V(x) = ½‖x − x*‖²`` is a strict Lyapunov function
(Khansari-Zadeh & Billard, IEEE T-RO 2011; Ahonen (2018); docs/math.md §1).
"""

from __future__ import annotations

import numpy as np

from dsmotion.errors import InvalidParameterError

from ._util import Attractor, max_sym_eig, param_array, point, points

__all__ = ["LinearDS"]


class LinearDS(Attractor):
    """Globally asymptotically stable linear DS ``f(x) = A (x − x*)``.

    Parameters
    ----------
    a : array_like, shape (d, d)
        System matrix ``A``.  The largest eigenvalue of ``(A + Aᵀ)/2`` must be
        ``< 0`` (otherwise :class:`~dsmotion.errors.InvalidParameterError`).
    goal : array_like, shape (d,)
        Attractor ``x*``.
    """

    def __init__(self, a, goal):
        goal = param_array(goal, "goal", ndim=1)
        d = goal.shape[0]
        a = param_array(a, "a", shape=(d, d))
        if max_sym_eig(a) >= 0.0:
            raise InvalidParameterError("a: A + Aᵀ is not negative definite (unstable system)")
        self._a = a
        self._goal = goal

    # -- attributes ---------------------------------------------------------
    @property
    def dim(self) -> int:
        """State dimension ``d``."""
        return self._goal.shape[0]

    @property
    def a(self) -> np.ndarray:
        """System matrix ``A``, shape (d, d)."""
        return self._a.copy()

    # -- evaluation ---------------------------------------------------------
    def velocity(self, x) -> np.ndarray:
        """``f(x) = A (x − x*)``.

        Parameters
        ----------
        x : array_like, shape (d,)

        Returns
        -------
        ndarray, shape (d,)
        """
        x = point(x, self.dim)
        return self._a @ (x - self._goal)

    def velocity_batch(self, X) -> np.ndarray:
        """Row-wise :meth:`velocity`; ``X`` shape (n, d) → (n, d)."""
        X = points(X, self.dim)
        return (X - self._goal) @ self._a.T

    def jacobian(self, x) -> np.ndarray:
        """``∂f/∂x = A``, shape (d, d) (independent of ``x``)."""
        point(x, self.dim)
        return self._a.copy()

    def lyapunov(self, x) -> float:
        """``V(x) = ½‖x − x*‖²``."""
        x = point(x, self.dim)
        e = x - self._goal
        return float(0.5 * (e @ e))

    def lyapunov_batch(self, X) -> np.ndarray:
        """Row-wise :meth:`lyapunov`; ``X`` shape (n, d) → (n,)."""
        X = points(X, self.dim)
        E = X - self._goal
        return 0.5 * np.einsum("ni,ni->n", E, E)

    def __repr__(self) -> str:
        return f"LinearDS(dim={self.dim})"
