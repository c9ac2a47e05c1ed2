"""Forms of training data a user may hand over: a 1-D array (one demonstration of one
coordinate), an object array of ragged demonstrations, and complex arrays (refused: converting
them to float would drop the imaginary part with only a NumPy warning), and clock values as
times (datetime64, datetime, timedelta: read as seconds)."""

from __future__ import annotations

import datetime

import numpy as np
import pytest

from dsmotion.data import Demonstrations, Trajectory
from dsmotion.errors import DemonstrationError, InvalidInputError
from dsmotion.learners._base import to_demonstrations


def _reach(n: int = 200) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)
    return 0.3 * (1 - (10 * s**3 - 15 * s**4 + 6 * s**5))


def test_a_1d_array_is_one_demonstration_of_one_coordinate() -> None:
    x = _reach()
    d = to_demonstrations(x, dt=0.01)
    assert d.n_demos == 1 and d.dim == 1
    np.testing.assert_array_equal(d[0].positions[:, 0], x)
    # the same as the list form from_arrays already read as (T, 1)
    np.testing.assert_array_equal(to_demonstrations([x], dt=0.01)[0].positions, d[0].positions)


def test_an_object_array_of_ragged_demonstrations_is_a_list() -> None:
    a, b = np.c_[_reach(150), _reach(150)], np.c_[_reach(220), -_reach(220)]
    ragged = np.empty(2, dtype=object)
    ragged[0], ragged[1] = a, b
    d = to_demonstrations(ragged, dt=0.01)
    assert d.n_demos == 2 and [tr.n_points for tr in d] == [150, 220]


@pytest.mark.parametrize("form", ["list", "single", "times", "trajectory"])
def test_complex_arrays_are_refused(form: str) -> None:
    x = np.c_[_reach(), _reach()]
    t = 0.01 * np.arange(x.shape[0])
    with pytest.raises(DemonstrationError, match="must be real numbers"):
        if form == "list":
            to_demonstrations([x.astype(complex)], dt=0.01)
        elif form == "single":
            to_demonstrations(x + 0j, dt=0.01)
        elif form == "times":
            to_demonstrations([x], t=[t + 0j])
        else:
            Trajectory(t, x + 1j, np.zeros_like(x))
    assert isinstance(Demonstrations.from_arrays([x], dt=0.01), Demonstrations)


# --- clock values as times --------------------------------------------------------------------
# A datetime64 array converted as plain numbers gives nanoseconds, and a model whose velocities
# are per nanosecond: every clock form must give the model the same data in seconds would.

STAMP0 = np.datetime64("2026-12-17T08:00:00.123456789", "ns")


def _two_reaches() -> tuple[list[np.ndarray], list[np.ndarray]]:
    xs = [np.c_[_reach(150), 0.5 * _reach(150)], np.c_[_reach(180), -0.4 * _reach(180)]]
    return xs, [0.01 * np.arange(x.shape[0]) for x in xs]


def _clock_forms(t: np.ndarray) -> dict[str, object]:
    ms = np.round(t * 1000).astype(np.int64)
    d0 = datetime.datetime(2026, 12, 17, 8, 0, 0, tzinfo=datetime.timezone.utc)
    return {
        "datetime64[ns]": STAMP0 + ms.astype("timedelta64[ms]"),
        "datetime64[ms]": np.datetime64("2026-12-17T08:00:00", "ms") + ms.astype("timedelta64[ms]"),
        "timedelta64[ms]": ms.astype("timedelta64[ms]"),
        "datetime objects": [d0 + datetime.timedelta(milliseconds=int(m)) for m in ms],
        "timedelta objects": [datetime.timedelta(milliseconds=int(m)) for m in ms],
    }


