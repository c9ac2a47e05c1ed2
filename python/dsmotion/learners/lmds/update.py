"""Incremental LMDS learning (Kronander, Khansari & Billard 2015): new demonstrations add GP points
to a fitted model, without retraining the base and without changing the hyperparameters."""

from __future__ import annotations

import time
import warnings
from types import SimpleNamespace
from typing import Any

import numpy as np

from dsmotion.core import GaussianProcess, LMDSModel, SpeedLimitedDS
from dsmotion.data.demonstrations import Demonstrations
from dsmotion.errors import DemonstrationError, InvalidParameterError
from dsmotion.learners._gp import Hyperparameters
from dsmotion.learners._validation import validate_value

from .modulation import selection_options, single_threaded_blas
from .params import DEFAULT_MAX_POINTS, PARAMETER_CONSTRAINTS
from .selection import arc_length_pick, average_trajectory, candidates, select_points
from .targets import KINDS, check_demos, modulation_data

__all__ = ["lmds_update", "update"]


def _options(options: dict[str, Any]) -> SimpleNamespace:
    """The update's options, each checked against the learner's table."""
    return SimpleNamespace(
        **{k: validate_value(k, v, PARAMETER_CONSTRAINTS[k]) for k, v in options.items()}
    )


def _model_setup(model: Any, new: Demonstrations, max_points: Any) -> SimpleNamespace:
    """What the update takes from the model (kind, goal ball, κ clips, kernel) and its cap."""
    if new.dim != model.dim:
        raise DemonstrationError(f"new_demonstrations: {new.dim}-D data for a {model.dim}-D model")
    p = model.params
    goal = np.asarray(model.goal, dtype=np.float64)
    tol = max(new.goal_tolerance, 1e-9 * max(1.0, float(np.abs(goal).max())))
    gap = float(np.linalg.norm(new.goal - goal))
    if gap > tol:
        raise DemonstrationError(
            f"new_demonstrations: their goal {new.goal.tolist()} is {gap:.6g} from the model's "
            f"goal {goal.tolist()}"
        )
    kind = str(p["kind"])
    gp = model.gp
    kmax = p.get("kappa_max")
    n0 = gp.n_points
    if max_points is None:
        cap = max(n0, DEFAULT_MAX_POINTS)
    else:
        cap = validate_value("max_points", max_points, PARAMETER_CONSTRAINTS["max_points"])
    if cap < n0:
        raise InvalidParameterError(
            f"invalid parameter `max_points`: {cap} is below the model's {n0} GP points"
        )
    hyper = Hyperparameters(
        np.asarray(gp.length_scales, dtype=np.float64),
        float(gp.signal_variance),
        float(gp.noise_variance),
    )
    return SimpleNamespace(
        kind=kind,
        gp=gp,
        goal=goal,
        has_kappa=gp.output_dim == KINDS[kind][1] + 1,
        r0=float(p.get("goal_radius", 0.0)),
        w=float(p.get("blend_width", 0.0)),
        kmin=float(p.get("kappa_min", -0.9)),
        kmax=None if kmax is None else float(kmax),
        cap=cap,
        hyper=hyper,
    )


def _new_points(o: SimpleNamespace, m: SimpleNamespace, data: Any, info: dict) -> tuple:
    """The points to add (X_new, Y_new); fills ``info``."""
    d, n_out = m.gp.inputs.shape[1], m.gp.output_dim
    if data.n_points == 0:
        return np.empty((0, d)), np.empty((0, n_out))
    room = m.cap - m.gp.n_points
    if o.selection == "average":
        X, Y, _, _ = data.stacked()
        pick = arc_length_pick(X, min(o.n_average, room))[: max(room, 0)]
        info["n_skipped_cap"] = max(0, min(o.n_average, X.shape[0]) - room)
        return X[pick], Y[pick]
    cand = candidates(data, o.max_candidates, o.order)
    opts = selection_options(o, m.kind, m.has_kappa, kappa_min=m.kmin, kappa_max=m.kmax)
    X_new, Y_new, sel = select_points(cand, o.selection, m.hyper, m.cap, opts, gp=m.gp)
    info.update(sel)
    return X_new, Y_new


