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

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from dsmotion.core import INVERTIBILITY_BOUND, TranslationChain

if TYPE_CHECKING:
    from dsmotion.typing import FloatArray

__all__ = [
    "MatchResult",
    "apply_translation",
    "best_rho",
    "greedy_match",
    "zero_correction",
    "chain_from_arrays",
    "CosineObjective",
    "curve_problems",
    "schedule",
]

_B = INVERTIBILITY_BOUND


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
    return TranslationChain(np.ascontiguousarray(C), np.ascontiguousarray(V), np.ascontiguousarray(R))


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

    grid = np.geomspace(lo, rho_max, n_grid)
    g = gains(grid)
    i = int(np.argmin(g))
    if n_refine > 0:
        fine = np.geomspace(grid[max(i - 1, 0)], grid[min(i + 1, n_grid - 1)], n_refine)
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
        rho_max = mus[j] * _B / nv
        q = Z - p
        dsq = np.einsum("ij,ij->i", q, q)
        rho, _ = best_rho(R, dsq, v, rho_max, rho_min, n_grid, n_refine)
        k = np.exp(-(rho * rho) * dsq)
        Z += k[:, None] * v
        R += k[:, None] * v
        e2 = np.einsum("ij,ij->i", R, R)
        C[K], V[K], Rh[K], Mu[K] = p, v, rho, mus[j]
        K += 1
    else:
        pass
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
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, float]:
    r"""Append translations until Φ(0) = 0 (Eq. 3.54).

    With c = Φ(0) evaluated by the core, the translation p = c, v = −c
    maps c exactly to 0: k(c) = exp(−ρ²‖c − c‖²) = 1, so ψ(c) = c − c = 0 in
    floating point too.  Its ρ is chosen, under ρ‖c‖ ≤ μB, to disturb the
    matched curve least (:func:`best_rho` on the curve error).  Φ(0) is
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
        rho, _ = best_rho(Z - target, dsq, v, rho_max, rho_min, n_grid, n_refine)
        Z = Z + np.exp(-(rho * rho) * dsq)[:, None] * v
        C = np.vstack([C, c[None, :]])
        V = np.vstack([V, v[None, :]])
        R = np.concatenate([R, [rho]])
    c = np.asarray(chain_from_arrays(C, V, R, d).forward(origin), dtype=np.float64)
    return C, V, R, Z, float(np.linalg.norm(c))


# --------------------------------------------------------------------------
# refinement (Remark 3.51)
# --------------------------------------------------------------------------
def _sigmoid(s: FloatArray) -> FloatArray:
    return 0.5 * (1.0 + np.tanh(0.5 * s))


class CosineObjective:
    r"""J(θ) = −(1/N) Σ_i cos∠(f(x_i), ẋ_i) + λ ‖Φ(0)‖²  (Ahonen 2018, Eq. 3.52–3.54).

    Parameters θ of translation j: centre p_j ∈ R^d, vector v_j ∈ R^d and s_j ∈ R,
    with ρ_j = μ B σ(s_j)/‖v_j‖ (σ the logistic function), so that
    ρ_j‖v_j‖ = μ B σ(s_j) < μ B holds for every θ (3.53 with margin μ < 1).
    The constraint f(0) = 0 (3.54) is the penalty λ‖Φ(0)‖²; the caller
    appends the exact :func:`zero_correction` afterwards.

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
        Diagonal of S (f = −S⁻¹ J_Φ c y, so directions are compared after S⁻¹).
    n_translations : int
    mu : float
        Safety factor μ < 1 of the reparametrisation.
    penalty : float
        λ.
    """

    def __init__(self, Z: FloatArray, E: FloatArray, scale: FloatArray, n_translations: int, mu: float,
                 penalty: float) -> None:
        self.Z = np.ascontiguousarray(Z, dtype=np.float64)
        self.E = np.asarray(E, dtype=np.float64)
        self.inv_scale = 1.0 / np.asarray(scale, dtype=np.float64)
        self.K = int(n_translations)
        self.d = self.Z.shape[1]
        self.mu = float(mu)
        self.penalty = float(penalty)
        self.n_evals = 0

    # -- parametrisation ---------------------------------------------------
    def pack(self, C: FloatArray, V: FloatArray, R: FloatArray) -> FloatArray:
        """θ from chain arrays; ρ‖v‖/(μB) is clipped into [1e-6, 1 − 1e-6] first."""
        ratio = np.clip(R * np.linalg.norm(V, axis=1) / (self.mu * _B), 1e-6, 1.0 - 1e-6)
        s = np.log(ratio) - np.log1p(-ratio)
        return np.concatenate([C, V, s[:, None]], axis=1).ravel()

    def unpack(self, theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """(C, V, ρ, σ(s), ‖v‖) from θ."""
        T = theta.reshape(self.K, 2 * self.d + 1)
        C = T[:, : self.d]
        V = T[:, self.d : 2 * self.d]
        sig = _sigmoid(T[:, -1])
        nv = np.sqrt(np.einsum("ij,ij->i", V, V))
        nv = np.maximum(nv, 1e-300)
        R = self.mu * _B * sig / nv
        return C, V, R, sig, nv

    def chain(self, theta: FloatArray) -> TranslationChain:
        C, V, R, _, _ = self.unpack(theta)
        return chain_from_arrays(C, V, R, self.d)

    # -- objective -----------------------------------------------------------
    def cosines(self, theta: FloatArray) -> FloatArray:
        """cos∠(f(x_i), ẋ_i), shape (N,)."""
        C, V, R, _, _ = self.unpack(theta)
        Y0 = np.asarray(chain_from_arrays(C, V, R, self.d).inverse_batch(self.Z))
        W = -Y0
        Y = Y0
        for j in range(self.K):
            q = Y - C[j]
            k = np.exp(-(R[j] ** 2) * np.einsum("ij,ij->i", q, q))
            s = np.einsum("ij,ij->i", q, W)
            W = W - (2.0 * R[j] ** 2 * k * s)[:, None] * V[j]
            Y = Y + k[:, None] * V[j]
        U = W * self.inv_scale
        nu = np.linalg.norm(U, axis=1)
        return np.einsum("ij,ij->i", U, self.E) / np.maximum(nu, 1e-300)

    def value_and_grad(self, theta: FloatArray) -> tuple[float, FloatArray]:
        """J(θ) and ∂J/∂θ (same layout as θ)."""
        self.n_evals += 1
        K, d = self.K, self.d
        C, V, R, sig, nv = self.unpack(theta)
        N = self.Z.shape[0]
        Y0 = np.asarray(chain_from_arrays(C, V, R, d).inverse_batch(self.Z))
        # forward walk, storing what the reverse pass needs
        Ys = np.empty((K + 1, N, d))
        Ws = np.empty((K + 1, N, d))
        ks = np.empty((K, N))
        Ys[0] = Y0
        Ws[0] = -Y0
        for j in range(K):
            q = Ys[j] - C[j]
            k = np.exp(-(R[j] ** 2) * np.einsum("ij,ij->i", q, q))
            s = np.einsum("ij,ij->i", q, Ws[j])
            ks[j] = k
            Ws[j + 1] = Ws[j] - (2.0 * R[j] ** 2 * k * s)[:, None] * V[j]
            Ys[j + 1] = Ys[j] + k[:, None] * V[j]
        U = Ws[K] * self.inv_scale
        nu = np.maximum(np.linalg.norm(U, axis=1), 1e-300)
        Uh = U / nu[:, None]
        cos = np.einsum("ij,ij->i", Uh, self.E)
        value = -float(cos.mean())
        # reverse pass 1: through the w recursion (y_{j-1} held fixed)
        Wb = (-(self.E - cos[:, None] * Uh) / (nu[:, None] * N)) * self.inv_scale
        gC = np.zeros((K, d))
        gV = np.zeros((K, d))
        gR = np.zeros(K)
        Ye = np.empty((K + 1, N, d))  # explicit adjoints of y_j (from the w recursion)
        Ye[K] = 0.0
        for j in range(K - 1, -1, -1):
            rho2 = R[j] ** 2
            q = Ys[j] - C[j]
            a = np.einsum("ij,ij->i", q, q)
            k = ks[j]
            alpha = 2.0 * rho2 * k
            w = Ws[j]
            s = np.einsum("ij,ij->i", q, w)
            g = Wb @ V[j]
            # ȳ^e_{j} (adjoint of y_{j}, the input of translation j+1)
            ye = -(g * (-2.0 * rho2 * alpha * s))[:, None] * q - (g * alpha)[:, None] * w
            Ye[j] = ye
            gV[j] -= (alpha * s) @ Wb
            gC[j] -= ye.sum(axis=0)
            gR[j] -= float(np.sum(g * s * 4.0 * R[j] * k * (1.0 - rho2 * a)))
            Wb = Wb - (alpha * g)[:, None] * q
        # w_0 = −y_0
        Yb = Ye[0] - Wb
        # reverse pass 2: through the implicit inverse steps y_{j} = ψ_{j+1}^{-1}(y_{j+1})
        for j in range(K):
            rho2 = R[j] ** 2
            q = Ys[j] - C[j]
            a = np.einsum("ij,ij->i", q, q)
            k = ks[j]
            alpha = 2.0 * rho2 * k
            vq = q @ V[j]
            # λ = J⁻ᵀ ȳ,  Jᵀ = I − α q vᵀ
            vy = Yb @ V[j]
            lam = Yb + (alpha * vy / (1.0 - alpha * vq))[:, None] * q
            vl = lam @ V[j]
            gV[j] -= k @ lam
            gC[j] -= (alpha * vl) @ q
            gR[j] -= float(np.sum(vl * (-2.0 * R[j] * a * k)))
            if j + 1 < K:
                Yb = Ye[j + 1] + lam
        # penalty λ‖Φ(0)‖²
        if self.penalty > 0:
            o = np.zeros((K + 1, d))
            ko = np.empty(K)
            for j in range(K):
                q = o[j] - C[j]
                ko[j] = np.exp(-(R[j] ** 2) * (q @ q))
                o[j + 1] = o[j] + ko[j] * V[j]
            value += self.penalty * float(o[K] @ o[K])
            ob = 2.0 * self.penalty * o[K]
            for j in range(K - 1, -1, -1):
                q = o[j] - C[j]
                a = float(q @ q)
                alpha = 2.0 * R[j] ** 2 * ko[j]
                vo = float(V[j] @ ob)
                gV[j] += ko[j] * ob
                gC[j] += alpha * vo * q
                gR[j] += vo * (-2.0 * R[j] * a * ko[j])
                ob = ob - alpha * vo * q
        # chain rule through ρ = μBσ(s)/‖v‖
        gs = gR * R * (1.0 - sig)
        gV += (-(gR * R) / (nv * nv))[:, None] * V
        grad = np.concatenate([gC, gV, gs[:, None]], axis=1).ravel()
        return value, grad


# --------------------------------------------------------------------------
# curve checks
# --------------------------------------------------------------------------
def curve_problems(curve: FloatArray, reversal_cos: float = -0.5, gap: float = 0.5) -> list[str]:
    r"""Reasons why a curve cannot be the image of a straight line under a
    diffeomorphism Φ with Φ(0) = 0 (or only badly).

    * *doubling back*: two consecutive steps of the curve (resampled to equal
      arc-length steps h) whose directions make a cosine below
      ``reversal_cos``;
    * *self-intersection*: two points whose index differs by more than 3 but
      which are closer than ``gap``·h (in 2-D, also any pair of non-adjacent
      segments that cross).  The end point (the goal) is part of the curve, so
      a curve that passes through the goal before its end is reported too.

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
    D = np.diff(P, axis=0)
    L = np.linalg.norm(D, axis=1)
    h = float(np.median(L)) if L.size else 0.0
    if h <= 0:
        return ["the curve does not move"]
    keep = L > 1e-9 * h
    U = D[keep] / L[keep, None]
    if U.shape[0] >= 2:
        cs = np.einsum("ij,ij->i", U[:-1], U[1:])
        bad = np.flatnonzero(cs < reversal_cos)
        if bad.size:
            ang = float(np.degrees(np.arccos(np.clip(cs[bad].min(), -1, 1))))
            out.append(f"it doubles back (a turn of {ang:.0f} degrees near point {int(bad[0]) + 1} of {n})")
    # near self-intersection (pairwise distances, block-wise to bound memory)
    sep = 4
    found = None
    step = 512
    for i0 in range(0, n, step):
        blk = P[i0 : i0 + step]
        d2 = np.sum((blk[:, None, :] - P[None, :, :]) ** 2, axis=2)
        ii = np.arange(i0, i0 + blk.shape[0])[:, None]
        jj = np.arange(n)[None, :]
        d2[np.abs(ii - jj) < sep] = np.inf
        hit = np.argwhere(d2 < (gap * h) ** 2)
        if hit.size:
            found = (int(hit[0, 0]) + i0, int(hit[0, 1]))
            break
    if found is None and d == 2 and n >= 4:
        found = _segment_crossing_2d(P)
    if found is not None:
        out.append(f"it self-intersects (points {found[0]} and {found[1]} of {n} meet)")
    return out


