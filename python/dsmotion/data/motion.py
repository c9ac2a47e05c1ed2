"""Where a recorded motion starts and ends: the span between the rests, robust to noise.

:func:`motion_span_array` finds, in one trajectory's arrays, the time the arm leaves its starting
rest and the time it arrives at its final rest, from the *distance* of the (smoothed) path to
those rests rather than from a speed threshold.  A speed threshold has to rise above the speed
noise, which white position noise makes large (it grows as the window's w^(-3/2) for a
Savitzky-Golay derivative): with 2.5 mm of noise on a 0.45 m reach at 100 Hz, a threshold of 1 %
of the peak speed rises to 90 % of it, and the motion measured so ends 25 % short.  A distance to
a rest position that many samples average is far better determined than a speed.

The onset, in four steps (the end is the same in reversed time):

1. *Spikes* — a sample farther from the median of its 5-sample neighbourhood than 5√d σ (σ
   the position noise, 1.4826 med|Δ²x|/√6) and than 10⁻³ of the extent, and that jumps 3×
   farther than the steps beside it, is replaced by that median (:func:`remove_spikes`).
2. *Smoothing* — the positions are smoothed by a Savitzky-Golay cubic (Savitzky & Golay 1964)
   over the shortest window that brings the noise under 10⁻³ of the extent, at most
   ``window_fraction`` of the duration; the duration is that of the recording in a first pass
   and that of the motion found by it in a second (so a long rest does not widen the window
   over the motion).
3. *Leaving the rest* — the rest position p₀ is the mean of the samples before the window
   reaches the motion (the smoothed first sample when there is no such rest), and t₁ the first
   time the smoothed path is farther from p₀ than r₁ = max(4√d σ_s, 10⁻³ extent), σ_s the
   standard deviation of one smoothed coordinate minus p₀ at that sample (its smoothing gain,
   larger near the ends, and p₀'s own).
   3b. *A rest that fluctuates* — a tremor of a few Hz has small second differences, so σ
   does not see it, and smoothing does not remove it: the rest would read as motion from the
   first sample.  So the rest is also measured on its own: its samples are those before a
   coarse onset (extrapolated through the progress s(τ) below from the crossings of 5 % and
   20 % of the farthest distance), and its band 1.5 times the 90 % quantile of their smoothed
   distances from a line fitted to them in time.  When the rest above was not found in them,
   or the band is wider than r₁ and the path came back inside r₁ after t₁ (an oscillation; a
   small correction after a stop stays out), r₁ is at least the band and t₁ the last time
   inside it before the 5 % crossing.  Not when the band is under half the same quantile of
   the distances from the rest's mean (a creep: the LASA demonstrations' slow ends), over 5 %
   of the farthest distance (a motion), when the rest's half next to the motion fluctuates
   over 3× as much as the other half (a tool ringing down after the arrival: a motion), or
   the rest has fewer than 10 samples beyond the window.
4. *Extrapolation to the onset* — from rest, velocity and acceleration are zero, so under the
   minimum-jerk law (Flash & Hogan 1985) the distance grows as c (t − t₀)³.  With t₂ the time it
   reaches L r₁ (L = 4, or 2 if the path turns back first), t₀ = t₁ − (t₂ − t₁)/(L^(1/3) − 1).
   With noise r₁ is a large part of the farthest distance D (4 % at 1 % noise), and the
   minimum-jerk quartic term would put the onset up to 4 % of the motion too early: from
   r₁ = 0.5 % of D, blended in fully at 1 %, the lag is that of the whole progress
   s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ instead, τ_k = s⁻¹(r_k/D), lag = τ₁ (t₂ − t₁)/(τ₂ − τ₁).  (Applied
   everywhere, it moved 10 LASA onsets by up to 0.2 % and, through SEDS's own checks, changed the
   DoubleBendedLine and Multi_Models_3 fits for the worse; the LASA demonstrations' r₁ is the
   10⁻³ floor.)  A start with a jump in acceleration is extrapolated a little too far, to the
   lenient side; the onset is never before the first sample.

Measured on minimum-jerk reaches (``tests/test_durations.py``: 30–1000 Hz, rests 0–2 s, 2-D and
3-D, noise up to 2 % of the extent), the duration is within one sample period of −3/+3 % of
the true one without noise, of −5/+7 % with noise up to 0.5 % of the extent, −8/+10 % up to 1 %
and −10/+15 % up to 2 %, and −11/+16 % with a 5–10 Hz tremor of up to 0.75 % of the extent
in rests of 0.5 s or more (at 3f5a4b4, before step 3b, such a recording measured its whole
length); the speed threshold this replaces measured 0.83–1.38 times the true
duration without noise, 0.58–1.19 with 1 % noise at 100 Hz and up to 3.5 at 30 Hz.
"""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.ndimage import correlate1d

