"""Work the heuristic diffeo fit and the acceptance check no longer repeat (same results).

* The bounding boxes: the check maps the data's box into its units of the data instead of
  searching the mapped positions again (``acceptance._unit_sets``, ``_box.KnownBox``), and the diffeo learner maps the
  prepared data's box to the normalised data (``curves.normalised_box``) for the scaling S and the
  speed model instead of searching it twice more. Exact because every map is monotone.
* ``Learner._get_param_names`` reads the constructor's signature once per class.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from dsmotion.data import load_lasa
from dsmotion.data.demonstrations import Demonstrations, Trajectory
from dsmotion.learners import make_learner
from dsmotion.learners._base import Learner
from dsmotion.learners._box import KnownBox
from dsmotion.learners._prepare import data_scale, prepare
from dsmotion.learners.acceptance import (
    _integrate,
    _Unit,
    _unit_demos,
    _unit_sets,
    motion_durations,
)
from dsmotion.learners.diffeo import curves
from dsmotion.learners.diffeo.curves import data_size, denoised, normalised, normalised_box


def _same(a, b):
    """Equal arrays, the signs of zeros included."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(np.signbit(a), np.signbit(b))


def _random_sets():
    """LASA shapes, and random sets with awkward units, offsets and exact goal coordinates."""
    for name in ("Angle", "GShape", "Multi_Models_2"):
        yield load_lasa(name)
    rng = np.random.default_rng(7)
    for unit in (1e-200, 1e-3, 1.0, 7.3, 1e200):
        for d in (1, 2, 3):
            goal = rng.normal(size=d) * unit
            trs = []
            for i in range(3):
                n = int(rng.integers(20, 300))
                x = np.cumsum(rng.normal(size=(n, d)), axis=0) * unit
                x += goal - x[-1]
                x[rng.integers(0, n, 3)] = goal  # points exactly at the goal: zeros after mapping
                t = np.linspace(0.0, 1.0 + i, n)
                trs.append(Trajectory(t, x, np.gradient(x, t, axis=0), f"r{i}"))
            yield Demonstrations(trs, goal=goal, goal_tolerance=np.inf)


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
@pytest.mark.parametrize("k", range(18))
def test_mapped_boxes_are_the_searched_ones(k):
    demos = list(_random_sets())[k]
    goal = np.asarray(demos.goal, dtype=np.float64)
    lo, hi = demos.bounding_box()
    L = data_scale(demos)
    # the acceptance check's units of the data
    zd = _unit_demos(demos, goal, L)
    zdemos, boxed, _ = _unit_sets(demos, lo, hi, goal, L)
    # mapped where no start moved (every LASA set), else searched: the box of zdemos either way
    assert isinstance(boxed, KnownBox) == np.array_equal(zdemos.starts(), zd.starts())
    assert isinstance(boxed, KnownBox) or k >= 3
    for got, want in zip(boxed.bounding_box(), zdemos.bounding_box()):
        np.testing.assert_array_equal(got, want)
    # the learner's normalised data (quantized to 2^-20)
    nd = normalised(demos, goal, L)
    for got, want in zip(normalised_box(nd, nd, (lo, hi), goal, L), nd.bounding_box()):
        np.testing.assert_array_equal(got, want)
    zero = np.zeros(demos.dim)
    for scaling in ("per_dimension", "uniform", "none"):
        _same(data_size(nd, zero, scaling, nd.bounding_box()), data_size(nd, zero, scaling))


def test_a_smoothed_set_has_its_box_searched():
    """denoised() replaced a demonstration: the box is that of the smoothed data, not mapped."""
    demos = load_lasa("Angle")
    rng = np.random.default_rng(3)
    trs = []
    for tr in demos:
        e = rng.normal(scale=2.0, size=tr.positions.shape)
        e[-1] = 0.0  # the ends stay at the goal
        trs.append(tr.replace(positions=tr.positions + e))
    noisy = Demonstrations(trs, goal=demos.goal, goal_tolerance=np.inf)
    prepared = prepare(noisy)
    goal = np.asarray(prepared.goal, dtype=np.float64)
    box, L = prepared.bounding_box(), data_scale(prepared)
    nd = normalised(prepared, goal, L)
    dn = denoised(nd)
    assert any(a is not b for a, b in zip(dn, nd)), "the noise must be above NOISE_FRACTION"
    got = normalised_box(dn, nd, box, goal, L)
    for g, w in zip(got, dn.bounding_box()):
        np.testing.assert_array_equal(g, w)
    mapped = normalised_box(nd, nd, box, goal, L)
    assert not all(np.array_equal(g, m) for g, m in zip(got, mapped))


def test_the_check_integrates_the_same_rows_with_the_mapped_box():
    """_integrate with the mapped box and with the box searched: the same random starts and
    the same rollouts, bit for bit."""
    demos = load_lasa("CShape")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = make_learner("diffeo").fit(demos)
    goal, L = np.asarray(demos.goal, dtype=np.float64), data_scale(demos)
    lo, hi = demos.bounding_box()
    unit, zd = _Unit(model, goal, L), _unit_demos(demos, goal, L)
    durations = motion_durations(demos)
    _, boxed, sbox = _unit_sets(demos, lo, hi, goal, L)
    for got, want in zip(boxed.bounding_box(), zd.bounding_box()):
        np.testing.assert_array_equal(got, want)
    a = _integrate(unit, boxed, durations, np.random.default_rng(0), sbox)
    b = _integrate(unit, zd, durations, np.random.default_rng(0), sbox)
    for f in ("randoms", "times", "final", "horizons", "ends"):
        _same(getattr(a, f), getattr(b, f))
    assert a.vmax == b.vmax


