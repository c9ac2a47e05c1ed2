"""Preprocessing of demonstrations.

Every function takes a :class:`~dsmotion.data.Demonstrations` and returns a
new one (the input is never changed); the goal and the goal tolerance carry
over.  Array-level helpers (``*_array``) work on one trajectory's arrays.

Velocity estimation
    :func:`estimate_velocities` replaces the velocities by ``"gradient"``
    (central finite differences) or ``"savgol"`` (Savitzky-Golay
    differentiation) estimates; the array-level estimators live in
    :mod:`dsmotion.data.velocity` and are re-exported here.

Smoothing
    Savitzky-Golay smoothing of the positions (window over samples).

Resampling
    To ``n_points`` samples equally spaced in time, or equally spaced in arc
    length s (then the time of each new sample is interpolated along s);
    linear or cubic-spline interpolation.

Trimming
    Removal of the resting segments at the start and the end: samples whose
    speed ‖ẋ‖ is below a threshold, keeping one resting sample on each side of
    the moving part.

Splitting
    :func:`train_test_split` by index; the default is the LASA "split"
    protocol (train on demonstrations 0-3, test on 4-6, as in the LPV-DS
    evaluation scripts).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.ndimage import uniform_filter1d

from dsmotion.data.demonstrations import Demonstrations, Trajectory
from dsmotion.data.velocity import (
    DEFAULT_POLYORDER,
    DEFAULT_WINDOW,
    VELOCITY_METHODS,
    check_velocity_method,
    check_window,
    estimate_velocity_array,
    finite_difference_velocity_array,
    fit_window,
    row_norms,
    savgol_filter_array,
    savgol_velocity_array,
    smoothed_speed_and_noise,
    smoothed_speed_array,
)
from dsmotion.errors import DemonstrationError, InvalidInputError

if TYPE_CHECKING:
    from dsmotion.typing import FloatArray

__all__ = [
    "SPLIT_TEST",
    "SPLIT_TRAIN",
    "VELOCITY_METHODS",
    "equal_arc_points",
    "estimate_velocities",
    "estimate_velocity_array",
    "finite_difference_velocity_array",
    "resample",
    "resampled_paths",
    "row_norms",
    "savgol_velocity_array",
    "smooth_positions",
    "smoothed_speed_array",
    "train_test_split",
    "trim_rest",
]

#: LASA "split" protocol: training demonstrations (0-based indices).
SPLIT_TRAIN = (0, 1, 2, 3)
#: LASA "split" protocol: test demonstrations (0-based indices).
SPLIT_TEST = (4, 5, 6)

#: With ``trim_rest(smoothing=...)``, no threshold is below this many noise standard deviations
#: of the smoothed speed (times √d, the norm of d noisy coordinates).
_NOISE_FLOOR = 4.0
#: A rest-trimming end cut farther than this fraction of the extent from the rest is moved later
#: (:func:`_keep_approach`).
_APPROACH_TRIGGER = 0.05


def estimate_velocities(
    demos: Demonstrations,
    method: str = "savgol",
    window_length: int = DEFAULT_WINDOW,
    polyorder: int = DEFAULT_POLYORDER,
) -> Demonstrations:
    """Replace every demonstration's velocities by estimates from its positions.

    Parameters
    ----------
    demos : Demonstrations
    method : {"savgol", "gradient"}
    window_length, polyorder : int
        Savitzky-Golay settings (ignored by ``"gradient"``).

    Returns
    -------
    Demonstrations
    """
    _check_demos(demos)
    method = check_velocity_method(method)
    check_window(window_length, polyorder)
    trajs = [
        tr.replace(
            velocities=estimate_velocity_array(
                tr.times, tr.positions, method, window_length, polyorder
            )
        )
        for tr in demos
    ]
    return demos.with_trajectories(trajs)


def smooth_positions(
    demos: Demonstrations,
    window_length: int = DEFAULT_WINDOW,
    polyorder: int = DEFAULT_POLYORDER,
    keep_endpoints: bool = True,
    velocity_method: str | None = "savgol",
) -> Demonstrations:
    """Savitzky-Golay smoothing of the positions.

    Parameters
    ----------
    demos : Demonstrations
    window_length : int
        Odd window in samples (shrunk for short demonstrations; a
        demonstration of fewer than 3 samples is left as it is).
    polyorder : int
        Order of the local polynomial.
    keep_endpoints : bool
        Put the first and last samples back to their original values, so
        starts and the arrival at the goal do not move.
    velocity_method : {"savgol", "gradient"} or None
        Re-estimate velocities from the smoothed positions with this method
        (same window), or keep the original velocities when ``None``.

    Returns
    -------
    Demonstrations
    """
    _check_demos(demos)
    w, p = check_window(window_length, polyorder)
    if velocity_method is not None:
        check_velocity_method(velocity_method)
    trajs = []
    for tr in demos:
        fitted = fit_window(tr.n_points, w, p)
        if fitted is None:
            x = np.array(tr.positions)
        else:
            x = savgol_filter_array(tr.positions, fitted[0], fitted[1])
            if keep_endpoints:
                x[0] = tr.positions[0]
                x[-1] = tr.positions[-1]
        if velocity_method is None:
            v = tr.velocities
        else:
            v = estimate_velocity_array(tr.times, x, velocity_method, w, p)
        trajs.append(tr.replace(positions=x, velocities=v))
    return demos.with_trajectories(trajs)


def _interp(s_new: FloatArray, s: FloatArray, y: FloatArray, kind: str) -> FloatArray:
    """Interpolate y (T, k) given at strictly increasing s (T,) at s_new."""
    if kind == "cubic" and s.shape[0] >= 3:
        from scipy.interpolate import CubicSpline  # here: a slow import that few runs need

        return CubicSpline(s, y, axis=0)(s_new)
    return np.column_stack([np.interp(s_new, s, y[:, j]) for j in range(y.shape[1])])


def resample(
    demos: Demonstrations,
    n_points: int,
    mode: str = "time",
    kind: str = "linear",
    velocity_method: str | None = None,
) -> Demonstrations:
    """Resample every demonstration to ``n_points`` samples.

    Parameters
    ----------
    demos : Demonstrations
    n_points : int
        Number of samples of each resampled demonstration (>= 2).
    mode : {"time", "arc_length"}
        ``"time"``: equal time steps from the first to the last time.
        ``"arc_length"``: equal steps of arc length s along the polyline of
        positions; the new times are interpolated along s (zero-length steps
        are dropped first).
    kind : {"linear", "cubic"}
        Interpolation of the positions (cubic: :class:`scipy.interpolate.CubicSpline`,
        not-a-knot ends).  The first and last points are kept exactly.
    velocity_method : {"savgol", "gradient"} or None
        ``None`` interpolates the original velocities linearly in time at the
        new sample times; otherwise they are re-estimated from the resampled
        positions.

    Returns
    -------
    Demonstrations

    Raises
    ------
    DemonstrationError
        ``mode="arc_length"`` for a demonstration that does not move (its
        message names it).
    InvalidInputError
        Bad ``n_points``, ``mode``, ``kind`` or ``velocity_method``.
    """
    _check_demos(demos)
    if isinstance(n_points, bool) or not isinstance(n_points, (int, np.integer)) or n_points < 2:
        raise InvalidInputError(f"n_points must be an int >= 2, got {n_points!r}")
    if mode not in ("time", "arc_length"):
        raise InvalidInputError(f"mode must be 'time' or 'arc_length', got {mode!r}")
    if kind not in ("linear", "cubic"):
        raise InvalidInputError(f"kind must be 'linear' or 'cubic', got {kind!r}")
    if velocity_method is not None:
        check_velocity_method(velocity_method)
    n = int(n_points)
    trajs = []
    for tr in demos:
        t_new, x_new = _resampled_path(tr, n, mode, kind)
        if velocity_method is None:
            v_new = _interp(t_new, tr.times, tr.velocities, "linear")
        else:
            v_new = estimate_velocity_array(t_new, x_new, velocity_method)
        trajs.append(Trajectory(t_new, x_new, v_new, tr.label))
    return demos.with_trajectories(trajs)


def equal_arc_points(P: FloatArray, n: int) -> FloatArray:
    """``n`` points equally spaced in arc length along the polyline ``P`` (m, d), by linear
    interpolation (both ends kept); a polyline of no length gives ``n`` copies of its point."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
    u = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(u, s, P[:, j]) for j in range(P.shape[1])])