def lmds_update(model: Any, new_demonstrations: Any, **options: Any) -> tuple[LMDSModel, dict]:
    """:func:`update` on a bare :class:`~dsmotion.LMDSModel`; returns (new model, record).
    ``options``: ``selection``, ``max_points`` and those of :func:`update`."""
    if not isinstance(model, LMDSModel):
        raise InvalidParameterError(
            f"invalid parameter `model`: expected a dsmotion.LMDSModel, got {type(model).__name__}"
        )
    new = check_demos(new_demonstrations, "new_demonstrations")
    max_points = options.pop("max_points", None)
    o = _options(options)
    m = _model_setup(model, new, max_points)
    t0 = time.perf_counter()
    gp = m.gp
    reference = (lambda X: gp.predict_batch(X)[:, 0]) if m.kind == "angle" else None
    data = modulation_data(
        model.base,
        average_trajectory(new) if o.selection == "average" else new,
        m.kind,
        m.has_kappa,
        drop_radius=m.r0 + m.w,
        kappa_min=m.kmin,
        kappa_max=m.kmax,
        reference=reference,
        min_speed=o.min_speed,
    )
    info: dict = {
        "selection": o.selection,
        "n_new_demos": new.n_demos,
        "n_modulation_points": data.n_points,
    }
    X_new, Y_new = _new_points(o, m, data, info)
    if info.get("n_skipped_cap", 0) > 0:
        warnings.warn(
            f"LMDS update: the GP point cap max_points={m.cap} was reached; "
            f"{info['n_skipped_cap']} candidate points were not added",
            RuntimeWarning,
            stacklevel=3,
        )
    X0 = np.asarray(gp.inputs, dtype=np.float64)
    Y0 = np.asarray(gp.outputs, dtype=np.float64)
    X1 = np.concatenate([X0, X_new]) if X_new.shape[0] else X0
    Y1 = np.concatenate([Y0, Y_new]) if X_new.shape[0] else Y0
    h = m.hyper
    new_gp = GaussianProcess(X1, Y1, h.length_scales, h.signal_variance, h.noise_variance)
    new_model = LMDSModel(
        model.base,
        new_gp,
        m.kind,
        goal=m.goal,
        goal_radius=m.r0,
        blend_width=m.w,
        kappa_min=m.kmin,
        kappa_max=m.kmax,
    )
    info["n_added"] = int(X_new.shape[0])
    info["n_points"] = int(X1.shape[0])
    info["fit_time_s"] = time.perf_counter() - t0
    return new_model, info


def update(
    model: LMDSModel,
    new_demonstrations: Demonstrations,
    *,
    selection: str = "sparse",
    order: str = "time",
    max_points: int | None = None,
    angle_threshold: float = 0.15,
    speed_threshold: float = 0.3,
    n_passes: int = 2,
    min_gain: float = 0.1,
    max_candidates: int = 1500,
    n_average: int = 100,
    min_speed: float = 0.0,
) -> Any:
    """Incremental LMDS learning (Kronander, Khansari & Billard 2015): add demonstrations to a
    model.

    The modulation data of ``new_demonstrations`` is computed against the model's base (which is
    not retrained); points are selected from it with ``selection`` (``"sparse"``: the
    error-driven rule against the *current* model, so only what it does not already reproduce is
    added) and appended to the GP, whose hyperparameters, goal ball and κ clips are kept. The GP
    mean is a sum of kernels centred on its points, so the new model differs from the old one only
    where the new points' kernels (and their posterior correlations) reach.

    Parameters
    ----------
    model : dsmotion.LMDSModel or dsmotion.SpeedLimitedDS over one
    new_demonstrations : Demonstrations
        Same dimension and goal as the model.
    selection : {"sparse", "average", "all"}
    max_points : int, optional
        Cap on the total number of GP points (default: the larger of 200 and the current number).
        Candidates beyond it are skipped with a ``RuntimeWarning``.
    order, angle_threshold, speed_threshold, min_gain, n_passes, n_average, max_candidates,
    min_speed
        As for :class:`~dsmotion.learners.lmds.LMDS`.

    Returns
    -------
    dsmotion.LMDSModel or dsmotion.SpeedLimitedDS
        A new model; ``model`` is unchanged (core models are immutable).  An LMDS model under a
        speed limit (what :meth:`LMDS.fit` returns) gives the new LMDS model under the same limit.
    """
    options = dict(
        selection=selection,
        order=order,
        max_points=max_points,
        angle_threshold=angle_threshold,
        speed_threshold=speed_threshold,
        min_gain=min_gain,
        n_passes=n_passes,
        n_average=n_average,
        max_candidates=max_candidates,
        min_speed=min_speed,
    )
    limit = None
    if isinstance(model, SpeedLimitedDS) and isinstance(model.base, LMDSModel):
        limit, model = model.max_speed, model.base
    with single_threaded_blas():
        new = lmds_update(model, new_demonstrations, **options)[0]
    return new if limit is None else SpeedLimitedDS(new, limit)
