r"""SEDS: Stable Estimator of Dynamical Systems (Khansari-Zadeh & Billard 2011; Ahonen 2018, Sec. 3.1).

The model is the Gaussian-mixture regression

.. math:: \dot x = f(x) = \sum_{k=1}^K h_k(x)\,A_k\,(x - x^*),\qquad
          h_k(x) = \frac{\pi_k\,\mathcal N(x;\mu_k,\Sigma_k)}{\sum_i \pi_i\,\mathcal N(x;\mu_i,\Sigma_i)}

(thesis Eq. 3.5–3.6, Def. 3.10), globally asymptotically stable when every
A_k + A_kᵀ is negative definite (Theorem 3.7, V(x) = ½‖x − x*‖²).  Training
solves the constrained problem of Def. 3.15 (objective 3.16, constraints 3.18)
— or, with ``objective="mse"``, the mean-squared-error problem of the SEDS
paper (T-RO 2011, Eq. 16–17) — by an *unconstrained* parametrisation in which
every constraint holds by construction (``docs/seds.md`` explains and
measures the choice), so L-BFGS with analytic gradients can be used.

Parametrisation (per component k, goal-centred and normalised coordinates;
all blocks are free real numbers):

============  ==========================  =========================================================
block         size                        meaning
============  ==========================  =========================================================
α_k           1                           π = softmax(α)                      (Σπ = 1, π_k ∈ (0, 1])
μ_k           d                           mean of x
L_k           d(d+1)/2 (lower triangle)   Σ_k = L_k L_kᵀ + ε_Σ I              (SPD)
B_k           d(d+1)/2 (lower triangle)   A_k = −(B_k B_kᵀ + ε_A I) + (C_k − C_kᵀ)  (A_k + A_kᵀ ≼ −2ε_A I)
C_k           d(d−1)/2 (strictly lower)
M_k           d(d+1)/2 (lower triangle)   S_k = M_k M_kᵀ + ε_S I              (SPD, likelihood only)
============  ==========================  =========================================================

That is K(1 + 2d + 2d²) numbers, the thesis's count (3.19).  The joint
Gaussian of component k over [x; ẋ] is the one of (3.2)–(3.4) with
Σ_ẋx = A_k Σ_k, Σ_ẋẋ = A_k Σ_k A_kᵀ + S_k and μ_ẋ = A_k μ_k (3.3); its
density factorises as N(x; μ_k, Σ_k)·N(ẋ; A_k x, S_k), which is how it is
evaluated.  Every SPD joint covariance with that μ_ẋ is of this form
(S_k is its Schur complement), so the parametrisation covers the whole
feasible set of (3.18) up to the ε margins.

Data are shifted so that the goal is 0 and scaled by two scalars, s_x (the
standard deviation of the positions) and s_v (the root mean square of the
velocities): x' = x/s_x, ẋ' = ẋ/s_v.  Back in data units
A = (s_v/s_x) A', μ = s_x μ' + x*, Σ = s_x² Σ'.  A common positive factor
leaves A + Aᵀ ≺ 0 intact, which a per-dimension scaling would not.

References
----------
* S. M. Khansari-Zadeh, A. Billard, "Learning stable nonlinear dynamical
  systems with Gaussian mixture models", *IEEE T-RO* 27(5):943–957, 2011
  (Eq. 16–17 the MSE objective; Eq. 23 the error ē).
* J. Ahonen, *Learning dynamical systems from demonstrations*, MSc thesis,
  2018, Sec. 3.1 (Def. 3.10, 3.15; Eq. 3.2–3.6, 3.16–3.19).
* D. C. Liu, J. Nocedal, "On the limited memory BFGS method for large scale
  optimization", *Math. Programming* 45, 1989.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import minimize

from dsmotion.core import SEDSModel
from dsmotion.data.demonstrations import Demonstrations, Trajectory
from dsmotion.errors import DemonstrationError, InvalidInputError, InvalidParameterError, NotFittedError
from dsmotion.models._gmm import fit_gmm

__all__ = ["SEDS", "SEDSResult", "SEDSObjective", "OBJECTIVES", "INITIALISATIONS"]

#: Accepted values of ``objective``.
OBJECTIVES = ("likelihood", "mse")
#: Accepted values of ``init``.
INITIALISATIONS = ("mixed", "em", "split")

_LOG_2PI = float(np.log(2.0 * np.pi))


# ---------------------------------------------------------------------------------------------
# the objective and its gradient
# ---------------------------------------------------------------------------------------------
class SEDSObjective:
    r"""SEDS objective J(θ) and its analytic gradient over the unconstrained parameters θ.

    Parameters
    ----------
    X, V : ndarray, shape (n, d)
        Positions (goal at 0) and velocities, in the normalised units.
    n_components : int
        K.
    objective : {"likelihood", "mse"}
        ``"likelihood"``: J = −(1/n) Σ_i log p(x_i, ẋ_i) (thesis Eq. 3.16).
        ``"mse"``: J = (1/n) Σ_i ‖f(x_i) − ẋ_i‖² (T-RO 2011, Eq. 16).
    eps_a, eps_sigma, eps_s : float
        The margins ε_A, ε_Σ, ε_S of the parametrisation (module docstring).

    Notes
    -----
    Layout of θ (component-major inside each block): α (K), μ (K·d), L (K·t), B (K·t),
    C (K·s) and, for the likelihood only, M (K·t), with t = d(d+1)/2, s = d(d−1)/2.
    The MSE objective does not depend on S_k, so M is not part of its θ.
    """

    def __init__(
        self,
        X: np.ndarray,
        V: np.ndarray,
        n_components: int,
        objective: str = "likelihood",
        eps_a: float = 1e-2,
        eps_sigma: float = 1e-4,
        eps_s: float = 1e-4,
    ) -> None:
        self.X = np.ascontiguousarray(X, dtype=np.float64)
        self.V = np.ascontiguousarray(V, dtype=np.float64)
        self.n, self.d = self.X.shape
        self.K = int(n_components)
        self.objective = objective
        self.eps_a, self.eps_sigma, self.eps_s = float(eps_a), float(eps_sigma), float(eps_s)
        d, K = self.d, self.K
        self._tril = np.tril_indices(d)
        self._stril = np.tril_indices(d, -1)
        t, s = len(self._tril[0]), len(self._stril[0])
        sizes = [("alpha", K), ("mu", K * d), ("L", K * t), ("B", K * t), ("C", K * s)]
        if objective == "likelihood":
            sizes.append(("M", K * t))
        self.slices: dict[str, slice] = {}
        o = 0
        for name, size in sizes:
            self.slices[name] = slice(o, o + size)
            o += size
        self.size = o
        self._eye = np.eye(d)

    # --- packing -----------------------------------------------------------------------------
    def _tri(self, theta: np.ndarray, name: str, strict: bool = False) -> np.ndarray:
        idx = self._stril if strict else self._tril
        out = np.zeros((self.K, self.d, self.d))
        out[:, idx[0], idx[1]] = theta[self.slices[name]].reshape(self.K, -1)
        return out

    def unpack(self, theta: np.ndarray) -> dict[str, np.ndarray]:
        """The raw blocks of θ as arrays: alpha (K,), mu (K,d), L, B, C, M (K,d,d) (M absent for MSE)."""
        out = {
            "alpha": theta[self.slices["alpha"]].copy(),
            "mu": theta[self.slices["mu"]].reshape(self.K, self.d).copy(),
            "L": self._tri(theta, "L"),
            "B": self._tri(theta, "B"),
            "C": self._tri(theta, "C", strict=True),
        }
        if "M" in self.slices:
            out["M"] = self._tri(theta, "M")
        return out

    def pack(self, blocks: dict[str, np.ndarray]) -> np.ndarray:
        """Inverse of :meth:`unpack` (triangles are read from the lower parts)."""
        theta = np.empty(self.size)
        theta[self.slices["alpha"]] = blocks["alpha"]
        theta[self.slices["mu"]] = np.asarray(blocks["mu"]).reshape(-1)
        for name in ("L", "B", "M"):
            if name in self.slices:
                theta[self.slices[name]] = blocks[name][:, self._tril[0], self._tril[1]].reshape(-1)
        theta[self.slices["C"]] = blocks["C"][:, self._stril[0], self._stril[1]].reshape(-1)
        return theta

    def parameters(self, theta: np.ndarray) -> dict[str, np.ndarray]:
        """Model parameters in normalised units: priors (K,), means (K,d), covariances (K,d,d),
        a (K,d,d) and, for the likelihood, s (K,d,d) the conditional covariances of ẋ."""
        b = self.unpack(theta)
        al = b["alpha"] - np.max(b["alpha"])
        pri = np.exp(al) / np.sum(np.exp(al))
        sig = b["L"] @ np.swapaxes(b["L"], 1, 2) + self.eps_sigma * self._eye
        A = -(b["B"] @ np.swapaxes(b["B"], 1, 2) + self.eps_a * self._eye) + (b["C"] - np.swapaxes(b["C"], 1, 2))
        out = {"priors": pri, "means": b["mu"], "covariances": sig, "a": A}
        if "M" in b:
            out["s"] = b["M"] @ np.swapaxes(b["M"], 1, 2) + self.eps_s * self._eye
        return out

    def blocks_from_parameters(
        self,
        priors: np.ndarray,
        means: np.ndarray,
        covariances: np.ndarray,
        a: np.ndarray,
        s: np.ndarray | None = None,
    ) -> np.ndarray:
        """θ for given model parameters (normalised units).

        The margins are taken off before factorising: L Lᵀ = Σ − ε_Σ I, B Bᵀ = −sym(A) − ε_A I,
        M Mᵀ = S − ε_S I, with eigenvalues clipped at a small positive floor, so parameters that
        violate a margin are moved just inside it (this is what projects an initial guess onto
        the feasible set).
        """
        d = self.d
        sym = 0.5 * (a + np.swapaxes(a, 1, 2))
        skew = 0.5 * (a - np.swapaxes(a, 1, 2))
        blocks = {
            "alpha": np.log(np.maximum(priors, 1e-12)),
            "mu": means,
            "L": _psd_factor(covariances - self.eps_sigma * np.eye(d), 1e-3 * self.eps_sigma),
            "B": _psd_factor(-sym - self.eps_a * np.eye(d), 1e-3 * self.eps_a),
            "C": np.tril(skew, -1),
        }
        if "M" in self.slices:
            if s is None:
                s = np.broadcast_to(np.eye(d), (self.K, d, d))
            blocks["M"] = _psd_factor(s - self.eps_s * np.eye(d), 1e-3 * self.eps_s)
        return self.pack(blocks)

    # --- the objective -------------------------------------------------------------------------
    def _marginal(self, b: dict[str, np.ndarray]):
        """log π_k + log N(x_n; μ_k, Σ_k) and what its backward pass needs."""
        d = self.d
        al = b["alpha"] - np.max(b["alpha"])
        log_pri = al - np.log(np.sum(np.exp(al)))
        L = b["L"]
        sig = L @ np.swapaxes(L, 1, 2) + self.eps_sigma * self._eye
        ch = np.linalg.cholesky(sig)
        ich = np.linalg.inv(ch)
        logdet = 2.0 * np.sum(np.log(np.diagonal(ch, axis1=1, axis2=2)), axis=1)
        E = self.X[None, :, :] - b["mu"][:, None, :]  # (K, n, d)
        Z = np.matmul(E, np.swapaxes(ich, 1, 2))  # rows ch⁻¹ e
        PE = np.matmul(Z, ich)  # rows Σ⁻¹ e
        ell = log_pri[:, None] - 0.5 * (d * _LOG_2PI + logdet[:, None] + np.einsum("knd,knd->kn", Z, Z))
        sig_inv = np.swapaxes(ich, 1, 2) @ ich
        return ell, (np.exp(log_pri), PE, sig_inv, L)

    def _marginal_backward(self, W: np.ndarray, cache, grad: np.ndarray) -> None:
        """Accumulate ∂J/∂(α, μ, L) into ``grad`` given W = ∂J/∂ℓ (K, n)."""
        pri, PE, sig_inv, L = cache
        wk = W.sum(axis=1)
        grad[self.slices["alpha"]] = wk - pri * wk.sum()
        grad[self.slices["mu"]] = np.einsum("kn,knd->kd", W, PE).reshape(-1)
        # ∂ℓ/∂Σ = ½(Σ⁻¹eeᵀΣ⁻¹ − Σ⁻¹); ∂J/∂L = 2 G L with G the W-weighted sum
        G = 0.5 * (np.matmul(np.swapaxes(PE * W[:, :, None], 1, 2), PE) - wk[:, None, None] * sig_inv)
        gL = 2.0 * G @ L
        grad[self.slices["L"]] = gL[:, self._tril[0], self._tril[1]].reshape(-1)

    def _a_backward(self, GA: np.ndarray, b: dict[str, np.ndarray], grad: np.ndarray) -> None:
        """∂J/∂(B, C) from GA = ∂J/∂A (K, d, d)."""
        gB = -(GA + np.swapaxes(GA, 1, 2)) @ b["B"]
        gC = GA - np.swapaxes(GA, 1, 2)
        grad[self.slices["B"]] = gB[:, self._tril[0], self._tril[1]].reshape(-1)
        grad[self.slices["C"]] = gC[:, self._stril[0], self._stril[1]].reshape(-1)

    def _a(self, b: dict[str, np.ndarray]) -> np.ndarray:
        B, C = b["B"], b["C"]
        return -(B @ np.swapaxes(B, 1, 2) + self.eps_a * self._eye) + (C - np.swapaxes(C, 1, 2))

    def value_and_grad(self, theta: np.ndarray) -> tuple[float, np.ndarray]:
        """J(θ) and ∇J(θ), shape (size,)."""
        b = self.unpack(theta)
        grad = np.empty(self.size)
        if self.objective == "likelihood":
            return self._likelihood(b, grad), grad
        return self._mse(b, grad), grad

    def __call__(self, theta: np.ndarray) -> float:
        return self.value_and_grad(theta)[0]

    def _likelihood(self, b: dict[str, np.ndarray], grad: np.ndarray) -> float:
        r"""J = −(1/n) Σ_i log Σ_k π_k N(x_i; μ_k, Σ_k) N(ẋ_i; A_k x_i, S_k)  (thesis 3.16)."""
        d, n = self.d, self.n
        ell_x, cache = self._marginal(b)
        A = self._a(b)
        M = b["M"]
        S = M @ np.swapaxes(M, 1, 2) + self.eps_s * self._eye
        chS = np.linalg.cholesky(S)
        ichS = np.linalg.inv(chS)
        logdetS = 2.0 * np.sum(np.log(np.diagonal(chS, axis1=1, axis2=2)), axis=1)
        R = self.V[None, :, :] - np.matmul(self.X[None, :, :], np.swapaxes(A, 1, 2))  # ẋ − A x
        Wr = np.matmul(R, np.swapaxes(ichS, 1, 2))
        QR = np.matmul(Wr, ichS)  # rows S⁻¹ r
        ell = ell_x - 0.5 * (d * _LOG_2PI + logdetS[:, None] + np.einsum("knd,knd->kn", Wr, Wr))
        m = np.max(ell, axis=0)
        ex = np.exp(ell - m)
        s = ex.sum(axis=0)
        log_p = m + np.log(s)
        W = -(ex / s) / n  # ∂J/∂ℓ
        self._marginal_backward(W, cache, grad)
        # ∂ℓ/∂A = S⁻¹ r xᵀ
        GA = np.matmul(np.swapaxes(QR * W[:, :, None], 1, 2), self.X)
        self._a_backward(GA, b, grad)
        wk = W.sum(axis=1)
        S_inv = np.swapaxes(ichS, 1, 2) @ ichS
        GS = 0.5 * (np.matmul(np.swapaxes(QR * W[:, :, None], 1, 2), QR) - wk[:, None, None] * S_inv)
        gM = 2.0 * GS @ M
        grad[self.slices["M"]] = gM[:, self._tril[0], self._tril[1]].reshape(-1)
        return float(-np.mean(log_p))

    def _mse(self, b: dict[str, np.ndarray], grad: np.ndarray) -> float:
        r"""J = (1/n) Σ_i ‖Σ_k h_k(x_i) A_k x_i − ẋ_i‖²  (T-RO 2011, Eq. 16–17)."""
        n = self.n
        ell, cache = self._marginal(b)
        m = np.max(ell, axis=0)
        ex = np.exp(ell - m)
        h = ex / ex.sum(axis=0)  # (K, n)
        A = self._a(b)
        Y = np.matmul(self.X[None, :, :], np.swapaxes(A, 1, 2))  # (K, n, d) rows A_k x
        F = np.einsum("kn,knd->nd", h, Y)
        Ev = F - self.V
        J = float(np.sum(Ev * Ev) / n)
        Ev2 = (2.0 / n) * Ev
        g = np.einsum("nd,knd->kn", Ev2, Y)  # ∂J/∂h
        W = h * (g - np.sum(h * g, axis=0))  # through the softmax
        self._marginal_backward(W, cache, grad)
        GA = np.matmul(np.swapaxes(h[:, :, None] * Ev2[None, :, :], 1, 2), self.X)
        self._a_backward(GA, b, grad)
        return J


def _psd_factor(S: np.ndarray, floor: float) -> np.ndarray:
    """Lower-triangular F with F Fᵀ = S after clipping S's eigenvalues at ``floor`` (batched)."""
    S = 0.5 * (S + np.swapaxes(S, -1, -2))
    w, U = np.linalg.eigh(S)
    w = np.maximum(w, floor)
    P = (U * w[..., None, :]) @ np.swapaxes(U, -1, -2)
    P = 0.5 * (P + np.swapaxes(P, -1, -2))
    return np.linalg.cholesky(P)


