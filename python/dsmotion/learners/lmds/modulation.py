"""One fit of the LMDS modulation over a fixed base: targets → candidates → kernel → selection →
overshoot guard → the core's :class:`~dsmotion.LMDSModel`, and the fit's record
(:class:`LMDSResult`).

The fit runs in the normalised coordinates of :class:`~dsmotion.learners._prepare.Frame` (goal at
the origin, lengths over the data's extent): the model is returned in data units, with GP inputs
``s x' + x*``, length scales ``s ℓ'`` and goal-ball radii ``s r'`` (the targets are angles and
speed ratios, unit-free).
"""

from __future__ import annotations

import time
from contextlib import AbstractContextManager, nullcontext
from dataclasses import asdict, dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np

from dsmotion.core import GaussianProcess, LMDSModel
from dsmotion.data.demonstrations import Demonstrations
from dsmotion.errors import DemonstrationError
from dsmotion.learners._gp import Hyperparameters

from .hyper import fit_kernel, overshoot_guard
from .selection import (
    SelectionOptions,
    arc_length_pick,
    average_trajectory,
    candidates,
    select_points,
    thin,
)
from .targets import modulation_data

__all__ = [
    "FrameBase",
    "LMDSResult",
    "fit_modulation",
    "selection_options",
    "single_threaded_blas",
]


