r"""Fast diffeomorphic matching (FDM): the greedy chain of local translations and Φ(0) = 0.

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

The refinement (Remark 3.51) is in :mod:`.objective` and :mod:`.refine`, the curve checks in
:mod:`.curves`.  All loops run over the translations of a chain; each step is vectorised over
the points of the curve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from dsmotion import _core, _progress
from dsmotion.core import INVERTIBILITY_BOUND, TranslationChain

from .conditioning import OriginBound, goal_condition

if TYPE_CHECKING:
    from dsmotion.typing import FloatArray

__all__ = [
    "MatchResult",
    "apply_translation",
    "best_rho",
    "chain_from_arrays",
    "greedy_match",
    "schedule",
    "zero_correction",
]

_B = INVERTIBILITY_BOUND

#: Run :func:`greedy_match` in the core (``_core.chain_greedy_match``) unless its ``core`` says
#: otherwise; False: in NumPy.
USE_CORE = True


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
    if weights is not None:
        a2 = a2 * weights
    rho, gain, _ = _search_rho(a2, float(v @ v), -dsq, rho_max, rho_min, n_grid, n_refine, weights)
    return rho, gain


def _search_rho(
    a2: FloatArray,
    c: float,
    ndsq: FloatArray,
    rho_max: float,
    rho_min: float,
    n_grid: int,
    n_refine: int,
    weights: FloatArray | None = None,
) -> tuple[float, float, FloatArray]:
    """The two passes of :func:`best_rho` given ``a2`` = 2 w_i (R_i·v), ``c`` = ‖v‖² and
    ``ndsq`` = −D_i: ρ, its gain and the kernel k_i(ρ) = exp(−ρ² D_i) (the row of the pass that
    chose it: the same values :func:`_greedy_step` would compute, ρ²·(−D_i) = −(ρ² D_i) exactly)."""
    lo = min(rho_min, 0.5 * rho_max)

    def gains(rhos: FloatArray) -> tuple[FloatArray, FloatArray]:
        K = np.exp((rhos * rhos)[:, None] * ndsq)
        if weights is None:
            return K, K @ a2 + c * np.einsum("gi,gi->g", K, K)
        return K, K @ a2 + c * ((K * K) @ weights)

    grid = _log_grid(lo, rho_max, n_grid)
    K, g = gains(grid)
    i = int(np.argmin(g))
    if n_refine > 0:
        fine = _log_grid(grid[max(i - 1, 0)], grid[min(i + 1, n_grid - 1)], n_refine)
        Kf, gf = gains(fine)
        j = int(np.argmin(gf))
        if gf[j] < g[i]:
            return float(fine[j]), float(gf[j]), Kf[j]
    return float(grid[i]), float(g[i]), K[i]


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
    core: bool | None = None,
    cond_bound: float = np.inf,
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
    target, source : ndarray, shape (n, d)
        The curve to reach (X) and the one to deform (source point i goes to target point i).
    n_iter : int
        Largest number of translations K.
    beta, safety : (float, float)
    tol : float
        Early-stop threshold on the largest point error.
    rho_min, n_grid, n_refine, rho_cap
        Of :func:`best_rho`; ``rho_cap`` bounds every ρ.
    cond_bound : float
        Bound on the condition number of J_Φ(0) (:class:`.conditioning.OriginBound`: a
        translation that would exceed it has its vector halved; the matching stops when ten
        halvings do not suffice); inf: none.  The core has no bound: when its chain exceeds it,
        the matching is run again in NumPy with the bound (so a chain within it is the core's).
    core : bool, optional
        Run the iterations in the core (``_core.chain_greedy_match``,
        ``rust/core/src/train_greedy.rs``) or in NumPy (one vectorised step per translation, the
        code the kernel replaced and its reference); default :data:`USE_CORE`.  Both take the same
        steps in the same order; their sums and exponentials round differently, so the chains
        agree to rounding (``tests/test_diffeo_greedy.py``).

    Returns
    -------
    MatchResult
    """
    X = np.ascontiguousarray(target, dtype=np.float64)
    Z = np.array(source, dtype=np.float64, order="C")
    betas, mus = schedule(beta, n_iter), schedule(safety, n_iter)
    with _progress.task("diffeomorphic matching", total=n_iter) as progress:
        if USE_CORE if core is None else core:
            C, V, R, curve, max_err, rms_err, stopped = _core.chain_greedy_match(
                X, Z, betas, mus, float(tol), float(rho_min), float(rho_cap), n_grid, n_refine
            )
            progress.advance(len(R))
            if not (cond_bound < np.inf and len(R)) or _within(C, V, R, X.shape[1], cond_bound):
                return MatchResult(C, V, R, curve, max_err, rms_err, bool(stopped), mus[: len(R)])
        search = (float(rho_cap), float(rho_min), n_grid, n_refine)
        bound = OriginBound(X.shape[1], cond_bound) if cond_bound < np.inf else None
        return _greedy_numpy(X, Z, betas, mus, float(tol), search, progress, bound)


