"""The core's batch integration kernels (``_core.integrate_rk4_to_goal``,
``_core.integrate_dp_arrivals``) against the NumPy reference implementations they replace in
``dsmotion.learners._convergence`` (``reach_goal``, ``arrivals``): the same verdicts, samples,
arrival times, distances and speeds to 1e-10, on fitted SEDS, diffeo and LMDS models and linear
ones, 2-D and 3-D, with one step for all rows and one per row; and the same typed error for a
field that overflows."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import numpy as np
import pytest

from dsmotion import _core
from dsmotion.core import LinearDS, SpeedLimitedDS
from dsmotion.data import Demonstrations
from dsmotion.data.lasa import load_lasa
from dsmotion.errors import InvalidInputError
from dsmotion.learners import _convergence as conv
from dsmotion.learners import acceptance, make_learner
from dsmotion.learners._prepare import data_scale
from dsmotion.learners.acceptance import (
    _integrate,
    _Unit,
    _unit_demos,
    check_acceptance,
    motion_durations,
)
from dsmotion.learners.seds.frame import _demo_reach

RTOL = 1e-10


@pytest.fixture(autouse=True)
def _x_space_kernels(monkeypatch):
    """These are the ``x``-space kernels' parity tests: chain models too go through them here
    (the latent kernels are compared with them in ``tests/test_latent.py``)."""
    monkeypatch.setattr(conv, "USE_LATENT", False)


def reach3d(n: int = 3) -> Demonstrations:
    """Minimum-jerk 3-D reaches to the origin with a sideways bump, 1.5 s at 100 Hz."""
    t = np.arange(0.0, 1.5 + 1e-9, 0.01)
    tau = t / 1.5
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    bump = np.sin(np.pi * s) ** 2
    pos = []
    for i in range(n):
        x0 = np.array([0.4 + 0.05 * i, 0.3 - 0.04 * i, 0.2 + 0.02 * i])
        P = np.outer(1 - s, x0)
        P[:, 2] += 0.08 * bump
        pos.append(P)
    return Demonstrations.from_arrays(pos, times_list=[t] * n, goal=np.zeros(3))


def _fit(method: str, demos, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return make_learner(method, **options).fit(demos)


@pytest.fixture(scope="module")
def cases():
    """(name, model, demos): fitted models (speed-limited and their bases) and linear ones."""
    angle = load_lasa("Angle")
    angle = Demonstrations(
        [
            tr.replace(
                positions=tr.positions[::4], velocities=tr.velocities[::4], times=tr.times[::4]
            )
            for tr in angle
        ],
        goal=angle.goal,
    )
    d3 = reach3d()
    out = []
    for method in ("seds", "diffeo", "lmds"):
        for name, demos in (("2d", angle), ("3d", d3)):
            model = _fit(method, demos)
            out.append((f"{method}-{name}", model, demos))
            if isinstance(model, SpeedLimitedDS):
                out.append((f"{method}-{name}-base", model.base, demos))
    A2 = np.array([[-2.0, 1.5], [-1.0, -1.0]])
    out.append(("linear-2d", LinearDS(A2 * 0.05, angle.goal), angle))
    A3 = np.array([[-3.0, 1.0, 0.0], [-1.0, -2.0, 0.5], [0.0, -0.5, -1.0]])
    out.append(("linear-3d", LinearDS(A3, np.zeros(3)), d3))
    return out


def _starts(demos, n=24, seed=0):
    rng = np.random.default_rng(seed)
    return np.vstack([demos.starts(), conv.box_starts(demos, n, rng, n_faces=8)])


def _close(a, b, scale=1.0):
    np.testing.assert_allclose(a, b, rtol=RTOL, atol=RTOL * scale)


class _RowByRow:
    """``model`` with its batch evaluated one row at a time through the single-point path.

    The kernels integrate row by row through that path; the core's batch kernel for SEDS in
    d = 2, 3 uses its own vectorised e^z, within 1 ulp of libm's (2dfd21a), and an adaptive step
    sequence turns such a difference into ~1e-7 of the landing point inside the goal ball.  The
    NumPy reference evaluated this way takes the same arithmetic, so the comparison stays at 1e-10.
    """

    def __init__(self, model):
        self._model = model

    def velocity_batch(self, X):
        X = np.asarray(X, dtype=np.float64)
        return np.array([self._model.velocity(x) for x in X]).reshape(X.shape)

    def __getattr__(self, name):
        return getattr(self._model, name)


@pytest.mark.parametrize("per_row", [False, True])
def test_reach_goal_matches_the_numpy_path(cases, per_row):
    outcomes = set()
    for name, model, demos in cases:
        X = _starts(demos)
        scale = data_scale(demos)
        T = float(motion_durations(demos).min())
        # a short horizon, so that some rows arrive and some do not
        dt = T / 200 * (1.0 + 0.5 * np.linspace(0.0, 1.0, len(X))) if per_row else T / 200
        tol = 0.01 * scale
        r_np, s_np = conv._reach_goal_numpy(model, X, demos.goal, tol, dt, 300, n_samples=8)
        r_k, s_k = conv.reach_goal(model, X, demos.goal, tol, dt, 300, n_samples=8)
        assert r_k.dtype == bool and s_k.shape == s_np.shape, name
        np.testing.assert_array_equal(r_k, r_np, err_msg=name)
        _close(s_k, s_np, scale)
        outcomes |= set(r_np.tolist())
    assert outcomes == {True, False}


def test_reach_goal_sample_recording_and_padding():
    model = LinearDS(-0.5 * np.eye(2), np.zeros(2))
    X = np.array([[1.0, 0.0], [0.0, 0.001], [2.0, -1.0]])
    for n_steps, n_samples in [(4, 8), (10, 3), (0, 2), (7, 7)]:
        r_np, s_np = conv._reach_goal_numpy(model, X, np.zeros(2), 0.01, 0.1, n_steps, n_samples)
        r_k, s_k = conv.reach_goal(model, X, np.zeros(2), 0.01, 0.1, n_steps, n_samples)
        np.testing.assert_array_equal(r_k, r_np)
        assert s_k.shape == (2, n_samples, 2)
        _close(s_k, s_np)
    # nothing failed: an empty (0, n_samples, d) array, as before
    r, s = conv.reach_goal(model, X[1:2], np.zeros(2), 0.01, 0.1, 5)
    assert r.tolist() == [True] and s.shape == (0, 8, 2)


def test_demo_reach_is_one_call_per_start(cases):
    for name, model, demos in cases[:4]:
        X = demos.starts()
        dts = motion_durations(demos) / 400.0
        tol = 0.01 * data_scale(demos)
        want_r, want_s = [], []
        for x0, dt in zip(X, dts):
            r, s = conv._reach_goal_numpy(model, x0[None], demos.goal, tol, float(dt), 800)
            want_r.append(bool(r[0]))
            want_s.append(s)
        r, s = _demo_reach(model, X, dts, demos.goal, tol)
        np.testing.assert_array_equal(r, want_r, err_msg=name)
        _close(s, np.concatenate(want_s), data_scale(demos))


def test_arrivals_match_the_numpy_path(cases):
    outcomes = set()
    for name, model, demos in cases:
        goal, L = np.asarray(demos.goal, float), data_scale(demos)
        unit = _Unit(model, goal, L)
        assert unit.core_frame() is not None
        zd = _unit_demos(demos, goal, L)
        durations = motion_durations(demos)
        X = (_starts(demos, seed=1) - goal) / L
        X = X[np.linalg.norm(X, axis=1) > 0.01]
        # the demo starts get their full horizon, the random ones a short one (some miss it)
        hz = np.r_[2.0 * durations, np.full(len(X) - demos.n_demos, 0.3 * durations.max())]
        lo, hi = zd.bounding_box()
        box = (1.5 * lo, 1.5 * hi)
        dt = float(durations.min()) / 40
        rows = _Unit(_RowByRow(model), goal, L)
        ref = conv._arrivals_numpy(rows, X, np.zeros(demos.dim), 0.01, hz, dt, speed_box=box)
        got = conv.arrivals(unit, X, np.zeros(demos.dim), 0.01, hz, dt, speed_box=box)
        np.testing.assert_array_equal(np.isnan(got[0]), np.isnan(ref[0]), err_msg=name)
        _close(got[0], ref[0])
        _close(got[1], ref[1])
        _close(got[2], ref[2])
        _close(got[3], ref[3])
        outcomes |= set(np.isfinite(ref[0]).tolist())
        # without the box: the same times and distances, and no speed
        t2, f2 = conv.arrivals(unit, X, np.zeros(demos.dim), 0.01, hz, dt)
        np.testing.assert_array_equal(t2, got[0])
        np.testing.assert_array_equal(f2, got[1])
    assert outcomes == {True, False}


def test_the_acceptance_check_is_unchanged(cases, monkeypatch):
    # the speed sample taken on both paths (the speed-limit certificate applies to core models only)
    monkeypatch.setattr(acceptance, "USE_SPEED_BOUND", False)
    for name, model, demos in cases:
        new = check_acceptance(model, demos)
        monkeypatch.setattr(conv, "USE_CORE", False)
        old = check_acceptance(_RowByRow(model), demos)
        monkeypatch.setattr(conv, "USE_CORE", True)
        assert new.accepted == old.accepted and new.failures == old.failures, name
        assert new.convergence_rate == old.convergence_rate, name
        a = [np.nan if t is None else t for t in new.arrival_times]
        b = [np.nan if t is None else t for t in old.arrival_times]
        _close(a, b)
        _close(new.final_distances, old.final_distances, data_scale(demos))
        _close(new.peak_speed_ratio, old.peak_speed_ratio)


def test_python_fields_take_the_numpy_path():
    class Field:
        def velocity_batch(self, X):
            return -np.asarray(X)

    assert conv._core_frame(Field()) is None
    assert _Unit(Field(), np.zeros(2), 1.0).core_frame() is None
    r, s = conv.reach_goal(Field(), np.array([[1.0, 0.0]]), np.zeros(2), 0.01, 0.05, 200)
    assert r.tolist() == [True]


def _overflowing():
    """A stiff linear field integrated with a step far past RK4's stability limit: the state
    grows ~10⁶× per step until the velocity overflows."""
    return LinearDS(-100.0 * np.eye(2), np.zeros(2))


def test_a_field_that_overflows_raises_the_same_error():
    model = _overflowing()
    X = np.array([[0.001, 0.0], [1.0, 1.0]])
    with pytest.raises(InvalidInputError):
        conv._reach_goal_numpy(model, X, np.zeros(2), 1e-6, 1.0, 200)
    with pytest.raises(InvalidInputError, match=r"starts\[0\].*at step"):
        conv.reach_goal(model, X, np.zeros(2), 1e-6, 1.0, 200)
    hz = np.array([1e4, 1e4])
    with pytest.raises(InvalidInputError):
        conv._arrivals_numpy(model, X, np.zeros(2), 1e-6, hz, 64.0)
    with pytest.raises(InvalidInputError, match=r"starts\[0\]"):
        conv.arrivals(model, X, np.zeros(2), 1e-6, hz, 64.0)


def test_bad_arguments_are_typed_errors():
    model = LinearDS(-np.eye(2), np.zeros(2))
    X = np.ones((3, 2))
    with pytest.raises(InvalidInputError, match="starts"):
        _core.integrate_rk4_to_goal(model, np.ones((3, 3)), np.zeros(2), 0.01, 0.1, 10)
    with pytest.raises(InvalidInputError, match="dt"):
        _core.integrate_rk4_to_goal(model, X, np.zeros(2), 0.01, np.ones(2), 10)
    with pytest.raises(InvalidInputError, match="goal"):
        _core.integrate_rk4_to_goal(model, X, np.zeros(3), 0.01, 0.1, 10)
    with pytest.raises(InvalidInputError, match="n_steps"):
        _core.integrate_rk4_to_goal(model, X, np.zeros(2), 0.01, 0.1, -1)
    with pytest.raises(InvalidInputError, match="n_samples"):
        _core.integrate_rk4_to_goal(model, X, np.zeros(2), 0.01, 0.1, 10, 0)
    with pytest.raises(InvalidInputError, match="model"):
        _core.integrate_rk4_to_goal(object(), X, np.zeros(2), 0.01, 0.1, 10)
    with pytest.raises(InvalidInputError, match="horizons"):
        _core.integrate_dp_arrivals(model, X, np.zeros(2), 0.01, np.ones(2), 0.1)
    with pytest.raises(InvalidInputError, match="scale"):
        _core.integrate_dp_arrivals(
            model, X, np.zeros(2), 0.01, np.ones(3), 0.1, centre=np.zeros(2), scale=0.0
        )
    for dt in (0.0, -0.1, np.array([0.1, -0.1, 0.1])):
        with pytest.raises(InvalidInputError, match=r"dt.*must be positive"):
            _core.integrate_rk4_to_goal(model, X, np.zeros(2), 0.01, dt, 10)
    for scale in (0.0, -1.0, np.nan):
        with pytest.raises(InvalidInputError, match="scale"):
            _core.integrate_rk4_to_goal(model, X, np.zeros(2), 0.01, 0.1, 10, scale=scale)
    # non-contiguous and integer inputs are read as float64
    Xf = np.asfortranarray(np.array([[1, 0], [0, 2]]))
    r, _ = _core.integrate_rk4_to_goal(model, Xf, [0, 0], 0.01, 0.1, 100)
    r2, _ = conv._reach_goal_numpy(model, Xf.astype(float), np.zeros(2), 0.01, 0.1, 100)
    np.testing.assert_array_equal(r, r2)


def test_the_fixed_integration_check_of_the_acceptance_run(cases, monkeypatch):
    """`_integrate` (criteria 1 and 2) through both paths: the same random starts, times and
    speeds, on the check's own configuration."""
    name, model, demos = cases[0]
    goal, L = np.asarray(demos.goal, float), data_scale(demos)
    unit, zd = _Unit(model, goal, L), _unit_demos(demos, goal, L)
    durations = motion_durations(demos)
    lo, hi = zd.bounding_box()
    a = _integrate(unit, zd, durations, np.random.default_rng(0), (2 * lo, 2 * hi))
    monkeypatch.setattr(conv, "USE_CORE", False)
    b = _integrate(unit, zd, durations, np.random.default_rng(0), (2 * lo, 2 * hi))
    np.testing.assert_array_equal(a.randoms, b.randoms)
    _close(a.times, b.times)
    _close(a.final, b.final)
    _close(a.vmax, b.vmax)