@pytest.mark.parametrize("form", list(_clock_forms(np.zeros(1))))
def test_clock_times_are_seconds(form: str) -> None:
    xs, ts = _two_reaches()
    stamps = [_clock_forms(t)[form] for t in ts]
    d = to_demonstrations(xs, t=stamps)
    for tr, t in zip(d, ts, strict=True):
        np.testing.assert_allclose(tr.times, t - t[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        d[0].velocities, to_demonstrations(xs, t=ts)[0].velocities, atol=1e-9
    )
    # one demonstration's stamps as a flat sequence
    one = to_demonstrations(xs[0], t=stamps[0])
    assert one.n_demos == 1
    np.testing.assert_allclose(one[0].times, ts[0], atol=1e-12)


def test_a_fit_on_datetime64_stamps_is_the_fit_in_seconds() -> None:
    from dsmotion.learners import make_learner

    xs, ts = _two_reaches()
    stamps = [_clock_forms(t)["datetime64[ns]"] for t in ts]
    a = make_learner("linear").fit(xs, t=stamps)
    b = make_learner("linear").fit(xs, t=ts)
    probe = np.array([[0.2, 0.1], [0.3, -0.1]])
    np.testing.assert_allclose(a.velocity_batch(probe), b.velocity_batch(probe), rtol=1e-9)
    # not the per-nanosecond model the plain int64 view would give
    assert np.linalg.norm(a.velocity_batch(probe)) > 0.1


def test_a_timedelta_dt_is_seconds() -> None:
    xs, _ = _two_reaches()
    ref = Demonstrations.from_arrays(xs, dt=0.01)
    for dt in (np.timedelta64(10, "ms"), datetime.timedelta(milliseconds=10)):
        d = Demonstrations.from_arrays(xs, dt=dt)
        np.testing.assert_allclose(d[1].times, ref[1].times, atol=1e-15)
        np.testing.assert_allclose(to_demonstrations(xs, dt=dt)[0].times, ref[0].times, atol=1e-15)
    with pytest.raises(InvalidInputError, match="dt must be a positive"):
        Demonstrations.from_arrays(xs, dt=np.timedelta64("NaT"))
    with pytest.raises(InvalidInputError, match="dt must be a positive"):
        Demonstrations.from_arrays(xs, dt=datetime.timedelta(0))


def test_bad_clock_times_are_refused_by_name() -> None:
    xs, ts = _two_reaches()
    stamps = _clock_forms(ts[0])["datetime64[ns]"].copy()
    stamps[7] = np.datetime64("NaT")
    with pytest.raises(
        DemonstrationError, match=r"'demo_0'.*missing stamp \(NaT, first at point 7\)"
    ):
        to_demonstrations([xs[0]], t=[stamps])
    aware = _clock_forms(ts[0])["datetime objects"]
    naive = [v.replace(tzinfo=None) for v in aware]
    with pytest.raises(DemonstrationError, match="cannot be read as seconds"):
        to_demonstrations([xs[0]], t=[aware[:1] + naive[1:]])
    mixed = [datetime.timedelta(seconds=0.0)] + [float(v) for v in ts[0][1:]]
    with pytest.raises(DemonstrationError, match="cannot be read as seconds"):
        to_demonstrations([xs[0]], t=[mixed])
    # a repeated stamp is the usual strictly-increasing error, in seconds
    rep = _clock_forms(ts[0])["datetime64[ns]"].copy()
    rep[5] = rep[4]
    with pytest.raises(DemonstrationError, match=r"strictly increasing \(t\[4\] = 0.04"):
        Trajectory(rep, xs[0], np.zeros_like(xs[0]))


def test_an_npz_with_datetime64_times_loads_in_seconds(tmp_path) -> None:
    from dsmotion.data.io import load_npz

    xs, ts = _two_reaches()
    p = tmp_path / "stamps.npz"
    np.savez(
        p,
        positions_0=xs[0],
        positions_1=xs[1],
        times_0=_clock_forms(ts[0])["datetime64[ns]"],
        times_1=_clock_forms(ts[1])["timedelta64[ms]"],
    )
    d = load_npz(p)
    np.testing.assert_allclose(d[0].times, ts[0], atol=1e-12)
    np.testing.assert_allclose(d[1].times, ts[1], atol=1e-12)
    q = tmp_path / "dt.npz"
    np.savez(q, positions_0=xs[0], dt=np.timedelta64(10, "ms"))
    np.testing.assert_allclose(load_npz(q)[0].times, ts[0], atol=1e-12)
    r = tmp_path / "bad.npz"
    np.savez(r, positions_0=_clock_forms(ts[0])["datetime64[ns]"][:, None], dt=0.01)
    with pytest.raises(DemonstrationError, match="unsupported dtype datetime64"):
        load_npz(r)


def test_clock_positions_are_refused() -> None:
    xs, ts = _two_reaches()
    with pytest.raises(DemonstrationError, match="positions must be numbers, got timedelta64"):
        Trajectory(ts[0], np.c_[xs[0][:, 0].astype("timedelta64[ms]")], np.zeros_like(xs[0][:, :1]))


def test_times_out_of_order_say_how_many_and_why() -> None:
    xs, ts = _two_reaches()
    bursts = np.floor(np.arange(150) / 4) * 0.04  # receive stamps: four samples per 40 ms
    with pytest.raises(DemonstrationError, match=r"112 of 150 stamps repeat the one before"):
        to_demonstrations([xs[0]], t=[bursts])
    swapped = ts[0].copy()
    swapped[[70, 71]] = swapped[[71, 70]]
    with pytest.raises(DemonstrationError, match=r"t\[70\] = 0.71.*1 go back in time.*sort"):
        to_demonstrations([xs[0]], t=[swapped])
    coarse = (1.7e9 + ts[0]).astype(np.float32)  # float32 epoch seconds: all one value
    with pytest.raises(DemonstrationError, match="149 of 150 stamps repeat.*float32"):
        to_demonstrations([xs[0]], t=[coarse])


def _ends_error(xs: list[np.ndarray]) -> str:
    with pytest.raises(DemonstrationError, match="from the goal") as info:
        Demonstrations.from_arrays(xs, dt=0.01)
    return str(info.value)


def test_an_end_away_from_the_others_names_the_likely_cause() -> None:
    xs, ts = _two_reaches()
    third = np.c_[0.8 * _reach(160), 0.3 * _reach(160)]
    # a time column passed as a position (the demonstrations have different durations)
    timed = [np.c_[t, x] for t, x in zip([*ts, 0.01 * np.arange(160)], [*xs, third], strict=True)]
    assert "coordinate 0 steps up like a clock" in _ends_error(timed)
    # one demonstration in mm, the others in m
    goal = np.array([0.4, 0.25])
    in_m = [x + goal for x in [*xs, third]]
    msg = _ends_error([in_m[0], in_m[1], 1000 * in_m[2]])
    assert "ends at 1000x the other ends" in msg and "another unit" in msg
    # a quaternion whose sign flipped half-way
    q = np.tile([0.0, 0.8, 0.6, 0.0], (150, 1))
    poses = [np.c_[x[:150], q] for x in [*xs, third]]
    poses[1] = poses[1].copy()
    poses[1][80:, 2:] *= -1
    assert "coordinates [3, 4] end at the other ends' negatives" in _ends_error(poses)
    # an end that is just far: no guess
    far = [in_m[0], in_m[1], in_m[2] + [0.3, -0.2]]
    msg = _ends_error(far)
    assert not any(h in msg for h in ("time column", "another unit", "sign flip")), msg


def test_a_unit_is_named_only_for_a_unit_factor() -> None:
    from dsmotion.data._checks import unit_factor

    assert unit_factor([1000.0, 1001.0, 999.5]) == 1000.0
    assert unit_factor([0.0254 * 1.01]) == pytest.approx(0.0254)
    assert unit_factor([0.001, 0.0011]) is None  # 10 % apart: no one factor
    assert unit_factor([3.3e-5]) is None  # an end near the origin is not a unit
    assert unit_factor([]) is None and unit_factor([np.nan]) is None
    # ends 2 cm apart along x, one at the origin: far, with no guess of a unit
    xs = [np.c_[0.3 * _reach(150) + 0.02 * k, 0.2 * _reach(150)] for k in range(3)]
    msg = _ends_error(xs)
    assert "another unit" not in msg and "x the other ends" not in msg, msg


def test_a_monotone_reach_is_not_taken_for_a_time_column() -> None:
    # straight reaches along +x, without rests: x rises at every sample, at a bell-shaped speed
    xs = [np.c_[0.5 - _reach(150) - 0.1 * k, 0.05 * k * _reach(150)] for k in range(3)]
    xs[2] = xs[2] + [0.2, 0.0]  # one ends far: a real disagreement
    assert "clock" not in _ends_error(xs)


def test_a_mirrored_axis_is_not_called_a_quaternion() -> None:
    goal = np.array([0.4, 0.25])
    xs = [np.c_[0.3 * _reach(150), 0.2 * _reach(150)] + goal for _ in range(3)]
    xs[2] = xs[2] * [-1.0, 1.0]  # x recorded in a mirrored frame
    msg = _ends_error(xs)
    assert "mirrored" in msg and "quaternion" not in msg, msg


def test_a_goal_given_in_another_unit_is_named() -> None:
    xs, ts = _two_reaches()
    goal = np.array([0.4, 0.25])
    in_m = [x + goal for x in xs]
    with pytest.raises(DemonstrationError, match=r"the goal is 1000x the demonstrations' ends"):
        Demonstrations.from_arrays(in_m, dt=0.01, goal=1000 * goal)
    with pytest.raises(DemonstrationError) as info:
        Demonstrations.from_arrays(in_m, dt=0.01, goal=goal + [0.3, 0.0])
    assert "another unit" not in str(info.value)


def test_times_as_a_column_or_as_columns() -> None:
    xs, ts = _two_reaches()
    ref = to_demonstrations(xs[0], t=ts[0])
    for shaped in (ts[0][:, None], ts[0][None, :]):  # np.loadtxt's column, a row
        np.testing.assert_array_equal(to_demonstrations(xs[0], t=shaped)[0].times, ref[0].times)
    same = [xs[0], 1.1 * xs[0]]
    with pytest.raises(InvalidInputError, match=r"shape \(150, 2\) for 2 demonstration.*t\.T"):
        to_demonstrations(same, t=np.c_[ts[0], ts[0]])
    assert to_demonstrations(same, t=np.c_[ts[0], ts[0]].T).n_demos == 2