def resampled_paths(
    demos: Demonstrations, n_points: int, mode: str = "time"
) -> list[tuple[FloatArray, FloatArray]]:
    """The times and positions of ``resample(demos, n_points, mode)``'s demonstrations (linear
    interpolation), one ``(times, positions)`` pair each, without interpolating the velocities
    or building the set (for a caller that needs the paths only, as the diffeo learner's mean
    curve). The arguments are assumed checked (:func:`resample` checks them)."""
    return [_resampled_path(tr, int(n_points), mode, "linear") for tr in demos]


def _resampled_path(tr: Trajectory, n: int, mode: str, kind: str) -> tuple[FloatArray, FloatArray]:
    """The times and positions of one demonstration resampled as :func:`resample` says."""
    if mode == "time":
        t_new = np.linspace(tr.times[0], tr.times[-1], n)
        x_new = _interp(t_new, tr.times, tr.positions, kind)
    else:
        s = np.concatenate([[0.0], np.cumsum(tr.step_lengths())])
        keep = np.concatenate([[True], np.diff(s) > 0])
        s, t, x = s[keep], tr.times[keep], tr.positions[keep]
        if s[-1] <= 0:
            raise DemonstrationError(
                f"demonstration {tr.label!r}: cannot resample by arc length, it does not move"
            )
        s_new = np.linspace(0.0, s[-1], n)
        t_new = np.interp(s_new, s, t)
        x_new = _interp(s_new, s, x, kind)
    t_new[0], t_new[-1] = tr.times[0], tr.times[-1]
    x_new[0], x_new[-1] = tr.positions[0], tr.positions[-1]
    return t_new, x_new


