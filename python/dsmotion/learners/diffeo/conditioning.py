"""The chain's conditioning at the goal: :func:`goal_condition` and :class:`ConditioningWarning`.

Near the goal the diffeomorphic DS f(x) = −S⁻¹ J_Φ(y) B y (Ahonen 2018, Eq. 3.32) is linear only
while the latent point y = Φ⁻¹(S(x − x*)) stays within the translations' widths, i.e. within
about σ_min(J_Φ(0)) of the goal in the scaled coordinates z = S(x − x*). A chain whose
J_Φ(0) = ∏_j J_ψj(o_j) (the product along the origin's images o_j = ψ_{j−1}∘…∘ψ_1(0), each
factor I + v_j ∇k_j(o_j)ᵀ) has a large condition number squeezes that regime: on the unseen
recording ``spiral_2d`` (1.5 turns into the goal, ``benches/unseen_cases.py``) the greedy matching
winds the straight source line round the goal with ~90 translations centred within a third of
the extent of it, each factor's condition number 1.5–2.8, and the product reaches 4.8·10⁵
(σ_min 2.8·10⁻⁵ of the extent). The model is still globally asymptotically stable (Theorem
3.30 needs only invertibility), but its field about the goal is a thin shear: the user is told.

**The bound** (:class:`OriginBound`, ``Diffeomorphic(goal_condition_bound=3e3)``). The greedy
matching tracks the origin's image o_j and J_j = J_ψj(o_j) J_{j−1} as it adds translations; a
translation whose J_j would have a condition number above the bound has its vector halved
(ρ‖v‖ only falls, so the invertibility bound 3.43 still holds; its kernel at the curve does not
depend on v) until it is within the bound, and after :data:`MAX_HALVINGS` halvings the matching
stops there. The Φ(0) correction adds a translation with k = 1 and ∇k = 0 at the origin's image,
so J_Φ(0) of the final heuristic chain is that of the greedy one. On ``spiral_2d`` the bound at
10³ leaves the matching error as it was (largest 0.496 → 0.50 of the extent, RMS 0.224 → 0.222:
a straight line deformed cannot follow the turns either way) and brings the condition number
from 4.8·10⁵ to 10³; on spirals of 2 and 3 turns the RMS error falls (0.40 → 0.32,
0.61 → 0.49).

On the 30 LASA shapes the largest condition number is 442 (``diffeo``, GShape; 93 refined,
PShape), so the bound 10³ never acts there (the chains are those without it, bit for bit) and
:data:`GOAL_CONDITION_LIMIT` = 10⁴, the warning's threshold for the final chain (the refinement
can raise it again), leaves them alone.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

__all__ = [
    "GOAL_CONDITION_BOUND",
    "GOAL_CONDITION_LIMIT",
    "MAX_HALVINGS",
    "ConditioningWarning",
    "OriginBound",
    "goal_condition",
    "warn_conditioning",
]

#: Condition number of J_Φ(0) above which the fit warns.
GOAL_CONDITION_LIMIT = 1e4
#: Default bound of the greedy matching on the condition number of J_Φ(0).
GOAL_CONDITION_BOUND = 3e3
#: Halvings of a translation's vector before the bound stops the matching.
MAX_HALVINGS = 10


class OriginBound:
    """The greedy matching's bound on cond J_Φ(0) (module docstring): the origin's image and
    the Jacobian there, updated translation by translation (NumPy; d × d SVDs)."""

    def __init__(self, d: int, bound: float) -> None:
        self.o = np.zeros(d)
        self.J = np.eye(d)
        self.bound = float(bound)
        self.halvings = 0

    def limit(self, p: np.ndarray, v: np.ndarray, rho: float) -> np.ndarray | None:
        """The translation's vector, halved until cond J_Φ(0) stays within the bound (the state
        moved past it), or None when :data:`MAX_HALVINGS` halvings are not enough."""
        q = self.o - p
        r2 = rho * rho
        ko = math.exp(-r2 * float(q @ q))
        g = (-2.0 * r2 * ko) * q
        for _ in range(MAX_HALVINGS + 1):
            Jn = self.J + np.outer(v, g @ self.J)
            if np.linalg.cond(Jn) <= self.bound:
                self.o = self.o + ko * v
                self.J = Jn
                return v
            v = 0.5 * v
            self.halvings += 1
        return None


class ConditioningWarning(UserWarning):
    """The fitted chain's Jacobian at the goal is ill-conditioned (its condition number is above
    :data:`GOAL_CONDITION_LIMIT`): the model is stable, but its field is linear only very close to
    the goal and shears strongly about it. The message names the condition number."""


def goal_condition(chain) -> tuple[float, float]:
    """The condition number (2-norm, σ_max/σ_min) of the core chain's J_Φ(0) and its smallest
    singular value σ_min (scaled units); (inf, 0) when J_Φ(0) is singular or not finite."""
    J = np.asarray(chain.jacobian(np.zeros(chain.dim)), dtype=np.float64)
    if not np.all(np.isfinite(J)):
        return float("inf"), 0.0
    sv = np.linalg.svd(J, compute_uv=False)
    return (float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")), float(sv[-1])


def warn_conditioning(cond: float, smin: float, n_translations: int, stacklevel: int = 2) -> None:
    """A :class:`ConditioningWarning` when ``cond`` is above :data:`GOAL_CONDITION_LIMIT`."""
    if not cond > GOAL_CONDITION_LIMIT:
        return
    warnings.warn(
        f"Diffeomorphic: the learnt chain ({n_translations} translations) is ill-conditioned at "
        f"the goal: its Jacobian there has condition number {cond:.3g} (above "
        f"{GOAL_CONDITION_LIMIT:.0e}; smallest singular value {smin:.2g}), so the field is "
        f"linear only within about {smin:.1g} of the data's extent around the goal and shears "
        "strongly about it. The model is still stable. This happens when the demonstrations wind "
        "round the goal (a spiral), which a deformed straight-line system can follow only with a "
        "violent distortion; a learner with rotation ('seds', 'lmds') fits such motions better.",
        ConditioningWarning,
        stacklevel=stacklevel + 1,
    )
