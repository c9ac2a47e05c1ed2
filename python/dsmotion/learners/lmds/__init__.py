"""LMDS: locally modulated dynamical systems, learned by Gaussian-process regression.

A base system ``ẋ = f(x)`` (any fitted :class:`dsmotion.DynamicalSystem`: linear, SEDS, diffeomorphic,
…) is reshaped by a state-dependent matrix (Kronander, Khansari & Billard, "Incremental motion learning
with locally modulated dynamical systems", *Robotics and Autonomous Systems* 70, 2015, and IROS 2015;
Ahonen 2018, Sec. 3.3, Eq. 3.55–3.63)::

    ẋ = M(x) f(x),    M(x) = (1 + κ(x)) R(x),

whose parameters are the outputs of one zero-mean GP ``ξ(x)`` with a squared-exponential kernel shared
by its outputs. The evaluator is the Rust core's :class:`dsmotion.LMDSModel` (docs/math.md §7); this
module computes the modulation data, selects the GP training points, fits the kernel
hyperparameters, and adds demonstrations incrementally.

The package, one concept per module:

=================  =============================================================================
``targets``        modulation targets (:func:`modulation_data`) and the rotations they stand for
``selection``      candidates (thin → order) and the selection rules (sparse, all, average)
``hyper``          kernel hyperparameters (start, bounds, marginal-likelihood fit), overshoot guard
``modulation``     one fit of the modulation over a fixed base, and its record (:class:`LMDSResult`)
``learner``        :class:`LMDS`: base fit, modulation, convergence check and repair
``update``         incremental learning (:func:`update`)
``params``         the learner's parameter table
=================  =============================================================================

Modulation data at a demonstration point ``(x, ẋ)`` with ``f = f(x)``:

* 2-D (kind ``"angle"``): the signed angle from ``f`` to ``ẋ``,
  ``φ = atan2(f₁ẋ₂ − f₂ẋ₁, f·ẋ)``, made continuous along each demonstration with ``numpy.unwrap``
  and shifted by a multiple of 2π so that its median lies within π of the current model's
  prediction (0 for a fresh fit, the zero-mean prior);
* 3-D, Remark 3.57: the axis ``v = f × ẋ/‖f × ẋ‖`` (3.58) and the angle
  ``γ = arccos(f·ẋ/(‖f‖‖ẋ‖))`` (3.59, computed as ``atan2(‖f × ẋ‖, f·ẋ)``), learned either as the
  compact axis-angle ``ω = γ v`` (kind ``"axis_angle"``, continuous, and ``ω → 0`` gives ``R → I``)
  or as the thesis's four outputs ``[v, γ]`` (kind ``"axis_gamma"``, Eq. 3.61–3.62);
* optionally (``learn_speed=True``; the thesis leaves it out, and so does the default) the speed
  factor ``κ = ‖ẋ‖/‖f‖ − 1``, clipped to ``[κ_min, κ_max]``.

Locality and stability (see docs/lmds.md): the GP mean decays to 0 — so ``M → I`` — away from the
training points; the core forces ``M = I`` in the ball ``‖x − x*‖ ≤ goal_radius`` (with a smoothstep
blend of width ``blend_width`` beyond it), so the goal keeps the base's local asymptotic stability, and
``κ ≥ κ_min > −1`` keeps ``M`` full rank, so no equilibrium other than the base's can appear.

Data selection (``selection``):

* ``"sparse"`` (default): the error-driven rule of Kronander et al. (2015): the demonstration points
  are visited in order (by default interleaved across the demonstrations by phase) and one is added
  to the GP only where the current model's velocity error — the angle between ``M(x) f(x)`` and
  ``ẋ``, or the relative speed error — exceeds a threshold and the GP is not already certain there.
  The GP posterior at every candidate is updated in O(N P) per addition (rank-one Cholesky
  extension, :class:`~dsmotion.learners._gp.SequentialGP`). If the cap ``max_points`` is reached before
  the first pass is through, the thresholds are raised and the pass restarts, so that the points
  cover all the data; leftover budget is then spent at lower thresholds;
* ``"average"``: the thesis's heuristic (Sec. 3.3.3): ``n_average`` points evenly spaced in arc length
  on the time-averaged demonstration;
* ``"all"``: every usable point, thinned evenly to at most ``max_points``.

Hyperparameters ``(ℓ, σ_f², σ_n²)`` are fixed by the user or fitted by maximising the log marginal
likelihood of the shared-kernel, multi-output GP (Rasmussen & Williams 2006, Eq. 2.30 and 5.9;
:mod:`dsmotion.learners._gp`) with L-BFGS-B over log-hyperparameters, the length scales bounded to
``[min_length_scale, max_length_scale]`` times the bounding-box diagonal and the noise-to-signal
ratio ``σ_n²/σ_f²`` to at most ``max_noise_ratio``. An overshoot guard then raises the noise variance
while the GP mean's rotation angle anywhere in the box 1.5× the data exceeds ``max_overshoot`` times
the largest target angle (a nearly noise-free GP can extrapolate to huge angles next to steep data).

Incremental learning: :meth:`LMDS.update` / :func:`update` add new demonstrations to a fitted model
without retraining the base and without changing the hyperparameters; the result is a new model and
differs from the old one only where the new points' posterior correlations reach.
"""

from __future__ import annotations

from .learner import LMDS, unwrap
from .modulation import FrameBase, LMDSResult, single_threaded_blas
from .params import DEFAULT_MAX_POINTS, ORDERS, SELECTIONS
from .selection import SelectionOptions, sparse_select
from .targets import KINDS, ModulationData, modulation_data
from .update import update

__all__ = [
    "DEFAULT_MAX_POINTS",
    "KINDS",
    "LMDS",
    "ORDERS",
    "SELECTIONS",
    "FrameBase",
    "LMDSResult",
    "ModulationData",
    "SelectionOptions",
    "modulation_data",
    "single_threaded_blas",
    "sparse_select",
    "unwrap",
    "update",
]
