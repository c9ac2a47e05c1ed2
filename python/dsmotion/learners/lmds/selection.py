"""Which demonstration points become GP training points.

:func:`candidates` thins the modulation data evenly and orders it (by phase, interleaving the
demonstrations, or one demonstration after the other); :func:`select_points` then applies the
selection rule under the point cap, for a fresh fit and for an incremental update alike:

* ``"sparse"``: the error-driven rule of Kronander, Khansari & Billard ("Incremental motion
  learning with locally modulated dynamical systems", *Robotics and Autonomous Systems* 70, 2015):
  a candidate is added where the current model's velocity error exceeds a threshold and the GP is
  not already certain there (:func:`sparse_select`);
* ``"all"``: every candidate, thinned evenly to the room left under the cap.

The thesis's ``"average"`` rule (Ahonen 2018, Sec. 3.3.3) picks points evenly spaced in arc
length on the time-averaged demonstration (:func:`average_trajectory`, :func:`arc_length_pick`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from dsmotion import _progress
from dsmotion.data.demonstrations import Demonstrations, Trajectory
from dsmotion.learners._gp import Hyperparameters, SequentialGP

from .targets import KINDS, ModulationData, clipped_kappa, modulated

__all__ = [
    "Candidates",
    "SelectionOptions",
    "arc_length_pick",
    "average_trajectory",
    "candidates",
    "select_points",
    "sparse_select",
]


@dataclass(frozen=True)
class SelectionOptions:
    """What the sparse rule needs besides the data.

    Attributes
    ----------
    kind : str
        GP outputs (:data:`~dsmotion.learners.lmds.targets.KINDS`).
    has_kappa : bool
        The last output is the speed factor ``κ``.
    kappa_min, kappa_max : float, float or None
        Its clip.
    angle_threshold, speed_threshold : float
        Errors above which a point is added (rad; relative speed).
    n_passes : int
        Passes over the candidates.
    min_gain : float
        Smallest ``var/(var + σ_n²)`` at a point that may be added.
    max_restarts : int
        Restarts at raised thresholds when the cap stops the first pass.
    chunk : int
        Candidates whose errors are evaluated at once after an addition (4× as many after each
        chunk without one).  The errors are row-wise, so the chunks change the cost only: the
        first candidate the rule adds is the same whatever their size.
    """

    kind: str
    has_kappa: bool
    kappa_min: float
    kappa_max: float | None
    angle_threshold: float = 0.15
    speed_threshold: float = 0.3
    n_passes: int = 2
    min_gain: float = 0.1
    max_restarts: int = 8
    chunk: int = 32


@dataclass(frozen=True)
class Candidates:
    """Candidate points ``C`` with their targets ``Y``, base velocities ``F`` and demonstrated
    velocities ``V`` (rows in visiting order)."""

    C: np.ndarray
    Y: np.ndarray
    F: np.ndarray
    V: np.ndarray

    @property
    def n(self) -> int:
        return int(self.C.shape[0])


def thin(n_total: int, lengths: list[int], max_count: int) -> np.ndarray:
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


def candidates(data: ModulationData, max_candidates: int, order: str) -> Candidates:
    """The modulation data thinned evenly to at most ``max_candidates`` points and put in visiting
    order: ``"time"`` interleaves the demonstrations by phase (stable sort), ``"demo"`` keeps one
    demonstration after the other."""
    X, Y, F, V = data.stacked()
    lengths = [p.shape[0] for p in data.positions]
    cidx = thin(X.shape[0], lengths, max_candidates)
    if order == "time":  # interleave the demonstrations by phase
        ph = np.concatenate(data.phases)[cidx]
        cidx = cidx[np.argsort(ph, kind="stable")]
    return Candidates(X[cidx], Y[cidx], F[cidx], V[cidx])


def average_trajectory(demos: Demonstrations) -> Demonstrations:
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


def arc_length_pick(X: np.ndarray, n: int) -> np.ndarray:
    """Indices of ``n`` points of a polyline, evenly spaced in arc length."""
    if X.shape[0] <= n:
        return np.arange(X.shape[0])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(X, axis=0), axis=1))])
    want = np.linspace(0.0, s[-1], n)
    idx = np.unique(np.clip(np.searchsorted(s, want), 0, X.shape[0] - 1))
    return idx


def errors(
    opts: SelectionOptions, mean: np.ndarray, Y: np.ndarray, F: np.ndarray, V: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Angle error (rad) and relative speed error of the model at candidate points."""
    G = modulated(opts.kind, mean, F, opts.has_kappa, opts.kappa_min, opts.kappa_max)
    ng = np.linalg.norm(G, axis=1)
    nv = np.linalg.norm(V, axis=1)
    cos = np.einsum("ij,ij->i", G, V) / np.maximum(ng * nv, 1e-300)
    ang = np.arccos(np.clip(cos, -1.0, 1.0))
    if not opts.has_kappa:
        return ang, np.zeros_like(ang)
    n_rot = KINDS[opts.kind][1]
    k_hat = clipped_kappa(mean[:, n_rot], opts.kappa_min, opts.kappa_max)
    k_t = Y[:, n_rot]
    return ang, np.abs(k_hat - k_t) / (1.0 + k_t)


