r"""The cosine objective of the refinement (Ahonen 2018, Remark 3.51, Eq. 3.52–3.54) and its
hand-written reverse-mode gradient through the inverse chain.

Notation as in :mod:`.fdm`: ψ_j(y) = y + k_j(y) v_j, k_j(y) = exp(−ρ_j²‖y − p_j‖²),
Φ = ψ_K ∘ … ∘ ψ_1, B = e^{1/2}/√2, scaled coordinates z = S (x − x*).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from dsmotion import _core
from dsmotion.core import INVERTIBILITY_BOUND, TranslationChain
from dsmotion.errors import ConvergenceError, DsmotionError

from .fdm import chain_from_arrays

if TYPE_CHECKING:
    from dsmotion.typing import FloatArray

__all__ = ["CosineObjective"]

_B = INVERTIBILITY_BOUND
#: ρ outside this range is rejected by the refinement (kernel wider than 1e8 or narrower than 1e-8
#: data units).
_RHO_RANGE = (1e-8, 1e8)
#: Objective value returned for a rejected trial point (the cosine objective lies in [−1, 1] +
#: penalty).
_REJECTED = 1e6


def _h(t: FloatArray) -> FloatArray:
    """tanh(t)/t (1 at t = 0)."""
    small = t < 1e-4
    ts = np.where(small, 1.0, t)
    with np.errstate(over="ignore", invalid="ignore"):
        return np.where(small, 1.0 - t * t / 3.0, np.tanh(ts) / ts)


def _dh(t: FloatArray) -> FloatArray:
    """d/dt tanh(t)/t = (1 − tanh²t)/t − tanh(t)/t² (−2t/3 near 0)."""
    small = t < 1e-4
    ts = np.where(small, 1.0, t)
    th = np.tanh(ts)
    return np.where(small, -2.0 * t / 3.0, (1.0 - th * th) / ts - th / (ts * ts))


class CosineObjective:
    r"""J(θ) = −(1/N) Σ_i cos∠(f(x_i), ẋ_i)  (Ahonen 2018, Eq. 3.52), under 3.53 and 3.54.

    Parameters θ of the free translations j = 1..K: centre p_j ∈ R^d, u_j ∈ R^d
    and r_j ∈ R, with ρ_j = e^{r_j} and v_j = u_j tanh(t_j)/t_j,
    t_j = ρ_j‖u_j‖/(μB), so that ρ_j‖v_j‖ = μB tanh(t_j) < μB holds for every θ
    (3.53 with the margin μ < 1).

    The constraint f(0) = 0 (3.54) holds exactly: the chain evaluated is
    ψ_c ∘ Φ_K with the correction ψ_c of :func:`zero_correction`, p_c = c(θ),
    v_c = −c(θ), c(θ) = Φ_K(0), and ρ_c = ρ₀/√(1 + (ρ₀‖c‖/(μ_c B))²), so that
    ρ_c‖c‖ < μ_c B for every c (ρ₀ is set so that ρ_c equals ``correction_rho``
    at ``correction_c0``), and the objective is the cosine of the very model the
    caller builds (:meth:`correction_rho_for`).  Its dependence on θ through c is
    differentiated too.
    An optional penalty λ‖Φ_K(0)‖² keeps the correction small.

    ``value_and_grad(θ)`` evaluates the data points' latent images
    y_0 = Φ⁻¹(z) with the core (``inverse_batch``), re-walks the chain forward
    in NumPy (y_j = ψ_j(y_{j−1}), w_j = J_ψj(y_{j−1}) w_{j−1}, w_0 = −y_0), and
    differentiates in reverse mode.  The inverse steps are differentiated
    implicitly: from ψ_j(y_{j−1}; θ_j) = y_j,
    dy_{j−1} = J_ψj⁻¹ (dy_j − ∂ψ_j/∂θ_j dθ_j), with J_ψj⁻ᵀ applied by
    Sherman–Morrison (J_ψ = I − α v qᵀ, α = 2ρ²k, q = y − p).

    Parameters
    ----------
    Z : ndarray, shape (N, d)
        Data points in scaled coordinates.
    E : ndarray, shape (N, d)
        Unit demonstrated velocity directions in original coordinates.
    scale : ndarray, shape (d,)
        The data size s, S = diag(1/s): f = −S⁻¹ J_Φ c y, so directions are compared
        after multiplying by S⁻¹ = diag(s).
    n_translations : int
        K, the free translations.
    mu : float
        Safety factor μ < 1 of the reparametrisation.
    correction_rho : float or None
        ρ_c of the built-in Φ(0) correction at ‖c‖ = ``correction_c0`` (None: no
        correction, Φ_K alone).
    correction_c0 : float
        ‖Φ_K(0)‖ at which ρ_c = ``correction_rho`` (with ``correction_rho``·c0 < μ_c B).
    correction_mu : float
        μ_c of the correction's bound.
    penalty : float
        λ (>= 0).
    """

    def __init__(
        self,
        Z: FloatArray,
        E: FloatArray,
        scale: FloatArray,
        n_translations: int,
        mu: float,
        correction_rho: float | None = None,
        correction_c0: float = 0.0,
        correction_mu: float = 0.95,
        penalty: float = 0.0,
    ) -> None:
        self.Z = np.ascontiguousarray(Z, dtype=np.float64)
        self.E = np.asarray(E, dtype=np.float64)
        self.s_inv = np.asarray(scale, dtype=np.float64)  # the diagonal of S⁻¹
        self.K = int(n_translations)
        self.d = self.Z.shape[1]
        self.mu = float(mu)
        self.correction_mu = float(correction_mu)
        self.rho0: float | None = None
        if correction_rho is not None:
            x = float(correction_rho) * float(correction_c0) / (self.correction_mu * _B)
            self.rho0 = float(correction_rho) / math.sqrt(max(1.0 - x * x, 1e-12))
        self.penalty = float(penalty)
        self.n_evals = 0
        self.n_rejected = 0
        #: t of every inverse step of every point at the last evaluation (warm starts of the next)
        self._steps = np.full((self.Z.shape[0], self.K + (self.rho0 is not None)), np.nan)

    # -- parametrisation ---------------------------------------------------
    # θ_j = (p_j, u_j, r_j):  ρ_j = e^{r_j},  v_j = h(t_j) u_j,  t_j = ρ_j‖u_j‖/(μB),  h(t) = tanh(t)/t,
    # so ρ_j‖v_j‖ = μB tanh(t_j) < μB for every θ, and v_j ≈ u_j while the bound is far.
    def pack(self, C: FloatArray, V: FloatArray, R: FloatArray) -> FloatArray:
        """θ from the free translations' arrays (ρ‖v‖/(μB) is clipped to at most 1 − 1e-9 first)."""
        M = self.mu * _B
        nv = np.linalg.norm(V, axis=1)
        ratio = np.minimum(R * nv / M, 1.0 - 1e-9)
        t = np.arctanh(ratio)
        nu = t * M / R
        U = V * np.where(nv > 0, nu / np.where(nv > 0, nv, 1.0), 1.0)[:, None]
        return np.concatenate([C, U, np.log(R)[:, None]], axis=1).ravel()

    def unpack(
        self, theta: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """(C, V, ρ, U, t) of the free translations from θ."""
        T = theta.reshape(self.K, 2 * self.d + 1)
        C = T[:, : self.d]
        U = T[:, self.d : 2 * self.d]
        with np.errstate(over="ignore"):
            R = np.exp(T[:, -1])
        nu = np.sqrt(np.einsum("ij,ij->i", U, U))
        t = R * nu / (self.mu * _B)
        V = U * _h(t)[:, None]
        return C, V, R, U, t

    def correction_rho_for(self, c_norm: float) -> float:
        """ρ_c = ρ₀/√(1 + (ρ₀‖c‖/(μ_c B))²) of the correction for ‖Φ_K(0)‖ = ``c_norm``."""
        if self.rho0 is None:
            raise ValueError("no correction configured")
        x = self.rho0 * c_norm / (self.correction_mu * _B)
        return self.rho0 / math.sqrt(1.0 + x * x)

    def full_chain(
        self, theta: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """(C, V, R) of ψ_c ∘ Φ_K (NumPy c = Φ_K(0)) and the walk of 0 through Φ_K, shape (K + 1, d)."""
        C, V, R, _, _ = self.unpack(theta)
        o = _walk_origin(C, V, R)
        if self.rho0 is None:
            return C, V, R, o
        c = o[-1]
        rc = self.correction_rho_for(float(np.linalg.norm(c)))
        return (
            np.vstack([C, c[None, :]]),
            np.vstack([V, -c[None, :]]),
            np.concatenate([R, [rc]]),
            o,
        )

    def chain(self, theta: FloatArray) -> TranslationChain:
        """The core chain of the free translations (without the correction)."""
        C, V, R, _, _ = self.unpack(theta)
        return chain_from_arrays(C, V, R, self.d)

    # -- objective -----------------------------------------------------------
    def cosines(self, theta: FloatArray) -> FloatArray:
        """cos∠(f(x_i), ẋ_i) of the corrected chain, shape (N,)."""
        C, V, R, _ = self.full_chain(theta)
        return _chain_cosines(C, V, R, self.Z, self.E, self.s_inv)

    def _valid(self, theta: FloatArray, R: FloatArray) -> bool:
        return bool(
            np.all(np.isfinite(theta)) and np.all(R > _RHO_RANGE[0]) and np.all(R < _RHO_RANGE[1])
        )

    def value_and_grad(self, theta: FloatArray) -> tuple[float, FloatArray]:
        """J(θ) and ∂J/∂θ (same layout as θ)."""
        self.n_evals += 1
        K, d = self.K, self.d
        theta = np.asarray(theta, dtype=np.float64)
        _, _, Rf, U, t = self.unpack(theta)
        C, V, R, o = self.full_chain(theta)
        # an L-BFGS trial step may leave the representable range (ρ → 0 or ∞) or the
        # correction's bound: reject it (L-BFGS-B then shortens the step)
        if not self._valid(theta, R):
            self.n_rejected += 1
            return _REJECTED, np.zeros_like(theta)
        try:
            value, gC, gV, gR = _chain_value_and_grads(
                C, V, R, self.Z, self.E, self.s_inv, self._steps
            )
        except DsmotionError:
            self.n_rejected += 1
            return _REJECTED, np.zeros_like(theta)
        # the correction's p_c = c, v_c = −c: c̄ = p̄_c − v̄_c, then back through c = Φ_K(0)
        ob = np.zeros(d)
        if self.rho0 is not None:
            c = o[K]
            x = self.rho0 * float(np.linalg.norm(c)) / (self.correction_mu * _B)
            drho_dc = (
                -self.rho0
                * (self.rho0 / (self.correction_mu * _B)) ** 2
                * (1.0 + x * x) ** -1.5
                * c
            )
            ob += gC[K] - gV[K] + gR[K] * drho_dc
            gC, gV, gR = gC[:K], gV[:K], gR[:K]
        if self.penalty > 0:
            value += self.penalty * float(o[K] @ o[K])
            ob += 2.0 * self.penalty * o[K]
        if np.any(ob != 0):
            _origin_adjoint((C[:K], V[:K], R[:K]), o, ob, (gC, gV, gR))
        # chain rule through ρ = e^r, v = h(t) u, t = ρ‖u‖/(μB)
        M = self.mu * _B
        nu = np.sqrt(np.einsum("ij,ij->i", U, U))
        dh = _dh(t)
        uv = np.einsum("ij,ij->i", U, gV)
        gU = _h(t)[:, None] * gV + (dh * Rf / M * uv / np.where(nu > 0, nu, 1.0))[:, None] * U
        gRt = gR + dh * nu / M * uv
        grad = np.concatenate([gC, gU, (gRt * Rf)[:, None]], axis=1).ravel()
        return value, grad


def _walk_origin(C: FloatArray, V: FloatArray, R: FloatArray) -> FloatArray:
    """o_0 = 0, o_j = ψ_j(o_{j−1}); shape (K + 1, d) (core kernel)."""
    return _core.chain_origin_walk(*_contiguous(C, V, R))


def _origin_adjoint(
    chain: tuple[FloatArray, FloatArray, FloatArray],
    o: FloatArray,
    ob: FloatArray,
    grads: tuple[FloatArray, FloatArray, FloatArray],
) -> None:
    """Add the reverse-mode gradient of ob·Φ_K(0) to ``grads`` (centres, vectors, ρ; in place)
    for the ``chain`` (C, V, R); o from :func:`_walk_origin` (core kernel)."""
    C, V, R = chain
    gC, gV, gR = grads
    dC, dV, dR = _core.chain_origin_adjoint(
        *_contiguous(C, V, R), np.ascontiguousarray(o), np.ascontiguousarray(ob, dtype=np.float64)
    )
    gC += dC
    gV += dV
    gR += dR


def _contiguous(*arrays: FloatArray) -> list[FloatArray]:
    return [np.ascontiguousarray(a, dtype=np.float64) for a in arrays]


def _chain_cosines(
    C: FloatArray, V: FloatArray, R: FloatArray, Z: FloatArray, E: FloatArray, s_inv: FloatArray
) -> FloatArray:
    """cos∠(S⁻¹ J_Φ(y)(−y), e_i) at y = Φ⁻¹(z_i), shape (N,)."""
    Y = np.asarray(chain_from_arrays(C, V, R, Z.shape[1]).inverse_batch(Z))
    W = -Y
    for j in range(len(R)):
        q = Y - C[j]
        k = np.exp(-(R[j] ** 2) * np.einsum("ij,ij->i", q, q))
        s = np.einsum("ij,ij->i", q, W)
        W = W - (2.0 * R[j] ** 2 * k * s)[:, None] * V[j]
        Y = Y + k[:, None] * V[j]
    F = W * s_inv
    nf = np.linalg.norm(F, axis=1)
    return np.einsum("ij,ij->i", F, E) / np.maximum(nf, 1e-300)


def _chain_value_and_grads(
    C: FloatArray,
    V: FloatArray,
    R: FloatArray,
    Z: FloatArray,
    E: FloatArray,
    s_inv: FloatArray,
    steps: FloatArray | None = None,
) -> tuple[float, FloatArray, FloatArray, FloatArray]:
    """−mean cos and its gradients with respect to the chain's centres, vectors and ρ, by the
    core kernels (``rust/core/src/train_chain.rs``): the latent points Φ⁻¹(z_i) by Newton steps
    warm-started from ``steps`` (N, K; updated in place; None: the core chain's ``inverse_batch``),
    then the forward walk and both reverse passes (the w recursion, then the implicit inverse
    steps, :class:`CosineObjective`) by ``chain_cosine_value_and_grad``."""
    C, V, R = _contiguous(C, V, R)
    if steps is None:
        Y0 = np.asarray(chain_from_arrays(C, V, R, Z.shape[1]).inverse_batch(Z))
    else:
        try:
            Y0 = _core.chain_latent_points(C, V, R, np.ascontiguousarray(Z), steps)
        except ConvergenceError:  # not seen under the bound; the core's safeguarded inverse then
            steps[:] = np.nan
            Y0 = np.asarray(chain_from_arrays(C, V, R, Z.shape[1]).inverse_batch(Z))
    value, (gC, gV, gR) = _core.chain_cosine_value_and_grad(C, V, R, Y0, *_contiguous(E, s_inv))
    return value, gC, gV, gR
