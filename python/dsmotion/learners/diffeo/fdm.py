r"""Numerical kernels of the diffeomorphic learner (private).

Everything here works in the *scaled* coordinates ``z = S (x − x*)`` of
:class:`dsmotion.DiffeomorphicDS`, where the goal is the origin and the data
have roughly unit size.  Notation (Ahonen 2018, Sec. 3.2; Perrin &
Schlehüser-Caissier 2016):

* local translation  ψ_j(y) = y + k_j(y) v_j,  k_j(y) = exp(−ρ_j² ‖y − p_j‖²)   (3.40–3.41)
* chain              Φ = ψ_K ∘ … ∘ ψ_1                                          (3.34)
* invertibility      ρ_j ‖v_j‖ < e^{1/2}/√2 = B                                   (3.43)
* DS                 f(x) = −S⁻¹ J_Φ(y) c y,  y = Φ⁻¹(S (x − x*))                (3.32)

Contents

* :func:`greedy_match` — the fast diffeomorphic-matching heuristic (FDM): greedy
  local translations at the point of largest error, ρ by a bounded 1-D search.
* :func:`best_rho` — that vectorised 1-D search (log-grid + finer log-grid).
* :func:`zero_correction` — one more translation that puts Φ(0) back at 0 (3.54).
* :class:`CosineObjective` — the refinement objective of Remark 3.51 (mean cosine
  between f and the demonstrated velocities) with a hand-written reverse-mode
  gradient through the inverse chain.
* :func:`curve_problems` — self-intersection / doubling-back checks of a curve.

All loops run over the translations of a chain; each step is vectorised over
the points of the curve (or of the data).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree

from dsmotion.core import INVERTIBILITY_BOUND, TranslationChain
from dsmotion.errors import DsmotionError

if TYPE_CHECKING:
    from dsmotion.typing import FloatArray

__all__ = [
    "CosineObjective",
    "MatchResult",
    "apply_translation",
    "best_rho",
    "chain_from_arrays",
    "curve_problems",
    "greedy_match",
    "schedule",
    "zero_correction",
]

_B = INVERTIBILITY_BOUND
#: Resolution of :func:`curve_problems`, as a fraction of the curve's extent.
CURVE_RESOLUTION = 0.02
#: ρ outside this range is rejected by the refinement (kernel wider than 1e8 or narrower than 1e-8 data units).
_RHO_RANGE = (1e-8, 1e8)
#: Objective value returned for a rejected trial point (the cosine objective lies in [−1, 1] + penalty).
_REJECTED = 1e6


def schedule(spec: tuple[float, float], n: int) -> FloatArray:
    """Linear schedule from ``spec[0]`` (first iteration) to ``spec[1]`` (last), shape (n,)."""
    if n <= 1:
        return np.array([float(spec[0])] * max(n, 0))
    return np.linspace(float(spec[0]), float(spec[1]), n)


def apply_translation(Z: FloatArray, p: FloatArray, v: FloatArray, rho: float) -> FloatArray:
    """ψ(Z) = Z + exp(−ρ²‖Z − p‖²) v for every row of ``Z`` (n, d) → (n, d)."""
    q = Z - p
    k = np.exp(-(rho * rho) * np.einsum("ij,ij->i", q, q))
    return Z + k[:, None] * v


def chain_from_arrays(C: FloatArray, V: FloatArray, R: FloatArray, dim: int) -> TranslationChain:
    """The core chain for centres C (K, d), vectors V (K, d), ρ R (K,) (K = 0: identity)."""
    if len(R) == 0:
        return TranslationChain(np.zeros((0, dim)), np.zeros((0, dim)), np.zeros(0), dim=dim)
    return TranslationChain(
        np.ascontiguousarray(C), np.ascontiguousarray(V), np.ascontiguousarray(R)
    )


_UNIT: dict[int, FloatArray] = {}


def _log_grid(lo: float, hi: float, n: int) -> FloatArray:
    """n log-spaced values from lo to hi (both > 0)."""
    u = _UNIT.get(n)
    if u is None:
        u = _UNIT[n] = np.linspace(0.0, 1.0, n)
    return lo * np.exp(u * math.log(hi / lo))


def best_rho(
    R: FloatArray,
    dsq: FloatArray,
    v: FloatArray,
    rho_max: float,
    rho_min: float,
    n_grid: int = 24,
    n_refine: int = 12,
    weights: FloatArray | None = None,
) -> tuple[float, float]:
    r"""ρ minimising the curve error after the translation, on [ρ_lo, ρ_max].

    With the current residuals R_i = Z_i − X_i, the squared distances
    D_i = ‖Z_i − p‖² and k_i(ρ) = exp(−ρ² D_i), the error after ψ is

    .. math:: E(ρ) = Σ_i w_i ‖R_i + k_i v‖² = E_0 + Σ_i w_i (2 k_i (R_i·v) + k_i² ‖v‖²),

    so only the last sum is evaluated: first on a log-spaced grid of
    ``n_grid`` values of ρ in [ρ_lo, ρ_max] with ρ_lo = min(ρ_min, ρ_max/2),
    then on ``n_refine`` log-spaced values between the best grid point's
    neighbours (both passes are one (G, n) array each).

    Parameters
    ----------
    R : ndarray, shape (n, d)
    dsq : ndarray, shape (n,)
    v : ndarray, shape (d,)
    rho_max : float
        Upper bound (the invertibility bound with its safety factor, μB/‖v‖).
    rho_min : float
        Widest kernel considered (smallest ρ).
    weights : ndarray, shape (n,), optional

    Returns
    -------
    rho : float
    gain : float
        E(ρ) − E_0 (≤ 0 when the translation helps).
    """
    a2 = 2.0 * (R @ v)
    c = float(v @ v)
    if weights is not None:
        a2 = a2 * weights
    lo = min(rho_min, 0.5 * rho_max)

    def gains(rhos: FloatArray) -> FloatArray:
        K = np.exp(-np.outer(rhos * rhos, dsq))
        if weights is None:
            return K @ a2 + c * np.einsum("gi,gi->g", K, K)
        return K @ a2 + c * ((K * K) @ weights)

    grid = _log_grid(lo, rho_max, n_grid)
    g = gains(grid)
    i = int(np.argmin(g))
    if n_refine > 0:
        fine = _log_grid(grid[max(i - 1, 0)], grid[min(i + 1, n_grid - 1)], n_refine)
        gf = gains(fine)
        j = int(np.argmin(gf))
        if gf[j] < g[i]:
            return float(fine[j]), float(gf[j])
    return float(grid[i]), float(g[i])


@dataclass
class MatchResult:
    """Output of :func:`greedy_match` (scaled coordinates).

    Attributes
    ----------
    centers, vectors : ndarray, shape (K, d)
    rhos : ndarray, shape (K,)
    curve : ndarray, shape (n, d)
        Φ(source) after the K translations.
    max_errors : ndarray, shape (K + 1,)
        Largest point error ‖Φ(s_i) − x_i‖ before iteration j (the last entry: at the end).
    rms_errors : ndarray, shape (K + 1,)
    stopped_early : bool
        Whether the tolerance was met before ``n_iter`` iterations.
    """

    centers: FloatArray
    vectors: FloatArray
    rhos: FloatArray
    curve: FloatArray
    max_errors: FloatArray
    rms_errors: FloatArray
    stopped_early: bool
    safeties: FloatArray = field(default_factory=lambda: np.zeros(0))


def greedy_match(
    target: FloatArray,
    source: FloatArray,
    n_iter: int,
    beta: tuple[float, float],
    safety: tuple[float, float],
    tol: float,
    rho_min: float = 0.1,
    n_grid: int = 24,
    n_refine: int = 12,
    rho_cap: float = np.inf,
) -> MatchResult:
    r"""Fast diffeomorphic matching (Perrin & Schlehüser-Caissier 2016, Algorithm 1;
    Ahonen 2018, Sec. 3.2.4).

    Starting from Z = source, iteration j (j = 1..n_iter):

    1. m = argmax_i ‖X_i − Z_i‖ (the point of largest error);
    2. p_j = Z_m, v_j = β_j (X_m − Z_m);
    3. ρ_j = argmin_{ρ ≤ μ_j B/‖v_j‖} Σ_i ‖ψ_j(Z_i) − X_i‖² (:func:`best_rho`),
       so ρ_j ‖v_j‖ ≤ μ_j e^{1/2}/√2 (3.43 with the safety factor μ_j < 1);
    4. Z ← ψ_j(Z), all points at once.

    It stops when the largest error is below ``tol``.  β_j and μ_j follow
    linear schedules from ``beta[0]`` to ``beta[1]`` and ``safety[0]`` to
    ``safety[1]``.

    Parameters
    ----------
    target : ndarray, shape (n, d)
        Curve to reach (X).
    source : ndarray, shape (n, d)
        Curve to deform (point i of the source is matched to point i of the target).
    n_iter : int
        Largest number of translations K.
    beta, safety : (float, float)
    tol : float
        Early-stop threshold on the largest point error.
    rho_min, n_grid, n_refine
        Of :func:`best_rho`.

    Returns
    -------
    MatchResult
    """
    X = np.asarray(target, dtype=np.float64)
    Z = np.array(source, dtype=np.float64)
    n, d = X.shape
    betas = schedule(beta, n_iter)
    mus = schedule(safety, n_iter)
    C = np.empty((n_iter, d))
    V = np.empty((n_iter, d))
    Rh = np.empty(n_iter)
    Mu = np.empty(n_iter)
    max_err = np.empty(n_iter + 1)
    rms_err = np.empty(n_iter + 1)
    R = Z - X
    e2 = np.einsum("ij,ij->i", R, R)
    K = 0
    stopped = False
    for j in range(n_iter):
        m = int(np.argmax(e2))
        max_err[j] = np.sqrt(e2[m])
        rms_err[j] = np.sqrt(e2.mean())
        if max_err[j] <= tol:
            stopped = True
            break
        p = Z[m].copy()
        v = -betas[j] * R[m]
        nv = float(np.sqrt(v @ v))
        rho_max = min(mus[j] * _B / nv, rho_cap)
        q = Z - p
        dsq = np.einsum("ij,ij->i", q, q)
        rho, _ = best_rho(R, dsq, v, rho_max, rho_min, n_grid, n_refine)
        k = np.exp(-(rho * rho) * dsq)
        Z += k[:, None] * v
        R += k[:, None] * v
        e2 = np.einsum("ij,ij->i", R, R)
        C[K], V[K], Rh[K], Mu[K] = p, v, rho, mus[j]
        K += 1
    max_err[K] = float(np.sqrt(e2.max()))
    rms_err[K] = float(np.sqrt(e2.mean()))
    return MatchResult(
        centers=C[:K].copy(),
        vectors=V[:K].copy(),
        rhos=Rh[:K].copy(),
        curve=Z,
        max_errors=max_err[: K + 1].copy(),
        rms_errors=rms_err[: K + 1].copy(),
        stopped_early=stopped,
        safeties=Mu[:K].copy(),
    )


def zero_correction(
    C: FloatArray,
    V: FloatArray,
    R: FloatArray,
    curve: FloatArray,
    target: FloatArray,
    safety: float,
    rho_min: float = 0.1,
    max_rounds: int = 3,
    n_grid: int = 24,
    n_refine: int = 12,
    rho: float | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, float]:
    r"""Append translations until Φ(0) = 0 (Eq. 3.54).

    With c = Φ(0) evaluated by the core, the translation p = c, v = −c
    maps c exactly to 0: k(c) = exp(−ρ²‖c − c‖²) = 1, so ψ(c) = c − c = 0 in
    floating point too.  Its ρ is ``rho`` when given (capped at μB/‖c‖),
    otherwise chosen, under ρ‖c‖ ≤ μB, to disturb the matched curve least
    (:func:`best_rho` on the curve error).  Φ(0) is
    checked again with the core and the step repeated (at most
    ``max_rounds`` times) should it not be 0 to 1e-14.

    Parameters
    ----------
    C, V, R : chain arrays (K, d), (K, d), (K,)
    curve : ndarray, shape (n, d)
        Φ(source) for the chain C, V, R.
    target : ndarray, shape (n, d)
    safety : float
        μ of the bound for the appended translations.

    Returns
    -------
    C, V, R : the chain with the correction(s) appended
    curve : ndarray, shape (n, d)
        The updated Φ(source).
    residual : float
        ‖Φ(0)‖ of the final chain (core evaluation).
    """
    d = curve.shape[1]
    origin = np.zeros(d)
    Z = np.array(curve)
    for _ in range(max_rounds):
        c = np.asarray(chain_from_arrays(C, V, R, d).forward(origin), dtype=np.float64)
        nc = float(np.linalg.norm(c))
        if nc <= 1e-14:
            return C, V, R, Z, nc
        v = -c
        rho_max = safety * _B / nc
        q = Z - c
        dsq = np.einsum("ij,ij->i", q, q)
        if rho is None:
            rc, _ = best_rho(Z - target, dsq, v, rho_max, rho_min, n_grid, n_refine)
        else:
            rc = min(float(rho), rho_max)
        Z = Z + np.exp(-(rc * rc) * dsq)[:, None] * v
        C = np.vstack([C, c[None, :]])
        V = np.vstack([V, v[None, :]])
        R = np.concatenate([R, [rc]])
    c = np.asarray(chain_from_arrays(C, V, R, d).forward(origin), dtype=np.float64)
    return C, V, R, Z, float(np.linalg.norm(c))


# --------------------------------------------------------------------------
# refinement (Remark 3.51)
# --------------------------------------------------------------------------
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
            value, gC, gV, gR = _chain_value_and_grads(C, V, R, self.Z, self.E, self.s_inv)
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
            _origin_adjoint(C[:K], V[:K], R[:K], o, ob, gC, gV, gR)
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
    """o_0 = 0, o_j = ψ_j(o_{j−1}); shape (K + 1, d)."""
    K, d = V.shape
    o = np.zeros((K + 1, d))
    for j in range(K):
        q = o[j] - C[j]
        o[j + 1] = o[j] + math.exp(-(R[j] ** 2) * float(q @ q)) * V[j]
    return o


def _origin_adjoint(
    C: FloatArray,
    V: FloatArray,
    R: FloatArray,
    o: FloatArray,
    ob: FloatArray,
    gC: FloatArray,
    gV: FloatArray,
    gR: FloatArray,
) -> None:
    """Add the reverse-mode gradient of ob·Φ_K(0) to gC, gV, gR (in place); o from :func:`_walk_origin`."""
    ob = np.array(ob, dtype=np.float64)
    for j in range(V.shape[0] - 1, -1, -1):
        q = o[j] - C[j]
        a = float(q @ q)
        k = math.exp(-(R[j] ** 2) * a)
        al = 2.0 * R[j] ** 2 * k
        vo = float(V[j] @ ob)
        gV[j] += k * ob
        gC[j] += al * vo * q
        gR[j] += vo * (-2.0 * R[j] * a * k)
        ob = ob - al * vo * q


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
    C: FloatArray, V: FloatArray, R: FloatArray, Z: FloatArray, E: FloatArray, s_inv: FloatArray
) -> tuple[float, FloatArray, FloatArray, FloatArray]:
    """−mean cos and its gradients with respect to the chain's centres, vectors and ρ."""
    K, d = V.shape
    N = Z.shape[0]
    Y0 = np.asarray(chain_from_arrays(C, V, R, d).inverse_batch(Z))
    rho2 = R * R
    # forward walk y_j = ψ_j(y_{j-1}), w_j = J_ψj(y_{j-1}) w_{j-1}; store q, a, s, w
    Q = np.empty((K, N, d))
    A = np.empty((K, N))
    S = np.empty((K, N))
    Ws = np.empty((K + 1, N, d))
    Y = Y0
    W = -Y0
    Ws[0] = W
    for j in range(K):
        q = Y - C[j]
        Q[j] = q
        A[j] = a = np.einsum("ij,ij->i", q, q)
        S[j] = s = np.einsum("ij,ij->i", q, W)
        k = np.exp(-rho2[j] * a)
        W = W - (2.0 * rho2[j] * k * s)[:, None] * V[j]
        Ws[j + 1] = W
        Y = Y + k[:, None] * V[j]
    Kk = np.exp(-rho2[:, None] * A)  # (K, N), the same values as in the walk
    alpha = 2.0 * rho2[:, None] * Kk  # α_j(y_{j-1})
    F = W * s_inv
    nf = np.maximum(np.linalg.norm(F, axis=1), 1e-300)
    Fh = F / nf[:, None]
    cos = np.einsum("ij,ij->i", Fh, E)
    value = -float(cos.mean())
    # reverse pass 1: the w recursion, w_j = w_{j-1} − α_j s_j v_j (y held fixed)
    Wb = (-(E - cos[:, None] * Fh) / (nf[:, None] * N)) * s_inv
    Wbs = np.empty((K, N, d))  # adjoint of w_j (output of step j)
    G = np.empty((K, N))  # v_j · w̄_j
    for j in range(K - 1, -1, -1):
        Wbs[j] = Wb
        G[j] = g = Wb @ V[j]
        Wb = Wb - (alpha[j] * g)[:, None] * Q[j]
    Wprev = Ws[:K]  # w_{j-1} for step j
    # explicit adjoint of y_{j-1} from step j: −g (s ∇α + α w), ∇α = −2ρ² α q
    ye = (G * 2.0 * rho2[:, None] * alpha * S)[:, :, None] * Q - (G * alpha)[:, :, None] * Wprev
    gV = -np.einsum("kn,knd->kd", alpha * S, Wbs)
    gC = -ye.sum(axis=1)
    gR = -np.sum(G * S * 4.0 * R[:, None] * Kk * (1.0 - rho2[:, None] * A), axis=1)
    # reverse pass 2: the implicit inverse steps y_{j-1} = ψ_j⁻¹(y_j); λ = J_ψj⁻ᵀ ȳ_{j-1}, Jᵀ = I − α q vᵀ
    VQ = np.einsum("knd,kd->kn", Q, V)
    den = 1.0 - alpha * VQ  # det J_ψj > 0
    Lam = np.empty((K, N, d))
    Yb = ye[0] - Wb  # w_0 = −y_0
    for j in range(K):
        lam = Yb + (alpha[j] * (Yb @ V[j]) / den[j])[:, None] * Q[j]
        Lam[j] = lam
        if j + 1 < K:
            Yb = ye[j + 1] + lam
    VL = np.einsum("knd,kd->kn", Lam, V)
    gV -= np.einsum("kn,knd->kd", Kk, Lam)
    gC -= np.einsum("kn,knd->kd", alpha * VL, Q)
    gR -= np.sum(VL * (-2.0 * R[:, None] * A * Kk), axis=1)
    return value, gC, gV, gR


