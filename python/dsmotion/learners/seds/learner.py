r"""SEDS: Stable Estimator of Dynamical Systems (Khansari-Zadeh & Billard 2011; Ahonen 2018, Sec. 3.1).

The model is the Gaussian-mixture regression

.. math:: \dot x = f(x) = \sum_{k=1}^K h_k(x)\,A_k\,(x - x^*),\qquad
          h_k(x) = \frac{\pi_k\,\mathcal N(x;\mu_k,\Sigma_k)}{\sum_i \pi_i\,\mathcal N(x;\mu_i,\Sigma_i)}

(thesis Eq. 3.5–3.6, Def. 3.10), globally asymptotically stable when every
A_k + A_kᵀ is negative definite (Theorem 3.7, V(x) = ½‖x − x*‖²).  Training
minimises one of three objectives under the constraints (3.18):

* ``"likelihood"``: the negative log-likelihood of the joint mixture (Def. 3.15, Eq. 3.16);
* ``"mse"``: the mean squared velocity error (T-RO 2011, Eq. 16–17);
* ``"seds_error"`` (default): the paper's evaluation measure ē (T-RO 2011, Eq. 23), smoothed.

The constraints hold by construction of an *unconstrained* parametrisation (below), so
L-BFGS-B with analytic gradients does the work (``docs/seds.md`` has the measurements behind
this choice and the defaults).  Two additions keep the *time* to reach the goal bounded, which
stability alone does not (a component can contract arbitrarily slowly): a penalty on slow
contraction at points of the bounding box away from the data, and a check after training
that integrates random starts and, where some are too slow, adds their paths to that penalty
and optimises further (:class:`SEDS`, ``check_convergence``).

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
* S. M. Khansari-Zadeh, A. Billard, "Learning control Lyapunov function to ensure stability
  of dynamical system-based robot reaching motions", *RAS* 62(6), 2014 (swept error area).
* D. C. Liu, J. Nocedal, "On the limited memory BFGS method for large scale
  optimization", *Math. Programming* 45, 1989.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import minimize

from dsmotion.core import SEDSModel, SpeedLimitedDS
from dsmotion.data.demonstrations import Demonstrations, Trajectory
from dsmotion.errors import (
    DemonstrationError,
    InvalidInputError,
    InvalidParameterError,
    NotFittedError,
)
from dsmotion.learners._convergence import box_starts, reach_goal
from dsmotion.learners._gmm import fit_gmm
from dsmotion.learners._prepare import data_scale, peak_speed, prepare
from dsmotion.learners.acceptance import check_acceptance, finish_fit, motion_durations

__all__ = ["INITIALISATIONS", "OBJECTIVES", "SEDS", "SEDSObjective", "SEDSResult"]

#: Accepted values of ``objective``.
OBJECTIVES = ("likelihood", "mse", "seds_error")
#: Accepted values of ``init``.
INITIALISATIONS = ("mixed", "em", "split")

_LOG_2PI = float(np.log(2.0 * np.pi))

#: Grid of the normalised coordinates: every number that enters a fit in normalised units is
#: rounded to a multiple of 2⁻²⁰ (about 1e-6 of the data's extent).  The same demonstrations in
#: metres and in millimetres differ there by a few ulps (1000 is not a power of two), and an
#: optimiser that runs for hundreds of iterations amplifies an ulp into a different local
#: optimum (measured: 13 % median field difference on 3-D reaches); on the grid both units give
#: the same bits unless a value lies within ~1e-14 of a grid midpoint.
_GRID = float(2**20)


def _quantize(a: Any) -> np.ndarray:
    """``a`` rounded to the grid :data:`_GRID` (see there)."""
    return np.round(np.asarray(a, dtype=np.float64) * _GRID) / _GRID


class _Frame:
    r"""The learners' normalised coordinates: x' = (x − x*)/s, ẋ' = ẋ/s, time unchanged, with s
    the data's extent (:func:`~dsmotion.learners._prepare.data_scale`), both rounded to the grid.

    A model fitted on :meth:`demos` maps back exactly: positions and means x = s x' + x*,
    covariances s² Σ', length scales s ℓ', and the slopes A (1/time) unchanged."""

    def __init__(self, demos: Demonstrations) -> None:
        self.goal = np.array(demos.goal, dtype=np.float64)
        self.scale = data_scale(demos)

    def positions(self, X: Any) -> np.ndarray:
        return _quantize((np.asarray(X, dtype=np.float64) - self.goal) / self.scale)

    def velocities(self, V: Any) -> np.ndarray:
        return _quantize(np.asarray(V, dtype=np.float64) / self.scale)

    def demos(self, demos: Demonstrations) -> Demonstrations:
        """``demos`` in normalised coordinates (goal at the origin)."""
        trs = [
            Trajectory(
                tr.times, self.positions(tr.positions), self.velocities(tr.velocities), tr.label
            )
            for tr in demos
        ]
        return Demonstrations(trs, goal=np.zeros(demos.dim), goal_tolerance=np.inf)


def _speed_limit(demos: Demonstrations, factor: float | None) -> float | None:
    """``factor`` × the demonstrations' peak speed (:func:`~dsmotion.learners._prepare.peak_speed`
    of the demonstrations as given, before any trimming: the speed the acceptance check compares
    with), or None when ``factor`` is None."""
    return None if factor is None else float(factor) * peak_speed(demos)


def _speed_limited(model: Any, max_speed: float | None) -> Any:
    """``model`` wrapped in :class:`~dsmotion.SpeedLimitedDS` (interfaces §3), or ``model`` itself
    when ``max_speed`` is None."""
    return model if max_speed is None else SpeedLimitedDS(model, max_speed)


def _finish_fit(learner: Any, model: Any, demos: Demonstrations) -> None:
    """:func:`dsmotion.learners.acceptance.finish_fit`, except for a base fitted by LMDS (which
    checks its own final model)."""
    if not getattr(learner, "_skip_acceptance", False):
        finish_fit(learner, model, demos)


def _demo_check(frame: _Frame, raw: Demonstrations) -> tuple[np.ndarray, np.ndarray]:
    """Starts (normalised) and time steps of the learners' own demo-start check: the
    demonstrations' first samples, as the acceptance check takes them, and 1/400 of each one's
    motion duration (:func:`~dsmotion.learners.acceptance.motion_durations`); :func:`_demo_reach`
    integrates 800 steps, the acceptance criterion's 2 × the duration."""
    return frame.positions(raw.starts()), motion_durations(raw) / 400.0


def _demo_reach(model: Any, starts: np.ndarray, dts: np.ndarray, goal: np.ndarray, tol: float):
    """:func:`~dsmotion.learners._convergence.reach_goal` from every demonstration start for 800
    steps of its own ``dt`` (2 × its motion duration).  Returns (reached, samples of the failed)."""
    reached, samples = [], []
    for x0, dt in zip(starts, dts):
        r, smp = reach_goal(model, x0[None, :], goal, tol, float(dt), 800, n_samples=8)
        reached.append(bool(r[0]))
        samples.append(smp)
    return np.array(reached), np.concatenate(samples, axis=0)


#: What ``trim_rest=True`` trims in SEDS and LMDS: the rests at both ends (speed below 5 % of
#: the demonstration's peak, :data:`~dsmotion.learners._prepare.TRIM_DEFAULTS`), but not the start's
#: acceleration phase.  Dropping it too (the shared default's start threshold of 20 %) makes the
#: field fast where the demonstrations start slowly: on LASA (6 shapes) SEDS's ē rose from 0.148
#: to 0.220 (CShape 0.184 → 0.380), and the reaches of the realistic suite arrive from their
#: starts within 2× the motion's duration either way.
LEARNER_TRIM: dict[str, Any] = {"start_relative_threshold": None}


