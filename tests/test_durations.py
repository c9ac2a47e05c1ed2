"""The motion's duration (:func:`dsmotion.learners.acceptance.motion_durations`, the acceptance
check's time scale) against the truth of generated recordings.

Every recording is a minimum-jerk reach (Flash & Hogan 1985) of a known duration T through a via
point, at rest before and after it, sampled at 30-1000 Hz, with white position noise of 0-2 % of
the extent, rests of 0-2 s at either end, spikes, a pause, in 2-D and 3-D and in several units.
The tolerances are those stated in :mod:`dsmotion.data.motion`.  The speed threshold the
estimate replaced measured these recordings 0.40-3.5 T (0.58-1.19 T at 1 % noise and 100 Hz):
the cases below fail on it where it was wrong (noise, long rests, spikes in a rest)."""

from __future__ import annotations

import itertools
import sys
from pathlib import Path

import numpy as np
import pytest

from dsmotion.data import Demonstrations
from dsmotion.data.synthetic.paths import minimum_jerk_via
from dsmotion.learners._prepare import peak_speed
from dsmotion.learners.acceptance import motion_durations


def reach(
    *,
    rate: float = 100.0,
    T: float = 1.5,
    rest0: float = 0.5,
    rest1: float = 0.5,
    noise: float = 0.0,
    d: int = 3,
    scale: float = 1.0,
    seed: int = 0,
    spike_at: float | None = None,
    pause: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, float]:
    """(times, positions, true motion duration) of one reach of about 0.4 ``scale`` (module
    docstring); ``noise`` is the noise's standard deviation over the extent, ``spike_at`` the
    time of a one-sample spike of 10 % of the extent, ``pause`` a stop at the via point (s)."""
    rng = np.random.default_rng(seed)
    start = rng.uniform(-1.0, 1.0, d)
    start *= 0.4 / np.linalg.norm(start)
    via = 0.5 * start + rng.normal(0.0, 0.05, d)
    goal = np.zeros(d)
    if pause > 0:
        T1 = T2 = T / 2
        t1 = np.arange(int(round((rest0 + T1 + pause) * rate))) / rate
        x1, _ = minimum_jerk_via((t1 - rest0) / T1, start, via)
        t2 = t1[-1] + (1 + np.arange(int(round((T2 + rest1) * rate)) + 1)) / rate
        x2, _ = minimum_jerk_via((t2 - t2[0]) / T2, via, goal)
        t, x, truth = np.r_[t1, t2], np.r_[x1, x2], T + pause + 1.0 / rate
    else:
        t = np.arange(int(round((rest0 + T + rest1) * rate)) + 1) / rate
        x, _ = minimum_jerk_via((t - rest0) / T, start, goal, [via], [0.5])
        truth = T
    ext = float(np.max(np.ptp(x, axis=0)))
    x = x + rng.normal(0.0, noise * ext, x.shape)
    if spike_at is not None:
        x[int(round(spike_at * rate))] += 0.1 * ext / np.sqrt(d)
    return t, scale * x, truth


def measured(t: np.ndarray, x: np.ndarray) -> float:
    return float(motion_durations(Demonstrations.from_arrays([x], times_list=[t]))[0])


#: (largest noise over the extent, lowest and highest measured / true duration): the tolerances
#: of dsmotion.data.motion's docstring, each widened by one sample period (:func:`_bounds`).
TOLERANCE = {0.0: (0.97, 1.03), 0.005: (0.95, 1.07), 0.01: (0.92, 1.10), 0.02: (0.90, 1.15)}
GRID = list(
    itertools.product(
        [30, 100, 1000],  # rate (Hz)
        [(0.0, 0.0), (0.5, 0.5), (2.0, 0.0), (0.0, 2.0), (2.0, 2.0)],  # rests (s)
        [2, 3],  # dimension
        [0.8, 3.0],  # motion (s)
    )
)


def _id(cell) -> str:
    rate, rests, d, T = cell
    return f"{rate}Hz-rest{rests[0]:g}+{rests[1]:g}-{d}d-T{T:g}"


IDS = [_id(c) for c in GRID]


def _bounds(noise: float, rate: float, T: float) -> tuple[float, float]:
    lo, hi = TOLERANCE[noise]
    return lo - 1.0 / (rate * T), hi + 1.0 / (rate * T)


def _check(noise: float, rate: float, rests, d: int, T: float) -> None:
    lo, hi = _bounds(noise, rate, T)
    ratios = []
    for seed in range(2):
        t, x, truth = reach(
            rate=rate, T=T, rest0=rests[0], rest1=rests[1], noise=noise, d=d, seed=seed
        )
        ratios.append(measured(t, x) / truth)
    assert lo <= min(ratios) and max(ratios) <= hi, (noise, rate, rests, d, T, ratios)


@pytest.mark.parametrize("rate,rests,d,T", GRID, ids=IDS)
def test_noise_free(rate, rests, d, T) -> None:
    # the speed threshold: 0.83-1.38 T (a 1 % threshold cuts the minimum-jerk tails, a window of
    # 10 % of a recording with long rests spreads the speed over the rests)
    _check(0.0, rate, rests, d, T)


