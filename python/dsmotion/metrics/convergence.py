"""Convergence from random starts in the scaled box, arrival from the demonstrations' starts, and
the sentence saying when they disagree; see :mod:`dsmotion.metrics`."""

from __future__ import annotations

import math
import os
from typing import TYPE_CHECKING, Any

import numpy as np

from dsmotion.data.demonstrations import Demonstrations
from dsmotion.errors import InvalidInputError
from dsmotion.learners._box import scaled_box
from dsmotion.metrics.common import prepare_demos
from dsmotion.rollout.batch import (
    integrate_batch,
)

if TYPE_CHECKING:
    from dsmotion.typing import FloatArray, VectorField

#: Integrate a core model that is not a chain in latent form by adaptive Dormand–Prince steps at
#: the local error of the chains' latent reach (``_core.REACH_STEP_TOL``, relative to the row's
#: distance to the goal; ``_core.integrate_dp_arrivals``: a row counts when it arrives by
#: ``n_steps·dt``), as chain models are in their latent coordinates, instead of ``n_steps`` fixed
#: RK4 steps; ``DSMOTION_ADAPTIVE_REACH=0``: the fixed steps.
ADAPTIVE_REACH = os.environ.get("DSMOTION_ADAPTIVE_REACH", "1") != "0"


def convergence_rate(
    model: VectorField,
    demos: Demonstrations,
    n_starts: int = 1000,
    box_scale: float = 1.5,
    tol: float | None = None,
    t_max: float | None = None,
    seed: int = 0,
    *,
    n_steps: int = 2000,
    method: str = "rk4",
) -> float:
    """Fraction of random starts that reach the goal.

    ``n_starts`` points are drawn uniformly (``numpy.random.default_rng(seed)``)
    in the demonstrations' bounding box scaled by ``box_scale`` about its
    centre; draws within ``tol`` of the goal are redrawn (they would count
    trivially).  All starts are integrated together
    (:func:`dsmotion.rollout.rollout_batch` machinery, rows frozen once
    inside the tolerance) with ``n_steps`` fixed steps up to ``t_max``.
    A model of the core with ``method="rk4"`` is integrated by the core
    instead, to the flow's arrival time at a tight local error (adaptive
    Dormand–Prince steps; a chain model in its latent coordinates): a start
    counts when it arrives by ``t_max`` (:data:`ADAPTIVE_REACH`).

    Parameters
    ----------
    model : VectorField
    demos : Demonstrations
    n_starts : int
    box_scale : float
        Scale of the box relative to the bounding box (> 0).
    tol : float, optional
        Goal tolerance; default 1 % of the bounding-box diagonal.
    t_max : float, optional
        Horizon; default 5 times the longest demonstration's duration.
    seed : int
        Seed of the start sampling.
    n_steps : int
        Number of integration steps (dt = t_max / n_steps).
    method : {"rk4", "euler"}

    Returns
    -------
    float
        In [0, 1].
    """
    demos = prepare_demos(model, demos)
    tol_f, t_max_f = _check_convergence_args(
        demos, n_starts, n_steps, method, box_scale, tol, t_max
    )
    starts = _random_starts(demos, int(n_starts), float(box_scale), tol_f, seed)
    dt = t_max_f / int(n_steps)
    reached = _reached_in_core(model, starts, demos.goal, tol_f, dt, int(n_steps), method)
    if reached is None:
        _, _, reached = integrate_batch(
            model,
            starts,
            dt,
            int(n_steps),
            method,
            demos.goal,
            np.full(starts.shape[0], tol_f),
            record=False,
        )
    return float(np.mean(reached))


def _reached_in_core(
    model: Any,
    starts: FloatArray,
    goal: FloatArray,
    tol: float,
    dt: float,
    n_steps: int,
    method: str,
) -> Any:
    """Which starts reach the goal, integrated row by row in the core
    (``_core.integrate_rk4_to_goal``: the same RK4 arithmetic, operation by operation, and the
    same test ‖x − goal‖ <= tol after every step as :func:`integrate_batch`), or None where the
    core cannot: another method than RK4, a model the core does not evaluate, or a row whose
    velocity turns non-finite (the core stops there; :func:`integrate_batch` freezes the row
    and goes on, which is the definition). A chain model is integrated in its latent coordinates
    (``learners._convergence.USE_LATENT``): y = Φ⁻¹(S(x − x*)) by adaptive Dormand–Prince steps
    at a tight local error, the same test in x, the arrival step ⌈t*/dt⌉ (``docs/diffeo.md``
    §7); any other core model by the same adaptive pair in x (:data:`ADAPTIVE_REACH`, the
    arrival time t* at most ``n_steps·dt``), the flow's arrival to that accuracy where fixed
    RK4 steps are accurate to their own truncation error."""
    from dsmotion import _core
    from dsmotion.learners._convergence import USE_LATENT, core_kernels, reach_arrival_times

    if method != "rk4" or not isinstance(model, _core.DynamicalSystem):
        return None
    goal = np.asarray(goal, dtype=np.float64)
    if ADAPTIVE_REACH and not (USE_LATENT and _core.latent_form(model) is not None):
        times = reach_arrival_times(model, starts, goal, tol, dt * n_steps, dt)
        return None if times is None else np.isfinite(times)
    try:
        reached, _ = core_kernels(model)[0](model, starts, goal, tol, dt, n_steps, n_samples=1)
    except InvalidInputError:
        return None
    return np.asarray(reached, dtype=bool)