def _prepared(demos: Demonstrations, trim_rest: bool | dict[str, Any]) -> Demonstrations:
    """:func:`~dsmotion.learners._prepare.prepare` with ``trim_rest=True`` meaning
    :data:`LEARNER_TRIM` (a dict is passed on as it is)."""
    on = isinstance(trim_rest, (bool, np.bool_)) and bool(trim_rest)
    opt = dict(LEARNER_TRIM) if on else trim_rest
    return prepare(demos, trim_rest=opt)


def _check_limit_options(trim_rest: Any, speed_limit_factor: Any) -> None:
    if not isinstance(trim_rest, (bool, np.bool_, dict)):
        raise InvalidParameterError(
            f"invalid parameter `trim_rest`: {trim_rest!r} (expected True, False or a dict of "
            "dsmotion.data.preprocess.trim_rest options)"
        )
    if speed_limit_factor is not None:
        v = speed_limit_factor
        number = isinstance(v, (int, float, np.integer, np.floating))
        if isinstance(v, (bool, np.bool_)) or not number or not (math.isfinite(v) and v > 0):
            raise InvalidParameterError(
                f"invalid parameter `speed_limit_factor`: {v!r} (must be a positive finite number "
                "or None)"
            )


# ---------------------------------------------------------------------------------------------
# the objective and its gradient
# ---------------------------------------------------------------------------------------------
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
        The margins ε_A, ε_Σ, ε_S of the parametrisation (module docstring).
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
        n, d, K = self.n, self.d, self.K
        self._XT = np.ascontiguousarray(self.X.T)
        self._VT = np.ascontiguousarray(self.V.T)
        self._nv = np.sqrt(np.sum(self._VT * self._VT, axis=0))
        w = (
            np.full(n, 1.0)
            if weights is None
            else np.asarray(weights, dtype=np.float64).reshape(n).copy()
        )
        if objective == "seds_error":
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
        # --- features: products z_i z_j (i <= j), x, 1 with z = x (regression) or [x; ẋ] (likelihood)
        Z = np.hstack([self.X, self.V]) if objective == "likelihood" else self.X
        D = Z.shape[1]
        self._D = D
        iu = np.triu_indices(D)
        self._nq = len(iu[0])
        self._quad_mult = np.where(iu[0] == iu[1], 1.0, 2.0)
        self._iu_flat = iu[0] * D + iu[1]
        sym = np.empty((D, D), dtype=np.intp)
        sym[iu] = np.arange(self._nq)
        sym[(iu[1], iu[0])] = np.arange(self._nq)
        self._sym_idx = sym
        self._Phi = np.ascontiguousarray(
            np.vstack([(Z[:, iu[0]] * Z[:, iu[1]]).T, self._XT, np.ones((1, n))])
        )
        self._PhiT = np.ascontiguousarray(self._Phi.T)
        # --- parameter layout
        self._tril = np.tril_indices(d)
        self._stril = np.tril_indices(d, -1)
        t, s = len(self._tril[0]), len(self._stril[0])
        names = ["L", "B", "C"] + (["M"] if objective == "likelihood" else [])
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
        self._eye = np.eye(d)
        self._const = 0.5 * D * _LOG_2PI
        # --- convergence regulariser at the rate points u_j (x-only features)
        self.min_rate, self.rate_weight = float(min_rate), float(rate_weight)
        U = (
            None
            if rate_points is None
            else np.asarray(rate_points, dtype=np.float64).reshape(-1, d)
        )
        if U is not None and (U.shape[0] == 0 or not (self.rate_weight > 0 and self.min_rate > 0)):
            U = None
        self._U = U
        iux = np.triu_indices(d)
        self._nqx = len(iux[0])
        self._iu_flat_x = iux[0] * d + iux[1]
        self._quad_mult_x = np.where(iux[0] == iux[1], 1.0, 2.0)
        symx = np.empty((d, d), dtype=np.intp)
        symx[iux] = np.arange(self._nqx)
        symx[(iux[1], iux[0])] = np.arange(self._nqx)
        self._sym_idx_x = symx
        if U is not None:
            self._UT = np.ascontiguousarray(U.T)
            self._inv_u2 = 1.0 / np.sum(U * U, axis=1)
            self._far = (
                np.ones(len(U))
                if far is None
                else np.asarray(far, dtype=np.float64).reshape(len(U))
            )
            self._rate_scale = (
                np.ones(len(U))
                if rate_scale is None
                else np.asarray(rate_scale, dtype=np.float64).reshape(len(U))
            )
            self._PhiU = np.ascontiguousarray(
                np.vstack([(U[:, iux[0]] * U[:, iux[1]]).T, self._UT, np.ones((1, len(U)))])
            )
            self._PhiUT = np.ascontiguousarray(self._PhiU.T)

    # --- packing -----------------------------------------------------------------------------
    def _tris(self, theta: np.ndarray) -> np.ndarray:
        return np.append(theta, 0.0)[self._gidx]

    def unpack(self, theta: np.ndarray) -> dict[str, np.ndarray]:
        """The raw blocks of θ as arrays: alpha (K,), mu (K,d), L, B, C, M (K,d,d) (M absent unless likelihood)."""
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
        J, grad, _ = self._evaluate(theta, None)
        return J, grad

    def value_and_grad_free_a(
        self, theta: np.ndarray, a: np.ndarray
    ) -> tuple[float, np.ndarray, np.ndarray]:
        """J, ∇_θJ and ∂J/∂A (K, d, d) with the slopes A given directly (the B, C blocks of θ are
        ignored and their gradient entries are meaningless).  For solvers that keep A_k as a free
        matrix and impose A_k + A_kᵀ ≺ 0 as a constraint (the comparison in ``benches/seds_lasa.py``)."""
        J, grad, GA = self._evaluate(theta, np.asarray(a, dtype=np.float64))
        return J, grad, GA

    def _evaluate(self, theta: np.ndarray, a_free: np.ndarray | None):
        theta = np.asarray(theta, dtype=np.float64)
        K, d = self.K, self.d
        T = self._tris(theta)
        L, B, C = T[0], T[1], T[2]
        alpha = theta[self.slices["alpha"]]
        mu = theta[self.slices["mu"]].reshape(K, d)
        al = alpha - np.max(alpha)
        pri = np.exp(al)
        pri /= pri.sum()
        sig = self._gram(L, self.eps_sigma)
        P = np.linalg.inv(sig)
        P = 0.5 * (P + np.swapaxes(P, 1, 2))
        logdet_x = np.linalg.slogdet(sig)[1]
        logdet = logdet_x
        A = self._a(B, C) if a_free is None else a_free
        Pmu = np.einsum("kij,kj->ki", P, mu)
        if self.objective == "likelihood":
            M = T[3]
            S = self._gram(M, self.eps_s)
            Q = np.linalg.inv(S)
            Q = 0.5 * (Q + np.swapaxes(Q, 1, 2))
            logdet = logdet + np.linalg.slogdet(S)[1]
            QA = Q @ A
            At = np.swapaxes(A, 1, 2)
            Lam = np.empty((K, 2 * d, 2 * d))
            Lam[:, :d, :d] = P + At @ QA
            Lam[:, :d, d:] = -np.swapaxes(QA, 1, 2)
            Lam[:, d:, :d] = -QA
            Lam[:, d:, d:] = Q
        else:
            Lam = P
        coef = np.empty((K, self._Phi.shape[0]))
        nq = self._nq
        coef[:, :nq] = Lam.reshape(K, -1)[:, self._iu_flat] * self._quad_mult
        coef[:, nq : nq + d] = -2.0 * Pmu
        coef[:, -1] = np.sum(Pmu * mu, axis=1)
        ell = (np.log(pri) - 0.5 * logdet - self._const)[:, None] - 0.5 * (coef @ self._Phi)
        mx = np.max(ell, axis=0)
        ex = np.exp(ell - mx)
        tot = ex.sum(axis=0)
        h = ex / tot  # (K, n) posterior of the components
        if self.objective == "likelihood":
            J = -float(np.dot(self.weights, mx + np.log(tot)))
            W = h * (-self.weights)  # ∂J/∂ℓ
            GA = None
        else:
            J, G, GA, W = self._regression_pass(
                h, A, self._XT, self._loss_mse if self.objective == "mse" else self._loss_error
            )
        # --- backward through ℓ
        wk = W.sum(axis=1)
        Gc = (-0.5 * W) @ self._PhiT  # ∂J/∂coef
        GLam = Gc[:, :nq][:, self._sym_idx]  # symmetric gradient w.r.t. Λ
        Glin = Gc[:, nq : nq + d]
        G0 = Gc[:, -1]
        Gxx = GLam[:, :d, :d]
        GP = Gxx
        wk_x = wk
        if self._U is not None:
            # convergence regulariser: the same mixture at the rate points, x-marginal only
            coef_u = np.empty((K, self._PhiU.shape[0]))
            nqx = self._nqx
            coef_u[:, :nqx] = P.reshape(K, -1)[:, self._iu_flat_x] * self._quad_mult_x
            coef_u[:, nqx : nqx + d] = coef[:, nq : nq + d]
            coef_u[:, -1] = coef[:, -1]
            ell_u = (np.log(pri) - 0.5 * logdet_x)[:, None] - 0.5 * (coef_u @ self._PhiU)
            ex_u = np.exp(ell_u - np.max(ell_u, axis=0))
            h_u = ex_u / ex_u.sum(axis=0)
            Jp, _, GA_u, W_u = self._regression_pass(h_u, A, self._UT, self._loss_rate)
            J += Jp
            GA = GA_u if GA is None else GA + GA_u
            wk_u = W_u.sum(axis=1)
            wk = wk + wk_u
            wk_x = wk_x + wk_u
            Gc_u = (-0.5 * W_u) @ self._PhiUT
            GP = GP + Gc_u[:, :nqx][:, self._sym_idx_x]
            Glin = Glin + Gc_u[:, nqx : nqx + d]
            G0 = G0 + Gc_u[:, -1]
        g_alpha = wk - pri * wk.sum()
        GP = (
            GP
            - (Glin[:, :, None] * mu[:, None, :] + mu[:, :, None] * Glin[:, None, :])
            + G0[:, None, None] * (mu[:, :, None] * mu[:, None, :])
        )
        g_mu = 2.0 * np.einsum("kij,kj->ki", P, G0[:, None] * mu - Glin)
        Gsig = (-0.5 * wk_x)[:, None, None] * P - P @ GP @ P
        g_L = 2.0 * Gsig @ L
        if self.objective == "likelihood":
            Gxv = GLam[:, :d, d:]
            Gvv = GLam[:, d:, d:]
            GA_l = 2.0 * (QA @ Gxx - Q @ np.swapaxes(Gxv, 1, 2))
            GA = GA_l if GA is None else GA + GA_l
            AGxv = A @ Gxv
            GQ = A @ Gxx @ np.swapaxes(A, 1, 2) - AGxv - np.swapaxes(AGxv, 1, 2) + Gvv
            GS = (-0.5 * W.sum(axis=1))[:, None, None] * Q - Q @ GQ @ Q
            g_M = 2.0 * GS @ M
        assert GA is not None
        g_B = -(GA + np.swapaxes(GA, 1, 2)) @ B
        g_C = GA - np.swapaxes(GA, 1, 2)
        stack = [g_L, g_B, g_C] + ([g_M] if self.objective == "likelihood" else [])
        grad = np.empty(self.size)
        grad[self.slices["alpha"]] = g_alpha
        grad[self.slices["mu"]] = g_mu.reshape(-1)
        grad[self._tri_start :] = np.stack(stack).reshape(-1)[self._sidx]
        return J, grad, GA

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

    def _regression_pass(self, h: np.ndarray, A: np.ndarray, XT: np.ndarray, loss):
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