from dsmotion.data.velocity import cached, savgol_gains

if TYPE_CHECKING:
    from dsmotion.typing import FloatArray

__all__ = [
    "motion_span_array",
    "position_noise",
    "relative_noise",
    "remove_spikes",
    "spike_free_positions",
]

#: Noise multiples of the rest radius (times √d, the norm of d noisy coordinates).
NOISE_MULTIPLE = 4.0
#: Smallest rest radius and spike size, as a fraction of the extent.
RADIUS_FLOOR = 1e-3
#: A sample this many √d σ from its 5-sample median (and jumping far, :data:`SPIKE_JUMP`) is a
#: spike.
SPIKE_MULTIPLE = 5.0
#: ... and jumps this many times farther than the steps beside it.
SPIKE_JUMP = 3.0
#: Distance levels (multiples of the rest radius) tried for the extrapolation, in order.
LEVELS = (4.0, 2.0)
#: The distance from rest grows as (t − t₀)^ONSET_ORDER (minimum jerk: 3).
ONSET_ORDER = 3.0
#: From a rest radius of this fraction of the farthest distance (and fully from twice it) the
#: onset is extrapolated through the whole minimum-jerk progress, not its cubic term alone.
QUARTIC_FROM = 0.005
#: A rest that fluctuates (:func:`_rest_band`) ends at a coarse onset extrapolated from the
#: crossings of these fractions of the farthest distance.
COARSE_LEVELS = (0.05, 0.2)
#: Its band: this multiple of this quantile of its distances from a line fitted to it in time,
BAND_MULTIPLE, BAND_QUANTILE = 1.5, 0.9
#: over at least this many samples, at most this fraction of the farthest distance (more is a
#: motion), and at least this fraction of the same quantile of its distances from its mean
#: (less is a creep).
BAND_MIN_SAMPLES, BAND_CAP, BAND_TREND = 10, 0.05, 0.5
#: A fluctuation whose quantile on the rest's half next to the motion is over this multiple of
#: the other half's decays (a tool ringing after the arrival): a motion, not a rest.
BAND_DECAY = 3.0


def motion_span_array(
    times: Any, positions: Any, window_fraction: float = 0.1
) -> tuple[float, float]:
    """The times the motion leaves its starting rest and reaches its final rest (module
    docstring).

    Parameters
    ----------
    times : array_like, shape (T,)
        Strictly increasing.
    positions : array_like, shape (T, d)
    window_fraction : float
        Longest smoothing window, as a fraction of the duration (of the recording in a first
        pass, of the motion in the second).

    Returns
    -------
    (float, float)
        Start and end time, ``times[0] <= start < end <= times[-1]``; the whole recording for
        fewer than 5 samples, a trajectory that does not move, or a span that is not positive.
    """
    t, x = _arrays(times, positions)
    wf = float(window_fraction)
    return cached(_SPAN_CACHE, t, x, wf, lambda: _motion_span(t, x, wf))


#: The spans of the last trajectories (:func:`dsmotion.data.velocity.cached`): a fit asks for
#: the same demonstrations' durations several times (its own checks, the acceptance check).
_SPAN_CACHE: dict[tuple, tuple[float, float]] = {}