@pytest.mark.parametrize("noise", [0.005, 0.01, 0.02])
@pytest.mark.parametrize("rate,rests,d,T", GRID[::3], ids=IDS[::3])
def test_noisy(noise, rate, rests, d, T) -> None:
    # the speed threshold, raised above the speed noise: 0.40-3.5 T
    _check(noise, rate, rests, d, T)


def test_the_unseen_suites_noisy_reaches() -> None:
    # benches/unseen_cases.py noise_2p5mm: 0.45 m reaches of 1.5/1.8/1.6 s at 100 Hz resting
    # 0.3 s at both ends, 2.5 mm of noise: the speed threshold measured 0.74/0.76/1.08 T and the
    # acceptance check warned on a model the judge passes (diffeo)
    for seed in range(3):
        for T in (1.5, 1.8, 1.6):
            t, x, truth = reach(rate=100, T=T, rest0=0.3, rest1=0.3, noise=0.006, seed=seed)
            assert 0.95 <= measured(t, x) / truth <= 1.12, (seed, T)


#: Hand tremor: a sinusoid of 5-10 Hz on every coordinate, rests included, of 1 or 3 mm (0.25 and
#: 0.75 % of the extent).  Its second differences are small (6 Hz at 100 Hz: 0.14 of the
#: amplitude), so the white-noise radius does not cover it and at 3f5a4b4 every one of these
#: recordings measured as moving from its first sample to its last (1.5-2.9 T); the rest's own
#: band (dsmotion.data.motion, step 3b) measured 0.896-1.151 T.
TREMOR_GRID = list(
    itertools.product(
        [5.0, 8.0, 10.0],  # tremor frequency (Hz)
        [0.001, 0.003],  # amplitude (m, the reach ~0.4 m)
        [(0.5, 0.5), (1.0, 0.5), (0.5, 1.0)],  # rests (s)
        [2, 3],
        [0.8, 2.0],
    )
)


def tremor_reach(rate: float, f: float, amp: float, rests, d: int, T: float, seed: int):
    t, x, truth = reach(rate=rate, T=T, rest0=rests[0], rest1=rests[1], d=d, seed=seed)
    phase = np.random.default_rng(100 + seed).uniform(0.0, 2.0 * np.pi, d)
    return t, x + amp * np.sin(2.0 * np.pi * f * t[:, None] + phase), truth


@pytest.mark.parametrize("rate", [30, 100, 1000])
@pytest.mark.parametrize("f", [5.0, 8.0, 10.0])
def test_a_tremor_in_the_rests_is_not_motion(rate: float, f: float) -> None:
    ratios = []
    for _, amp, rests, d, T in (c for c in TREMOR_GRID if c[0] == f):
        for seed in range(2):
            t, x, truth = tremor_reach(rate, f, amp, rests, d, T, seed)
            ratios.append(measured(t, x) / truth)
    # near the tolerance of 2 % white noise (0.90-1.15)
    assert 0.88 <= min(ratios) and max(ratios) <= 1.16, (min(ratios), max(ratios))


def test_a_creeping_end_is_not_a_tremor() -> None:
    # the LASA demonstrations end in a slow creep towards the goal: its spread about its mean is
    # large but about a line small, so it is no band (the band test on the spread alone moved
    # the ends of 10 LASA demonstrations by up to 7 %)
    from dsmotion.data.lasa import load_lasa
    from dsmotion.data.motion import _rest_band, _smooth

    for name, k in (("Line", 4), ("JShape_2", 5), ("Multi_Models_3", 5)):
        tr = load_lasa(name)[k]
        x = tr.positions[::-1]
        assert _rest_band(-tr.times[::-1], x, _smooth(x, 21), 10) is None, name


@pytest.mark.parametrize("where", ["start rest", "motion", "end rest"])
@pytest.mark.parametrize("noise", [0.0, 0.005])
def test_a_spike_does_not_move_the_ends(where: str, noise: float) -> None:
    at = {"start rest": 0.25, "motion": 1.0, "end rest": 2.25}[where]
    t, x, truth = reach(T=1.5, rest0=0.5, rest1=1.0, noise=noise, spike_at=at)
    lo, hi = _bounds(noise, 100.0, 1.5)
    assert lo <= measured(t, x) / truth <= hi


@pytest.mark.parametrize("rate", [30, 100, 1000])
def test_a_pause_half_way_is_part_of_the_motion(rate: float) -> None:
    t, x, truth = reach(rate=rate, T=2.0, rest0=0.5, rest1=0.5, pause=1.0)
    assert measured(t, x) / truth == pytest.approx(1.0, abs=0.03)


@pytest.mark.parametrize("scale", [1e-3, 1e3, 1e6])
def test_the_unit_does_not_matter(scale: float) -> None:
    t, x, truth = reach(T=1.5, rest0=1.0, rest1=1.0, noise=0.005, d=2)
    ref = measured(t, x)
    assert measured(t, scale * x) == pytest.approx(ref, rel=1e-9)
    assert measured(t, x + 1e3) == pytest.approx(ref, rel=1e-6)  # far from the origin


