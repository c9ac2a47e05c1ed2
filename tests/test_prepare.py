"""The learners' shared data preparation (dsmotion.learners._prepare, issue 10): rest trimming that
works from 50 Hz to 1 kHz and with 1 % position noise, goals that differ a little, data_scale,
peak_speed, and the noise-aware smoothed speed of trim_rest."""

from __future__ import annotations

import numpy as np
import pytest

from dsmotion.data import Demonstrations
from dsmotion.data.preprocess import smoothed_speed_array, trim_rest
from dsmotion.errors import DemonstrationError, InvalidInputError, InvalidParameterError
from dsmotion.learners._prepare import TRIM_DEFAULTS, data_scale, peak_speed, prepare

MOVE, REST0, REST1 = 1.5, 0.5, 0.5


def minjerk(
    hz: float,
    noise: float = 0.0,
    scale: float = 1.0,
    jitter: float = 0.0,
    seed: int = 0,
    n: int = 3,
) -> Demonstrations:
    """Minimum-jerk reaches of MOVE s from about (0.4, 0.3) to about 0, resting REST0 s before and
    REST1 s after, white position noise of ``noise`` times the extent, end points spread by
    ``jitter``."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, REST0 + MOVE + REST1 + 1e-9, 1.0 / hz)
    tau = np.clip((t - REST0) / MOVE, 0.0, 1.0)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    pos = []
    for i in range(n):
        x0 = np.array([0.4, 0.3]) + 0.02 * i
        g = jitter * rng.standard_normal(2)
        P = x0 + np.outer(s, g - x0) + noise * 0.4 * rng.standard_normal((t.size, 2))
        pos.append(P * scale)
    return Demonstrations.from_arrays(
        pos, times_list=[t] * n, goal=np.zeros(2), goal_tolerance=np.inf
    )


@pytest.mark.parametrize("hz", [50.0, 100.0, 1000.0])
@pytest.mark.parametrize("noise", [0.0, 0.01])
def test_rest_and_acceleration_are_trimmed_at_every_rate_and_noise(hz, noise):
    demos = minjerk(hz, noise)
    prep = prepare(demos)
    for raw, tr in zip(demos, prep):
        assert tr.duration < raw.duration - 0.9 * (REST0 + REST1)  # both rests gone
        assert tr.duration > 0.6 * MOVE  # the motion kept
        # the kept start is past the acceleration phase: the model's first sample moves
        path = np.linalg.norm(raw.positions[0] - raw.positions[-1])
        moved = np.linalg.norm(tr.start - raw.positions[0]) / path
        assert 0.005 < moved < 0.08, moved
        assert np.array_equal(tr.end, prep.goal)  # ends exactly at the goal


def test_noise_free_cut_matches_the_minimum_jerk_law():
    """Start threshold 20 % of the peak speed: the first 1.7 % of the path (τ = 0.128); end
    threshold 5 %: the last 0.19 % (τ = 0.941) — up to the sampling step."""
    demos = minjerk(1000.0)
    prep = prepare(demos)
    for raw, tr in zip(demos, prep):
        path = np.linalg.norm(raw.positions[0] - raw.positions[-1])
        assert np.linalg.norm(tr.start - raw.positions[0]) / path == pytest.approx(0.017, abs=0.003)
        assert tr.duration == pytest.approx((0.941 - 0.128) * MOVE, abs=0.03)


def test_goal_jitter_is_bent_onto_the_common_goal():
    demos = minjerk(100.0, jitter=0.01)
    ends = np.array([tr.end for tr in demos])
    assert np.ptp(ends, axis=0).max() > 0.005
    prep = prepare(demos, trim_rest=False)
    for raw, tr in zip(demos, prep):
        assert np.array_equal(tr.end, demos.goal)
        assert np.array_equal(tr.start, raw.start)
        # the correction is at most the end's offset, growing along the path
        off = np.linalg.norm(tr.positions - raw.positions, axis=1)
        assert off.max() <= np.linalg.norm(demos.goal - raw.end) * (1 + 1e-12)
        assert np.all(np.diff(off) >= -1e-15)
        # velocities stay those of the bent positions (finite differences, interior)
        fd = np.gradient(tr.positions, tr.times, axis=0)
        dv = np.gradient(raw.positions, raw.times, axis=0)
        assert (
            np.abs((fd - dv) - (tr.velocities - raw.velocities))[5:-5].max()
            < 0.05 * np.abs(dv).max()
        )


@pytest.mark.parametrize("scale", [1e-3, 1e3, 1e200, 1e-200])
def test_preparation_commutes_with_the_unit(scale):
    a = prepare(minjerk(100.0, noise=0.003, jitter=0.005))
    b = prepare(minjerk(100.0, noise=0.003, jitter=0.005, scale=scale))
    for ta, tb in zip(a, b):
        assert ta.n_points == tb.n_points
        np.testing.assert_allclose(tb.positions / scale, ta.positions, rtol=1e-12, atol=1e-14)
    assert data_scale(b) / scale == pytest.approx(data_scale(a), rel=1e-12)
    assert peak_speed(b) / scale == pytest.approx(peak_speed(a), rel=1e-9)


def test_peak_speed():
    true_peak = 1.875 * np.linalg.norm([0.44, 0.34]) / MOVE  # the fastest demo (i = 2)
    assert peak_speed(minjerk(100.0)) == pytest.approx(true_peak, rel=0.01)
    assert peak_speed(minjerk(1000.0, noise=0.01)) == pytest.approx(true_peak, rel=0.1)
    # one wild sample does not move it
    d = minjerk(100.0)
    P = np.array(d[0].positions)
    P[100] += 0.05
    spiky = Demonstrations.from_arrays(
        [P, *[tr.positions for tr in d][1:]], times_list=[tr.times for tr in d], goal=d.goal
    )
    assert peak_speed(spiky) == pytest.approx(peak_speed(d), rel=0.05)


def test_data_scale_is_the_largest_side():
    d = minjerk(100.0)
    lo, hi = d.bounding_box()
    assert data_scale(d) == pytest.approx(float(np.max(hi - lo)))


def test_options_and_errors():
    d = minjerk(100.0)
    assert prepare(d, trim_rest=False)[0].n_points == d[0].n_points
    lighter = prepare(d, trim_rest={"start_relative_threshold": None})
    assert lighter[0].n_points > prepare(d)[0].n_points  # the acceleration phase stays
    with pytest.raises(InvalidParameterError, match="trim_rest"):
        prepare(d, trim_rest="yes")
    with pytest.raises(InvalidInputError, match="trim_rest"):
        prepare(d, trim_rest={"nonsense": 1})
    with pytest.raises(InvalidInputError, match="demonstrations"):
        prepare(np.zeros((4, 2)))
    with pytest.raises(InvalidInputError, match="smoothing"):
        trim_rest(d, smoothing=0.0)
    still = Demonstrations.from_arrays([np.zeros((20, 2))], dt=0.1, goal=[0.0, 0.0])
    with pytest.raises(DemonstrationError):
        prepare(still)
    assert TRIM_DEFAULTS["start_relative_threshold"] == 0.2


def test_smoothed_speed_of_a_resting_noisy_arm_is_recognised_as_rest():
    """Regression: with 1 % noise at 1 kHz the stored 15-sample velocity of a resting arm is as fast
    as the motion's peak, so trim_rest(relative_threshold=0.05) kept the whole rest."""
    d = minjerk(1000.0, noise=0.01)
    plain = trim_rest(d, relative_threshold=0.05)
    assert plain[0].duration > 0.95 * d[0].duration  # the old behaviour: nothing trimmed
    smooth = trim_rest(d, relative_threshold=0.05, smoothing=0.1)
    assert smooth[0].duration < d[0].duration - 0.9 * (REST0 + REST1)
    sp = smoothed_speed_array(d[0].times, d[0].positions, 0.1)
    assert sp.shape == (d[0].n_points,) and np.all(np.isfinite(sp))


