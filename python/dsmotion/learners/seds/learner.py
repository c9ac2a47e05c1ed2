"""The SEDS learner (:class:`SEDS`) and its diagnostics (:class:`SEDSResult`).

A fit prepares the demonstrations, trains in the normalised coordinates of
:class:`~dsmotion.learners._prepare.Frame` (:mod:`~dsmotion.learners.seds.training`,
:mod:`~dsmotion.learners.seds.fitting`), checks and repairs the convergence
(:mod:`~dsmotion.learners.seds.repair`), tries further candidates when the first needed repairs,
and ends with the acceptance check (:mod:`dsmotion.learners.acceptance`).
"""

from __future__ import annotations

import time
from numbers import Integral, Real
from types import SimpleNamespace
from typing import Any, ClassVar

import numpy as np

from dsmotion import _progress
from dsmotion.core import SEDSModel, SpeedLimitedDS
from dsmotion.data.demonstrations import Demonstrations
from dsmotion.errors import DemonstrationError, InvalidParameterError, NotFittedError
from dsmotion.learners._base import Learner
from dsmotion.learners._prepare import Frame, prepare
from dsmotion.learners._validation import (
    BOOLEAN,
    DICT,
    NONE,
    Check,
    Interval,
    Options,
    Points,
    invalid,
)
from dsmotion.learners.acceptance import check_acceptance, finish_fit
from dsmotion.learners.seds.fitting import DEFAULT_K, _blas_single_thread, choose_k, model_from
from dsmotion.learners.seds.frame import (
    LEARNER_TRIM,
    _demo_check,
    _speed_limit,
    _speed_limited,
)
from dsmotion.learners.seds.objective import OBJECTIVES
from dsmotion.learners.seds.repair import CheckSetup, check_and_repair, failure_probe
from dsmotion.learners.seds.result import SEDSResult, _Candidate
from dsmotion.learners.seds.schedule import candidate_threads, further_candidates, run_candidates
from dsmotion.learners.seds.training import TrainingSet, jittered, rate_spec, training_data

__all__ = ["INITIALISATIONS", "SEDS"]

#: Accepted values of ``init``.
INITIALISATIONS = ("mixed", "em", "split")


def _is_k_range(v: Any) -> bool:
    lo, hi = v
    ints = all(isinstance(k, (Integral, np.integer)) and not isinstance(k, bool) for k in (lo, hi))
    return ints and 1 <= lo <= hi


_POSITIVE = [Interval(Real, 0.0, None, closed="neither")]
_NON_NEGATIVE = [Interval(Real, 0.0, None)]


