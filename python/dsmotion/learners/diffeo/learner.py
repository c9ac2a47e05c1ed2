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
   over 10 % of their duration (:func:`_denoised`).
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
   linear schedules, early stop when the curves match (:func:`._fdm.greedy_match`).
4. *Φ(0) = 0* (3.54): a translation centred at c = Φ(0) with v = −c maps c to 0
   exactly (its kernel is 1 there), with ρ chosen to disturb the matched curve least
   (:func:`._fdm.zero_correction`).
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
   (:class:`._fdm.CosineObjective`), and the exact Φ(0) = 0 correction afterwards.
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

References
----------
* N. Perrin, P. Schlehüser-Caissier, "Fast diffeomorphic matching to learn globally
  asymptotically stable nonlinear dynamical systems", *Systems & Control Letters* 96, 2016.
* J. Ahonen, *Learning dynamical systems from demonstrations*, MSc thesis, 2018,
  Sec. 2.5 (Def. 2.18), Sec. 3.2 (Eq. 3.32–3.54, Remark 3.51).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import minimize

from dsmotion.core import (
    INVERTIBILITY_BOUND,
    DiffeomorphicDS,
    DynamicalSystem,
    GaussianProcess,
    SpeedLimitedDS,
    SpeedModulatedDS,
)
from dsmotion.data.demonstrations import Demonstrations, Trajectory
from dsmotion.data.preprocess import resample
from dsmotion.errors import (
    DemonstrationError,
    InvalidInputError,
    InvalidParameterError,
    NotFittedError,
)

from . import _fdm
from ._prepare import as_demonstrations, data_scale, peak_speed, prepare
from .acceptance import AcceptanceReport, finish_fit
from .seds import _quantize

__all__ = [
    "BRAKE_FRACTION",
    "SPEED_FLOOR_FRACTION",
    "SPEED_OPTIONS",
    "CurveWarning",
    "DiffeoResult",
    "Diffeomorphic",
]

#: Values accepted by ``speed``.
SPEED_OPTIONS = (None, "learned", "constant")
_SCALINGS = ("per_dimension", "uniform", "none")
_LAWS = ("arc_length", "time")
_TAU_DURATION = 0.99
#: Default speed floor of the speed-modulated models, as a fraction of the demonstrations' mean speed
#: (0.3 left one of 1000 random starts on Multi_Models_1 short of the goal within 5 durations).
SPEED_FLOOR_FRACTION = 0.5
#: Default brake radius, as a fraction of the bounding-box diagonal.
BRAKE_FRACTION = 0.03
_EPS_FRACTION = 1e-6


class CurveWarning(UserWarning):
    """The mean demonstration cannot be matched well by a diffeomorphism of a straight
    line (it doubles back or self-intersects); the model is still stable."""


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


