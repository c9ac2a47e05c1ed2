"""Metrics of the field at the demonstration points: cumulative error and time-agnostic
reproduction (Ahonen 2018, Algorithms 1-2), cosine similarity, SEDS's ē (Khansari-Zadeh &
Billard 2011, Eq. 23), velocity RMSE; see :mod:`dsmotion.metrics`."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from dsmotion.data.demonstrations import Demonstrations
from dsmotion.errors import InvalidInputError
from dsmotion.metrics.common import eval_batch, prepare_demos
from dsmotion.rollout.batch import (
    time_agnostic_rollout_batch,
)

if TYPE_CHECKING:
    from dsmotion.typing import FloatArray, VectorField


# --------------------------------------------------------------------------
# Algorithm 1: cumulative error
# --------------------------------------------------------------------------
def cumulative_error_per_demo(model: VectorField, demos: Demonstrations) -> FloatArray:
    r"""Cumulative error measure of each demonstration (Ahonen 2018, Algorithm 1).

    For a demonstration with points p_1..p_N::

        x ← p_1;  E ← 0
        for i = 1 .. N−1:
            s ← ‖p_{i+1} − p_i‖
            x ← x + s · f(x)/‖f(x)‖
            E ← E + ‖x − p_{i+1}‖

    i.e. the model is followed time-agnostically, step i as long as the
    demonstration's step i, and the distances to the demonstration's points
    are summed.  Where f(x) = 0 (the algorithm assumes ‖f(x)‖ ≠ 0) the state
    does not move.  Units: those of the positions.

    Parameters
    ----------
    model : VectorField
    demos : Demonstrations

    Returns
    -------
    ndarray, shape (N,)
        E for each demonstration (lower is more similar).
    """
    demos = prepare_demos(model, demos)
    steps = [tr.step_lengths() for tr in demos]
    K = max(s.shape[0] for s in steps)
    S = np.zeros((len(steps), K))
    for i, s in enumerate(steps):
        S[i, : s.shape[0]] = s
    paths = time_agnostic_rollout_batch(model, demos.starts(), S)
    out = np.empty(len(steps))
    for i, tr in enumerate(demos):
        T = tr.n_points
        out[i] = float(np.linalg.norm(paths[i, 1:T] - tr.positions[1:], axis=1).sum())
    return out


def cumulative_error(model: VectorField, demos: Demonstrations) -> float:
    """Algorithm 1 of Ahonen (2018) summed over the demonstrations (as in
    the thesis's Table 5.1); see :func:`cumulative_error_per_demo`."""
    return float(cumulative_error_per_demo(model, demos).sum())


def similarity_from_error(err: Any) -> Any:
    """Similarity = 100 / (1 + Error) (Ahonen 2018, Eq. 5.1).

    Parameters
    ----------
    err : float or array_like
        Error(s) >= 0 (e.g. :func:`cumulative_error`).

    Returns
    -------
    float or ndarray
        In (0, 100]; 100 for a zero error.
    """
    a = np.asarray(err, dtype=np.float64)
    if np.any(np.isnan(a)) or np.any(a < 0):
        raise InvalidInputError(f"err must be >= 0 (Eq. 5.1 assumes Error >= 0), got {err!r}")
    out = 100.0 / (1.0 + a)
    return float(out) if out.ndim == 0 else out


# --------------------------------------------------------------------------
# the model's velocities at the demonstration points, shared
# --------------------------------------------------------------------------
def field_velocities(model: VectorField, demos: Demonstrations) -> FloatArray:
    """The model's velocities at every point of the demonstrations, in the order of
    ``demos.stacked()``: one ``velocity_batch`` call that :func:`cosine_similarity`,
    :func:`seds_error` and :func:`velocity_rmse` can share (their ``velocities`` argument).

    Their results are then those of the metric evaluating the model itself, bit for bit, when
    ``velocity_batch`` gives a point the same value in any batch (the models of this package do).

    Parameters
    ----------
    model : VectorField
        Evaluated once, with ``velocity_batch``.
    demos : Demonstrations
        All their points are evaluated, n in total.

    Returns
    -------
    ndarray, shape (n, d)
    """
    demos = prepare_demos(model, demos)
    X, _ = demos.stacked()
    return eval_batch(model, X)


def _given_velocities(velocities: Any, demos: Demonstrations) -> FloatArray | None:
    """``velocities`` as a float64 (n, d) array matching the stacked demonstration points, or None
    when not given; InvalidInputError if it does not match."""
    if velocities is None:
        return None
    try:
        F = np.asarray(velocities, dtype=np.float64)
    except (TypeError, ValueError):
        F = None
    if F is None:
        raise InvalidInputError(
            f"velocities must be a numeric (n, d) array, got {type(velocities).__name__}"
        )
    n = sum(tr.n_points for tr in demos)
    if F.shape != (n, demos.dim):
        raise InvalidInputError(
            f"velocities must have shape ({n}, {demos.dim}) (one row per demonstration point, "
            f"in the order of demos.stacked()), got {F.shape}"
        )
    return F


# --------------------------------------------------------------------------
# Algorithm 2: normalized cosine similarity
# --------------------------------------------------------------------------
def _cosine_terms(model: Any, demos: Demonstrations, F: FloatArray | None = None) -> FloatArray:
    P = np.concatenate([tr.positions[:-1] for tr in demos], axis=0)
    Q = np.concatenate([tr.positions[1:] for tr in demos], axis=0)
    if F is None:
        F = eval_batch(model, P)
    else:  # the stacked points' velocities without each demonstration's last point
        last = np.cumsum([tr.n_points for tr in demos]) - 1
        F = np.delete(F, last, axis=0)
    D = Q - P
    nf = np.linalg.norm(F, axis=1)
    nd = np.linalg.norm(D, axis=1)
    keep = (nf > 0) & (nd > 0)
    cos = np.einsum("ij,ij->i", F[keep], D[keep]) / (nf[keep] * nd[keep])
    return (np.clip(cos, -1.0, 1.0) + 1.0) / 2.0


def cosine_similarity(model: VectorField, demos: Demonstrations, velocities: Any = None) -> float:
    r"""Normalized cosine similarity (Ahonen 2018, Algorithm 2), averaged.

    For every point p of every demonstration that has a next point q::

        s(p) = ( f(p)·(q − p) / (‖f(p)‖ ‖q − p‖) + 1 ) / 2   ∈ [0, 1]

    and the result is the mean of s over those points.  Points with a
    zero-length step (q = p) or a zero model velocity (f(p) = 0) are skipped —
    the algorithm assumes neither happens; the last point of each
    demonstration has no next point and is not used.

    Parameters
    ----------
    model : VectorField
    demos : Demonstrations
    velocities : array_like, shape (n, d), optional
        The model's velocities at all n points of the demonstrations in the order of
        ``demos.stacked()`` (:func:`field_velocities`), to share one evaluation between several
        metrics; default: the model is evaluated here.

    Returns
    -------
    float
        1 when f points along every step, 0.5 when orthogonal, 0 when
        backwards; NaN if every point was skipped.
    """
    demos = prepare_demos(model, demos)
    s = _cosine_terms(model, demos, _given_velocities(velocities, demos))
    return float(s.mean()) if s.size else float("nan")


# --------------------------------------------------------------------------
# SEDS error (T-RO 2011)
# --------------------------------------------------------------------------
def seds_error(
    model: VectorField,
    demos: Demonstrations,
    r: float = 0.6,
    q: float = 0.4,
    eps: float = 1e-20,
    velocities: Any = None,
) -> float:
    r"""The SEDS paper's velocity error ē (Khansari-Zadeh & Billard, T-RO 2011, Eq. 23).

    .. math::

        \bar e = \frac{1}{T}\sum_{n,t}\sqrt{\,r\Bigl(1 - \frac{\dot x^\top f}{\|\dot x\|\,\|f\| + \varepsilon}\Bigr)^2
                 + q\,\frac{(\dot x - f)^\top(\dot x - f)}{\dot x^\top\dot x + \varepsilon}}

    with ẋ = ẋ_{n,t} the demonstrated velocity and f = f(x_{n,t}) the model's,
    r = 0.6 weighting direction and q = 0.4 magnitude (the values of the
    paper), the sum over all points of all demonstrations and T their number.
    The form above is the one given in the paper's performance-evaluation
    section (checked against independent re-implementations; the paper's own
    PDF could not be read here).

    Deviation, documented: points where the demonstrated velocity is exactly
    zero (LASA sets the last sample's velocity to 0) are left out of the sum
    and of T.  There the formula gives √r · 1 even for a perfect model
    (ẋ = f = 0), and ‖f‖²/ε for any f ≠ 0, so one sample would dominate.

    Parameters
    ----------
    model : VectorField
    demos : Demonstrations
    r, q : float
        Weights of the direction and magnitude terms (>= 0).
    eps : float
        ε of the denominators (> 0); it only guards against 0/0 (f = 0), and
        biases the direction term by about ε/‖ẋ‖².
    velocities : array_like, shape (n, d), optional
        The model's velocities at the stacked demonstration points, as in
        :func:`cosine_similarity`.

    Returns
    -------
    float
        ē >= 0 (0 for a perfect model); NaN when no point has a non-zero
        demonstrated velocity.
    """
    demos = prepare_demos(model, demos)
    for name, v in (("r", r), ("q", q)):
        if not (
            isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(v) and v >= 0
        ):
            raise InvalidInputError(f"{name} must be a finite number >= 0, got {v!r}")
    if not (isinstance(eps, (int, float, np.floating)) and math.isfinite(eps) and eps > 0):
        raise InvalidInputError(f"eps must be a finite number > 0, got {eps!r}")
    F = _given_velocities(velocities, demos)
    X, V = demos.stacked()
    keep = np.any(V != 0, axis=1)
    X, V = X[keep], V[keep]
    if X.shape[0] == 0:
        return float("nan")
    F = eval_batch(model, X) if F is None else F[keep]
    nv = np.linalg.norm(V, axis=1)
    nf = np.linalg.norm(F, axis=1)
    direction = 1.0 - np.einsum("ij,ij->i", V, F) / (nv * nf + eps)
    diff = V - F
    magnitude = np.einsum("ij,ij->i", diff, diff) / (nv * nv + eps)
    return float(np.mean(np.sqrt(r * direction**2 + q * magnitude)))


# --------------------------------------------------------------------------
# velocity RMSE
# --------------------------------------------------------------------------
def velocity_rmse(model: VectorField, demos: Demonstrations, velocities: Any = None) -> float:
    r"""Root mean squared velocity error at the demonstration points.

    .. math:: \mathrm{vRMSE} = \sqrt{\frac{1}{T}\sum_{n,t}\|\dot x_{n,t} - f(x_{n,t})\|^2}

    over all T points of all demonstrations (the prediction RMSE of the
    LPV-DS evaluation scripts).  Units: velocity units (mm/s for LASA).
    ``velocities``, optional: the model's velocities at the stacked demonstration points, as in
    :func:`cosine_similarity`.
    """
    demos = prepare_demos(model, demos)
    F = _given_velocities(velocities, demos)
    X, V = demos.stacked()
    if F is None:
        F = eval_batch(model, X)
    return float(np.sqrt(np.mean(np.sum((V - F) ** 2, axis=1))))