def spike_free_positions(times: Any, positions: Any) -> tuple[FloatArray, int]:
    """``positions`` (T, d) with their spikes replaced (:func:`remove_spikes`, σ from
    :func:`position_noise`, the extent the largest side of their bounding box), and how many
    samples were changed; the array itself (not a copy) when none was."""
    t, x = _arrays(times, positions)
    cleaned = _cleaned(t, x)
    if cleaned is None or cleaned[3] == 0:
        return x, 0
    u, _, _, n, m = cleaned
    return x[0] + m * u, n


def relative_noise(times: Any, positions: Any) -> float:
    """The position noise of one trajectory (:func:`position_noise`, σ of one coordinate) over
    its extent (the largest side of its bounding box); 0 for fewer than 5 samples or no motion.
    The figure the spans of :func:`motion_span_array` are uncertain by (their module docstring)."""
    t, x = _arrays(times, positions)
    cleaned = _cleaned(t, x)
    if cleaned is None or not cleaned[2] > 0:
        return 0.0
    return float(cleaned[1] / cleaned[2])


def _arrays(times: Any, positions: Any) -> tuple[FloatArray, FloatArray]:
    """``times`` (T,) and ``positions`` (T, d) as contiguous float64 arrays (a 1-D path: d = 1)."""
    t = np.ascontiguousarray(times, dtype=np.float64)
    x = np.ascontiguousarray(positions, dtype=np.float64)
    return t, x[:, None] if x.ndim == 1 else x


def _cleaned(t: FloatArray, x: FloatArray):
    """(u, σ, extent, spikes, m): the positions in units of their largest distance m from the
    first sample, u = (x − x₀)/m, with spikes removed, their noise and extent in those units; None
    for fewer than 5 samples or no motion.  Kept (:func:`dsmotion.data.velocity.cached`) for
    :func:`motion_span_array` and the peak speed of the same trajectory."""
    return cached(_CLEAN_CACHE, t, x, None, lambda: _clean(t, x))


_CLEAN_CACHE: dict[tuple, Any] = {}


def _clean(t: FloatArray, x: FloatArray):
    m = float(np.max(np.abs(x - x[0]))) if t.shape[0] >= 5 else 0.0
    if not (m > 0 and math.isfinite(m)):
        return None
    u = (x - x[0]) / m  # in units of the trajectory's own size: no square overflows
    ext = float(np.max(np.ptp(u, axis=0)))
    sigma = position_noise(u)
    u, n = remove_spikes(u, sigma, ext)
    return u, sigma, ext, n, m


def _motion_span(t: FloatArray, x: FloatArray, window_fraction: float) -> tuple[float, float]:
    full = (float(t[0]), float(t[-1]))
    cleaned = _cleaned(t, x)
    if cleaned is None:
        return full
    x, sigma, ext = cleaned[:3]
    w = _window(t, x.shape[1], sigma / ext, float(t[-1] - t[0]) * window_fraction)
    a, b = _span(t, x, sigma, ext, w)
    if b > a:
        w2 = _window(t, x.shape[1], sigma / ext, (b - a) * window_fraction)
        if w2 != w:
            a, b = _span(t, x, sigma, ext, w2)
    return (a, b) if b > a else full


def position_noise(x: FloatArray) -> float:
    """The standard deviation of white noise on one coordinate of the positions x (T, d), the
    root mean square over the coordinates of each one's σ_j = 1.4826 med|Δ²x_j| / √6 (the median
    absolute second difference; the motion's own Δ²x ≈ ẍΔt² is small at recording rates), so
    that √d σ is the noise of the position's norm.  Per coordinate, because noise is seldom the
    same on every axis (a camera's depth, a coordinate that only carries sensor noise): a median
    over all coordinates together is that of the quiet ones, and a planar reach with 1 mm of
    noise across its plane was measured as moving from its first sample to its last (the rests
    taken for motion)."""
    if x.shape[0] < 3:
        return 0.0
    med = np.median(np.abs(np.diff(x, 2, axis=0)), axis=0)
    return 1.4826 * math.sqrt(float(np.mean(med * med))) / math.sqrt(6.0)