# ---------------------------------------------------------------------------------------------
# initial guesses
# ---------------------------------------------------------------------------------------------
def _parameters_from_responsibilities(
    X: np.ndarray, V: np.ndarray, resp: np.ndarray, reg: float, margin: float
) -> dict[str, np.ndarray]:
    """Feasible SEDS parameters from a soft or hard assignment of the points to components.

    Per component: the weighted mean and covariance of x (ridge ``reg``), the weighted
    least-squares slope through the goal A = (Σ r ẋ xᵀ)(Σ r x xᵀ + reg·I)⁻¹ projected onto
    {A : sym(A) ≼ −margin·I} (eigenvalues of the symmetric part clipped, the skew part kept:
    the nearest such matrix in the Frobenius norm), and the weighted covariance of the
    residuals ẋ − A x (ridge ``reg``).

    Parameters
    ----------
    X, V : ndarray, shape (n, d)
    resp : ndarray, shape (K, n)
    reg, margin : float

    Returns
    -------
    dict with priors (K,), means (K,d), covariances, a, s (K,d,d)
    """
    n, d = X.shape
    eye = np.eye(d)
    nk = resp.sum(axis=1)
    safe = np.maximum(nk, 1e-12)
    priors = np.maximum(nk, 1e-3 * n / len(nk)) / n
    priors = priors / priors.sum()
    means = (resp @ X) / safe[:, None]
    E = X[None, :, :] - means[:, None, :]
    covs = np.matmul(np.swapaxes(E * resp[:, :, None], 1, 2), E) / safe[:, None, None] + reg * eye
    Xw = X[None, :, :] * resp[:, :, None]
    Sxx = np.matmul(np.swapaxes(Xw, 1, 2), X[None, :, :]) / safe[:, None, None] + reg * eye
    Svx = np.matmul(np.swapaxes(V[None, :, :] * resp[:, :, None], 1, 2), X[None, :, :]) / safe[:, None, None]
    A = np.swapaxes(np.linalg.solve(Sxx, np.swapaxes(Svx, 1, 2)), 1, 2)  # Svx Sxx⁻¹ (Sxx symmetric)
    sym = 0.5 * (A + np.swapaxes(A, 1, 2))
    w, U = np.linalg.eigh(sym)
    sym = (U * np.minimum(w, -margin)[:, None, :]) @ np.swapaxes(U, 1, 2)
    A = sym + 0.5 * (A - np.swapaxes(A, 1, 2))
    R = V[None, :, :] - np.matmul(X[None, :, :], np.swapaxes(A, 1, 2))
    s = np.matmul(np.swapaxes(R * resp[:, :, None], 1, 2), R) / safe[:, None, None] + reg * eye
    return {"priors": priors, "means": means, "covariances": covs, "a": A, "s": s}