_THREADS_SCRIPT = """
import sys, numpy as np
from dsmotion import _core
m = _core.model_from_json(open(sys.argv[1]).read())
a = np.load(sys.argv[2])
r, s = _core.integrate_rk4_to_goal(m, a["X"], a["goal"], float(a["tol"]), float(a["dt"]), 300)
t, f, v, at, n = _core.integrate_dp_arrivals(
    m, a["X"], a["goal"], float(a["tol"]), a["hz"], float(a["dt"]), speed_box=(a["lo"], a["hi"])
)
np.savez(sys.argv[3], r=r, s=s, t=t, f=f, v=v, at=at, n=n)
"""


def test_one_thread_gives_the_same_results_as_two(cases, tmp_path):
    """The rows are handed to threads one at a time: on one thread (DSMOTION_NUM_THREADS=1, a
    fresh process) every output is bit for bit the same."""
    name, model, demos = cases[0]
    X = _starts(demos, n=200, seed=3)
    goal = np.asarray(demos.goal, float)
    tol, dt = 0.01 * data_scale(demos), float(motion_durations(demos).min()) / 300
    hz = np.full(len(X), 300 * dt)
    lo, hi = demos.bounding_box()
    (tmp_path / "m.json").write_text(model.to_json())
    np.savez(tmp_path / "a.npz", X=X, goal=goal, tol=tol, dt=dt, hz=hz, lo=lo, hi=hi)
    env = {**os.environ, "DSMOTION_NUM_THREADS": "1"}
    args = [tmp_path / "m.json", tmp_path / "a.npz", tmp_path / "out.npz"]
    subprocess.run([sys.executable, "-c", _THREADS_SCRIPT, *map(str, args)], env=env, check=True)
    one = np.load(tmp_path / "out.npz")
    r, s = _core.integrate_rk4_to_goal(model, X, goal, tol, dt, 300)
    t, f, v, at, n = _core.integrate_dp_arrivals(model, X, goal, tol, hz, dt, speed_box=(lo, hi))
    for key, val in dict(r=r, s=s, t=t, f=f, v=v, at=at, n=n).items():
        np.testing.assert_array_equal(one[key], val, err_msg=key)
    assert r.any() and not r.all()
