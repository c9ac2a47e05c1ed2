"""Preprocessing of demonstrations.

Every function takes a :class:`~dsmotion.data.Demonstrations` and returns a
new one (the input is never changed); the goal and the goal tolerance carry
over.  Array-level helpers (``*_array``) work on one trajectory's arrays.

Velocity estimation
    * ``"gradient"``: central finite differences on the (possibly non-uniform)
      time grid, second order inside and at the ends
      (:func:`numpy.gradient` with ``edge_order=2``).
    * ``"savgol"``: Savitzky-Golay differentiation (Savitzky & Golay, *Anal.
      Chem.* 36(8), 1964): a least-squares polynomial of order ``polyorder`` is
      fitted in a sliding window of ``window_length`` samples and
      differentiated (:func:`scipy.signal.savgol_filter`, ``mode="interp"``
      at the ends).  On a non-uniform grid the chain rule is used,
      ẋ = (dx/di) / (dt/di), with both derivatives taken with respect to the
      sample index i by the same filter.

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

import functools
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.signal import savgol_filter

from dsmotion.data.demonstrations import Demonstrations, Trajectory
from dsmotion.errors import DemonstrationError, InvalidInputError

if TYPE_CHECKING:
    from dsmotion.typing import FloatArray

__all__ = [
    "SPLIT_TEST",
    "SPLIT_TRAIN",
    "VELOCITY_METHODS",
    "estimate_velocities",
    "estimate_velocity_array",
    "finite_difference_velocity_array",
    "resample",
    "savgol_velocity_array",
    "smooth_positions",
    "smoothed_speed_array",
    "train_test_split",
    "trim_rest",
]

#: Names accepted by ``velocity_method`` / ``method`` arguments.
VELOCITY_METHODS = ("savgol", "gradient")
#: LASA "split" protocol: training demonstrations (0-based indices).
SPLIT_TRAIN = (0, 1, 2, 3)
#: LASA "split" protocol: test demonstrations (0-based indices).
SPLIT_TEST = (4, 5, 6)

_DEFAULT_WINDOW = 15
#: With ``trim_rest(smoothing=...)``, no threshold is below this many noise standard deviations
#: of the smoothed speed (times √d, the norm of d noisy coordinates).
_NOISE_FLOOR = 4.0
_DEFAULT_POLYORDER = 3


def _check_velocity_method(method: Any) -> str:
    if method not in VELOCITY_METHODS:
        raise InvalidInputError(
            f"velocity method must be one of {VELOCITY_METHODS}, got {method!r}"
        )
    return str(method)


def _check_window(window_length: Any, polyorder: Any) -> tuple[int, int]:
    if isinstance(window_length, bool) or not isinstance(window_length, (int, np.integer)):
        raise InvalidInputError(f"window_length must be an odd int >= 3, got {window_length!r}")
    if isinstance(polyorder, bool) or not isinstance(polyorder, (int, np.integer)):
        raise InvalidInputError(f"polyorder must be an int >= 1, got {polyorder!r}")
    w, p = int(window_length), int(polyorder)
    if w < 3 or w % 2 == 0:
        raise InvalidInputError(f"window_length must be an odd int >= 3, got {w}")
    if p < 1 or p >= w:
        raise InvalidInputError(
            f"polyorder must satisfy 1 <= polyorder < window_length ({w}), got {p}"
        )
    return w, p


def _fit_window(n: int, w: int, p: int) -> tuple[int, int] | None:
    """Shrink (w, p) to a trajectory of n samples; None when too short."""
    w = min(w, n if n % 2 == 1 else n - 1)
    if w < 3:
        return None
    return w, min(p, w - 1)


def finite_difference_velocity_array(times: Any, positions: Any) -> FloatArray:
    """Velocities by central finite differences.

    Parameters
    ----------
    times : array_like, shape (T,)
        Strictly increasing sample times, T >= 2.
    positions : array_like, shape (T, d)

    Returns
    -------
    ndarray, shape (T, d)
        Second-order central differences on the (non-uniform) grid inside,
        second-order one-sided differences at the ends (first order when
        T = 2).
    """
    t = np.asarray(times, dtype=np.float64)
    x = np.asarray(positions, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if t.shape[0] >= 3:
        return np.asarray(np.gradient(x, t, axis=0, edge_order=2), dtype=np.float64)
    return np.asarray(np.gradient(x, t, axis=0, edge_order=1), dtype=np.float64)


def savgol_velocity_array(
    times: Any,
    positions: Any,
    window_length: int = _DEFAULT_WINDOW,
    polyorder: int = _DEFAULT_POLYORDER,
) -> FloatArray:
    """Velocities by Savitzky-Golay differentiation.

    Parameters
    ----------
    times : array_like, shape (T,)
        Strictly increasing sample times.
    positions : array_like, shape (T, d)
    window_length : int
        Odd window length in samples (shrunk to the largest odd number <= T
        for short trajectories).
    polyorder : int
        Polynomial order (lowered to ``window_length - 1`` if needed).

    Returns
    -------
    ndarray, shape (T, d)

    Notes
    -----
    Uniform grids use ``savgol_filter(x, w, p, deriv=1, delta=dt)``.  A
    non-uniform grid uses ẋ = (dx/di)/(dt/di) with both index derivatives
    from the same filter; where the filtered dt/di is not positive the
    finite-difference dt/di is used.  Trajectories of fewer than 3 samples fall
    back to :func:`finite_difference_velocity_array`.
    """
    w, p = _check_window(window_length, polyorder)
    t = np.asarray(times, dtype=np.float64)
    x = np.asarray(positions, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    fitted = _fit_window(t.shape[0], w, p)
    if fitted is None:
        return finite_difference_velocity_array(t, x)
    w, p = fitted
    steps = np.diff(t)
    mean_step = float(steps.mean())
    if np.ptp(steps) <= 1e-9 * mean_step:
        return savgol_filter(x, w, p, deriv=1, delta=mean_step, axis=0, mode="interp")
    dx_di = savgol_filter(x, w, p, deriv=1, delta=1.0, axis=0, mode="interp")
    dt_di = savgol_filter(t, w, p, deriv=1, delta=1.0, mode="interp")
    fallback = np.gradient(t)
    dt_di = np.where(dt_di > 0, dt_di, fallback)
    return dx_di / dt_di[:, None]


def estimate_velocity_array(
    times: Any,
    positions: Any,
    method: str = "savgol",
    window_length: int = _DEFAULT_WINDOW,
    polyorder: int = _DEFAULT_POLYORDER,
) -> FloatArray:
    """Velocities of one trajectory by ``method`` (``"savgol"`` or
    ``"gradient"``); shapes as in :func:`savgol_velocity_array`."""
    method = _check_velocity_method(method)
    if method == "gradient":
        return finite_difference_velocity_array(times, positions)
    return savgol_velocity_array(times, positions, window_length, polyorder)


def estimate_velocities(
    demos: Demonstrations,
    method: str = "savgol",
    window_length: int = _DEFAULT_WINDOW,
    polyorder: int = _DEFAULT_POLYORDER,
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
    method = _check_velocity_method(method)
    _check_window(window_length, polyorder)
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
    window_length: int = _DEFAULT_WINDOW,
    polyorder: int = _DEFAULT_POLYORDER,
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
    w, p = _check_window(window_length, polyorder)
    if velocity_method is not None:
        _check_velocity_method(velocity_method)
    trajs = []
    for tr in demos:
        fitted = _fit_window(tr.n_points, w, p)
        if fitted is None:
            x = np.array(tr.positions)
        else:
            x = savgol_filter(tr.positions, fitted[0], fitted[1], axis=0, mode="interp")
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
        _check_velocity_method(velocity_method)
    n = int(n_points)
    trajs = []
    for tr in demos:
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
        if velocity_method is None:
            v_new = _interp(t_new, tr.times, tr.velocities, "linear")
        else:
            v_new = estimate_velocity_array(t_new, x_new, velocity_method)
        trajs.append(Trajectory(t_new, x_new, v_new, tr.label))
    return demos.with_trajectories(trajs)


def smoothed_speed_array(times: Any, positions: Any, window_fraction: float) -> FloatArray:
    """Speed ‖ẋ‖ of one trajectory from Savitzky-Golay differentiation over a window of
    ``window_fraction`` of its duration.

    Parameters
    ----------
    times : array_like, shape (T,)
    positions : array_like, shape (T, d)
    window_fraction : float
        Window length as a fraction of the duration (the odd number of samples nearest to it,
        at least 5 and at most T; polynomial order 3).  A window fixed in *time* rather than in
        samples measures the same speed at 50 Hz and at 1 kHz, and averages white position noise
        over more samples the faster the sampling: the noise of the estimate falls as
        w^(-3/2) (Savitzky & Golay 1964).

    Returns
    -------
    ndarray, shape (T,)
        Trajectories of fewer than 5 samples use finite differences.
    """
    return _smoothed_speed(times, positions, window_fraction, noise=False)[0]


@functools.lru_cache(maxsize=64)
def _derivative_gains(w: int) -> FloatArray:
    """‖c_k‖ of the Savitzky-Golay (order 3) first-derivative coefficients for the evaluation
    positions k = 0..w//2 of a window of w samples (k = w//2: the centre), per unit step.

    For the least-squares cubic through the window, the derivative at position k is cᵀy with
    ‖c‖² = (M_k⁻¹)₁₁, M_k = Σ_j a_j a_jᵀ, a_j = (1, u, u², u³), u = (j − k)/w (the 1/w keeps M
    well conditioned), so ‖c‖ = √(M_k⁻¹)₁₁ / w — the same as ``scipy.signal.savgol_coeffs``
    without one least-squares solve per position."""
    j = np.arange(w, dtype=np.float64)
    k = np.arange(w // 2 + 1, dtype=np.float64)
    U = (j[None, :] - k[:, None]) / w
    A = np.stack([np.ones_like(U), U, U**2, U**3], axis=-1)  # (k, j, 4)
    M = np.einsum("kja,kjb->kab", A, A)
    g = np.sqrt(np.linalg.inv(M)[:, 1, 1]) / w
    g.setflags(write=False)
    return g


def _smoothed_speed(
    times: Any, positions: Any, window_fraction: float, noise: bool = True
) -> tuple[FloatArray, FloatArray]:
    """:func:`smoothed_speed_array` and the estimated standard deviation of one coordinate of the
    smoothed velocity that white position noise causes, per sample: σ_x ‖c‖ / Δt, with c the
    filter's derivative coefficients at that sample (one-sided near the ends) and σ_x from the median absolute second difference of the positions,
    σ_x = 1.4826 med|Δ²x| / √6 (the motion's own Δ²x ≈ ẍΔt² is small at these rates)."""
    t = np.asarray(times, dtype=np.float64)
    x = np.asarray(positions, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    n = t.shape[0]
    # in units of the trajectory's own extent, so that no square overflows or underflows
    m = float(np.max(np.abs(x - x[0])))
    if not m > 0:
        return np.zeros(n), np.zeros(n)
    x = (x - x[0]) / m
    if n < 5:
        return m * np.linalg.norm(finite_difference_velocity_array(t, x), axis=1), np.zeros(n)
    mean_step = float(t[-1] - t[0]) / (n - 1)
    w = int(round(window_fraction * float(t[-1] - t[0]) / mean_step))
    w = max(5, min(w, n))
    if w % 2 == 0:
        w = w - 1 if w == n else w + 1
    speed = np.linalg.norm(savgol_velocity_array(t, x, w, 3), axis=1)
    if not noise:
        return m * speed, np.zeros(n)
    sigma_x = 1.4826 * float(np.median(np.abs(np.diff(x, 2, axis=0)))) / math.sqrt(6.0)
    g = _derivative_gains(w)
    gain = np.full(n, g[-1])
    half = w // 2  # the end samples' one-sided fits are noisier
    gain[:half] = g[:half]
    gain[n - half :] = g[:half][::-1]
    return m * speed, m * sigma_x * gain / mean_step


def row_norms(V: Any) -> FloatArray:
    """‖v_i‖ of the rows of V, without overflow or underflow of the squares."""
    V = np.asarray(V, dtype=np.float64)
    m = float(np.max(np.abs(V))) if V.size else 0.0
    if not (m > 0 and np.isfinite(m)):
        return np.linalg.norm(V, axis=-1)
    return m * np.linalg.norm(V / m, axis=-1)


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
    trajs = []
    for tr in demos:
        floor: Any = 0.0
        if smoothing is None:
            speed = row_norms(tr.velocities)
        else:
            speed, sigma = _smoothed_speed(tr.times, tr.positions, float(smoothing))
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
        if start_relative_threshold is not None:
            fast = np.flatnonzero(
                speed >= np.maximum(float(start_relative_threshold) * float(speed.max()), thr_i)
            )
            lo = max(lo, min(int(fast[0]), hi - 1))
        if hi - lo + 1 < 2:
            raise DemonstrationError(
                f"demonstration {tr.label!r}: trimming at threshold {thr:.6g} leaves fewer than 2 points"
            )
        t = tr.times[lo : hi + 1]
        if reset_time:
            t = t - t[0]
        trajs.append(Trajectory(t, tr.positions[lo : hi + 1], tr.velocities[lo : hi + 1], tr.label))
    return demos.with_trajectories(trajs)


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