def _within(C: FloatArray, V: FloatArray, R: FloatArray, d: int, cond_bound: float) -> bool:
    """Whether the chain (C, V, R) has cond J_Φ(0) within ``cond_bound`` (the core's Jacobian)."""
    return goal_condition(chain_from_arrays(C, V, R, d))[0] <= cond_bound


def _greedy_numpy(
    X: FloatArray,
    Z: FloatArray,
    betas: FloatArray,
    mus: FloatArray,
    tol: float,
    search: tuple[float, float, int, int],
    progress: _progress.Task,
    bound: OriginBound | None = None,
) -> MatchResult:
    """The iterations of :func:`greedy_match` in NumPy; ``Z`` (a copy of the source) is moved in
    place, ``search`` is (ρ cap, ρ_min, n_grid, n_refine), ``bound`` the one on cond J_Φ(0)."""
    rho_cap, rho_min, n_grid, n_refine = search
    d = X.shape[1]
    n_iter = len(betas)
    rows: list[tuple[FloatArray, FloatArray, float, float]] = []  # p, v, ρ, μ of each translation
    max_err, rms_err = [], []  # largest / RMS error before each iteration, and at the end
    R = Z - X
    e2 = np.einsum("ij,ij->i", R, R)
    stopped = False
    for j in range(n_iter):
        m = int(np.argmax(e2))
        max_err.append(float(np.sqrt(e2[m])))
        rms_err.append(float(np.sqrt(e2.mean())))
        if max_err[-1] <= tol:
            stopped = True
            break
        p, v, rho, k = _greedy_step(Z, R, m, betas[j], mus[j], rho_cap, rho_min, n_grid, n_refine)
        if bound is not None and (v := bound.limit(p, v, rho)) is None:
            break
        Z += k[:, None] * v
        R += k[:, None] * v
        e2 = np.einsum("ij,ij->i", R, R)
        rows.append((p, v, rho, float(mus[j])))
        progress.advance()
    max_err.append(float(np.sqrt(e2.max())))
    rms_err.append(float(np.sqrt(e2.mean())))
    return MatchResult(
        centers=np.array([r[0] for r in rows]).reshape(-1, d),
        vectors=np.array([r[1] for r in rows]).reshape(-1, d),
        rhos=np.array([r[2] for r in rows], dtype=np.float64),
        curve=Z,
        max_errors=np.array(max_err),
        rms_errors=np.array(rms_err),
        stopped_early=stopped,
        safeties=np.array([r[3] for r in rows], dtype=np.float64),
    )


def _greedy_step(
    Z: FloatArray,
    R: FloatArray,
    m: int,
    beta: float,
    mu: float,
    rho_cap: float,
    rho_min: float,
    n_grid: int,
    n_refine: int,
) -> tuple[FloatArray, FloatArray, float, FloatArray]:
    """One translation of :func:`greedy_match` at point ``m``: p, v, ρ and the kernel at Z."""
    p = Z[m].copy()
    v = -beta * R[m]
    nv = float(np.sqrt(v @ v))
    rho_max = min(mu * _B / nv, rho_cap)
    q = Z - p
    dsq = np.einsum("ij,ij->i", q, q)
    rho, _, k = _search_rho(2.0 * (R @ v), float(v @ v), -dsq, rho_max, rho_min, n_grid, n_refine)
    return p, v, rho, k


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
