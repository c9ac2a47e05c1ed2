"""Tracking glitches (dsmotion.data.glitches): a lost marker written as zeros, a frozen tracker
that catches up.  Before the check, every learner fitted them silently: the models were speed-
limited at the glitch's speed (12x the true peak for the zeros, 2.1x for the frozen tracker) and
the acceptance check, which compares a model with the data, passed (benches/unseen_cases.py
occlusion_zeros / occlusion_hold: SILENT in all 12 cells)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from dsmotion.data.glitches import JUMP_FLOOR, find_jumps
from dsmotion.data.lasa import lasa_shapes, load_lasa
from dsmotion.data.synthetic.cases import make_case, synthetic_case_names
from dsmotion.errors import DemonstrationError
from dsmotion.learners import make_learner
from dsmotion.learners._base import to_demonstrations

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benches"))
import unseen_cases


def reach(n: int = 241, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A 0.45 m minimum-jerk reach at 100 Hz with 0.3 s rests at both ends."""
    t = np.arange(n) / 100.0
    tau = np.clip((t - 0.3) / (t[-1] - 0.6), 0.0, 1.0)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    rng = np.random.default_rng(seed)
    start = np.array([0.8, 0.1, 0.3]) + rng.uniform(-0.05, 0.05, 3)
    goal = np.array([0.5, 0.0, 0.12])
    return t, start + s[:, None] * (goal - start)


def test_a_lost_marker_written_as_zeros_is_found_and_refused() -> None:
    t, x = reach()
    x[90:95] = 0.0
    jumps = find_jumps(t, x)
    assert [j.index for j in jumps] == [89, 94]  # into the zeros and out of them
    assert all(j.ratio > 50 and j.fraction > 0.5 for j in jumps)
    clean = [reach(seed=k)[1] for k in (1, 2)]
    with pytest.raises(DemonstrationError) as e:
        make_learner("diffeo").fit([clean[0], x, clean[1]], dt=0.01)
    msg = str(e.value)
    for part in ("demonstration 1", "from sample 89 to 90", "t = 0.89", "and 1 more", "glitch"):
        assert part in msg, msg


@pytest.mark.parametrize("method", ["linear", "seds", "lmds"])
def test_every_learner_refuses_a_frozen_tracker_that_catches_up(method: str) -> None:
    t, x = reach()
    x[80:100] = x[79]  # held for 0.2 s mid-reach, then the true pose
    assert [j.index for j in find_jumps(t, x)] == [99]
    with pytest.raises(DemonstrationError, match="from sample 99 to 100"):
        make_learner(method).fit([reach(seed=3)[1], x], dt=0.01)


def test_the_unit_and_the_offset_do_not_matter() -> None:
    t, x = reach()
    x[120:123] = x[119]
    x[123:] += 0.05  # and a 5 cm step at sample 123
    ref = find_jumps(t, x)
    assert [j.index for j in ref] == [122]
    for y in (1000.0 * x, x + 1e3, 1e-3 * x):
        got = find_jumps(t, y)
        assert [j.index for j in got] == [122]
        assert got[0].ratio == pytest.approx(ref[0].ratio, rel=1e-6)


def test_the_floor_and_the_multiple() -> None:
    t, x = reach()
    ext = float(np.max(np.ptp(x, axis=0)))
    step = np.array([1.0, 0.0, 0.0])
    small = x.copy()
    small[150:] += 0.5 * JUMP_FLOOR * ext * step  # fast but short: a sensor's quantum, not a jump
    assert find_jumps(t, small) == []
    mid = x.copy()
    mid[150:] += 2.0 * JUMP_FLOOR * ext * step  # long enough, but 6x the median speed
    assert find_jumps(t, mid) == []
    big = x.copy()
    big[150:] += 5.0 * JUMP_FLOOR * ext * step
    (j,) = find_jumps(t, big)
    assert j.index == 149 and j.ratio > 10 and j.fraction == pytest.approx(0.1, abs=0.01)