def trim_rest(
    demos: Demonstrations,
    speed_threshold: float | None = None,
    relative_threshold: float = 0.01,
    reset_time: bool = True,
    start_relative_threshold: float | None = None,
    smoothing: float | None = None,
) -> Demonstrations:
    """Remove resting segments at the start and the end of each demonstration.

    A sample rests when its speed ‖ẋ_t‖ (from the stored velocities) is below
    the threshold.  The kept part runs from the last resting sample before the
    first moving one to the first resting sample after the last moving one, so
    the motion still starts where it started and ends where it stopped.

    Parameters
    ----------
    demos : Demonstrations
    speed_threshold : float, optional
        Absolute threshold in data units per time unit.
    relative_threshold : float
        Used when ``speed_threshold`` is None: the threshold is this fraction
        of each demonstration's largest speed.
    reset_time : bool
        Shift each kept segment's times so they start at 0.
    start_relative_threshold : float, optional
        A separate threshold for the start only, as a fraction in [0, 1] of each demonstration's
        largest speed (the end keeps the other threshold).  It also drops the acceleration phase of a
        demonstration that starts from rest: a model ẋ = f(x) fitted to those slow samples is
        slow where the motion starts (measured on the simulated Panda: a SEDS field at 7 mm/s at
        the starts of a 0.2 m/s pattern), while a robot started with the logistic soft start
        (Ahonen 2018, Eq. 2.24) does not need them.  Under the minimum-jerk time law a
        threshold of 0.2 removes only the first 1.7 % of the path.
    smoothing : float, optional
        Measure the speed for the thresholds (and the peak speed they are relative to) with
        :func:`smoothed_speed_array` over this fraction of each demonstration's duration instead
        of from the stored velocities.  For noisy recordings: with 1 % position noise at 1 kHz the
        stored (15-sample) velocity estimate of a resting arm is as fast as the motion's peak.
        Every threshold is then also at least 4√d standard deviations of the speed noise that the
        position noise causes (estimated from the median absolute second difference of the
        positions), so a noisy rest is recognised as rest.  The kept samples are the original
        ones either way.

    Returns
    -------
    Demonstrations

    Raises
    ------
    DemonstrationError
        A demonstration that never reaches the threshold, or whose moving part
        is a single sample with no resting neighbour (fewer than 2 points
        would remain); the message names it.
    InvalidInputError
        A negative or non-finite threshold.
    """
    _check_demos(demos)
    _check_trim_args(speed_threshold, relative_threshold, start_relative_threshold, smoothing)
    trajs = []
    for tr in demos:
        lo, hi = _moving_part(
            tr, speed_threshold, relative_threshold, start_relative_threshold, smoothing
        )
        t = tr.times[lo : hi + 1]
        if reset_time:
            t = t - t[0]
        trajs.append(Trajectory(t, tr.positions[lo : hi + 1], tr.velocities[lo : hi + 1], tr.label))
    return demos.with_trajectories(trajs)


def _check_trim_args(
    speed_threshold: Any, relative_threshold: Any, start_relative_threshold: Any, smoothing: Any
) -> None:
    for name, val in (
        ("speed_threshold", speed_threshold),
        ("relative_threshold", relative_threshold),
        ("start_relative_threshold", start_relative_threshold),
    ):
        if val is not None and not (
            isinstance(val, (int, float, np.floating, np.integer)) and np.isfinite(val) and val >= 0
        ):
            raise InvalidInputError(f"{name} must be a finite number >= 0, got {val!r}")
    if smoothing is not None and not (
        isinstance(smoothing, (int, float, np.floating, np.integer)) and 0 < smoothing <= 1
    ):
        raise InvalidInputError(
            f"smoothing must be a fraction of the duration in (0, 1], got {smoothing!r}"
        )
    if start_relative_threshold is not None and start_relative_threshold > 1:
        raise InvalidInputError(
            f"start_relative_threshold must be at most 1 (a fraction of the peak speed), got {start_relative_threshold!r}"
        )


