"""The diffeomorphic learner :class:`Diffeomorphic` (the steps are described in
:mod:`dsmotion.learners.diffeo`)."""

from __future__ import annotations

import math
import time
from numbers import Integral, Real
from types import SimpleNamespace
from typing import Any, ClassVar

import numpy as np

from dsmotion.core import INVERTIBILITY_BOUND, DiffeomorphicDS, DynamicalSystem, SpeedLimitedDS
from dsmotion.data.demonstrations import Demonstrations
from dsmotion.errors import InvalidInputError, NotFittedError
from dsmotion.learners._base import Learner
from dsmotion.learners._prepare import box_extent, data_scale, peak_speed, prepare
from dsmotion.learners._validation import (
    BOOLEAN,
    DICT,
    NONE,
    Check,
    Interval,
    Options,
    Pair,
    invalid,
    validate_value,
)
from dsmotion.learners.acceptance import finish_fit

from . import fdm
from .conditioning import GOAL_CONDITION_BOUND, goal_condition, warn_conditioning
from .curves import MeanCurve, check_curve, denoised, mean_curve, normalised, normalised_box
from .refine import refine_chain
from .result import DiffeoResult, json_summary
from .speed import SPEED_OPTIONS, speed_model

__all__ = ["Diffeomorphic"]

_LAWS = ("arc_length", "time")
_TAU_DURATION = 0.99
_POSITIVE = Interval(Real, 0.0, None, closed="neither")
#: ``rho_max=None``: no cap (normalised to ∞).
_NO_CAP = Check("None (no cap)", lambda v: v is None, normalise=lambda v: math.inf)


