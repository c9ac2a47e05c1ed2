"""The one-call controller step (``dsmotion._core.ControllerKernel``) against its Python twin.

The kernel computes the DS command (soft start, speed cap), the orientation hold and the damped
least-squares IK of ``DifferentialIK.solver`` in one core call; the two sum the IK's products in
another order, so they agree to rounding (checked at 1e-10), not bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

import dsmotion
from dsmotion.errors import InvalidInputError, InvalidParameterError

pytest.importorskip("pinocchio")

from dsmotion.robot.kinematics import DifferentialIK, PandaKinematics
from dsmotion.robot.loop import controller as C
from dsmotion.robot.loop.config import ControllerConfig
from dsmotion.robot.loop.recording import RowViews, column_slice
from dsmotion.robot.panda import Q_HOME, build_panda

OFFSETS = (
    column_slice("q").start,
    RowViews.index("x"),
    RowViews.index("ox"),
    RowViews.index("vx"),
    column_slice("qd_ik").start,
)


@pytest.fixture(scope="module")
def setup():
    panda = build_panda()
    return panda, PandaKinematics(panda), DifferentialIK()


def kernel(model, ik, vmax=5.0, vcap=1.0):
    k = ik.dls_constants()
    return dsmotion._core.ControllerKernel(
        model, k["lo"], k["hi"], k["kl"], k["k_q"], k["damping2"], k["inv_vmax"], k["vmin2"],
        ik.orientation_gain, vmax, vcap, OFFSETS,
    )  # fmt: skip


def python_step(model, ik, rows, J, s, vcap):
    v = model.velocity(rows.x) * s
    n = np.linalg.norm(v)
    if n > vcap:
        v *= vcap / n
    rows.v3[:] = v
    rows.w3[:] = rows.oerr * ik.orientation_gain
    out = np.zeros(7)
    ik.solver()(J, rows.q, rows.task, out)
    return out


@pytest.mark.parametrize("seed", range(6))
def test_kernel_matches_the_python_step(setup, seed):
    _, kin, ik = setup
    rng = np.random.default_rng(seed)
    goal = kin.fk(Q_HOME)[0] + rng.normal(0, 0.1, 3)
    model = dsmotion.LinearDS(-rng.uniform(0.5, 3) * np.eye(3), goal)
    kern = kernel(model, ik, vcap=0.3)
    for _ in range(50):
        rows = RowViews()
        rows.q[:] = Q_HOME + rng.normal(0, 0.6, 7)  # some beyond the limit margin
        J = kin.jacobian(rows.q)
        rows.x[:] = goal + rng.normal(0, 0.3, 3)
        rows.oerr[:] = rng.normal(0, 0.2, 3)
        s = float(rng.uniform(0, 1))
        kp = ik.dls_constants()["kp_rest"]
        assert kern.step(rows.row, J, kp, s) is True
        got_task, got = rows.task.copy(), rows.qd_ik.copy()
        ref_rows = RowViews()
        ref_rows.row[:] = rows.row
        want = python_step(model, ik, ref_rows, np.asarray(J), s, 0.3)
        np.testing.assert_allclose(got_task, ref_rows.task, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)


def test_bad_velocity_and_model_errors(setup):
    _, _, ik = setup
    model = dsmotion.LinearDS(-1e3 * np.eye(3), np.zeros(3))
    kern = kernel(model, ik, vmax=5.0)
    rows = RowViews()
    rows.q[:] = Q_HOME
    rows.x[:] = [1.0, 0.0, 0.0]  # speed 1e3 > max_model_speed
    J = np.zeros((6, 7))
    assert kern.step(rows.row, J, ik.dls_constants()["kp_rest"], 1.0) is False
    np.testing.assert_array_equal(rows.v3, [-1e3, 0.0, 0.0])  # the raw velocity, for the message
    assert not rows.qd_ik.any()
    rows.x[0] = np.nan
    with pytest.raises(InvalidInputError, match="`x`"):
        kern.step(rows.row, J, ik.dls_constants()["kp_rest"], 1.0)
    with pytest.raises(InvalidInputError, match="jac"):
        kern.step(rows.row, np.zeros((7, 6)), ik.dls_constants()["kp_rest"], 1.0)
    with pytest.raises(InvalidParameterError, match="damping2"):
        k = ik.dls_constants()
        dsmotion._core.ControllerKernel(
            model, k["lo"], k["hi"], k["kl"], k["k_q"], 0.0, k["inv_vmax"], k["vmin2"],
            1.0, 5.0, 1.0, OFFSETS,
        )  # fmt: skip


def test_loop_with_the_core_step_tracks_the_python_loop(setup, monkeypatch):
    from dsmotion.robot.loop import ControlLoop, LoopConfig

    panda, kin, _ = setup
    goal = kin.fk(Q_HOME)[0] + np.array([0.12, 0.22, -0.12])
    model = dsmotion.LinearDS(-2.0 * np.eye(3), goal)
    runs = []
    for flag in (False, True):
        monkeypatch.setattr(C, "CORE_TICK", flag)
        cfg = LoopConfig(stop_at_goal=False, keep_in_memory=True)
        runs.append(ControlLoop(panda, model, cfg).run(0.5))
    a, b = (r.recording.q for r in runs)
    assert a.shape == b.shape
    assert np.max(np.abs(a - b)) < 1e-12
    assert runs[0].stop_reason == runs[1].stop_reason


def test_core_step_only_for_the_ik_it_reproduces(setup, monkeypatch):

    _, _, ik = setup

    class Wrapper:  # a fault injector wrapping the IK (as tests/robot_faults.FailingIK does)
        def __init__(self, inner):
            self._ik = inner

        def __getattr__(self, name):
            return getattr(self._ik, name)

    class Sub(DifferentialIK):
        def solver(self):
            return super().solver()

    command = _core_command()
    monkeypatch.setattr(C, "CORE_TICK", True)
    rows = RowViews()
    assert C.make_core_step(command, ik, rows, None) is not None
    assert C.make_core_step(command, Wrapper(ik), rows, None) is None
    assert C.make_core_step(command, Sub(), rows, None) is None
    monkeypatch.setattr(C, "CORE_TICK", False)
    assert C.make_core_step(command, ik, rows, None) is None


def test_core_tick_is_the_default_and_the_python_path_stays_selectable(setup, monkeypatch):
    _, _, ik = setup
    command = _core_command()
    rows = RowViews()
    monkeypatch.delenv("DSMOTION_CORE_TICK", raising=False)
    assert C.CORE_TICK is True
    assert C.make_core_step(command, ik, rows, None) is not None
    monkeypatch.setenv("DSMOTION_CORE_TICK", "0")  # the variable wins over the flag
    assert C.make_core_step(command, ik, rows, None) is None
    monkeypatch.setattr(C, "CORE_TICK", False)
    monkeypatch.setenv("DSMOTION_CORE_TICK", "1")
    assert C.make_core_step(command, ik, rows, None) is not None
    monkeypatch.setenv("DSMOTION_CORE_TICK", "")  # unset or other values: the flag
    assert C.make_core_step(command, ik, rows, None) is None


def _core_command():
    def command(k, t):
        pass

    # (model, model_fault, bad_velocity, config): what make_command hands a core model's step
    command.core = (dsmotion.LinearDS(-np.eye(3), np.zeros(3)), None, None, ControllerConfig())
    return command


def test_stop_ramp_ends_on_both_paths_alike(setup, monkeypatch):
    """Regression: at the goal the ramp's scalar limiter could cycle at ±2⁻⁵⁴ instead of reaching
    0.0, and the ramp then ran for max_stop_time (2 s): with the core tick this scenario of
    scripts/loop_equivalence.py ended at tick 5023, on the Python path at 3031."""
    from dsmotion.robot.loop import ControlLoop, LoopConfig

    panda, kin, _ = setup
    model = dsmotion.LinearDS(-2.0 * np.eye(3), kin.fk(Q_HOME)[0] + np.array([0.12, 0.2, -0.12]))
    runs = []
    for flag in (False, True):
        monkeypatch.setattr(C, "CORE_TICK", flag)
        runs.append(ControlLoop(panda, model, LoopConfig()).run(4.0))
    assert [r.stop_reason for r in runs] == ["goal_reached"] * 2
    finish = [next(e["tick"] for e in r.events if e["event"] == "finish") for r in runs]
    assert finish[0] == finish[1]
    assert runs[0].n_ticks == runs[1].n_ticks < finish[0] + 50  # the ramp lasts a few ticks