def _wanted(opts, cand, sgp, sn2, a_thr, s_thr, rejected, lo, hi):
    """Which candidates ``lo:hi`` the rule would add now."""
    ea, es = errors(opts, sgp.mean[lo:hi], cand.Y[lo:hi], cand.F[lo:hi], cand.V[lo:hi])
    gain = sgp.var[lo:hi] / (sgp.var[lo:hi] + sn2)
    return ((ea > a_thr) | (es > s_thr)) & (gain >= opts.min_gain) & ~rejected[lo:hi]


def _one_pass(opts, cand, sgp, a_thr, s_thr, rejected):
    """One visit of the candidates, in chunks (:class:`SelectionOptions`). Returns (n_added, index where the cap stopped the pass or
    None, n_skipped)."""
    sn2 = sgp.h.noise_variance
    P = cand.n
    added = 0
    i = 0
    chunk = opts.chunk
    while i < P:
        hi = min(P, i + chunk)
        bad = _wanted(opts, cand, sgp, sn2, a_thr, s_thr, rejected, i, hi)
        if not bad.any():
            i = hi
            chunk *= 4  # a stretch the model already fits: look further ahead at once
            continue
        chunk = opts.chunk
        j = i + int(np.argmax(bad))
        if sgp.full:
            skipped = int(
                np.count_nonzero(_wanted(opts, cand, sgp, sn2, a_thr, s_thr, rejected, j, P))
            )
            return added, j, skipped
        if sgp.add(j, cand.Y[j]):
            added += 1
        else:
            rejected[j] = True
        i = j + 1
    return added, None, 0


def _covering_pass(opts, cand, hyper, cap, init):
    """The first pass, restarted at raised thresholds while the cap stops it early. Returns
    (sgp, rejected, scale, n_restarts, n_skipped)."""
    m = cand.Y.shape[1]
    scale = 1.0
    for attempt in range(opts.max_restarts + 1):
        sgp = SequentialGP(cand.C, hyper, cap, m)
        if init is not None:
            sgp.start_with(*init)
        rejected = np.zeros(cand.n, dtype=bool)
        _, stopped_at, n_skipped = _one_pass(
            opts, cand, sgp, opts.angle_threshold * scale, opts.speed_threshold * scale, rejected
        )
        if stopped_at is None or attempt == opts.max_restarts:
            break
        scale *= max(1.5, 1.1 * cand.n / max(stopped_at, 1))
    return sgp, rejected, scale, attempt, n_skipped