# --------------------------------------------------------------------------
# curve checks
# --------------------------------------------------------------------------
def coarsen(curve: FloatArray, spacing: float) -> FloatArray:
    """The points of a polyline that are at least ``spacing`` from the previously kept one (the
    first and the last point always kept): wiggles smaller than ``spacing`` disappear."""
    P = np.asarray(curve, dtype=np.float64)
    keep = [0]
    last = P[0]
    for i in range(1, P.shape[0] - 1):
        if np.linalg.norm(P[i] - last) >= spacing:
            keep.append(i)
            last = P[i]
    if P.shape[0] > 1:
        if len(keep) > 1 and np.linalg.norm(P[-1] - P[keep[-1]]) < 0.5 * spacing:
            keep.pop()
        keep.append(P.shape[0] - 1)
    return P[keep]


def _equal_arc(P: FloatArray, n: int) -> FloatArray:
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
    u = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(u, s, P[:, j]) for j in range(P.shape[1])])


def curve_problems(
    curve: FloatArray,
    reversal_cos: float = -0.5,
    gap: float = 0.5,
    resolution: float = CURVE_RESOLUTION,
) -> list[str]:
    r"""Reasons why a curve cannot be the image of a straight line under a
    diffeomorphism Φ with Φ(0) = 0 (or only badly), at the scale of the curve.

    The curve is first looked at with the resolution ``resolution`` times its extent (the
    largest side of its bounding box): :func:`coarsen` drops the wiggles smaller than that, and
    the rest is resampled to the same number of points at equal arc length.  So the jitter of
    a resting start or the noise of a recording (a cloud of samples within a fraction of a
    millimetre, which by arc length can be a good part of the curve's samples) is not a loop,
    while a turn or a loop of the size of the motion still is.

    * *doubling back*: two consecutive chords of w = max(1, n // 64) steps
      (the curve being resampled to equal arc-length steps h) whose directions
      make a cosine below ``reversal_cos``; hooks shorter than that are ignored;
    * *self-intersection*: two points whose index differs by more than
      max(3, w, 4δ/h) but which are closer than max(``gap``·h, δ), δ = ``resolution`` times the
      extent; in 2-D also two segments
      more than w apart that cross (orientation test on the candidate pairs a k-d tree finds).
      The end point (the goal) is part of the curve, so a curve that passes
      through the goal before its end is reported too.

    Parameters
    ----------
    curve : ndarray, shape (n, d)
        Points at (roughly) equal arc-length steps.

    Returns
    -------
    list of str
        Empty when the curve looks fine.
    """
    P = np.asarray(curve, dtype=np.float64)
    n, d = P.shape
    out: list[str] = []
    ext = float(np.max(P.max(axis=0) - P.min(axis=0))) if n else 0.0
    if not ext > 0:
        return ["the curve does not move"]
    C = coarsen(P, resolution * ext)
    if C.shape[0] < 3:
        return out
    P = _equal_arc(C, n)
    D = np.diff(P, axis=0)
    L = np.linalg.norm(D, axis=1)
    h = float(np.median(L)) if L.size else 0.0
    if h <= 0:
        return ["the curve does not move"]
    # directions of chords spanning w samples (about 1.5 % of the length), so that a hook
    # smaller than that (e.g. demonstrations arriving at the goal from different sides) is ignored
    w = max(1, n // 64)
    Dw = P[w:] - P[:-w]
    Lw = np.linalg.norm(Dw, axis=1)
    if Dw.shape[0] > w:
        ok = (Lw[:-w] > 1e-9 * h) & (Lw[w:] > 1e-9 * h)
        cs = np.einsum("ij,ij->i", Dw[:-w], Dw[w:]) / np.where(ok, Lw[:-w] * Lw[w:], 1.0)
        bad = np.flatnonzero(ok & (cs < reversal_cos))
        if bad.size:
            ang = float(np.degrees(np.arccos(np.clip(cs[bad].min(), -1, 1))))
            out.append(
                f"it doubles back (a turn of {ang:.0f} degrees near point {int(bad[0]) + w} of {n})"
            )
    tree = cKDTree(P)
    found = None
    # two points closer than the resolution δ that are more than 4δ apart along the curve (a loop
    # of that size, not a neighbour): in 3-D a loop rarely meets itself exactly
    delta = resolution * ext
    pairs = tree.query_pairs(max(gap * h, delta), output_type="ndarray")
    if pairs.size:
        pairs = pairs[np.abs(pairs[:, 0] - pairs[:, 1]) > max(3, w, int(np.ceil(4.0 * delta / h)))]
        if pairs.size:
            found = (int(pairs[0].min()), int(pairs[0].max()))
    if found is None and d == 2 and n >= 4:
        found = _segment_crossing_2d(P, tree, 2.0 * float(L.max()), max(2, w + 1))
    if found is not None:
        out.append(f"it self-intersects (points {found[0]} and {found[1]} of {n} meet)")
    return out


def _segment_crossing_2d(
    P: FloatArray, tree: cKDTree, radius: float, min_sep: int = 2
) -> tuple[int, int] | None:
    """A pair (i, j), j >= i + min_sep, of properly crossing segments [P_i, P_i+1], [P_j, P_j+1] (2-D).

    Two crossing segments no longer than ``radius``/2 have endpoints within ``radius`` of
    each other, so only the point pairs the tree finds within it are tested."""
    m = P.shape[0] - 1
    pairs = tree.query_pairs(radius, output_type="ndarray")
    if pairs.size == 0:
        return None
    cand = []
    for di in (0, -1):
        for dj in (0, -1):
            cand.append(np.column_stack([pairs[:, 0] + di, pairs[:, 1] + dj]))
    S = np.concatenate(cand)
    S = np.sort(S, axis=1)
    S = S[(S[:, 0] >= 0) & (S[:, 1] < m) & (S[:, 1] - S[:, 0] >= min_sep)]
    if S.size == 0:
        return None
    S = np.unique(S, axis=0)
    a, b = P[S[:, 0]], P[S[:, 0] + 1]
    c, e = P[S[:, 1]], P[S[:, 1] + 1]

    def orient(o: FloatArray, p: FloatArray, r: FloatArray) -> FloatArray:
        return (p[:, 0] - o[:, 0]) * (r[:, 1] - o[:, 1]) - (p[:, 1] - o[:, 1]) * (r[:, 0] - o[:, 0])

    hit = (orient(c, e, a) * orient(c, e, b) < 0) & (orient(a, b, c) * orient(a, b, e) < 0)
    if not np.any(hit):
        return None
    i = int(np.argmax(hit))
    return int(S[i, 0]), int(S[i, 1])
