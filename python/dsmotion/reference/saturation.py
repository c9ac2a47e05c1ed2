"""Speed limit (saturation) layer (docs/math.md, "Speed limit").

The layer scales a base DS ``f_b`` by a positive scalar so that its speed
never exceeds ``v_max``:

    f(x) = f_b(x) · min(1, v_max / ‖f_b(x)‖)

Because ``f = c(x) f_b`` with ``c > 0``, any Lyapunov function ``V`` of the
base has ``V̇ = c ∇V · f_b``, of the same sign: the base's stability proof
carries over (the argument of Ahonen (2018), Theorem 2.21, for speed
modulation with ``μ > 0``).  The norm is taken as ``m ‖f/m‖`` with
``m = maxᵢ |fᵢ|`` so that it cannot overflow.
"""

from __future__ import annotations

import numpy as np

from dsmotion.errors import InvalidInputError, InvalidParameterError

from ._util import BaseLyapunov, param_array, point, points

__all__ = ["SpeedLimitedDS", "speed_factor"]


def speed_factor(F, max_speed):
    """Row-wise ``c = min(1, v_max / ‖f‖)`` for a batch of velocities.

    Parameters
    ----------
    F : ndarray, shape (n, d)
        Base velocities (finite).
    max_speed : float
        ``v_max > 0``.

    Returns
    -------
    ndarray, shape (n,)
        The factor, 1 where ``‖f‖ ≤ v_max``.
    """
    F = np.asarray(F, dtype=np.float64)
    m = np.max(np.abs(F), axis=1)
    safe = np.where(m > 0.0, m, 1.0)
    r = np.sqrt(np.sum((F / safe[:, None]) ** 2, axis=1))
    with np.errstate(over="ignore"):
        limited = m * r > max_speed
    c = np.ones(F.shape[0])
    c[limited] = (max_speed / m[limited]) / r[limited]
    return c


class SpeedLimitedDS(BaseLyapunov):
    """Speed-limited DS ``f(x) = f_b(x) · min(1, v_max / ‖f_b(x)‖)``.

    Parameters
    ----------
    base : evaluator
        Any model with ``dim``, ``goal`` and ``velocity_batch`` → (n, d).
    max_speed : float
        ``v_max``, finite and > 0.

    Notes
    -----
    ``f`` equals ``f_b`` wherever the base is slower than ``v_max`` and has
    speed exactly ``v_max`` elsewhere; the direction is always the base's, so
    the base's Lyapunov function proves stability (Ahonen 2018, Thm. 2.21).
    """

    def __init__(self, base, max_speed):
        v = float(param_array(max_speed, "max_speed", shape=()))
        if not (np.isfinite(v) and v > 0.0):
            raise InvalidParameterError(f"max_speed: must be finite and > 0, got {v}")
        if getattr(base, "output_dim", base.dim) != base.dim:
            raise InvalidParameterError("base: output dimension must equal the state dimension")
        self._base = base
        self._v = v

    @property
    def dim(self) -> int:
        return self._base.dim

    @property
    def goal(self):
        return self._base.goal

    @property
    def base(self):
        return self._base

    @property
    def max_speed(self) -> float:
        return self._v

    def _base_batch(self, X):
        F = np.asarray(self._base.velocity_batch(X), dtype=np.float64)
        if not np.all(np.isfinite(F)):
            raise InvalidInputError("x: the base velocity is not finite")
        return F

    def velocity_batch(self, X) -> np.ndarray:
        """``f(x)`` row-wise, (n, d) → (n, d)."""
        X = points(X, self.dim)
        F = self._base_batch(X)
        c = speed_factor(F, self._v)
        out = F.copy()
        lim = c < 1.0
        if np.any(lim):
            # v_max · f/‖f‖ with the norm taken on f/m (no overflow for huge f).
            Fl = F[lim]
            m = np.max(np.abs(Fl), axis=1, keepdims=True)
            U = Fl / m
            U /= np.linalg.norm(U, axis=1, keepdims=True)
            out[lim] = self._v * U
        return out

    def velocity(self, x) -> np.ndarray:
        """``f(x)`` for one point, (d,) → (d,)."""
        return self.velocity_batch(point(x, self.dim)[None, :])[0]

    def jacobian(self, x) -> np.ndarray:
        """``∂f/∂x`` = ``J_b`` where ``‖f_b‖ ≤ v_max``, else ``c (I − u uᵀ) J_b``.

        ``c = v_max/‖f_b‖``, ``u = f_b/‖f_b‖``; needs ``base.jacobian``.
        """
        x = point(x, self.dim)
        J = np.asarray(self._base.jacobian(x), dtype=np.float64)
        f = self._base_batch(x[None, :])[0]
        n = np.linalg.norm(f)
        if n <= self._v:
            return J
        u = f / n
        return (self._v / n) * (J - np.outer(u, u @ J))

    def __repr__(self) -> str:
        return f"SpeedLimitedDS(dim={self.dim}, max_speed={self._v})"