def sparse_select(
    cand: Candidates,
    hyper: Hyperparameters,
    cap: int,
    opts: SelectionOptions,
    init: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Error-driven selection (Kronander et al. 2015) under a cap. Returns (X, Y, info).

    Candidates are visited in order; the first one (from the current position) whose angle error
    or relative speed error exceeds its threshold is added and the visit goes on after it —
    provided the addition would remove at least the fraction ``min_gain`` of its residual, i.e.
    the posterior variance there satisfies ``var/(var + σ_n²) ≥ min_gain`` (points the GP already
    "knows", where the residual is demonstration spread rather than missing data, are not added).
    Up to ``n_passes`` passes are made.  ``init`` = (X, Y) are training points already in the GP.

    The cap: when it is reached during the first pass, after a fraction ``f`` of the candidates,
    the thresholds are multiplied by ``max(1.5, 1.1/f)`` (the number of points needed along a
    curve scales about like the inverse of the threshold) and the selection restarts, so that the
    points cover all the data. Once a first pass has gone through, the remaining budget is filled
    by further passes with the thresholds lowered step by step (÷1.5) back towards the requested
    ones.
    """
    n_init = 0 if init is None else init[0].shape[0]
    with _progress.task("LMDS: selecting GP points", total=None):
        sgp, rejected, scale, attempt, n_skipped = _covering_pass(opts, cand, hyper, cap, init)
        passes = 1
        final_scale = scale
        # more passes at this scale, then refinement passes at lower thresholds while there is room
        schedule = [scale] * (opts.n_passes - 1)
        s_ = scale
        while s_ > 1.0:
            s_ = max(1.0, s_ / 1.5)
            schedule.append(s_)
        for s_ in schedule:
            if sgp.full:
                break
            _, _, n_skipped = _one_pass(
                opts, cand, sgp, opts.angle_threshold * s_, opts.speed_threshold * s_, rejected
            )
            passes += 1
            final_scale = s_
    a_thr = opts.angle_threshold * final_scale
    s_thr = opts.speed_threshold * final_scale
    ea, es = errors(opts, sgp.mean, cand.Y, cand.F, cand.V)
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


def select_points(
    cand: Candidates,
    selection: str,
    hyper: Hyperparameters,
    cap: int,
    opts: SelectionOptions,
    gp: Any = None,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """The new training points chosen from ``cand`` by ``selection`` (``"sparse"`` or ``"all"``)
    with at most ``cap`` points in total.  ``gp`` is the GP being extended (a
    :class:`dsmotion.GaussianProcess`; None for a fresh fit).  Returns (X_new, Y_new, info); info
    has ``n_skipped_cap`` for an update (candidates the cap kept out)."""
    d, m = cand.C.shape[1], cand.Y.shape[1]
    n0 = 0 if gp is None else int(gp.n_points)
    room = cap - n0
    if selection == "all":
        sidx = thin(cand.n, [cand.n], max(room, 1))[: max(room, 0)]
        info = {} if gp is None else {"n_skipped_cap": max(0, cand.n - room)}
        return cand.C[sidx], cand.Y[sidx], info
    if gp is None:
        return sparse_select(cand, hyper, cap, opts)
    if room <= 0:  # no room: count what the rule would add, add nothing
        mean = gp.predict_batch(cand.C)
        ea, es = errors(opts, mean, cand.Y, cand.F, cand.V)
        var = np.asarray(gp.variance_batch(cand.C), dtype=np.float64)
        gain = var / (var + hyper.noise_variance)
        wanted = ((ea > opts.angle_threshold) | (es > opts.speed_threshold)) & (
            gain >= opts.min_gain
        )
        return np.empty((0, d)), np.empty((0, m)), {"n_skipped_cap": int(np.count_nonzero(wanted))}
    X0 = np.asarray(gp.inputs, dtype=np.float64)
    Y0 = np.asarray(gp.outputs, dtype=np.float64)
    Xs, Ys, info = sparse_select(cand, hyper, cap, opts, init=(X0, Y0))
    return Xs[n0:], Ys[n0:], info
