"""Velocity estimation and speed measurement on one trajectory's arrays.

The array-level functions that :mod:`dsmotion.data.demonstrations` (building a set from
positions only), :mod:`dsmotion.data.preprocess` and :mod:`dsmotion.data.io` all need, in a
module that imports nothing else of the package, so that none of them imports another for them
(issue 12: the containers and the preprocessing used to import each other).

Velocity estimation
    * ``"gradient"``: central finite differences on the (possibly non-uniform)
      time grid, second order inside and at the ends
      (:func:`numpy.gradient` with ``edge_order=2``).
    * ``"savgol"``: Savitzky-Golay differentiation (Savitzky & Golay, *Anal.
      Chem.* 36(8), 1964): a least-squares polynomial of order ``polyorder`` is
      fitted in a sliding window of ``window_length`` samples and
      differentiated (:func:`savgol_filter_array`: the values of
      ``scipy.signal.savgol_filter``, ``mode="interp"`` at the ends).
      On a non-uniform grid the chain rule is used,
      ẋ = (dx/di) / (dt/di), with both derivatives taken with respect to the
      sample index i by the same filter.

Speed
    :func:`smoothed_speed_array` (a Savitzky-Golay window fixed in time) and
    :func:`smoothed_speed_and_noise` (the same with the speed noise that white
    position noise causes), :func:`row_norms` (overflow-free row norms).
"""

from __future__ import annotations

import datetime
import functools
import hashlib
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from dsmotion.errors import InvalidInputError

if TYPE_CHECKING:
    from dsmotion.typing import FloatArray

__all__ = [
    "VELOCITY_METHODS",
    "cached",
    "check_dt",
    "check_velocity_method",
    "check_window",
    "estimate_velocity_array",
    "finite_difference_velocity_array",
    "fit_window",
    "row_norms",
    "savgol_filter_array",
    "savgol_gains",
    "savgol_velocity_array",
    "smoothed_speed_and_noise",
    "smoothed_speed_array",
]

#: Names accepted by ``velocity_method`` / ``method`` arguments.
VELOCITY_METHODS = ("savgol", "gradient")
DEFAULT_WINDOW = 15
DEFAULT_POLYORDER = 3


def check_dt(dt: Any) -> float:
    """``dt`` as a positive finite float (seconds), or an :class:`InvalidInputError` naming it.
    A duration (``numpy.timedelta64``, ``datetime.timedelta``) is read in seconds: ``float`` of
    ``numpy.timedelta64(10, "ms")`` would be 10."""
    if isinstance(dt, (bool, np.bool_)):
        raise InvalidInputError(f"dt must be a positive number, got {dt!r}")
    if isinstance(dt, np.timedelta64):
        if np.isnat(dt):
            raise InvalidInputError(f"dt must be a positive duration, got {dt!r}")
        dt = dt / np.timedelta64(1, "s")
    elif isinstance(dt, datetime.timedelta):
        dt = dt.total_seconds()
    try:
        dt_f = float(dt)
    except (TypeError, ValueError):
        raise InvalidInputError(f"dt must be a positive number, got {dt!r}") from None
    if not (np.isfinite(dt_f) and dt_f > 0):
        raise InvalidInputError(f"dt must be a positive finite number, got {dt!r}")
    return dt_f


def check_velocity_method(method: Any) -> str:
    """``method`` if it is one of :data:`VELOCITY_METHODS`, else an InvalidInputError."""
    if method not in VELOCITY_METHODS:
        raise InvalidInputError(
            f"velocity method must be one of {VELOCITY_METHODS}, got {method!r}"
        )
    return str(method)


def check_window(window_length: Any, polyorder: Any) -> tuple[int, int]:
    """Savitzky-Golay ``(window_length, polyorder)`` as ints, checked."""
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


def fit_window(n: int, w: int, p: int) -> tuple[int, int] | None:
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


