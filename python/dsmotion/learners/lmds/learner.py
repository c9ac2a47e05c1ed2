"""LMDS: locally modulated dynamical systems, learned by Gaussian-process regression.

A base system ``ẋ = f(x)`` (any fitted :class:`dsmotion.DynamicalSystem`: linear, SEDS, diffeomorphic,
…) is reshaped by a state-dependent matrix (Kronander, Khansari & Billard, "Incremental motion learning
with locally modulated dynamical systems", *Robotics and Autonomous Systems* 70, 2015, and IROS 2015;
Ahonen 2018, Sec. 3.3, Eq. 3.55–3.63)::

    ẋ = M(x) f(x),    M(x) = (1 + κ(x)) R(x),

whose parameters are the outputs of one zero-mean GP ``ξ(x)`` with a squared-exponential kernel shared
by its outputs. The evaluator is the Rust core's :class:`dsmotion.LMDSModel` (docs/math.md §7); this
module computes the modulation data, selects the GP training points, fits the kernel
hyperparameters, and adds demonstrations incrementally.

Modulation data at a demonstration point ``(x, ẋ)`` with ``f = f(x)``:

* 2-D (kind ``"angle"``): the signed angle from ``f`` to ``ẋ``,
  ``φ = atan2(f₁ẋ₂ − f₂ẋ₁, f·ẋ)``, made continuous along each demonstration with ``numpy.unwrap``
  and shifted by a multiple of 2π so that its median lies within π of the current model's
  prediction (0 for a fresh fit, the zero-mean prior);
* 3-D, Remark 3.57: the axis ``v = f × ẋ/‖f × ẋ‖`` (3.58) and the angle
  ``γ = arccos(f·ẋ/(‖f‖‖ẋ‖))`` (3.59, computed as ``atan2(‖f × ẋ‖, f·ẋ)``), learned either as the
  compact axis-angle ``ω = γ v`` (kind ``"axis_angle"``, continuous, and ``ω → 0`` gives ``R → I``)
  or as the thesis's four outputs ``[v, γ]`` (kind ``"axis_gamma"``, Eq. 3.61–3.62);
* optionally (``learn_speed=True``; the thesis leaves it out, and so does the default) the speed
  factor ``κ = ‖ẋ‖/‖f‖ − 1``, clipped to ``[κ_min, κ_max]``.

Locality and stability (see docs/lmds.md): the GP mean decays to 0 — so ``M → I`` — away from the
training points; the core forces ``M = I`` in the ball ``‖x − x*‖ ≤ goal_radius`` (with a smoothstep
blend of width ``blend_width`` beyond it), so the goal keeps the base's local asymptotic stability, and
``κ ≥ κ_min > −1`` keeps ``M`` full rank, so no equilibrium other than the base's can appear.

Data selection (``selection``):

* ``"sparse"`` (default): the error-driven rule of Kronander et al. (2015): the demonstration points
  are visited in order (by default interleaved across the demonstrations by phase) and one is added
  to the GP only where the current model's velocity error — the angle between ``M(x) f(x)`` and
  ``ẋ``, or the relative speed error — exceeds a threshold and the GP is not already certain there.
  The GP posterior at every candidate is updated in O(N P) per addition (rank-one Cholesky
  extension, :class:`~dsmotion.learners._gp.SequentialGP`). If the cap ``max_points`` is reached before
  the first pass is through, the thresholds are raised and the pass restarts, so that the points
  cover all the data; leftover budget is then spent at lower thresholds;
* ``"average"``: the thesis's heuristic (Sec. 3.3.3): ``n_average`` points evenly spaced in arc length
  on the time-averaged demonstration;
* ``"all"``: every usable point, thinned evenly to at most ``max_points``.

Hyperparameters ``(ℓ, σ_f², σ_n²)`` are fixed by the user or fitted by maximising the log marginal
likelihood of the shared-kernel, multi-output GP (Rasmussen & Williams 2006, Eq. 2.30 and 5.9;
:mod:`dsmotion.learners._gp`) with L-BFGS-B over log-hyperparameters, the length scales bounded to
``[min_length_scale, max_length_scale]`` times the bounding-box diagonal and the noise-to-signal
ratio ``σ_n²/σ_f²`` to at most ``max_noise_ratio``. An overshoot guard then raises the noise variance
while the GP mean's rotation angle anywhere in the box 1.5× the data exceeds ``max_overshoot`` times
the largest target angle (a nearly noise-free GP can extrapolate to huge angles next to steep data).

Incremental learning: :meth:`LMDS.update` / :func:`update` add new demonstrations to a fitted model
without retraining the base and without changing the hyperparameters; the result is a new model and
differs from the old one only where the new points' posterior correlations reach.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from dsmotion.core import DynamicalSystem, GaussianProcess, LMDSModel, SpeedLimitedDS
from dsmotion.data.demonstrations import Demonstrations, Trajectory
from dsmotion.errors import (
    DemonstrationError,
    FitWarning,
    InvalidInputError,
    InvalidParameterError,
    NotFittedError,
)
from dsmotion.learners._prepare import data_scale
from dsmotion.learners.seds import (
    _check_limit_options,
    _demo_check,
    _demo_reach,
    _finish_fit,
    _Frame,
    _prepared,
    _speed_limit,
    _speed_limited,
)

from ._gp import Hyperparameters, SequentialGP, fit_hyperparameters

__all__ = [
    "KINDS",
    "LMDS",
    "ORDERS",
    "SELECTIONS",
    "LMDSResult",
    "ModulationData",
    "modulation_data",
    "update",
]

#: kind -> (state dimension, number of rotation outputs)
KINDS = {"angle": (2, 1), "axis_angle": (3, 3), "axis_gamma": (3, 4)}
#: data-selection rules
SELECTIONS = ("sparse", "average", "all")
#: orders in which the sparse rule visits the demonstration points
ORDERS = ("time", "demo")

_DEFAULT_KIND = {2: "angle", 3: "axis_angle"}


def _single_threaded_blas():
    """One BLAS thread for the training's small (≤ a few hundred rows) matrices, where threads only
    add contention; a no-op without ``threadpoolctl``."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - optional
        return nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


DEFAULT_MAX_POINTS = 200


# --------------------------------------------------------------------------------------------------
# option checks
# --------------------------------------------------------------------------------------------------
def _positive(
    value: Any, name: str, allow_none: bool = False, allow_zero: bool = False
) -> float | None:
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidParameterError(f"invalid parameter `{name}`: {value!r} is not a number")
    v = float(value)
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise InvalidParameterError(
            f"invalid parameter `{name}`: {value!r} (must be finite and {bound})"
        )
    return v