def test_a_time_gap_a_single_spike_and_a_low_rate_are_no_jumps() -> None:
    t, x = reach()
    keep = (t < 0.9) | (t > 1.3)  # 0.4 s of samples missing, their times too
    assert find_jumps(t[keep], x[keep]) == []
    spiked = x.copy()
    spiked[100] += [0.05, 0.0, 0.0]  # one outlier sample: the learners remove it
    assert find_jumps(t, spiked) == []
    assert find_jumps(t[::10], x[::10]) == []  # 10 Hz
    noisy = x + np.random.default_rng(4).normal(0.0, 0.005, x.shape)  # 5 mm of white noise
    assert find_jumps(t, noisy) == []


def test_an_exponential_approach_is_no_jump() -> None:
    # a demonstration made by another controller, x' = -x: the first steps are 15x the median
    # speed inside the motion, but as fast as the steps beside them (the global test alone
    # refused tests/test_seds.py's synthetic demonstrations)
    t = np.arange(250) * 0.02
    x = np.exp(-t)[:, None] * np.array([[1.0, -2.0, 0.5]])
    assert find_jumps(t, x) == []
    y = x.copy()
    y[100:] += [0.3, 0.0, 0.0]  # the same with a 0.3 step late in the approach
    assert [j.index for j in find_jumps(t, y)] == [99]


def test_no_recording_of_the_suites_has_a_jump() -> None:
    # LASA, the realistic suite and the unseen cases a learner must fit
    for name in lasa_shapes():
        assert all(find_jumps(tr.times, tr.positions) == [] for tr in load_lasa(name)), name
    for name in synthetic_case_names(include_sim=False):
        assert all(find_jumps(tr.times, tr.positions) == [] for tr in make_case(name)), name
    for name in unseen_cases.case_names():
        case = unseen_cases.make(name)
        if case.expect != "fit":
            continue
        demos = to_demonstrations(case.data, **case.fit_kwargs)
        assert all(find_jumps(tr.times, tr.positions) == [] for tr in demos), name


# --------------------------------------------------------------------------
# given velocities that are not the positions' (dsmotion.data.glitches.velocity_mismatch)
# --------------------------------------------------------------------------
def _with_velocities(scale: float = 1.0, lag: int = 0, sign: float = 1.0):
    """Three reaches whose exact velocities are given, times ``sign * scale``, ``lag`` samples
    late."""
    from dsmotion.data import Demonstrations

    pos, vel, times = [], [], []
    for k in range(3):
        t, x = reach(seed=10 + k)
        T = t[-1] - 0.6
        tau = np.clip((t - 0.3) / T, 0.0, 1.0)
        ds = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / T
        v = ds[:, None] * (x[-1] - x[0])  # the exact velocities of reach()
        v = np.r_[np.zeros((lag, 3)), v[: len(v) - lag]] if lag else v
        pos.append(x), vel.append(sign * scale * v), times.append(t)
    return Demonstrations.from_arrays(pos, times_list=times, velocities_list=vel)


@pytest.mark.parametrize(
    "scale,sign,words",
    [
        (1000.0, 1.0, "1.0"),  # mm/s with positions in m
        (1e-3, 1.0, "0.001"),  # per millisecond
        (100.0, 1.0, "another unit"),  # cm/s
        (1.0, -1.0, "point against the motion"),  # the wrong sign
    ],
)
def test_velocities_in_another_unit_or_of_the_wrong_sign_are_refused(scale, sign, words) -> None:
    # before: SEDS on the negated velocities took 16 s to a borderline shape, on the per-ms
    # ones 28 s to a FitWarning; the mm/s ones fitted (the learners use the positions' speed)
    demos = _with_velocities(scale=scale, sign=sign)
    with pytest.raises(DemonstrationError, match="demonstration 0") as e:
        make_learner("diffeo").fit(demos)
    assert words in str(e.value) and "positions' unit per second" in str(e.value)


@pytest.mark.parametrize("scale,lag", [(1.0, 0), (2.0, 0), (0.5, 0), (1.0, 5), (10.0, 0)])
def test_velocities_near_the_positions_are_accepted(scale: float, lag: int) -> None:
    # a factor within 30 (a filter's gain, a 50 ms lag, noisy differences) is not a unit
    from dsmotion.learners._prepare import check_recordings

    check_recordings(_with_velocities(scale=scale, lag=lag))