def _positive(value: Any, name: str) -> float:
    if not (
        isinstance(value, (int, float, np.floating, np.integer))
        and math.isfinite(value)
        and value > 0
    ):
        raise InvalidInputError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def _check_convergence_args(
    demos: Demonstrations,
    n_starts: Any,
    n_steps: Any,
    method: Any,
    box_scale: Any,
    tol: Any,
    t_max: Any,
) -> tuple[float, float]:
    """The arguments of :func:`convergence_rate` checked; the tolerance and the horizon."""
    if isinstance(n_starts, bool) or not isinstance(n_starts, (int, np.integer)) or n_starts < 1:
        raise InvalidInputError(f"n_starts must be an int >= 1, got {n_starts!r}")
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise InvalidInputError(f"n_steps must be an int >= 1, got {n_steps!r}")
    if method not in ("rk4", "euler"):
        raise InvalidInputError(f"method must be 'rk4' or 'euler', got {method!r}")
    _positive(box_scale, "box_scale")
    lo, hi = demos.bounding_box()
    tol_f = 0.01 * float(np.linalg.norm(hi - lo)) if tol is None else _positive(tol, "tol")
    if t_max is None:
        return tol_f, 5.0 * float(demos.durations().max())
    return tol_f, _positive(t_max, "t_max")


def _random_starts(
    demos: Demonstrations, n_starts: int, box_scale: float, tol: float, seed: Any
) -> FloatArray:
    """``n_starts`` uniform draws in the scaled box, those within ``tol`` of the goal redrawn."""
    centre, half = scaled_box(demos, box_scale)
    goal = demos.goal
    rng = np.random.default_rng(seed)
    starts = np.empty((0, demos.dim))
    for _ in range(1000):
        need = n_starts - starts.shape[0]
        if need == 0:
            return starts
        cand = centre + half * rng.uniform(-1.0, 1.0, size=(need, demos.dim))
        cand = cand[np.linalg.norm(cand - goal, axis=1) > tol]
        starts = np.vstack([starts, cand])
    # the box lies inside the tolerance ball
    raise InvalidInputError(
        f"cannot draw starts outside the goal tolerance {tol:.6g} in the sampling box"
    )


# --------------------------------------------------------------------------
# everything at once
# --------------------------------------------------------------------------
def demo_arrivals(model: VectorField, demos: Demonstrations) -> dict[str, Any]:
    """The reproduction from every demonstration's first point, and from the 2d points 1 % of
    the data's extent about it, up to 2× its duration.

    Integration, tolerance, durations and probes are those of the acceptance check's first
    criterion (:func:`dsmotion.learners.acceptance.check_acceptance`): the core's adaptive
    Dormand–Prince pair in units of the data, goal tolerance 1 % of the data's extent, the
    duration of each demonstration's motion (rest at either end not counted) less its
    measurement margin (:mod:`dsmotion.learners._arrival`).  A model can arrive from a recorded
    start and not from a point beside it (slow on one side of it); the arm is never put down
    exactly at the recorded start, so the probes are reported too.

    Parameters
    ----------
    model : VectorField
    demos : Demonstrations

    Returns
    -------
    dict
        ``labels`` (list of str), ``durations`` (s), ``arrival_times`` (s, None where the goal is
        not reached within 2× the duration), ``final_distances`` (data units, at arrival or at the
        time limit), ``tolerance`` (data units), ``rate`` (fraction arrived), ``worst_time_ratio``
        (largest arrival time / duration; inf if one does not arrive), ``worst_distance``;
        for the probes ``probe_arrival_times`` (per demonstration the latest probe arrival, s;
        None when one does not arrive), ``probe_rate``, ``worst_probe_time_ratio`` and
        ``probe_radius`` (data units).
    """
    from dsmotion.learners.acceptance import arrivals_from_starts

    demos = prepare_demos(model, demos)
    return arrivals_from_starts(model, demos)


def disagreement(values: dict[str, Any]) -> str | None:
    """A sentence when the random-start ``convergence_rate`` and the arrival from the
    demonstrations' starts tell different stories (all random starts converge but a demonstration
    start does not arrive in time, or the reverse), or when every start arrives but a probe about
    one does not (``probe_arrival_time`` inf), else None."""
    conv = values.get("convergence_rate")
    arr = values.get("demo_arrival_rate")
    probe = values.get("probe_arrival_time")
    if arr == 1.0 and probe is not None and not np.isfinite(probe):
        return (
            "every demonstration start arrives within 2x its duration, but from a point 1 % of "
            "the extent beside one the model does not: it is slow on that side of the start "
            "(the acceptance check's probes)"
        )
    if conv is None or arr is None or not (np.isfinite(conv) and np.isfinite(arr)):
        return None
    if conv >= 0.999 and arr < 1.0:
        far = values.get("demo_final_distance")
        tail = f" (the farthest ends {far:.4g} from the goal)" if far is not None else ""
        return (
            f"convergence_rate is {conv:.4f}, but only {arr:.0%} of the demonstrations' own "
            f"starts reach the goal within 2x their duration{tail}: the model converges "
            "eventually but does not reproduce the motion in time"
        )
    if arr == 1.0 and conv < 0.999:
        return (
            f"every demonstration start arrives in time, but only {conv:.2%} of the random "
            "starts in the 1.5x box reach the goal"
        )
    return None
