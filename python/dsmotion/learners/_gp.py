"""Gaussian-process training helpers for LMDS (private).

Zero-mean GP regression with one squared-exponential kernel shared by ``m`` outputs (Rasmussen &
Williams, *Gaussian Processes for Machine Learning*, MIT Press 2006, Ch. 2 and 5):

    k(x, x') = σ_f² exp(−½ Σ_i ((x_i − x'_i)/ℓ_i)²),     K_y = K + σ_n² I.

The outputs are independent given the kernel, so the log marginal likelihood of ``Y`` (N, m) is the
sum of ``m`` single-output terms (R&W Eq. 2.30) and its gradient with respect to a kernel
hyperparameter θ_j is (R&W Eq. 5.9, summed over the outputs)

    log p(Y | X, θ)   = −½ tr(Yᵀ K_y⁻¹ Y) − (m/2) log det K_y − (N m/2) log 2π
    ∂ log p / ∂θ_j    = ½ tr((A Aᵀ − m K_y⁻¹) ∂K_y/∂θ_j),     A = K_y⁻¹ Y.

Hyperparameters are optimised in log space, ``θ = (log ℓ_1..log ℓ_d, log σ_f², log σ_n²)``:

    ∂K_y/∂log ℓ_i   = K ⊙ D_i,  (D_i)_ab = (x_ai − x_bi)² / ℓ_i²
    ∂K_y/∂log σ_f²  = K
    ∂K_y/∂log σ_n²  = σ_n² I

:class:`SequentialGP` keeps the posterior mean at a fixed set of candidate points current while
training points are added one at a time (the rank-one Cholesky extension; R&W Sec. 2.2 and
Csató & Opper, "Sparse on-line Gaussian processes", *Neural Computation* 14(3), 2002), which is what
the error-driven sparse data selection of LMDS (Kronander, Khansari & Billard, IROS 2015) needs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import LinAlgError, cho_solve, cholesky, solve_triangular
from scipy.linalg.lapack import dpotri
from scipy.optimize import minimize

from dsmotion.errors import ConvergenceError, InvalidParameterError

__all__ = [
    "Hyperparameters",
    "SequentialGP",
    "fit_hyperparameters",
    "log_marginal_likelihood",
    "se_kernel",
]


@dataclass(frozen=True)
class Hyperparameters:
    """Hyperparameters of the shared squared-exponential kernel.

    Attributes
    ----------
    length_scales : ndarray, shape (d,)
    signal_variance : float
        σ_f².
    noise_variance : float
        σ_n².
    """

    length_scales: np.ndarray
    signal_variance: float
    noise_variance: float

    def to_theta(self) -> np.ndarray:
        """``(log ℓ, log σ_f², log σ_n²)``, shape (d + 2,)."""
        return np.concatenate(
            [
                np.log(self.length_scales),
                [math.log(self.signal_variance), math.log(self.noise_variance)],
            ]
        )

    @classmethod
    def from_theta(cls, theta: np.ndarray) -> Hyperparameters:
        theta = np.asarray(theta, dtype=np.float64)
        return cls(np.exp(theta[:-2]), float(np.exp(theta[-2])), float(np.exp(theta[-1])))

    def as_dict(self) -> dict:
        return {
            "length_scales": [float(v) for v in self.length_scales],
            "signal_variance": float(self.signal_variance),
            "noise_variance": float(self.noise_variance),
        }


def se_kernel(
    A: np.ndarray, B: np.ndarray, length_scales: np.ndarray, signal_variance: float
) -> np.ndarray:
    """``k(a, b)`` for every pair of rows, (p, d) × (q, d) → (p, q)."""
    As = A / length_scales
    Bs = B / length_scales
    d2 = np.sum(As * As, axis=1)[:, None] + np.sum(Bs * Bs, axis=1)[None, :] - 2.0 * (As @ Bs.T)
    np.maximum(d2, 0.0, out=d2)
    return signal_variance * np.exp(-0.5 * d2)


def _pairwise_sq_diff(X: np.ndarray) -> np.ndarray:
    """``(x_ai − x_bi)²`` for every coordinate and pair, (N, d) → (d, N, N)."""
    return np.stack([(X[:, i, None] - X[None, :, i]) ** 2 for i in range(X.shape[1])])


def _lml(theta: np.ndarray, sq: np.ndarray, Y: np.ndarray, with_gradient: bool):
    """Log marginal likelihood (and gradient) from precomputed squared differences ``sq`` (d, N, N)."""
    d, N, _ = sq.shape
    m = Y.shape[1]
    inv_l2 = np.exp(-2.0 * theta[:d])
    sf2 = math.exp(theta[d])
    sn2 = math.exp(theta[d + 1])
    S = sq[0] * inv_l2[0]  # Σ_i (x_ai − x_bi)² / ℓ_i²
    for i in range(1, d):
        S += sq[i] * inv_l2[i]
    K = np.exp(-0.5 * S)
    K *= sf2
    Ky = K.copy()
    Ky[np.diag_indices(N)] += sn2
    try:
        L = cholesky(Ky, lower=True, check_finite=False)
    except LinAlgError:
        return (-np.inf, np.zeros(d + 2)) if with_gradient else -np.inf
    A = cho_solve((L, True), Y, check_finite=False)  # (N, m)
    logdet = 2.0 * float(np.sum(np.log(np.diag(L))))
    lml = -0.5 * float(np.sum(Y * A)) - 0.5 * m * logdet - 0.5 * N * m * math.log(2.0 * math.pi)
    if not with_gradient:
        return lml
    Kinv, info = dpotri(L, lower=1)  # K_y⁻¹ from its Cholesky factor (lower triangle filled)
    if info != 0:
        return -np.inf, np.zeros(d + 2)
    Kinv = np.tril(Kinv) + np.tril(Kinv, -1).T
    W = A @ A.T - m * Kinv  # symmetric (N, N)
    WK = W * K
    grad = np.empty(d + 2)
    for i in range(d):  # ½ Σ_ab W_ab K_ab (x_ai − x_bi)²/ℓ_i²
        grad[i] = 0.5 * inv_l2[i] * float(np.vdot(WK, sq[i]))
    grad[d] = 0.5 * float(np.sum(WK))
    grad[d + 1] = 0.5 * sn2 * float(np.trace(W))
    return lml, grad


def log_marginal_likelihood(theta, X, Y, with_gradient: bool = True):
    """Log marginal likelihood of a zero-mean GP with a shared SE kernel, and its gradient.

    Parameters
    ----------
    theta : array_like, shape (d + 2,)
        ``(log ℓ_1, …, log ℓ_d, log σ_f², log σ_n²)``.
    X : ndarray, shape (N, d)
    Y : ndarray, shape (N, m)
        One column per output; all share the kernel (R&W Eq. 2.30 summed over the columns).
    with_gradient : bool

    Returns
    -------
    float, or (float, ndarray of shape (d + 2,))
        ``log p(Y | X, θ)`` and ``∂ log p / ∂θ`` (R&W Eq. 5.9 summed over the outputs). ``-inf``
        (and a zero gradient) when ``K_y`` is numerically not positive definite.
    """
    theta = np.asarray(theta, dtype=np.float64)
    X = np.asarray(X, dtype=np.float64)
    Y = np.asarray(Y, dtype=np.float64)
    if Y.ndim == 1:
        Y = Y[:, None]
    return _lml(theta, _pairwise_sq_diff(X), Y, with_gradient)


def fit_hyperparameters(
    X: np.ndarray,
    Y: np.ndarray,
    initial: Hyperparameters,
    bounds: list[tuple[float, float]],
    free: np.ndarray | None = None,
    max_iter: int = 100,
    noise_ratio_bounds: tuple[float, float] | None = None,
) -> tuple[Hyperparameters, dict]:
    """Maximise the log marginal likelihood over the free log-hyperparameters (L-BFGS-B).

    Parameters
    ----------
    X : ndarray, shape (N, d)
    Y : ndarray, shape (N, m)
    initial : Hyperparameters
        Start (and the value of every parameter that is not free).
    bounds : list of (low, high), length d + 2
        Bounds in log space, in the order of :meth:`Hyperparameters.to_theta`.
    free : ndarray of bool, shape (d + 2,), optional
        Which entries of θ are optimised (default: all).
    max_iter : int
    noise_ratio_bounds : (low, high), optional
        When given and both variances are free, the optimiser works on
        ``(log ℓ, log σ_f², log ρ)`` with ``ρ = σ_n²/σ_f²`` bounded by these (log-space) values
        instead of the bound on ``log σ_n²``; the posterior mean depends on ``ℓ`` and ``ρ`` only, so
        this bounds how strongly the GP may smooth. Chain rule:
        ``∂/∂log σ_f²|_ρ = ∂/∂log σ_f² + ∂/∂log σ_n²``, ``∂/∂log ρ = ∂/∂log σ_n²``.

    Returns
    -------
    (Hyperparameters, dict)
        The optimum and a JSON-able record (``lml``, ``lml_initial``, ``n_iterations``,
        ``n_evaluations``, ``success``, ``message``).
    """
    X = np.asarray(X, dtype=np.float64)
    Y = np.asarray(Y, dtype=np.float64)
    if Y.ndim == 1:
        Y = Y[:, None]
    theta0 = initial.to_theta()
    free = np.ones(theta0.size, dtype=bool) if free is None else np.asarray(free, dtype=bool)
    space = _Space.of(theta0, free, bounds, noise_ratio_bounds)
    sq = _pairwise_sq_diff(X)
    lml0 = _lml(space.theta_of(space.z0), sq, Y, False)
    if not np.any(free):
        return initial, _record(lml0, lml0, 0, 1, True, "all hyperparameters fixed")
    res = minimize(
        space.objective(sq, Y),
        space.z0[free],
        jac=True,
        method="L-BFGS-B",
        bounds=list(zip(space.lo[free], space.hi[free])),
        options={"maxiter": int(max_iter)},
    )
    z = space.z0.copy()
    z[free] = res.x
    lml = -float(res.fun)
    if not np.isfinite(lml) or abs(lml) >= 1e299:
        if not np.isfinite(lml0):
            raise ConvergenceError("GP hyperparameter fit: the marginal likelihood is not finite")
        z, lml = space.z0, float(lml0)
    if lml < lml0:  # L-BFGS-B does not return worse than its start; be explicit anyway
        z, lml = space.z0, float(lml0)
    info = _record(lml, lml0, res.nit, res.nfev, res.success, res.message)
    return _with_fixed(initial, free, np.where(free, space.theta_of(z), theta0)), info


def _record(lml, lml0, nit, nfev, success, message) -> dict:
    """The JSON-able record of :func:`fit_hyperparameters`."""
    return {
        "lml": float(lml),
        "lml_initial": float(lml0),
        "n_iterations": int(nit),
        "n_evaluations": int(nfev),
        "success": bool(success),
        "message": str(message),
    }


def _with_fixed(initial: Hyperparameters, free: np.ndarray, theta: np.ndarray) -> Hyperparameters:
    """The hyperparameters of ``theta``, with the fixed entries keeping their exact given values
    (no exp(log(·)) rounding)."""
    fitted = Hyperparameters.from_theta(theta)
    ell = np.where(free[:-2], fitted.length_scales, initial.length_scales)
    sf2 = fitted.signal_variance if free[-2] else initial.signal_variance
    sn2 = fitted.noise_variance if free[-1] else initial.noise_variance
    return Hyperparameters(ell, float(sf2), float(sn2))


@dataclass
class _Space:
    """The optimiser's coordinates ``z``: θ, or (with ``ratio``) θ with its last entry replaced
    by log ρ = log σ_n² − log σ_f², and their bounds ``lo``/``hi``."""

    z0: np.ndarray
    free: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    ratio: bool

    @classmethod
    def of(cls, theta0, free, bounds, noise_ratio_bounds) -> _Space:
        lo = np.array([b[0] for b in bounds], dtype=np.float64)
        hi = np.array([b[1] for b in bounds], dtype=np.float64)
        ratio = noise_ratio_bounds is not None and bool(free[-1]) and bool(free[-2])
        z0 = theta0.copy()
        if ratio:
            z0[-1] = theta0[-1] - theta0[-2]
            lo[-1], hi[-1] = noise_ratio_bounds
        z0 = np.where(free, np.clip(z0, lo, hi), z0)
        return cls(z0, free, lo, hi, ratio)

    def theta_of(self, z: np.ndarray) -> np.ndarray:
        th = z.copy()
        if self.ratio:
            th[-1] = z[-1] + z[-2]
        return th

    def objective(self, sq: np.ndarray, Y: np.ndarray):
        """``z_free -> (−log p, −∂ log p/∂z_free)`` for L-BFGS-B."""
        z0, free = self.z0, self.free

        def objective(zf):
            z = z0.copy()
            z[free] = zf
            val, g = _lml(self.theta_of(z), sq, Y, True)
            if not np.isfinite(val):
                return 1e300, np.zeros(zf.size)
            if self.ratio:
                g = g.copy()
                g[-2] += g[-1]
            return -val, -g[free]

        return objective


class SequentialGP:
    """A GP posterior mean kept current at fixed candidate points while training points are added.

    With active inputs ``X_A`` (n, d), ``K_y = L Lᵀ``, ``V = L⁻¹ K(X_A, C)`` (n, P) for the candidate
    points ``C`` (P, d) and ``β = L⁻¹ Y_A`` (n, m), the posterior mean at the candidates is
    ``Vᵀ β`` (R&W Eq. 2.25). Adding the candidate ``c_j`` with target ``y_j`` appends the row
    ``(v_jᵀ, l)`` to ``L`` with ``v_j = V[:, j]``, ``l² = σ_f² + σ_n² − ‖v_j‖²``, the entry
    ``(y_j − μ(c_j))/l`` to ``β`` and the row ``(k(c_j, C) − v_jᵀ V)/l`` to ``V``; each addition
    costs O(n P). The latent posterior variance at the candidates, ``σ_f² − ‖V[:, j]‖²``, is kept
    too (``var``): adding ``c_j`` moves the mean there by the fraction ``var_j/(var_j + σ_n²)`` of
    its residual (the *gain* of the addition).

    Parameters
    ----------
    candidates : ndarray, shape (P, d)
    hyper : Hyperparameters
    capacity : int
        Largest number of active points.
    m : int
        Number of outputs.
    """

    def __init__(
        self, candidates: np.ndarray, hyper: Hyperparameters, capacity: int, m: int
    ) -> None:
        self.C = np.ascontiguousarray(candidates, dtype=np.float64)
        self.h = hyper
        P, d = self.C.shape
        self.capacity = int(capacity)
        self.m = int(m)
        self.X = np.empty((self.capacity, d))
        self.Y = np.empty((self.capacity, self.m))
        self.L = np.zeros((self.capacity, self.capacity))
        self.V = np.empty((self.capacity, P))
        self.beta = np.empty((self.capacity, self.m))
        self.mean = np.zeros((P, self.m))
        self.var = np.full(P, hyper.signal_variance)  # latent posterior variance σ_f² − ‖V[:, j]‖²
        self.n = 0

    def start_with(self, X: np.ndarray, Y: np.ndarray) -> None:
        """Initialise the active set with ``X`` (n, d), ``Y`` (n, m) in one factorisation."""
        n = X.shape[0]
        if n > self.capacity:
            raise InvalidParameterError(
                f"max_points: {n} existing points exceed the cap {self.capacity}"
            )
        if n == 0:
            return
        h = self.h
        Ky = se_kernel(X, X, h.length_scales, h.signal_variance) + h.noise_variance * np.eye(n)
        try:
            L = cholesky(Ky, lower=True)
        except LinAlgError:
            raise InvalidParameterError(
                "noise_variance: K + σ_n² I of the existing GP points is not positive definite"
            ) from None
        self.X[:n] = X
        self.Y[:n] = Y
        self.L[:n, :n] = L
        self.V[:n] = solve_triangular(
            L, se_kernel(X, self.C, h.length_scales, h.signal_variance), lower=True
        )
        self.beta[:n] = solve_triangular(L, Y, lower=True)
        self.mean = self.V[:n].T @ self.beta[:n]
        self.var = h.signal_variance - np.sum(self.V[:n] ** 2, axis=0)
        self.n = n

    @property
    def full(self) -> bool:
        return self.n >= self.capacity

    def add(self, j: int, y: np.ndarray) -> bool:
        """Add candidate ``j`` with target ``y`` (m,). Returns False (and adds nothing) if the new
        pivot is not positive (the point duplicates the active set at zero noise)."""
        n = self.n
        h = self.h
        v = self.V[:n, j]
        l2 = h.signal_variance + h.noise_variance - float(v @ v)
        if not l2 > 1e-12 * (h.signal_variance + h.noise_variance):
            return False
        l = math.sqrt(l2)
        c = self.C[j]
        krow = h.signal_variance * np.exp(
            -0.5 * np.sum(((self.C - c) / h.length_scales) ** 2, axis=1)
        )
        new_v = (krow - v @ self.V[:n]) / l
        b = (np.asarray(y, dtype=np.float64) - self.mean[j]) / l
        self.L[n, :n] = v
        self.L[n, n] = l
        self.V[n] = new_v
        self.beta[n] = b
        self.X[n] = c
        self.Y[n] = y
        self.mean += np.outer(new_v, b)
        self.var -= new_v * new_v
        self.n = n + 1
        return True

    def active(self) -> tuple[np.ndarray, np.ndarray]:
        """The active inputs (n, d) and outputs (n, m) (copies)."""
        return self.X[: self.n].copy(), self.Y[: self.n].copy()
