"""Gaussian mixture regression and SEDS (docs/math.md §2).

Gaussian mixture regression (GMR) evaluates the posterior mean of a Gaussian
mixture over ``[x; ẋ]`` given ``x`` (Ahonen (2018), Def. 3.10, Eq. 3.5–3.6):

    log w_k(x) = log π_k − ½ (d log 2π + log det Σ_k + ‖L_k⁻¹ (x − μ_k)‖²)
    h_k(x)     = exp(log w_k − max_j log w_j) / Σ_i exp(log w_i − max_j log w_j)
    f(x)       = Σ_k h_k(x) (A_k x + b_k)

SEDS (Khansari-Zadeh & Billard, IEEE T-RO 2011; Ahonen (2018), Eq. 3.11,
Theorem 3.7) is the special case ``m = d``, ``b_k = −A_k x*`` with every
``A_k + A_kᵀ`` negative definite, ``f(x) = Σ_k h_k(x) A_k (x − x*)``.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_solve, solve_triangular

from dsmotion.errors import InvalidParameterError

from ._util import (
    Attractor,
    NoLyapunov,
    check_spd_cholesky,
    max_sym_eig,
    param_array,
    point,
    points,
)

__all__ = ["GMRModel", "SEDSModel"]

_LOG_2PI = np.log(2.0 * np.pi)


class GMRModel(NoLyapunov):
    """Posterior mean of a Gaussian mixture, ``f: R^d → R^m``.

    Parameters
    ----------
    priors : array_like, shape (K,)
        Mixing weights ``π_k > 0``; normalised by their sum.
    means : array_like, shape (K, d)
        Input means ``μ_k``.
    covariances : array_like, shape (K, d, d)
        Input covariances ``Σ_k`` (symmetric positive definite, checked by
        Cholesky ``Σ_k = L_k L_kᵀ``).
    slopes : array_like, shape (K, m, d)
        Regression slopes ``A_k = Σ_ẋx,k Σ_xx,k⁻¹``.
    offsets : array_like, shape (K, m)
        Regression offsets ``b_k = μ_ẋ,k − A_k μ_x,k``.

    Notes
    -----
    Ahonen (2018), Def. 3.10 and Eq. 3.5–3.6; docs/math.md §2.
    """

    def __init__(self, priors, means, covariances, slopes, offsets):
        priors = param_array(priors, "priors", ndim=1)
        K = priors.shape[0]
        if K < 1:
            raise InvalidParameterError("priors: at least one component is required")
        if np.any(priors <= 0.0):
            raise InvalidParameterError("priors: every prior must be > 0")
        means = param_array(means, "means", shape=(K, None))
        d = means.shape[1]
        if d < 1:
            raise InvalidParameterError("means: input dimension must be ≥ 1")
        covariances = param_array(covariances, "covariances", shape=(K, d, d))
        slopes = param_array(slopes, "slopes", shape=(K, None, d))
        m = slopes.shape[1]
        offsets = param_array(offsets, "offsets", shape=(K, m))

        chol = np.empty_like(covariances)
        for k in range(K):
            chol[k] = check_spd_cholesky(covariances[k], f"covariances[{k}]")

        self._priors = priors / priors.sum()
        self._log_priors = np.log(self._priors)
        self._means = means
        self._covariances = covariances
        self._chol = chol
        # log det Σ_k = 2 Σ_i log (L_k)_ii
        self._log_dets = 2.0 * np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1)
        self._slopes = slopes
        self._offsets = offsets

    @classmethod
    def from_joint(cls, priors, means_joint, covariances_joint, input_dim):
        """Build a GMR from a joint mixture over ``[x; ẋ]``.

        Parameters
        ----------
        priors : array_like, shape (K,)
        means_joint : array_like, shape (K, d + m)
            ``[μ_x,k; μ_ẋ,k]``.
        covariances_joint : array_like, shape (K, d + m, d + m)
            ``[[Σ_xx, Σ_xẋ], [Σ_ẋx, Σ_ẋẋ]]`` (symmetric positive definite).
        input_dim : int
            ``d``, the number of leading input dimensions.

        Returns
        -------
        GMRModel
            With ``A_k = Σ_ẋx,k Σ_xx,k⁻¹`` and ``b_k = μ_ẋ,k − A_k μ_x,k``
            (docs/math.md §2).
        """
        priors = param_array(priors, "priors", ndim=1)
        K = priors.shape[0]
        means_joint = param_array(means_joint, "means_joint", shape=(K, None))
        D = means_joint.shape[1]
        covariances_joint = param_array(covariances_joint, "covariances_joint", shape=(K, D, D))
        d = int(input_dim)
        if not 1 <= d < D:
            raise InvalidParameterError(f"input_dim: must be in [1, {D - 1}], got {input_dim}")
        m = D - d
        slopes = np.empty((K, m, d))
        offsets = np.empty((K, m))
        for k in range(K):
            check_spd_cholesky(covariances_joint[k], f"covariances_joint[{k}]")
            s_xx = covariances_joint[k, :d, :d]
            s_xdx = covariances_joint[k, :d, d:]  # Σ_xẋ = Σ_ẋxᵀ
            l_xx = check_spd_cholesky(s_xx, f"covariances_joint[{k}][:d, :d]")
            # A_k = Σ_ẋx Σ_xx⁻¹ = (Σ_xx⁻¹ Σ_xẋ)ᵀ since Σ_xx is symmetric
            slopes[k] = cho_solve((l_xx, True), s_xdx).T
            offsets[k] = means_joint[k, d:] - slopes[k] @ means_joint[k, :d]
        return cls(
            priors,
            means_joint[:, :d],
            covariances_joint[:, :d, :d],
            slopes,
            offsets,
        )

    # -- attributes ---------------------------------------------------------
    @property
    def dim(self) -> int:
        """Input dimension ``d``."""
        return self._means.shape[1]

    @property
    def output_dim(self) -> int:
        """Output dimension ``m``."""
        return self._slopes.shape[1]

    @property
    def n_components(self) -> int:
        """Number of components ``K``."""
        return self._priors.shape[0]

    @property
    def goal(self):
        """``None``: a general GMR has no designated attractor."""
        return None

    @property
    def priors(self) -> np.ndarray:
        """Normalised priors, shape (K,)."""
        return self._priors.copy()

    @property
    def means(self) -> np.ndarray:
        """Input means, shape (K, d)."""
        return self._means.copy()

    @property
    def covariances(self) -> np.ndarray:
        """Input covariances, shape (K, d, d)."""
        return self._covariances.copy()

    @property
    def slopes(self) -> np.ndarray:
        """Slopes ``A_k``, shape (K, m, d)."""
        return self._slopes.copy()

    @property
    def offsets(self) -> np.ndarray:
        """Offsets ``b_k``, shape (K, m)."""
        return self._offsets.copy()

    # -- the mixture --------------------------------------------------------
    def log_weights_batch(self, X) -> np.ndarray:
        """Unnormalised log weights ``log w_k(x)`` (Eq. 3.5–3.6), (n, d) → (n, K)."""
        X = points(X, self.dim)
        d = self.dim
        out = np.empty((X.shape[0], self.n_components))
        for k in range(self.n_components):
            u = solve_triangular(self._chol[k], (X - self._means[k]).T, lower=True)
            maha = np.sum(u * u, axis=0)
            out[:, k] = self._log_priors[k] - 0.5 * (d * _LOG_2PI + self._log_dets[k] + maha)
        return out

    def responsibilities_batch(self, X) -> np.ndarray:
        """Posterior weights ``h_k(x)`` by log-sum-exp (Eq. 3.5–3.6), (n, d) → (n, K)."""
        logw = self.log_weights_batch(X)
        e = np.exp(logw - np.max(logw, axis=1, keepdims=True))
        return e / np.sum(e, axis=1, keepdims=True)

    def responsibilities(self, x) -> np.ndarray:
        """``h_k(x)`` for one point, (d,) → (K,)."""
        return self.responsibilities_batch(point(x, self.dim)[None, :])[0]

    def _component_outputs(self, X):
        """``y_k(x) = A_k x + b_k`` for every point and component, (n, K, m)."""
        return np.einsum("kmd,nd->nkm", self._slopes, X) + self._offsets[None, :, :]

    # -- evaluation ---------------------------------------------------------
    def velocity_batch(self, X) -> np.ndarray:
        """``f(x) = Σ_k h_k(x) y_k(x)`` row-wise (Eq. 3.5–3.6), (n, d) → (n, m)."""
        X = points(X, self.dim)
        h = self.responsibilities_batch(X)
        return np.einsum("nk,nkm->nm", h, self._component_outputs(X))

    def velocity(self, x) -> np.ndarray:
        """``f(x)`` for one point, (d,) → (m,)."""
        x = point(x, self.dim)
        return self.velocity_batch(x[None, :])[0]

    def predict(self, x) -> np.ndarray:
        """Alias of :meth:`velocity` (the GMR posterior mean)."""
        return self.velocity(x)

    def predict_batch(self, X) -> np.ndarray:
        """Alias of :meth:`velocity_batch`."""
        return self.velocity_batch(X)

    def jacobian(self, x) -> np.ndarray:
        """Analytic Jacobian of the posterior mean (docs/math.md §2).

        ``∂f/∂x = Σ_k h_k A_k + Σ_k h_k (y_k − f)(g_k − ḡ)ᵀ`` with
        ``g_k = −Σ_k⁻¹ (x − μ_k)`` and ``ḡ = Σ_k h_k g_k``.

        Parameters
        ----------
        x : array_like, shape (d,)

        Returns
        -------
        ndarray, shape (m, d)
        """
        x = point(x, self.dim)
        X = x[None, :]
        h = self.responsibilities_batch(X)[0]  # (K,)
        y = self._component_outputs(X)[0]  # (K, m)
        f = h @ y  # (m,)
        g = np.empty((self.n_components, self.dim))
        for k in range(self.n_components):
            g[k] = -cho_solve((self._chol[k], True), x - self._means[k])
        g_bar = h @ g  # (d,)
        term1 = np.einsum("k,kmd->md", h, self._slopes)
        term2 = np.einsum("k,km,kd->md", h, y - f, g - g_bar)
        return term1 + term2


class SEDSModel(Attractor, GMRModel):
    """Stable Estimator of Dynamical Systems, ``f(x) = Σ_k h_k(x) A_k (x − x*)``.

    Parameters
    ----------
    priors : array_like, shape (K,)
    means : array_like, shape (K, d)
    covariances : array_like, shape (K, d, d)
        As for :class:`GMRModel`.
    a : array_like, shape (K, d, d)
        ``A_k`` with ``A_k + A_kᵀ`` negative definite (largest eigenvalue of the
        symmetric part ``< 0``).
    goal : array_like, shape (d,)
        Attractor ``x*``.

    Notes
    -----
    Khansari-Zadeh & Billard, IEEE T-RO 2011; Ahonen (2018), Eq. 3.11 and
    Theorem 3.7 (``V(x) = ½‖x − x*‖²``).  The components are evaluated in the
    form ``A_k (x − x*)`` of Eq. 3.11, not ``A_k x + b_k``.
    """

    def __init__(self, priors, means, covariances, a, goal):
        means_arr = param_array(means, "means", ndim=2)
        d = means_arr.shape[1]
        goal = param_array(goal, "goal", shape=(d,))
        a = param_array(a, "a", shape=(means_arr.shape[0], d, d))
        for k in range(a.shape[0]):
            if max_sym_eig(a[k]) >= 0.0:
                raise InvalidParameterError(
                    f"a[{k}]: A_k + A_kᵀ is not negative definite (unstable component)"
                )
        offsets = -np.einsum("kij,j->ki", a, goal)
        super().__init__(priors, means_arr, covariances, a, offsets)
        self._goal = goal

    @property
    def a(self) -> np.ndarray:
        """``A_k``, shape (K, d, d)."""
        return self._slopes.copy()

    def _component_outputs(self, X):
        """``y_k(x) = A_k (x − x*)`` (Eq. 3.11), (n, K, d)."""
        return np.einsum("kmd,nd->nkm", self._slopes, X - self._goal)

    def lyapunov(self, x) -> float:
        """``V(x) = ½‖x − x*‖²`` (Theorem 3.7)."""
        e = point(x, self.dim) - self._goal
        return float(0.5 * (e @ e))

    def lyapunov_batch(self, X) -> np.ndarray:
        """Row-wise :meth:`lyapunov`, (n, d) → (n,)."""
        E = points(X, self.dim) - self._goal
        return 0.5 * np.einsum("ni,ni->n", E, E)

    def __repr__(self) -> str:
        return f"SEDSModel(K={self.n_components}, d={self.dim})"