def _log_gauss(X: np.ndarray, means: np.ndarray, covs: np.ndarray) -> np.ndarray:
    """log N(x_n; μ_k, Σ_k), shape (K, n) (straightforward Cholesky form)."""
    d = X.shape[1]
    ch = np.linalg.cholesky(covs)
    E = X[None, :, :] - means[:, None, :]
    Z = np.linalg.solve(ch, np.swapaxes(E, 1, 2))
    logdet = 2.0 * np.sum(np.log(np.diagonal(ch, axis1=1, axis2=2)), axis=1)
    return -0.5 * (d * _LOG_2PI + logdet[:, None] + np.sum(Z * Z, axis=1))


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
    Svx = (
        np.matmul(np.swapaxes(V[None, :, :] * resp[:, :, None], 1, 2), X[None, :, :])
        / safe[:, None, None]
    )
    A = np.swapaxes(np.linalg.solve(Sxx, np.swapaxes(Svx, 1, 2)), 1, 2)  # Svx Sxx⁻¹ (Sxx symmetric)
    sym = 0.5 * (A + np.swapaxes(A, 1, 2))
    w, U = np.linalg.eigh(sym)
    sym = (U * np.minimum(w, -margin)[:, None, :]) @ np.swapaxes(U, 1, 2)
    A = sym + 0.5 * (A - np.swapaxes(A, 1, 2))
    R = V[None, :, :] - np.matmul(X[None, :, :], np.swapaxes(A, 1, 2))
    s = np.matmul(np.swapaxes(R * resp[:, :, None], 1, 2), R) / safe[:, None, None] + reg * eye
    return {"priors": priors, "means": means, "covariances": covs, "a": A, "s": s}


def _split_responsibilities(
    fractions: list[np.ndarray], K: int, cuts: list[np.ndarray] | None = None
) -> np.ndarray:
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
    objective_value: float  #: J of the kept solution (normalised units, regulariser included)
    n_components: int
    n_parameters: int  #: free parameters of the chosen model
    n_iter: int  #: L-BFGS iterations spent on the kept solution (screening and repairs included)
    n_evaluations: int  #: objective/gradient evaluations over all restarts and repairs
    n_restarts: int
    restart_values: list[float]  #: J of every initial guess after screening
    restart_inits: list[str]
    best_restart: int
    converged: bool  #: L-BFGS-B reported success on its last run
    message: str
    train_time_s: float  #: wall time of ``fit`` (all restarts, all K for BIC, the check)
    cpu_time_s: float  #: CPU time of ``fit`` in this process
    n_train_points: int
    subsample: int  #: block length of the subsampling
    position_scale: float  #: s_x (data units)
    velocity_scale: float  #: s_v (data units)
    bic: dict[int, float] | None = None  #: BIC per K when ``n_components="bic"``
    #: the internal convergence check: repair rounds used, fraction of its starts that reached the goal
    convergence_check: dict[str, Any] = field(default_factory=dict)
    seed: int = 0
    data_scale: float = 1.0  #: s of the normalised coordinates (the data's extent, data units)
    #: the ``trim_rest`` option of the kept fit (``LEARNER_TRIM``, or ``True`` when the check's
    #: repair refitted with the shared default trimming)
    trim_rest: Any = None
    #: the acceptance check (:mod:`dsmotion.learners.acceptance`) passed
    accepted: bool | None = None
    #: its report (``AcceptanceReport``)
    acceptance: Any = None
    #: J of the kept solution without the convergence regulariser (the data term alone)
    data_objective_value: float | None = None
    #: fits tried (``n_candidates`` seeds when the first needed repairs, plus the refit with
    #: the acceleration phase trimmed when none of them was accepted)
    n_candidates: int = 1

    def as_dict(self) -> dict[str, Any]:
        """JSON-able copy (BIC keys as strings)."""
        out = asdict(self)
        if self.bic is not None:
            out["bic"] = {str(k): float(v) for k, v in self.bic.items()}
        return out


