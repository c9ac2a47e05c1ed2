"""Locally modulated dynamical systems (docs/math.md §7).

LMDS (Kronander, Khansari & Billard, IROS 2015 / Auton. Robots; Ahonen (2018),
Sec. 3.3, Eq. 3.55–3.63) reshapes a base DS ``f`` by a state-dependent matrix

    ẋ = M(x) f(x),    M(x) = (1 + κ̃(x)) R(x),

whose rotation parameter and speed-scaling ``κ`` are the outputs of a
Gaussian process ``ξ(x)``.  Locality: with

    s(x) = smoothstep((‖x − x*‖ − r₀)/w),   smoothstep(t) = 3t² − 2t³ on [0, 1],

(0 below, 1 above; ``s ≡ 1`` when ``r₀ = w = 0``) the rotation parameter and
``κ`` are multiplied by ``s(x)``, and ``κ̃ = min(max(s κ, κ_min), κ_max)``.

=============  ===  ==================================  ===============
kind           d    GP outputs                          rotation
=============  ===  ==================================  ===============
``angle``      2    ``[φ]`` or ``[φ, κ]``               ``R(s φ)``
``axis_angle`` 3    ``[ω]`` or ``[ω, κ]``               ``exp([s ω]×)``
``axis_gamma`` 3    ``[v, γ]`` or ``[v, γ, κ]``         ``exp([s γ v]×)``
=============  ===  ==================================  ===============
"""

from __future__ import annotations

import numpy as np

from dsmotion.errors import InvalidParameterError

from ._util import NoLyapunov, OverBase, goal_or_base_goal, param_array, point, points
from .gp import GaussianProcess
from .rotation import matrix_from_angle_batch, matrix_from_compact_axis_angle_batch

__all__ = ["LMDSModel", "smoothstep"]

# kind -> (state dimension, number of rotation outputs)
_KINDS = {"angle": (2, 1), "axis_angle": (3, 3), "axis_gamma": (3, 4)}


def smoothstep(t):
    """``3t² − 2t³`` on ``[0, 1]``, 0 below and 1 above (element-wise)."""
    t = np.clip(np.asarray(t, dtype=np.float64), 0.0, 1.0)
    return 3.0 * t**2 - 2.0 * t**3


