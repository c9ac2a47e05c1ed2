r"""Diffeomorphic dynamical systems: fast diffeomorphic matching and a cosine refinement.

The model (Ahonen 2018, Def. 3.28 and Eq. 3.32, after Perrin & Schlehüser-Caissier
2016) is the linear system ẏ = −c y pulled back through a diffeomorphism Φ made of
local translations (Def. 3.33, 3.39) and a diagonal scaling S::

    z = S (x − x*),   y = Φ⁻¹(z),   f(x) = −S⁻¹ J_Φ(y) c y          (DiffeomorphicDS, base B = c I)

Its Lyapunov function V(x) = ½‖Φ⁻¹(S(x − x*))‖² decreases along every trajectory, so
the system is globally asymptotically stable at x* for *any* chain whose
translations satisfy ρ‖v‖ < e^{1/2}/√2 (3.43) and Φ(0) = 0 (3.54).  Both are
enforced by construction here: every translation is built with ρ‖v‖ ≤ μ e^{1/2}/√2
for a safety factor μ < 1, and a final translation puts Φ(0) exactly at 0.

Training (:class:`Diffeomorphic`)

0. *Preparation* (:func:`dsmotion.learners._prepare.prepare`): rest trimming, ends bent onto the
   common goal; then everything below works on normalised data, (x − x*)/L and ẋ/L with L the data's
   extent, so every tolerance and hyperparameter is relative to the data and the model commutes
   with a change of unit.  Noisy recordings (position noise above 3e-4 of the extent) are smoothed
   over 10 % of their duration (:func:`.curves.denoised`).
1. *Mean curve.* Every demonstration is resampled to ``n_points`` samples
   (:func:`dsmotion.data.preprocess.resample`, by arc length by default) and the
   samples are averaged; the goal is moved to the origin and each dimension scaled
   by S (``scaling``) so that the data have about unit size.  The mean curve is
   bent so that it ends exactly at the origin.
2. *Source.* The straight line from the mean curve's start to 0 with the same time
   law: s_i = (1 − τ_i) x_start, τ_i the mean curve's normalised arc length
   (``time_law="arc_length"``) or normalised mean time (``"time"``).
3. *Fast diffeomorphic matching* (Perrin & Schlehüser-Caissier 2016; Ahonen 2018,
   Sec. 3.2.4): greedy translations at the point of largest error, v = β·error,
   ρ by a bounded one-dimensional search under ρ‖v‖ ≤ μ e^{1/2}/√2, β and μ on
   linear schedules, early stop when the curves match (:func:`.fdm.greedy_match`).
4. *Φ(0) = 0* (3.54): a translation centred at c = Φ(0) with v = −c maps c to 0
   exactly (its kernel is 1 there), with ρ chosen to disturb the matched curve least
   (:func:`.fdm.zero_correction`).
5. *Time scaling.* The base rate c is chosen so that the reproduction along the
   mean curve covers 99 % of the path in the demonstrations' mean time to do so:
   along the source, y(t) = e^{−ct} y_start passes the point of time-law fraction τ
   at t = −ln(1 − τ)/c, so c = −ln(1 − τ_m)/t̄_m at the sample m where τ first
   reaches 0.99 (t̄_m: mean time of the demonstrations at that sample).
6. *Refinement* (``refine=True``, Ahonen 2018, Remark 3.51): all translation
   parameters are optimised by L-BFGS to maximise the mean cosine between f and
   the demonstrated velocities over a subsample of *all* demonstrations, with
   ρ_j = μ_r B σ(s_j)/‖v_j‖ (so 3.53 holds with margin μ_r for every iterate),
   a penalty λ‖Φ(0)‖², a hand-written reverse-mode gradient
   (:class:`.objective.CosineObjective`), and the exact Φ(0) = 0 correction afterwards.
   The refined chain is kept only if it raises the subsample's mean cosine.
7. *Speed* (``speed=``, Def. 2.18): ``"learned"`` (default) wraps it in
   :class:`dsmotion.SpeedModulatedDS` with a Gaussian process of the demonstrated
   speed ‖ẋ‖ along the demonstrations (a floor keeps it moving away from the data,
   tanh braking stops it at the goal); ``"constant"`` uses the demonstrations'
   mean speed with the same braking; ``None`` keeps the diffeomorphic DS's own
   speed (time-scaled as in 5).  Speed modulation keeps V a Lyapunov function
   (Theorem 2.21).
8. *Speed limit and acceptance*: the model is wrapped in :class:`dsmotion.SpeedLimitedDS`
   (``speed_limit_factor`` × the demonstrations' peak speed, a positive scaling of f that keeps V)
   and checked (:mod:`dsmotion.learners.acceptance`; ``result_.accepted``, a
   :class:`~dsmotion.errors.FitWarning` when it fails).

Modules
-------
:mod:`.learner` the learner; :mod:`.curves` the mean curve and its checks; :mod:`.fdm` the greedy
matching and Φ(0) = 0; :mod:`.objective` the cosine objective and its gradient; :mod:`.refine` the
refinement; :mod:`.conditioning` the chain's conditioning at the goal; :mod:`.speed` the speed
profile; :mod:`.result` the diagnostics.

References
----------
* N. Perrin, P. Schlehüser-Caissier, "Fast diffeomorphic matching to learn globally
  asymptotically stable nonlinear dynamical systems", *Systems & Control Letters* 96, 2016.
* J. Ahonen, *Learning dynamical systems from demonstrations*, MSc thesis, 2018,
  Sec. 2.5 (Def. 2.18), Sec. 3.2 (Eq. 3.32–3.54, Remark 3.51).
"""

from __future__ import annotations

from .conditioning import GOAL_CONDITION_LIMIT, ConditioningWarning
from .curves import NOISE_FRACTION, NOISE_WINDOW_FRACTION, CurveWarning
from .learner import Diffeomorphic
from .result import DiffeoResult
from .speed import BRAKE_FRACTION, SPEED_FLOOR_FRACTION, SPEED_OPTIONS

__all__ = [
    "BRAKE_FRACTION",
    "GOAL_CONDITION_LIMIT",
    "NOISE_FRACTION",
    "NOISE_WINDOW_FRACTION",
    "SPEED_FLOOR_FRACTION",
    "SPEED_OPTIONS",
    "ConditioningWarning",
    "CurveWarning",
    "DiffeoResult",
    "Diffeomorphic",
]