def savgol_filter_array(
    x: FloatArray, window_length: int, polyorder: int, deriv: int = 0, delta: float = 1.0
) -> FloatArray:
    """The Savitzky-Golay filter (Savitzky & Golay, *Anal. Chem.* 36(8), 1964) of the columns of
    ``x`` (T, ...) along axis 0: at each sample, the value (``deriv=0``) or the ``deriv``-th
    derivative (per ``delta`` of the sample index) of the least-squares polynomial of order
    ``polyorder`` through the window of ``window_length`` (odd, at most T) samples centred on
    it; the first and last ``window_length // 2`` samples from the polynomial through the first
    and last window.

    The centre filter is the minimum-norm solution c of A c = e, A_kj = u_jᵏ over the window's
    offsets u_j (reversed, for a convolution), e_k = deriv! / delta^deriv at k = deriv and 0
    elsewhere; the ends are NumPy's ``polyfit`` and ``polyval``.  The values are those of
    ``scipy.signal.savgol_filter(x, w, p, deriv, delta, axis=0, mode="interp")`` bit for bit
    (``tests/test_savgol.py``), without importing ``scipy.signal``, which takes 0.6-1.6 s here:
    a process's first fit on positions paid it."""
    from scipy.ndimage import convolve1d

    x = np.asarray(x, dtype=np.float64)
    w, h = int(window_length), int(window_length) // 2
    y = convolve1d(
        x, _savgol_centre(w, int(polyorder), int(deriv), float(delta)), axis=0, mode="constant"
    )
    n = x.shape[0]
    for start, lo, hi in ((0, 0, h), (n - w, n - h, n)):
        coef = np.polyfit(np.arange(0, w), x[start : start + w].reshape(w, -1), polyorder)
        for _ in range(deriv):  # as numpy.polyder, column by column
            coef = coef[:-1] * np.arange(coef.shape[0] - 1, 0, -1)[:, None]
        values = np.polyval(coef, np.arange(lo - start, hi - start).reshape(-1, 1))
        y[lo:hi] = (values / delta**deriv).reshape((hi - lo,) + x.shape[1:])
    return y


@functools.lru_cache(maxsize=128)
def _savgol_centre(w: int, p: int, deriv: int, delta: float) -> FloatArray:
    """The convolution coefficients of :func:`savgol_filter_array` at a window's centre."""
    from scipy.linalg import lstsq

    h = w // 2
    u = np.arange(-h, w - h, dtype=np.float64)[::-1]
    A = u ** np.arange(p + 1).reshape(-1, 1)
    e = np.zeros(p + 1)
    e[deriv] = math.factorial(deriv) / delta**deriv
    c = lstsq(A, e)[0]
    c.setflags(write=False)
    return c