def remove_spikes(x: FloatArray, sigma: float, ext: float) -> tuple[FloatArray, int]:
    """x (T, d) with every spike replaced by the median of its 5-sample neighbourhood, and the
    number of samples changed (x itself when none).  A sample is a spike when it is farther from
    that median than ``SPIKE_MULTIPLE`` √d σ and than ``RADIUS_FLOOR`` ``ext``, and the jump of
    the sample from the mean of its two neighbours is more than ``SPIKE_JUMP`` times the steps
    beside them (‖x[i-1] − x[i-2]‖, ‖x[i+2] − x[i+1]‖): a corner or a cusp of a smooth path at a
    low rate, whose steps are all alike, is not one.  The whole sample is replaced."""
    n = x.shape[0]
    if n < 5:
        return x, 0
    # the jump onto the sample against the steps beside it: a spike's is far the larger
    u = (x - x[0]) / ext if ext > 0 else x  # norms in units of the extent: no square overflows
    steps = np.pad(np.linalg.norm(np.diff(u, axis=0), axis=1), 2)
    beside = np.maximum(steps[:n], steps[3 : n + 3])
    jump = np.zeros(n)
    jump[1:-1] = np.linalg.norm(u[1:-1] - 0.5 * (u[:-2] + u[2:]), axis=1)
    cand = np.flatnonzero(jump > SPIKE_JUMP * beside)
    if cand.size == 0:
        return x, 0
    # the median of each candidate's 5-sample neighbourhood (the ends' repeated, as "nearest")
    idx = np.clip(cand[:, None] + np.arange(-2, 3)[None, :], 0, n - 1)
    med = np.median(x[idx], axis=1)
    dev = np.linalg.norm((x[cand] - med) / ext, axis=1) * ext if ext > 0 else np.zeros(cand.size)
    far = (dev > SPIKE_MULTIPLE * math.sqrt(x.shape[1]) * sigma) & (dev > RADIUS_FLOOR * ext)
    if not far.any():
        return x, 0
    out = x.copy()
    out[cand[far]] = med[far]
    return out, int(far.sum())


def _window(t: FloatArray, d: int, sigma: float, seconds: float) -> int:
    """The smoothing window in samples: the shortest that brings the noise of a smoothed
    coordinate (``sigma``: per sample, over the extent) under the radius floor (centre gain
    ≈ 1.5/√w), at most ``seconds``; odd, at least 5."""
    n = t.shape[0]
    w_time = int(round(seconds * (n - 1) / float(t[-1] - t[0])))
    w_noise = math.ceil(2.25 * (NOISE_MULTIPLE * math.sqrt(d) * sigma / RADIUS_FLOOR) ** 2)
    w = max(5, min(w_time, w_noise, n))
    if w % 2 == 0:
        w = w - 1 if w == n else w + 1
    return w


def _span(t: FloatArray, x: FloatArray, sigma: float, ext: float, w: int) -> tuple[float, float]:
    """One pass of :func:`motion_span_array` with a window of ``w`` samples."""
    n, d = x.shape
    xs = _smooth(x, w)
    g = savgol_gains(w, 0)
    gain = np.full(n, g[-1])
    h = w // 2
    gain[:h] = g[:h]
    gain[n - h :] = g[:h][::-1]
    noise, floor = NOISE_MULTIPLE * math.sqrt(d) * sigma, RADIUS_FLOOR * ext
    start = _onset(t, x, xs, gain, noise, floor, h)
    end = -_onset(-t[::-1], x[::-1], xs[::-1], gain[::-1], noise, floor, h)
    return start, end