def _split_responsibilities(fractions: list[np.ndarray], K: int, cuts: list[np.ndarray] | None = None) -> np.ndarray:
    """One-hot (K, n): point i of demo j goes to the part of [0, 1] that holds its arc-length fraction.

    ``cuts[j]`` are the K − 1 interior cut points of demo j (default k/K)."""
    parts = []
    for j, s in enumerate(fractions):
        c = np.arange(1, K) / K if cuts is None else cuts[j]
        parts.append(np.searchsorted(c, s, side="right"))
    lab = np.concatenate(parts)
    resp = np.zeros((K, lab.size))
    resp[lab, np.arange(lab.size)] = 1.0
    return resp


def _arc_fractions(segments: list[np.ndarray]) -> list[np.ndarray]:
    """Arc-length fraction in [0, 1] of every point of every demonstration (index fraction if it has no length)."""
    out = []
    for P in segments:
        if P.shape[0] == 1:
            out.append(np.zeros(1))
            continue
        step = np.linalg.norm(np.diff(P, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(step)])
        out.append(cum / cum[-1] if cum[-1] > 0 else np.linspace(0.0, 1.0, P.shape[0]))
    return out


# ---------------------------------------------------------------------------------------------
# the learner
# ---------------------------------------------------------------------------------------------
@dataclass
class SEDSResult:
    """Training diagnostics of :class:`SEDS` (``learner.result_``)."""

    objective: str
    objective_value: float  #: J of the kept solution, normalised units
    n_components: int
    n_iter: int  #: L-BFGS iterations of the kept solution
    n_evaluations: int  #: objective/gradient evaluations over all restarts
    n_restarts: int
    restart_values: list[float]
    restart_inits: list[str]
    best_restart: int
    converged: bool  #: L-BFGS-B reported success for the kept solution
    message: str
    train_time_s: float  #: wall time of ``fit``, all restarts (and all K for BIC) included
    n_train_points: int
    subsample: int  #: step of the per-demonstration subsampling
    position_scale: float  #: s_x
    velocity_scale: float  #: s_v
    bic: dict[int, float] | None = None  #: BIC per K when ``n_components="bic"``
    seed: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """JSON-able copy (BIC keys as strings)."""
        out = asdict(self)
        if self.bic is not None:
            out["bic"] = {str(k): float(v) for k, v in self.bic.items()}
        return out