def _count(value: Any, name: str, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or int(value) < minimum:
        raise InvalidParameterError(
            f"invalid parameter `{name}`: {value!r} (must be an int >= {minimum})"
        )
    return int(value)


def _check_selection(selection: Any) -> str:
    if selection not in SELECTIONS:
        raise InvalidParameterError(
            f"invalid parameter `selection`: {selection!r} (must be one of {', '.join(map(repr, SELECTIONS))})"
        )
    return str(selection)


def _check_order(order: Any) -> str:
    if order not in ORDERS:
        raise InvalidParameterError(
            f"invalid parameter `order`: {order!r} (must be one of {', '.join(map(repr, ORDERS))})"
        )
    return str(order)


def _check_gain(value: Any) -> float:
    v = _positive(value, "min_gain", allow_zero=True)
    if v >= 1.0:
        raise InvalidParameterError(f"invalid parameter `min_gain`: {value!r} (must be in [0, 1))")
    return v


def _check_kappa_bounds(kappa_min: Any, kappa_max: Any) -> tuple[float, float | None]:
    if isinstance(kappa_min, bool) or not isinstance(
        kappa_min, (int, float, np.integer, np.floating)
    ):
        raise InvalidParameterError(f"invalid parameter `kappa_min`: {kappa_min!r} is not a number")
    kmin = float(kappa_min)
    if not (-1.0 < kmin <= 0.0):
        raise InvalidParameterError(
            f"invalid parameter `kappa_min`: {kappa_min!r} (must satisfy -1 < kappa_min <= 0)"
        )
    kmax = _positive(kappa_max, "kappa_max", allow_none=True, allow_zero=True)
    return kmin, kmax


def _check_demos(demonstrations: Any, name: str = "demonstrations") -> Demonstrations:
    if isinstance(demonstrations, Trajectory):
        demonstrations = Demonstrations([demonstrations], goal=demonstrations.end)
    if not isinstance(demonstrations, Demonstrations):
        raise InvalidInputError(
            f"invalid argument `{name}`: expected a dsmotion.data.Demonstrations, got {type(demonstrations).__name__}"
        )
    if demonstrations.dim not in _DEFAULT_KIND:
        raise DemonstrationError(
            f"{name}: LMDS supports 2-D and 3-D demonstrations, got dimension {demonstrations.dim}"
        )
    return demonstrations


class _FrameBase:
    """A base system seen in the normalised coordinates of a :class:`~dsmotion.learners.seds._Frame`:
    f'(x') = f(s x' + x*)/s, rounded to the frame's grid (so that the modulation data of a fit in
    millimetres are the bits of the fit in metres)."""

    def __init__(self, base: Any, frame: _Frame) -> None:
        self.base, self.frame = base, frame
        self.goal = np.zeros(frame.goal.size)
        self.dim = frame.goal.size

    def velocity_batch(self, X: np.ndarray) -> np.ndarray:
        f = self.frame
        return f.velocities(self.base.velocity_batch(np.asarray(X) * f.scale + f.goal))


def _unwrap(model: Any) -> Any:
    """The model inside a :class:`~dsmotion.SpeedLimitedDS` (the model itself otherwise)."""
    while isinstance(model, SpeedLimitedDS):
        model = model.base
    return model


# --------------------------------------------------------------------------------------------------
# rotations applied to vectors (vectorised; the core evaluates the same maps, docs/math.md §6)
# --------------------------------------------------------------------------------------------------
def _rotate_2d(phi: np.ndarray, F: np.ndarray) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    return np.stack([c * F[:, 0] - s * F[:, 1], s * F[:, 0] + c * F[:, 1]], axis=1)


def _rotate_3d(omega: np.ndarray, F: np.ndarray) -> np.ndarray:
    """``exp([ω]×) u`` row-wise by Rodrigues: ``u + a ω×u + b ω×(ω×u)``, a = sin θ/θ, b = (1 − cos θ)/θ²."""
    theta = np.linalg.norm(omega, axis=1)
    small = theta < 1e-4
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    a = np.where(small, 1.0 - t2 / 6.0, np.sin(t) / t)
    b = np.where(small, 0.5 - t2 / 24.0, 0.5 * (np.sin(0.5 * t) / (0.5 * t)) ** 2)
    wxu = np.cross(omega, F)
    return F + a[:, None] * wxu + b[:, None] * np.cross(omega, wxu)


def _modulated(
    kind: str, xi: np.ndarray, F: np.ndarray, has_kappa: bool, kmin: float, kmax: float | None
):
    """``(1 + κ̃) R(ξ) f`` row-wise for GP outputs ``xi`` (n, m) at points with base velocity ``F``."""
    n_rot = KINDS[kind][1]
    if kind == "angle":
        G = _rotate_2d(xi[:, 0], F)
    elif kind == "axis_angle":
        G = _rotate_3d(xi[:, :3], F)
    else:
        G = _rotate_3d(xi[:, 3:4] * xi[:, :3], F)
    if has_kappa:
        k = np.maximum(xi[:, n_rot], kmin)
        if kmax is not None:
            k = np.minimum(k, kmax)
        G = (1.0 + k)[:, None] * G
    return G


# --------------------------------------------------------------------------------------------------
# modulation data
# --------------------------------------------------------------------------------------------------
@dataclass
class ModulationData:
    """Modulation data of a set of demonstrations, one entry per demonstration.

    Attributes
    ----------
    kind : str
    learn_speed : bool
    positions : list of ndarray, shape (T_n, d)
        The usable points (non-degenerate, outside the drop radius), in demonstration order.
    targets : list of ndarray, shape (T_n, m)
        GP targets: ``[φ]``, ``[ω]`` or ``[v, γ]``, then ``κ`` when ``learn_speed``.
    base_velocities, velocities : list of ndarray, shape (T_n, d)
        ``f(x)`` and the demonstrated ``ẋ`` at those points.
    phases : list of ndarray, shape (T_n,)
        ``(t − t_0)/(t_end − t_0)`` of those points in their demonstration.
    n_dropped_goal, n_dropped_degenerate, n_dropped_slow : int
        Points dropped inside the goal ball, where ``‖ẋ‖`` or ``‖f(x)‖`` vanish, and near rest.
    """

    kind: str
    learn_speed: bool
    positions: list = field(default_factory=list)
    targets: list = field(default_factory=list)
    base_velocities: list = field(default_factory=list)
    velocities: list = field(default_factory=list)
    phases: list = field(default_factory=list)
    n_dropped_goal: int = 0
    n_dropped_degenerate: int = 0
    n_dropped_slow: int = 0

    @property
    def n_points(self) -> int:
        return int(sum(p.shape[0] for p in self.positions))

    def stacked(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(X, Y, F, V)`` of all demonstrations, concatenated in order."""
        d = self.positions[0].shape[1] if self.positions else 0
        m = self.targets[0].shape[1] if self.targets else 0
        if self.n_points == 0:
            return np.empty((0, d)), np.empty((0, m)), np.empty((0, d)), np.empty((0, d))
        return (
            np.concatenate(self.positions),
            np.concatenate(self.targets),
            np.concatenate(self.base_velocities),
            np.concatenate(self.velocities),
        )


def _n_outputs(kind: str, learn_speed: bool) -> int:
    return KINDS[kind][1] + (1 if learn_speed else 0)


def modulation_data(
    base: Any,
    demonstrations: Demonstrations,
    kind: str | None = None,
    learn_speed: bool = False,
    drop_radius: float = 0.0,
    kappa_min: float = -0.9,
    kappa_max: float | None = None,
    reference: Callable[[np.ndarray], np.ndarray] | None = None,
    min_speed: float = 0.0,
) -> ModulationData:
    """Modulation targets of every demonstration point with respect to a base system.

    Parameters
    ----------
    base : DynamicalSystem
        The base ``f``; anything with ``velocity_batch`` (n, d) → (n, d).
    demonstrations : Demonstrations
        2-D or 3-D.
    kind : {"angle", "axis_angle", "axis_gamma"}, optional
        Default ``"angle"`` in 2-D, ``"axis_angle"`` in 3-D.
    learn_speed : bool
        Append ``κ = ‖ẋ‖/‖f‖ − 1`` (clipped to ``[kappa_min, kappa_max]``).
    drop_radius : float
        Points with ``‖x − x*‖ < drop_radius`` are dropped (x* = the demonstrations' goal).
    kappa_min, kappa_max : float
        Clip of the ``κ`` targets.
    reference : callable, optional
        2-D only: ``X (n, 2) -> φ̂ (n,)``, the current model's angle; each demonstration's unwrapped
        angle is shifted by the multiple of 2π that brings its median closest to ``φ̂`` there (default
        ``φ̂ = 0``, the zero-mean prior).
    min_speed : float
        Points slower than this fraction of their demonstration's top speed are dropped (the
        direction of a velocity estimated near rest is noise).

    Returns
    -------
    ModulationData
        2-D: ``φ = atan2(f × ẋ, f · ẋ)`` (the signed angle from ``f`` to ``ẋ``), unwrapped along each
        demonstration. 3-D: Remark 3.57 of Ahonen (2018): ``v = f × ẋ/‖f × ẋ‖`` (3.58),
        ``γ = atan2(‖f × ẋ‖, f · ẋ)`` (= 3.59), as ``ω = γ v`` or ``[v, γ]``; where ``f × ẋ`` vanishes
        ``ω = 0`` resp. ``v`` is carried over from the neighbouring point.
    """
    demos = _check_demos(demonstrations)
    d = demos.dim
    if kind is None:
        kind = _DEFAULT_KIND[d]
    if kind not in KINDS:
        raise InvalidParameterError(
            f"invalid parameter `kind`: {kind!r} (must be one of {', '.join(map(repr, KINDS))})"
        )
    if KINDS[kind][0] != d:
        raise InvalidParameterError(
            f"invalid parameter `kind`: {kind!r} needs {KINDS[kind][0]}-D data, got {d}-D"
        )
    kmin, kmax = _check_kappa_bounds(kappa_min, kappa_max)
    r_drop = _positive(drop_radius, "drop_radius", allow_zero=True)
    min_speed = _positive(min_speed, "min_speed", allow_zero=True)
    if min_speed >= 1.0:
        raise InvalidParameterError(
            f"invalid parameter `min_speed`: {min_speed!r} (must be in [0, 1))"
        )
    goal = demos.goal
    out = ModulationData(kind=kind, learn_speed=bool(learn_speed))
    vmax = max(float(np.max(np.linalg.norm(tr.velocities, axis=1))) for tr in demos)
    for tr in demos:
        X = tr.positions
        V = tr.velocities
        ph = (tr.times - tr.times[0]) / max(float(tr.times[-1] - tr.times[0]), 1e-300)
        F = np.asarray(base.velocity_batch(X), dtype=np.float64)
        if F.shape != X.shape:
            raise InvalidParameterError(
                f"invalid parameter `base`: velocity_batch returned shape {F.shape} for {X.shape}"
            )
        nf = np.linalg.norm(F, axis=1)
        nv = np.linalg.norm(V, axis=1)
        fmax = float(nf.max()) if nf.size else 0.0
        ok = (
            np.isfinite(nf)
            & np.isfinite(nv)
            & (nv > 1e-9 * vmax)
            & (nf > 1e-12 * max(fmax, 1e-300))
        )
        out.n_dropped_degenerate += int(np.count_nonzero(~ok))
        if min_speed > 0 and nv.size:
            slow = ok & (nv < min_speed * float(np.max(nv[np.isfinite(nv)], initial=0.0)))
            out.n_dropped_slow += int(np.count_nonzero(slow))
            ok &= ~slow
        X, V, F, nf, nv, ph = X[ok], V[ok], F[ok], nf[ok], nv[ok], ph[ok]
        if X.shape[0] == 0:
            continue
        if kind == "angle":
            cross = F[:, 0] * V[:, 1] - F[:, 1] * V[:, 0]
            dot = np.einsum("ij,ij->i", F, V)
            phi = np.unwrap(np.arctan2(cross, dot))
            rot = phi[:, None]
        else:
            C = np.cross(F, V)
            nc = np.linalg.norm(C, axis=1)
            dot = np.einsum("ij,ij->i", F, V)
            gamma = np.arctan2(nc, dot)
            degenerate = nc <= 1e-12 * nf * nv
            axis = np.zeros_like(C)
            axis[~degenerate] = C[~degenerate] / nc[~degenerate, None]
            if kind == "axis_angle":
                rot = gamma[:, None] * axis
                rot[degenerate] = (
                    0.0  # γ ≈ 0 there (γ ≈ π with an undefined axis is not representable)
                )
            else:
                good = np.flatnonzero(~degenerate)
                if good.size:  # carry the nearest defined axis into undefined stretches
                    nearest = good[
                        np.clip(np.searchsorted(good, np.arange(axis.shape[0])), 0, good.size - 1)
                    ]
                    axis[degenerate] = axis[nearest[degenerate]]
                rot = np.concatenate([axis, gamma[:, None]], axis=1)
        cols = [rot]
        if learn_speed:
            kappa = nv / nf - 1.0
            kappa = np.maximum(kappa, kmin)
            if kmax is not None:
                kappa = np.minimum(kappa, kmax)
            cols.append(kappa[:, None])
        Y = np.concatenate(cols, axis=1)
        far = np.linalg.norm(X - goal, axis=1) >= r_drop
        out.n_dropped_goal += int(np.count_nonzero(~far))
        X, Y, F, V, ph = X[far], Y[far], F[far], V[far], ph[far]
        if X.shape[0] == 0:
            continue
        if kind == "angle":
            ref = (
                np.zeros(X.shape[0])
                if reference is None
                else np.asarray(reference(X), dtype=np.float64)
            )
            shift = 2.0 * math.pi * round(float(np.median(Y[:, 0] - ref)) / (2.0 * math.pi))
            Y[:, 0] -= shift
        out.positions.append(X)
        out.targets.append(Y)
        out.base_velocities.append(F)
        out.velocities.append(V)
        out.phases.append(ph)
    return out


def _thin(n_total: int, lengths: list[int], max_count: int) -> np.ndarray:
    """Indices into the concatenation of segments of the given lengths, every k-th point of each
    segment (k the smallest stride that keeps at most ``max_count``; approximately even)."""
    if n_total <= max_count:
        return np.arange(n_total)
    stride = int(math.ceil(n_total / max_count))
    idx = []
    start = 0
    for n in lengths:
        idx.append(start + np.arange(0, n, stride))
        start += n
    out = np.concatenate(idx)
    if out.size > max_count:  # rounding across segments
        out = out[np.round(np.linspace(0, out.size - 1, max_count)).astype(int)]
    return out


def _average_trajectory(demos: Demonstrations) -> Demonstrations:
    """The time-normalised mean of the demonstrations (positions and velocities)."""
    T = max(tr.n_points for tr in demos)
    P = np.zeros((T, demos.dim))
    V = np.zeros((T, demos.dim))
    u = np.linspace(0.0, 1.0, T)
    for tr in demos:
        s = (tr.times - tr.times[0]) / max(tr.times[-1] - tr.times[0], 1e-300)
        for i in range(demos.dim):
            P[:, i] += np.interp(u, s, tr.positions[:, i])
            V[:, i] += np.interp(u, s, tr.velocities[:, i])
    P /= demos.n_demos
    V /= demos.n_demos
    duration = float(np.mean([tr.times[-1] - tr.times[0] for tr in demos]))
    traj = Trajectory(times=u * duration, positions=P, velocities=V, label="average")
    return Demonstrations([traj], goal=demos.goal, goal_tolerance=np.inf)


def _arc_length_pick(X: np.ndarray, n: int) -> np.ndarray:
    """Indices of ``n`` points of a polyline, evenly spaced in arc length."""
    if X.shape[0] <= n:
        return np.arange(X.shape[0])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(X, axis=0), axis=1))])
    want = np.linspace(0.0, s[-1], n)
    idx = np.unique(np.clip(np.searchsorted(s, want), 0, X.shape[0] - 1))
    return idx


# --------------------------------------------------------------------------------------------------
# sparse selection (Kronander et al. 2015)
# --------------------------------------------------------------------------------------------------
def _errors(kind, mean, Y, F, V, has_kappa, kmin, kmax):
    """Angle error (rad) and relative speed error of the model at candidate points."""
    G = _modulated(kind, mean, F, has_kappa, kmin, kmax)
    ng = np.linalg.norm(G, axis=1)
    nv = np.linalg.norm(V, axis=1)
    cos = np.einsum("ij,ij->i", G, V) / np.maximum(ng * nv, 1e-300)
    ang = np.arccos(np.clip(cos, -1.0, 1.0))
    if not has_kappa:
        return ang, np.zeros_like(ang)
    n_rot = KINDS[kind][1]
    k_hat = np.maximum(mean[:, n_rot], kmin)
    if kmax is not None:
        k_hat = np.minimum(k_hat, kmax)
    k_t = Y[:, n_rot]
    return ang, np.abs(k_hat - k_t) / (1.0 + k_t)


def _sparse_select(
    C,
    Y,
    F,
    V,
    hyper,
    kind,
    has_kappa,
    kmin,
    kmax,
    cap,
    angle_threshold,
    speed_threshold,
    n_passes,
    min_gain=0.1,
    init=None,
    max_restarts=8,
    chunk=32,
):
    """Error-driven selection (Kronander et al. 2015) under a cap. Returns (X, Y, info).

    Candidates are visited in order; the first one (from the current position) whose angle error or
    relative speed error exceeds its threshold is added and the visit goes on after it — provided the
    addition would remove at least the fraction ``min_gain`` of its residual, i.e. the posterior
    variance there satisfies ``var/(var + σ_n²) ≥ min_gain`` (points the GP already "knows", where
    the residual is demonstration spread rather than missing data, are not added). Up to ``n_passes``
    passes are made.

    The cap: when it is reached during the first pass, after a fraction ``f`` of the candidates, the
    thresholds are multiplied by ``max(1.5, 1.1/f)`` (the number of points needed along a curve scales
    about like the inverse of the threshold) and the selection restarts, so that the points cover
    all the data. Once a first pass has gone through, the remaining budget is filled by further
    passes with the thresholds lowered step by step (÷1.5) back towards the requested ones.
    """
    m = Y.shape[1]
    P = C.shape[0]
    sn2 = hyper.noise_variance
    n_init = 0 if init is None else init[0].shape[0]

    def one_pass(sgp, a_thr, s_thr, rejected):
        """Returns (n_added, index where the cap stopped the pass or None, n_skipped)."""
        added = 0
        i = 0
        while i < P:
            hi = min(P, i + chunk)
            ea, es = _errors(kind, sgp.mean[i:hi], Y[i:hi], F[i:hi], V[i:hi], has_kappa, kmin, kmax)
            gain = sgp.var[i:hi] / (sgp.var[i:hi] + sn2)
            bad = ((ea > a_thr) | (es > s_thr)) & (gain >= min_gain) & ~rejected[i:hi]
            if not bad.any():
                i = hi
                continue
            j = i + int(np.argmax(bad))
            if sgp.full:
                ea, es = _errors(kind, sgp.mean[j:], Y[j:], F[j:], V[j:], has_kappa, kmin, kmax)
                gain = sgp.var[j:] / (sgp.var[j:] + sn2)
                skipped = int(
                    np.count_nonzero(
                        ((ea > a_thr) | (es > s_thr)) & (gain >= min_gain) & ~rejected[j:]
                    )
                )
                return added, j, skipped
            if sgp.add(j, Y[j]):
                added += 1
            else:
                rejected[j] = True
            i = j + 1
        return added, None, 0

    scale = 1.0
    for attempt in range(max_restarts + 1):
        sgp = SequentialGP(C, hyper, cap, m)
        if init is not None:
            sgp.start_with(*init)
        rejected = np.zeros(P, dtype=bool)
        added, stopped_at, n_skipped = one_pass(
            sgp, angle_threshold * scale, speed_threshold * scale, rejected
        )
        if stopped_at is None or attempt == max_restarts:
            break
        scale *= max(1.5, 1.1 * P / max(stopped_at, 1))
    passes = 1
    final_scale = scale
    # more passes at this scale, then refinement passes at lower thresholds while there is room
    schedule = [scale] * (n_passes - 1)
    s_ = scale
    while s_ > 1.0:
        s_ = max(1.0, s_ / 1.5)
        schedule.append(s_)
    for s_ in schedule:
        if sgp.full:
            break
        added, stopped_at, skipped = one_pass(
            sgp, angle_threshold * s_, speed_threshold * s_, rejected
        )
        passes += 1
        final_scale = s_
        n_skipped = skipped
    a_thr = angle_threshold * final_scale
    s_thr = speed_threshold * final_scale
    ea, es = _errors(kind, sgp.mean, Y, F, V, has_kappa, kmin, kmax)
    X_sel, Y_sel = sgp.active()
    info = {
        "coverage_threshold_scale": float(scale),
        "threshold_scale": float(final_scale),
        "angle_threshold": float(a_thr),
        "speed_threshold": float(s_thr),
        "n_passes": passes,
        "n_restarts": attempt,
        "n_added": int(sgp.n - n_init),
        "n_skipped_cap": int(n_skipped),
        "candidate_angle_error_median": float(np.median(ea)) if ea.size else 0.0,
        "candidate_fraction_within_threshold": float(np.mean((ea <= a_thr) & (es <= s_thr)))
        if ea.size
        else 1.0,
    }
    return X_sel, Y_sel, info


def _rotation_angle(kind: str, xi: np.ndarray) -> np.ndarray:
    """Rotation angle of GP outputs row-wise: |φ|, ‖ω‖ or |γ|‖v‖."""
    if kind == "angle":
        return np.abs(xi[:, 0])
    if kind == "axis_angle":
        return np.linalg.norm(xi[:, :3], axis=1)
    return np.abs(xi[:, 3]) * np.linalg.norm(xi[:, :3], axis=1)


def _overshoot_guard(gp, hyper, kind, demos, max_overshoot, n_raises=8):
    """Raise the noise variance until the GP mean's rotation angle in the box 1.5× the data stays
    below ``max_overshoot`` × the largest target angle (+0.05 rad). Returns (gp, hyper, info).

    A GP with little noise that interpolates steep or conflicting neighbours can extrapolate to
    angles far beyond its targets just outside them (large alternating weights); a larger noise
    variance damps the weights.
    """
    lo, hi = demos.bounding_box()
    c, h = 0.5 * (lo + hi), 0.75 * (hi - lo)
    n = 4000 if demos.dim == 2 else 8000
    G = c + h * np.random.default_rng(12345).uniform(-1.0, 1.0, size=(n, demos.dim))
    G = np.vstack([G, gp.inputs])
    limit = max_overshoot * float(np.max(_rotation_angle(kind, gp.outputs))) + 0.05
    peak0 = peak = float(np.max(_rotation_angle(kind, gp.predict_batch(G))))
    raises = 0
    while peak > limit and raises < n_raises:
        raises += 1
        hyper = Hyperparameters(
            hyper.length_scales, hyper.signal_variance, 4.0 * hyper.noise_variance
        )
        gp = GaussianProcess(
            gp.inputs, gp.outputs, hyper.length_scales, hyper.signal_variance, hyper.noise_variance
        )
        peak = float(np.max(_rotation_angle(kind, gp.predict_batch(G))))
    info = {
        "limit_rad": limit,
        "peak_rad_before": peak0,
        "peak_rad_after": peak,
        "noise_raises": raises,
    }
    return gp, hyper, info


# --------------------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------------------
@dataclass
class LMDSResult:
    """Training diagnostics of :class:`LMDS` (``learner.result_``)."""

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


# --------------------------------------------------------------------------------------------------
# the learner
# --------------------------------------------------------------------------------------------------
class LMDS:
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
        the same way.
    n_check, check_horizon, max_repairs : int, float, int, default 200, 4.0, 2
        See ``check_convergence``.
    trim_rest : bool or dict, default True
        Data preparation (:func:`dsmotion.learners._prepare.prepare`): ``True`` trims the rests at
        both ends (:data:`~dsmotion.learners.seds.LEARNER_TRIM`, as SEDS), ``False`` keeps the data
        as given, a dict passes options to :func:`dsmotion.data.preprocess.trim_rest`.  A base
        fitted by name gets the prepared demonstrations (with ``trim_rest=False``).
    speed_limit_factor : float or None, default 1.25
        The returned model is :class:`~dsmotion.SpeedLimitedDS` over the LMDS model at this factor
        times the demonstrations' peak speed (None: the bare :class:`~dsmotion.LMDSModel`).  A base
        fitted by name is not limited itself.

    The modulation is fitted in the normalised coordinates of
    :class:`~dsmotion.learners.seds._Frame` (goal at the origin, lengths over the data's extent, on a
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
        n_check: int = 200,
        check_horizon: float = 4.0,
        max_repairs: int = 2,
        trim_rest: bool | dict = True,
        speed_limit_factor: float | None = 1.25,
    ) -> None:
        _check_limit_options(trim_rest, speed_limit_factor)
        self.trim_rest = trim_rest
        self.speed_limit_factor = speed_limit_factor
        if isinstance(base, str):
            from dsmotion.learners import method_info

            method_info(base)  # unknown names fail here, with the list of known ones
        elif not (isinstance(base, DynamicalSystem) or callable(getattr(base, "fit", None))):
            raise InvalidParameterError(
                f"invalid parameter `base`: expected a method name, a fitted dsmotion.DynamicalSystem or a learner, "
                f"got {type(base).__name__}"
            )
        if base_options is not None and not isinstance(base_options, dict):
            raise InvalidParameterError(
                f"invalid parameter `base_options`: expected a dict, got {type(base_options).__name__}"
            )
        if base_options and not isinstance(base, str):
            raise InvalidParameterError(
                "invalid parameter `base_options`: only allowed when `base` is a method name"
            )
        if kind is not None and kind not in KINDS:
            raise InvalidParameterError(
                f"invalid parameter `kind`: {kind!r} (must be one of {', '.join(map(repr, KINDS))})"
            )
        if not isinstance(learn_speed, (bool, np.bool_)):
            raise InvalidParameterError(
                f"invalid parameter `learn_speed`: {learn_speed!r} (must be a bool)"
            )
        if not isinstance(optimize, (bool, np.bool_)):
            raise InvalidParameterError(
                f"invalid parameter `optimize`: {optimize!r} (must be a bool)"
            )
        if not isinstance(check_convergence, (bool, np.bool_)):
            raise InvalidParameterError(
                f"invalid parameter `check_convergence`: {check_convergence!r} (must be a bool)"
            )
        self.check_convergence = bool(check_convergence)
        self.n_check = _count(n_check, "n_check", 1)
        self.check_horizon = _positive(check_horizon, "check_horizon")
        self.max_repairs = _count(max_repairs, "max_repairs", 0)
        self.base = base
        self.base_options = dict(base_options or {})
        self.kind = kind
        self.learn_speed = bool(learn_speed)
        self.selection = _check_selection(selection)
        self.order = _check_order(order)
        self.max_points = _count(max_points, "max_points", 1)
        self.angle_threshold = _positive(angle_threshold, "angle_threshold")
        self.speed_threshold = _positive(speed_threshold, "speed_threshold")
        self.min_gain = _check_gain(min_gain)
        self.n_passes = _count(n_passes, "n_passes", 1)
        self.n_average = _count(n_average, "n_average", 1)
        self.max_candidates = _count(max_candidates, "max_candidates", 2)
        if length_scale is not None:
            try:
                ls = (
                    None
                    if isinstance(length_scale, (str, bytes))
                    else np.asarray(length_scale, dtype=np.float64)
                )
            except (TypeError, ValueError):
                ls = None
            if (
                ls is None
                or ls.ndim > 1
                or not np.all(np.isfinite(ls))
                or np.any(ls <= 0)
                or ls.size == 0
            ):
                raise InvalidParameterError(
                    f"invalid parameter `length_scale`: {length_scale!r} (must be a positive float or a (d,) array of them)"
                )
            self.length_scale = ls
        else:
            self.length_scale = None
        self.signal_variance = _positive(signal_variance, "signal_variance", allow_none=True)
        self.noise_variance = _positive(noise_variance, "noise_variance", allow_none=True)
        self.optimize = bool(optimize)
        self.min_length_scale = _positive(min_length_scale, "min_length_scale")
        self.max_length_scale = _positive(max_length_scale, "max_length_scale")
        if self.max_length_scale < self.min_length_scale:
            raise InvalidParameterError(
                f"invalid parameter `max_length_scale`: {max_length_scale!r} is below `min_length_scale` {min_length_scale!r}"
            )
        self.max_noise_ratio = _positive(max_noise_ratio, "max_noise_ratio")
        if self.max_noise_ratio <= 1e-4:
            raise InvalidParameterError(
                f"invalid parameter `max_noise_ratio`: {max_noise_ratio!r} (must be > 1e-4)"
            )
        self.hp_points = _count(hp_points, "hp_points", 2)
        self.goal_radius = _positive(goal_radius, "goal_radius", allow_none=True, allow_zero=True)
        self.blend_width = _positive(blend_width, "blend_width", allow_none=True, allow_zero=True)
        self.goal_fraction = _positive(goal_fraction, "goal_fraction", allow_zero=True)
        self.blend_fraction = _positive(blend_fraction, "blend_fraction", allow_zero=True)
        self.kappa_min, self.kappa_max = _check_kappa_bounds(kappa_min, kappa_max)
        self.min_speed = _positive(min_speed, "min_speed", allow_zero=True)
        if self.min_speed >= 1.0:
            raise InvalidParameterError(
                f"invalid parameter `min_speed`: {min_speed!r} (must be in [0, 1))"
            )
        self.max_overshoot = _positive(max_overshoot, "max_overshoot", allow_none=True)
        if self.max_overshoot is not None and self.max_overshoot < 1.0:
            raise InvalidParameterError(
                f"invalid parameter `max_overshoot`: {max_overshoot!r} (must be >= 1 or None)"
            )

    # ---------------------------------------------------------------------------------------------
    def _fit_base(self, demos: Demonstrations) -> tuple[DynamicalSystem, str, float]:
        t0 = time.perf_counter()
        if isinstance(self.base, DynamicalSystem):
            model, name = self.base, type(self.base).__name__
        elif isinstance(self.base, str):
            learner = self._base_learner()
            model, name = self._fit_base_learner(learner, demos), self.base
            self.base_learner_ = learner
        else:
            model, name = self._fit_base_learner(self.base, demos), type(self.base).__name__
            self.base_learner_ = self.base
        model = _unwrap(model)
        elapsed = time.perf_counter() - t0 if not isinstance(self.base, DynamicalSystem) else 0.0
        if not isinstance(model, DynamicalSystem):
            raise InvalidParameterError(
                f"invalid parameter `base`: the base learner returned a {type(model).__name__}, not a dsmotion.DynamicalSystem"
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
                    f"invalid parameter `base`: its goal {np.asarray(bgoal).tolist()} is {gap:.6g} from the "
                    f"demonstrations' goal {demos.goal.tolist()}"
                )
        return model, name, elapsed

    def _base_learner(self, **extra: Any) -> Any:
        """The base learner named by ``base``: on the demonstrations LMDS has prepared already
        (``trim_rest=False``) and without a speed limit of its own (LMDS limits the final model),
        where the learner takes those options; ``base_options`` and ``extra`` override."""
        import inspect

        from dsmotion.learners import make_learner, method_info

        try:
            params = inspect.signature(method_info(self.base).load()).parameters
        except (TypeError, ValueError, ImportError, AttributeError):
            params = {}
        own = {k: v for k, v in (("trim_rest", False), ("speed_limit_factor", None)) if k in params}
        learner = make_learner(self.base, **{**own, **self.base_options, **extra})
        learner._skip_acceptance = True  # LMDS checks the final model, not its base
        return learner

    @staticmethod
    def _fit_base_learner(learner: Any, demos: Demonstrations) -> Any:
        """``learner.fit(demos)``; a base's own acceptance warning is not the final model's."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FitWarning)
            return learner.fit(demos)

    def _kind_for(self, dim: int) -> str:
        kind = self.kind or _DEFAULT_KIND[dim]
        if KINDS[kind][0] != dim:
            raise InvalidParameterError(
                f"invalid parameter `kind`: {kind!r} needs {KINDS[kind][0]}-D data, got {dim}-D"
            )
        return kind

    def _hyperparameters(
        self, X: np.ndarray, Y: np.ndarray, diag: float, scale: float = 1.0
    ) -> tuple[Hyperparameters, dict]:
        """Kernel hyperparameters for inputs ``X`` in units where the data's extent is ``1/scale``
        of the data's (a given ``length_scale`` is divided by ``scale``)."""
        d = X.shape[1]
        s2 = max(float(np.mean(Y * Y)), 1e-12)
        if self.length_scale is not None:
            ls = (
                np.broadcast_to(self.length_scale, (d,))
                if self.length_scale.size in (1, d)
                else None
            )
            if ls is None:
                raise InvalidParameterError(
                    f"invalid parameter `length_scale`: {self.length_scale.size} values for {d}-D data"
                )
            ls = np.array(ls, dtype=np.float64) / scale
        else:
            ls = np.full(d, math.sqrt(self.min_length_scale * self.max_length_scale) * diag)
        sf2 = self.signal_variance if self.signal_variance is not None else s2
        sn2 = (
            self.noise_variance
            if self.noise_variance is not None
            else 0.5 * self.max_noise_ratio * sf2
        )
        init = Hyperparameters(ls, float(sf2), float(sn2))
        free = np.array(
            [self.length_scale is None] * d
            + [self.signal_variance is None, self.noise_variance is None]
        )
        if not self.optimize:
            free[:] = False
        bounds = [
            (math.log(self.min_length_scale * diag), math.log(self.max_length_scale * diag))
        ] * d
        bounds += [(math.log(1e-3 * s2), math.log(1e1 * s2)), (math.log(1e-6 * s2), math.log(s2))]
        ratio = (math.log(1e-4), math.log(self.max_noise_ratio))
        return fit_hyperparameters(X, Y, init, bounds, free, noise_ratio_bounds=ratio)

    # ---------------------------------------------------------------------------------------------
    def fit(self, demonstrations: Demonstrations) -> LMDSModel:
        """Fit the base (if needed), then the modulation GP.

        Parameters
        ----------
        demonstrations : Demonstrations
            2-D or 3-D, with a common goal.

        Returns
        -------
        dsmotion.LMDSModel
        """
        raw = _check_demos(demonstrations)
        demos = _prepared(raw, self.trim_rest)
        frame = _Frame(demos)
        nd = frame.demos(demos)
        self._v_max = _speed_limit(raw, self.speed_limit_factor)
        starts_n, self._demo_dt = _demo_check(frame, raw)
        self._demo_starts = starts_n * frame.scale + frame.goal
        kind = self._kind_for(demos.dim)
        base_model, base_name, base_time = self._fit_base(demos)
        with _single_threaded_blas():
            model = self._fit_modulation(frame, nd, kind, base_model, base_name, base_time)
            check = {"rounds": 0}
            if self.check_convergence:
                model, check = self._check_and_repair(frame, demos, nd, kind, model, base_name)
            self.result_.convergence_check = check
        self.demonstrations_ = demos
        final = _speed_limited(model, self._v_max)
        self.model_ = final
        _finish_fit(self, final, raw)
        return final

    def _check_and_repair(self, frame, demos, nd, kind, model, base_name):
        """The ``check_convergence`` loop (class docstring), on the model as returned (under its
        speed limit).  Besides the box starts, every demonstration is reproduced from its own start
        for 2 × its motion duration (tolerance 1 % of the extent: the acceptance criterion); a failed reproduction is repaired like a failed box
        start."""
        from dsmotion.learners._convergence import box_starts, reach_goal

        diag = float(demos.bounding_box_diagonal())
        tol = 0.01 * diag
        t_long = float(np.max(demos.durations()))
        dt = 5.0 * t_long / 1000.0  # twice the metric's step: RK4 still follows these smooth flows
        n_steps = max(1, int(round(self.check_horizon * t_long / dt)))
        starts = box_starts(
            demos, self.n_check, np.random.default_rng(np.random.SeedSequence([0, 13]))
        )
        demo_starts, dt_d = self._demo_starts, self._demo_dt
        demo_tol = 0.01 * data_scale(demos)
        goal = np.asarray(model.goal, dtype=np.float64)
        learner = getattr(self, "base_learner_", None)
        can_repair = isinstance(self.base, str) and hasattr(learner, "extra_rate_points")
        extra = (
            []
            if not can_repair or learner.extra_rate_points is None
            else [learner.extra_rate_points]
        )
        rounds, base_time = 0, self.result_.base_fit_time_s
        t_check = time.perf_counter()
        while True:
            limited = _speed_limited(model, self._v_max)
            reached, samples = reach_goal(limited, starts, goal, tol, dt, n_steps, n_samples=8)
            d_reached, d_samples = _demo_reach(limited, demo_starts, dt_d, goal, demo_tol)
            frac = float(np.mean(reached)) if reached.size else 1.0
            if (reached.all() and d_reached.all()) or rounds >= self.max_repairs or not can_repair:
                break
            rounds += 1
            pts = np.vstack([samples.reshape(-1, demos.dim), d_samples.reshape(-1, demos.dim)])
            extra.append(pts[np.linalg.norm(pts - goal, axis=1) > tol])
            t0 = time.perf_counter()
            learner = self._base_learner(extra_rate_points=np.vstack(extra))
            base_model = _unwrap(self._fit_base_learner(learner, demos))
            self.base_learner_ = learner
            base_time += time.perf_counter() - t0
            model = self._fit_modulation(frame, nd, kind, base_model, base_name, base_time)
        return model, {
            "rounds": rounds,
            "reached": frac,
            "n_starts": int(starts.shape[0]),
            "demo_starts_reached": float(np.mean(d_reached)),
            "repaired": bool(can_repair),
            "time_s": time.perf_counter() - t_check,
        }

    def _fit_modulation(self, frame, nd, kind, base_model, base_name, base_time) -> LMDSModel:
        """The modulation GP, fitted in the normalised coordinates of ``frame`` (``nd`` the prepared
        demonstrations there), returned as the LMDS model in data units: GP inputs s x' + x*,
        length scales s ℓ', goal ball radii s r' (the targets are angles and speed ratios)."""
        t0 = time.perf_counter()
        s = frame.scale
        demos = nd
        nbase = _FrameBase(base_model, frame)
        diag = float(demos.bounding_box_diagonal())
        if not diag > 0:
            raise DemonstrationError("demonstrations: the data do not move (zero bounding box)")
        r0 = self.goal_radius / s if self.goal_radius is not None else self.goal_fraction * diag
        w = self.blend_width / s if self.blend_width is not None else self.blend_fraction * diag
        data = modulation_data(
            nbase,
            demos,
            kind,
            self.learn_speed,
            drop_radius=r0 + w,
            kappa_min=self.kappa_min,
            kappa_max=self.kappa_max,
            min_speed=self.min_speed,
        )
        if data.n_points == 0:
            raise DemonstrationError(
                f"demonstrations: no usable point farther than goal_radius + blend_width = {r0 + w:.6g} from the goal"
            )
        has_kappa = self.learn_speed

        if self.selection == "average":
            avg = _average_trajectory(demos)
            adata = modulation_data(
                nbase,
                avg,
                kind,
                self.learn_speed,
                drop_radius=r0 + w,
                kappa_min=self.kappa_min,
                kappa_max=self.kappa_max,
                min_speed=self.min_speed,
            )
            if adata.n_points == 0:
                raise DemonstrationError(
                    "demonstrations: the average trajectory has no usable point outside the goal ball"
                )
            Xa, Ya, _, _ = adata.stacked()
            pick = _arc_length_pick(Xa, min(self.n_average, self.max_points))
            X_sel, Y_sel = Xa[pick], Ya[pick]
        # hyperparameters from all demonstrations (thinned), so that they see the demonstrations' spread
        X, Y, F, V = data.stacked()
        lengths = [p.shape[0] for p in data.positions]
        cidx = _thin(X.shape[0], lengths, self.max_candidates)
        if self.order == "time":  # interleave the demonstrations by phase
            ph = np.concatenate(data.phases)[cidx]
            cidx = cidx[np.argsort(ph, kind="stable")]
        C, CY, CF, CV = X[cidx], Y[cidx], F[cidx], V[cidx]
        n_cand = C.shape[0] if self.selection != "average" else Xa.shape[0]
        hidx = _thin(C.shape[0], [C.shape[0]], self.hp_points)
        hp_X, hp_Y = C[hidx], CY[hidx]
        hyper, hp_info = self._hyperparameters(hp_X, hp_Y, diag, s)

        sel_info: dict = {}
        if self.selection == "sparse":
            X_sel, Y_sel, sel_info = _sparse_select(
                C,
                CY,
                CF,
                CV,
                hyper,
                kind,
                has_kappa,
                self.kappa_min,
                self.kappa_max,
                self.max_points,
                self.angle_threshold,
                self.speed_threshold,
                self.n_passes,
                self.min_gain,
            )
        elif self.selection == "all":
            sidx = _thin(n_cand, [n_cand], self.max_points)
            X_sel, Y_sel = C[sidx], CY[sidx]
        if (
            X_sel.shape[0] == 0
        ):  # the base already matches everywhere: keep one point (its target is tiny)
            X_sel, Y_sel = hp_X[:1], hp_Y[:1]
        gp = GaussianProcess(
            X_sel, Y_sel, hyper.length_scales, hyper.signal_variance, hyper.noise_variance
        )
        guard: dict = {}
        if self.max_overshoot is not None:
            gp, hyper, guard = _overshoot_guard(gp, hyper, kind, demos, self.max_overshoot)
            hp_info = {**hp_info, "overshoot_guard": guard}
        ls = hyper.length_scales * s
        if self.length_scale is not None:  # given values are kept exactly (no ·/s·s rounding)
            ls = np.array(np.broadcast_to(self.length_scale, ls.shape), dtype=np.float64)
        hyper = Hyperparameters(ls, hyper.signal_variance, hyper.noise_variance)
        gp = GaussianProcess(
            X_sel * s + frame.goal,
            Y_sel,
            hyper.length_scales,
            hyper.signal_variance,
            hyper.noise_variance,
        )
        r0 = self.goal_radius if self.goal_radius is not None else r0 * s
        w = self.blend_width if self.blend_width is not None else w * s
        goal = frame.goal if base_model.goal is None else base_model.goal
        model = LMDSModel(
            base_model,
            gp,
            kind,
            goal=goal,
            goal_radius=r0,
            blend_width=w,
            kappa_min=self.kappa_min,
            kappa_max=self.kappa_max,
        )
        fit_time = time.perf_counter() - t0

        self.lmds_model_ = model
        self.base_model_ = base_model
        self.hyperparameters_ = hyper
        self.result_ = LMDSResult(
            kind=kind,
            base=base_name,
            selection=self.selection,
            learn_speed=self.learn_speed,
            n_demos=demos.n_demos,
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
        return model

    # ---------------------------------------------------------------------------------------------
    def update(
        self,
        new_demonstrations: Demonstrations,
        *,
        selection: str = "sparse",
        max_points: int | None = None,
    ) -> LMDSModel:
        """Add demonstrations to the fitted model (Kronander et al. 2015): new GP points are chosen
        from ``new_demonstrations`` only; the base and the hyperparameters are kept. ``max_points``
        caps the total (default: the larger of the learner's ``max_points`` and the current size).

        The new demonstrations are prepared like those of :meth:`fit` (``trim_rest``).  Returns
        the new model under the fit's speed limit (also stored as ``model_``; the bare
        :class:`~dsmotion.LMDSModel` is ``lmds_model_``); the previous model object is unchanged.
        See :func:`update`.
        """
        if not hasattr(self, "model_"):
            raise NotFittedError("LMDS.update: call fit before update")
        new = _prepared(_check_demos(new_demonstrations, "new_demonstrations"), self.trim_rest)
        with _single_threaded_blas():
            model, info = _update(
                self.lmds_model_,
                new,
                selection=selection,
                order=self.order,
                max_points=(
                    max(self.max_points, self.lmds_model_.gp.n_points)
                    if max_points is None
                    else max_points
                ),
                angle_threshold=self.angle_threshold,
                speed_threshold=self.speed_threshold,
                min_gain=self.min_gain,
                n_passes=self.n_passes,
                n_average=self.n_average,
                max_candidates=self.max_candidates,
                min_speed=self.min_speed,
            )
        self.lmds_model_ = model
        self.model_ = _speed_limited(model, self._v_max)
        self.demonstrations_ = (
            self.demonstrations_.with_trajectories(
                list(self.demonstrations_.trajectories) + list(new.trajectories),
                goal=self.demonstrations_.goal,
            )
            if _same_goal(self.demonstrations_, new)
            else self.demonstrations_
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
            "kappa_min": self.kappa_min,
            "kappa_max": self.kappa_max,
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
        except (AttributeError, RuntimeError, ValueError):  # a base learner without a usable record
            return None
        return dict(meta) if isinstance(meta, dict) else None


def _same_goal(a: Demonstrations, b: Demonstrations) -> bool:
    return bool(np.linalg.norm(a.goal - b.goal) <= max(a.goal_tolerance, b.goal_tolerance))


# --------------------------------------------------------------------------------------------------
# incremental update
# --------------------------------------------------------------------------------------------------
def _update(
    model,
    new_demonstrations,
    *,
    selection="sparse",
    order="time",
    max_points=None,
    angle_threshold=0.15,
    speed_threshold=0.3,
    min_gain=0.1,
    n_passes=2,
    n_average=100,
    max_candidates=1500,
    min_speed=0.0,
):
    if not isinstance(model, LMDSModel):
        raise InvalidParameterError(
            f"invalid parameter `model`: expected a dsmotion.LMDSModel, got {type(model).__name__}"
        )
    new = _check_demos(new_demonstrations, "new_demonstrations")
    selection = _check_selection(selection)
    order = _check_order(order)
    angle_threshold = _positive(angle_threshold, "angle_threshold")
    speed_threshold = _positive(speed_threshold, "speed_threshold")
    min_gain = _check_gain(min_gain)
    n_passes = _count(n_passes, "n_passes", 1)
    n_average = _count(n_average, "n_average", 1)
    max_candidates = _count(max_candidates, "max_candidates", 2)
    if new.dim != model.dim:
        raise DemonstrationError(f"new_demonstrations: {new.dim}-D data for a {model.dim}-D model")
    p = model.params
    goal = np.asarray(model.goal, dtype=np.float64)
    tol = max(new.goal_tolerance, 1e-9 * max(1.0, float(np.abs(goal).max())))
    gap = float(np.linalg.norm(new.goal - goal))
    if gap > tol:
        raise DemonstrationError(
            f"new_demonstrations: their goal {new.goal.tolist()} is {gap:.6g} from the model's goal {goal.tolist()}"
        )
    kind = str(p["kind"])
    n_rot = KINDS[kind][1]
    gp = model.gp
    has_kappa = gp.output_dim == n_rot + 1
    r0 = float(p.get("goal_radius", 0.0))
    w = float(p.get("blend_width", 0.0))
    kmin = float(p.get("kappa_min", -0.9))
    kmax = p.get("kappa_max")
    kmax = None if kmax is None else float(kmax)
    N0 = gp.n_points
    cap = max(N0, DEFAULT_MAX_POINTS) if max_points is None else _count(max_points, "max_points", 1)
    if cap < N0:
        raise InvalidParameterError(
            f"invalid parameter `max_points`: {cap} is below the model's {N0} GP points"
        )
    hyper = Hyperparameters(
        np.asarray(gp.length_scales, dtype=np.float64),
        float(gp.signal_variance),
        float(gp.noise_variance),
    )
    X0 = np.asarray(gp.inputs, dtype=np.float64)
    Y0 = np.asarray(gp.outputs, dtype=np.float64)
    t0 = time.perf_counter()
    reference = (lambda X: gp.predict_batch(X)[:, 0]) if kind == "angle" else None
    src = _average_trajectory(new) if selection == "average" else new
    data = modulation_data(
        model.base,
        src,
        kind,
        has_kappa,
        drop_radius=r0 + w,
        kappa_min=kmin,
        kappa_max=kmax,
        reference=reference,
        min_speed=min_speed,
    )
    room = cap - N0
    info: dict = {
        "selection": selection,
        "n_new_demos": new.n_demos,
        "n_modulation_points": data.n_points,
    }
    if data.n_points == 0:
        X_new, Y_new = np.empty((0, model.dim)), np.empty((0, Y0.shape[1]))
    else:
        X, Y, F, V = data.stacked()
        if selection == "average":
            pick = _arc_length_pick(X, min(n_average, room))[: max(room, 0)]
            X_new, Y_new = X[pick], Y[pick]
            info["n_skipped_cap"] = max(0, min(n_average, X.shape[0]) - room)
        else:
            lengths = [q.shape[0] for q in data.positions]
            cidx = _thin(X.shape[0], lengths, max_candidates)
            if order == "time":
                cidx = cidx[np.argsort(np.concatenate(data.phases)[cidx], kind="stable")]
            C, CY, CF, CV = X[cidx], Y[cidx], F[cidx], V[cidx]
            if selection == "all":
                sidx = _thin(C.shape[0], [C.shape[0]], max(room, 1))[: max(room, 0)]
                X_new, Y_new = C[sidx], CY[sidx]
                info["n_skipped_cap"] = max(0, C.shape[0] - room)
            elif room <= 0:  # no room: count what the rule would add, add nothing
                X_new, Y_new = np.empty((0, model.dim)), np.empty((0, Y0.shape[1]))
                mean = gp.predict_batch(C)
                ea, es = _errors(kind, mean, CY, CF, CV, has_kappa, kmin, kmax)
                var = np.asarray(gp.variance_batch(C), dtype=np.float64)
                gain = var / (var + hyper.noise_variance)
                info["n_skipped_cap"] = int(
                    np.count_nonzero(
                        ((ea > angle_threshold) | (es > speed_threshold)) & (gain >= min_gain)
                    )
                )
            else:
                Xs, Ys, sel = _sparse_select(
                    C,
                    CY,
                    CF,
                    CV,
                    hyper,
                    kind,
                    has_kappa,
                    kmin,
                    kmax,
                    cap,
                    angle_threshold,
                    speed_threshold,
                    n_passes,
                    min_gain,
                    init=(X0, Y0),
                )
                X_new, Y_new = Xs[N0:], Ys[N0:]
                info.update(sel)
    if info.get("n_skipped_cap", 0) > 0:
        warnings.warn(
            f"LMDS update: the GP point cap max_points={cap} was reached; {info['n_skipped_cap']} candidate "
            f"points were not added",
            RuntimeWarning,
            stacklevel=3,
        )
    X1 = np.concatenate([X0, X_new]) if X_new.shape[0] else X0
    Y1 = np.concatenate([Y0, Y_new]) if X_new.shape[0] else Y0
    new_gp = GaussianProcess(
        X1, Y1, hyper.length_scales, hyper.signal_variance, hyper.noise_variance
    )
    new_model = LMDSModel(
        model.base,
        new_gp,
        kind,
        goal=goal,
        goal_radius=r0,
        blend_width=w,
        kappa_min=kmin,
        kappa_max=kmax,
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
    min_gain: float = 0.1,
    n_passes: int = 2,
    n_average: int = 100,
    max_candidates: int = 1500,
    min_speed: float = 0.0,
) -> LMDSModel:
    """Incremental LMDS learning (Kronander, Khansari & Billard 2015): add demonstrations to a model.

    The modulation data of ``new_demonstrations`` is computed against the model's base (which is not
    retrained); points are selected from it with ``selection`` (``"sparse"``: the error-driven rule
    against the *current* model, so only what it does not already reproduce is added) and appended to
    the GP, whose hyperparameters, goal ball and κ clips are kept. The GP mean is a sum of kernels
    centred on its points, so the new model differs from the old one only where the new points'
    kernels (and their posterior correlations) reach.

    Parameters
    ----------
    model : dsmotion.LMDSModel or dsmotion.SpeedLimitedDS over one
    new_demonstrations : Demonstrations
        Same dimension and goal as the model.
    selection : {"sparse", "average", "all"}
    max_points : int, optional
        Cap on the total number of GP points (default: the larger of 200 and the current number).
        Candidates beyond it are skipped with a ``RuntimeWarning``.
    order, angle_threshold, speed_threshold, min_gain, n_passes, n_average, max_candidates, min_speed
        As for :class:`LMDS`.

    Returns
    -------
    dsmotion.LMDSModel or dsmotion.SpeedLimitedDS
        A new model; ``model`` is unchanged (core models are immutable).  An LMDS model under a
        speed limit (what :meth:`LMDS.fit` returns) gives the new LMDS model under the same limit.
    """
    limit = None
    if isinstance(model, SpeedLimitedDS) and isinstance(model.base, LMDSModel):
        limit, model = model.max_speed, model.base
    with _single_threaded_blas():
        new = _update(
            model,
            new_demonstrations,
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
        )[0]
    return new if limit is None else SpeedLimitedDS(new, limit)