def _onset(t, x, xs, gain, noise: float, floor: float, h: int) -> float:
    """Steps 3 and 4 of the module docstring on (t, x) with smoothed positions ``xs``."""
    p0, var0, m = xs[0], float(gain[0]) ** 2, 0
    gain2 = gain**2
    for _ in range(3):  # the rest's samples are those before the window reaches the motion
        dist = np.linalg.norm(xs - p0, axis=1)
        r1 = np.maximum(noise * np.sqrt(gain2 + var0), floor)
        above = np.flatnonzero(dist >= r1)
        if above.size == 0:
            return float(t[0])
        i = int(above[0])
        if i - h < 3 or i - h == m:
            break
        m = i - h
        p0, var0 = np.mean(x[:m], axis=0), 1.0 / m
    # step 3b can change the onset only where no rest was found or the path comes back inside
    # r1 after leaving it (below); d0 of _rest_band is dist when no rest was found (p0 = xs[0])
    returns = np.flatnonzero(dist[i + 1 :] < r1[i + 1 :])
    back_at = i + 1 + int(returns[0]) if returns.size else dist.shape[0]  # first time back inside
    rest = None if m > 0 and not returns.size else _rest_band(t, x, xs, h, None if m else dist)
    if rest is not None:  # a rest long enough to measure its fluctuation (step 3b)
        mb, band, p_b, ic = rest
        r_b = max(noise * math.sqrt(float(gain2[mb - 1]) + 1.0 / mb), floor)
        back = back_at < ic  # it came back before the coarse onset: an oscillation
        if (m == 0 and i < mb - h) or (band > r_b and back):  # no rest found, or a tremor's
            dist_b = np.linalg.norm(xs - p_b, axis=1)
            r1_b = np.maximum(np.maximum(noise * np.sqrt(gain2 + 1.0 / mb), floor), band)
            inside = np.flatnonzero(dist_b[:ic] < r1_b[:ic])
            if inside.size:  # the last time inside the band before the coarse onset
                dist, r1, i = dist_b, r1_b, int(inside[-1]) + 1
    if i == 0:
        return float(t[0])
    t1, rho = _crossing(t, dist - r1, i, r1)
    peak = np.maximum.accumulate(dist[i:])
    for level in LEVELS:
        hit = np.flatnonzero(dist[i:] >= level * rho)
        if hit.size == 0:
            continue
        j = i + int(hit[0])
        if np.any(dist[i:j] < 0.5 * peak[: j - i]):  # the path turned back on the way
            continue
        t2, _ = _crossing(t, dist - level * rho, j, r1)
        lag = (t2 - t1) / (level ** (1.0 / ONSET_ORDER) - 1.0)
        frac = rho / float(np.max(dist))
        blend = min(max((frac - QUARTIC_FROM) / QUARTIC_FROM, 0.0), 1.0)
        if blend > 0:  # noisy: r1 a large part of the distance, where the quartic term tells
            tau1, tau2 = _progress_time(frac), _progress_time(level * frac)
            if tau2 > tau1:
                lag += blend * (tau1 * (t2 - t1) / (tau2 - tau1) - lag)
        return max(t1 - lag, float(t[0]))
    return t1