def savgol_velocity_array(
    times: Any,
    positions: Any,
    window_length: int = DEFAULT_WINDOW,
    polyorder: int = DEFAULT_POLYORDER,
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
    Uniform grids use :func:`savgol_filter_array` ``(x, w, p, deriv=1, delta=dt)``.  A
    non-uniform grid uses ẋ = (dx/di)/(dt/di) with both index derivatives
    from the same filter; where the filtered dt/di is not positive the
    finite-difference dt/di is used.  Trajectories of fewer than 3 samples fall
    back to :func:`finite_difference_velocity_array`.
    """
    w, p = check_window(window_length, polyorder)
    t = np.asarray(times, dtype=np.float64)
    x = np.asarray(positions, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    fitted = fit_window(t.shape[0], w, p)
    if fitted is None:
        return finite_difference_velocity_array(t, x)
    w, p = fitted
    steps = np.diff(t)
    mean_step = float(steps.mean())
    if np.ptp(steps) <= 1e-9 * mean_step:
        return savgol_filter_array(x, w, p, deriv=1, delta=mean_step)
    dx_di = savgol_filter_array(x, w, p, deriv=1)
    dt_di = savgol_filter_array(t, w, p, deriv=1)
    fallback = np.gradient(t)
    dt_di = np.where(dt_di > 0, dt_di, fallback)
    return dx_di / dt_di[:, None]


def estimate_velocity_array(
    times: Any,
    positions: Any,
    method: str = "savgol",
    window_length: int = DEFAULT_WINDOW,
    polyorder: int = DEFAULT_POLYORDER,
) -> FloatArray:
    """Velocities of one trajectory by ``method`` (``"savgol"`` or
    ``"gradient"``); shapes as in :func:`savgol_velocity_array`."""
    method = check_velocity_method(method)
    if method == "gradient":
        return finite_difference_velocity_array(times, positions)
    return savgol_velocity_array(times, positions, window_length, polyorder)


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
    return smoothed_speed_and_noise(times, positions, window_fraction, noise=False)[0]


@functools.lru_cache(maxsize=64)
def savgol_gains(w: int, deriv: int) -> FloatArray:
    """‖c_k‖ of the Savitzky-Golay (order 3) coefficients of the value (``deriv=0``) or the
    first derivative per unit step (``deriv=1``) for the evaluation positions k = 0..w//2 of a
    window of w samples (k = w//2: the centre).

    For the least-squares cubic through the window, the estimate at position k is cᵀy with
    ‖c‖² = (M_k⁻¹)_ii, M_k = Σ_j a_j a_jᵀ, a_j = (1, u, u², u³), u = (j − k)/w (the 1/w keeps M
    well conditioned), i = ``deriv``, so ‖c‖ = √(M_k⁻¹)_ii / w^i — the same as
    ``scipy.signal.savgol_coeffs`` without one least-squares solve per position."""
    j = np.arange(w, dtype=np.float64)
    k = np.arange(w // 2 + 1, dtype=np.float64)
    U = (j[None, :] - k[:, None]) / w
    A = np.stack([np.ones_like(U), U, U**2, U**3], axis=-1)  # (k, j, 4)
    M = np.einsum("kja,kjb->kab", A, A)
    g = np.sqrt(np.linalg.inv(M)[:, deriv, deriv]) / float(w) ** deriv
    g.setflags(write=False)
    return g


def smoothed_speed_and_noise(
    times: Any, positions: Any, window_fraction: float, noise: bool = True
) -> tuple[FloatArray, FloatArray]:
    """:func:`smoothed_speed_array` and the estimated standard deviation of one coordinate of the
    smoothed velocity that white position noise causes, per sample: σ_x ‖c‖ / Δt, with c the
    filter's derivative coefficients at that sample (one-sided near the ends) and σ_x from the
    median absolute second difference of the positions, σ_x = 1.4826 med|Δ²x| / √6 (the motion's
    own Δ²x ≈ ẍΔt² is small at these rates).  Without ``noise`` the second array is zeros.

    The results of the last :data:`_CACHE_SIZE` trajectories are kept, keyed by a hash of
    the arrays' bytes (so a changed array is a new key): a fit measures the same demonstrations'
    speed several times (rest trimming, the peak speed, the acceptance check's durations)."""
    t = np.ascontiguousarray(times, dtype=np.float64)
    x = np.ascontiguousarray(positions, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    wf = float(window_fraction)
    speed, sigma = cached(_SPEED_CACHE, t, x, wf, lambda: _speed_and_noise(t, x, wf))
    return speed.copy(), (sigma.copy() if noise else np.zeros(speed.shape[0]))


#: How many trajectories' results :func:`cached` keeps per cache.
_CACHE_SIZE = 64
_SPEED_CACHE: dict[tuple, tuple[FloatArray, FloatArray]] = {}


def cached(cache: dict, t: FloatArray, x: FloatArray, extra: Any, compute: Any) -> Any:
    """``compute()`` for the trajectory (t, x) (contiguous float arrays) and the option
    ``extra``, kept in ``cache`` for the last :data:`_CACHE_SIZE` trajectories under a hash of
    the arrays' bytes (a changed array is a new key): one SHA-256 of both, which the CPU's SHA
    instructions compute in about half the time of two BLAKE2b digests (the shapes in the key
    tell where t ends and x begins)."""
    h = hashlib.sha256(t.data)
    h.update(x.data)
    key = (h.digest(), t.shape, x.shape, extra)
    hit = cache.get(key)
    if hit is None:
        hit = compute()
        cache[key] = hit
        while len(cache) > _CACHE_SIZE:
            cache.pop(next(iter(cache)))
    return hit


#: The longest smoothing window of :func:`smoothed_speed_and_noise`, in samples.  The window is
#: a fraction of the duration, so a 100 s recording at 1 kHz asked for 10 001 samples: the
#: filter's gains took 1.6 GB and the convolution 10 s (a 1000 s one would not have fitted in
#: memory).  2401 is above every window the LASA, realistic and unseen sets ask for (at most
#: 2301, ``long_1khz_20s``), so their speeds are the same floats; a window of 2401 samples
#: already averages white noise down by a factor of about 30.
MAX_SPEED_WINDOW = 2401

#: Below this many samples :func:`smoothed_speed_and_noise` estimates no noise (zeros): on a
#: handful of samples of a motion the median second difference is the motion's own ẍΔt² (six
#: samples of a 1.5 s reach: a fifth of its extent), and a noise floor made of it hid the whole
#: motion ("no sample moves faster than the threshold").
MIN_NOISE_SAMPLES = 12


def _speed_and_noise(t: FloatArray, x: FloatArray, window_fraction: float):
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
    w = max(5, min(w, n, MAX_SPEED_WINDOW))
    if w % 2 == 0:
        w = w - 1 if w == n else w + 1
    speed = np.linalg.norm(savgol_velocity_array(t, x, w, 3), axis=1)
    if n < MIN_NOISE_SAMPLES:  # the second differences are the motion's own, not noise
        return m * speed, np.zeros(n)
    sigma_x = 1.4826 * float(np.median(np.abs(np.diff(x, 2, axis=0)))) / math.sqrt(6.0)
    g = savgol_gains(w, 1)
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
