r"""The mean curve: how it is made from the demonstrations and whether a diffeomorphism of a
straight line can follow it (self-intersection / doubling-back checks)."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree

from dsmotion.data.demonstrations import Demonstrations
from dsmotion.data.preprocess import equal_arc_points, resampled_paths
from dsmotion.errors import DemonstrationError
from dsmotion.learners._prepare import Frame, time_unit

if TYPE_CHECKING:
    from dsmotion.typing import FloatArray

__all__ = [
    "CURVE_RESOLUTION",
    "NOISE_FRACTION",
    "NOISE_WINDOW_FRACTION",
    "CurveWarning",
    "MeanCurve",
    "check_curve",
    "coarsen",
    "curve_problems",
    "data_size",
    "denoised",
    "mean_curve",
    "normalised",
    "normalised_box",
]

#: Resolution of :func:`curve_problems`, as a fraction of the curve's extent.
CURVE_RESOLUTION = 0.02
#: Position noise (a fraction of the extent, estimated per demonstration) above which the mean curve
#: is computed from smoothed positions (LASA: at most 1.2e-5).
NOISE_FRACTION = 3e-4
#: Window of that smoothing, as a fraction of each demonstration's duration.
NOISE_WINDOW_FRACTION = 0.1


class CurveWarning(UserWarning):
    """The mean demonstration cannot be matched well by a diffeomorphism of a straight
    line (it doubles back or self-intersects); the model is still stable."""


def coarsen(curve: FloatArray, spacing: float) -> FloatArray:
    """The points of a polyline that are at least ``spacing`` from the previously kept one (the
    first and the last point always kept): wiggles smaller than ``spacing`` disappear.

    The scan is sequential (each distance is from the last point kept), so it runs over the rows
    as Python floats with :func:`math.dist`, not over NumPy rows (7x faster; the same points kept
    as with ``np.linalg.norm`` on the 30 LASA mean curves and 400 random walks at three spacings).
    """
    P = np.asarray(curve, dtype=np.float64)
    rows = P.tolist()
    keep = [0]
    last = rows[0] if rows else None
    for i in range(1, len(rows) - 1):
        if math.dist(rows[i], last) >= spacing:
            keep.append(i)
            last = rows[i]
    if P.shape[0] > 1:
        if len(keep) > 1 and np.linalg.norm(P[-1] - P[keep[-1]]) < 0.5 * spacing:
            keep.pop()
        keep.append(P.shape[0] - 1)
    return P[keep]


def curve_problems(
    curve: FloatArray,
    reversal_cos: float = -0.5,
    gap: float = 0.5,
    resolution: float = CURVE_RESOLUTION,
) -> list[str]:
    r"""Reasons why a curve cannot be the image of a straight line under a
    diffeomorphism Φ with Φ(0) = 0 (or only badly), at the scale of the curve.

    The curve is first looked at with the resolution ``resolution`` times its extent (the
    largest side of its bounding box): :func:`coarsen` drops the wiggles smaller than that, and
    the rest is resampled to the same number of points at equal arc length.  So the jitter of
    a resting start or the noise of a recording (a cloud of samples within a fraction of a
    millimetre, which by arc length can be a good part of the curve's samples) is not a loop,
    while a turn or a loop of the size of the motion still is.

    * *doubling back*: two consecutive chords of w = max(1, n // 64) steps
      (the curve being resampled to equal arc-length steps h) whose directions
      make a cosine below ``reversal_cos``; hooks shorter than that are ignored;
    * *self-intersection*: two points whose index differs by more than
      max(3, w, 4δ/h) but which are closer than max(``gap``·h, δ), δ = ``resolution`` times the
      extent; in 2-D also two segments
      more than w apart that cross (orientation test on the candidate pairs a k-d tree finds).
      The end point (the goal) is part of the curve, so a curve that passes
      through the goal before its end is reported too.

    Parameters
    ----------
    curve : ndarray, shape (n, d)
        Points at (roughly) equal arc-length steps.

    Returns
    -------
    list of str
        Empty when the curve looks fine.
    """
    P = np.asarray(curve, dtype=np.float64)
    n, d = P.shape
    out: list[str] = []
    ext = float(np.max(P.max(axis=0) - P.min(axis=0))) if n else 0.0
    if not ext > 0:
        return ["the curve does not move"]
    C = coarsen(P, resolution * ext)
    if C.shape[0] < 3:
        return out
    P = equal_arc_points(C, n)
    D = np.diff(P, axis=0)
    L = np.linalg.norm(D, axis=1)
    h = float(np.median(L)) if L.size else 0.0
    if h <= 0:
        return ["the curve does not move"]
    # directions of chords spanning w samples (about 1.5 % of the length), so that a hook
    # smaller than that (e.g. demonstrations arriving at the goal from different sides) is ignored
    w = max(1, n // 64)
    Dw = P[w:] - P[:-w]
    Lw = np.linalg.norm(Dw, axis=1)
    if Dw.shape[0] > w:
        ok = (Lw[:-w] > 1e-9 * h) & (Lw[w:] > 1e-9 * h)
        cs = np.einsum("ij,ij->i", Dw[:-w], Dw[w:]) / np.where(ok, Lw[:-w] * Lw[w:], 1.0)
        bad = np.flatnonzero(ok & (cs < reversal_cos))
        if bad.size:
            ang = float(np.degrees(np.arccos(np.clip(cs[bad].min(), -1, 1))))
            out.append(
                f"it doubles back (a turn of {ang:.0f} degrees near point {int(bad[0]) + w} of {n})"
            )
    tree = cKDTree(P)
    found = None
    # two points closer than the resolution δ that are more than 4δ apart along the curve (a loop
    # of that size, not a neighbour): in 3-D a loop rarely meets itself exactly
    delta = resolution * ext
    pairs = tree.query_pairs(max(gap * h, delta), output_type="ndarray")
    if pairs.size:
        pairs = pairs[np.abs(pairs[:, 0] - pairs[:, 1]) > max(3, w, int(np.ceil(4.0 * delta / h)))]
        if pairs.size:
            found = (int(pairs[0].min()), int(pairs[0].max()))
    if found is None and d == 2 and n >= 4:
        found = _segment_crossing_2d(P, tree, 2.0 * float(L.max()), max(2, w + 1))
    if found is not None:
        out.append(f"it self-intersects (points {found[0]} and {found[1]} of {n} meet)")
    return out


def _segment_crossing_2d(
    P: FloatArray, tree: cKDTree, radius: float, min_sep: int = 2
) -> tuple[int, int] | None:
    """A pair (i, j), j >= i + min_sep, of properly crossing segments [P_i, P_i+1], [P_j, P_j+1] (2-D).

    Two crossing segments no longer than ``radius``/2 have endpoints within ``radius`` of
    each other, so only the point pairs the tree finds within it are tested."""
    m = P.shape[0] - 1
    pairs = tree.query_pairs(radius, output_type="ndarray")
    if pairs.size == 0:
        return None
    cand = []
    for di in (0, -1):
        for dj in (0, -1):
            cand.append(np.column_stack([pairs[:, 0] + di, pairs[:, 1] + dj]))
    S = np.concatenate(cand)
    S = np.sort(S, axis=1)
    S = S[(S[:, 0] >= 0) & (S[:, 1] < m) & (S[:, 1] - S[:, 0] >= min_sep)]
    if S.size == 0:
        return None
    S = np.unique(S, axis=0)
    a, b = P[S[:, 0]], P[S[:, 0] + 1]
    c, e = P[S[:, 1]], P[S[:, 1] + 1]

    def orient(o: FloatArray, p: FloatArray, r: FloatArray) -> FloatArray:
        return (p[:, 0] - o[:, 0]) * (r[:, 1] - o[:, 1]) - (p[:, 1] - o[:, 1]) * (r[:, 0] - o[:, 0])

    hit = (orient(c, e, a) * orient(c, e, b) < 0) & (orient(a, b, c) * orient(a, b, e) < 0)
    if not np.any(hit):
        return None
    i = int(np.argmax(hit))
    return int(S[i, 0]), int(S[i, 1])


# --------------------------------------------------------------------------
# the data the mean curve is made of
# --------------------------------------------------------------------------
#: A bounding box ``(lo, hi)`` of positions, each of shape (d,).
Box = tuple[np.ndarray, np.ndarray]


def normalised_box(
    demos: Demonstrations, source: Demonstrations, box: Box, goal: np.ndarray, L: float
) -> Box:
    """The bounding box of ``demos`` = ``denoised(normalised(source, goal, L))`` from ``box``, that
    of ``source``: where no demonstration was smoothed, ``box`` mapped as :func:`normalised` maps
    positions, which is the box of the mapped positions exactly (the map, rounding included, is
    monotone in each coordinate: z = round(fl(fl(x − x*)/L)·2²⁰)/2²⁰, so its smallest and largest
    values are those of the smallest and largest x); otherwise searched."""
    if len(demos) == len(source) and all(a is b for a, b in zip(demos, source)):
        frame = Frame(goal, L)
        return frame.positions(box[0]), frame.positions(box[1])
    lo, hi = demos.bounding_box()
    return lo, hi


def normalised(demos: Demonstrations, goal: np.ndarray, L: float) -> Demonstrations:
    """``demos`` with positions (x − goal)/L and velocities ẋ/L (times unchanged), goal 0, both
    rounded to the grid of :class:`dsmotion.learners._prepare.Frame` (2⁻²⁰, about 1e-6 of the
    extent).

    The same data in metres and in millimetres differ here by a few ulps (1000 is not a power of
    two); the greedy matching's arg-max and the refinement's L-BFGS run amplify an ulp into a
    different chain (diffeo_refined: relative field difference 9.5e-5 on five 1 kHz 3-D reaches).
    On the grid both units give the same bits, so the chain is the same.
    """
    return Frame(goal, L, time_unit(demos)).demos(demos)


def denoised(demos: Demonstrations) -> Demonstrations:
    """``demos`` (normalised: unit extent) with noisy demonstrations smoothed: positions, and the
    velocities re-estimated from them (the mean curve, the refinement and the speed GP use them).

    The mean curve is made by resampling at equal *arc length*, and white position noise adds arc
    length everywhere: with noise of 1 % of the extent at 1 kHz the noise's path is ten times the
    motion's, the resampled points follow the noise, and the mean curve "doubles back".  A
    demonstration whose noise σ (1.4826 med|Δ²x|/√6, the motion's own Δ²x being negligible) is
    above ``NOISE_FRACTION`` of the extent is smoothed by a cubic Savitzky-Golay filter over
    ``NOISE_WINDOW_FRACTION`` of its duration (end points kept) and its velocities re-estimated by
    the same filter (the stored 15-sample estimate of 1 % noise at 1 kHz is as fast as the motion,
    which the speed GP would learn); the others are left as they are.
    """
    from dsmotion.data.preprocess import smooth_positions

    out = []
    for i, tr in enumerate(demos):
        sigma = 1.4826 * float(np.median(np.abs(np.diff(tr.positions, 2, axis=0)))) / math.sqrt(6.0)
        if tr.n_points < 7 or not sigma > NOISE_FRACTION:
            out.append(tr)
            continue
        w = int(round(NOISE_WINDOW_FRACTION * (tr.n_points - 1)))
        w = max(5, w + (w % 2 == 0))
        out.append(
            smooth_positions(demos[[i]], window_length=w, polyorder=3, velocity_method="savgol")[0]
        )
    return demos.with_trajectories(out)


def data_size(
    demos: Demonstrations, goal: np.ndarray, scaling: str, box: Box | None = None
) -> np.ndarray:
    """Per-dimension data size s (S = diag(1/s)) for ``scaling`` ("per_dimension": the extent
    from the goal, never below 1/20 of the largest; "uniform": the largest; "none": 1).

    ``box``: the positions' bounding box ``(lo, hi)`` when the caller has it; the extent from the
    goal is then ``max(|lo − x*|, |hi − x*|)``, the same numbers as the search over every point
    (fl(x − x*) is monotone in x, so its largest magnitude is at the smallest or largest x)."""
    if box is None:
        X, _ = demos.stacked()
        ext = np.max(np.abs(X - goal), axis=0)
    else:
        ext = np.maximum(np.abs(box[0] - goal), np.abs(box[1] - goal))
    big = float(ext.max())
    if not big > 0:
        raise DemonstrationError("the demonstrations have no extent (every point is at the goal)")
    if scaling == "none":
        return np.ones(demos.dim)
    if scaling == "uniform":
        return np.full(demos.dim, big)
    return np.maximum(ext, big / 20.0)


@dataclass
class MeanCurve:
    """The mean demonstration in scaled coordinates (module :mod:`dsmotion.learners.diffeo`, step 1).

    Attributes
    ----------
    scale : ndarray, shape (d,)
        The data size s (S = diag(1/s)).
    X : ndarray, shape (n, d)
        Mean curve, scaled, ending exactly at 0.
    T : ndarray, shape (n,)
        Mean time of each sample since the start.
    tau : ndarray, shape (n,)
        Time law τ in [0, 1] of the source line s_i = (1 − τ_i) X_0.
    """

    scale: np.ndarray
    X: np.ndarray
    T: np.ndarray
    tau: np.ndarray

    @property
    def source(self) -> np.ndarray:
        """The straight line s_i = (1 − τ_i) X_0 that the matching deforms."""
        return (1.0 - self.tau)[:, None] * self.X[0]


def mean_curve(
    demos: Demonstrations,
    goal: np.ndarray,
    n_points: int,
    mean_mode: str,
    time_law: str,
    scaling: str,
    box: Box | None = None,
) -> MeanCurve:
    """Resample every demonstration to ``n_points`` (by ``mean_mode``), average, scale by S and
    bend the result onto the goal; τ by ``time_law`` (module :mod:`dsmotion.learners.diffeo`).
    ``box``: as in :func:`data_size`."""
    scale = data_size(demos, goal, scaling, box)
    Sd = 1.0 / scale
    # the resampled paths only: their velocities are not used
    rs = resampled_paths(demos, n_points, mode=mean_mode)
    P = np.mean([x for _, x in rs], axis=0)
    T = np.mean([t - t[0] for t, _ in rs], axis=0)
    X = (P - goal) * Sd
    seg = np.linalg.norm(np.diff(X, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 1e-12 * max(1.0, float(np.abs(X).max())):
        raise DemonstrationError(
            "the mean demonstration does not move; cannot learn a diffeomorphism"
        )
    tau = s / s[-1] if time_law == "arc_length" else (T - T[0]) / (T[-1] - T[0])
    X = X - tau[:, None] * X[-1]  # end exactly at the goal (ramp of the mean end's offset)
    return MeanCurve(scale=scale, X=X, T=T, tau=tau)


def check_curve(X: np.ndarray, on_bad_curve: str, stacklevel: int = 2) -> list[str]:
    """:func:`curve_problems` of the mean curve ``X``: a :class:`CurveWarning` (``on_bad_curve``
    "warn") or a :class:`~dsmotion.errors.DemonstrationError` ("raise") when there are any."""
    problems = curve_problems(X)
    if problems:
        msg = (
            "the mean demonstration "
            + "; ".join(p.removeprefix("it ") for p in problems)
            + ": a diffeomorphism of a straight line cannot follow it closely (the model stays "
            "stable)"
        )
        if on_bad_curve == "raise":
            raise DemonstrationError(msg)
        warnings.warn(msg, CurveWarning, stacklevel=stacklevel + 1)
    return problems
