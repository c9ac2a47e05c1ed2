"""Local translations and their chains (docs/math.md §3–4).

A local translation (Perrin & Schlehüser-Caissier, Neurocomputing 2016;
Ahonen (2018), Def. 3.39, Eq. 3.40–3.47) moves points near a centre ``p``
along a vector ``v``:

    k(x)   = exp(−ρ² ‖x − p‖²)
    ψ(x)   = x + k(x) v
    J_ψ(x) = I − 2ρ² k(x) v (x − p)ᵀ

It is a diffeomorphism when ``ρ‖v‖ < e^{1/2}/√2`` (Eq. 3.43).  Its inverse is
``ψ⁻¹(x) = x + r v`` where ``r ∈ [−1, 0]`` is the unique root of
``h(r) = r + k(x + r v)`` (Eq. 3.45).  Here the root is found by Brent's
method (``scipy.optimize.brentq``) on that bracket, independently of the
core's safeguarded Newton iteration (Eq. 3.46).

The diffeomorphic DS (Ahonen (2018), Def. 3.33, Eq. 3.32) pulls the linear
system ``ẏ = −B y`` back through ``Φ``:
``f(x) = −S⁻¹ J_Φ(y) B y`` with ``y = Φ⁻¹(S (x − x*))``.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from dsmotion.errors import ConvergenceError, InvalidParameterError

from ._util import param_array, point, points

__all__ = ["INVERTIBILITY_BOUND", "DiffeomorphicDS", "LocalTranslation", "TranslationChain"]

#: ``e^{1/2}/√2``: the strict upper bound on ``ρ‖v‖`` (Eq. 3.43).
INVERTIBILITY_BOUND = float(np.exp(0.5) / np.sqrt(2.0))

_ROOT_XTOL = 1e-15
_ROOT_RTOL = 4.0 * np.finfo(float).eps  # the smallest rtol brentq accepts
_RESIDUAL_TOL = 1e-12


class LocalTranslation:
    """One local translation ``ψ(x) = x + exp(−ρ²‖x − p‖²) v``.

    Parameters
    ----------
    center : array_like, shape (d,)
        Centre ``p``.
    vector : array_like, shape (d,)
        Translation vector ``v``.
    rho : float
        Inverse width ``ρ > 0``; ``ρ‖v‖ < e^{1/2}/√2`` is required (Eq. 3.43).
    """

    def __init__(self, center, vector, rho):
        center = param_array(center, "center", ndim=1)
        d = center.shape[0]
        vector = param_array(vector, "vector", shape=(d,))
        rho = float(param_array(rho, "rho", shape=()))
        if not rho > 0.0:
            raise InvalidParameterError(f"rho: must be > 0, got {rho}")
        if not rho * np.linalg.norm(vector) < INVERTIBILITY_BOUND:
            raise InvalidParameterError(
                f"rho*|vector| = {rho * np.linalg.norm(vector):.6g} violates the invertibility "
                f"bound < e^(1/2)/sqrt(2) = {INVERTIBILITY_BOUND:.6g} (Eq. 3.43)"
            )
        self._p = center
        self._v = vector
        self._rho = rho

    # -- attributes ---------------------------------------------------------
    @property
    def dim(self) -> int:
        return self._p.shape[0]

    @property
    def center(self) -> np.ndarray:
        return self._p.copy()

    @property
    def vector(self) -> np.ndarray:
        return self._v.copy()

    @property
    def rho(self) -> float:
        return self._rho

    # -- kernel -------------------------------------------------------------
    def _kernel_batch(self, X):
        """``k(x) = exp(−ρ²‖x − p‖²)`` row-wise (Def. 3.39), (n, d) → (n,)."""
        D = X - self._p
        return np.exp(-(self._rho**2) * np.einsum("ni,ni->n", D, D))

    def kernel(self, x) -> float:
        """``k(x)`` for one point (Def. 3.39)."""
        return float(self._kernel_batch(point(x, self.dim)[None, :])[0])

    # -- map, Jacobian ------------------------------------------------------
    def forward_batch(self, X) -> np.ndarray:
        """``ψ(x) = x + k(x) v`` row-wise (Def. 3.39), (n, d) → (n, d)."""
        X = points(X, self.dim)
        return X + self._kernel_batch(X)[:, None] * self._v[None, :]

    def forward(self, x) -> np.ndarray:
        """``ψ(x)`` for one point, (d,) → (d,)."""
        return self.forward_batch(point(x, self.dim)[None, :])[0]

    def jacobian(self, x) -> np.ndarray:
        """``J_ψ(x) = I − 2ρ² k(x) v (x − p)ᵀ`` (Eq. 3.40–3.47), (d,) → (d, d)."""
        x = point(x, self.dim)
        k = self.kernel(x)
        return np.eye(self.dim) - 2.0 * self._rho**2 * k * np.outer(self._v, x - self._p)

    def jacobian_det(self, x) -> float:
        """``det J_ψ(x) = 1 − 2ρ² k(x) vᵀ(x − p)`` (matrix determinant lemma)."""
        x = point(x, self.dim)
        return float(1.0 - 2.0 * self._rho**2 * self.kernel(x) * (self._v @ (x - self._p)))

    # -- inverse ------------------------------------------------------------
    def _root(self, x):
        """The root ``r ∈ [−1, 0]`` of ``h(r) = r + k(x + r v)`` (Eq. 3.45)."""
        rho2 = self._rho**2
        p, v = self._p, self._v

        def h(r):
            e = x + r * v - p
            return r + np.exp(-rho2 * (e @ e))

        # h(−1) = −1 + k(x − v) ≤ 0 ≤ k(x) = h(0) and h' > 0 under the bound.
        r, info = brentq(
            h,
            -1.0,
            0.0,
            xtol=_ROOT_XTOL,
            rtol=_ROOT_RTOL,
            maxiter=200,
            full_output=True,
            disp=False,
        )
        if not info.converged or abs(h(r)) > _RESIDUAL_TOL:
            raise ConvergenceError(
                f"local-translation inverse: root of h(r) not found at x={x!r} "
                f"(|h(r)| = {abs(h(r)):.3g})"
            )
        return r

    def inverse(self, x) -> np.ndarray:
        """``ψ⁻¹(x) = x + r v`` with ``h(r) = 0`` (Eq. 3.45), (d,) → (d,)."""
        x = point(x, self.dim)
        return x + self._root(x) * self._v

    def inverse_batch(self, X) -> np.ndarray:
        """Row-wise :meth:`inverse`, (n, d) → (n, d)."""
        X = points(X, self.dim)
        out = np.empty_like(X)
        for i in range(X.shape[0]):
            out[i] = X[i] + self._root(X[i]) * self._v
        return out

    def __repr__(self) -> str:
        return f"LocalTranslation(dim={self.dim}, rho={self._rho:g})"


class TranslationChain:
    """Composition ``Φ = ψ_K ∘ … ∘ ψ_1`` of local translations (ψ_1 first).

    Parameters
    ----------
    centers : array_like, shape (K, d)
    vectors : array_like, shape (K, d)
    rhos : array_like, shape (K,)
        Row ``j`` gives ``(p_j, v_j, ρ_j)`` of ``ψ_{j+1}``; every translation
        must satisfy the bound of Eq. 3.43.
    dim : int, optional
        ``d``; needed only for an empty chain given as flat empty lists (it is
        otherwise read from ``centers`` and, if given, must agree).

    Notes
    -----
    Ahonen (2018), Def. 3.33 and Eq. 3.38; docs/math.md §4.
    """

    def __init__(self, centers, vectors, rhos, dim=None):
        centers = param_array(centers, "centers")
        if centers.size == 0 and centers.ndim < 2 and dim is not None:
            centers = centers.reshape(0, int(dim))
        if centers.ndim != 2:
            raise InvalidParameterError(f"centers: expected shape (K, d), got {centers.shape}")
        K, d = centers.shape
        if dim is not None and int(dim) != d:
            raise InvalidParameterError(f"dim: {dim} does not match centers of dimension {d}")
        if d < 1:
            raise InvalidParameterError(
                "centers: dimension must be ≥ 1 (give dim for an empty chain)"
            )
        if K == 0:
            vectors = np.zeros((0, d)) if np.size(vectors) == 0 else vectors
        vectors = param_array(vectors, "vectors", shape=(K, d))
        rhos = param_array(rhos, "rhos", shape=(K,))
        self._dim = d
        self._translations = []
        for j in range(K):
            try:
                self._translations.append(LocalTranslation(centers[j], vectors[j], rhos[j]))
            except InvalidParameterError as exc:
                raise InvalidParameterError(f"translation {j}: {exc}") from None

    @property
    def dim(self) -> int:
        return self._dim

    @property
    def translations(self):
        """The translations ``[ψ_1, …, ψ_K]`` in application order."""
        return list(self._translations)

    @property
    def centers(self) -> np.ndarray:
        """``p_j``, shape (K, d)."""
        return np.array([t.center for t in self._translations]).reshape(-1, self._dim)

    @property
    def vectors(self) -> np.ndarray:
        """``v_j``, shape (K, d)."""
        return np.array([t.vector for t in self._translations]).reshape(-1, self._dim)

    @property
    def rhos(self) -> np.ndarray:
        """``ρ_j``, shape (K,)."""
        return np.array([t.rho for t in self._translations], dtype=np.float64)

    @property
    def max_bound_ratio(self) -> float:
        """``max_j ρ_j‖v_j‖`` (0 for an empty chain); must stay below the bound."""
        return max(
            (t.rho * float(np.linalg.norm(t.vector)) for t in self._translations), default=0.0
        )

    def __len__(self) -> int:
        return len(self._translations)

    def len(self) -> int:
        """Number of translations ``K``."""
        return len(self._translations)

    # -- Φ, Φ⁻¹ -------------------------------------------------------------
    def forward_batch(self, X) -> np.ndarray:
        """``Φ(x) = ψ_K(… ψ_1(x))`` row-wise, (n, d) → (n, d)."""
        Y = points(X, self._dim).copy()
        for t in self._translations:
            Y = t.forward_batch(Y)
        return Y

    def forward(self, x) -> np.ndarray:
        """``Φ(x)`` for one point, (d,) → (d,)."""
        return self.forward_batch(point(x, self._dim)[None, :])[0]

    def inverse_batch(self, X) -> np.ndarray:
        """``Φ⁻¹(x) = ψ_1⁻¹(… ψ_K⁻¹(x))`` row-wise, (n, d) → (n, d)."""
        Y = points(X, self._dim).copy()
        for t in reversed(self._translations):
            Y = t.inverse_batch(Y)
        return Y

    def inverse(self, x) -> np.ndarray:
        """``Φ⁻¹(x)`` for one point, (d,) → (d,)."""
        y = point(x, self._dim).copy()
        for t in reversed(self._translations):
            y = t.inverse(y)
        return y

    def jacobian(self, x) -> np.ndarray:
        """``J_Φ(x) = J_ψK(y_{K−1}) ⋯ J_ψ1(y_0)`` with ``y_j = ψ_j(y_{j−1})``,
        ``y_0 = x`` (Eq. 3.38), (d,) → (d, d)."""
        y = point(x, self._dim).copy()
        J = np.eye(self._dim)
        for t in self._translations:
            J = t.jacobian(y) @ J
            y = t.forward(y)
        return J

    def jacobian_determinant(self, x) -> float:
        """``det J_Φ(x)``, by ``np.linalg.det`` of the explicit :meth:`jacobian`."""
        return float(np.linalg.det(self.jacobian(x)))

    def jacobian_determinant_batch(self, X) -> np.ndarray:
        """Row-wise :meth:`jacobian_determinant`, (n, d) → (n,)."""
        X = points(X, self._dim)
        return np.array([self.jacobian_determinant(x) for x in X])

    def __repr__(self) -> str:
        return f"TranslationChain(K={len(self)}, dim={self._dim})"


class DiffeomorphicDS:
    """Diffeomorphic DS ``f(x) = −S⁻¹ J_Φ(y) B y``, ``y = Φ⁻¹(S (x − x*))``.

    Parameters
    ----------
    chain : TranslationChain
        The diffeomorphism ``Φ``.
    goal : array_like, shape (d,)
        ``x*``.
    scaling : array_like, shape (d, d), optional
        Invertible ``S`` (default ``I``).
    base : array_like, shape (d, d), optional
        ``B`` with ``B + Bᵀ`` positive definite (default ``I``); the base DS
        is ``ẏ = −B y``.

    Notes
    -----
    Ahonen (2018), Def. 3.33 and Eq. 3.32, 3.38; docs/math.md §4.  Unlike the
    core, this reference forms ``J_Φ`` explicitly and applies ``S⁻¹`` with
    ``np.linalg.solve``.  ``V(x) = ½‖y‖²`` satisfies ``dV/dt = −yᵀ B y``.
    The equilibrium is ``x* + S⁻¹ Φ(0)``, i.e. ``x*`` when ``Φ(0) = 0``
    (Eq. 3.54).
    """

    def __init__(self, chain, goal, scaling=None, base=None):
        if not isinstance(chain, TranslationChain):
            raise InvalidParameterError("chain: expected a TranslationChain")
        d = chain.dim
        goal = param_array(goal, "goal", shape=(d,))
        S = np.eye(d) if scaling is None else param_array(scaling, "scaling", shape=(d, d))
        B = np.eye(d) if base is None else param_array(base, "base", shape=(d, d))
        if not np.linalg.cond(S) < 1.0 / np.finfo(float).eps:
            raise InvalidParameterError("scaling: S is singular (or numerically so)")
        if not np.min(np.linalg.eigvalsh(B + B.T)) > 0.0:
            raise InvalidParameterError("base: B + Bᵀ is not positive definite")
        self._chain = chain
        self._goal = goal
        self._S = S
        self._B = B

    @property
    def dim(self) -> int:
        return self._chain.dim

    @property
    def goal(self) -> np.ndarray:
        return self._goal.copy()

    @property
    def chain(self) -> TranslationChain:
        return self._chain

    @property
    def scaling(self) -> np.ndarray:
        return self._S.copy()

    @property
    def base(self) -> np.ndarray:
        return self._B.copy()

    def latent(self, x) -> np.ndarray:
        """``y = Φ⁻¹(S (x − x*))``, (d,) → (d,)."""
        x = point(x, self.dim)
        return self._chain.inverse(self._S @ (x - self._goal))

    def latent_batch(self, X) -> np.ndarray:
        """Row-wise :meth:`latent`, (n, d) → (n, d)."""
        X = points(X, self.dim)
        return self._chain.inverse_batch((X - self._goal) @ self._S.T)

    def velocity(self, x) -> np.ndarray:
        """``f(x) = −S⁻¹ J_Φ(y) B y`` (Eq. 3.32), (d,) → (d,)."""
        y = self.latent(x)
        J = self._chain.jacobian(y)
        return -np.linalg.solve(self._S, J @ (self._B @ y))

    def velocity_batch(self, X) -> np.ndarray:
        """Row-wise :meth:`velocity`, (n, d) → (n, d)."""
        Y = self.latent_batch(X)
        W = np.empty_like(Y)
        for i in range(Y.shape[0]):
            W[i] = self._chain.jacobian(Y[i]) @ (self._B @ Y[i])
        return -np.linalg.solve(self._S, W.T).T

    def lyapunov(self, x) -> float:
        """``V(x) = ½‖Φ⁻¹(S (x − x*))‖²``."""
        y = self.latent(x)
        return float(0.5 * (y @ y))

    def lyapunov_batch(self, X) -> np.ndarray:
        """Row-wise :meth:`lyapunov`, (n, d) → (n,)."""
        Y = self.latent_batch(X)
        return 0.5 * np.einsum("ni,ni->n", Y, Y)

    def __repr__(self) -> str:
        return f"DiffeomorphicDS(K={len(self._chain)}, dim={self.dim})"