@pytest.mark.parametrize("method", ["savgol", "gradient"])
def test_the_packages_own_estimates_are_not_checked(method: str) -> None:
    # 2 % of noise at 1 kHz: the estimated velocities' median speed is the noise's, ~9x
    from dsmotion.data import Demonstrations
    from dsmotion.data.glitches import own_estimate, velocity_mismatch
    from dsmotion.learners._prepare import check_recordings

    t = np.arange(2001) / 1000.0
    x = reach(n=241)[1]
    x = np.array([np.interp(t, np.arange(241) / 100.0 * (2.0 / 2.4), c) for c in x.T]).T
    x = x + np.random.default_rng(5).normal(0.0, 0.006, x.shape)
    demos = Demonstrations.from_arrays([x], times_list=[t], velocity_method=method)
    tr = demos[0]
    assert own_estimate(tr.times, tr.positions, tr.velocities)
    scale, _ = velocity_mismatch(tr.times, tr.positions, tr.velocities)
    assert scale > 3.0  # it would be refused by a tighter limit
    check_recordings(demos)
    exact = _with_velocities()[0]
    assert not own_estimate(exact.times, exact.positions, exact.velocities)


def test_the_lasa_velocities_are_their_positions() -> None:
    from dsmotion.data.glitches import velocity_mismatch

    for name in lasa_shapes():
        for tr in load_lasa(name):
            scale, cos = velocity_mismatch(tr.times, tr.positions, tr.velocities)
            assert 0.8 <= scale <= 1.1 and cos >= 0.99, (name, scale, cos)


# --------------------------------------------------------------------------
# a demonstration that reaches the goal and leaves it (dsmotion.data.glitches.left_goal)
# --------------------------------------------------------------------------
def _there_and_back() -> np.ndarray:
    t, x = reach()
    return np.r_[x, x[::-1], x]  # start -> goal -> start -> goal in one recording


def test_two_reaches_in_one_recording_are_refused() -> None:
    # before: SEDS, LMDS and linear fitted the first reach and were judged against it alone (the
    # fidelity compares a demonstration up to its first arrival): silent poor shapes, DTW 25 %
    x = _there_and_back()
    with pytest.raises(DemonstrationError) as e:
        make_learner("linear").fit([x, reach(seed=1)[1]], dt=0.01)
    msg = str(e.value)
    for part in ("demonstration 0", "reaches the goal at sample", "leaves it again", "split"):
        assert part in msg, msg


def test_small_settling_noise_and_a_spike_at_the_goal_are_no_departure() -> None:
    from dsmotion.data.glitches import left_goal

    t, x = reach()
    ext = float(np.max(np.ptp(x, axis=0)))
    goal = x[-1]
    settle = x.copy()
    settle[200:230] += np.sin(np.linspace(0, np.pi, 30))[:, None] * [0.07 * ext, 0.0, 0.0]
    assert left_goal(settle, goal, ext) is None  # 7 % of the extent and back
    spike = x.copy()
    spike[220] += [0.3 * ext, 0.0, 0.0]
    assert left_goal(spike, goal, ext) is None  # one sample
    noisy = x + np.random.default_rng(6).normal(0.0, 0.05 * ext, x.shape)
    assert left_goal(noisy, goal, ext) is None  # 5 % white noise
    far = x.copy()
    far[200:] += np.linspace(0.0, 0.3 * ext, 41)[:, None] * [1.0, 0.0, 0.0]  # drifts 30 % away
    (i, j, r) = left_goal(far, goal, ext)
    assert 150 <= i < 240 and j == 240 and r == pytest.approx(0.3 * ext, rel=0.05)


def test_the_demonstration_in_another_unit_is_the_one_named() -> None:
    # the goal is the mean of the ends, which a demonstration in mm pulls away from every end:
    # the message named demonstration 0 (the first too far from the mean), now the outlier
    from dsmotion.data import Demonstrations

    xs = [reach(seed=k)[1] for k in range(3)]
    xs[2] = 1000.0 * xs[2]
    with pytest.raises(DemonstrationError, match=r"demonstration 2 \('demo_2'\) ends at"):
        Demonstrations.from_arrays(xs, dt=0.01)
    with pytest.raises(DemonstrationError, match=r"demonstration 2 \('demo_2'\) ends at"):
        make_learner("linear").fit(xs, dt=0.01)
    # with a goal given, the first demonstration too far from it, as before
    with pytest.raises(DemonstrationError, match=r"demonstration 2 \('demo_2'\)"):
        Demonstrations.from_arrays(xs, dt=0.01, goal=xs[0][-1])