class SEDS(Learner):
    r"""Learn a SEDS model (thesis Def. 3.10) from demonstrations.

    ``SEDS(**options).fit(demos)`` returns a :class:`dsmotion.SEDSModel` (evaluated by the Rust
    core, which refuses any A_k with A_k + A_kᵀ not negative definite).  Every option has a
    default tuned on the 26 single-pattern LASA shapes (``docs/seds.md``).

    Parameters
    ----------
    n_components : int or "bic"
        Number of Gaussians K (>= 1; the default at most half the distinct training points), or
        ``"bic"`` to pick K in ``k_range`` by the Bayesian information criterion −2 log L +
        p log n of the trained model.  With ``objective="likelihood"`` L is the joint likelihood
        and p = K(1 + 2d + 2d²) − 1 (thesis 3.19); the regression objectives do not model ẋ's
        spread, so their L is that of Gaussian residuals, n·d·log(MSE/d) + p log n with
        p = K(1 + 2d + d(d+1)/2) − 1.
    objective : {"seds_error", "likelihood", "mse"}
        ``"likelihood"``: the negative mean log-likelihood of the joint density (thesis Eq. 3.16,
        Def. 3.15).  ``"mse"``: the mean squared velocity error (T-RO 2011, Eq. 16).
        ``"seds_error"`` (default): the paper's own error measure ē (T-RO 2011, Eq. 23: direction
        and *relative* speed error per point), smoothed at 0; the only one of the three reaching
        ē <= 0.19 on LASA (``docs/seds.md``).  All three obey the constraints (3.18).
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
    max_slope : float or None
        Soft cap on every slope, ‖A_k‖_F ≤ ``max_slope`` / (longest demonstration duration)
        (a squared hinge added to the objective, :func:`~.fitting.slope_penalty`; None: no
        cap).  The data terms can lower J without end by a component that fades over the data
        while its A_k grows; the default keeps every component's linear field stable under the
        convergence check's RK4 step (1/400 of the longest duration), and LASA's fits stay below
        it.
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

    jitter : float
        Standard deviation of the training copies' displacement across the demonstrated
        velocity, as a fraction of the data's extent (:func:`~.training.jittered`: noise
        injection, a smoothness prior next to the data; 0 disables), and at most
        ``JITTER_TAPER`` × the point's distance to the goal.  Without it a reproduction started
        a few millimetres beside a demonstration met a sharp switch between components: the
        default 0.02 takes LASA's split-protocol test vRMSE from 11.54 to 9.6 mm/s
        (docs/seds.md §10).
    n_jitter : int
        Number of jittered copies of every training point (0 disables).
    jitter_weight : float
        Weight of each copy relative to its original point.

    Every length (tolerances, regulariser points, covariance floors) is relative to the data's
    extent: training runs in the coordinates (x − x*)/s of :class:`~dsmotion.learners._prepare.Frame`, so a fit in millimetres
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

    _parameter_constraints: ClassVar[dict[str, list[Any]]] = {
        "n_components": [Interval(Integral, 1, None), Options("bic")],
        "objective": [Options(*OBJECTIVES)],
        "n_restarts": [Interval(Integral, 1, None)],
        "max_iter": [Interval(Integral, 1, None)],
        "seed": [Interval(Integral, 0, None)],
        "subsample": [Interval(Integral, 1, None), Options("auto")],
        "init": [Options(*INITIALISATIONS)],
        "k_range": [
            Check(
                "a pair (k_min, k_max) of ints with 1 <= k_min <= k_max",
                _is_k_range,
                lambda v: (int(v[0]), int(v[1])),
            )
        ],
        "tol": _POSITIVE,
        "screen_iter": [Interval(Integral, 1, None)],
        "max_points": [Interval(Integral, 2, None)],
        "slow_fraction": _NON_NEGATIVE,
        "eps_a": _POSITIVE,
        "reg": _POSITIVE,
        "eps_sigma": _POSITIVE,
        "eps_s": _POSITIVE,
        "min_rate": _NON_NEGATIVE,
        "rate_weight": _NON_NEGATIVE,
        "n_rate_points": [Interval(Integral, 0, None)],
        "rate_exclusion": _NON_NEGATIVE,
        "max_slope": [*_POSITIVE, NONE],
        "n_goal_rate_points": [Interval(Integral, 0, None)],
        "goal_rate_radius": _POSITIVE,
        "extra_rate_points": [NONE, Points(1)],
        "check_convergence": [BOOLEAN],
        "n_check": [Interval(Integral, 1, None)],
        "check_horizon": _POSITIVE,
        "max_repairs": [Interval(Integral, 0, None)],
        "repair_iter": [Interval(Integral, 1, None)],
        "n_candidates": [Interval(Integral, 1, None)],
        "trim_rest": [BOOLEAN, DICT],
        "speed_limit_factor": [*_POSITIVE, NONE],
        "jitter": _NON_NEGATIVE,
        "n_jitter": [Interval(Integral, 0, None)],
        "jitter_weight": _POSITIVE,
    }

    def __init__(
        self,
        n_components: int | str = DEFAULT_K,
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
        max_slope: float | None = 800.0,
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
        jitter: float = 0.02,
        n_jitter: int = 1,
        jitter_weight: float = 0.3,
    ) -> None:
        self.n_components = n_components
        self.objective = objective
        self.n_restarts = n_restarts
        self.max_iter = max_iter
        self.seed = seed
        self.subsample = subsample
        self.init = init
        self.k_range = k_range
        self.tol = tol
        self.screen_iter = screen_iter
        self.max_points = max_points
        self.slow_fraction = slow_fraction
        self.eps_a = eps_a
        self.reg = reg
        self.eps_sigma = eps_sigma
        self.eps_s = eps_s
        self.min_rate = min_rate
        self.rate_weight = rate_weight
        self.n_rate_points = n_rate_points
        self.rate_exclusion = rate_exclusion
        self.max_slope = max_slope
        self.n_goal_rate_points = n_goal_rate_points
        self.goal_rate_radius = goal_rate_radius
        self.extra_rate_points = extra_rate_points
        self.check_convergence = check_convergence
        self.n_check = n_check
        self.check_horizon = check_horizon
        self.max_repairs = max_repairs
        self.repair_iter = repair_iter
        self.n_candidates = n_candidates
        self.trim_rest = trim_rest
        self.speed_limit_factor = speed_limit_factor
        self.jitter = jitter
        self.n_jitter = n_jitter
        self.jitter_weight = jitter_weight
        self._validate_params()

    def _check_params(self, p: SimpleNamespace) -> None:
        if p.reg <= max(p.eps_sigma, p.eps_s):
            raise invalid(
                "reg",
                p.reg,
                f"greater than eps_sigma ({p.eps_sigma:g}) and eps_s ({p.eps_s:g}), so initial "
                "covariances clear their floors",
            )

    # --- public ---------------------------------------------------------------------------------
    @property
    def model_(self) -> SEDSModel | SpeedLimitedDS:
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
    def seds_model_(self) -> SEDSModel:
        """The SEDS model inside ``model_`` (data units)."""
        try:
            return self._seds_model
        except AttributeError:
            raise NotFittedError("SEDS.seds_model_ is only available after fit()") from None

    @property
    def metadata_(self) -> dict[str, Any]:
        """JSON-able training summary (method, options that matter, diagnostics)."""
        r, p = self.result_, self._p
        return {
            "method": "seds",
            "objective": r.objective,
            "n_components": r.n_components,
            "n_parameters": r.n_parameters,
            "objective_value": r.objective_value,
            "n_iter": r.n_iter,
            "n_restarts": r.n_restarts,
            "best_restart": r.best_restart,
            "init": p.init,
            "converged": r.converged,
            "train_time_s": r.train_time_s,
            "cpu_time_s": r.cpu_time_s,
            "n_train_points": r.n_train_points,
            "subsample": r.subsample,
            "position_scale": r.position_scale,
            "velocity_scale": r.velocity_scale,
            "seed": r.seed,
            "max_iter": p.max_iter,
            "eps_a": p.eps_a,
            "max_slope": p.max_slope,
            "n_goal_rate_points": p.n_goal_rate_points,
            "goal_rate_radius": p.goal_rate_radius,
            "n_extra_rate_points": 0
            if p.extra_rate_points is None
            else int(p.extra_rate_points.shape[0]),
            "bic": None if r.bic is None else {str(k): float(v) for k, v in r.bic.items()},
            "convergence_check": dict(r.convergence_check),
            "n_candidates": r.n_candidates,
            "data_objective_value": r.data_objective_value,
            "jitter": p.jitter if p.n_jitter > 0 else 0.0,
        }

    def fit(self, demonstrations: Any, *, dt: Any = None, t: Any = None) -> Any:
        """Train on ``demonstrations`` and return the model (also ``self.model_``).

        The demonstrations (any form of :func:`~dsmotion.learners._base.to_demonstrations`) are
        prepared (``trim_rest``), training happens in the normalised coordinates of
        :class:`~dsmotion.learners._prepare.Frame` (goal at the origin, lengths over the
        data's extent), the SEDS model is mapped back to data units and wrapped in the speed
        limit (``speed_limit_factor``).  The acceptance check of
        :mod:`dsmotion.learners.acceptance` runs last; a failure that the convergence repair
        could not remove is a :class:`~dsmotion.errors.FitWarning`, with ``result_.accepted``
        False.

        Returns
        -------
        SpeedLimitedDS or SEDSModel
            The speed-limited SEDS model (the bare :class:`~dsmotion.SEDSModel` with
            ``speed_limit_factor=None``); its goal is the demonstrations' goal.

        Raises
        ------
        InvalidInputError
            ``demonstrations`` is not one of the accepted forms.
        DemonstrationError
            No motion in the data (every position the same, or every velocity zero).
        InvalidParameterError
            ``n_components`` (or all of ``k_range``) asks for more components than the data
            support: fewer than 2 distinct training points per component.
        """
        return super().fit(demonstrations, dt=dt, t=t)

    # --- the candidates -------------------------------------------------------------------------
    def _fit(self, demos: Demonstrations, p: SimpleNamespace) -> SEDSModel | SpeedLimitedDS:
        t0, c0 = time.perf_counter(), time.process_time()
        raw = demos
        self._p = p
        on = isinstance(p.trim_rest, bool) and p.trim_rest
        v_max = _speed_limit(raw, p.speed_limit_factor)
        trim = dict(LEARNER_TRIM) if on else p.trim_rest
        cands = self._candidates(raw, p, trim, v_max)
        accepted = [c for c in cands if c.accepted]
        if not accepted and on and p.check_convergence:
            # last repair: the demonstrations' slow starts (kept by LEARNER_TRIM) can make the
            # field crawl where one demonstration's start lies on another's early path; the
            # shared default trimming also drops the acceleration phase (below 20 % of the peak)
            with _progress.task("SEDS: refit without the acceleration phase"):
                cands.append(self._candidate(raw, p, True, v_max, p.seed))
            accepted = [c for c in cands if c.accepted]
        if accepted:
            best = min(accepted, key=lambda c: c.data_value)
        else:
            best = max(cands, key=lambda c: c.score)  # first of the best scores
        self._seds_model, self._result, self._fit_params = best.model, best.result, best.params
        model = _speed_limited(self._seds_model, v_max)
        self._model = model
        r = self._result
        r.n_candidates = len(cands)
        finish_fit(self, model, raw, best.report)
        r.train_time_s = time.perf_counter() - t0
        r.cpu_time_s = time.process_time() - c0
        return model

    def _candidates(self, raw, p, trim, v_max) -> list[_Candidate]:
        """The first fit and, when it needed the check's repairs (each costs accuracy) or still
        fails the acceptance check, the seeds ``seed + 1``, … (docs/seds.md §9, "Candidates"),
        on :func:`~.schedule.candidate_threads` threads, started when the first fit begins its
        repairs (:func:`~.schedule.run_candidates`: the same fits as one after the other)."""
        seeds = [p.seed + j for j in range(1, p.n_candidates)] if p.check_convergence else []
        with _progress.task("SEDS: candidate fits", total=p.n_candidates) as task:
            with _blas_single_thread():  # held here while the threads train
                return run_candidates(
                    lambda start: self._candidate(raw, p, trim, v_max, p.seed, start),
                    lambda s: self._candidate(raw, p, trim, v_max, s),
                    seeds,
                    candidate_threads(),
                    lambda c: further_candidates(c.rounds, c.accepted, c.repairs_raised),
                    task.advance,
                )

    def _candidate(
        self,
        raw: Demonstrations,
        p: SimpleNamespace,
        trim: bool | dict[str, Any],
        v_max: float | None,
        seed: int,
        on_repair: Any = None,
    ) -> _Candidate:
        """One fit on ``prepare(raw, trim_rest=trim)`` with ``seed``, and the acceptance check
        of its model; the score is the fraction of the check's demo-start reproductions and box
        starts that arrive; ``on_repair`` is called when the check begins its first repair."""
        demos = prepare(raw, trim_rest=trim)
        frame = Frame.of(demos)
        starts, dts = _demo_check(frame, raw)
        vmax_n = None if v_max is None else float(frame.velocities(v_max))
        setup = CheckSetup(int(seed), starts, dts, vmax_n, on_repair)
        extra = None
        if p.extra_rate_points is not None:
            if p.extra_rate_points.shape[1] != demos.dim:
                raise InvalidParameterError(
                    f"invalid parameter `extra_rate_points`: {p.extra_rate_points.shape[1]}-D "
                    f"points for {demos.dim}-D demonstrations (must match their dimension)"
                )
            extra = frame.positions(p.extra_rate_points)
        with _blas_single_thread():
            r, params, sx, sv = self._train(frame.demos(demos), extra, p, setup)
        s = frame.scale
        seds = model_from(params, sx * s, sv * s, frame.goal)
        r.position_scale, r.velocity_scale, r.data_scale = sx * s, sv * s, s
        r.trim_rest = trim
        c = r.convergence_check
        score = tuple(
            1.0 if c.get(k) is None else float(c[k]) for k in ("demo_starts_reached", "reached")
        )
        report = check_acceptance(_speed_limited(seds, v_max), raw)
        return _Candidate(
            score=score,
            model=seds,
            result=r,
            params=params,
            accepted=bool(report.accepted),
            report=report,
            rounds=int(c.get("rounds", 0)),
            data_value=float(r.data_objective_value),
        )

    # --- one fit in normalised coordinates ------------------------------------------------------
    def _train(self, demos: Demonstrations, extra: np.ndarray | None, p, setup: CheckSetup):
        """The fit in normalised coordinates (``demos`` from ``Frame.demos``, goal 0, ``extra``
        the extra rate points there).  Returns the result, the parameters, s_x and s_v."""
        goal = np.asarray(demos.goal, dtype=np.float64)
        X, V, W, segments, step = training_data(demos, goal, p)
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
        rate = rate_spec(demos, goal, Xn, sx, sv, p, setup.seed, extra)
        data = TrainingSet(Xn, Vn, W, [seg / sx for seg in segments], rate)
        if p.jitter > 0 and p.n_jitter > 0:
            rng = np.random.default_rng(np.random.SeedSequence([setup.seed, 13]))
            data = jittered(data, p.jitter / sx, p.n_jitter, p.jitter_weight, rng)
        ss = np.random.SeedSequence(setup.seed)
        probe = failure_probe(demos, goal, sx, sv, setup) if p.check_convergence else None
        K, fit, bics = choose_k(data, n, d, step, ss, p, self.get_params(), probe)
        check: dict[str, Any] = {"rounds": 0, "reached": None, "n_starts": 0}
        if p.check_convergence:
            model = model_from(fit.params, sx, sv, goal)
            model, check = check_and_repair(fit, model, demos, goal, sx, sv, p, setup)
        t = (
            2 * d * (d + 1) // 2
            + d * (d - 1) // 2
            + (d * (d + 1) // 2 if p.objective == "likelihood" else 0)
        )
        result = SEDSResult(
            objective=p.objective,
            objective_value=float(fit.value),
            n_components=K,
            n_parameters=K * (1 + d + t),
            n_iter=fit.n_iter,
            n_evaluations=fit.n_eval,
            n_restarts=len(fit.values),
            restart_values=[float(v) for v in fit.values],
            restart_inits=fit.inits,
            best_restart=fit.best,
            converged=fit.converged,
            message=fit.message,
            train_time_s=0.0,
            cpu_time_s=0.0,
            n_train_points=n,
            subsample=step,
            position_scale=sx,
            velocity_scale=sv,
            bic=bics,
            convergence_check=check,
            seed=setup.seed,
            data_objective_value=float(fit.problem.data_term()(fit.theta)),
        )
        return result, fit.params, sx, sv