def test_the_fit_does_not_search_the_same_box_twice(monkeypatch):
    """One search of the prepared data's box by the learner and one of the given data's by the
    check; the other boxes of the fit are mapped from them."""
    calls = []
    real = Demonstrations.bounding_box

    def counting(self):
        calls.append(self.n_demos)
        return real(self)

    monkeypatch.setattr(Demonstrations, "bounding_box", counting)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        make_learner("diffeo").fit(load_lasa("Sshape"))
    assert len(calls) == 2


def test_the_speed_model_and_the_scaling_use_the_box_given(monkeypatch):
    """The box handed over is the one used (a wrong box gives another scaling)."""
    demos = normalised(load_lasa("JShape"), np.zeros(2), 1.0)
    lo, hi = demos.bounding_box()
    zero = np.zeros(2)
    assert not np.array_equal(
        data_size(demos, zero, "per_dimension", (2 * lo, 2 * hi)),
        data_size(demos, zero, "per_dimension"),
    )
    monkeypatch.setattr(Demonstrations, "bounding_box", lambda self: pytest.fail("searched again"))
    curves.mean_curve(demos, zero, 50, "arc_length", "arc_length", "per_dimension", box=(lo, hi))


def test_parameter_names_are_read_once_and_stay_a_fresh_list():
    a = make_learner("diffeo")
    names = a._get_param_names()
    names.append("not_a_parameter")
    assert "not_a_parameter" not in a._get_param_names()
    assert list(a.get_params()) == a._get_param_names()

    class Own(Learner):
        def __init__(self, alpha=1.0):
            self.alpha = alpha

    assert Own._get_param_names() == ["alpha"]

    def other(self, beta=2.0):
        self.beta = beta

    Own.__init__ = other  # a replaced constructor is read again
    assert Own._get_param_names() == ["beta"]

    class Bad(Learner):
        def __init__(self, *args):
            pass

    for _ in range(2):
        with pytest.raises(TypeError, match="must not take"):
            Bad._get_param_names()


def test_the_rest_trimmings_extent_is_numpys_ptp():
    """_keep_approach takes the extent once; it is the largest np.ptp over axis 0, as before."""
    from dsmotion.data import preprocess

    demos = load_lasa("Angle")
    calls = []
    real = np.ptp

    def counting(a, *args, **kwargs):
        calls.append(a.shape)
        return real(a, *args, **kwargs)

    lo_hi = [preprocess._moving_part(tr, None, 0.05, 0.2, 0.1) for tr in demos]
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(preprocess.np, "ptp", counting)
        again = [preprocess._moving_part(tr, None, 0.05, 0.2, 0.1) for tr in demos]
    assert again == lo_hi
    assert len(calls) <= len(demos)


@pytest.mark.parametrize("mode", ["time", "arc_length"])
def test_the_mean_curves_paths_are_resamples(mode):
    """resampled_paths gives resample's times and positions bit for bit (without the velocities
    and the set), so the mean curve is unchanged."""
    from dsmotion.data.preprocess import resample, resampled_paths

    for name in ("Angle", "heee", "Multi_Models_3"):
        demos = load_lasa(name)
        for n in (2, 17, 300, 2500):
            rs, rp = resample(demos, n, mode=mode), resampled_paths(demos, n, mode=mode)
            assert len(rs) == len(rp)
            for tr, (t, x) in zip(rs, rp):
                _same(tr.times, t)
                _same(tr.positions, x)


def test_a_moved_rest_start_has_its_box_searched():
    """A recording that begins at rest starts the checks from its resting samples' mean: when
    that moves an extreme first sample, the set's box is searched, not the data's mapped."""
    rng = np.random.default_rng(5)
    t = np.linspace(0.0, 2.0, 400)
    s = np.clip((t - 0.5) / 1.5, 0.0, 1.0)
    s = 10 * s**3 - 15 * s**4 + 6 * s**5  # rests for 0.5 s, then a minimum-jerk reach
    trs = []
    for i in range(3):
        x = np.column_stack([-(1.0 + 0.1 * i) * (1.0 - s), 0.4 * np.sin(np.pi * s)])
        x[:100] += rng.normal(scale=1e-4, size=(100, 2))  # the rest, 0.5 s
        x[0, 0] = x[:100, 0].min() - 1e-4  # the first sample is the extreme
        x[-1] = 0.0
        trs.append(Trajectory(t, x, np.gradient(x, t, axis=0), f"r{i}"))
    demos = Demonstrations(trs, goal=np.zeros(2), goal_tolerance=np.inf)
    goal, L = np.zeros(2), data_scale(demos)
    lo, hi = demos.bounding_box()
    zdemos, boxed, _ = _unit_sets(demos, lo, hi, goal, L)
    assert not np.array_equal(zdemos.starts(), _unit_demos(demos, goal, L).starts())
    assert boxed is zdemos
    assert zdemos.bounding_box()[0][0] > ((lo - goal) / L)[0]