def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def _positive(name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not (math.isfinite(v) and v > 0):
        raise InvalidParameterError(f"invalid parameter `{name}`: {v!r} (must be a positive finite number)")
    return float(v)


class SEDS:
    r"""Learn a SEDS model (thesis Def. 3.10) from demonstrations.

    Parameters
    ----------
    n_components : int or "bic"
        Number of Gaussians K (>= 1), or ``"bic"`` to pick K in ``k_range`` by the Bayesian
        information criterion of the trained SEDS model (likelihood objective:
        −2 log p(data) + p log n with p = K(1 + 2d + 2d²) − 1; MSE objective, the
        regression form n·d·log(MSE) + p log n with p = K(1 + 2d + d(d+1)/2) − 1, since
        the MSE fit does not model ẋ's spread).
    objective : {"likelihood", "mse"}
        Negative mean log-likelihood of the joint density (thesis Eq. 3.16) or the mean
        squared velocity error (T-RO 2011, Eq. 16).
    n_restarts : int
        Number of initial guesses, each optimised; the lowest objective is kept.
    max_iter : int
        L-BFGS iteration cap per restart.
    seed : int
        Seed of every random choice (EM seeding, split jitter).
    subsample : int or "auto"
        Keep every ``subsample``-th point of each demonstration for training.  ``"auto"``:
        the smallest step that leaves at most ``max_points`` points (LASA: 7 × 1000 points,
        step 7, 1000 points).
    init : {"mixed", "em", "split"}
        Initial guesses.  ``"em"``: EM on the joint [x, ẋ] data (k-means++ seeds), one
        seed per restart.  ``"split"``: every demonstration cut into K pieces of equal arc
        length, piece k of all demonstrations giving component k (the thesis's
        alternative, Sec. 3.1.2); further restarts jitter the cut points.  ``"mixed"``
        (default): the split first, then EM seeds.
    k_range : (int, int)
        Inclusive range of K searched when ``n_components="bic"``.
    tol : float
        Relative objective-decrease tolerance of L-BFGS-B (its ``ftol``).
    max_points : int
        Target of ``subsample="auto"``.
    eps_a : float
        ε_A, in normalised units: A_k + A_kᵀ ≼ −2ε_A (s_v/s_x) I in data units, a floor on
        the contraction rate of V = ½‖x − x*‖².
    reg : float
        Covariance ridge of the initialisation (EM and initial guesses), normalised units.
    eps_sigma, eps_s : float
        ε_Σ and ε_S, floors of Σ_k and S_k (normalised units).

    Attributes (after :meth:`fit`)
    ------------------------------
    model_ : SEDSModel
    result_ : SEDSResult
    metadata_ : dict
        JSON-able training summary for model files.

    Examples
    --------
    >>> from dsmotion.data import load_lasa
    >>> model = SEDS(n_components=5).fit(load_lasa("Angle"))      # doctest: +SKIP
    """

    def __init__(
        self,
        n_components: int | str = 6,
        objective: str = "likelihood",
        n_restarts: int = 3,
        max_iter: int = 500,
        seed: int = 0,
        subsample: int | str = "auto",
        init: str = "mixed",
        k_range: tuple[int, int] = (1, 8),
        tol: float = 1e-9,
        max_points: int = 1000,
        eps_a: float = 1e-2,
        reg: float = 1e-3,
        eps_sigma: float = 1e-4,
        eps_s: float = 1e-4,
    ) -> None:
        if isinstance(n_components, str):
            if n_components != "bic":
                raise InvalidParameterError(
                    f"invalid parameter `n_components`: {n_components!r} (must be a positive int or 'bic')"
                )
        elif not _is_int(n_components) or n_components < 1:
            raise InvalidParameterError(
                f"invalid parameter `n_components`: {n_components!r} (must be a positive int or 'bic')"
            )
        if not isinstance(objective, str) or objective not in OBJECTIVES:
            raise InvalidParameterError(f"invalid parameter `objective`: {objective!r} (must be one of {OBJECTIVES})")
        if not isinstance(init, str) or init not in INITIALISATIONS:
            raise InvalidParameterError(f"invalid parameter `init`: {init!r} (must be one of {INITIALISATIONS})")
        for name, v, lo in (("n_restarts", n_restarts, 1), ("max_iter", max_iter, 1), ("max_points", max_points, 2)):
            if not _is_int(v) or v < lo:
                raise InvalidParameterError(f"invalid parameter `{name}`: {v!r} (must be an int >= {lo})")
        if not _is_int(seed) or seed < 0:
            raise InvalidParameterError(f"invalid parameter `seed`: {seed!r} (must be an int >= 0)")
        if isinstance(subsample, str):
            if subsample != "auto":
                raise InvalidParameterError(f"invalid parameter `subsample`: {subsample!r} (must be an int >= 1 or 'auto')")
        elif not _is_int(subsample) or subsample < 1:
            raise InvalidParameterError(f"invalid parameter `subsample`: {subsample!r} (must be an int >= 1 or 'auto')")
        try:
            k_lo, k_hi = k_range
        except (TypeError, ValueError):
            raise InvalidParameterError(f"invalid parameter `k_range`: {k_range!r} (must be a pair (k_min, k_max))") from None
        if not (_is_int(k_lo) and _is_int(k_hi) and 1 <= k_lo <= k_hi):
            raise InvalidParameterError(f"invalid parameter `k_range`: {k_range!r} (must be ints with 1 <= k_min <= k_max)")
        self.n_components = n_components if isinstance(n_components, str) else int(n_components)
        self.objective = objective
        self.n_restarts = int(n_restarts)
        self.max_iter = int(max_iter)
        self.seed = int(seed)
        self.subsample = subsample if isinstance(subsample, str) else int(subsample)
        self.init = init
        self.k_range = (int(k_lo), int(k_hi))
        self.tol = _positive("tol", tol)
        self.max_points = int(max_points)
        self.eps_a = _positive("eps_a", eps_a)
        self.reg = _positive("reg", reg)
        self.eps_sigma = _positive("eps_sigma", eps_sigma)
        self.eps_s = _positive("eps_s", eps_s)
        if self.reg <= max(self.eps_sigma, self.eps_s):
            raise InvalidParameterError(
                f"invalid parameter `reg`: {reg!r} (must exceed eps_sigma and eps_s so initial covariances clear their floors)"
            )

    def __repr__(self) -> str:
        return (
            f"SEDS(n_components={self.n_components!r}, objective={self.objective!r}, n_restarts={self.n_restarts}, "
            f"max_iter={self.max_iter}, seed={self.seed}, subsample={self.subsample!r}, init={self.init!r})"
        )

    # --- public ---------------------------------------------------------------------------------
    @property
    def model_(self) -> SEDSModel:
        try:
            return self._model
        except AttributeError:
            raise NotFittedError("SEDS.model_ is only available after fit()") from None

    @property
    def result_(self) -> SEDSResult:
        try:
            return self._result
        except AttributeError:
            raise NotFittedError("SEDS.result_ is only available after fit()") from None

    @property
    def metadata_(self) -> dict[str, Any]:
        r = self.result_
        return {
            "method": "seds",
            "objective": r.objective,
            "n_components": r.n_components,
            "objective_value": r.objective_value,
            "n_iter": r.n_iter,
            "n_restarts": r.n_restarts,
            "best_restart": r.best_restart,
            "init": self.init,
            "converged": r.converged,
            "train_time_s": r.train_time_s,
            "n_train_points": r.n_train_points,
            "subsample": r.subsample,
            "position_scale": r.position_scale,
            "velocity_scale": r.velocity_scale,
            "seed": r.seed,
            "max_iter": self.max_iter,
            "bic": None if r.bic is None else {str(k): float(v) for k, v in r.bic.items()},
        }

    def fit(self, demonstrations: Demonstrations | Trajectory) -> SEDSModel:
        """Train on ``demonstrations`` and return the :class:`~dsmotion.SEDSModel` (also ``self.model_``).

        Raises
        ------
        InvalidInputError
            ``demonstrations`` is not a Demonstrations or a Trajectory.
        DemonstrationError
            No motion in the data (all positions equal, or all velocities zero).
        InvalidParameterError
            ``n_components`` (or the whole ``k_range``) asks for more components than the data
            support: fewer than 2 distinct training points per component.
        """
        t0 = time.perf_counter()
        demos = self._as_demos(demonstrations)
        goal = np.asarray(demos.goal, dtype=np.float64)
        X, V, segments, step = self._training_data(demos, goal)
        n, d = X.shape
        sx = float(np.sqrt(np.mean((X - X.mean(axis=0)) ** 2)))
        sv = float(np.sqrt(np.mean(V**2)))
        if not sx > 0:
            raise DemonstrationError("the demonstrations have no extent: every training position is the same point")
        if not sv > 0:
            raise DemonstrationError("the demonstrations do not move: every training velocity is zero")
        Xn, Vn = X / sx, V / sv
        segs_n = [s / sx for s in segments]
        n_distinct = int(np.unique(np.round(np.hstack([Xn, Vn]), 12), axis=0).shape[0])
        k_max_data = n_distinct // 2
        rng_root = np.random.SeedSequence(self.seed)

        bic: dict[int, float] | None = None
        if self.n_components == "bic":
            lo, hi = self.k_range
            if lo > k_max_data:
                raise InvalidParameterError(
                    f"invalid parameter `k_range`: {self.k_range!r}; the data support at most {k_max_data} components "
                    f"({n_distinct} distinct training points, 2 per component needed)"
                )
            hi = min(hi, k_max_data)
            bic = {}
            best = None
            for K, ss in zip(range(lo, hi + 1), rng_root.spawn(hi - lo + 1)):
                fit = self._fit_k(Xn, Vn, segs_n, K, ss)
                bic[K] = self._bic(fit, n, d, K)
                if best is None or bic[K] < bic[best[0]]:
                    best = (K, fit)
            assert best is not None
            K, fit = best
        else:
            K = int(self.n_components)
            if K > k_max_data:
                raise InvalidParameterError(
                    f"invalid parameter `n_components`: {K} components need at least {2 * K} distinct training points, "
                    f"the demonstrations give {n_distinct} (subsample step {step}); lower n_components or the subsample step"
                )
            fit = self._fit_k(Xn, Vn, segs_n, K, rng_root)
        params = fit["params"]
        model = SEDSModel(
            params["priors"],
            sx * params["means"] + goal,
            sx * sx * params["covariances"],
            (sv / sx) * params["a"],
            goal,
        )
        self._model = model
        self._result = SEDSResult(
            objective=self.objective,
            objective_value=fit["value"],
            n_components=K,
            n_iter=fit["n_iter"],
            n_evaluations=fit["n_eval"],
            n_restarts=len(fit["values"]),
            restart_values=fit["values"],
            restart_inits=fit["inits"],
            best_restart=fit["best"],
            converged=fit["converged"],
            message=fit["message"],
            train_time_s=time.perf_counter() - t0,
            n_train_points=n,
            subsample=step,
            position_scale=sx,
            velocity_scale=sv,
            bic=bic,
            seed=self.seed,
        )
        return model

    # --- internals ------------------------------------------------------------------------------
    @staticmethod
    def _as_demos(demonstrations: Any) -> Demonstrations:
        if isinstance(demonstrations, Demonstrations):
            return demonstrations
        if isinstance(demonstrations, Trajectory):
            return Demonstrations([demonstrations], goal=demonstrations.end)
        raise InvalidInputError(
            f"invalid argument `demonstrations`: expected a Demonstrations or a Trajectory, got {type(demonstrations).__name__}"
        )

    def _training_data(self, demos: Demonstrations, goal: np.ndarray):
        total = sum(tr.n_points for tr in demos)
        step = max(1, -(-total // self.max_points)) if self.subsample == "auto" else int(self.subsample)
        xs, vs, segs = [], [], []
        for tr in demos:
            P = np.asarray(tr.positions, dtype=np.float64) - goal
            idx = np.arange(0, P.shape[0], step)
            xs.append(P[idx])
            vs.append(np.asarray(tr.velocities, dtype=np.float64)[idx])
            segs.append(P[idx])
        X, V = np.concatenate(xs), np.concatenate(vs)
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(V))):
            raise DemonstrationError("the demonstrations contain NaN or Inf positions or velocities")
        return X, V, segs, step

    def _initial_guesses(self, Xn, Vn, segs_n, K, ss: np.random.SeedSequence) -> list[tuple[str, dict[str, np.ndarray]]]:
        margin = 2.0 * self.eps_a
        fr = _arc_fractions(segs_n)
        rng = np.random.default_rng(ss)
        out: list[tuple[str, dict[str, np.ndarray]]] = []
        Z = np.hstack([Xn, Vn])
        for r in range(self.n_restarts):
            use_split = (self.init == "split") or (self.init == "mixed" and r == 0)
            if use_split:
                if r == 0:
                    resp = _split_responsibilities(fr, K)
                    name = "split"
                else:
                    base = np.arange(1, K) / K
                    cuts = [np.sort(np.clip(base + rng.uniform(-0.4, 0.4, K - 1) / K, 0.0, 1.0)) for _ in fr]
                    resp = _split_responsibilities(fr, K, cuts)
                    name = f"split-jitter{r}"
                # a part left empty (very short demos) takes a point from the largest part
                for k in np.flatnonzero(resp.sum(axis=1) == 0):
                    big = int(np.argmax(resp.sum(axis=1)))
                    i = int(np.flatnonzero(resp[big])[0])
                    resp[:, i] = 0.0
                    resp[k, i] = 1.0
            else:
                g = fit_gmm(Z, K, rng, reg=self.reg, max_iter=100, tol=1e-5)
                resp = g.responsibilities
                name = f"em{r}"
            out.append((name, _parameters_from_responsibilities(Xn, Vn, resp, self.reg, margin)))
        return out

    def _fit_k(self, Xn, Vn, segs_n, K, ss) -> dict[str, Any]:
        prob = SEDSObjective(Xn, Vn, K, self.objective, eps_a=self.eps_a, eps_sigma=self.eps_sigma, eps_s=self.eps_s)
        best: dict[str, Any] | None = None
        values, inits = [], []
        n_eval = 0
        for r, (name, p0) in enumerate(self._initial_guesses(Xn, Vn, segs_n, K, ss)):
            theta0 = prob.blocks_from_parameters(p0["priors"], p0["means"], p0["covariances"], p0["a"], p0["s"])
            res = minimize(
                prob.value_and_grad,
                theta0,
                jac=True,
                method="L-BFGS-B",
                options={"maxiter": self.max_iter, "ftol": self.tol, "gtol": 1e-6, "maxcor": 20},
            )
            n_eval += int(res.nfev)
            val = float(res.fun)
            theta = res.x
            if not (np.isfinite(val) and np.all(np.isfinite(theta))):  # fall back to the initial guess
                theta, val = theta0, prob(theta0)
            values.append(val)
            inits.append(name)
            if best is None or val < best["value"]:
                best = {
                    "value": val,
                    "theta": theta,
                    "n_iter": int(res.nit),
                    "best": r,
                    "converged": bool(res.success),
                    "message": str(res.message),
                }
        assert best is not None
        best.update(values=values, inits=inits, n_eval=n_eval, params=prob.parameters(best["theta"]), problem=prob)
        return best

    def _bic(self, fit: dict[str, Any], n: int, d: int, K: int) -> float:
        if self.objective == "likelihood":
            p = K * (1 + 2 * d + 2 * d * d) - 1
            return float(2.0 * n * fit["value"] + p * np.log(n))
        p = K * (1 + 2 * d + d * (d + 1) // 2) - 1
        mse = max(fit["value"] / d, 1e-300)
        return float(n * d * np.log(mse) + p * np.log(n))
