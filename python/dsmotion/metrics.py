r"""Similarity measures between a dynamical system and demonstrations.

A model is any :class:`~dsmotion.typing.VectorField` (``velocity(x)``,
``velocity_batch(X)``); demonstrations are a
:class:`~dsmotion.data.Demonstrations` (a single
:class:`~dsmotion.data.Trajectory` is accepted too).  Notation: demonstration
n has points x_{n,t} and velocities ẋ_{n,t}, t = 1..T_n; f is the model.

=====================  ====================================================  ==============================
name (``evaluate``)    what                                                  source
=====================  ====================================================  ==============================
``cosine_similarity``  mean of (1 + cos∠(f(p), q − p))/2 over demo steps     Ahonen 2018, Algorithm 2
``cumulative_error``   Σ ‖x_k − q_k‖ of a time-agnostic reproduction          Ahonen 2018, Algorithm 1
``seds_error``         ē with r = 0.6, q = 0.4                               Khansari-Zadeh & Billard 2011, Eq. 23
``swept_error_area``   Σ area between reproduction and demonstration         Khansari-Zadeh & Billard 2014, Eq. 14
``vrmse``              √(mean ‖ẋ − f(x)‖²) at demo points                    (LPV-DS evaluation scripts)
``dtw``                mean DTW distance reproduction ↔ demonstration        Sakoe & Chiba 1978
``endpoint_error``     mean ‖x_final − x*‖ of reproductions
``convergence_rate``   fraction of random starts that reach x*
=====================  ====================================================  ==============================

Arrival from the demonstrations' own starts (:func:`demo_arrivals`, in :func:`evaluate` under
:data:`ARRIVAL_NAMES`): does the reproduction from each demonstration's first point reach the goal
(within 1 % of the data's extent) within 2× that demonstration's duration, when, and how far from
the goal does it end — the first criterion of the acceptance check
(:mod:`dsmotion.learners.acceptance`).  It can disagree with ``convergence_rate``: random starts in
the box may all converge while the reproduction from a demonstration's resting start creeps;
:func:`disagreement` says so in one sentence.

=========================  ================================================================
``demo_arrival_rate``      fraction of the demonstrations' starts that arrive in time
``demo_arrival_time``      largest arrival time over duration (inf when one does not arrive)
``demo_final_distance``    largest distance to the goal at arrival or at 2× the duration
=========================  ================================================================

References
----------
* J. Ahonen, *Learning dynamical systems from demonstrations* (MSc thesis,
  2018), Sec. 2.4 (Algorithms 1 and 2) and Eq. 5.1.
* S. M. Khansari-Zadeh, A. Billard, "Learning stable nonlinear dynamical
  systems with Gaussian mixture models", *IEEE T-RO* 27(5), 2011.
* S. M. Khansari-Zadeh, A. Billard, "Learning control Lyapunov function to
  ensure stability of dynamical system-based robot reaching motions",
  *Robotics and Autonomous Systems* 62(6), 2014.
* H. Sakoe, S. Chiba, "Dynamic programming algorithm optimization for spoken
  word recognition", *IEEE T-ASSP* 26(1), 1978.

Reproductions ("rollouts") used by ``swept_error_area``, ``dtw`` and
``endpoint_error`` start at each demonstration's first point and are sampled
at the demonstration's own times (RK4, one step per sample interval unless
``max_step`` is given; :func:`dsmotion.rollout.rollout_at_times_batch`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from dsmotion.data.demonstrations import Demonstrations, Trajectory
from dsmotion.errors import InvalidInputError
from dsmotion.rollout import (
    _check_model,
    _integrate_batch,
    rollout_at_times_batch,
    time_agnostic_rollout_batch,
)

if TYPE_CHECKING:
    from dsmotion.typing import FloatArray, VectorField

__all__ = [
    "ARRIVAL_NAMES",
    "METRIC_NAMES",
    "convergence_rate",
    "cosine_similarity",
    "cumulative_error",
    "cumulative_error_per_demo",
    "demo_arrivals",
    "disagreement",
    "dtw_distance",
    "dtw_to_demos",
    "endpoint_error",
    "evaluate",
    "reproduce",
    "seds_error",
    "similarity_from_error",
    "swept_area",
    "swept_error_area",
    "velocity_rmse",
]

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
#: Names of :func:`evaluate`'s arrival figures (also computed by default, after METRIC_NAMES).
ARRIVAL_NAMES = ("demo_arrival_rate", "demo_arrival_time", "demo_final_distance")


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------
def _as_demos(demos: Any) -> Demonstrations:
    if isinstance(demos, Demonstrations):
        return demos
    if isinstance(demos, Trajectory):
        return Demonstrations([demos], goal=demos.end)
    raise InvalidInputError(
        f"demos must be a Demonstrations or a Trajectory, got {type(demos).__name__}"
    )


def _eval_batch(model: Any, X: FloatArray) -> FloatArray:
    F = np.asarray(model.velocity_batch(X), dtype=np.float64)
    if F.shape != X.shape:
        raise InvalidInputError(
            f"model.velocity_batch returned shape {F.shape} for input of shape {X.shape}"
        )
    return F


def _prepare(model: Any, demos: Any) -> Demonstrations:
    _check_model(model)
    return _as_demos(demos)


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
    demos = _prepare(model, demos)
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
# Algorithm 2: normalized cosine similarity
# --------------------------------------------------------------------------
def _cosine_terms(model: Any, demos: Demonstrations) -> FloatArray:
    P = np.concatenate([tr.positions[:-1] for tr in demos], axis=0)
    Q = np.concatenate([tr.positions[1:] for tr in demos], axis=0)
    F = _eval_batch(model, P)
    D = Q - P
    nf = np.linalg.norm(F, axis=1)
    nd = np.linalg.norm(D, axis=1)
    keep = (nf > 0) & (nd > 0)
    cos = np.einsum("ij,ij->i", F[keep], D[keep]) / (nf[keep] * nd[keep])
    return (np.clip(cos, -1.0, 1.0) + 1.0) / 2.0


def cosine_similarity(model: VectorField, demos: Demonstrations) -> float:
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

    Returns
    -------
    float
        1 when f points along every step, 0.5 when orthogonal, 0 when
        backwards; NaN if every point was skipped.
    """
    demos = _prepare(model, demos)
    s = _cosine_terms(model, demos)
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

    Returns
    -------
    float
        ē >= 0 (0 for a perfect model); NaN when no point has a non-zero
        demonstrated velocity.
    """
    demos = _prepare(model, demos)
    for name, v in (("r", r), ("q", q)):
        if not (
            isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(v) and v >= 0
        ):
            raise InvalidInputError(f"{name} must be a finite number >= 0, got {v!r}")
    if not (isinstance(eps, (int, float, np.floating)) and math.isfinite(eps) and eps > 0):
        raise InvalidInputError(f"eps must be a finite number > 0, got {eps!r}")
    X, V = demos.stacked()
    keep = np.any(V != 0, axis=1)
    X, V = X[keep], V[keep]
    if X.shape[0] == 0:
        return float("nan")
    F = _eval_batch(model, X)
    nv = np.linalg.norm(V, axis=1)
    nf = np.linalg.norm(F, axis=1)
    direction = 1.0 - np.einsum("ij,ij->i", V, F) / (nv * nf + eps)
    diff = V - F
    magnitude = np.einsum("ij,ij->i", diff, diff) / (nv * nv + eps)
    return float(np.mean(np.sqrt(r * direction**2 + q * magnitude)))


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
    demos = _prepare(model, demos)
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
    demos = _prepare(model, demos)
    reps = reproduce(model, demos, method, max_step) if reproductions is None else reproductions
    return float(sum(swept_area(r, tr.positions) for r, tr in zip(reps, demos)))


# --------------------------------------------------------------------------
# velocity RMSE
# --------------------------------------------------------------------------
def velocity_rmse(model: VectorField, demos: Demonstrations) -> float:
    r"""Root mean squared velocity error at the demonstration points.

    .. math:: \mathrm{vRMSE} = \sqrt{\frac{1}{T}\sum_{n,t}\|\dot x_{n,t} - f(x_{n,t})\|^2}

    over all T points of all demonstrations (the prediction RMSE of the
    LPV-DS evaluation scripts).  Units: velocity units (mm/s for LASA).
    """
    demos = _prepare(model, demos)
    X, V = demos.stacked()
    F = _eval_batch(model, X)
    return float(np.sqrt(np.mean(np.sum((V - F) ** 2, axis=1))))


# --------------------------------------------------------------------------
# DTW
# --------------------------------------------------------------------------
def dtw_distance(a: Any, b: Any) -> float:
    r"""Dynamic time warping distance (Sakoe & Chiba 1978), Euclidean cost.

    .. math::

        D_{i,j} = \|a_i - b_j\| + \min(D_{i-1,j},\ D_{i,j-1},\ D_{i-1,j-1}),
        \qquad D_{0,0} = \|a_0 - b_0\|

    and the result is D_{n−1,m−1}: the smallest sum of point distances along a
    monotone warping path from (0, 0) to (n−1, m−1) (not normalised).  The
    recursion is evaluated one anti-diagonal i + j = k at a time (cells on it
    depend only on diagonals k − 1 and k − 2), vectorised, in O(nm) time and
    O(n + m) memory.

    Parameters
    ----------
    a : array_like, shape (n, d) (or (n,) for d = 1)
    b : array_like, shape (m, d)

    Returns
    -------
    float
    """
    A = np.asarray(a, dtype=np.float64)
    B = np.asarray(b, dtype=np.float64)
    if A.ndim == 1:
        A = A[:, None]
    if B.ndim == 1:
        B = B[:, None]
    if A.ndim != 2 or B.ndim != 2 or A.shape[1] != B.shape[1]:
        raise InvalidInputError(
            f"a and b must be (n, d) and (m, d) arrays, got {np.shape(a)} and {np.shape(b)}"
        )
    n, m = A.shape[0], B.shape[0]
    if n == 0 or m == 0:
        raise InvalidInputError("a and b need at least one point each")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise InvalidInputError("a and b must be finite")
    inf = np.inf
    # prev1[i + 1] = D[i, k-1-i], prev2[i + 1] = D[i, k-2-i]; index 0 is the i = -1 border.
    prev2 = np.full(n + 1, inf)
    prev1 = np.full(n + 1, inf)
    prev1[1] = float(np.linalg.norm(A[0] - B[0]))
    for k in range(1, n + m - 1):
        lo = max(0, k - m + 1)
        hi = min(n - 1, k)
        i = np.arange(lo, hi + 1)
        cost = np.sqrt(np.sum((A[i] - B[k - i]) ** 2, axis=1))
        best = np.minimum(np.minimum(prev1[i], prev1[i + 1]), prev2[i])
        cur = np.full(n + 1, inf)
        cur[i + 1] = cost + best
        prev2, prev1 = prev1, cur
    return float(prev1[n])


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
    :func:`reproduce`) and the demonstration."""
    demos = _prepare(model, demos)
    reps = reproduce(model, demos, method, max_step) if reproductions is None else reproductions
    return float(np.mean([dtw_distance(r, tr.positions) for r, tr in zip(reps, demos)]))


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
    demos = _prepare(model, demos)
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
    demos = _prepare(model, demos)
    if isinstance(n_starts, bool) or not isinstance(n_starts, (int, np.integer)) or n_starts < 1:
        raise InvalidInputError(f"n_starts must be an int >= 1, got {n_starts!r}")
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise InvalidInputError(f"n_steps must be an int >= 1, got {n_steps!r}")
    if method not in ("rk4", "euler"):
        raise InvalidInputError(f"method must be 'rk4' or 'euler', got {method!r}")
    if not (
        isinstance(box_scale, (int, float, np.floating, np.integer))
        and math.isfinite(box_scale)
        and box_scale > 0
    ):
        raise InvalidInputError(f"box_scale must be a finite number > 0, got {box_scale!r}")
    lo, hi = demos.bounding_box()
    diag = float(np.linalg.norm(hi - lo))
    if tol is None:
        tol_f = 0.01 * diag
    else:
        if not (
            isinstance(tol, (int, float, np.floating, np.integer))
            and math.isfinite(tol)
            and tol > 0
        ):
            raise InvalidInputError(f"tol must be a finite number > 0, got {tol!r}")
        tol_f = float(tol)
    if t_max is None:
        t_max_f = 5.0 * float(demos.durations().max())
    else:
        if not (
            isinstance(t_max, (int, float, np.floating, np.integer))
            and math.isfinite(t_max)
            and t_max > 0
        ):
            raise InvalidInputError(f"t_max must be a finite number > 0, got {t_max!r}")
        t_max_f = float(t_max)
    centre = 0.5 * (lo + hi)
    half = 0.5 * box_scale * (hi - lo)
    goal = demos.goal
    rng = np.random.default_rng(seed)
    starts = np.empty((0, demos.dim))
    for _ in range(1000):
        need = int(n_starts) - starts.shape[0]
        if need == 0:
            break
        cand = centre + half * rng.uniform(-1.0, 1.0, size=(need, demos.dim))
        cand = cand[np.linalg.norm(cand - goal, axis=1) > tol_f]
        starts = np.vstack([starts, cand])
    else:  # the box lies inside the tolerance ball
        raise InvalidInputError(
            f"cannot draw starts outside the goal tolerance {tol_f:.6g} in the sampling box"
        )
    dt = t_max_f / int(n_steps)
    _, _, reached = _integrate_batch(
        model, starts, dt, int(n_steps), method, goal, np.full(starts.shape[0], tol_f), record=False
    )
    return float(np.mean(reached))