class Diffeomorphic(Learner):
    r"""Learner of a diffeomorphic DS by fast diffeomorphic matching (+ optional refinement).

    Parameters
    ----------
    n_translations : int
        K, the largest number of greedy translations (default 150, as in the authors'
        code); the matching stops earlier once the curves agree to ``tol``.
    beta : float or (float, float)
        Step fraction β of each translation (v = β·error), constant or a linear
        schedule (first, last) over the K iterations; each in (0, 1]. Default (0.33, 0.9).
    safety : float or (float, float)
        Safety factor μ of the invertibility bound, ρ‖v‖ ≤ μ e^{1/2}/√2, constant or a
        schedule; each in (0, 1). Default (0.9, 0.75).
    n_points : int
        Samples of the mean curve (default 300).
    tol : float
        Early stop when the largest point error is below ``tol`` (scaled units, the
        data being of about unit size; default 2e-3).
    rho_min : float
        Smallest ρ (widest kernel) the 1-D search considers, scaled units (default 0.1).
    mean_mode : {"arc_length", "time"}
        How demonstrations are resampled before averaging.
    time_law : {"arc_length", "time"}
        τ of the source line s_i = (1 − τ_i) x_start.
    scaling : {"per_dimension", "uniform", "none"}
        S: 1/max|x_i − x*_i| per dimension (a dimension is never blown up by more
        than 20× relative to the largest one), one factor for all, or the identity.
    time_scaling : bool
        Choose the base rate c so that reproductions take the demonstrations' time
        (module docstring, step 5); otherwise c = 1.
    refine : bool
        Cosine-similarity refinement of all parameters (Remark 3.51).
    refine_safety : float
        μ_r in (0, 1) of the refinement's reparametrisation (default 0.95).
    refine_maxiter : int
        Largest number of L-BFGS iterations (default 25; 100 before issue 14 raised the mean
        LASA cosine by 0.002 at four times the cost, docs/diffeo.md).
    refine_tol : float
        Early stop of the refinement: L-BFGS-B stops when an iteration lowers the objective
        (−mean cosine) by less than this, relative (``ftol``; default 1e-6).
    refine_points : int
        Points taken (evenly) from each demonstration for the refinement (default 30).
    refine_penalty : float
        λ of an optional penalty λ‖Φ_K(0)‖² that keeps the built-in Φ(0) correction small
        (scaled units; default 0: the correction is exact anyway).
    refine_step : float
        Trust box of the refinement: each centre and vector moves at most this many kernel widths
        1/ρ (capped at 1), and log ρ at most this much, within [log rho_min, log rho_max]
        (default 1).
    speed : {"learned", None, "constant"}
        Speed profile (module docstring, step 7).  Default ``"learned"``: the speed that matches
        the demonstrated speed (on LASA ē 0.40 against 2.29 for the time-scaled DS's own speed).
    speed_floor : float, optional
        Lowest speed of the modulated models (data units / s). Default: 0.5 × the
        demonstrations' mean speed (arc length / duration).
    brake_radius : float, optional
        r_b of the braking tanh(‖x − x*‖/r_b). Default: 3 % of the bounding-box diagonal.
    speed_points : int
        Points per demonstration for the speed GP (default 30; at most 2048 in all, shared
        evenly when there are more demonstrations: ``speed.SPEED_GP_MAX``).
    speed_length_scale : float
        GP length scale as a fraction of each dimension's extent (default 0.1).
    on_bad_curve : {"warn", "raise"}
        A mean curve that doubles back or self-intersects: :class:`CurveWarning`
        (default; the model is still stable, just a poorer match) or
        :class:`~dsmotion.errors.DemonstrationError`.
    trim_rest : bool or dict
        Rest trimming of :func:`dsmotion.learners._prepare.prepare` (default on; a dict passes
        options to :func:`dsmotion.data.preprocess.trim_rest`).
    speed_limit_factor : float or None
        The final model is :class:`dsmotion.SpeedLimitedDS` with v_max this factor times the
        demonstrations' peak speed (default 1.25; None: no limit).
    goal_condition_bound : float or None
        Bound of the greedy matching on the condition number of J_Φ(0), the chain's Jacobian at
        the goal (:mod:`dsmotion.learners.diffeo.conditioning`; default 3e3, never reached on
        LASA; None: no bound). The final chain is checked against ``GOAL_CONDITION_LIMIT``
        (1e4) whatever the bound: above it the fit warns (``ConditioningWarning``).

    Attributes (after ``fit``)
    --------------------------
    model_ : SpeedLimitedDS, DiffeomorphicDS or SpeedModulatedDS
    diffeo_model_ : DiffeomorphicDS
        The diffeomorphic DS itself (``model_`` when ``speed`` is None).
    result_ : DiffeoResult
    metadata_ : dict
        JSON-able training summary.
    """

    _parameter_constraints: ClassVar[dict[str, list[Any]]] = {
        "n_translations": [Interval(Integral, 1, None)],
        "beta": [Pair(Interval(Real, 0.0, 1.0, closed="right"))],
        "safety": [Pair(Interval(Real, 0.0, 1.0, closed="neither"))],
        "n_points": [Interval(Integral, 10, None)],
        "tol": [_POSITIVE],
        "rho_min": [_POSITIVE],
        "rho_max": [_POSITIVE, _NO_CAP],
        "mean_mode": [Options(*_LAWS)],
        "time_law": [Options(*_LAWS)],
        "scaling": [Options("per_dimension", "uniform", "none")],
        "time_scaling": [BOOLEAN],
        "refine": [BOOLEAN],
        "refine_safety": [Interval(Real, 0.0, 1.0, closed="neither")],
        "refine_maxiter": [Interval(Integral, 1, None)],
        "refine_tol": [Interval(Real, 0.0, 1.0, closed="left")],
        "refine_points": [Interval(Integral, 2, None)],
        "refine_penalty": [Interval(Real, 0.0, None)],
        "refine_step": [_POSITIVE],
        "speed": [Options(*SPEED_OPTIONS)],
        "speed_floor": [_POSITIVE, NONE],
        "brake_radius": [Interval(Real, 0.0, None), NONE],
        "speed_points": [Interval(Integral, 2, None)],
        "speed_length_scale": [_POSITIVE],
        "on_bad_curve": [Options("warn", "raise")],
        "trim_rest": [BOOLEAN, DICT],
        "speed_limit_factor": [_POSITIVE, NONE],
        "goal_condition_bound": [Interval(Real, 1.0, None, closed="neither"), NONE],
    }

    def __init__(
        self,
        n_translations: int = 150,
        beta: Any = (0.33, 0.9),
        safety: Any = (0.9, 0.75),
        n_points: int = 300,
        tol: float = 2e-3,
        rho_min: float = 0.1,
        rho_max: float | None = 3.0,
        mean_mode: str = "arc_length",
        time_law: str = "arc_length",
        scaling: str = "per_dimension",
        time_scaling: bool = True,
        refine: bool = False,
        refine_safety: float = 0.95,
        refine_maxiter: int = 25,
        refine_tol: float = 1e-6,
        refine_points: int = 30,
        refine_penalty: float = 0.0,
        refine_step: float = 1.0,
        speed: str | None = "learned",
        speed_floor: float | None = None,
        brake_radius: float | None = None,
        speed_points: int = 30,
        speed_length_scale: float = 0.1,
        on_bad_curve: str = "warn",
        trim_rest: bool | dict[str, Any] = True,
        speed_limit_factor: float | None = 1.25,
        goal_condition_bound: float | None = GOAL_CONDITION_BOUND,
    ) -> None:
        self.n_translations = n_translations
        self.beta = beta
        self.safety = safety
        self.n_points = n_points
        self.tol = tol
        self.rho_min = rho_min
        self.rho_max = rho_max
        self.mean_mode = mean_mode
        self.time_law = time_law
        self.scaling = scaling
        self.time_scaling = time_scaling
        self.refine = refine
        self.refine_safety = refine_safety
        self.refine_maxiter = refine_maxiter
        self.refine_tol = refine_tol
        self.refine_points = refine_points
        self.refine_penalty = refine_penalty
        self.refine_step = refine_step
        self.speed = speed
        self.speed_floor = speed_floor
        self.brake_radius = brake_radius
        self.speed_points = speed_points
        self.speed_length_scale = speed_length_scale
        self.on_bad_curve = on_bad_curve
        self.trim_rest = trim_rest
        self.speed_limit_factor = speed_limit_factor
        self.goal_condition_bound = goal_condition_bound
        self._validate_params()

    def _check_params(self, p: SimpleNamespace) -> None:
        if not p.rho_max > p.rho_min:
            raise invalid("rho_max", self.rho_max, f"None or above rho_min = {p.rho_min:g}")

    # ------------------------------------------------------------------
    def _fit(self, demonstrations: Demonstrations, p: SimpleNamespace) -> DynamicalSystem:
        """Learn the model (:meth:`Learner.fit <dsmotion.learners._base.Learner.fit>`).

        The demonstrations are prepared (:func:`dsmotion.learners._prepare.prepare`: rest trimmed,
        ends bent onto the common goal) and normalised to the goal at 0 and a unit extent; every
        step works there, so the model fitted to data in millimetres is the model fitted in
        metres up to the unit.  The final model is checked (:mod:`dsmotion.learners.acceptance`):
        ``result_.accepted``, and a :class:`~dsmotion.errors.FitWarning` when it fails.

        Raises
        ------
        DemonstrationError
            A demonstration that does not move, data that has no extent, or (with
            ``on_bad_curve="raise"``) a mean curve that doubles back or self-intersects.
        """
        given = demonstrations
        t_start = time.perf_counter()
        prepared = prepare(given, trim_rest=p.trim_rest)
        d = prepared.dim
        goal_x = np.array(prepared.goal, dtype=np.float64)
        # the box searched once: data_scale(prepared) is its extent, and the normalised data's
        # box (for the scaling S and the speed model) is this one mapped (normalised_box)
        box = prepared.bounding_box()
        L = box_extent(*box)
        # normalised data: goal at 0, unit extent (data units / L, the same seconds)
        # noisy recordings smoothed (positions and velocities; the others untouched)
        unsmoothed = normalised(prepared, goal_x, L)
        demos = denoised(unsmoothed)
        nbox = normalised_box(demos, unsmoothed, box, goal_x, L)
        res = DiffeoResult()
        res.data_scale = L

        # 1. scaling and mean curve
        mc = mean_curve(
            demos, np.zeros(d), p.n_points, p.mean_mode, p.time_law, p.scaling, box=nbox
        )
        # stack: check_curve <- _fit <- Learner.fit <- the caller
        res.curve_problems = check_curve(mc.X, p.on_bad_curve, stacklevel=3)
        # 2-5. source line, greedy matching, Φ(0) = 0, base rate
        m, chain = self._match(mc, p, res)
        res.heuristic_seconds = time.perf_counter() - t_start
        # 6. refinement
        if p.refine:
            t_ref = time.perf_counter()
            chain = refine_chain(demos, mc, m, chain, res, p)
            res.refine_seconds = time.perf_counter() - t_ref
        diffeo = self._diffeo_model(chain, mc, goal_x, L, res)
        # stack: warn_conditioning <- _fit <- Learner.fit <- the caller
        warn_conditioning(res.goal_condition, res.goal_smin, res.n_translations, stacklevel=3)
        # 7. speed
        model: DynamicalSystem = diffeo
        res.speed = p.speed
        if p.speed is not None:
            model = speed_model(diffeo, demos, goal_x, L, res, p, box=nbox)
        # 8. speed limit and acceptance
        # of the data as given, like the acceptance check (the trimmed data's shorter duration would
        # narrow the speed's smoothing window and let noise raise it)
        res.peak_speed = peak_speed(given)
        if p.speed_limit_factor is not None:
            res.max_speed = p.speed_limit_factor * res.peak_speed
            model = SpeedLimitedDS(model, res.max_speed)
        self._norm = (goal_x, L)
        self.diffeo_model_ = diffeo
        self.model_ = model
        self.result_ = res
        # skipped for a base fitted by LMDS (see there); the check's peak speed is res.peak_speed
        finish_fit(self, model, given, vpeak=res.peak_speed)
        res.total_seconds = time.perf_counter() - t_start
        self.metadata_ = {
            "method": "diffeo_refined" if p.refine else "diffeo",
            "options": self.params_jsonable(),
            **json_summary(res),
        }
        return model

    def _match(
        self, mc: MeanCurve, p: SimpleNamespace, res: DiffeoResult
    ) -> tuple[fdm.MatchResult, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Steps 2-5: greedy matching of the source line to the mean curve, the Φ(0) = 0
        correction and the base rate (``res.base_rate``)."""
        X, T, tau = mc.X, mc.T, mc.tau
        bound = math.inf if p.goal_condition_bound is None else p.goal_condition_bound
        m = fdm.greedy_match(
            X,
            mc.source,
            p.n_translations,
            p.beta,
            p.safety,
            p.tol,
            p.rho_min,
            rho_cap=p.rho_max,
            cond_bound=bound,
        )
        C, V, R, curve, _ = fdm.zero_correction(
            m.centers, m.vectors, m.rhos, m.curve, X, p.safety[1], p.rho_min
        )
        res.n_greedy = int(len(m.rhos))
        res.n_corrections = int(len(R) - len(m.rhos))
        res.stopped_early = bool(m.stopped_early)
        err = np.linalg.norm(curve - X, axis=1)
        res.max_error = float(err.max())
        res.rms_error = float(np.sqrt(np.mean(err**2)))
        res.max_error_history = [float(e) for e in m.max_errors]
        c = 1.0
        if p.time_scaling:
            i = int(np.searchsorted(tau, _TAU_DURATION))
            i = min(max(i, 1), len(tau) - 1)
            if T[i] > 0 and tau[i] < 1.0:
                c = float(-math.log1p(-tau[i]) / T[i])
        res.base_rate = c
        return m, (C, V, R)

    @staticmethod
    def _diffeo_model(
        chain: tuple[np.ndarray, np.ndarray, np.ndarray],
        mc: MeanCurve,
        goal_x: np.ndarray,
        L: float,
        res: DiffeoResult,
    ) -> DiffeomorphicDS:
        """The DiffeomorphicDS of the chain in data units; fills the chain's diagnostics."""
        C, V, R = chain
        d = goal_x.size
        Sd = 1.0 / mc.scale
        ch = fdm.chain_from_arrays(C, V, R, d)
        res.phi0_residual = float(np.linalg.norm(ch.forward(np.zeros(d))))
        res.goal_condition, res.goal_smin = goal_condition(ch)
        res.max_bound_ratio = float(ch.max_bound_ratio()) / INVERTIBILITY_BOUND if len(R) else 0.0
        res.n_translations = int(len(R))
        res.scaling = [float(x) for x in Sd / L]
        return DiffeomorphicDS(ch, goal_x, scaling=np.diag(Sd / L), base=res.base_rate * np.eye(d))

    def with_speed(self, demonstrations: Demonstrations, speed: str | None) -> DynamicalSystem:
        """The fitted diffeomorphic DS wrapped with another speed profile (no refit).

        Parameters
        ----------
        demonstrations : Demonstrations
            The data the speed is learned from (normally those of ``fit``).
        speed : {"learned", "constant"} or None
            As the constructor's ``speed``; None returns ``diffeo_model_``.

        Returns
        -------
        DiffeomorphicDS or SpeedModulatedDS
        """
        if getattr(self, "diffeo_model_", None) is None:
            raise NotFittedError("Diffeomorphic: call fit(demonstrations) first")
        speed = validate_value("speed", speed, [Options(*SPEED_OPTIONS)])
        if not isinstance(demonstrations, Demonstrations):
            raise InvalidInputError(
                "invalid argument `demonstrations`: expected a Demonstrations, got "
                f"{type(demonstrations).__name__}"
            )
        if speed is None:
            return self.diffeo_model_
        goal = np.array(self.diffeo_model_.goal, dtype=np.float64)
        L = data_scale(demonstrations)
        p = self._validate_params()
        p.speed = speed
        demos = normalised(demonstrations, goal, L)
        return speed_model(self.diffeo_model_, demos, goal, L, DiffeoResult(), p)
