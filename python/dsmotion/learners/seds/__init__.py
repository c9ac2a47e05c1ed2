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

The package's modules, one concept each: :mod:`.objective` (J and its gradient),
:mod:`.features` (its linear algebra), :mod:`.training` (subsampled points, regulariser points),
:mod:`.init` (initial guesses), :mod:`.fitting` (restarts, L-BFGS-B, BIC), :mod:`.repair`
(convergence check and repair), :mod:`.frame` (normalised coordinates, shared with LMDS),
:mod:`.schedule` (the candidates' threads, the optional coarse phase), :mod:`.result` and
:mod:`.learner` (:class:`SEDS`).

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

from dsmotion.learners.seds.features import _log_gauss, _psd_factor
from dsmotion.learners.seds.fitting import KFit, _blas_single_thread, minimize_lbfgs, model_from
from dsmotion.learners.seds.frame import (
    LEARNER_TRIM,
    _check_limit_options,
    _demo_check,
    _demo_reach,
    _prepared,
    _speed_limit,
    _speed_limited,
)
from dsmotion.learners.seds.init import (
    _arc_fractions,
    _parameters_from_responsibilities,
    _split_responsibilities,
)
from dsmotion.learners.seds.learner import INITIALISATIONS, SEDS
from dsmotion.learners.seds.objective import OBJECTIVES, RatePoints, SEDSObjective
from dsmotion.learners.seds.result import SEDSResult
from dsmotion.learners.seds.training import RateSpec, TrainingSet

__all__ = [
    "INITIALISATIONS",
    "LEARNER_TRIM",
    "OBJECTIVES",
    "SEDS",
    "KFit",
    "RatePoints",
    "RateSpec",
    "SEDSObjective",
    "SEDSResult",
    "TrainingSet",
    "minimize_lbfgs",
    "model_from",
]

# names other modules and the tests import (kept stable across the package split)
_SHARED = (
    _arc_fractions,
    _blas_single_thread,
    _check_limit_options,
    _demo_check,
    _demo_reach,
    _log_gauss,
    _parameters_from_responsibilities,
    _prepared,
    _psd_factor,
    _speed_limit,
    _speed_limited,
    _split_responsibilities,
)
