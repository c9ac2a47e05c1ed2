r"""The SEDS training objective J(θ) and its analytic gradient (:class:`SEDSObjective`).

The parametrisation, the objectives and the references are described in the package docstring
(:mod:`dsmotion.learners.seds`): θ holds, per component k, α_k (π = softmax(α)), μ_k, and the
lower triangles L_k, B_k, C_k (strictly lower) and, for the likelihood only, M_k, with
Σ_k = L_kL_kᵀ + ε_Σ I, A_k = −(B_kB_kᵀ + ε_A I) + (C_k − C_kᵀ), S_k = M_kM_kᵀ + ε_S I
(Khansari-Zadeh & Billard 2011; Ahonen 2018, Eq. 3.18–3.19).
"""

from __future__ import annotations

import os
from types import SimpleNamespace
from typing import Any

import numpy as np

from dsmotion.errors import DemonstrationError, InvalidParameterError
from dsmotion.learners.seds.features import (
    _LOG_2PI,
    HAVE_KERNEL,
    RatePoints,
    _Features,
    _features,
    _log_gauss,
    _make_kernel,
    _psd_factor,
    _triangle_maps,
)

__all__ = ["OBJECTIVES", "USE_KERNEL", "RatePoints", "SEDSObjective"]

#: Accepted values of ``objective``.
OBJECTIVES = ("likelihood", "mse", "seds_error")

#: Default of ``SEDSObjective(kernel=None)``: evaluate with the compiled kernel (False: NumPy;
#: the environment variable ``DSMOTION_SEDS_KERNEL=0`` sets it at import).
USE_KERNEL = os.environ.get("DSMOTION_SEDS_KERNEL", "1") != "0"