def single_threaded_blas() -> AbstractContextManager[Any]:
    """One BLAS thread for the training's small (≤ a few hundred rows) matrices, where threads
    only add contention; a no-op without ``threadpoolctl``."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - optional
        return nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


@dataclass
class LMDSResult:
    """Training diagnostics of :class:`~dsmotion.learners.lmds.LMDS` (``learner.result_``)."""

    kind: str
    base: str
    selection: str
    learn_speed: bool
    n_demos: int
    n_modulation_points: int
    n_candidates: int
    n_points: int
    n_dropped_goal: int
    n_dropped_degenerate: int
    n_dropped_slow: int
    goal_radius: float
    blend_width: float
    hyperparameters: dict
    hyperparameter_fit: dict
    selection_info: dict
    base_fit_time_s: float
    fit_time_s: float
    n_updates: int = 0
    updates: list = field(default_factory=list)
    convergence_check: dict = field(default_factory=dict)
    #: the acceptance check (:mod:`dsmotion.learners.acceptance`) passed
    accepted: bool | None = None
    #: its report (``AcceptanceReport``)
    acceptance: Any = None

    def as_dict(self) -> dict:
        return asdict(self)


class FrameBase:
    """A base system seen in the normalised coordinates of a
    :class:`~dsmotion.learners._prepare.Frame`: f'(x') = f(s x' + x*)/s, rounded to the frame's grid
    (so that the modulation data of a fit in millimetres are the bits of the fit in metres)."""

    def __init__(self, base: Any, frame: Any) -> None:
        self.base, self.frame = base, frame
        self.goal = np.zeros(frame.goal.size)
        self.dim = frame.goal.size

    def velocity_batch(self, X: np.ndarray) -> np.ndarray:
        f = self.frame
        return f.velocities(self.base.velocity_batch(np.asarray(X) * f.scale + f.goal))


def selection_options(p: SimpleNamespace, kind: str, has_kappa: bool, **clips: Any):
    """The :class:`SelectionOptions` of the normalised parameters ``p`` (``clips``: the κ clips,
    default ``p``'s)."""
    return SelectionOptions(
        kind=kind,
        has_kappa=has_kappa,
        kappa_min=clips.get("kappa_min", getattr(p, "kappa_min", None)),
        kappa_max=clips.get("kappa_max", getattr(p, "kappa_max", None)),
        angle_threshold=p.angle_threshold,
        speed_threshold=p.speed_threshold,
        n_passes=p.n_passes,
        min_gain=p.min_gain,
    )


def _targets(p: SimpleNamespace, nbase: FrameBase, demos: Demonstrations, kind: str, drop: float):
    return modulation_data(
        nbase,
        demos,
        kind,
        p.learn_speed,
        drop_radius=drop,
        kappa_min=p.kappa_min,
        kappa_max=p.kappa_max,
        min_speed=p.min_speed,
    )


def _average_points(p, nbase, demos, kind, drop):
    """The ``"average"`` rule's points: evenly in arc length on the average trajectory.
    Returns (X, Y, number of its usable points)."""
    adata = _targets(p, nbase, average_trajectory(demos), kind, drop)
    if adata.n_points == 0:
        raise DemonstrationError(
            "demonstrations: the average trajectory has no usable point outside the goal ball"
        )
    Xa, Ya, _, _ = adata.stacked()
    pick = arc_length_pick(Xa, min(p.n_average, p.max_points))
    return Xa[pick], Ya[pick], Xa.shape[0]


def _to_data_units(p, frame, hyper, X_sel, Y_sel, kind, demos):
    """The GP in data units, after the overshoot guard. Returns (gp, hyper, guard record)."""
    s = frame.scale
    gp = GaussianProcess(
        X_sel, Y_sel, hyper.length_scales, hyper.signal_variance, hyper.noise_variance
    )
    guard = None
    if p.max_overshoot is not None:
        gp, hyper, guard = overshoot_guard(gp, hyper, kind, demos, p.max_overshoot)
    ls = hyper.length_scales * s
    if p.length_scale is not None:  # given values are kept exactly (no ·/s·s rounding)
        ls = np.array(np.broadcast_to(p.length_scale, ls.shape), dtype=np.float64)
    hyper = Hyperparameters(ls, hyper.signal_variance, hyper.noise_variance)
    gp = GaussianProcess(
        X_sel * s + frame.goal,
        Y_sel,
        hyper.length_scales,
        hyper.signal_variance,
        hyper.noise_variance,
    )
    return gp, hyper, guard


def fit_modulation(
    p: SimpleNamespace,
    frame: Any,
    nd: Demonstrations,
    kind: str,
    base_model: Any,
    base_name: str,
    base_time: float,
) -> tuple[LMDSModel, Hyperparameters, LMDSResult]:
    """The modulation GP over ``base_model``, fitted in the coordinates of ``frame`` (``nd``: the
    prepared demonstrations there) with the learner's normalised parameters ``p``.  Returns the
    model in data units, its hyperparameters and the record."""
    t0 = time.perf_counter()
    s = frame.scale
    nbase = FrameBase(base_model, frame)
    diag = float(nd.bounding_box_diagonal())
    if not diag > 0:
        raise DemonstrationError("demonstrations: the data do not move (zero bounding box)")
    r0 = p.goal_radius / s if p.goal_radius is not None else p.goal_fraction * diag
    w = p.blend_width / s if p.blend_width is not None else p.blend_fraction * diag
    data = _targets(p, nbase, nd, kind, r0 + w)
    if data.n_points == 0:
        raise DemonstrationError(
            "demonstrations: no usable point farther than goal_radius + blend_width = "
            f"{r0 + w:.6g} from the goal"
        )
    if p.selection == "average":
        X_sel, Y_sel, n_cand = _average_points(p, nbase, nd, kind, r0 + w)
    # hyperparameters from all demonstrations (thinned), so that they see their spread
    cand = candidates(data, p.max_candidates, p.order)
    if p.selection != "average":
        n_cand = cand.n
    hidx = thin(cand.n, [cand.n], p.hp_points)
    hp_X, hp_Y = cand.C[hidx], cand.Y[hidx]
    hyper, hp_info = fit_kernel(p, hp_X, hp_Y, diag, s)
    sel_info: dict = {}
    if p.selection != "average":
        opts = selection_options(p, kind, p.learn_speed)
        X_sel, Y_sel, sel_info = select_points(cand, p.selection, hyper, p.max_points, opts)
    if X_sel.shape[0] == 0:  # the base already matches everywhere: keep one point (tiny target)
        X_sel, Y_sel = hp_X[:1], hp_Y[:1]
    gp, hyper, guard = _to_data_units(p, frame, hyper, X_sel, Y_sel, kind, nd)
    if guard is not None:
        hp_info = {**hp_info, "overshoot_guard": guard}
    r0 = p.goal_radius if p.goal_radius is not None else r0 * s
    w = p.blend_width if p.blend_width is not None else w * s
    goal = frame.goal if base_model.goal is None else base_model.goal
    model = LMDSModel(
        base_model,
        gp,
        kind,
        goal=goal,
        goal_radius=r0,
        blend_width=w,
        kappa_min=p.kappa_min,
        kappa_max=p.kappa_max,
    )
    fit_time = time.perf_counter() - t0
    result = LMDSResult(
        kind=kind,
        base=base_name,
        selection=p.selection,
        learn_speed=p.learn_speed,
        n_demos=nd.n_demos,
        n_modulation_points=data.n_points,
        n_candidates=int(n_cand),
        n_points=int(X_sel.shape[0]),
        n_dropped_goal=data.n_dropped_goal,
        n_dropped_degenerate=data.n_dropped_degenerate,
        n_dropped_slow=data.n_dropped_slow,
        goal_radius=float(r0),
        blend_width=float(w),
        hyperparameters=hyper.as_dict(),
        hyperparameter_fit=hp_info,
        selection_info=sel_info,
        base_fit_time_s=float(base_time),
        fit_time_s=float(fit_time),
    )
    return model, hyper, result