class LMDSModel(OverBase, NoLyapunov):
    """Locally modulated DS ``ẋ = (1 + κ̃(x)) R(x) f(x)``.

    Parameters
    ----------
    base : evaluator
        Any model with ``dim``, ``goal`` and ``velocity_batch`` returning
        ``(n, d)`` (``LinearDS``, ``SEDSModel``, ``DiffeomorphicDS``, a
        ``GMRModel`` with ``m = d``, …).
    gp : GaussianProcess
        ``ξ: R^d → R^m`` with ``m`` as in the table of the module docstring.
    kind : {"angle", "axis_angle", "axis_gamma"}
    goal : array_like, shape (d,), optional
        ``x*`` of the locality function; defaults to ``base.goal`` (required
        when the base has none).
    goal_radius : float, default 0.0
        ``r₀ ≥ 0``: ``M = I`` for ``‖x − x*‖ ≤ r₀``.
    blend_width : float, default 0.0
        ``w ≥ 0``: width of the smoothstep blend beyond ``r₀``
        (``w = 0`` with ``r₀ > 0`` is a hard switch at ``r₀``).
    kappa_min : float, default -0.9
        ``−1 < κ_min ≤ 0``.
    kappa_max : float or None, default None
        Optional upper clip ``κ_max ≥ 0``.
    """

    def __init__(
        self,
        base,
        gp,
        kind,
        goal=None,
        goal_radius=0.0,
        blend_width=0.0,
        kappa_min=-0.9,
        kappa_max=None,
    ):
        if kind not in _KINDS:
            raise InvalidParameterError(f"kind: expected one of {sorted(_KINDS)}, got {kind!r}")
        d_kind, n_rot = _KINDS[kind]
        d = int(base.dim)
        if d != d_kind:
            raise InvalidParameterError(f"kind {kind!r} needs a {d_kind}-D base, got dim {d}")
        if getattr(base, "output_dim", d) != d:
            raise InvalidParameterError("base: output dimension must equal the state dimension")
        if not isinstance(gp, GaussianProcess):
            raise InvalidParameterError("gp: expected a GaussianProcess")
        if gp.dim != d:
            raise InvalidParameterError(f"gp: input dimension {gp.dim} != {d}")
        if gp.output_dim not in (n_rot, n_rot + 1):
            raise InvalidParameterError(
                f"gp: kind {kind!r} needs {n_rot} or {n_rot + 1} outputs, got {gp.output_dim}"
            )
        r0 = float(param_array(goal_radius, "goal_radius", shape=()))
        w = float(param_array(blend_width, "blend_width", shape=()))
        if r0 < 0.0 or w < 0.0:
            raise InvalidParameterError("goal_radius and blend_width must be ≥ 0")
        kmin = float(param_array(kappa_min, "kappa_min", shape=()))
        if not -1.0 < kmin <= 0.0:
            raise InvalidParameterError(f"kappa_min: must satisfy -1 < kappa_min <= 0, got {kmin}")
        kmax = None
        if kappa_max is not None:
            kmax = float(param_array(kappa_max, "kappa_max", shape=()))
            if kmax < 0.0:
                raise InvalidParameterError(f"kappa_max: must be ≥ 0, got {kmax}")
        goal = goal_or_base_goal(goal, base, d)

        self._base = base
        self._gp = gp
        self._kind = kind
        self._n_rot = n_rot
        self._goal = goal
        self._r0 = r0
        self._w = w
        self._kmin = kmin
        self._kmax = kmax

    # -- attributes ---------------------------------------------------------
    @property
    def kind(self) -> str:
        return self._kind

    @property
    def gp(self) -> GaussianProcess:
        return self._gp

    @property
    def has_kappa(self) -> bool:
        """Whether the GP has a ``κ`` output."""
        return self._gp.output_dim == self._n_rot + 1

    # -- modulation ---------------------------------------------------------
    def locality_batch(self, X) -> np.ndarray:
        """``s(x)`` row-wise, (n, d) → (n,)."""
        X = points(X, self.dim)
        n = X.shape[0]
        if self._r0 == 0.0 and self._w == 0.0:
            return np.ones(n)
        dist = np.linalg.norm(X - self._goal, axis=1)
        if self._w == 0.0:
            return (dist > self._r0).astype(np.float64)
        return smoothstep((dist - self._r0) / self._w)

    def kappa_batch(self, X) -> np.ndarray:
        """``κ̃(x) = min(max(s κ, κ_min), κ_max)`` (0 without a κ output), (n, d) → (n,)."""
        X = points(X, self.dim)
        if not self.has_kappa:
            return np.zeros(X.shape[0])
        return self._kappa(self.locality_batch(X), self._gp.predict_batch(X))

    def _kappa(self, s, xi):
        if not self.has_kappa:
            return np.zeros(s.shape[0])
        k = np.maximum(s * xi[:, self._n_rot], self._kmin)
        if self._kmax is not None:
            k = np.minimum(k, self._kmax)
        return k

    def _rotation(self, s, xi):
        if self._kind == "angle":
            return matrix_from_angle_batch(s * xi[:, 0])
        if self._kind == "axis_angle":
            return matrix_from_compact_axis_angle_batch(s[:, None] * xi[:, :3])
        # axis_gamma: exp([s γ v]×)
        return matrix_from_compact_axis_angle_batch((s * xi[:, 3])[:, None] * xi[:, :3])

    def rotation_batch(self, X) -> np.ndarray:
        """``R(x)`` row-wise, (n, d) → (n, d, d)."""
        X = points(X, self.dim)
        return self._rotation(self.locality_batch(X), self._gp.predict_batch(X))

    def modulation_matrix_batch(self, X) -> np.ndarray:
        """``M(x) = (1 + κ̃(x)) R(x)`` row-wise (Eq. 3.55–3.63), (n, d) → (n, d, d)."""
        X = points(X, self.dim)
        s = self.locality_batch(X)
        xi = self._gp.predict_batch(X)
        return (1.0 + self._kappa(s, xi))[:, None, None] * self._rotation(s, xi)

    def modulation_matrix(self, x) -> np.ndarray:
        """``M(x)`` for one point, (d,) → (d, d)."""
        return self.modulation_matrix_batch(point(x, self.dim)[None, :])[0]

    modulation = modulation_matrix

    # -- evaluation ---------------------------------------------------------
    def velocity_batch(self, X) -> np.ndarray:
        """``M(x) f(x)`` row-wise (Eq. 3.55–3.63), (n, d) → (n, d)."""
        X = points(X, self.dim)
        M = self.modulation_matrix_batch(X)
        F = np.asarray(self._base.velocity_batch(X), dtype=np.float64)
        return np.einsum("nij,nj->ni", M, F)

    def velocity(self, x) -> np.ndarray:
        """``M(x) f(x)`` for one point, (d,) → (d,)."""
        return self.velocity_batch(point(x, self.dim)[None, :])[0]

    def __repr__(self) -> str:
        return f"LMDSModel(kind={self._kind!r}, dim={self.dim})"
