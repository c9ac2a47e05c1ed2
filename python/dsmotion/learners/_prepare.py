"""The data preparation every learner applies in ``fit``, and the data's two reference scales.

:func:`prepare`
    1. *Rest trimming* (:func:`dsmotion.data.preprocess.trim_rest` with :data:`TRIM_DEFAULTS`):
       the resting samples at the end and, at the start, the rest *and* the acceleration phase
       up to 20 % of the demonstration's peak speed.  A model ẋ = f(x) fitted to the slow samples
       of a start from rest is slow where the motion starts (issue 10: SEDS reproductions of three
       minimum-jerk CSV demos barely left their starts); under the minimum-jerk time law
       (Flash & Hogan 1985) the 20 % threshold removes only the first 1.7 % of the path, the
       end's 5 % the last 0.2 %.  The speeds are measured on positions smoothed over 10 % of each
       demonstration's duration (:func:`dsmotion.data.preprocess.smoothed_speed_array`), and a
       threshold is never below 4√d standard deviations of the speed noise that the position noise
       causes, so the same thresholds work from 50 Hz to 1 kHz and with white position noise of 1 %
       of the extent (measured on three minimum-jerk demonstrations: at 1 kHz the kept motion
       starts within 3 % of the extent of the noise-free cut).
    2. *Goal jitter*: demonstrations whose ends differ a little (within the set's goal
       tolerance) are bent onto the common goal x*: demonstration n gets the offset
       δ_n = x* − x_{n,T} added in proportion to the distance travelled,
       x ← x + w(t) δ_n with w(t) = ∫₀ᵗ‖ẋ‖ / ∫₀ᵀ‖ẋ‖, and ẋ ← ẋ + ‖ẋ‖ δ_n / ∫₀ᵀ‖ẋ‖ (the
       derivative of the same correction).  Every demonstration then ends exactly at the goal
       that the model's equilibrium is put at, its start is unchanged, and a resting sample stays
       at rest.

Everything is relative (thresholds to each demonstration's peak speed, windows to its duration,
the correction to its own path), so the preparation commutes with a change of length unit.

:func:`data_scale` is the one length every tolerance and hyperparameter is relative to;
:func:`peak_speed` the one speed (the speed limit and the acceptance check's speed bound).
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np

from dsmotion.data.demonstrations import Demonstrations, Trajectory
from dsmotion.data.glitches import (
    SCALE_LIMIT,
    angle_wrap,
    find_jumps,
    find_stop,
    left_goal,
    own_estimate,
    parting_paths,
    velocity_mismatch,
)
from dsmotion.data.motion import motion_span_array, position_noise, spike_free_positions
from dsmotion.data.preprocess import row_norms
from dsmotion.data.preprocess import trim_rest as _trim_rest
from dsmotion.data.velocity import smoothed_speed_and_noise
from dsmotion.errors import (
    DemonstrationError,
    DemonstrationWarning,
    InvalidInputError,
    InvalidParameterError,
    user_stacklevel,
)

__all__ = [
    "GRID",
    "PEAK_QUANTILE",
    "SPEED_WINDOW_FRACTION",
    "TRIM_DEFAULTS",
    "Frame",
    "as_demonstrations",
    "box_extent",
    "check_recordings",
    "data_scale",
    "peak_speed",
    "prepare",
    "quantize",
    "rest_start",
    "rest_starts",
    "time_unit",
    "with_rest_starts",
]

#: Window of the speed measurements, as a fraction of each demonstration's duration.
SPEED_WINDOW_FRACTION = 0.1
#: Options of :func:`dsmotion.data.preprocess.trim_rest` used by ``prepare(demos)``.
TRIM_DEFAULTS: dict[str, Any] = {
    "relative_threshold": 0.05,
    "start_relative_threshold": 0.2,
    "smoothing": SPEED_WINDOW_FRACTION,
}
#: Quantile of each demonstration's smoothed speed taken as its peak speed.
PEAK_QUANTILE = 0.99


def as_demonstrations(demonstrations: Any) -> Demonstrations:
    """``demonstrations`` as a :class:`Demonstrations` (a single :class:`Trajectory` is wrapped,
    its end being the goal); anything else is an :class:`InvalidInputError`."""
    if isinstance(demonstrations, Demonstrations):
        return demonstrations
    if isinstance(demonstrations, Trajectory):
        return Demonstrations([demonstrations])
    raise InvalidInputError(
        "invalid argument `demonstrations`: expected a Demonstrations or a Trajectory, got "
        f"{type(demonstrations).__name__}"
    )


def check_recordings(demos: Demonstrations) -> None:
    """The recording defects ``fit`` refuses (:mod:`dsmotion.data.glitches`), each with a
    :class:`DemonstrationError` that names the demonstration, the samples and their times:

    * a jump no arm makes (:func:`~dsmotion.data.glitches.find_jumps`: a step over 10x the
      motion's median speed, 5x the steps beside it and 2 % of the extent, such as a lost
      marker's zeros or a frozen tracker catching up; an angle that wraps at ±π is named as
      one, :func:`~dsmotion.data.glitches.angle_wrap`);
    * given velocities that are not the positions' (:func:`_check_given_velocities`);
    * a demonstration that reaches the goal and leaves it again
      (:func:`~dsmotion.data.glitches.left_goal`: two reaches in one recording).

    A stop on the way (:func:`~dsmotion.data.glitches.find_stop`) is fitted with a
    :class:`DemonstrationWarning`: the model passes there without stopping; so are two
    demonstrations that start together and part (:func:`_warn_parting`)."""
    spans = []
    for n, tr in enumerate(demos):
        span = motion_span_array(tr.times, tr.positions, SPEED_WINDOW_FRACTION)
        spans.append(span)
        jumps = find_jumps(tr.times, tr.positions, span)
        if jumps:
            j = jumps[0]
            more = f" (and {len(jumps) - 1} more)" if len(jumps) > 1 else ""
            wrap = angle_wrap(tr.positions[j.index + 1] - tr.positions[j.index])
            if wrap is None:
                why = (
                    "a tracking glitch (a lost marker written as zeros, a frozen tracker catching "
                    "up, dropped frames without their timestamps)? Remove or interpolate those "
                    "samples, or give the true sample times"
                )
            else:
                turn, call = ("2π rad", "") if wrap[1] == "rad" else ("360°", ", period=360")
                why = (
                    f"coordinate {wrap[0]} steps by a full turn ({turn}): an angle that wraps at ±π "
                    f"(±180°)? Unwrap it (numpy.unwrap(..., axis=0{call})) before fitting"
                )
            raise DemonstrationError(
                f"demonstration {n} ({tr.label!r}) jumps {j.length:.4g} ({100 * j.fraction:.1f} % "
                f"of its extent) from sample {j.index} to {j.index + 1} (t = "
                f"{tr.times[j.index]:.6g} to {tr.times[j.index + 1]:.6g} s), {j.ratio:.0f}x its "
                f"median speed in motion{more}: {why}"
            )
        _check_given_velocities(n, tr, span)
    los, his = [], []
    for n, tr in enumerate(demos):
        # its own extent: the set's box is searched once by the learner, once by the check
        lo, hi = tr.positions.min(axis=0), tr.positions.max(axis=0)
        los.append(lo), his.append(hi)
        ext = float(np.max(hi - lo))
        sigma = position_noise(tr.positions)
        left = left_goal(tr.positions, demos.goal, ext, sigma, tr.times)
        if left is not None:
            i, j, r = left
            raise DemonstrationError(
                f"demonstration {n} ({tr.label!r}) reaches the goal at sample {i} (t = "
                f"{tr.times[i]:.6g} s) and leaves it again, {r:.4g} away ({100 * r / ext:.0f} % "
                f"of its extent) at sample {j} (t = {tr.times[j]:.6g} s): a dynamical system "
                "cannot leave its equilibrium. Record one reach per demonstration (split this "
                "one at its arrivals), or end it where it first arrives"
            )
        stop = find_stop(tr.times, tr.positions, spans[n], ext, sigma)
        if stop is not None:
            t0, t1, r = stop
            warnings.warn(
                f"demonstration {n} ({tr.label!r}) stops from t = {t0:.6g} to {t1:.6g} s, "
                f"{r:.4g} ({100 * r / ext:.0f} % of its extent) before its end: a dynamical "
                "system stops only at its goal, so the model passes there without stopping. If "
                "that stop is the motion's goal (a grasp before a retreat), end the recording "
                "there",
                DemonstrationWarning,
                stacklevel=user_stacklevel(),
            )
    _warn_parting(demos, spans, float(np.max(np.max(his, axis=0) - np.min(los, axis=0))))


def _warn_parting(demos: Demonstrations, spans: list[tuple[float, float]], ext: float) -> None:
    """A :class:`DemonstrationWarning` when two demonstrations start together and go different
    ways (:func:`~dsmotion.data.glitches.parting_paths`); their starts are the means of their
    samples before the motion's onset (three or more), as the checks take them; ``ext`` is the
    set's extent (the largest side of its box, from the demonstrations' own boxes)."""
    if len(demos) < 2:
        return
    starts = []
    for tr, (a, _) in zip(demos, spans, strict=True):
        k = int(np.searchsorted(tr.times, a, side="left"))
        starts.append(np.mean(tr.positions[:k], axis=0) if k >= 3 else tr.positions[0])
    found = parting_paths(starts, [tr.positions for tr in demos], ext)
    if found is None:
        return
    a, b, r, h = found
    warnings.warn(
        f"demonstrations {a} ({demos[a].label!r}) and {b} ({demos[b].label!r}) start {r:.4g} "
        f"apart ({100 * r / ext:.1f} % of the extent) and their paths then part by up to {h:.4g} "
        f"({100 * h / ext:.0f} %): a dynamical system has one path from each start, so its "
        "reproduction from there follows one of them or passes between them. Record such "
        "motions from different starts, or fit them as separate models",
        DemonstrationWarning,
        stacklevel=user_stacklevel(),
    )


def _check_given_velocities(n: int, tr: Trajectory, span: tuple[float, float]) -> None:
    """Refuse velocities that are not the positions'
    (:func:`~dsmotion.data.glitches.velocity_mismatch`): a median speed more than
    :data:`~dsmotion.data.glitches.SCALE_LIMIT` times off the positions' derivative (a unit: mm/s
    with m, per millisecond, per minute), or pointing against it (median cosine below -0.5: the
    wrong sign, a reversed recording).  The package's own estimates are not checked
    (:func:`~dsmotion.data.glitches.own_estimate`)."""
    mm = velocity_mismatch(tr.times, tr.positions, tr.velocities, span)
    if mm is None:
        return
    scale, cos = mm
    if 1.0 / SCALE_LIMIT <= scale <= SCALE_LIMIT and cos >= -0.5:
        return
    if own_estimate(tr.times, tr.positions, tr.velocities):
        return
    what = (
        f"point against the motion of its positions (median cosine {cos:.2f}): the wrong sign, "
        "or velocities of a reversed recording?"
        if cos < -0.5
        else f"are {scale:.3g}x the derivative of its positions (median speeds): velocities in "
        "another unit than the positions (mm/s with m, per millisecond, per minute)?"
    )
    raise DemonstrationError(
        f"demonstration {n} ({tr.label!r}): its velocities {what} Give velocities in the "
        "positions' unit per second, or positions only (the velocities are then estimated)"
    )


def prepare(demos: Any, *, trim_rest: bool | dict[str, Any] = True) -> Demonstrations:
    """The default preprocessing of every learner's ``fit`` (module docstring).

    Parameters
    ----------
    demos : Demonstrations or Trajectory
    trim_rest : bool or dict
        ``True``: trim with :data:`TRIM_DEFAULTS`; ``False``: no trimming; a dict: these options
        of :func:`dsmotion.data.preprocess.trim_rest` (over the defaults).

    Returns
    -------
    Demonstrations
        Same goal and goal tolerance; every demonstration ends exactly at the goal.

    Raises
    ------
    InvalidInputError
        ``demos`` is not a Demonstrations / Trajectory, or a bad trimming option.
    InvalidParameterError
        ``trim_rest`` is not a bool or a dict.
    DemonstrationError
        A demonstration that does not move (named in the message).
    """
    d = as_demonstrations(demos)
    if isinstance(trim_rest, dict):
        opts = {**TRIM_DEFAULTS, **trim_rest}
    elif isinstance(trim_rest, (bool, np.bool_)):
        opts = dict(TRIM_DEFAULTS) if trim_rest else None
    else:
        raise InvalidParameterError(
            f"invalid parameter `trim_rest`: {trim_rest!r} (expected True, False or a dict of "
            "dsmotion.data.preprocess.trim_rest options)"
        )
    if opts is not None:
        d = _trimmed(d, opts)
    return _onto_goal(d)


#: Smoothing windows (fractions of the duration) the rest trimming tries, in turn, when the
#: default one fails: on a noisy recording at a low rate (2 % of noise at 30 Hz: a window of 5
#: samples) the smoothed speed's noise floor hid the whole motion ("no sample moves faster than
#: the threshold"), or cut a reach short of its goal.  Only sets the default refuses get them.
RETRY_SMOOTHING = (0.2, 0.4, 0.8)


def _trimmed(d: Demonstrations, opts: dict[str, Any]) -> Demonstrations:
    """:func:`~dsmotion.data.preprocess.trim_rest` of ``d`` with ``opts``, then with the longer
    windows of :data:`RETRY_SMOOTHING` while it refuses; the first refusal if all do."""
    tries = [opts]
    if opts.get("smoothing") is not None:
        tries += [{**opts, "smoothing": f} for f in RETRY_SMOOTHING if f > opts["smoothing"]]
    first: DemonstrationError | None = None
    for o in tries:
        try:
            return _trim_rest(d, **o)
        except TypeError as e:
            raise InvalidInputError(f"invalid parameter `trim_rest`: {e}") from None
        except DemonstrationError as e:
            first = first or e
    # Say that the points named are those left after trimming, and how to avoid it.
    raise DemonstrationError(f"rest trimming (trim_rest=False keeps every sample): {first}")


def _onto_goal(demos: Demonstrations) -> Demonstrations:
    goal = np.asarray(demos.goal, dtype=np.float64)
    out = []
    for tr in demos:
        delta = goal - tr.end
        if not np.any(delta):
            out.append(tr)
            continue
        sp = row_norms(tr.velocities)
        steps = 0.5 * (sp[1:] + sp[:-1]) * np.diff(tr.times)
        total = float(steps.sum())
        if not total > 0:
            raise DemonstrationError(
                f"demonstration {tr.label!r}: its velocities are all zero, it does not move"
            )
        w = np.concatenate([[0.0], np.cumsum(steps)]) / total
        w[-1] = 1.0
        x = tr.positions + w[:, None] * delta
        x[-1] = goal
        v = tr.velocities + (sp / total)[:, None] * delta
        out.append(tr.replace(positions=x, velocities=v))
    return demos.with_trajectories(out)


def data_scale(demos: Any) -> float:
    """The data's extent: the largest side of the bounding box of all positions (data units).

    Raises
    ------
    DemonstrationError
        Every position is the same point.
    """
    return box_extent(*as_demonstrations(demos).bounding_box())


def box_extent(lo: Any, hi: Any) -> float:
    """:func:`data_scale` of data whose bounding box is ``(lo, hi)`` (for a caller that has the
    box already).

    Raises
    ------
    DemonstrationError
        The box is a point.
    """
    ext = float(np.max(np.asarray(hi) - np.asarray(lo)))
    if not ext > 0:
        raise DemonstrationError(
            "the demonstrations have no extent: every position is the same point"
        )
    return ext


def peak_speed(demos: Any) -> float:
    """The demonstrations' peak speed (data units / s): the largest over the demonstrations of the
    :data:`PEAK_QUANTILE` quantile of the speed measured on positions smoothed over
    :data:`SPEED_WINDOW_FRACTION` of the duration (:func:`~dsmotion.data.preprocess.smoothed_speed_array`).

    Both the smoothing and the quantile make it robust to a single noisy sample; on a noise-free
    minimum-jerk demonstration it is within 1 % of the true peak (the speed stays above 99 % of
    its peak for 7 % of the motion).  A demonstration with spikes, or whose speed noise is above
    :data:`PEAK_NOISE_NEGLIGIBLE` of that peak, is measured as :func:`_noisy_peak` says.

    Raises
    ------
    DemonstrationError
        No demonstration moves.
    """
    d = as_demonstrations(demos)
    p = max(_demo_peak(tr) for tr in d)
    if not (p > 0 and np.isfinite(p)):
        raise DemonstrationError("the demonstrations do not move: their peak speed is zero")
    return p


#: Speed noise (√d standard deviations of a smoothed velocity coordinate, the median over the
#: samples) below which the plain quantile is the peak: it raises the speed by at most half its
#: square, 5e-5.
PEAK_NOISE_NEGLIGIBLE = 0.01
#: The noisy measurement widens its window until the speed noise is below this fraction of the
#: peak, up to :data:`PEAK_WINDOW_MAX` of the motion's duration.
PEAK_NOISE_TARGET = 0.02
PEAK_WINDOW_MAX = 0.3


def _demo_peak(tr: Trajectory) -> float:
    speed, sigma = smoothed_speed_and_noise(tr.times, tr.positions, SPEED_WINDOW_FRACTION)
    p = float(np.quantile(speed, PEAK_QUANTILE))
    if tr.n_points < 5:
        return p
    clean, spikes = spike_free_positions(tr.times, tr.positions)
    noisy = np.sqrt(tr.dim) * float(np.median(sigma)) > PEAK_NOISE_NEGLIGIBLE * p
    return _noisy_peak(tr, clean) if spikes or noisy else p


def _noisy_peak(tr: Trajectory, x: np.ndarray) -> float:
    """The peak speed of a noisy or spiky demonstration (positions ``x``, spikes removed by
    :func:`dsmotion.data.motion.remove_spikes`): the :data:`PEAK_QUANTILE` quantile of
    √max(‖v̂‖² − dσ_v², 0), v̂ the smoothed velocity and σ_v its noise per coordinate (the bias
    white noise adds to a squared speed), over the shortest window from
    :data:`SPEED_WINDOW_FRACTION` of the recording up to :data:`PEAK_WINDOW_MAX` of the motion
    (:func:`dsmotion.data.motion.motion_span_array`) whose noise √d σ_v is below
    :data:`PEAK_NOISE_TARGET` of the peak.  The Savitzky-Golay cubic's derivative is unbiased to
    4e-4 at a minimum-jerk peak over 30 % of the motion; the white noise of a 30 Hz recording
    (2 % of the extent) raised the plain quantile 2.6-fold."""
    a, b = motion_span_array(tr.times, x, SPEED_WINDOW_FRACTION)
    longest = max(SPEED_WINDOW_FRACTION, PEAK_WINDOW_MAX * (b - a) / tr.duration)
    fractions = np.unique(np.clip(np.geomspace(SPEED_WINDOW_FRACTION, longest, 6), None, 1.0))
    p = 0.0
    for frac in fractions:
        speed, sigma = smoothed_speed_and_noise(tr.times, x, float(frac))
        m = float(np.max(speed))
        if not m > 0:
            return 0.0
        v = m * np.sqrt(np.maximum((speed / m) ** 2 - tr.dim * (sigma / m) ** 2, 0.0))
        p = float(np.quantile(v, PEAK_QUANTILE))
        if np.sqrt(tr.dim) * float(np.median(sigma)) <= PEAK_NOISE_TARGET * p:
            break
    return p


#: Grid of the normalised coordinates: every number that enters a fit in normalised units is
#: rounded to a multiple of 2⁻²⁰ (about 1e-6 of the data's extent).  The same demonstrations in
#: metres and in millimetres differ there by a few ulps (1000 is not a power of two), and an
#: optimiser that runs for hundreds of iterations amplifies an ulp into a different local
#: optimum (measured: 13 % median field difference on 3-D reaches); on the grid both units give
#: the same bits unless a value lies within ~1e-14 of a grid midpoint.
GRID = float(2**20)


def quantize(a: Any) -> np.ndarray:
    """``a`` rounded to the grid :data:`GRID` (see there)."""
    return np.round(np.asarray(a, dtype=np.float64) * GRID) / GRID


#: Velocities are rounded to the grid in units of extent per :func:`time_unit` (a power of two):
#: 1 unless the longest demonstration lasts over this many time units.
TIME_UNIT_SPAN = 64.0


def time_unit(demos: Demonstrations) -> float:
    """The power of two τ whose grid the normalised velocities are rounded to (ẋ' τ on the grid of
    :data:`GRID`): 1 when the longest demonstration lasts at most :data:`TIME_UNIT_SPAN` of its
    time units, else the largest power of two below duration / :data:`TIME_UNIT_SPAN`.  Times in
    seconds keep τ = 1 (every LASA shape, every realistic recording); times in milliseconds or
    nanoseconds make velocities per time unit 10³ or 10⁹ times smaller, which the plain grid
    rounded to 10⁻³ of their size or to zero (SEDS then refused nanosecond timestamps as
    demonstrations that do not move).  A power of two keeps the rounding exact to undo."""
    longest = float(np.max(demos.durations())) if len(demos) else 0.0
    if not longest > TIME_UNIT_SPAN:
        return 1.0
    return float(2.0 ** math.floor(math.log2(longest / TIME_UNIT_SPAN)))


class Frame:
    r"""The learners' normalised coordinates: x' = (x − x*)/s, ẋ' = ẋ/s, time unchanged, both
    rounded to the grid (velocities in units of extent per ``time_unit``, :func:`time_unit`);
    :meth:`of` takes x*, s (:func:`data_scale`) and the time unit from the demonstrations.

    A model fitted on :meth:`demos` maps back exactly: positions and means x = s x' + x*,
    covariances s² Σ', length scales s ℓ', and the slopes A (1/time) unchanged."""

    def __init__(self, goal: Any, scale: float, time_unit: float = 1.0) -> None:
        self.goal = np.array(goal, dtype=np.float64)
        self.scale = float(scale)
        self.time_unit = float(time_unit)

    @classmethod
    def of(cls, demos: Demonstrations) -> Frame:
        """The frame of ``demos``: their goal, extent and time unit."""
        return cls(demos.goal, data_scale(demos), time_unit(demos))

    def positions(self, X: Any) -> np.ndarray:
        return quantize((np.asarray(X, dtype=np.float64) - self.goal) / self.scale)

    def velocities(self, V: Any) -> np.ndarray:
        """ẋ/s on the grid of velocities (``time_unit`` a power of two: the scaling is exact)."""
        V = np.asarray(V, dtype=np.float64) / self.scale
        if self.time_unit == 1.0:
            return quantize(V)
        return quantize(V * self.time_unit) / self.time_unit

    def demos(self, demos: Demonstrations) -> Demonstrations:
        """``demos`` in normalised coordinates (goal at the origin)."""
        trs = [
            Trajectory(
                tr.times, self.positions(tr.positions), self.velocities(tr.velocities), tr.label
            )
            for tr in demos
        ]
        return Demonstrations(trs, goal=np.zeros(demos.dim), goal_tolerance=np.inf)


#: Fewest samples before a demonstration's motion onset whose mean is taken as its start.
REST_START_MIN_SAMPLES = 3


def rest_start(tr: Trajectory) -> np.ndarray:
    """Where the demonstration ``tr`` starts, as the checks integrate from it: the mean of its
    samples before the motion's onset (:func:`dsmotion.data.motion.motion_span_array`, spikes
    removed) when there are at least :data:`REST_START_MIN_SAMPLES` of them and they differ, else
    its first sample.

    A recording that begins at rest holds the start many times: its mean is the start to a
    fraction of the noise, where the first sample is off by the whole noise.  The reproduction
    from one noisy sample can pass where the one from the true start fails: SEDS on planar
    reaches with 1 mm of noise on z (``benches/unseen_cases.py``, ``depth_noise_1mm``) crawled at
    26 % of the extent from the true start of one reach and from anywhere within 1 mm of it,
    and arrived from its first sample, 1.7 mm off the plane; the check passed it.  The LASA
    recordings have at most 2 samples before their onsets: their starts are their first samples."""
    x0 = tr.positions[0]
    if tr.n_points < 5:
        return x0
    a, _ = motion_span_array(tr.times, tr.positions, SPEED_WINDOW_FRACTION)
    before = int(np.searchsorted(tr.times, a, side="left"))
    if before < REST_START_MIN_SAMPLES:
        return x0
    clean, _ = spike_free_positions(tr.times, tr.positions)
    rest = clean[:before]
    if np.all(rest == x0):
        return x0
    return np.mean(rest, axis=0)


def rest_starts(demos: Demonstrations) -> np.ndarray:
    """(n, d): :func:`rest_start` of every demonstration of ``demos``."""
    return np.vstack([rest_start(tr) for tr in demos])


def with_rest_starts(demos: Demonstrations) -> Demonstrations:
    """``demos`` with each demonstration's first sample replaced by its :func:`rest_start` (the
    set itself when none changes)."""
    starts = rest_starts(demos)
    changed = [not np.array_equal(s, tr.positions[0]) for s, tr in zip(starts, demos, strict=True)]
    if not any(changed):
        return demos
    out = []
    for s, tr, c in zip(starts, demos, changed, strict=True):
        if c:
            x = tr.positions.copy()
            x[0] = s
            tr = tr.replace(positions=x)
        out.append(tr)
    return Demonstrations(out, goal=demos.goal, goal_tolerance=demos.goal_tolerance)