def test_short_and_still_recordings_keep_their_whole_duration() -> None:
    t = np.linspace(0.0, 0.4, 4)
    assert measured(t, np.outer(t, [1.0, 2.0])) == pytest.approx(0.4)
    t = np.linspace(0.0, 2.0, 50)
    assert measured(t, np.ones((50, 2))) == pytest.approx(2.0)


def test_a_recording_that_starts_or_stops_moving_keeps_that_end() -> None:
    # LASA-like: moving at the first sample / still moving at the last one
    t, x, _ = reach(rate=100, T=2.0, rest0=0.0, rest1=0.0)
    cut = slice(40, 160)  # from 0.4 s to 1.6 s: moving at both ends
    assert measured(t[cut], x[cut]) == pytest.approx(t[cut][-1] - t[cut][0], rel=1e-12)


# --------------------------------------------------------------------------
# the peak speed (dsmotion.learners._prepare.peak_speed: the speed limit's and the check's scale)
# --------------------------------------------------------------------------
#: (largest noise over the extent, lowest and highest measured / true peak speed).
PEAK_TOLERANCE = {0.0: (0.96, 1.01), 0.005: (0.95, 1.04), 0.01: (0.95, 1.08), 0.02: (0.94, 1.22)}


def _peak_ratio(noise: float, rate: float, rests, d: int, T: float, seed: int, **kw) -> float:
    t, x, _ = reach(rate=rate, T=T, rest0=rests[0], rest1=rests[1], noise=noise, d=d, seed=seed)
    clean = reach(rate=rate, T=T, rest0=rests[0], rest1=rests[1], d=d, seed=seed)[1]
    true = float(np.max(np.linalg.norm(np.gradient(clean, t, axis=0), axis=1)))
    if kw.get("spike_at") is not None:
        x = x.copy()
        x[int(round(kw["spike_at"] * rate))] += (
            0.1 * float(np.max(np.ptp(clean, axis=0))) / np.sqrt(d)
        )
    return peak_speed(Demonstrations.from_arrays([x], times_list=[t])) / true


@pytest.mark.parametrize("noise", [0.0, 0.005, 0.01, 0.02])
@pytest.mark.parametrize("rate,rests,d,T", GRID[1::3], ids=IDS[1::3])
def test_peak_speed(noise, rate, rests, d, T) -> None:
    # the plain quantile of the smoothed speed: up to 1.14 (0.5 %), 1.30 (1 %) and 2.6 (2 %) of
    # the true peak at 30 Hz, where the window of 10 % of the recording spans a few samples
    lo, hi = PEAK_TOLERANCE[noise]
    ratios = [_peak_ratio(noise, rate, rests, d, T, seed) for seed in range(2)]
    assert lo <= min(ratios) and max(ratios) <= hi, ratios


@pytest.mark.parametrize("rate", [100, 1000])
@pytest.mark.parametrize("where", [0.25, 0.9, 1.25, 2.25])  # rest, motion, motion, rest
def test_a_spike_does_not_raise_the_peak_speed(rate: float, where: float) -> None:
    # one sample 10 % of the extent off: the plain quantile rose to 1.2-1.4 of the peak at 100 Hz
    for noise in (0.0, 0.005):
        r = _peak_ratio(noise, rate, (0.5, 1.0), 3, 1.5, 0, spike_at=where)
        lo, hi = PEAK_TOLERANCE[noise]
        assert lo <= r <= hi, (noise, r)


def test_the_unseen_suites_recordings_against_their_truth() -> None:
    # benches/unseen_cases.py: every case a learner must fit, as handed over (rests, noise,
    # spikes, pauses, jittered and epoch times, units from 1e-3 to 1e6).  ebaa734: durations
    # 0.68-1.10 of the truth (noise_heavy_spike, noise_2p5mm: 0.68-0.76, and the false
    # FitWarnings), peak speed up to 1.067 of the true one
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benches"))
    import unseen_cases

    from dsmotion.learners._base import to_demonstrations

    for name in unseen_cases.case_names():
        case = unseen_cases.make(name)
        if case.expect != "fit":
            continue
        demos = to_demonstrations(case.data, **case.fit_kwargs)
        ratio = motion_durations(demos) / case.motion
        # many_40_2d: its shortest reach is 3.2 cm with 1 mm of noise (3 % of its extent), where
        # the noisy grid's tolerance (TOLERANCE[0.02]) is 0.90-1.15
        floor = 0.90 if name == "many_40_2d" else 0.97
        assert floor <= ratio.min() and ratio.max() <= 1.25, (name, ratio)
        # gap_0p4s: the recorder dropped 0.4 s around the peak, so only not above it
        # six_samples: six samples of a reach do not hold its peak (0.923 of it)
        low = 0.9 if name in ("gap_0p4s", "six_samples") else 0.98
        # tremor_6hz_2mm: the tremor's own speed (up to 2π 6 Hz 2 mm √3 = 0.13 m/s) adds to the
        # reach's, and the hand did move at it: measured 1.108 of the reach's peak
        high = 1.12 if name == "tremor_6hz_2mm" else 1.02
        assert low <= peak_speed(demos) / case.peak <= high, name