# --- the velocity grid's time unit (dsmotion.learners._prepare.time_unit) ---------------------
def test_the_time_unit_keeps_seconds_and_rescales_milli_and_nanoseconds() -> None:
    from dsmotion.data import Demonstrations
    from dsmotion.data.lasa import load_lasa
    from dsmotion.learners._prepare import TIME_UNIT_SPAN, Frame, time_unit

    assert time_unit(load_lasa("Angle")) == 1.0
    t = np.linspace(0.0, 2.0, 201)
    x = np.column_stack([np.cos(t), np.sin(t)])

    def unit(scale):
        return time_unit(Demonstrations.from_arrays([x], times_list=[scale * t]))

    assert unit(1.0) == 1.0 and unit(TIME_UNIT_SPAN / 2.0) == 1.0
    assert unit(1e3) == 16.0  # 2000 ms / 64 = 31.25
    assert unit(1e9) == 2.0**24  # 2e9 ns / 64 = 3.1e7
    # a power of two: the velocities on the grid are those of seconds, rescaled
    for scale in (1e3, 1e9):
        demos = Demonstrations.from_arrays([x], times_list=[scale * t])
        f = Frame.of(demos)
        v = f.velocities(demos[0].velocities)
        assert np.all(np.abs(v).max(axis=0) > 0)
        ref = demos[0].velocities / f.scale
        assert np.max(np.abs(v - ref)) <= 0.5 / 2**20 / f.time_unit * (1 + 1e-12)


