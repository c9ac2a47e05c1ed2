"""The LMDS learner: :class:`LMDS` fits a base system, then the modulation GP over it, checks
the result and repairs it where it can (see :mod:`dsmotion.learners.lmds`)."""

from __future__ import annotations

import inspect
import time
import warnings
from types import SimpleNamespace
from typing import Any, ClassVar

import numpy as np

from dsmotion import _progress
from dsmotion.core import DynamicalSystem, LMDSModel, SpeedLimitedDS
from dsmotion.data.demonstrations import Demonstrations
from dsmotion.errors import FitWarning, InvalidParameterError, NotFittedError
from dsmotion.learners import make_learner, method_info
from dsmotion.learners._base import Learner
from dsmotion.learners._prepare import Frame, data_scale
from dsmotion.learners.acceptance import finish_fit
from dsmotion.learners.seds import (
    _demo_check,
    _prepared,
    _speed_limit,
    _speed_limited,
)
from dsmotion.learners.seds.repair import _box_reach

from .check import box_setup, demo_reach, record_from_acceptance
from .modulation import fit_modulation, single_threaded_blas
from .params import DEFAULT_MAX_POINTS, PARAMETER_CONSTRAINTS, check_params
from .targets import check_demos, kind_for
from .update import lmds_update

__all__ = ["LMDS"]


#: box starts of a base learner's own convergence check (where it has one, ``n_check``: SEDS's
#: default); ``base_options`` override it.  100 made the fit 1.15x faster on the LASA bench but
#: moved the mean endpoint error 12 % up ("all", 26 shapes): docs/lmds.md §10.2
BASE_N_CHECK = 500


def unwrap(model: Any) -> Any:
    """The model inside a :class:`~dsmotion.SpeedLimitedDS` (the model itself otherwise)."""
    while isinstance(model, SpeedLimitedDS):
        model = model.base
    return model