def _segment_crossing_2d(P: FloatArray) -> tuple[int, int] | None:
    """First pair (i, j), j > i + 1, of properly crossing segments [P_i, P_i+1], [P_j, P_j+1] (2-D),
    all pairs at once (orientation tests)."""
    A, B = P[:-1], P[1:]
    m = A.shape[0]

    def orient(o: FloatArray, p: FloatArray, r: FloatArray) -> FloatArray:
        return (p[..., 0] - o[..., 0]) * (r[..., 1] - o[..., 1]) - (p[..., 1] - o[..., 1]) * (r[..., 0] - o[..., 0])

    a, b = A[:, None, :], B[:, None, :]
    c, e = A[None, :, :], B[None, :, :]
    hit = (orient(c, e, a) * orient(c, e, b) < 0) & (orient(a, b, c) * orient(a, b, e) < 0)
    hit &= np.triu(np.ones((m, m), dtype=bool), k=2)
    idx = np.argwhere(hit)
    if idx.size == 0:
        return None
    return int(idx[0, 0]), int(idx[0, 1])


def as_pair(value: Any) -> tuple[float, float]:
    """A float or a 2-sequence as a (first, last) pair."""
    if np.ndim(value) == 0:
        return float(value), float(value)
    a = np.asarray(value, dtype=np.float64).ravel()
    return float(a[0]), float(a[1])