@pytest.mark.parametrize("method", ["seds", "lmds_diffeo"])
def test_nanosecond_timestamps_fit_the_reaches_of_seconds(method: str) -> None:
    # before: SEDS and LMDS refused int64 ns stamps as demonstrations that "do not move" (the
    # velocities, 1e-9 of those per second, rounded to zero on the grid) and lmds_diffeo found
    # no point to train on
    import warnings

    from dsmotion.learners import make_learner

    rng = np.random.default_rng(5)
    t = np.arange(241) / 100.0
    tau = np.clip((t - 0.3) / 1.8, 0.0, 1.0)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    goal = np.array([0.5, 0.0, 0.12])
    xs = [goal + (1 - s)[:, None] * (rng.uniform(-0.1, 0.1, 3) + [0.3, 0.0, 0.1]) for _ in range(3)]
    stamps = [1_700_000_000_000_000_000 + np.round(t * 1e9).astype(np.int64)] * 3
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        in_s = make_learner(method).fit(xs, t=[t] * 3)
        learner = make_learner(method)
        in_ns = learner.fit(xs, t=stamps)
    assert learner.result_.accepted
    probe = np.vstack([x[::20] for x in xs])
    v_s = in_s.velocity_batch(probe)
    v_ns = 1e9 * in_ns.velocity_batch(probe)  # per second
    peak = np.max(np.linalg.norm(v_s, axis=1))
    assert np.max(np.linalg.norm(v_ns - v_s, axis=1)) < 0.1 * peak


def test_noisy_low_rate_recordings_are_trimmed_with_a_longer_window() -> None:
    """benches/random_recordings.py sets 2002 (30 Hz, 2 % noise: the 5-sample window's noise floor
    hid the motion) and 2005 (250 Hz, 2 % noise: a reach cut short of its goal) were refused by
    the rest trimming; the longer windows of RETRY_SMOOTHING trim them."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benches"))
    from random_recordings import make_set

    from dsmotion.data.preprocess import trim_rest
    from dsmotion.errors import DemonstrationError
    from dsmotion.learners._base import to_demonstrations
    from dsmotion.learners._prepare import TRIM_DEFAULTS, prepare

    for seed in (2002, 2005):
        case, _ = make_set(seed)
        raw = to_demonstrations(case.data, **case.fit_kwargs)
        with pytest.raises(DemonstrationError):
            trim_rest(raw, **TRIM_DEFAULTS)  # the default window alone refuses
        d = prepare(raw)
        assert d.n_demos == raw.n_demos
        # the rests cut, the motion kept (less its slow start, as for any recording: 0.59-0.83
        # of the motion here, 0.67-0.82 on the sets the default window trims)
        for tr, full, T in zip(d, raw, case.motion, strict=True):
            assert 0.5 * T <= tr.duration <= 1.2 * T < full.duration