def _number(
    value: Any,
    name: str,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidParameterError(f"invalid parameter `{name}`: {value!r} is not a number")
    v = float(value)
    if not math.isfinite(v):
        raise InvalidParameterError(f"invalid parameter `{name}`: {value!r} is not finite")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise InvalidParameterError(
            f"invalid parameter `{name}`: {v!r} must be {'>' if lo_open else '>='} {lo}"
        )
    if hi is not None and (v > hi or (hi_open and v == hi)):
        raise InvalidParameterError(
            f"invalid parameter `{name}`: {v!r} must be {'<' if hi_open else '<='} {hi}"
        )
    return v


def _integer(value: Any, name: str, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InvalidParameterError(f"invalid parameter `{name}`: {value!r} is not an int")
    if int(value) < lo:
        raise InvalidParameterError(f"invalid parameter `{name}`: {int(value)} must be >= {lo}")
    return int(value)


def _pair(
    value: Any, name: str, lo: float, hi: float, *, lo_open: bool, hi_open: bool
) -> tuple[float, float]:
    """A float or a (first, last) pair of floats, each within the bounds."""
    if isinstance(value, (list, tuple, np.ndarray)):
        if len(value) != 2:
            raise InvalidParameterError(
                f"invalid parameter `{name}`: expected a number or a (first, last) pair, got {value!r}"
            )
        a, b = value[0], value[1]
    else:
        a = b = value
    return (
        _number(a, name, lo, hi, lo_open=lo_open, hi_open=hi_open),
        _number(b, name, lo, hi, lo_open=lo_open, hi_open=hi_open),
    )


def _choice(value: Any, name: str, options: tuple[Any, ...]) -> Any:
    if value not in options or isinstance(value, bool):
        raise InvalidParameterError(
            f"invalid parameter `{name}`: {value!r}; expected one of {options}"
        )
    return value


class Diffeomorphic:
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
        L-BFGS iterations (default 100).
    refine_points : int
        Points taken (evenly) from each demonstration for the refinement (default 60).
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
        Points per demonstration for the speed GP (default 30).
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

    Attributes (after ``fit``)
    --------------------------
    model_ : SpeedLimitedDS, DiffeomorphicDS or SpeedModulatedDS
    diffeo_model_ : DiffeomorphicDS
        The diffeomorphic DS itself (``model_`` when ``speed`` is None).
    result_ : DiffeoResult
    metadata_ : dict
        JSON-able training summary.
    """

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
        refine_maxiter: int = 100,
        refine_points: int = 60,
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
        **unknown: Any,
    ) -> None:
        if unknown:
            raise InvalidParameterError(
                f"invalid parameter `{sorted(unknown)[0]}`: Diffeomorphic has no option(s) {sorted(unknown)}"
            )
        self.n_translations = _integer(n_translations, "n_translations", 1)
        self.beta = _pair(beta, "beta", 0.0, 1.0, lo_open=True, hi_open=False)
        self.safety = _pair(safety, "safety", 0.0, 1.0, lo_open=True, hi_open=True)
        self.n_points = _integer(n_points, "n_points", 10)
        self.tol = _number(tol, "tol", 0.0, lo_open=True)
        self.rho_min = _number(rho_min, "rho_min", 0.0, lo_open=True)
        self.rho_max = (
            math.inf if rho_max is None else _number(rho_max, "rho_max", self.rho_min, lo_open=True)
        )
        self.mean_mode = _choice(mean_mode, "mean_mode", _LAWS)
        self.time_law = _choice(time_law, "time_law", _LAWS)
        self.scaling = _choice(scaling, "scaling", _SCALINGS)
        if not isinstance(time_scaling, (bool, np.bool_)):
            raise InvalidParameterError(
                f"invalid parameter `time_scaling`: {time_scaling!r} is not a bool"
            )
        self.time_scaling = bool(time_scaling)
        if not isinstance(refine, (bool, np.bool_)):
            raise InvalidParameterError(f"invalid parameter `refine`: {refine!r} is not a bool")
        self.refine = bool(refine)
        self.refine_safety = _number(
            refine_safety, "refine_safety", 0.0, 1.0, lo_open=True, hi_open=True
        )
        self.refine_maxiter = _integer(refine_maxiter, "refine_maxiter", 1)
        self.refine_points = _integer(refine_points, "refine_points", 2)
        self.refine_penalty = _number(refine_penalty, "refine_penalty", 0.0)
        self.refine_step = _number(refine_step, "refine_step", 0.0, lo_open=True)
        self.speed = _choice(speed, "speed", SPEED_OPTIONS)
        self.speed_floor = (
            None if speed_floor is None else _number(speed_floor, "speed_floor", 0.0, lo_open=True)
        )
        self.brake_radius = (
            None if brake_radius is None else _number(brake_radius, "brake_radius", 0.0)
        )
        self.speed_points = _integer(speed_points, "speed_points", 2)
        self.speed_length_scale = _number(
            speed_length_scale, "speed_length_scale", 0.0, lo_open=True
        )
        self.on_bad_curve = _choice(on_bad_curve, "on_bad_curve", ("warn", "raise"))
        if not isinstance(trim_rest, (bool, np.bool_, dict)):
            raise InvalidParameterError(
                f"invalid parameter `trim_rest`: {trim_rest!r} (expected True, False or a dict of "
                "dsmotion.data.preprocess.trim_rest options)"
            )
        self.trim_rest = trim_rest if isinstance(trim_rest, dict) else bool(trim_rest)
        self.speed_limit_factor = (
            None
            if speed_limit_factor is None
            else _number(speed_limit_factor, "speed_limit_factor", 0.0, lo_open=True)
        )
        self._fitted = False

    # ------------------------------------------------------------------
    def get_params(self) -> dict[str, Any]:
        """The constructor options (JSON-able)."""
        return {
            "n_translations": self.n_translations,
            "beta": list(self.beta),
            "safety": list(self.safety),
            "n_points": self.n_points,
            "tol": self.tol,
            "rho_min": self.rho_min,
            "rho_max": None if math.isinf(self.rho_max) else self.rho_max,
            "mean_mode": self.mean_mode,
            "time_law": self.time_law,
            "scaling": self.scaling,
            "time_scaling": self.time_scaling,
            "refine": self.refine,
            "refine_safety": self.refine_safety,
            "refine_maxiter": self.refine_maxiter,
            "refine_points": self.refine_points,
            "refine_penalty": self.refine_penalty,
            "refine_step": self.refine_step,
            "speed": self.speed,
            "speed_floor": self.speed_floor,
            "brake_radius": self.brake_radius,
            "speed_points": self.speed_points,
            "speed_length_scale": self.speed_length_scale,
            "on_bad_curve": self.on_bad_curve,
            "trim_rest": self.trim_rest,
            "speed_limit_factor": self.speed_limit_factor,
        }

    def __repr__(self) -> str:
        return f"Diffeomorphic(n_translations={self.n_translations}, refine={self.refine}, speed={self.speed!r})"

    # ------------------------------------------------------------------
    def fit(self, demonstrations: Demonstrations) -> DynamicalSystem:
        """Learn the model from ``demonstrations``.

        The demonstrations are prepared (:func:`dsmotion.learners._prepare.prepare`: rest trimmed,
        ends bent onto the common goal) and normalised to the goal at 0 and a unit extent; every
        step below works there, so the model fitted to data in millimetres is the model fitted in
        metres up to the unit.  The final model is checked (:mod:`dsmotion.learners.acceptance`):
        ``result_.accepted``, and a :class:`~dsmotion.errors.FitWarning` when it fails.

        Parameters
        ----------
        demonstrations : Demonstrations or Trajectory
            Any dimension d >= 1; all demonstrations end near the set's goal.

        Returns
        -------
        SpeedLimitedDS, DiffeomorphicDS or SpeedModulatedDS
            Also stored as ``self.model_``.

        Raises
        ------
        InvalidInputError
            ``demonstrations`` is not a Demonstrations or a Trajectory.
        DemonstrationError
            A demonstration that does not move, data that has no extent, or (with
            ``on_bad_curve="raise"``) a mean curve that doubles back or self-intersects.
        """
        given = as_demonstrations(demonstrations)
        t_start = time.perf_counter()
        prepared = prepare(given, trim_rest=self.trim_rest)
        d = prepared.dim
        goal_x = np.array(prepared.goal, dtype=np.float64)
        L = data_scale(prepared)
        # normalised data: goal at 0, unit extent (data units / L, the same seconds)
        # noisy recordings smoothed (positions and velocities; the others untouched)
        demos = _denoised(_normalised(prepared, goal_x, L))
        goal = np.zeros(d)
        res = DiffeoResult()
        res.data_scale = L

        # 1. scaling and mean curve
        scale = self._scale(demos, goal)
        Sd = 1.0 / scale
        rs = resample(demos, self.n_points, mode=self.mean_mode)
        P = np.mean([tr.positions for tr in rs], axis=0)
        T = np.mean([tr.times - tr.times[0] for tr in rs], axis=0)
        X = (P - goal) * Sd
        seg = np.linalg.norm(np.diff(X, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        if s[-1] <= 1e-12 * max(1.0, float(np.abs(X).max())):
            raise DemonstrationError(
                "the mean demonstration does not move; cannot learn a diffeomorphism"
            )
        tau = s / s[-1] if self.time_law == "arc_length" else (T - T[0]) / (T[-1] - T[0])
        X = X - tau[:, None] * X[-1]  # end exactly at the goal (ramp of the mean end's offset)
        problems = _fdm.curve_problems(X)
        if problems:
            msg = (
                "the mean demonstration "
                + "; ".join(p.removeprefix("it ") for p in problems)
                + (
                    ": a diffeomorphism of a straight line cannot follow it closely (the model stays stable)"
                )
            )
            if self.on_bad_curve == "raise":
                raise DemonstrationError(msg)
            warnings.warn(msg, CurveWarning, stacklevel=2)
        res.curve_problems = problems

        # 2-4. source line, greedy matching, Φ(0) = 0
        source = (1.0 - tau)[:, None] * X[0]
        m = _fdm.greedy_match(
            X,
            source,
            self.n_translations,
            self.beta,
            self.safety,
            self.tol,
            self.rho_min,
            rho_cap=self.rho_max,
        )
        C, V, R, curve, resid = _fdm.zero_correction(
            m.centers, m.vectors, m.rhos, m.curve, X, self.safety[1], self.rho_min
        )
        res.n_greedy = int(len(m.rhos))
        res.n_corrections = int(len(R) - len(m.rhos))
        res.stopped_early = bool(m.stopped_early)
        err = np.linalg.norm(curve - X, axis=1)
        res.max_error = float(err.max())
        res.rms_error = float(np.sqrt(np.mean(err**2)))
        res.max_error_history = [float(e) for e in m.max_errors]

        # 5. base rate
        c = 1.0
        if self.time_scaling:
            i = int(np.searchsorted(tau, _TAU_DURATION))
            i = min(max(i, 1), len(tau) - 1)
            if T[i] > 0 and tau[i] < 1.0:
                c = float(-math.log1p(-tau[i]) / T[i])
        res.base_rate = c
        res.heuristic_seconds = time.perf_counter() - t_start

        # 6. refinement
        if self.refine:
            t_ref = time.perf_counter()
            C, V, R = self._refine(demos, goal, Sd, scale, m, C, V, R, source, X, res)
            res.refine_seconds = time.perf_counter() - t_ref

        chain = _fdm.chain_from_arrays(C, V, R, d)
        res.phi0_residual = float(np.linalg.norm(chain.forward(np.zeros(d))))
        res.max_bound_ratio = (
            float(chain.max_bound_ratio()) / INVERTIBILITY_BOUND if len(R) else 0.0
        )
        res.n_translations = int(len(R))
        res.scaling = [float(x) for x in Sd / L]
        diffeo = DiffeomorphicDS(chain, goal_x, scaling=np.diag(Sd / L), base=c * np.eye(d))

        # 7. speed
        model: DynamicalSystem = diffeo
        res.speed = self.speed
        if self.speed is not None:
            model = self._speed_model(diffeo, demos, goal_x, L, res)

        # 8. speed limit and acceptance
        # of the data as given, like the acceptance check (the trimmed data's shorter duration would
        # narrow the speed's smoothing window and let noise raise it)
        res.peak_speed = peak_speed(given)
        if self.speed_limit_factor is not None:
            res.max_speed = self.speed_limit_factor * res.peak_speed
            model = SpeedLimitedDS(model, res.max_speed)
        self._norm = (goal_x, L)
        self.diffeo_model_ = diffeo
        self.model_ = model
        self.result_ = res
        self._fitted = True
        finish_fit(self, model, given)
        res.total_seconds = time.perf_counter() - t_start
        self.metadata_ = {
            "method": "diffeo_refined" if self.refine else "diffeo",
            "options": self.get_params(),
            **_json_summary(res),
        }
        return model

    # ------------------------------------------------------------------
    def _scale(self, demos: Demonstrations, goal: np.ndarray) -> np.ndarray:
        """Per-dimension data size s (S = diag(1/s))."""
        X, _ = demos.stacked()
        ext = np.max(np.abs(X - goal), axis=0)
        big = float(ext.max())
        if not big > 0:
            raise DemonstrationError(
                "the demonstrations have no extent (every point is at the goal)"
            )
        if self.scaling == "none":
            return np.ones(demos.dim)
        if self.scaling == "uniform":
            return np.full(demos.dim, big)
        return np.maximum(ext, big / 20.0)

    def _refine(self, demos, goal, Sd, scale, m, C, V, R, source, X, res):
        """Remark 3.51 over a subsample of all demonstrations; returns the chain arrays."""
        d = demos.dim
        Zs, Es = [], []
        for tr in demos:
            idx = np.unique(np.linspace(0, tr.n_points - 1, self.refine_points).round().astype(int))
            Zs.append((tr.positions[idx] - goal) * Sd)
            Es.append(tr.velocities[idx])
        Z = np.concatenate(Zs)
        E = np.concatenate(Es)
        ne = np.linalg.norm(E, axis=1)
        keep = (ne > 1e-9 * max(float(ne.max()), 1e-300)) & (np.linalg.norm(Z, axis=1) > 1e-2)
        Z, E = Z[keep], E[keep] / ne[keep, None]
        Kg = len(m.rhos)
        if Kg == 0 or Z.shape[0] == 0:
            res.refine_message = "nothing to refine"
            return C, V, R
        # the heuristic's first Φ(0) correction fixes ρ_c; the objective includes that
        # correction exactly (p_c = Φ_K(0), v_c = −Φ_K(0)), so θ0 is the heuristic model itself
        rho_c = float(R[Kg]) if len(R) > Kg else None
        mu_c = self.refine_safety  # the heuristic's correction has ρ_c‖c‖ ≤ safety[-1]·B, below it
        c0 = float(np.linalg.norm(C[Kg])) if rho_c is not None else 0.0
        obj = _fdm.CosineObjective(
            Z,
            E,
            scale,
            Kg,
            self.refine_safety,
            correction_rho=rho_c,
            correction_c0=c0,
            correction_mu=mu_c,
            penalty=self.refine_penalty,
        )
        theta0 = obj.pack(m.centers, m.vectors, m.rhos)
        # diagonal preconditioning: centres and vectors move in units of their kernel's width 1/ρ
        # (capped at 1), log ρ in units of 1; θ = θ0 + D δ and L-BFGS works on δ
        width = np.minimum(1.0 / m.rhos, 1.0)
        Dg = np.ones((Kg, 2 * d + 1))
        Dg[:, : 2 * d] = width[:, None]
        Dg = Dg.ravel()

        def fun(delta: np.ndarray) -> tuple[float, np.ndarray]:
            val, grad = obj.value_and_grad(theta0 + Dg * delta)
            return val, grad * Dg

        # a trust box keeps the refined chain as smooth as the heuristic's: centres and vectors move at
        # most `refine_step` kernel widths, and ρ stays in [rho_min, rho_max] and within a factor e^step
        step = self.refine_step
        lo = np.full((Kg, 2 * d + 1), -step)
        hi = np.full((Kg, 2 * d + 1), step)
        r0 = np.log(m.rhos)
        lo[:, -1] = np.maximum(-step, math.log(self.rho_min) - r0)
        hi[:, -1] = np.minimum(
            step, (math.log(self.rho_max) - r0) if math.isfinite(self.rho_max) else step
        )
        hi[:, -1] = np.maximum(hi[:, -1], 0.0)
        lo[:, -1] = np.minimum(lo[:, -1], 0.0)
        bounds = list(zip(lo.ravel(), hi.ravel()))
        before = float(np.mean(_cosines_of_chain(C, V, R, Z, E, scale)))
        opt = minimize(
            fun,
            np.zeros_like(theta0),
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            options={"maxiter": self.refine_maxiter, "maxcor": 20},
        )
        Cr, Vr, Rr, _, _ = obj.unpack(theta0 + Dg * np.asarray(opt.x))
        chain_r = _fdm.chain_from_arrays(Cr, Vr, Rr, d)
        curve = np.asarray(chain_r.forward_batch(source))
        cn = float(np.linalg.norm(chain_r.forward(np.zeros(d))))
        Cr, Vr, Rr, _, _ = _fdm.zero_correction(
            Cr.copy(),
            Vr.copy(),
            Rr.copy(),
            curve,
            X,
            mu_c,
            self.rho_min,
            rho=obj.correction_rho_for(cn) if rho_c is not None else None,
        )
        after = float(np.mean(_cosines_of_chain(Cr, Vr, Rr, Z, E, scale)))
        res.refine_cosine_before = before
        res.refine_cosine_after = after
        res.refine_iterations = int(opt.nit)
        res.refine_evaluations = int(obj.n_evals)
        res.refine_rejected = int(obj.n_rejected)
        res.refine_message = str(opt.message)
        if after > before:
            res.refined = True
            res.n_corrections = int(len(Rr) - Kg)
            return Cr, Vr, Rr
        return C, V, R

    def _speed_model(self, diffeo, demos, goal, L, res):
        """The speed-modulated model over ``diffeo`` (data units), learned from the *normalised*
        ``demos`` (goal 0, positions and velocities divided by L); every length is computed there
        and multiplied by L, so nothing overflows or underflows with the unit."""
        lo, hi = demos.bounding_box()
        diag = float(np.linalg.norm(hi - lo))
        brake = self.brake_radius if self.brake_radius is not None else BRAKE_FRACTION * diag * L
        X, Vd = demos.stacked()
        sp = np.linalg.norm(Vd, axis=1)
        mean_speed = float(np.mean([tr.arc_length() / tr.duration for tr in demos]))
        floor = (
            self.speed_floor
            if self.speed_floor is not None
            else SPEED_FLOOR_FRACTION * mean_speed * L
        )
        res.speed_floor = float(floor)
        res.brake_radius = float(brake)
        # ε of f_b/(‖f_b‖ + ε), relative to the data's speed (the core's default 1e-6 is absolute)
        eps = _EPS_FRACTION * mean_speed * L
        if self.speed == "constant":
            return SpeedModulatedDS(
                diffeo, mean_speed * L, goal=goal, floor=floor, epsilon=eps, brake_radius=brake
            )
        pts, out = [], []
        for tr in demos:
            idx = np.unique(np.linspace(0, tr.n_points - 1, self.speed_points).round().astype(int))
            pts.append(tr.positions[idx])
            out.append(np.linalg.norm(tr.velocities[idx], axis=1))
        Xg = np.concatenate(pts)
        Yg = np.concatenate(out)[:, None]
        ell = self.speed_length_scale * np.maximum(hi - lo, 1e-3 * diag)
        # the posterior mean depends on the signal and noise variances only through their ratio,
        # so they stay in normalised units while the data are in the user's
        sig2 = float(np.mean(Yg**2))
        if not sig2 > 0:
            sig2 = float(np.mean(sp**2)) or 1.0
        gp = GaussianProcess(Xg * L + goal, Yg * L, ell * L, sig2, 1e-2 * sig2)
        return SpeedModulatedDS(diffeo, gp, goal=goal, floor=floor, epsilon=eps, brake_radius=brake)

    def with_speed(self, demonstrations: Demonstrations, speed: str) -> DynamicalSystem:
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
        self._check_fitted()
        speed = _choice(speed, "speed", SPEED_OPTIONS)
        if not isinstance(demonstrations, Demonstrations):
            raise InvalidInputError(
                f"invalid argument `demonstrations`: expected a Demonstrations, got {type(demonstrations).__name__}"
            )
        if speed is None:
            return self.diffeo_model_
        goal = np.array(self.diffeo_model_.goal, dtype=np.float64)
        L = data_scale(demonstrations)
        saved = self.speed
        try:
            self.speed = speed
            return self._speed_model(
                self.diffeo_model_, _normalised(demonstrations, goal, L), goal, L, DiffeoResult()
            )
        finally:
            self.speed = saved

    # ------------------------------------------------------------------
    def _check_fitted(self) -> None:
        if not self._fitted:
            raise NotFittedError("Diffeomorphic: call fit(demonstrations) first")


#: Position noise (a fraction of the extent, estimated per demonstration) above which the mean curve
#: is computed from smoothed positions (LASA: at most 1.2e-5).
NOISE_FRACTION = 3e-4
#: Window of that smoothing, as a fraction of each demonstration's duration.
NOISE_WINDOW_FRACTION = 0.1


def _denoised(demos: Demonstrations) -> Demonstrations:
    """``demos`` (normalised: unit extent) with noisy demonstrations smoothed: positions, and the
    velocities re-estimated from them (the mean curve, the refinement and the speed GP use them).

    The mean curve is made by resampling at equal *arc length*, and white position noise adds arc
    length everywhere: with noise of 1 % of the extent at 1 kHz the noise's path is ten times the
    motion's, the resampled points follow the noise, and the mean curve "doubles back".  A
    demonstration whose noise σ (1.4826 med|Δ²x|/√6, the motion's own Δ²x being negligible) is
    above ``NOISE_FRACTION`` of the extent is smoothed by a cubic Savitzky-Golay filter over
    ``NOISE_WINDOW_FRACTION`` of its duration (end points kept) and its velocities re-estimated by
    the same filter (the stored 15-sample estimate of 1 % noise at 1 kHz is as fast as the motion,
    which the speed GP would learn); the others are left as they are.
    """
    from dsmotion.data.preprocess import smooth_positions

    out = []
    for i, tr in enumerate(demos):
        sigma = 1.4826 * float(np.median(np.abs(np.diff(tr.positions, 2, axis=0)))) / math.sqrt(6.0)
        if tr.n_points < 7 or not sigma > NOISE_FRACTION:
            out.append(tr)
            continue
        w = int(round(NOISE_WINDOW_FRACTION * (tr.n_points - 1)))
        w = max(5, w + (w % 2 == 0))
        out.append(
            smooth_positions(demos[[i]], window_length=w, polyorder=3, velocity_method="savgol")[0]
        )
    return demos.with_trajectories(out)


def _normalised(demos: Demonstrations, goal: np.ndarray, L: float) -> Demonstrations:
    """``demos`` with positions (x − goal)/L and velocities ẋ/L (times unchanged), goal 0, both
    rounded to the grid of :func:`dsmotion.learners.seds._quantize` (2⁻²⁰, about 1e-6 of the extent).

    The same data in metres and in millimetres differ here by a few ulps (1000 is not a power of
    two); the greedy matching's arg-max and the refinement's L-BFGS run amplify an ulp into a
    different chain (diffeo_refined: relative field difference 9.5e-5 on five 1 kHz 3-D reaches).
    On the grid both units give the same bits, so the chain is the same.
    """
    trajs = [
        Trajectory(
            tr.times, _quantize((tr.positions - goal) / L), _quantize(tr.velocities / L), tr.label
        )
        for tr in demos
    ]
    return Demonstrations(trajs, goal=np.zeros(demos.dim), goal_tolerance=np.inf)


def _cosines_of_chain(C, V, R, Z, E, scale):
    """cos∠(f(x_i), e_i) of the DS with chain (C, V, R) at scaled points Z, unit directions E."""
    d = Z.shape[1]
    ds = DiffeomorphicDS(
        _fdm.chain_from_arrays(C, V, R, d), np.zeros(d), scaling=np.diag(1.0 / scale)
    )
    F = np.asarray(ds.velocity_batch(Z * scale))
    nf = np.maximum(np.linalg.norm(F, axis=1), 1e-300)
    return np.einsum("ij,ij->i", F, E) / nf


def _json_summary(res: DiffeoResult) -> dict[str, Any]:
    out = asdict(res)
    out.pop("max_error_history", None)
    out["acceptance"] = None if res.acceptance is None else res.acceptance.to_dict()
    for k, v in list(out.items()):
        if isinstance(v, float) and not math.isfinite(v):
            out[k] = None
    return out