def _moving_part(
    tr: Trajectory,
    speed_threshold: float | None,
    relative_threshold: float,
    start_relative_threshold: float | None,
    smoothing: float | None,
) -> tuple[int, int]:
    """First and last index (inclusive) :func:`trim_rest` keeps of ``tr``."""
    floor: Any = 0.0
    if smoothing is None:
        speed = row_norms(tr.velocities)
    else:
        speed, sigma = smoothed_speed_and_noise(tr.times, tr.positions, float(smoothing))
        floor = _NOISE_FLOOR * sigma * math.sqrt(tr.dim)
    thr = (
        float(speed_threshold)
        if speed_threshold is not None
        else relative_threshold * float(speed.max())
    )
    thr_i = np.maximum(thr, floor)
    moving = np.flatnonzero(speed >= thr_i) if np.any(thr_i > 0) else np.arange(tr.n_points)
    if moving.size == 0 or float(speed.max()) == 0.0:
        raise DemonstrationError(
            f"demonstration {tr.label!r}: no sample moves faster than the threshold {thr:.6g}"
        )
    lo = max(int(moving[0]) - 1, 0)
    hi = min(int(moving[-1]) + 1, tr.n_points - 1)
    if smoothing is not None:
        hi = _keep_approach(tr, hi, float(smoothing))
    if start_relative_threshold is not None:
        fast = np.flatnonzero(
            speed >= np.maximum(float(start_relative_threshold) * float(speed.max()), thr_i)
        )
        lo = max(lo, min(int(fast[0]), hi - 1))
    if hi - lo + 1 < 2:
        raise DemonstrationError(
            f"demonstration {tr.label!r}: trimming at threshold {thr:.6g} leaves fewer than 2 points"
        )
    return lo, hi


def _keep_approach(tr: Trajectory, hi: int, smoothing: float) -> int:
    """The end cut ``hi``, moved later when it falls before the arm came to rest.

    With noisy positions at a low rate the speed threshold is raised above the speed noise, and
    the deceleration can fall below it well before the rest: measured on 0.45 m reaches at
    100 Hz with 5 mm (1 %) position noise, the kept motion stopped 4 cm (9 % of the extent)
    short of the rest, and the set then failed its goal tolerance with an error naming points
    the user never recorded as ends.  The rest position is the median of the samples after the
    cut; when the positions at the cut, averaged over the same window as the speed, are farther
    than :data:`_APPROACH_TRIGGER` (5 %) of the extent from it, the cut moves to the first
    sample after the last one farther than r = max(1 % of the extent, 4√d σ/√w) (σ the position
    noise from the median absolute second difference, w the window's samples).  Measured: the
    averaged distance at the cut is at most 1.4 % of the extent on the 26 LASA shapes and the
    noise-free realistic cases, at most 4.8 % on the realistic suite's 1 % noise case, so none of
    them is moved; 8.8-21 % on the reaches above."""
    x = tr.positions
    n = tr.n_points
    if hi >= n - 1 or n < 5:
        return hi
    w = int(round(smoothing * (n - 1)))
    w = max(3, min(w | 1, n))
    xs = uniform_filter1d(x, w, axis=0, mode="nearest")
    rest = np.median(x[hi + 1 :], axis=0)
    sigma = 1.4826 * float(np.median(np.abs(np.diff(x, 2, axis=0)))) / math.sqrt(6.0)
    ext = float(np.max(np.ptp(x, axis=0)))  # once: over axis 0 of (T, 2) NumPy takes ~70 µs
    r = max(0.01 * ext, _NOISE_FLOOR * math.sqrt(tr.dim / w) * sigma)
    dist = row_norms(xs - rest)
    if dist[hi] <= _APPROACH_TRIGGER * ext:
        return hi
    return min(int(np.flatnonzero(dist > r)[-1]) + 1, n - 1)


def train_test_split(
    demos: Demonstrations,
    train: Sequence[int] = SPLIT_TRAIN,
    test: Sequence[int] = SPLIT_TEST,
) -> tuple[Demonstrations, Demonstrations]:
    """Split by demonstration index (see :meth:`Demonstrations.split`).

    The defaults are the LASA "split" protocol: train on demonstrations
    0-3, test on 4-6 (1-4 and 5-7 when counting from 1).  For the "all"
    protocol pass ``train=test=range(len(demos))``.

    Returns
    -------
    train, test : Demonstrations
    """
    _check_demos(demos)
    return demos.split(list(train), list(test))


def _check_demos(demos: Any) -> None:
    if not isinstance(demos, Demonstrations):
        raise InvalidInputError(f"expected a Demonstrations, got {type(demos).__name__}")