# --------------------------------------------------------------------------
# a stop on the way (dsmotion.data.glitches.find_stop): fitted, with a DemonstrationWarning
# --------------------------------------------------------------------------
def _reach_grasp_retreat(noise: float = 0.0, drift: float = 0.0, seed: int = 0) -> np.ndarray:
    """reach() to its goal, 0.5 s still there (``drift`` of creep), then 10 cm up in 0.8 s: the
    recording ends at the retreat, so that end is the goal and the grasp is a stop on the way."""
    t, x = reach(seed=seed)
    x = x[:-30]  # up to the grasp's arrival
    hold = np.repeat(x[-1:], 50, axis=0) + np.linspace(0, drift, 50)[:, None] * [1.0, 0.0, 0.0]
    tau = np.linspace(0.0, 1.0, 81)[1:]
    up = hold[-1] + (10 * tau**3 - 15 * tau**4 + 6 * tau**5)[:, None] * [0.0, 0.0, 0.1]
    out = np.r_[x, hold, up, np.repeat(up[-1:], 20, axis=0)]
    return out + np.random.default_rng(seed).normal(0.0, noise, out.shape)


@pytest.mark.parametrize("noise,drift", [(0.0, 0.0), (1e-3, 0.003)])
def test_a_stop_on_the_way_is_fitted_with_a_warning_that_names_it(noise, drift) -> None:
    # before: every learner fitted the grasp-and-retreat recordings silently, the model's goal the
    # retreat's end and the grasp a point it passes (unseen case retreat_after_grasp)
    from dsmotion.errors import DemonstrationWarning

    xs = [_reach_grasp_retreat(noise, drift, seed=k) for k in range(2)]
    with pytest.warns(DemonstrationWarning) as rec:
        make_learner("linear").fit(xs, dt=0.01)
    msg = str(rec[0].message)
    for part in ("demonstration 0 ('demo_0') stops from t = ", "before its end", "end the rec"):
        assert part in msg, msg
    t0, t1 = (float(v) for v in msg.split("t = ")[1].split(" s,")[0].split(" to "))
    # the hold is 2.11-2.61 s; the stop starts where the approach comes within 2 % of the extent
    assert 1.7 <= t0 <= 2.2 and 2.5 <= t1 <= 2.9, msg


def test_reversals_near_stops_and_stops_near_the_end_are_not_stops() -> None:
    from dsmotion.data.glitches import find_stop
    from dsmotion.data.motion import motion_span_array

    def stop(t, x):
        ext = float(np.max(np.ptp(x, axis=0)))
        return find_stop(t, x, motion_span_array(t, x, 0.1), ext)

    t, x = reach()
    assert stop(t, x) is None
    # a short reach that overshoots 3 cm and comes back, 1 mm of noise (a 5 cm reach)
    tau = np.clip((t - 0.3) / 1.8, 0.0, 1.0)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    bump = np.sin(np.pi * s) ** 2
    over = np.column_stack([0.05 * (1 - s) - 0.03 * bump * (s > 0.5), 0.01 * bump, 0 * s])
    noisy = over + np.random.default_rng(3).normal(0.0, 1e-3, over.shape)
    assert stop(t, noisy) is None
    # a pause of 0.5 s 3 % of the extent before the end (a settling correction)
    k = int(np.searchsorted(s, 0.97))
    settle = np.r_[x[:k], np.repeat(x[k : k + 1], 50, axis=0), x[k:]]
    assert stop(np.arange(settle.shape[0]) / 100.0, settle) is None
    # the same pause half-way is one
    k = int(np.searchsorted(s, 0.5))
    half = np.r_[x[:k], np.repeat(x[k : k + 1], 50, axis=0), x[k:]]
    t0, t1, r = stop(np.arange(half.shape[0]) / 100.0, half)
    assert t0 < k / 100.0 + 0.05 and t1 > (k + 50) / 100.0 - 0.05
    assert r == pytest.approx(float(np.linalg.norm(x[k] - x[-1])), rel=0.05)