class SEDSObjective:
    r"""SEDS training objective J(θ) and its analytic gradient over the unconstrained parameters θ.

    Parameters
    ----------
    X, V : ndarray, shape (n, d)
        Positions (goal at 0) and velocities, in the normalised units.
    n_components : int
        K.
    objective : {"likelihood", "mse", "seds_error"}
        ``"likelihood"``: J = −Σ_i w_i log p(x_i, ẋ_i), the negative log-likelihood of the
        joint mixture (thesis Eq. 3.16).
        ``"mse"``: J = Σ_i w_i ‖f(x_i) − ẋ_i‖² (T-RO 2011, Eq. 16; the paper's factor ½ is
        dropped, which changes nothing but the scale).
        ``"seds_error"``: J = Σ_i w_i (√(r(1 − c_i)² + q‖f_i − ẋ_i‖²/‖ẋ_i‖² + τ²) − τ), with
        c_i = ẋ_iᵀf_i/(‖ẋ_i‖(‖f_i‖ + η)), r = 0.6, q = 0.4: the error measure ē of T-RO 2011,
        Eq. 23 (:func:`dsmotion.metrics.seds_error`), smoothed by τ at ē = 0.  Points with
        ẋ_i = 0 get weight 0, as in the metric.
    weights : ndarray, shape (n,), optional
        Non-negative point weights w_i (normalised to sum 1); default uniform, w_i = 1/n.
    eps_a, eps_sigma, eps_s : float
        The margins ε_A, ε_Σ, ε_S of the parametrisation (package docstring).
    tau : float
        Smoothing τ of ``"seds_error"``.
    rate_points : ndarray, shape (m, d), optional
        Points u_j of the convergence regulariser, added to J:
        R = (μ/m) Σ_j far_j (max(0, λ − ρ_j)/λ)², ρ_j = −u_jᵀf(u_j)/‖u_j‖², the contraction rate
        of V = ½‖x‖² at u_j (it is >= ε_A by construction; R asks for λ where nothing else is
        asked).
    min_rate, rate_weight : float
        λ and μ of R (both > 0 for R to be used).
    far : ndarray, shape (m,), optional
        0/1 mask of the rate points that count (default all).
    rate_scale : ndarray, shape (m,), optional
        Per-point factor of λ (default 1): the convergence check asks more of the paths of slow
        reproductions from the demonstrations' starts.
    kernel : bool, optional
        Evaluate :meth:`value_and_grad` with the compiled kernel
        (``dsmotion._core.SedsObjectiveKernel``: the same J and ∇J, to rounding) rather than the
        NumPy code below, which stays the reference; default :data:`USE_KERNEL`.

    Notes
    -----
    Layout of θ (component-major inside each block): α (K), μ (K·d), L (K·t), B (K·t),
    C (K·s) and, for the likelihood only, M (K·t), with t = d(d+1)/2, s = d(d−1)/2.
    The regression objectives do not depend on S_k, so M is not part of their θ.

    Every Mahalanobis form is evaluated for all points and components by one matrix product:
    for the likelihood, component k's joint Gaussian over z = [x; ẋ] has mean [μ_k; A_kμ_k] and
    precision Λ_k = [[P_k + A_kᵀQ_kA_k, −A_kᵀQ_k], [−Q_kA_k, Q_k]] (P = Σ⁻¹, Q = S⁻¹), and
    (z − m_k)ᵀΛ_k(z − m_k) = Σ_{i≤j} c_{k,ij} z_i z_j − 2(P_kμ_k)ᵀx + μ_kᵀP_kμ_k, because
    Λ_k m_k = [P_kμ_k; 0].  The products z_i z_j of the data are computed once, so one
    evaluation is a (K × n_features)·(n_features × n) product plus O(K d³) work, and the
    backward pass mirrors it.  Its determinant is |Σ_k||S_k| (Schur complement).
    """

    def __init__(
        self,
        X: np.ndarray,
        V: np.ndarray,
        n_components: int,
        objective: str = "likelihood",
        weights: np.ndarray | None = None,
        eps_a: float = 1e-2,
        eps_sigma: float = 1e-4,
        eps_s: float = 1e-4,
        tau: float = 1e-3,
        rate_points: np.ndarray | None = None,
        min_rate: float = 0.0,
        rate_weight: float = 0.0,
        far: np.ndarray | None = None,
        rate_scale: np.ndarray | None = None,
        kernel: bool | None = None,
    ) -> None:
        if objective not in OBJECTIVES:
            raise InvalidParameterError(
                f"invalid parameter `objective`: {objective!r} (must be one of {OBJECTIVES})"
            )
        self.X = np.ascontiguousarray(X, dtype=np.float64)
        self.V = np.ascontiguousarray(V, dtype=np.float64)
        self.n, self.d = self.X.shape
        self.K = int(n_components)
        self.objective = objective
        self.eps_a, self.eps_sigma, self.eps_s, self.tau = (
            float(eps_a),
            float(eps_sigma),
            float(eps_s),
            float(tau),
        )
        self._init_weights(weights)
        Z = np.hstack([self.X, self.V]) if objective == "likelihood" else self.X
        self._D = Z.shape[1]
        self._feat = _features(Z, self._XT)
        self._init_layout()
        self._eye = np.eye(self.d)
        self._const = 0.5 * self._D * _LOG_2PI
        self._init_rate(rate_points, min_rate, rate_weight, far, rate_scale)
        self._use_kernel = HAVE_KERNEL and (USE_KERNEL if kernel is None else bool(kernel))
        self._kernel = _make_kernel(self) if self._use_kernel else None

    # --- construction --------------------------------------------------------------------------
    def _init_weights(self, weights: np.ndarray | None) -> None:
        """Transposed data, speeds, the normalised weights (0 where ẋ = 0 for ``seds_error``)."""
        n = self.n
        self._XT = np.ascontiguousarray(self.X.T)
        self._VT = np.ascontiguousarray(self.V.T)
        self._nv = np.sqrt(np.sum(self._VT * self._VT, axis=0))
        w = (
            np.full(n, 1.0)
            if weights is None
            else np.asarray(weights, dtype=np.float64).reshape(n).copy()
        )
        if self.objective == "seds_error":
            w[self._nv == 0] = 0.0
            self._vhat = self._VT / np.where(self._nv > 0, self._nv, 1.0)
            self._inv_v2 = np.where(
                self._nv > 0, 1.0 / np.where(self._nv > 0, self._nv, 1.0) ** 2, 0.0
            )
        if not np.sum(w) > 0:
            raise DemonstrationError(
                "no usable training point (every weight is zero; are all velocities zero?)"
            )
        self.weights = w / np.sum(w)

    def _init_layout(self) -> None:
        """The blocks' slices of θ and the gather/scatter maps θ ↔ stacked triangles."""
        d, K = self.d, self.K
        self._tril = np.tril_indices(d)
        self._stril = np.tril_indices(d, -1)
        t, s = len(self._tril[0]), len(self._stril[0])
        names = ["L", "B", "C"] + (["M"] if self.objective == "likelihood" else [])
        sizes = [("alpha", K), ("mu", K * d)] + [(nm, K * (s if nm == "C" else t)) for nm in names]
        self.slices: dict[str, slice] = {}
        o = 0
        for name, size in sizes:
            self.slices[name] = slice(o, o + size)
            o += size
        self.size = o
        self._n_tri = len(names)
        # gather map θ → stacked triangles (n_tri, K, d, d); index `size` is a structural zero
        gidx = np.full((len(names), K, d, d), o, dtype=np.intp)
        sidx = []
        for b, nm in enumerate(names):
            rows, cols = self._stril if nm == "C" else self._tril
            base = self.slices[nm].start
            m = len(rows)
            for k in range(K):
                gidx[b, k, rows, cols] = base + k * m + np.arange(m)
                sidx.append(((b * K + k) * d + rows) * d + cols)
        self._gidx = gidx
        self._sidx = np.concatenate(sidx)
        self._tri_start = self.slices["L"].start

    def _init_rate(self, rate_points, min_rate, rate_weight, far, rate_scale) -> None:
        """The convergence regulariser's points and their x-only features (None: no regulariser)."""
        d = self.d
        self.min_rate, self.rate_weight = float(min_rate), float(rate_weight)
        U = (
            None
            if rate_points is None
            else np.asarray(rate_points, dtype=np.float64).reshape(-1, d)
        )
        if U is not None and (U.shape[0] == 0 or not (self.rate_weight > 0 and self.min_rate > 0)):
            U = None
        self._U = U
        self._nqx, self._quad_mult_x, self._iu_flat_x, self._sym_idx_x = _triangle_maps(d)
        if U is None:
            return
        self._UT = np.ascontiguousarray(U.T)
        self._inv_u2 = 1.0 / np.sum(U * U, axis=1)
        m = len(U)
        self._far = np.ones(m) if far is None else np.asarray(far, dtype=np.float64).reshape(m)
        self._rate_scale = (
            np.ones(m)
            if rate_scale is None
            else np.asarray(rate_scale, dtype=np.float64).reshape(m)
        )
        self._feat_u = _features(U, self._UT)

    # --- public views ----------------------------------------------------------------------------
    @property
    def rate_points(self) -> RatePoints | None:
        """The regulariser's points, mask and per-point scale (None when it is off)."""
        if self._U is None:
            return None
        return RatePoints(self._U, self._far, self._rate_scale)

    @property
    def can_add_rate_points(self) -> bool:
        """Whether rate points would be used (λ > 0 and μ > 0)."""
        return self.min_rate > 0 and self.rate_weight > 0

    def with_rate_points(self, points: np.ndarray, scale: np.ndarray) -> SEDSObjective:
        """The same objective with ``points`` (counting, λ times ``scale``) added to the
        regulariser's points."""
        old = self.rate_points
        d = self.d
        U_old = old.points if old is not None else np.empty((0, d))
        far_old = old.mask if old is not None else np.empty(0)
        scale_old = old.scale if old is not None else np.empty(0)
        return self._same_data(
            rate_points=np.vstack([U_old, points]),
            min_rate=self.min_rate,
            rate_weight=self.rate_weight,
            far=np.concatenate([far_old, np.ones(len(points))]),
            rate_scale=np.concatenate([scale_old, scale]),
        )

    def data_term(self) -> SEDSObjective:
        """The same objective without the convergence regulariser."""
        return self._same_data()

    def _same_data(self, **rate: Any) -> SEDSObjective:
        margins = {"eps_a": self.eps_a, "eps_sigma": self.eps_sigma, "eps_s": self.eps_s}
        return SEDSObjective(
            self.X,
            self.V,
            self.K,
            self.objective,
            self.weights,
            tau=self.tau,
            kernel=self._use_kernel,
            **margins,
            **rate,
        )

    # --- packing -----------------------------------------------------------------------------
    def _tris(self, theta: np.ndarray) -> np.ndarray:
        return np.append(theta, 0.0)[self._gidx]

    def unpack(self, theta: np.ndarray) -> dict[str, np.ndarray]:
        """The raw blocks of θ as arrays: alpha (K,), mu (K,d), L, B, C, M (K,d,d) (M absent
        unless likelihood)."""
        theta = np.asarray(theta, dtype=np.float64)
        T = self._tris(theta)
        out = {
            "alpha": theta[self.slices["alpha"]].copy(),
            "mu": theta[self.slices["mu"]].reshape(self.K, self.d).copy(),
            "L": T[0],
            "B": T[1],
            "C": T[2],
        }
        if self._n_tri == 4:
            out["M"] = T[3]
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
        out = {
            "priors": pri,
            "means": b["mu"],
            "covariances": self._gram(b["L"], self.eps_sigma),
            "a": self._a(b["B"], b["C"]),
        }
        if "M" in b:
            out["s"] = self._gram(b["M"], self.eps_s)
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
        a = np.asarray(a, dtype=np.float64)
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
    def _gram(self, F: np.ndarray, eps: float) -> np.ndarray:
        return F @ np.swapaxes(F, 1, 2) + eps * self._eye

    def _a(self, B: np.ndarray, C: np.ndarray) -> np.ndarray:
        return (C - np.swapaxes(C, 1, 2)) - self._gram(B, self.eps_a)

    def value_and_grad(self, theta: np.ndarray) -> tuple[float, np.ndarray]:
        """J(θ) and ∇J(θ) (shape (size,))."""
        if self._kernel is not None:
            grad = np.empty(self.size)
            J = self._kernel.value_and_grad(np.ascontiguousarray(theta, dtype=np.float64), grad)
            return J, grad
        J, grad, _ = self._evaluate(theta, None)
        return J, grad

    def value_and_grad_free_a(
        self, theta: np.ndarray, a: np.ndarray
    ) -> tuple[float, np.ndarray, np.ndarray]:
        """J, ∇_θJ and ∂J/∂A (K, d, d) with the slopes A given directly (the B, C blocks of θ are
        ignored and their gradient entries are meaningless).  For solvers that keep A_k as a free
        matrix and impose A_k + A_kᵀ ≺ 0 as a constraint (the comparison in
        ``benches/seds_lasa.py``)."""
        J, grad, GA = self._evaluate(theta, np.asarray(a, dtype=np.float64))
        return J, grad, GA

    def _evaluate(self, theta: np.ndarray, a_free: np.ndarray | None):
        """J, ∇_θJ and ∂J/∂A: the forward pass to the log-weights ℓ (K, n) of the components,
        the data term, the regulariser, and the backward pass through ℓ to θ."""
        fw = self._forward(np.asarray(theta, dtype=np.float64), a_free)
        coef = self._coefficients(fw)
        ell = (np.log(fw.pri) - 0.5 * fw.logdet - self._const)[:, None] - 0.5 * (
            coef @ self._feat.Phi
        )
        mx = np.max(ell, axis=0)
        ex = np.exp(ell - mx)
        tot = ex.sum(axis=0)
        h = ex / tot  # (K, n) posterior of the components
        if self.objective == "likelihood":
            J = -float(np.dot(self.weights, mx + np.log(tot)))
            W = h * (-self.weights)  # ∂J/∂ℓ
            GA = None
        else:
            loss = self._loss_mse if self.objective == "mse" else self._loss_error
            J, _, GA, W = self._regression_pass(h, fw.A, self._XT, loss)
        g = self._backward_features(W, self._feat)
        g.GP = g.GLam[:, : self.d, : self.d]
        g.wk_x = g.wk
        g.GA = GA
        if self._U is not None:
            J += self._rate_term(fw, coef, g)
        return J, self._backward(fw, g, W), g.GA

    def _forward(self, theta: np.ndarray, a_free: np.ndarray | None) -> SimpleNamespace:
        """The model's matrices at θ: priors, Σ and P = Σ⁻¹, log-determinants, A, Pμ, and the
        precision Λ of the features' quadratic form (joint over [x; ẋ] for the likelihood)."""
        K, d = self.K, self.d
        T = self._tris(theta)
        fw = SimpleNamespace(L=T[0], B=T[1])
        alpha = theta[self.slices["alpha"]]
        fw.mu = theta[self.slices["mu"]].reshape(K, d)
        al = alpha - np.max(alpha)
        pri = np.exp(al)
        pri /= pri.sum()
        fw.pri = pri
        sig = self._gram(fw.L, self.eps_sigma)
        P = np.linalg.inv(sig)
        fw.P = 0.5 * (P + np.swapaxes(P, 1, 2))
        fw.logdet_x = np.linalg.slogdet(sig)[1]
        fw.logdet = fw.logdet_x
        fw.A = self._a(fw.B, T[2]) if a_free is None else a_free
        fw.Pmu = np.einsum("kij,kj->ki", fw.P, fw.mu)
        if self.objective != "likelihood":
            fw.Lam = fw.P
            return fw
        fw.M = T[3]
        S = self._gram(fw.M, self.eps_s)
        Q = np.linalg.inv(S)
        fw.Q = 0.5 * (Q + np.swapaxes(Q, 1, 2))
        fw.logdet = fw.logdet + np.linalg.slogdet(S)[1]
        fw.QA = fw.Q @ fw.A
        At = np.swapaxes(fw.A, 1, 2)
        Lam = np.empty((K, 2 * d, 2 * d))
        Lam[:, :d, :d] = fw.P + At @ fw.QA
        Lam[:, :d, d:] = -np.swapaxes(fw.QA, 1, 2)
        Lam[:, d:, :d] = -fw.QA
        Lam[:, d:, d:] = fw.Q
        fw.Lam = Lam
        return fw

    def _coefficients(self, fw: SimpleNamespace) -> np.ndarray:
        """(K, n_features) coefficients of the quadratic forms over the data's features."""
        K, d, nq = self.K, self.d, self._feat.nq
        coef = np.empty((K, self._feat.Phi.shape[0]))
        coef[:, :nq] = fw.Lam.reshape(K, -1)[:, self._feat.iu_flat] * self._feat.quad_mult
        coef[:, nq : nq + d] = -2.0 * fw.Pmu
        coef[:, -1] = np.sum(fw.Pmu * fw.mu, axis=1)
        return coef

    def _backward_features(self, W: np.ndarray, feat: _Features) -> SimpleNamespace:
        """Gradients w.r.t. the coefficients of ``feat`` from ∂J/∂ℓ = ``W``: the symmetric
        quadratic part, the linear part, the constant and the total weight per component."""
        d, nq = self.d, feat.nq
        Gc = (-0.5 * W) @ feat.PhiT  # ∂J/∂coef
        return SimpleNamespace(
            wk=W.sum(axis=1),
            GLam=Gc[:, :nq][:, feat.sym_idx],
            Glin=Gc[:, nq : nq + d],
            G0=Gc[:, -1],
        )

    def _rate_term(self, fw: SimpleNamespace, coef: np.ndarray, g: SimpleNamespace) -> float:
        """The convergence regulariser R: the same mixture at the rate points, x-marginal only;
        its gradients are added to ``g``.  Returns R."""
        K, d, nq = self.K, self.d, self._feat.nq
        fu = self._feat_u
        coef_u = np.empty((K, fu.Phi.shape[0]))
        nqx = self._nqx
        coef_u[:, :nqx] = fw.P.reshape(K, -1)[:, self._iu_flat_x] * self._quad_mult_x
        coef_u[:, nqx : nqx + d] = coef[:, nq : nq + d]
        coef_u[:, -1] = coef[:, -1]
        ell_u = (np.log(fw.pri) - 0.5 * fw.logdet_x)[:, None] - 0.5 * (coef_u @ fu.Phi)
        ex_u = np.exp(ell_u - np.max(ell_u, axis=0))
        h_u = ex_u / ex_u.sum(axis=0)
        Jp, _, GA_u, W_u = self._regression_pass(h_u, fw.A, self._UT, self._loss_rate)
        g.GA = GA_u if g.GA is None else g.GA + GA_u
        gu = self._backward_features(W_u, fu)
        g.wk = g.wk + gu.wk
        g.wk_x = g.wk_x + gu.wk
        g.GP = g.GP + gu.GLam
        g.Glin = g.Glin + gu.Glin
        g.G0 = g.G0 + gu.G0
        return Jp

    def _backward(self, fw: SimpleNamespace, g: SimpleNamespace, W: np.ndarray) -> np.ndarray:
        """∇_θJ from the gradients w.r.t. the coefficients (``g``) and w.r.t. A (``g.GA``)."""
        mu, P = fw.mu, fw.P
        g_alpha = g.wk - fw.pri * g.wk.sum()
        GP = (
            g.GP
            - (g.Glin[:, :, None] * mu[:, None, :] + mu[:, :, None] * g.Glin[:, None, :])
            + g.G0[:, None, None] * (mu[:, :, None] * mu[:, None, :])
        )
        g_mu = 2.0 * np.einsum("kij,kj->ki", P, g.G0[:, None] * mu - g.Glin)
        Gsig = (-0.5 * g.wk_x)[:, None, None] * P - P @ GP @ P
        g_L = 2.0 * Gsig @ fw.L
        if self.objective == "likelihood":
            g_M = self._likelihood_backward(fw, g, W)
        GA = g.GA
        assert GA is not None
        g_B = -(GA + np.swapaxes(GA, 1, 2)) @ fw.B
        g_C = GA - np.swapaxes(GA, 1, 2)
        stack = [g_L, g_B, g_C] + ([g_M] if self.objective == "likelihood" else [])
        grad = np.empty(self.size)
        grad[self.slices["alpha"]] = g_alpha
        grad[self.slices["mu"]] = g_mu.reshape(-1)
        grad[self._tri_start :] = np.stack(stack).reshape(-1)[self._sidx]
        return grad

    def _likelihood_backward(
        self, fw: SimpleNamespace, g: SimpleNamespace, W: np.ndarray
    ) -> np.ndarray:
        """The likelihood's gradient w.r.t. M (returned) and its share of ∂J/∂A (added to
        ``g.GA``), through the joint precision Λ."""
        d, A, Q, QA = self.d, fw.A, fw.Q, fw.QA
        Gxx = g.GLam[:, :d, :d]
        Gxv = g.GLam[:, :d, d:]
        Gvv = g.GLam[:, d:, d:]
        GA_l = 2.0 * (QA @ Gxx - Q @ np.swapaxes(Gxv, 1, 2))
        g.GA = GA_l if g.GA is None else g.GA + GA_l
        AGxv = A @ Gxv
        GQ = A @ Gxx @ np.swapaxes(A, 1, 2) - AGxv - np.swapaxes(AGxv, 1, 2) + Gvv
        GS = (-0.5 * W.sum(axis=1))[:, None, None] * Q - Q @ GQ @ Q
        return 2.0 * GS @ fw.M

    def __call__(self, theta: np.ndarray) -> float:
        return self.value_and_grad(theta)[0]

    def velocities(self, theta: np.ndarray) -> np.ndarray:
        """f(x_i) of the model θ at the training points, shape (n, d) (normalised units),
        by the straightforward route (Cholesky log-densities, explicit sum over k)."""
        p = self.parameters(theta)
        ell = np.log(p["priors"])[:, None] + _log_gauss(self.X, p["means"], p["covariances"])
        h = np.exp(ell - ell.max(axis=0))
        h /= h.sum(axis=0)
        return np.einsum("kn,kij,nj->ni", h, p["a"], self.X)

    def log_likelihoods(self, theta: np.ndarray) -> np.ndarray:
        """log p(x_i, ẋ_i) of the joint mixture (3.2) at the training points, shape (n,), by the
        straightforward route: Σ_ẋx = AΣ, Σ_ẋẋ = AΣAᵀ + S, μ_ẋ = Aμ (3.3).  Likelihood only."""
        p = self.parameters(theta)
        if "s" not in p:
            raise InvalidParameterError(
                "invalid parameter `objective`: log_likelihoods needs objective='likelihood'"
            )
        A, Sg, mu = p["a"], p["covariances"], p["means"]
        K, d = self.K, self.d
        joint = np.empty((K, 2 * d, 2 * d))
        joint[:, :d, :d] = Sg
        joint[:, d:, :d] = A @ Sg
        joint[:, :d, d:] = np.swapaxes(A @ Sg, 1, 2)
        joint[:, d:, d:] = A @ Sg @ np.swapaxes(A, 1, 2) + p["s"]
        m = np.hstack([mu, np.einsum("kij,kj->ki", A, mu)])
        ell = np.log(p["priors"])[:, None] + _log_gauss(np.hstack([self.X, self.V]), m, joint)
        mx = ell.max(axis=0)
        return mx + np.log(np.sum(np.exp(ell - mx), axis=0))

    def _regression_pass(self, h: np.ndarray, A: np.ndarray, XT: np.ndarray, loss: Any):
        """f = Σ_k h_k A_k x at the columns of XT, a loss of it, and the loss's gradients
        w.r.t. A (K, d, d) and w.r.t. ℓ (through the softmax h), shape (K, n)."""
        K, d = self.K, self.d
        n = XT.shape[1]
        Zt = np.einsum("kn,dn->kdn", h, XT).reshape(K * d, n)  # rows h_k x_j
        Amat = np.swapaxes(A, 0, 1).reshape(d, K * d)
        F = Amat @ Zt  # (d, n) = f(x_n)
        J, G = loss(F)
        GA = np.swapaxes((G @ Zt.T).reshape(d, K, d), 0, 1)
        g = np.einsum("kdn,dn->kn", (Amat.T @ G).reshape(K, d, n), XT)  # ∂J/∂h
        W = h * (g - np.sum(h * g, axis=0))
        return J, G, GA, W

    def _loss_rate(self, F: np.ndarray) -> tuple[float, np.ndarray]:
        r"""Convergence regulariser R = (μ/m) Σ_j (far_j max(0, λ_j − ρ_j)/λ_j)² at the rate points
        u_j, with ρ_j = −u_jᵀf(u_j)/‖u_j‖² the contraction rate of V = ½‖x‖² there and
        λ_j = λ·``rate_scale``_j."""
        mu_w = self.rate_weight
        lam = self.min_rate * self._rate_scale
        m = F.shape[1]
        rho = -np.sum(self._UT * F, axis=0) * self._inv_u2
        sl = np.maximum(lam - rho, 0.0) * self._far / lam
        c = mu_w / m
        return float(c * np.sum(sl * sl)), (2.0 * c * sl / lam * self._inv_u2) * self._UT

    def _loss_mse(self, F: np.ndarray) -> tuple[float, np.ndarray]:
        E = F - self._VT
        wE = self.weights * E
        return float(np.sum(wE * E)), 2.0 * wE

    def _loss_error(self, F: np.ndarray) -> tuple[float, np.ndarray]:
        r, q, tau, eta = 0.6, 0.4, self.tau, 1e-12
        nf = np.sqrt(np.sum(F * F, axis=0))
        den = 1.0 / (nf + eta)
        vf = np.sum(self._vhat * F, axis=0)
        one_c = 1.0 - vf * den
        D = F - self._VT
        m = np.sum(D * D, axis=0) * self._inv_v2
        e = np.sqrt(r * one_c * one_c + q * m + tau * tau)
        # ∂c/∂f = v̂/(‖f‖+η) − (v̂·f) f /(‖f‖ (‖f‖+η)²)
        dc = self._vhat * den - (vf * den * den / np.maximum(nf, 1e-300)) * F
        coef = self.weights / e
        G = coef * (q * self._inv_v2 * D - r * one_c * dc)
        return float(np.dot(self.weights, e) - tau), G
