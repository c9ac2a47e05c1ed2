"""Every metric at once, under stable names (:func:`evaluate`); see :mod:`dsmotion.metrics`."""

from __future__ import annotations

import warnings
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

from dsmotion.data.demonstrations import Demonstrations
from dsmotion.errors import DemonstrationWarning, InvalidInputError, user_stacklevel
from dsmotion.metrics.common import goal_mismatch, prepare_demos
from dsmotion.metrics.convergence import convergence_rate, demo_arrivals
from dsmotion.metrics.field import (
    cosine_similarity,
    cumulative_error,
    field_velocities,
    seds_error,
    velocity_rmse,
)
from dsmotion.metrics.paths import dtw_to_demos, endpoint_error, reproduce, swept_error_area

if TYPE_CHECKING:
    from dsmotion.typing import VectorField


#: Stable metric names of :func:`evaluate`, in their output order.
METRIC_NAMES = (
    "cosine_similarity",
    "cumulative_error",
    "seds_error",
    "swept_error_area",
    "vrmse",
    "dtw",
    "endpoint_error",
    "convergence_rate",
)


#: The metrics of the model's velocities at the demonstration points (one evaluation, shared).
FIELD_NAMES = ("cosine_similarity", "seds_error", "vrmse")

#: Names of :func:`evaluate`'s arrival figures (also computed by default, after METRIC_NAMES).
ARRIVAL_NAMES = (
    "demo_arrival_rate",
    "demo_arrival_time",
    "demo_final_distance",
    "probe_arrival_time",
)


def evaluate(
    model: VectorField,
    demos: Demonstrations,
    metrics: Iterable[str] | None = None,
    *,
    method: str = "rk4",
    max_step: float | None = None,
    n_starts: int = 1000,
    seed: int = 0,
    reproductions: list[Any] | None = None,
    arrivals: dict[str, Any] | None = None,
) -> dict[str, float]:
    """Several metrics at once, under stable names.

    Parameters
    ----------
    model : VectorField
    demos : Demonstrations
    metrics : iterable of str, optional
        A subset of :data:`METRIC_NAMES` and :data:`ARRIVAL_NAMES` (default: all of both).
        The reproductions
        shared by ``swept_error_area``, ``dtw`` and ``endpoint_error`` are
        computed once, and so are the model's velocities at the demonstration points shared by
        ``cosine_similarity``, ``seds_error`` and ``vrmse`` (:func:`field_velocities`).
    method : {"rk4", "euler"}
        Integration of the reproductions (:func:`reproduce`) and of the
        convergence test.
    max_step : float, optional
        Step cap of the reproductions.
    n_starts, seed
        Of :func:`convergence_rate`.
    reproductions : list, optional
        An empty list to receive the reproductions (:func:`reproduce`) when they are computed
        (the caller reuses them, e.g. for a figure).
    arrivals : dict, optional
        A dict updated with :func:`demo_arrivals`' whole result when an arrival figure is
        computed (the per-demonstration times, for a table, without integrating twice).

    Returns
    -------
    dict[str, float]
        Keys in the order of :data:`METRIC_NAMES`: ``cosine_similarity``
        (:func:`cosine_similarity`), ``cumulative_error`` (:func:`cumulative_error`),
        ``seds_error`` (:func:`seds_error`), ``swept_error_area`` (:func:`swept_error_area`),
        ``vrmse`` (:func:`velocity_rmse`), ``dtw`` (:func:`dtw_to_demos`), ``endpoint_error``
        (:func:`endpoint_error`), ``convergence_rate`` (:func:`convergence_rate`), then
        ``demo_arrival_rate``, ``demo_arrival_time``, ``demo_final_distance``,
        ``probe_arrival_time`` (:func:`demo_arrivals`). Pass the result to :func:`disagreement`
        for a plain statement when convergence and arrival disagree. A ``DemonstrationWarning``
        says when the data's goal is far from the model's (:func:`goal_mismatch`: another frame
        or unit); the figures are computed all the same.
    """
    demos = _checked(model, demos)
    wanted = _wanted(metrics)
    if method not in ("rk4", "euler"):
        raise InvalidInputError(f"method must be 'rk4' or 'euler', got {method!r}")
    reps = None
    if {"swept_error_area", "dtw", "endpoint_error"} & set(wanted):
        reps = reproduce(model, demos, method, max_step)
        if reproductions is not None:
            reproductions.extend(reps)
    F = field_velocities(model, demos) if set(FIELD_NAMES) & set(wanted) else None
    compute = {
        "cosine_similarity": lambda: cosine_similarity(model, demos, velocities=F),
        "cumulative_error": lambda: cumulative_error(model, demos),
        "seds_error": lambda: seds_error(model, demos, velocities=F),
        "swept_error_area": lambda: swept_error_area(model, demos, reproductions=reps),
        "vrmse": lambda: velocity_rmse(model, demos, velocities=F),
        "dtw": lambda: dtw_to_demos(model, demos, reproductions=reps),
        "endpoint_error": lambda: float(endpoint_error(model, demos, reproductions=reps)),
        "convergence_rate": lambda: convergence_rate(
            model, demos, n_starts=n_starts, seed=seed, method=method
        ),
    }
    out: dict[str, float] = {name: compute[name]() for name in METRIC_NAMES if name in wanted}
    if set(ARRIVAL_NAMES) & set(wanted):
        out.update(_arrival_figures(model, demos, wanted, arrivals))
    return out


def _arrival_figures(model, demos, wanted, arrivals: dict[str, Any] | None) -> dict[str, float]:
    """The figures of :data:`ARRIVAL_NAMES` in ``wanted`` from one :func:`demo_arrivals`, whose
    whole result updates ``arrivals`` (when given)."""
    arr = demo_arrivals(model, demos)
    if arrivals is not None:
        arrivals.update(arr)
    got = {
        "demo_arrival_rate": arr["rate"],
        "demo_arrival_time": arr["worst_time_ratio"],
        "demo_final_distance": arr["worst_distance"],
        "probe_arrival_time": arr["worst_probe_time_ratio"],
    }
    return {k: float(v) for k, v in got.items() if k in wanted}


def _checked(model: Any, demos: Any) -> Demonstrations:
    """:func:`prepare_demos`, warning of a goal mismatch at the user's call."""
    demos = prepare_demos(model, demos)
    note = goal_mismatch(model, demos)
    if note is not None:
        warnings.warn(DemonstrationWarning(note), stacklevel=user_stacklevel())
    return demos


def _wanted(metrics: Any) -> list[str]:
    """The metric names :func:`evaluate` is asked for (all by default), checked."""
    if metrics is None:
        return list(METRIC_NAMES) + list(ARRIVAL_NAMES)
    if isinstance(metrics, str):
        metrics = [metrics]
    wanted = list(metrics)
    unknown = [m for m in wanted if m not in METRIC_NAMES and m not in ARRIVAL_NAMES]
    if unknown:
        raise InvalidInputError(
            f"unknown metric(s) {unknown}; valid names: {', '.join(METRIC_NAMES + ARRIVAL_NAMES)}"
        )
    return wanted