def test_no_recording_of_the_suites_stops_on_the_way_but_the_pauses() -> None:
    from dsmotion.data.glitches import find_stop
    from dsmotion.data.motion import motion_span_array

    def stops(demos):
        out = []
        for tr in demos:
            ext = float(np.max(np.ptp(tr.positions, axis=0)))
            span = motion_span_array(tr.times, tr.positions, 0.1)
            out.append(find_stop(tr.times, tr.positions, span, ext) is not None)
        return out

    for name in lasa_shapes():
        assert not any(stops(load_lasa(name))), name
    for name in synthetic_case_names(include_sim=False):
        assert not any(stops(make_case(name))), name
    for name in unseen_cases.case_names():
        case = unseen_cases.make(name)
        if case.expect != "fit":
            continue
        found = stops(to_demonstrations(case.data, **case.fit_kwargs))
        expected = name in ("pause_middle", "retreat_after_grasp", "slow_insertion")
        assert all(found) if expected else not any(found), name


def _overshoot():
    """A 5 cm 2-D reach at 100 Hz that passes its goal (0) at speed: out along x to -0.03 at
    progress s = 0.7, back to the goal at s = 1.  (t, s, u, x), u its x coordinate."""
    t = np.arange(241) / 100.0
    tau = np.clip((t - 0.3) / 1.8, 0.0, 1.0)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    u = np.where(s < 0.7, 0.05 - (0.08 / 0.7) * s, -0.03 + 0.1 * (s - 0.7))
    return t, s, u, np.column_stack([u, 0.002 * np.sin(np.pi * s)])


def test_a_pass_near_the_goal_at_speed_is_no_arrival() -> None:
    # a 5 cm reach with 1 mm of noise that passes within the noise radius of the goal at speed,
    # overshoots by 3 cm and comes back (one of 40 noisy 2-D reaches was refused for it); the
    # same overshoot after a 0.5 s rest at the goal leaves it
    from dsmotion.data.glitches import left_goal

    t, s, u, x = _overshoot()
    noisy = x + np.random.default_rng(7).normal(0.0, 1e-3, x.shape)
    ext = float(np.max(np.ptp(noisy, axis=0)))
    assert left_goal(noisy, np.zeros(2), ext) is not None  # without times: refused, as before
    assert left_goal(noisy, np.zeros(2), ext, times=t) is None
    k = int(np.argmin(np.abs(u[: np.searchsorted(s, 0.7)])))  # rest 0.5 s where it passes
    rest = np.r_[x[:k], np.repeat(x[k : k + 1], 50, axis=0), x[k:]]
    rest = rest + np.random.default_rng(8).normal(0.0, 1e-3, rest.shape)
    tr = np.arange(rest.shape[0]) / 100.0
    assert left_goal(rest, np.zeros(2), ext, times=tr) is not None


def test_an_overshoot_then_a_second_reach_is_still_refused() -> None:
    # the first pass near the goal is at speed (no arrival); the return rests there and the
    # recording then leaves for a second reach: that later arrival is found
    from dsmotion.data.glitches import left_goal

    t, s, u, x = _overshoot()
    twice = np.r_[x, x[::-1], x]
    tt = np.arange(twice.shape[0]) / 100.0
    ext = float(np.max(np.ptp(x, axis=0)))
    assert left_goal(x, np.zeros(2), ext, times=t) is None  # the overshoot alone
    i, j, r = left_goal(twice, np.zeros(2), ext, times=tt)
    passed = int(np.argmin(np.abs(u[: np.searchsorted(s, 0.7)])))
    assert passed + 20 < i <= 241  # not the pass: the arrival at the end of the first reach
    assert r == pytest.approx(0.05, rel=0.05)  # back at the start


@pytest.mark.parametrize("method", ["diffeo", "lmds_diffeo"])
def test_the_stop_warning_comes_once_per_demonstration_at_the_users_call(method) -> None:
    # LMDS fits its base learner on the same data: its check ran twice and warned twice, once
    # from inside the package
    import warnings

    from dsmotion.errors import DemonstrationWarning

    xs = [_reach_grasp_retreat(seed=k) for k in range(2)]
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        make_learner(method).fit(xs, dt=0.01)
    stops = [w for w in rec if issubclass(w.category, DemonstrationWarning)]
    assert len(stops) == 2, [str(w.message)[:60] for w in stops]
    assert all(w.filename == __file__ for w in stops), [w.filename for w in stops]