def _blas_single_thread() -> contextlib.AbstractContextManager[Any]:
    """Limit BLAS to one thread while training, when ``threadpoolctl`` is installed.

    SciPy >= 1.15's L-BFGS-B calls BLAS level-1 routines on short vectors every iteration;
    with a multi-threaded OpenBLAS each call pays a thread wake-up, which made a fit ~10×
    slower here (scipy/scipy#22438, #23191).  The objective's own arrays are too small to
    gain from threads either.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - optional
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def _number(name: str, v: Any, positive: bool) -> float:
    ok = not isinstance(v, (bool, np.bool_)) and isinstance(
        v, (int, float, np.integer, np.floating)
    )
    if not (ok and math.isfinite(v) and (v > 0 if positive else v >= 0)):
        what = "a positive finite number" if positive else "a finite number >= 0"
        raise InvalidParameterError(f"invalid parameter `{name}`: {v!r} (must be {what})")
    return float(v)


def _integer(name: str, v: Any, lo: int) -> int:
    if not _is_int(v) or v < lo:
        raise InvalidParameterError(f"invalid parameter `{name}`: {v!r} (must be an int >= {lo})")
    return int(v)


class SEDS:
    r"""Learn a SEDS model (thesis Def. 3.10) from demonstrations.

    ``SEDS(**options).fit(demos)`` returns a :class:`dsmotion.SEDSModel` (evaluated by the Rust
    core, which refuses any A_k with A_k + A_kᵀ not negative definite).  Every option has a
    default tuned on the 26 single-pattern LASA shapes (``docs/seds.md``).

    Parameters
    ----------
    n_components : int or "bic"
        Number of Gaussians K (>= 1), or ``"bic"`` to pick K in ``k_range`` by the Bayesian
        information criterion −2 log L + p log n of the trained model.  With
        ``objective="likelihood"`` L is the joint likelihood and p = K(1 + 2d + 2d²) − 1
        (thesis 3.19); the regression objectives do not model ẋ's spread, so their L is that of
        Gaussian residuals, n·d·log(MSE/d) + p log n with p = K(1 + 2d + d(d+1)/2) − 1.
    objective : {"seds_error", "likelihood", "mse"}
        ``"likelihood"``: the negative mean log-likelihood of the joint density (thesis Eq. 3.16,
        Def. 3.15).  ``"mse"``: the mean squared velocity error (T-RO 2011, Eq. 16).
        ``"seds_error"`` (default): the paper's own error measure ē (T-RO 2011, Eq. 23: direction
        and *relative* speed error per point), smoothed at 0; it is the only one of the three
        that reaches ē <= 0.19 on LASA (see ``docs/seds.md``).  All three are minimised under
        the same constraints (3.18), by construction.
    n_restarts : int
        Number of initial guesses (the first is the arc-length split unless ``init="em"``).
        Each is optimised for ``screen_iter`` iterations; the best continues to ``max_iter``.
    max_iter : int
        L-BFGS iteration cap of the kept solution.
    seed : int
        Seed of every random choice (EM seeding, split jitter, regulariser and check points).
    subsample : int or "auto"
        Block length ``step`` of the subsampling (``_training_data``): every demonstration is
        cut into blocks of ``step`` samples, each represented by its middle sample with weight
        ``step``, except blocks holding a slow sample (below ``slow_fraction`` × the demo's
        median speed), which are kept whole with weight 1.  ``"auto"``: the smallest step that
        leaves about ``max_points`` blocks (LASA: 7 × 1000 samples → step 7, ≈ 1200 points).
    init : {"mixed", "em", "split"}
        Initial guesses.  ``"em"``: EM on the joint [x, ẋ] data (k-means++ seeds, one per
        restart).  ``"split"``: each demonstration cut into K pieces of equal arc length, piece
        k of all demonstrations giving component k (the thesis's alternative, Sec. 3.1.2);
        further restarts jitter the cuts.  ``"mixed"``: the split first, then EM seeds.
        Component parameters come from weighted moments and a least-squares A_k projected onto
        the constraint set (:func:`_parameters_from_responsibilities`).
    k_range : (int, int)
        Inclusive range of K searched when ``n_components="bic"``.
    tol : float
        ``ftol`` of L-BFGS-B (relative decrease of J).
    screen_iter : int
        Iterations each restart gets before the best is chosen.
    max_points : int
        Target of ``subsample="auto"``.
    slow_fraction : float
        Threshold of the slow samples kept at full resolution (0 disables).
    eps_a : float
        ε_A (normalised units): A_k + A_kᵀ ≼ −2ε_A (s_v/s_x) I in data units, a floor under the
        contraction rate of V = ½‖x − x*‖² everywhere.
    reg : float
        Covariance ridge of the initialisation (EM and initial guesses), normalised units.
    eps_sigma, eps_s : float
        ε_Σ and ε_S, floors of Σ_k and S_k (normalised units); they keep every covariance
        positive definite on collinear or duplicated data.
    min_rate : float
        λ of the convergence regulariser, in units of 1/(mean demonstration duration): the
        contraction rate asked of the model at the rate points (``SEDSObjective``).
    rate_weight : float
        μ, the regulariser's weight (0 disables it).
    n_rate_points : int
        Rate points drawn uniformly in the 1.5× bounding box (the box of
        :func:`dsmotion.metrics.convergence_rate`).
    rate_exclusion : float
        Rate points closer than this fraction of the box diagonal to a training point or to the
        goal do not count: near the data the data decide.
    n_goal_rate_points, goal_rate_radius : int, float
        Further rate points about the goal, in random directions at log-uniform distances from
        0.05 to 1 × ``goal_rate_radius`` × box diagonal (0 points disables them); they always
        count.  The demonstrations all arrive from about one direction, and nothing else asks
        for a rate across it: without them, a SEDS model of a simulated-Panda pattern contracted at
        0.06 s⁻¹ across the approach (ε_A's floor) against 4 s⁻¹ along it, and a reproduction
        took 13.5 s to close the last 5 mm.  Along the approach the data's rate is far above λ
        and the hinge is inactive.
    extra_rate_points : array_like of shape (m, d), optional
        More regulariser points, in data units, that always count: places where a user (or
        :class:`~dsmotion.learners.lmds.LMDS`'s convergence check, which steers flows where the
        base's own check does not go) found the model slow.
    check_convergence : bool
        After training, integrate ``n_check`` random starts of the 1.5× box for
        ``check_horizon`` × the longest demonstration's duration; if some do not reach the goal
        (1 % of the diagonal), add points of their paths to the regulariser and optimise
        further (at most ``max_repairs`` rounds of ``repair_iter`` iterations).
        The check also reproduces every demonstration from its own start for twice its
        duration (the acceptance criterion of :mod:`dsmotion.learners.acceptance`, goal within 1 %
        of the data's extent); a reproduction that does not arrive adds its path the same way.
    n_check, check_horizon, max_repairs, repair_iter
        See ``check_convergence``.
    n_candidates : int
        When the first fit needed repair rounds of the check (each trades accuracy for
        arrival) or fails the acceptance check, fit again with the seeds ``seed + 1``, …,
        ``seed + n_candidates − 1`` (other initial guesses, regulariser and check points) and
        keep, among the fits that pass the acceptance check, the one with the lowest training
        objective without the regulariser (``result_.data_objective_value``).  When none
        passes and ``trim_rest=True``, a last fit drops the acceleration phase too (shared
        default trimming).  1 disables the extra seeds.
    trim_rest : bool or dict
        Data preparation (:func:`dsmotion.learners._prepare.prepare`): ``True`` trims the rests at
        both ends (:data:`LEARNER_TRIM`: not the start's acceleration phase), ``False`` keeps the
        data as given, a dict passes options to :func:`dsmotion.data.preprocess.trim_rest` (over
        the shared defaults).  Demonstrations whose
        ends differ a little are bent onto the common goal either way.
    speed_limit_factor : float or None
        The returned model is :class:`~dsmotion.SpeedLimitedDS` over the SEDS model, with
        ``max_speed`` this factor times the demonstrations' peak speed
        (:func:`~dsmotion.learners._prepare.peak_speed`); None returns the bare
        :class:`~dsmotion.SEDSModel`.  Far from the data a SEDS field grows linearly with the
        distance (f ≈ A_k (x − x*) of the widest component), which the data do not constrain.

    Every length (tolerances, regulariser points, covariance floors) is relative to the data's
    extent: training runs in the coordinates (x − x*)/s of :class:`_Frame`, so a fit in millimetres
    is the fit in metres up to the unit.

    Attributes (after :meth:`fit`)
    ------------------------------
    model_ : SpeedLimitedDS or SEDSModel
        The returned model.
    seds_model_ : SEDSModel
        The SEDS model inside it (data units).
    result_ : SEDSResult
        Diagnostics, with ``accepted`` and ``acceptance``
        (:func:`dsmotion.learners.acceptance.finish_fit`).
    metadata_ : dict
        JSON-able training summary for model files.

    Raises
    ------
    InvalidParameterError
        Any option of the wrong type or out of range (the message names it).

    Examples
    --------
    >>> from dsmotion.data import load_lasa
    >>> model = SEDS().fit(load_lasa("Angle"))        # doctest: +SKIP
    >>> SEDS(n_components=6, objective="likelihood")  # doctest: +ELLIPSIS
    SEDS(n_components=6, objective='likelihood', ...)
    """

    def __init__(
        self,
        n_components: int | str = 16,
        objective: str = "seds_error",
        n_restarts: int = 2,
        max_iter: int = 400,
        seed: int = 0,
        subsample: int | str = "auto",
        init: str = "mixed",
        k_range: tuple[int, int] = (1, 16),
        tol: float = 1e-9,
        screen_iter: int = 50,
        max_points: int = 1000,
        slow_fraction: float = 0.2,
        eps_a: float = 1e-2,
        reg: float = 1e-3,
        eps_sigma: float = 1e-4,
        eps_s: float = 1e-4,
        min_rate: float = 2.0,
        rate_weight: float = 1.0,
        n_rate_points: int = 400,
        rate_exclusion: float = 0.1,
        n_goal_rate_points: int = 64,
        goal_rate_radius: float = 0.03,
        extra_rate_points: Any = None,
        check_convergence: bool = True,
        n_check: int = 500,
        check_horizon: float = 4.0,
        max_repairs: int = 3,
        repair_iter: int = 150,
        n_candidates: int = 3,
        trim_rest: bool | dict[str, Any] = True,
        speed_limit_factor: float | None = 1.25,
    ) -> None:
        _check_limit_options(trim_rest, speed_limit_factor)
        self.trim_rest = trim_rest
        self.speed_limit_factor = speed_limit_factor
        if isinstance(n_components, str):
            if n_components != "bic":
                raise InvalidParameterError(
                    f"invalid parameter `n_components`: {n_components!r} (must be a positive int or 'bic')"
                )
            self.n_components: int | str = "bic"
        else:
            if not _is_int(n_components) or n_components < 1:
                raise InvalidParameterError(
                    f"invalid parameter `n_components`: {n_components!r} (must be a positive int or 'bic')"
                )
            self.n_components = int(n_components)
        if not isinstance(objective, str) or objective not in OBJECTIVES:
            raise InvalidParameterError(
                f"invalid parameter `objective`: {objective!r} (must be one of {OBJECTIVES})"
            )
        if not isinstance(init, str) or init not in INITIALISATIONS:
            raise InvalidParameterError(
                f"invalid parameter `init`: {init!r} (must be one of {INITIALISATIONS})"
            )
        self.objective = objective
        self.init = init
        self.n_restarts = _integer("n_restarts", n_restarts, 1)
        self.max_iter = _integer("max_iter", max_iter, 1)
        self.screen_iter = _integer("screen_iter", screen_iter, 1)
        self.max_points = _integer("max_points", max_points, 2)
        self.seed = _integer("seed", seed, 0)
        if isinstance(subsample, str):
            if subsample != "auto":
                raise InvalidParameterError(
                    f"invalid parameter `subsample`: {subsample!r} (must be an int >= 1 or 'auto')"
                )
            self.subsample: int | str = "auto"
        else:
            self.subsample = _integer("subsample", subsample, 1)
        try:
            k_lo, k_hi = k_range
        except (TypeError, ValueError):
            raise InvalidParameterError(
                f"invalid parameter `k_range`: {k_range!r} (must be a pair (k_min, k_max))"
            ) from None
        if not (_is_int(k_lo) and _is_int(k_hi) and 1 <= k_lo <= k_hi):
            raise InvalidParameterError(
                f"invalid parameter `k_range`: {k_range!r} (must be ints with 1 <= k_min <= k_max)"
            )
        self.k_range = (int(k_lo), int(k_hi))
        self.tol = _number("tol", tol, True)
        self.slow_fraction = _number("slow_fraction", slow_fraction, False)
        self.eps_a = _number("eps_a", eps_a, True)
        self.reg = _number("reg", reg, True)
        self.eps_sigma = _number("eps_sigma", eps_sigma, True)
        self.eps_s = _number("eps_s", eps_s, True)
        if self.reg <= max(self.eps_sigma, self.eps_s):
            raise InvalidParameterError(
                f"invalid parameter `reg`: {reg!r} (must exceed eps_sigma and eps_s, so initial covariances clear their floors)"
            )
        self.min_rate = _number("min_rate", min_rate, False)
        self.rate_weight = _number("rate_weight", rate_weight, False)
        self.n_rate_points = _integer("n_rate_points", n_rate_points, 0)
        self.rate_exclusion = _number("rate_exclusion", rate_exclusion, False)
        self.n_goal_rate_points = _integer("n_goal_rate_points", n_goal_rate_points, 0)
        self.goal_rate_radius = _number("goal_rate_radius", goal_rate_radius, True)
        if extra_rate_points is None:
            self.extra_rate_points = None
        else:
            try:
                E = np.array(extra_rate_points, dtype=np.float64, ndmin=2)
            except (TypeError, ValueError):
                E = None
            if E is None or E.ndim != 2 or E.shape[0] == 0 or not np.all(np.isfinite(E)):
                raise InvalidParameterError(
                    "invalid parameter `extra_rate_points`: expected a non-empty (m, d) array of finite positions"
                )
            self.extra_rate_points = E
        if not isinstance(check_convergence, (bool, np.bool_)):
            raise InvalidParameterError(
                f"invalid parameter `check_convergence`: {check_convergence!r} (must be a bool)"
            )
        self.check_convergence = bool(check_convergence)
        self.n_check = _integer("n_check", n_check, 1)
        self.check_horizon = _number("check_horizon", check_horizon, True)
        self.max_repairs = _integer("max_repairs", max_repairs, 0)
        self.repair_iter = _integer("repair_iter", repair_iter, 1)
        self.n_candidates = _integer("n_candidates", n_candidates, 1)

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
        """JSON-able training summary (method, options that matter, diagnostics)."""
        r = self.result_
        return {
            "method": "seds",
            "objective": r.objective,
            "n_components": r.n_components,
            "n_parameters": r.n_parameters,
            "objective_value": r.objective_value,
            "n_iter": r.n_iter,
            "n_restarts": r.n_restarts,
            "best_restart": r.best_restart,
            "init": self.init,
            "converged": r.converged,
            "train_time_s": r.train_time_s,
            "cpu_time_s": r.cpu_time_s,
            "n_train_points": r.n_train_points,
            "subsample": r.subsample,
            "position_scale": r.position_scale,
            "velocity_scale": r.velocity_scale,
            "seed": r.seed,
            "max_iter": self.max_iter,
            "eps_a": self.eps_a,
            "n_goal_rate_points": self.n_goal_rate_points,
            "goal_rate_radius": self.goal_rate_radius,
            "n_extra_rate_points": 0
            if self.extra_rate_points is None
            else int(self.extra_rate_points.shape[0]),
            "bic": None if r.bic is None else {str(k): float(v) for k, v in r.bic.items()},
            "convergence_check": dict(r.convergence_check),
            "n_candidates": r.n_candidates,
            "data_objective_value": r.data_objective_value,
        }

    def fit(self, demonstrations: Demonstrations | Trajectory) -> SEDSModel | SpeedLimitedDS:
        """Train on ``demonstrations`` and return the model (also ``self.model_``).

        The demonstrations are prepared (``trim_rest``), training happens in the normalised
        coordinates of :class:`_Frame` (goal at the origin, lengths over the data's extent), the
        SEDS model is mapped back to data units and wrapped in the speed limit
        (``speed_limit_factor``).  The acceptance check of :mod:`dsmotion.learners.acceptance` runs
        last; a failure that the convergence repair could not remove is a
        :class:`~dsmotion.errors.FitWarning`, with ``result_.accepted`` False.

        Returns
        -------
        SpeedLimitedDS or SEDSModel
            The speed-limited SEDS model (the bare :class:`~dsmotion.SEDSModel` with
            ``speed_limit_factor=None``); its goal is the demonstrations' goal.

        Raises
        ------
        InvalidInputError
            ``demonstrations`` is not a Demonstrations or a Trajectory.
        DemonstrationError
            No motion in the data (every position the same, or every velocity zero).
        InvalidParameterError
            ``n_components`` (or all of ``k_range``) asks for more components than the data
            support: fewer than 2 distinct training points per component.
        """
        t0, c0 = time.perf_counter(), time.process_time()
        raw = self._as_demos(demonstrations)
        on = isinstance(self.trim_rest, (bool, np.bool_)) and bool(self.trim_rest)
        v_max = _speed_limit(raw, self.speed_limit_factor)
        trim = dict(LEARNER_TRIM) if on else self.trim_rest
        cands = [self._candidate(raw, trim, v_max, self.seed)]
        if self.check_convergence and (cands[0]["rounds"] > 0 or not cands[0]["accepted"]):
            # the first fit needed the check's repairs (each costs accuracy) or still fails the
            # acceptance check: further initial guesses, the best accepted one by the training
            # objective wins (docs/seds.md §9, "Candidates")
            cands += [
                self._candidate(raw, trim, v_max, self.seed + j)
                for j in range(1, self.n_candidates)
            ]
        accepted = [c for c in cands if c["accepted"]]
        if not accepted and on and self.check_convergence:
            # last repair: the demonstrations' slow starts (kept by LEARNER_TRIM) can make the
            # field crawl where one demonstration's start lies on another's early path; the
            # shared default trimming also drops the acceleration phase (below 20 % of the peak)
            cands.append(self._candidate(raw, True, v_max, self.seed))
            accepted = [c for c in cands if c["accepted"]]
        if accepted:
            best = min(accepted, key=lambda c: c["data_value"])
        else:
            best = max(cands, key=lambda c: c["score"])  # first of the best scores
        self._seds_model, self._result, self._fit_params = best["state"]
        model = _speed_limited(self._seds_model, v_max)
        self._model = model
        r = self._result
        r.n_candidates = len(cands)
        _finish_fit(self, model, raw)
        r.train_time_s = time.perf_counter() - t0
        r.cpu_time_s = time.process_time() - c0
        return model

    def _candidate(
        self, raw: Demonstrations, trim: bool | dict[str, Any], v_max: float | None, seed: int
    ) -> dict[str, Any]:
        """:meth:`_fit_prepared` with ``seed``, and the acceptance check of its model."""
        score, state = self._fit_prepared(raw, trim, v_max, seed)
        r = state[1]
        ok = bool(check_acceptance(_speed_limited(state[0], v_max), raw).accepted)
        return {
            "score": score,
            "state": state,
            "accepted": ok,
            "rounds": int(r.convergence_check.get("rounds", 0)),
            "data_value": float(r.data_objective_value),
        }

    def _fit_prepared(
        self,
        raw: Demonstrations,
        trim: bool | dict[str, Any],
        v_max: float | None,
        seed: int | None = None,
    ):
        """One fit on ``prepare(raw, trim_rest=trim)`` with ``seed`` (default ``self.seed``):
        returns the score (fraction of the check's demo-start reproductions and box starts that
        arrive) and (model, result, parameters)."""
        self._run_seed = self.seed if seed is None else int(seed)
        demos = prepare(raw, trim_rest=trim)
        frame = _Frame(demos)
        self._vmax_n = None if v_max is None else float(_quantize(v_max / frame.scale))
        self._demo_starts_n, self._demo_dt = _demo_check(frame, raw)
        extra = None
        if self.extra_rate_points is not None:
            if self.extra_rate_points.shape[1] != demos.dim:
                raise InvalidParameterError(
                    f"invalid parameter `extra_rate_points`: {self.extra_rate_points.shape[1]}-D "
                    f"points for {demos.dim}-D demonstrations"
                )
            extra = frame.positions(self.extra_rate_points)
        with _blas_single_thread():
            model_n, sx, sv = self._fit(frame.demos(demos), extra)
        s = frame.scale
        seds = self._model_from(self._fit_params, sx * s, sv * s, frame.goal)
        r = self._result
        r.position_scale, r.velocity_scale, r.data_scale = sx * s, sv * s, s
        r.trim_rest = trim
        c = r.convergence_check
        score = tuple(
            1.0 if c.get(k) is None else float(c[k]) for k in ("demo_starts_reached", "reached")
        )
        return score, (seds, r, self._fit_params)

    @property
    def seds_model_(self) -> SEDSModel:
        """The SEDS model inside ``model_`` (data units)."""
        try:
            return self._seds_model
        except AttributeError:
            raise NotFittedError("SEDS.seds_model_ is only available after fit()") from None

    # --- internals ------------------------------------------------------------------------------
    def _fit(
        self, demos: Demonstrations, extra: np.ndarray | None
    ) -> tuple[SEDSModel, float, float]:
        """The fit in normalised coordinates (``demos`` from :meth:`_Frame.demos`, goal 0,
        ``extra`` the extra rate points there).  Returns the model there and s_x, s_v."""
        goal = np.asarray(demos.goal, dtype=np.float64)
        X, V, W, segments, step = self._training_data(demos, goal)
        n, d = X.shape
        sx = float(np.sqrt(np.mean((X - X.mean(axis=0)) ** 2)))
        sv = float(np.sqrt(np.mean(V**2)))
        if not sx > 0:
            raise DemonstrationError(
                "the demonstrations have no extent: every training position is the same point"
            )
        if not sv > 0:
            raise DemonstrationError(
                "the demonstrations do not move: every training velocity is zero"
            )
        Xn, Vn = X / sx, V / sv
        ctx = {
            "X": Xn,
            "V": Vn,
            "w": W,
            "segs": [seg / sx for seg in segments],
            "rate": self._rate_points(demos, goal, Xn, sx, sv, extra),
        }
        n_distinct = int(np.unique(np.round(np.hstack([Xn, Vn]), 12), axis=0).shape[0])
        k_max_data = n_distinct // 2
        ss = np.random.SeedSequence(self._run_seed)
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
            best: tuple[int, dict[str, Any]] | None = None
            for K, ssk in zip(range(lo, hi + 1), ss.spawn(hi - lo + 1)):
                fit = self._fit_k(ctx, K, ssk)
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
                    f"the demonstrations give {n_distinct} (subsample step {step}); lower n_components or subsample"
                )
            fit = self._fit_k(ctx, K, ss)
        model = self._model_from(fit["params"], sx, sv, goal)
        check: dict[str, Any] = {"rounds": 0, "reached": None, "n_starts": 0}
        if self.check_convergence:
            model, check = self._check_and_repair(fit, model, demos, goal, sx, sv)
        t = (
            2 * d * (d + 1) // 2
            + d * (d - 1) // 2
            + (d * (d + 1) // 2 if self.objective == "likelihood" else 0)
        )
        self._fit_params = fit["params"]
        pr: SEDSObjective = fit["problem"]
        data_value = float(
            SEDSObjective(
                pr.X,
                pr.V,
                pr.K,
                pr.objective,
                weights=pr.weights,
                eps_a=pr.eps_a,
                eps_sigma=pr.eps_sigma,
                eps_s=pr.eps_s,
                tau=pr.tau,
            )(fit["theta"])
        )
        self._result = SEDSResult(
            objective=self.objective,
            objective_value=float(fit["value"]),
            n_components=K,
            n_parameters=K * (1 + d + t),
            n_iter=fit["n_iter"],
            n_evaluations=fit["n_eval"],
            n_restarts=len(fit["values"]),
            restart_values=[float(v) for v in fit["values"]],
            restart_inits=fit["inits"],
            best_restart=fit["best"],
            converged=fit["converged"],
            message=fit["message"],
            train_time_s=0.0,
            cpu_time_s=0.0,
            n_train_points=n,
            subsample=step,
            position_scale=sx,
            velocity_scale=sv,
            bic=bic,
            convergence_check=check,
            seed=self._run_seed,
            data_objective_value=data_value,
        )
        return model, sx, sv

    @staticmethod
    def _model_from(
        params: dict[str, np.ndarray], sx: float, sv: float, goal: np.ndarray
    ) -> SEDSModel:
        """The core model in data units: μ = s_x μ' + x*, Σ = s_x² Σ', A = (s_v/s_x) A'."""
        return SEDSModel(
            params["priors"],
            sx * params["means"] + goal,
            sx * sx * params["covariances"],
            (sv / sx) * params["a"],
            goal,
        )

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
        """Goal-centred training points with weights that make weighted means estimate the
        means over all the demonstrations' samples.

        Each demonstration is cut into blocks of ``step`` consecutive samples.  A block holding
        a *slow* sample (speed below ``slow_fraction`` × the demonstration's median speed: the
        start from rest, the arrival) is kept whole, each sample with weight 1; any other block
        is represented by its middle sample with weight equal to the block's length.  The
        relative error of ē varies fastest at the slow samples, which is where a plain
        every-``step``-th subsample estimates the full-data objective worst.

        Returns
        -------
        X, V : ndarray, shape (n, d)
        w : ndarray, shape (n,)
            Weights summing to 1.
        segments : list of ndarray
            The kept points of each demonstration, in order (for the split initialisation).
        step : int
        """
        total = sum(tr.n_points for tr in demos)
        step = (
            max(1, -(-total // self.max_points))
            if self.subsample == "auto"
            else int(self.subsample)
        )
        xs, vs, ws, segs = [], [], [], []
        for tr in demos:
            P = np.asarray(tr.positions, dtype=np.float64) - goal
            Vt = np.asarray(tr.velocities, dtype=np.float64)
            T = P.shape[0]
            speed = np.linalg.norm(Vt, axis=1)
            if self.slow_fraction > 0 and step > 1:
                slow = speed < self.slow_fraction * float(np.median(speed))
            else:
                slow = np.zeros(T, dtype=bool)
            starts = np.arange(0, T, step)
            ends = np.minimum(starts + step, T)
            has_slow = np.add.reduceat(slow.astype(np.int64), starts) > 0
            idx: list[np.ndarray] = []
            wts: list[np.ndarray] = []
            for b0, b1, sl in zip(starts, ends, has_slow):
                if sl:
                    idx.append(np.arange(b0, b1))
                    wts.append(np.ones(b1 - b0))
                else:
                    idx.append(np.array([(b0 + b1 - 1) // 2]))
                    wts.append(np.array([float(b1 - b0)]))
            ii = np.concatenate(idx)
            xs.append(P[ii])
            vs.append(Vt[ii])
            ws.append(np.concatenate(wts))
            segs.append(P[ii])
        X, V, w = np.concatenate(xs), np.concatenate(vs), np.concatenate(ws)
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(V))):
            raise DemonstrationError(
                "the demonstrations contain NaN or Inf positions or velocities"
            )
        return X, V, w / w.sum(), segs, step

    def _box(self, demos: Demonstrations):
        lo, hi = demos.bounding_box()
        diag = float(np.linalg.norm(hi - lo))
        return 0.5 * (lo + hi), 0.75 * (hi - lo), diag

    def _rate_points(
        self,
        demos: Demonstrations,
        goal: np.ndarray,
        Xn: np.ndarray,
        sx: float,
        sv: float,
        E: np.ndarray | None = None,
    ):
        """Rate points of the regulariser (normalised units), λ' (normalised rate) and the mask.

        Uniform in the demonstrations' bounding box scaled 1.5× about its centre; a point counts
        (mask 1) when it is farther than ``rate_exclusion`` × diagonal from every training point;
        points that close to the goal are dropped."""
        duration = float(np.mean(demos.durations()))
        lam = self.min_rate / duration * sx / sv if duration > 0 else 0.0
        if (
            (self.n_rate_points == 0 and self.n_goal_rate_points == 0 and E is None)
            or self.rate_weight == 0
            or lam == 0
        ):
            return None, lam, None
        from scipy.spatial import cKDTree

        centre, half, diag = self._box(demos)
        half = np.maximum(half, 0.05 * diag)  # a flat box (collinear data) still gets a volume
        rng = np.random.default_rng(np.random.SeedSequence([self._run_seed, 7]))
        U = (
            centre - goal + half * rng.uniform(-1.0, 1.0, size=(self.n_rate_points, Xn.shape[1]))
        ) / sx
        excl = max(self.rate_exclusion * diag / sx, 1e-12)
        keep = np.linalg.norm(U, axis=1) > excl
        U = U[keep]
        far = (cKDTree(Xn).query(U)[0] > excl).astype(np.float64) if U.shape[0] else np.zeros(0)
        if self.n_goal_rate_points:
            S = rng.standard_normal((self.n_goal_rate_points, Xn.shape[1]))
            r = (
                self.goal_rate_radius
                * diag
                / sx
                * np.exp(rng.uniform(np.log(0.05), 0.0, S.shape[0]))
            )
            S *= (r / np.maximum(np.linalg.norm(S, axis=1), 1e-300))[:, None]
            U, far = np.vstack([U, S]), np.concatenate([far, np.ones(S.shape[0])])
        if E is not None:
            En = (E - goal) / sx
            En = En[np.linalg.norm(En, axis=1) > 1e-12]
            U, far = np.vstack([U, En]), np.concatenate([far, np.ones(En.shape[0])])
        if U.shape[0] == 0:
            return None, lam, None
        return U, lam, far

    def _initial_guesses(
        self, ctx, K: int, ss: np.random.SeedSequence
    ) -> list[tuple[str, dict[str, np.ndarray]]]:
        Xn, Vn, w = ctx["X"], ctx["V"], ctx["w"]
        margin = 2.0 * self.eps_a
        fr = _arc_fractions(ctx["segs"])
        rng = np.random.default_rng(ss)
        out: list[tuple[str, dict[str, np.ndarray]]] = []
        Z = np.hstack([Xn, Vn])
        wn = w * len(w)  # mean 1
        for r in range(self.n_restarts):
            use_split = self.init == "split" or (self.init == "mixed" and r == 0)
            if use_split:
                if r == 0:
                    resp = _split_responsibilities(fr, K)
                    name = "split"
                else:
                    base = np.arange(1, K) / K
                    cuts = [
                        np.sort(np.clip(base + rng.uniform(-0.4, 0.4, K - 1) / K, 0.0, 1.0))
                        for _ in fr
                    ]
                    resp = _split_responsibilities(fr, K, cuts)
                    name = f"split-jitter{r}"
                # a part left empty (very short demonstrations) takes a point from the largest one
                for k in np.flatnonzero(resp.sum(axis=1) == 0):
                    big = int(np.argmax(resp.sum(axis=1)))
                    i = int(np.flatnonzero(resp[big])[0])
                    resp[:, i] = 0.0
                    resp[k, i] = 1.0
            else:
                resp = fit_gmm(Z, K, rng, reg=self.reg, max_iter=100, tol=1e-5).responsibilities
                name = f"em{r}"
            out.append(
                (name, _parameters_from_responsibilities(Xn, Vn, resp * wn, self.reg, margin))
            )
        return out

    def _problem(self, ctx, K: int, rate=None) -> SEDSObjective:
        U, lam, far = ctx["rate"] if rate is None else rate
        return SEDSObjective(
            ctx["X"],
            ctx["V"],
            K,
            self.objective,
            weights=ctx["w"],
            eps_a=self.eps_a,
            eps_sigma=self.eps_sigma,
            eps_s=self.eps_s,
            rate_points=U,
            min_rate=lam,
            rate_weight=self.rate_weight,
            far=far,
        )

    def _minimize(self, prob: SEDSObjective, theta0: np.ndarray, max_iter: int):
        """L-BFGS-B on θ; a non-finite evaluation is reported as a huge value so the line search backs off."""

        def fun(th: np.ndarray) -> tuple[float, np.ndarray]:
            J, g = prob.value_and_grad(th)
            if not (np.isfinite(J) and np.all(np.isfinite(g))):
                return 1e30, np.zeros_like(th)
            return J, g

        res = minimize(
            fun,
            theta0,
            jac=True,
            method="L-BFGS-B",
            options={"maxiter": int(max_iter), "ftol": self.tol, "gtol": 1e-7, "maxcor": 20},
        )
        theta, val = res.x, float(res.fun)
        if not (val < 1e30 and np.all(np.isfinite(theta))):
            theta, val = theta0, float(prob(theta0))
        return theta, val, res

    def _fit_k(self, ctx, K: int, ss: np.random.SeedSequence) -> dict[str, Any]:
        prob = self._problem(ctx, K)
        guesses = self._initial_guesses(ctx, K, ss)
        screen = self.max_iter if len(guesses) == 1 else min(self.screen_iter, self.max_iter)
        runs = []
        n_eval = 0
        for name, p0 in guesses:
            theta0 = prob.blocks_from_parameters(
                p0["priors"], p0["means"], p0["covariances"], p0["a"], p0["s"]
            )
            theta, val, res = self._minimize(prob, theta0, screen)
            n_eval += int(res.nfev)
            runs.append((val, theta, res, name))
        values = [r[0] for r in runs]
        ib = int(np.argmin(values))
        val, theta, res, _ = runs[ib]
        n_iter = int(res.nit)
        if screen < self.max_iter and not res.success:
            theta, val, res = self._minimize(prob, theta, self.max_iter - screen)
            n_eval += int(res.nfev)
            n_iter += int(res.nit)
        return {
            "value": val,
            "theta": theta,
            "n_iter": n_iter,
            "best": ib,
            "converged": bool(res.success),
            "message": str(res.message),
            "values": values,
            "inits": [r[3] for r in runs],
            "n_eval": n_eval,
            "params": prob.parameters(theta),
            "problem": prob,
        }

    def _check_and_repair(self, fit, model, demos, goal, sx, sv):
        """Integrate random starts of the 1.5× bounding box; where some do not reach the goal in
        time, add points of their paths to the convergence regulariser and optimise further.

        The ``n_check`` starts (uniform in the box of :func:`dsmotion.metrics.convergence_rate`,
        own seed, plus ``n_check // 2`` uniform on the box's faces: :func:`box_starts`) are
        integrated by RK4 with the metric's step (5 × longest duration / 2000) for
        ``check_horizon`` × the longest duration (the metric allows 5×), tolerance 1 % of the box
        diagonal.  A repair round adds 8 points of each failed path as rate points that
        must contract at rate λ and continues L-BFGS from the current θ for ``repair_iter``
        iterations.

        The demonstrations' own starts are reproduced too, each for 2 × its motion duration
        (:func:`_demo_check`), tolerance 1 % of the extent: the acceptance criterion.  Both are integrated on the model as returned, i.e.
        under its speed limit.
        """
        limited = _speed_limited(model, self._vmax_n)
        demo_starts, dt_d = self._demo_starts_n, self._demo_dt
        demo_tol = 0.01 * data_scale(demos)
        tol = 0.01 * float(demos.bounding_box_diagonal())
        t_long = float(np.max(demos.durations()))
        dt = 5.0 * t_long / 2000.0
        n_steps = max(1, int(round(self.check_horizon * t_long / dt)))
        rng = np.random.default_rng(np.random.SeedSequence([self._run_seed, 11]))
        starts = box_starts(demos, self.n_check, rng, n_faces=self.n_check // 2)
        prob: SEDSObjective = fit["problem"]
        can_repair = prob.min_rate > 0 and self.rate_weight > 0
        rounds = 0
        while True:
            reached, samples = reach_goal(limited, starts, goal, tol, dt, n_steps, n_samples=8)
            frac = float(np.mean(reached)) if reached.size else 1.0
            d_reached, d_samples = _demo_reach(limited, demo_starts, dt_d, goal, demo_tol)
            if (reached.all() and d_reached.all()) or rounds >= self.max_repairs or not can_repair:
                break
            rounds += 1
            paths = np.vstack([samples.reshape(-1, demos.dim), d_samples.reshape(-1, demos.dim)])
            new = (paths - goal) / sx
            # a reproduction from a demonstration's start that is too slow asks for a rate that
            # doubles with every round (arrival needs ln(r₀/tol)/time, more than λ near the goal)
            n_box, n_demo = (
                samples.shape[0] * samples.shape[1],
                d_samples.shape[0] * d_samples.shape[1],
            )
            scale = np.concatenate([np.ones(n_box), np.full(n_demo, float(2**rounds))])
            keep = np.linalg.norm(new, axis=1) > tol / sx
            new, scale = new[keep], scale[keep]
            d = demos.dim
            U_old = prob._U if prob._U is not None else np.empty((0, d))
            far_old = prob._far if prob._U is not None else np.empty(0)
            scale_old = prob._rate_scale if prob._U is not None else np.empty(0)
            prob = SEDSObjective(
                prob.X,
                prob.V,
                prob.K,
                prob.objective,
                weights=prob.weights,
                eps_a=prob.eps_a,
                eps_sigma=prob.eps_sigma,
                eps_s=prob.eps_s,
                rate_points=np.vstack([U_old, new]),
                min_rate=prob.min_rate,
                rate_weight=self.rate_weight,
                far=np.concatenate([far_old, np.ones(len(new))]),
                rate_scale=np.concatenate([scale_old, scale]),
            )
            theta, val, res = self._minimize(prob, fit["theta"], self.repair_iter)
            fit.update(
                theta=theta,
                value=val,
                params=prob.parameters(theta),
                problem=prob,
                converged=bool(res.success),
                message=str(res.message),
            )
            fit["n_eval"] += int(res.nfev)
            fit["n_iter"] += int(res.nit)
            model = self._model_from(fit["params"], sx, sv, goal)
            limited = _speed_limited(model, self._vmax_n)
        return model, {
            "rounds": rounds,
            "reached": frac,
            "n_starts": int(starts.shape[0]),
            "demo_starts_reached": float(np.mean(d_reached)),
        }

    def _bic(self, fit: dict[str, Any], n: int, d: int, K: int) -> float:
        prob: SEDSObjective = fit["problem"]
        if self.objective == "likelihood":
            p = K * (1 + 2 * d + 2 * d * d) - 1
            nll = -float(np.dot(prob.weights, prob.log_likelihoods(fit["theta"])))
            return float(2.0 * n * nll + p * np.log(n))
        p = K * (1 + 2 * d + d * (d + 1) // 2) - 1
        F = prob.velocities(fit["theta"])
        mse = float(np.dot(prob.weights, np.sum((F - prob.V) ** 2, axis=1))) / d
        return float(n * d * np.log(max(mse, 1e-300)) + p * np.log(n))