class LMDS(Learner):
    """Learn a locally modulated DS ``ẋ = (1 + κ(x)) R(x) f(x)`` over a base system.

    Parameters
    ----------
    base : str, DynamicalSystem or learner, default "seds"
        A fitted model used as is, a method name of :func:`dsmotion.learners.make_learner`
        (``"linear"``, ``"seds"``, ``"diffeo"``, …; fitted on the same demonstrations first, with
        ``base_options``), or an object with ``fit(demonstrations)``.
    base_options : dict, optional
        Options of the base learner (only with a name).
    kind : {"angle", "axis_angle", "axis_gamma"}, optional
        GP outputs; default ``"angle"`` in 2-D and ``"axis_angle"`` in 3-D.
    learn_speed : bool, default False
        Also learn the speed factor ``κ``.
    selection : {"sparse", "average", "all"}, default "sparse"
    order : {"time", "demo"}, default "time"
        Order in which the sparse rule visits the points: ``"time"`` interleaves the demonstrations
        by phase ``(t − t₀)/(t_end − t₀)`` (all starts first, all ends last), ``"demo"`` takes one
        demonstration after the other.
    max_points : int, default 200
        Cap on the number of GP points (evaluation cost grows linearly with it). :meth:`update`
        keeps to the same total unless given a larger one.
    angle_threshold : float, default 0.15
        Sparse selection: angle error (rad) above which a point is added.
    speed_threshold : float, default 0.3
        Sparse selection: relative speed error above which a point is added.
    min_gain : float, default 0.1
        Sparse selection: a point is added only if the GP's posterior variance there,
        ``var/(var + σ_n²)``, is at least this (the fraction of its residual the addition removes).
    n_passes : int, default 2
        Sparse selection: passes over the data.
    n_average : int, default 100
        ``"average"`` selection: number of points on the average trajectory.
    max_candidates : int, default 1500
        Demonstration points are thinned evenly to at most this many before selection.
    length_scale : float or array_like of shape (d,), optional
    signal_variance, noise_variance : float, optional
        Kernel hyperparameters. Those given are held fixed; the others are fitted by maximum
        marginal likelihood (or, with ``optimize=False``, set by a data-scale heuristic: ``ℓ`` the
        geometric mean of its bounds, ``σ_f²`` the mean square of the targets, ``σ_n²`` half the
        largest noise ratio times ``σ_f²``).
    optimize : bool, default True
    min_length_scale, max_length_scale : float, default 0.04, 0.08
        Bounds of the fitted length scales, as fractions of the bounding-box diagonal.
    max_noise_ratio : float, default 0.25
        Upper bound of the fitted ``σ_n²/σ_f²`` (the posterior mean depends on ``ℓ`` and this ratio
        only; the bound keeps the GP from explaining the modulation away as noise).
    hp_points : int, default 200
        Number of (evenly thinned) points used to fit the hyperparameters.
    goal_radius, blend_width : float, optional
        ``M = I`` for ``‖x − x*‖ ≤ goal_radius``, smoothstep blend of ``blend_width`` beyond it;
        default ``goal_fraction`` and ``blend_fraction`` times the bounding-box diagonal. Points
        closer to the goal than ``goal_radius + blend_width`` are not used.
    goal_fraction, blend_fraction : float, default 0.02, 0.03
    kappa_min : float, default -0.9
        Lower clip of ``κ`` (``−1 < κ_min ≤ 0``) — keeps ``M`` full rank.
    kappa_max : float or None, default 3.0
        Upper clip of ``κ`` (targets and evaluation), or None for none.
    min_speed : float, default 0.0
        Points slower than this fraction of their demonstration's top speed are not used (near rest
        the direction of the estimated velocity is noise).
    max_overshoot : float or None, default 1.5
        Guard against GP overshoot: if the rotation angle of the fitted GP mean anywhere in the box
        1.5× the data (4000 fixed random points, 3-D: 8000) exceeds this multiple of the largest
        target angle (+0.05 rad), the noise variance is raised 4× at a time (at most 8 times) until it
        does not. None disables it.
    check_convergence : bool, default True
        After fitting, integrate ``n_check`` random starts of the 1.5× bounding box (the box of
        :func:`dsmotion.metrics.convergence_rate`) by RK4 (twice the metric's step) for
        ``check_horizon`` × the longest demonstration's duration (tolerance 1 % of the diagonal).
        The modulation steers flows into places the base's own check never visits; where the base is slow there (a SEDS base
        on LASA BendedLine: 0.3 mm/s at 24 mm from the goal, next to the data), LMDS starts
        stall.  If some starts fail and the base is a method name whose learner takes
        ``extra_rate_points`` (SEDS), 8 points of each failed path are added to them, and the
        base and the modulation are fitted again (at most ``max_repairs`` rounds).  The outcome
        is in ``result_.convergence_check`` and the metadata.
        The check also reproduces every demonstration from its own start (2 × its motion
        duration, tolerance 1 % of the extent) and repairs a reproduction that does not arrive
        the same way.  Over a base that cannot be refitted (a fitted model, a learner without
        ``extra_rate_points``: diffeo, linear) the check could only report, so it does not
        integrate: ``result_.convergence_check`` then holds the acceptance check's random-start
        rate and demo-start arrivals (``"source": "acceptance"``; :mod:`.check`).
    n_check, check_horizon, max_repairs : int, float, int, default 100, 4.0, 2
        See ``check_convergence``.  A base learner with a check of its own (SEDS) runs it with
        :data:`BASE_N_CHECK` box starts unless ``base_options`` say otherwise.
    trim_rest : bool or dict, default True
        Data preparation (:func:`dsmotion.learners._prepare.prepare`): ``True`` trims the rests at
        both ends (:data:`~dsmotion.learners.seds.LEARNER_TRIM`, as SEDS), ``False`` keeps the data
        as given, a dict passes options to :func:`dsmotion.data.preprocess.trim_rest`.  A base
        fitted by name gets the prepared demonstrations (with ``trim_rest=False``).
    speed_limit_factor : float or None, default 1.25
        The returned model is :class:`~dsmotion.SpeedLimitedDS` over the LMDS model at this factor
        times the demonstrations' peak speed (None: the bare :class:`~dsmotion.LMDSModel`).  A base
        fitted by name is not limited itself, but its own checks see it under the same limit.

    The modulation is fitted in the normalised coordinates of
    :class:`~dsmotion.learners._prepare.Frame` (goal at the origin, lengths over the data's extent, on a
    fixed grid); ``goal_radius``, ``blend_width`` and ``length_scale`` are in data units, the
    fractions relative to the data.  So a fit in millimetres is the fit in metres up to the unit.

    Attributes (after ``fit``)
    --------------------------
    model_ : dsmotion.SpeedLimitedDS or dsmotion.LMDSModel
        The returned model.
    lmds_model_ : dsmotion.LMDSModel
        The LMDS model inside it.
    base_model_ : DynamicalSystem
    hyperparameters_ : Hyperparameters
    result_ : LMDSResult
    metadata_ : dict (JSON-able)
    """

    _parameter_constraints: ClassVar[dict[str, list[Any]]] = PARAMETER_CONSTRAINTS

    def __init__(
        self,
        base: Any = "seds",
        base_options: dict | None = None,
        *,
        kind: str | None = None,
        learn_speed: bool = False,
        selection: str = "sparse",
        order: str = "time",
        max_points: int = DEFAULT_MAX_POINTS,
        angle_threshold: float = 0.15,
        speed_threshold: float = 0.3,
        min_gain: float = 0.1,
        n_passes: int = 2,
        n_average: int = 100,
        max_candidates: int = 1500,
        length_scale: Any = None,
        signal_variance: float | None = None,
        noise_variance: float | None = None,
        optimize: bool = True,
        min_length_scale: float = 0.04,
        max_length_scale: float = 0.08,
        max_noise_ratio: float = 0.25,
        hp_points: int = 200,
        goal_radius: float | None = None,
        blend_width: float | None = None,
        goal_fraction: float = 0.02,
        blend_fraction: float = 0.03,
        kappa_min: float = -0.9,
        kappa_max: float | None = 3.0,
        min_speed: float = 0.0,
        max_overshoot: float | None = 1.5,
        check_convergence: bool = True,
        n_check: int = 100,
        check_horizon: float = 4.0,
        max_repairs: int = 2,
        trim_rest: bool | dict = True,
        speed_limit_factor: float | None = 1.25,
    ) -> None:
        self.base, self.base_options, self.kind = base, base_options, kind
        self.learn_speed, self.selection, self.order = learn_speed, selection, order
        self.max_points, self.angle_threshold = max_points, angle_threshold
        self.speed_threshold, self.min_gain = speed_threshold, min_gain
        self.n_passes, self.n_average, self.max_candidates = n_passes, n_average, max_candidates
        self.length_scale, self.optimize = length_scale, optimize
        self.signal_variance, self.noise_variance = signal_variance, noise_variance
        self.min_length_scale, self.max_length_scale = min_length_scale, max_length_scale
        self.max_noise_ratio, self.hp_points = max_noise_ratio, hp_points
        self.goal_radius, self.blend_width = goal_radius, blend_width
        self.goal_fraction, self.blend_fraction = goal_fraction, blend_fraction
        self.kappa_min, self.kappa_max = kappa_min, kappa_max
        self.min_speed, self.max_overshoot = min_speed, max_overshoot
        self.check_convergence, self.n_check = check_convergence, n_check
        self.check_horizon, self.max_repairs = check_horizon, max_repairs
        self.trim_rest, self.speed_limit_factor = trim_rest, speed_limit_factor
        self._validate_params()

    def _check_params(self, p: SimpleNamespace) -> None:
        check_params(p)

    # ---------------------------------------------------------------------------------------------
    def _fit_base(self, p: SimpleNamespace, demos: Demonstrations):
        """The base model (fitted on ``demos`` unless given as a model), its name and fit time."""
        t0 = time.perf_counter()
        if isinstance(p.base, DynamicalSystem):
            model, name = p.base, type(p.base).__name__
        elif isinstance(p.base, str):
            learner = self._base_learner(p)
            model, name = self._fit_base_learner(learner, demos), p.base
            self.base_learner_ = learner
        else:
            model, name = self._fit_base_learner(p.base, demos), type(p.base).__name__
            self.base_learner_ = p.base
        model = unwrap(model)
        elapsed = time.perf_counter() - t0 if not isinstance(p.base, DynamicalSystem) else 0.0
        if not isinstance(model, DynamicalSystem):
            raise InvalidParameterError(
                f"invalid parameter `base`: the base learner returned a {type(model).__name__}, "
                "not a dsmotion.DynamicalSystem"
            )
        if model.dim != demos.dim:
            raise InvalidParameterError(
                f"invalid parameter `base`: a {model.dim}-D model for {demos.dim}-D demonstrations"
            )
        bgoal = model.goal
        if bgoal is not None:
            gap = float(np.linalg.norm(np.asarray(bgoal) - demos.goal))
            if gap > max(demos.goal_tolerance, 1e-9 * max(1.0, demos.bounding_box_diagonal())):
                raise InvalidParameterError(
                    f"invalid parameter `base`: its goal {np.asarray(bgoal).tolist()} is "
                    f"{gap:.6g} from the demonstrations' goal {demos.goal.tolist()}"
                )
        return model, name, elapsed

    def _base_learner(self, p: SimpleNamespace, **extra: Any) -> Any:
        """The base learner named by ``base``: on the demonstrations LMDS has prepared already
        (``trim_rest=False``) and under the speed limit of the final model
        (``speed_limit_factor``), where the learner takes those options; ``base_options`` and
        ``extra`` override.

        The limit is for the base's own choices only (:meth:`_fit_base` unwraps the model; LMDS
        limits the modulated model as a whole): SEDS keeps the first of its candidate fits
        that passes the acceptance check, and an unlimited SEDS model fails its speed
        criterion almost always (LASA: 3–14× the peak speed in the 2× box), so every candidate
        failed and SEDS fitted all ``n_candidates`` seeds to keep the first one anyway."""
        params = _signature(p.base)
        # SEDS's jittered copies (on by default since e41ccde) stay off under LMDS: over them
        # LASA CShape's LMDS fit failed the acceptance check (a demo start 13 mm out after 2x)
        # its own convergence check with BASE_N_CHECK box starts (docs/lmds.md §10.2)
        limits = (
            ("trim_rest", False),
            ("speed_limit_factor", p.speed_limit_factor),
            ("jitter", 0.0),
            ("n_check", BASE_N_CHECK),
        )
        own = {k: v for k, v in limits if k in params}
        learner = make_learner(p.base, **{**own, **(p.base_options or {}), **extra})
        learner._skip_acceptance = True  # LMDS checks the final model, not its base
        return learner

    @staticmethod
    def _fit_base_learner(learner: Any, demos: Demonstrations) -> Any:
        """``learner.fit(demos)``; a base's own acceptance warning is not the final model's."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FitWarning)
            return learner.fit(demos)

    # ---------------------------------------------------------------------------------------------
    def _fit(self, demonstrations: Demonstrations, p: SimpleNamespace) -> Any:
        """Fit the base (if needed), then the modulation GP; check and repair; return the model
        under the speed limit (:meth:`Learner.fit <dsmotion.learners._base.Learner.fit>`)."""
        raw = check_demos(demonstrations)
        demos = _prepared(raw, p.trim_rest)
        frame = Frame.of(demos)
        nd = frame.demos(demos)
        self._params_ = p
        self._v_max = _speed_limit(raw, p.speed_limit_factor)
        starts_n, self._demo_dt = _demo_check(frame, raw)
        self._demo_starts = starts_n * frame.scale + frame.goal
        kind = kind_for(p.kind, demos.dim)
        base_model, base_name, base_time = self._fit_base(p, demos)
        with single_threaded_blas():
            model = self._fit_modulation(p, frame, nd, kind, base_model, base_name, base_time)
            check = {"rounds": 0}
            repairable = self._can_repair(p)
            if p.check_convergence and repairable:
                model, check = self._check_and_repair(p, frame, demos, nd, kind, model, base_name)
            self.result_.convergence_check = check
        self.demonstrations_ = demos
        final = _speed_limited(model, self._v_max)
        self.model_ = final
        finish_fit(self, final, raw)
        self._check_record(p, repairable)
        return final

    def _check_record(self, p: SimpleNamespace, repairable: bool) -> None:
        """``result_.convergence_check`` from the acceptance check where the own check did not
        integrate the final model: over a base it cannot repair, and after the last repair
        round (``max_repairs``), whose model only the acceptance check measures."""
        check, report = self.result_.convergence_check, self.result_.acceptance
        if not p.check_convergence or report is None:
            check.pop("pending", None)
        elif not repairable:
            self.result_.convergence_check = record_from_acceptance(report)
        elif "pending" in check:
            t_check = check.pop("pending")
            record = record_from_acceptance(report)
            record.update(check, time_s=time.perf_counter() - t_check)
            self.result_.convergence_check = record

    def _can_repair(self, p: SimpleNamespace) -> bool:
        """The convergence check can refit the base (a named learner with rate points: SEDS)."""
        learner = getattr(self, "base_learner_", None)
        return isinstance(p.base, str) and hasattr(learner, "extra_rate_points")

    def _fit_modulation(self, p, frame, nd, kind, base_model, base_name, base_time) -> LMDSModel:
        """:func:`~dsmotion.learners.lmds.modulation.fit_modulation`, stored on the learner."""
        model, hyper, result = fit_modulation(p, frame, nd, kind, base_model, base_name, base_time)
        self.lmds_model_ = model
        self.base_model_ = base_model
        self.hyperparameters_ = hyper
        self.result_ = result
        return model

    def _check_and_repair(self, p, frame, demos, nd, kind, model, base_name):
        """The ``check_convergence`` loop (class docstring), on the model as returned (under its
        speed limit).  Besides the box starts, every demonstration is reproduced from its own
        start for 2 × its motion duration (tolerance 1 % of the extent: the acceptance
        criterion); a failed reproduction is repaired like a failed box start."""
        tol = 0.01 * float(demos.bounding_box_diagonal())
        starts, dt, n_steps = box_setup(demos, p.n_check, p.check_horizon)
        demo_tol = 0.01 * data_scale(demos)
        goal = np.asarray(model.goal, dtype=np.float64)
        learner = self.base_learner_
        extra = [] if learner.extra_rate_points is None else [learner.extra_rate_points]
        rounds, base_time = 0, self.result_.base_fit_time_s
        t_check = time.perf_counter()
        with _progress.task("LMDS: convergence check and repair", total=None) as task:
            while True:
                if rounds >= p.max_repairs:  # no refit left: the acceptance check measures it
                    return model, {"rounds": rounds, "repaired": True, "pending": t_check}
                limited = _speed_limited(model, self._v_max)
                reached, samples = _box_reach(limited, starts, goal, tol, dt, n_steps)
                d_reached, d_samples = demo_reach(
                    limited, self._demo_starts, self._demo_dt, goal, demo_tol
                )
                frac = float(np.mean(reached)) if reached.size else 1.0
                if reached.all() and d_reached.all():
                    break
                rounds += 1
                task.describe(f"LMDS: repairing the base (round {rounds})")
                pts = np.vstack([samples.reshape(-1, demos.dim), d_samples.reshape(-1, demos.dim)])
                extra.append(pts[np.linalg.norm(pts - goal, axis=1) > tol])
                t0 = time.perf_counter()
                learner = self._base_learner(p, extra_rate_points=np.vstack(extra))
                base_model = unwrap(self._fit_base_learner(learner, demos))
                self.base_learner_ = learner
                base_time += time.perf_counter() - t0
                model = self._fit_modulation(p, frame, nd, kind, base_model, base_name, base_time)
        return model, {
            "rounds": rounds,
            "reached": frac,
            "n_starts": int(starts.shape[0]),
            "demo_starts_reached": float(np.mean(d_reached)),
            "repaired": True,
            "time_s": time.perf_counter() - t_check,
        }

    # ---------------------------------------------------------------------------------------------
    def update(
        self,
        new_demonstrations: Demonstrations,
        *,
        selection: str = "sparse",
        max_points: int | None = None,
    ) -> Any:
        """Add demonstrations to the fitted model (Kronander et al. 2015): new GP points are
        chosen from ``new_demonstrations`` only; the base and the hyperparameters are kept.
        ``max_points`` caps the total (default: the larger of the learner's ``max_points`` and the
        current size).

        The new demonstrations are prepared like those of :meth:`fit` (``trim_rest``).  Returns
        the new model under the fit's speed limit (also stored as ``model_``; the bare
        :class:`~dsmotion.LMDSModel` is ``lmds_model_``); the previous model object is
        unchanged.  See :func:`~dsmotion.learners.lmds.update`.
        """
        if not hasattr(self, "model_"):
            raise NotFittedError("LMDS.update: call fit before update")
        p = self._validate_params()
        new = _prepared(check_demos(new_demonstrations, "new_demonstrations"), p.trim_rest)
        cap = max(p.max_points, self.lmds_model_.gp.n_points) if max_points is None else max_points
        options = {k: getattr(p, k) for k in _UPDATE_OPTIONS}
        with single_threaded_blas():
            model, info = lmds_update(
                self.lmds_model_, new, selection=selection, max_points=cap, **options
            )
        self.lmds_model_ = model
        self.model_ = _speed_limited(model, self._v_max)
        if _same_goal(self.demonstrations_, new):
            self.demonstrations_ = self.demonstrations_.with_trajectories(
                list(self.demonstrations_.trajectories) + list(new.trajectories),
                goal=self.demonstrations_.goal,
            )
        self.result_.n_updates += 1
        self.result_.n_points = int(model.gp.n_points)
        self.result_.updates.append(info)
        return self.model_

    @property
    def metadata_(self) -> dict:
        """A small JSON-able record of the fit (for model files)."""
        if not hasattr(self, "result_"):
            raise NotFittedError("LMDS.metadata_: call fit first")
        r = self.result_
        return {
            "method": "lmds",
            "base": r.base,
            "kind": r.kind,
            "selection": r.selection,
            "learn_speed": r.learn_speed,
            "n_points": r.n_points,
            "n_demos": r.n_demos,
            "goal_radius": r.goal_radius,
            "blend_width": r.blend_width,
            "kappa_min": self._params_.kappa_min,
            "kappa_max": self._params_.kappa_max,
            **r.hyperparameters,
            "log_marginal_likelihood": r.hyperparameter_fit.get("lml"),
            "fit_time_s": r.fit_time_s,
            "base_fit_time_s": r.base_fit_time_s,
            "n_updates": r.n_updates,
            "convergence_check": dict(r.convergence_check),
            **({"base_metadata": bm} if (bm := self._base_metadata()) is not None else {}),
        }

    def _base_metadata(self) -> dict | None:
        learner = getattr(self, "base_learner_", None)
        try:
            meta = getattr(learner, "metadata_", None) if learner is not None else None
        except (AttributeError, RuntimeError, ValueError):  # a base learner without a record
            return None
        return dict(meta) if isinstance(meta, dict) else None


#: the fit's options that :meth:`LMDS.update` passes on
_UPDATE_OPTIONS = (
    "order",
    "angle_threshold",
    "speed_threshold",
    "min_gain",
    "n_passes",
    "n_average",
    "max_candidates",
    "min_speed",
)


def _signature(method: str) -> Any:
    """The parameters of the learner class registered as ``method`` (empty if unknown)."""
    try:
        return inspect.signature(method_info(method).load()).parameters
    except (TypeError, ValueError, ImportError, AttributeError):
        return {}


def _same_goal(a: Demonstrations, b: Demonstrations) -> bool:
    return bool(np.linalg.norm(a.goal - b.goal) <= max(a.goal_tolerance, b.goal_tolerance))