@pytest.mark.parametrize("degrees", [False, True])
def test_a_wrapping_angle_is_named_as_one(degrees: bool) -> None:
    # position and yaw, the yaw wrapping at ±π mid-reach: the jump is a full turn in one
    # coordinate, and the message says to unwrap it rather than naming a tracking glitch
    from dsmotion.data.glitches import angle_wrap

    xs = []
    for k in range(3):
        t, x = reach(seed=k)
        tau = np.clip((t - 0.3) / 1.8, 0.0, 1.0)
        yaw = (2.6 + (10 * tau**3 - 15 * tau**4 + 6 * tau**5) * 1.2 + np.pi) % (2 * np.pi) - np.pi
        xs.append(np.column_stack([x, np.degrees(yaw) if degrees else yaw]))
    with pytest.raises(DemonstrationError) as e:
        make_learner("linear").fit(xs, dt=0.01)
    msg = str(e.value)
    assert "coordinate 3 steps by a full turn" in msg and "numpy.unwrap" in msg, msg
    assert ("period=360" in msg) == degrees and "tracking glitch" not in msg, msg
    assert angle_wrap([0.0, 0.0, 0.0, 2 * np.pi * 0.97]) == (3, "rad")
    assert angle_wrap([0.3, 0.0, 0.0, 2 * np.pi]) is not None  # 0.3 of 6.29: 99.9 % of the length
    assert angle_wrap([3.0, 0.0, 0.0, 2 * np.pi]) is None  # the position jumps too (90 %)
    assert angle_wrap([0.0, 4.0]) is None and angle_wrap([0.0, -359.0]) == (1, "deg")


# --------------------------------------------------------------------------
# demonstrations that start together and part (dsmotion.data.glitches.parting_paths)
# --------------------------------------------------------------------------
def test_reaches_from_one_home_pose_that_part_warn_and_the_suites_do_not() -> None:
    # before: every learner but linear fitted three reaches from one home pose silently, with
    # DTW/pt 14-19 % of the extent against the truth (the fidelity at its threshold)
    import warnings

    from dsmotion.data.glitches import PARTING_FRACTION, parting_paths
    from dsmotion.errors import DemonstrationWarning

    case = unseen_cases.make("home_pose_3d")
    with pytest.warns(DemonstrationWarning, match=r"demonstrations 0 \('demo_0'\) and 2") as rec:
        make_learner("diffeo").fit(case.data, **case.fit_kwargs)
    msg = next(str(w.message) for w in rec if "part by" in str(w.message))
    assert "one path from each start" in msg and "different starts" in msg, msg

    def parting(demos):
        lo, hi = demos.bounding_box()
        ext = float(np.max(hi - lo))
        return parting_paths([tr.positions[0] for tr in demos], [tr.positions for tr in demos], ext)

    for name in lasa_shapes():
        assert parting(load_lasa(name)) is None, name
    for name in synthetic_case_names(include_sim=False):
        assert parting(make_case(name)) is None, name
    for name in unseen_cases.case_names():
        c = unseen_cases.make(name)
        if c.expect != "fit":
            continue
        found = parting(to_demonstrations(c.data, **c.fit_kwargs))
        assert (found is not None) == (name in ("home_pose_3d", "obstacle_sides")), (name, found)
    # the same path three times does not part; two apart do not start together
    x = reach()[1]
    assert parting_paths([x[0]] * 3, [x] * 3, 0.45) is None
    far = x + [0.0, 0.5 * PARTING_FRACTION, 0.0]
    y = x.copy()
    y[50:200, 1] += np.sin(np.linspace(0, np.pi, 150)) * 0.2
    assert parting_paths([x[0], y[0]], [x, y], 0.45)[3] == pytest.approx(0.2, rel=0.05)
    assert parting_paths([x[0], far[0] + 0.05], [x, far], 0.45) is None
    with warnings.catch_warnings():
        warnings.simplefilter("error", DemonstrationWarning)
        make_learner("linear").fit(load_lasa("Angle"))  # LASA: silent
