"""Metrics of reproductions from the demonstrations' starts: swept error area (Khansari-Zadeh &
Billard 2014, Eq. 14), DTW (Sakoe & Chiba 1978), endpoint error; see :mod:`dsmotion.metrics`."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from dsmotion.data.demonstrations import Demonstrations
from dsmotion.errors import InvalidInputError
from dsmotion.metrics.common import prepare_demos
from dsmotion.metrics.dtw import dtw_distance as dtw_distance
from dsmotion.metrics.dtw import dtw_distances
from dsmotion.rollout.batch import (
    rollout_at_times_batch,
)

if TYPE_CHECKING:
    from dsmotion.typing import FloatArray, VectorField


# --------------------------------------------------------------------------
# reproductions
# --------------------------------------------------------------------------
def reproduce(
    model: VectorField, demos: Demonstrations, method: str = "rk4", max_step: float | None = None
) -> list[FloatArray]:
    """Reproduce every demonstration: integrate from its first point and
    sample at its own times.

    Parameters
    ----------
    model : VectorField
    demos : Demonstrations
    method : {"rk4", "euler"}
    max_step : float, optional
        Cap on the integration step (sub-steps between samples).

    Returns
    -------
    list of N ndarrays, shape (T_n, d)
    """
    demos = prepare_demos(model, demos)
    return rollout_at_times_batch(
        model, demos.starts(), [tr.times for tr in demos], method, max_step
    )


def _tri_area(a: FloatArray, b: FloatArray, c: FloatArray) -> FloatArray:
    """Areas of triangles (a_i, b_i, c_i) in any dimension: ½√(‖u‖²‖v‖² − (u·v)²)."""
    u, v = b - a, c - a
    uu = np.einsum("ij,ij->i", u, u)
    vv = np.einsum("ij,ij->i", v, v)
    uv = np.einsum("ij,ij->i", u, v)
    return 0.5 * np.sqrt(np.maximum(uu * vv - uv * uv, 0.0))


def swept_area(path_a: Any, path_b: Any) -> float:
    r"""Area swept between two sampled curves of equal length.

    Sum over i of the area of the quadrilateral
    (a_i, a_{i+1}, b_{i+1}, b_i) (Khansari-Zadeh & Billard, RAS 2014, Eq. 14).
    In 2-D each is the polygon's area by the shoelace formula,
    ½|Σ (x_j y_{j+1} − x_{j+1} y_j)| (a crossing inside one segment gives the
    difference of the two lobes); for d ≠ 2 the quadrilateral, possibly
    non-planar, is split along the diagonal a_i–b_{i+1} into two triangles
    whose areas are added.

    Parameters
    ----------
    path_a, path_b : array_like, shape (T, d)

    Returns
    -------
    float
    """
    A = np.asarray(path_a, dtype=np.float64)
    B = np.asarray(path_b, dtype=np.float64)
    if A.ndim != 2 or A.shape != B.shape:
        raise InvalidInputError(
            f"paths must be (T, d) arrays of the same shape, got {A.shape} and {B.shape}"
        )
    if A.shape[0] < 2:
        return 0.0
    a0, a1, b1, b0 = A[:-1], A[1:], B[1:], B[:-1]
    if A.shape[1] == 2:
        quad = (a0, a1, b1, b0)
        s = np.zeros(a0.shape[0])
        for j in range(4):
            p, nxt = quad[j], quad[(j + 1) % 4]
            s += p[:, 0] * nxt[:, 1] - nxt[:, 0] * p[:, 1]
        return float(np.sum(0.5 * np.abs(s)))
    return float(np.sum(_tri_area(a0, a1, b1) + _tri_area(a0, b1, b0)))


def swept_error_area(
    model: VectorField,
    demos: Demonstrations,
    method: str = "rk4",
    max_step: float | None = None,
    *,
    reproductions: Sequence[FloatArray] | None = None,
) -> float:
    r"""Swept error area (Khansari-Zadeh & Billard, RAS 2014, Eq. 14).

    .. math::

        \mathcal E = \sum_{n=1}^{N}\sum_{t=1}^{T_n-1}
            \mathcal A\bigl(\hat x_n(t), \hat x_n(t+1), x_n(t+1), x_n(t)\bigr)

    where x̂_n is the reproduction from the demonstration's first point,
    sampled at the demonstration's own times (:func:`reproduce`), and
    𝒜 the area of the quadrilateral of the four points (see
    :func:`swept_area` for 2-D and for d > 2).  Units: position units squared
    (mm² for LASA).

    Parameters
    ----------
    model : VectorField
    demos : Demonstrations
    method, max_step
        Integration, see :func:`reproduce`.
    reproductions : list of (T_n, d) arrays, optional
        Precomputed reproductions (as from :func:`reproduce`).

    Returns
    -------
    float
        The sum over all demonstrations.
    """
    demos = prepare_demos(model, demos)
    reps = reproduce(model, demos, method, max_step) if reproductions is None else reproductions
    return float(sum(swept_area(r, tr.positions) for r, tr in zip(reps, demos)))


# --------------------------------------------------------------------------
# DTW
# --------------------------------------------------------------------------
def dtw_to_demos(
    model: VectorField,
    demos: Demonstrations,
    method: str = "rk4",
    max_step: float | None = None,
    *,
    reproductions: Sequence[FloatArray] | None = None,
) -> float:
    """Mean over demonstrations of :func:`dtw_distance` between the
    reproduction from the demonstration's first point (sampled at its times,
    :func:`reproduce`) and the demonstration (all pairs at once, :func:`dtw_distances`)."""
    demos = prepare_demos(model, demos)
    reps = reproduce(model, demos, method, max_step) if reproductions is None else reproductions
    return float(np.mean(dtw_distances(list(reps), [tr.positions for tr in demos])))


# --------------------------------------------------------------------------
# endpoint error and convergence
# --------------------------------------------------------------------------
def endpoint_error(
    model: VectorField,
    demos: Demonstrations,
    horizon: float = 1.0,
    method: str = "rk4",
    max_step: float | None = None,
    reduction: str = "mean",
    *,
    reproductions: Sequence[FloatArray] | None = None,
) -> Any:
    """Distance of each reproduction's final point to the goal, ‖x̂_n(end) − x*‖.

    Parameters
    ----------
    model : VectorField
    demos : Demonstrations
    horizon : float
        Integrate for ``horizon`` times each demonstration's duration.  At 1
        (default) the reproduction is the one of :func:`reproduce` (the
        demonstration's own times); otherwise the time grid is extended (or
        shortened) with the demonstration's mean time step.
    method, max_step
        Integration, see :func:`reproduce`.
    reduction : {"mean", "max", "none"}
        Mean or max over the demonstrations, or the (N,) array.
    reproductions : list of (T_n, d) arrays, optional
        Precomputed reproductions (``horizon`` must then be 1).

    Returns
    -------
    float or ndarray of shape (N,)
    """
    demos = prepare_demos(model, demos)
    if reduction not in ("mean", "max", "none"):
        raise InvalidInputError(f"reduction must be 'mean', 'max' or 'none', got {reduction!r}")
    if not (
        isinstance(horizon, (int, float, np.floating, np.integer))
        and math.isfinite(horizon)
        and horizon > 0
    ):
        raise InvalidInputError(f"horizon must be a finite number > 0, got {horizon!r}")
    if reproductions is not None:
        if horizon != 1.0:
            raise InvalidInputError("reproductions can only be passed with horizon=1")
        finals = np.array([r[-1] for r in reproductions])
    elif horizon == 1.0:
        finals = np.array([r[-1] for r in reproduce(model, demos, method, max_step)])
    else:
        times = []
        for tr in demos:
            step = tr.duration / (tr.n_points - 1)
            n = max(int(math.ceil(horizon * tr.duration / step - 1e-9)), 1)
            times.append(tr.times[0] + step * np.arange(n + 1))
        finals = np.array(
            [r[-1] for r in rollout_at_times_batch(model, demos.starts(), times, method, max_step)]
        )
    err = np.linalg.norm(finals - demos.goal, axis=1)
    if reduction == "mean":
        return float(err.mean())
    if reduction == "max":
        return float(err.max())
    return err