# --------------------------------------------------------------------------
# everything at once
# --------------------------------------------------------------------------
def demo_arrivals(model: VectorField, demos: Demonstrations) -> dict[str, Any]:
    """The reproduction from every demonstration's first point, up to 2× its duration.

    Integration, tolerance and durations are those of the acceptance check
    (:func:`dsmotion.learners.acceptance.check_acceptance`): RK4 in units of the data, goal
    tolerance 1 % of the data's extent, the duration of each demonstration's motion (rest at
    either end not counted).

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
        (largest arrival time / duration; inf if one does not arrive), ``worst_distance``.
    """
    from dsmotion.learners.acceptance import arrivals_from_starts

    demos = _prepare(model, demos)
    return arrivals_from_starts(model, demos)


def disagreement(values: dict[str, Any]) -> str | None:
    """A sentence when the random-start ``convergence_rate`` and the arrival from the
    demonstrations' starts tell different stories (all random starts converge but a demonstration
    start does not arrive in time, or the reverse), else None."""
    conv = values.get("convergence_rate")
    arr = values.get("demo_arrival_rate")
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


def evaluate(
    model: VectorField,
    demos: Demonstrations,
    metrics: Iterable[str] | None = None,
    *,
    method: str = "rk4",
    max_step: float | None = None,
    n_starts: int = 1000,
    seed: int = 0,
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
        computed once.
    method : {"rk4", "euler"}
        Integration of the reproductions (:func:`reproduce`) and of the
        convergence test.
    max_step : float, optional
        Step cap of the reproductions.
    n_starts, seed
        Of :func:`convergence_rate`.

    Returns
    -------
    dict[str, float]
        Keys in the order of :data:`METRIC_NAMES`: ``cosine_similarity``
        (:func:`cosine_similarity`), ``cumulative_error``
        (:func:`cumulative_error`), ``seds_error`` (:func:`seds_error`),
        ``swept_error_area`` (:func:`swept_error_area`), ``vrmse``
        (:func:`velocity_rmse`), ``dtw`` (:func:`dtw_to_demos`),
        ``endpoint_error`` (:func:`endpoint_error`), ``convergence_rate``
        (:func:`convergence_rate`), then ``demo_arrival_rate``, ``demo_arrival_time``,
        ``demo_final_distance`` (:func:`demo_arrivals`).  Pass the result to
        :func:`disagreement` for a plain statement when convergence and arrival disagree.
    """
    demos = _prepare(model, demos)
    if metrics is None:
        wanted = list(METRIC_NAMES) + list(ARRIVAL_NAMES)
    else:
        if isinstance(metrics, str):
            metrics = [metrics]
        wanted = list(metrics)
        unknown = [m for m in wanted if m not in METRIC_NAMES and m not in ARRIVAL_NAMES]
        if unknown:
            raise InvalidInputError(
                f"unknown metric(s) {unknown}; valid names: {', '.join(METRIC_NAMES + ARRIVAL_NAMES)}"
            )
    if method not in ("rk4", "euler"):
        raise InvalidInputError(f"method must be 'rk4' or 'euler', got {method!r}")
    reps = None
    if {"swept_error_area", "dtw", "endpoint_error"} & set(wanted):
        reps = reproduce(model, demos, method, max_step)
    out: dict[str, float] = {}
    for name in METRIC_NAMES:
        if name not in wanted:
            continue
        if name == "cosine_similarity":
            out[name] = cosine_similarity(model, demos)
        elif name == "cumulative_error":
            out[name] = cumulative_error(model, demos)
        elif name == "seds_error":
            out[name] = seds_error(model, demos)
        elif name == "swept_error_area":
            out[name] = swept_error_area(model, demos, reproductions=reps)
        elif name == "vrmse":
            out[name] = velocity_rmse(model, demos)
        elif name == "dtw":
            out[name] = dtw_to_demos(model, demos, reproductions=reps)
        elif name == "endpoint_error":
            out[name] = float(endpoint_error(model, demos, reproductions=reps))
        elif name == "convergence_rate":
            out[name] = convergence_rate(model, demos, n_starts=n_starts, seed=seed, method=method)
    if set(ARRIVAL_NAMES) & set(wanted):
        arr = demo_arrivals(model, demos)
        got = {
            "demo_arrival_rate": arr["rate"],
            "demo_arrival_time": arr["worst_time_ratio"],
            "demo_final_distance": arr["worst_distance"],
        }
        out.update({k: float(v) for k, v in got.items() if k in wanted})
    return out
