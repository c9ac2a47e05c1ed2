"""Small argument checks shared by the reference modules (private).

These helpers only coerce and validate shapes; they contain no mathematics.
"""

from __future__ import annotations

import numpy as np

from dsmotion.errors import InvalidInputError, InvalidParameterError

__all__ = [
    "check_spd_cholesky",
    "max_sym_eig",
    "param_array",
    "point",
    "points",
]


def param_array(value, name, shape=None, ndim=None):
    """Return ``value`` as a finite float64 array, checking its shape.

    ``shape`` may contain ``None`` for a free axis.  Raises
    :class:`InvalidParameterError` naming ``name``.
    """
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(f"{name}: not a numeric array ({exc})") from None
    if ndim is not None and arr.ndim != ndim:
        raise InvalidParameterError(f"{name}: expected {ndim} dimensions, got shape {arr.shape}")
    if shape is not None:
        if arr.ndim != len(shape) or any(
            s is not None and s != a for s, a in zip(shape, arr.shape)
        ):
            want = tuple("*" if s is None else s for s in shape)
            raise InvalidParameterError(f"{name}: expected shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError(f"{name}: contains NaN or Inf")
    return arr


def goal_or_base_goal(goal, base, d):
    """``goal`` as a (d,) array, defaulting to ``base.goal``; an error if neither is given."""
    if goal is None:
        goal = base.goal
    if goal is None:
        raise InvalidParameterError("goal: required, the base model has no goal")
    return param_array(goal, "goal", shape=(d,))


def point(x, dim, name="x"):
    """Coerce one query point to a finite float64 array of shape ``(dim,)``."""
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name}: not a numeric array ({exc})") from None
    if arr.shape != (dim,):
        raise InvalidInputError(f"{name}: expected shape ({dim},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{name}: contains NaN or Inf")
    return arr


def points(X, dim, name="X"):
    """Coerce a batch of query points to a finite float64 array ``(n, dim)``."""
    try:
        arr = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name}: not a numeric array ({exc})") from None
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise InvalidInputError(f"{name}: expected shape (n, {dim}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{name}: contains NaN or Inf")
    return arr


def check_spd_cholesky(sigma, name, symmetry_rtol=1e-8):
    """Lower Cholesky factor of a symmetric positive-definite matrix.

    Symmetry is checked to ``symmetry_rtol`` relative to the largest entry;
    positive definiteness by the factorisation itself.  Raises
    :class:`InvalidParameterError`.
    """
    from scipy.linalg import LinAlgError, cholesky

    scale = np.max(np.abs(sigma)) if sigma.size else 0.0
    if np.max(np.abs(sigma - sigma.T), initial=0.0) > symmetry_rtol * scale:
        raise InvalidParameterError(f"{name}: not symmetric")
    try:
        return cholesky(sigma, lower=True)
    except LinAlgError:
        raise InvalidParameterError(f"{name}: not positive definite") from None


def max_sym_eig(a):
    """Largest eigenvalue of the symmetric part ``(A + Aᵀ)/2``."""
    return float(np.max(np.linalg.eigvalsh(0.5 * (a + a.T))))


class NoLyapunov:
    """For a field without a closed-form Lyapunov function here: ``lyapunov`` and
    ``lyapunov_batch`` check their input and return ``None``, as the core's do."""

    def lyapunov(self, x):
        """``None``: no closed-form Lyapunov function."""
        point(x, self.dim)
        return None

    def lyapunov_batch(self, X):
        """``None`` (see :meth:`lyapunov`)."""
        points(X, self.dim)
        return None


class OverBase:
    """For a field built over a base field (LMDS's modulation, the speed modulation): the base's
    dimension, the stored goal ``_goal`` and the base itself."""

    @property
    def dim(self) -> int:
        return self._base.dim

    @property
    def goal(self) -> np.ndarray:
        return self._goal.copy()

    @property
    def base(self):
        return self._base


class BaseLyapunov:
    """For a field g = s(x)·f(x) that rescales a base f by a positive scalar (the speed
    modulation, the saturation): the base's Lyapunov function is still one for g (Ahonen 2018,
    Theorem 2.21), so ``lyapunov`` is the base's, or ``None`` when it has none."""

    def lyapunov(self, x):
        """The base's Lyapunov function, or ``None``."""
        f = getattr(self._base, "lyapunov", None)
        return None if f is None else f(x)

    def lyapunov_batch(self, X):
        """Row-wise :meth:`lyapunov` (the base's), or ``None``."""
        f = getattr(self._base, "lyapunov_batch", None)
        return None if f is None else f(X)


class Attractor:
    """For a field with a designated attractor ``_goal``: the ``goal`` property."""

    @property
    def goal(self) -> np.ndarray:
        """Attractor ``x*``, shape (d,)."""
        return self._goal.copy()
