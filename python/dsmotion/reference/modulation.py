"""Speed modulation and logistic start (docs/math.md §8).

Speed modulation (Ahonen (2018), Def. 2.18, Theorem 2.21) rescales a base DS
``f`` to a learned or constant speed while keeping its direction:

    g(x) = μ(x) f(x) / (‖f(x)‖ + ε)
    μ(x) = max(μ_raw(x), μ_floor) · β(x),   β(x) = tanh(‖x − x*‖ / r_b)  (β ≡ 1 if r_b = 0)

The logistic start (Ahonen (2018), Eq. 2.24) multiplies a command by
``s(t) = m / (1 + exp(−k (t − t₀)))``.
"""

from __future__ import annotations

import numpy as np
from scipy.special import expit

from dsmotion.errors import InvalidParameterError

from ._util import BaseLyapunov, OverBase, goal_or_base_goal, param_array, point, points
from .gmm import GMRModel
from .gp import GaussianProcess

__all__ = ["SpeedModulatedDS", "logistic_start"]


def logistic_start(t, m=1.0, k=10.0, t0=0.5):
    """Logistic start factor ``s(t) = m / (1 + exp(−k (t − t₀)))`` (Eq. 2.24).

    Parameters
    ----------
    t : float or array_like
        Time(s).
    m : float, default 1.0
        Asymptotic value.
    k : float, default 10.0
        Steepness.
    t0 : float, default 0.5
        Midpoint (``s(t₀) = m/2``).

    Returns
    -------
    float or ndarray (shape of ``t``)
    """
    # m · expit(k (t − t₀)) equals m / (1 + exp(−k (t − t₀))) without overflow.
    out = float(m) * expit(float(k) * (np.asarray(t, dtype=np.float64) - float(t0)))
    return float(out) if np.ndim(out) == 0 else out


class SpeedModulatedDS(OverBase, BaseLyapunov):
    """Speed-modulated DS ``g(x) = μ(x) f(x) / (‖f(x)‖ + ε)``.

    Parameters
    ----------
    base : evaluator
        Any model with ``dim``, ``goal`` and ``velocity_batch`` → (n, d).
    speed : float, GaussianProcess or GMRModel
        ``μ_raw``: a constant ``c > 0``, or the first output of a GP / GMR
        with input dimension ``d``.
    goal : array_like, shape (d,), optional
        ``x*`` of the brake ``β``; defaults to ``base.goal`` (required when
        the base has none).
    floor : float, default 1e-3
        ``μ_floor > 0``.
    epsilon : float, default 1e-6
        ``ε > 0`` in the normalisation.
    brake_radius : float, default 0.0
        ``r_b ≥ 0``; ``0`` disables the brake (``β ≡ 1``).

    Notes
    -----
    Ahonen (2018), Def. 2.18; ``μ > 0`` away from ``x*`` keeps the base's
    Lyapunov function valid (Theorem 2.21).
    """

    def __init__(self, base, speed, goal=None, floor=1e-3, epsilon=1e-6, brake_radius=0.0):
        d = int(base.dim)
        if getattr(base, "output_dim", d) != d:
            raise InvalidParameterError("base: output dimension must equal the state dimension")
        if isinstance(speed, (GaussianProcess, GMRModel)):
            if speed.dim != d:
                raise InvalidParameterError(f"speed: input dimension {speed.dim} != {d}")
            self._speed_const = None
        else:
            c = float(param_array(speed, "speed", shape=()))
            if not c > 0.0:
                raise InvalidParameterError(f"speed: constant speed must be > 0, got {c}")
            self._speed_const = c
        floor = float(param_array(floor, "floor", shape=()))
        epsilon = float(param_array(epsilon, "epsilon", shape=()))
        r_b = float(param_array(brake_radius, "brake_radius", shape=()))
        if not floor > 0.0:
            raise InvalidParameterError(f"floor: must be > 0, got {floor}")
        if not epsilon > 0.0:
            raise InvalidParameterError(f"epsilon: must be > 0, got {epsilon}")
        if not r_b >= 0.0:
            raise InvalidParameterError(f"brake_radius: must be ≥ 0, got {r_b}")
        goal = goal_or_base_goal(goal, base, d)
        self._base = base
        self._speed = speed
        self._goal = goal
        self._floor = floor
        self._eps = epsilon
        self._r_b = r_b

    # -- attributes ---------------------------------------------------------
    @property
    def speed(self):
        return self._speed

    @property
    def floor(self) -> float:
        return self._floor

    @property
    def epsilon(self) -> float:
        return self._eps

    @property
    def brake_radius(self) -> float:
        return self._r_b

    # -- evaluation ---------------------------------------------------------
    def raw_speed_batch(self, X) -> np.ndarray:
        """``μ_raw(x)`` row-wise, (n, d) → (n,)."""
        X = points(X, self.dim)
        if self._speed_const is not None:
            return np.full(X.shape[0], self._speed_const)
        return np.asarray(self._speed.predict_batch(X))[:, 0]

    def speed_batch(self, X) -> np.ndarray:
        """``μ(x) = max(μ_raw(x), μ_floor) · β(x)`` row-wise, (n, d) → (n,)."""
        X = points(X, self.dim)
        mu = np.maximum(self.raw_speed_batch(X), self._floor)
        if self._r_b > 0.0:
            mu = mu * np.tanh(np.linalg.norm(X - self._goal, axis=1) / self._r_b)
        return mu

    def velocity_batch(self, X) -> np.ndarray:
        """``g(x) = μ(x) f(x) / (‖f(x)‖ + ε)`` row-wise (Def. 2.18), (n, d) → (n, d)."""
        X = points(X, self.dim)
        F = np.asarray(self._base.velocity_batch(X), dtype=np.float64)
        norm = np.linalg.norm(F, axis=1)
        return (self.speed_batch(X) / (norm + self._eps))[:, None] * F

    def velocity(self, x) -> np.ndarray:
        """``g(x)`` for one point, (d,) → (d,)."""
        return self.velocity_batch(point(x, self.dim)[None, :])[0]

    def __repr__(self) -> str:
        return f"SpeedModulatedDS(dim={self.dim})"
