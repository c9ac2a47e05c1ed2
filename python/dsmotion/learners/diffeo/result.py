"""Training diagnostics of the diffeomorphic learner: :class:`DiffeoResult`."""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field, fields
from typing import Any

from dsmotion.learners.acceptance import AcceptanceReport

__all__ = ["DiffeoResult", "json_summary"]


@dataclass
class DiffeoResult:
    """Training diagnostics of :class:`Diffeomorphic` (``learner.result_``).

    Attributes
    ----------
    n_translations : int
        Translations in the final chain (the greedy ones, the refined ones and the
        Φ(0) corrections).
    n_greedy : int
        Greedy iterations performed.
    n_corrections : int
        Translations appended for Φ(0) = 0.
    stopped_early : bool
        The greedy matching met ``tol`` before ``n_translations`` iterations.
    max_error, rms_error : float
        Largest / RMS distance between Φ(source) and the mean curve after matching,
        scaled units (data of about unit size).
    max_error_history : list of float
        Largest error before each greedy iteration (and at the end).
    phi0_residual : float
        ‖Φ(0)‖ of the final chain (scaled units).
    goal_condition, goal_smin : float
        Condition number (2-norm) and smallest singular value (scaled units) of the final
        chain's Jacobian J_Φ(0) at the goal
        (:func:`dsmotion.learners.diffeo.conditioning.goal_condition`); above
        ``GOAL_CONDITION_LIMIT`` the fit warns (:class:`ConditioningWarning`).
    max_bound_ratio : float
        max_j ρ_j‖v_j‖ / (e^{1/2}/√2) of the final chain (< 1).
    base_rate : float
        c of the base ẏ = −c y (1/s).
    scaling : list of float
        Diagonal of S.
    heuristic_seconds, refine_seconds, total_seconds : float
    refined : bool
        Whether the refined chain was kept.
    refine_cosine_before, refine_cosine_after : float or None
        Mean cosine (in [−1, 1]) on the refinement subsample before / after.
    refine_iterations, refine_evaluations : int
    refine_rejected : int
        Trial points L-BFGS proposed outside the valid range (rejected, step shortened).
    refine_message : str
    curve_problems : list of str
        Why the mean curve looks unmatchable (empty if it looks fine).
    speed : str or None
    speed_floor, brake_radius : float or None
        Data units (/ s).
    data_scale : float
        The length the fit was normalised by: the largest side of the bounding box of the
        prepared demonstrations (:func:`dsmotion.learners._prepare.data_scale`).
    peak_speed : float
        The demonstrations' peak speed (:func:`dsmotion.learners._prepare.peak_speed`).
    max_speed : float or None
        v_max of the final :class:`dsmotion.SpeedLimitedDS` (None: no limit).
    accepted : bool or None
        Whether the final model passed the acceptance check (:mod:`dsmotion.learners.acceptance`).
    acceptance : AcceptanceReport or None
    """

    n_translations: int = 0
    n_greedy: int = 0
    n_corrections: int = 0
    stopped_early: bool = False
    max_error: float = float("nan")
    rms_error: float = float("nan")
    max_error_history: list[float] = field(default_factory=list)
    phi0_residual: float = float("nan")
    goal_condition: float = float("nan")
    goal_smin: float = float("nan")
    max_bound_ratio: float = float("nan")
    base_rate: float = 1.0
    scaling: list[float] = field(default_factory=list)
    heuristic_seconds: float = 0.0
    refine_seconds: float = 0.0
    total_seconds: float = 0.0
    refined: bool = False
    refine_cosine_before: float | None = None
    refine_cosine_after: float | None = None
    refine_iterations: int = 0
    refine_evaluations: int = 0
    refine_rejected: int = 0
    refine_message: str = ""
    curve_problems: list[str] = field(default_factory=list)
    speed: str | None = None
    speed_floor: float | None = None
    brake_radius: float | None = None
    data_scale: float = float("nan")
    peak_speed: float = float("nan")
    max_speed: float | None = None
    accepted: bool | None = None
    acceptance: AcceptanceReport | None = None


def json_summary(res: DiffeoResult) -> dict[str, Any]:
    """``res`` as JSON-able data (no error history; non-finite floats as None)."""
    # field by field (what ``asdict`` gives, in its order) without copying the error history and
    # the acceptance report only to drop or replace them
    out: dict[str, Any] = {}
    for f in fields(res):
        if f.name == "max_error_history":
            continue
        v = getattr(res, f.name)
        if f.name == "acceptance":
            out[f.name] = None if v is None else v.to_dict()
        else:
            out[f.name] = copy.deepcopy(v)
    for k, v in list(out.items()):
        if isinstance(v, float) and not math.isfinite(v):
            out[k] = None
    return out