def _rest_band(
    t, x, xs, h: int, d0: FloatArray | None = None
) -> tuple[int, float, FloatArray, int] | None:
    """(m, band, p₀, i_c) for a recording whose first m samples rest, or None (step 3b of the
    module docstring).  The rest is the samples before a coarse onset, extrapolated through the
    minimum-jerk progress s(τ) from the first crossings (i_c, and the next level's) of
    ``COARSE_LEVELS`` of the farthest distance D, from the smoothed first sample and then from
    the mean p₀ of the rest so found.  The band is ``BAND_MULTIPLE`` times the ``BAND_QUANTILE``
    quantile of the distances of the smoothed rest samples whose window stays in the rest from
    a line fitted to them in time.  None when fewer than ``BAND_MIN_SAMPLES`` such samples, when
    the path turns back between the levels, when the band exceeds ``BAND_CAP`` D (that is a
    motion), or when it is less than ``BAND_TREND`` times the same quantile of the distances
    from p₀ (a creep, such as the LASA demonstrations' slow ends, not a fluctuation), or when
    the quantile on the half next to the motion is over ``BAND_DECAY`` times the other half's (a
    decaying transient, not a stationary fluctuation).  ``d0``:
    the smoothed path's distances from its first sample, if the caller has them."""
    p0 = xs[0]
    (f1, f2), (tau1, tau2) = COARSE_LEVELS, _COARSE_TAU
    for k in range(2):
        if k or d0 is None:
            d0 = np.linalg.norm(xs - p0, axis=1)
        far = float(np.max(d0))
        if not far > 0:  # (NaN too)
            return None
        ic, j = int(np.argmax(d0 >= f1 * far)), int(np.argmax(d0 >= f2 * far))
        if ic - h < BAND_MIN_SAMPLES:  # the rest (m <= ic) would be too short
            return None
        if np.any(d0[ic:j] < 0.5 * np.maximum.accumulate(d0[ic:j])):
            return None
        t1, _ = _crossing(t, d0 - f1 * far, ic, d0)
        t2, _ = _crossing(t, d0 - f2 * far, j, d0)
        m = int(np.searchsorted(t, t1 - tau1 * (t2 - t1) / (tau2 - tau1)))
        if m - h < BAND_MIN_SAMPLES:
            return None
        p0 = np.mean(x[:m], axis=0)
    k = m - h
    u = (t[:k] - t[0]) / (t[k - 1] - t[0]) - 0.5
    A = np.stack([np.ones(k), u], axis=1)
    res = xs[:k] - A @ np.linalg.lstsq(A, xs[:k], rcond=None)[0]
    dev = np.linalg.norm(res, axis=1)
    band = BAND_MULTIPLE * float(np.quantile(dev, BAND_QUANTILE))
    spread = float(np.quantile(np.linalg.norm(xs[:k] - p0, axis=1), BAND_QUANTILE))
    if band > BAND_CAP * far or band < BAND_TREND * BAND_MULTIPLE * spread:
        return None
    outer, inner = (
        np.quantile(dev[: k // 2], BAND_QUANTILE),
        np.quantile(dev[k // 2 :], BAND_QUANTILE),
    )
    if inner > BAND_DECAY * outer:  # it grows towards the motion: a decaying transient
        return None
    return m, band, p0, ic


_TAU = np.linspace(0.0, 1.0, 4001)
_PROGRESS = 10 * _TAU**3 - 15 * _TAU**4 + 6 * _TAU**5


def _progress_time(fraction: float) -> float:
    """τ with s(τ) = ``fraction``, s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ the minimum-jerk progress (Flash &
    Hogan 1985), by interpolation in a table."""
    return float(np.interp(fraction, _PROGRESS, _TAU))


#: τ at :data:`COARSE_LEVELS` of the progress (:func:`_rest_band`).
_COARSE_TAU = tuple(_progress_time(f) for f in COARSE_LEVELS)


def _crossing(t, excess, i: int, r1) -> tuple[float, float]:
    """Where ``excess`` (≥ 0 at sample i, < 0 at i − 1) crosses zero, linearly, and r1 there."""
    if i == 0:
        return float(t[0]), float(r1[0])
    a, b = float(excess[i - 1]), float(excess[i])
    f = -a / (b - a) if b > a else 1.0
    return float(t[i - 1] + f * (t[i] - t[i - 1])), float(r1[i - 1] + f * (r1[i] - r1[i - 1]))


def _smooth(x: FloatArray, w: int) -> FloatArray:
    """Savitzky-Golay cubic smoothing of the columns of x over w samples (w odd, 5 <= w <= T),
    the first and last w//2 samples from the cubic fitted to the first and last w samples (as
    ``scipy.signal.savgol_filter(x, w, 3, axis=0, mode="interp")``, without its per-call
    overhead)."""
    E = _edge_operator(w)
    h = w // 2
    xs = correlate1d(x, E[h], axis=0, mode="nearest")
    xs[:h] = E[:h] @ x[:w]
    xs[-h:] = E[:h][::-1, ::-1] @ x[-w:]
    return xs


@functools.lru_cache(maxsize=64)
def _edge_operator(w: int) -> FloatArray:
    """Row k (k = 0..w//2) maps a window's w samples to the value at position k of the
    least-squares cubic through them: e(u_k)ᵀ (AᵀA)⁻¹ Aᵀ, A_j = (1, u_j, u_j², u_j³),
    u_j = j/w; row w//2 is the centred (interior) filter."""
    u = np.arange(w, dtype=np.float64) / w
    A = np.stack([np.ones_like(u), u, u**2, u**3], axis=1)
    E = A[: w // 2 + 1] @ np.linalg.solve(A.T @ A, A.T)
    E.setflags(write=False)
    return E
