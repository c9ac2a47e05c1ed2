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


# ---------------------------------------------------------------- the robot side in the core
# dsmotion._core.RobotSideKernel (robot.loop.core_tick) against the Python steps it replaces:
# the same float operations in the same order, so the comparisons are exact.

from dsmotion.robot.limits import PANDA_LIMITS, LowPassFilter, PandaLimits, RateLimiter  # noqa: E402
from dsmotion.robot.loop import LoopConfig  # noqa: E402
from dsmotion.robot.loop import core_tick as T  # noqa: E402
from dsmotion.robot.loop import franka_side as F  # noqa: E402


class _Stop:
    """A StopControl stand-in that records the triggers."""

    def __init__(self):
        self.state = type("S", (), {"stopping": False})()
        self.reasons = []

    def trigger(self, reason, detail, safety, k):
        self.reasons.append(reason)


def _pair(cfg, lim=PANDA_LIMITS):
    """(python parts, kernel parts) over separate state, for the same config."""
    cmd = lim.scaled(cfg.franka.limit_scale)
    out = []
    for _ in range(2):
        ts = T.TickState()
        limiter = RateLimiter.from_limits(cmd, 1e-3, state=ts.limiter)
        lp = LowPassFilter(cfg.franka.lowpass_cutoff, 1e-3, state=ts.lp_y)
        rows, stop = RowViews(), _Stop()
        ex = F.ExecutedCommand(ts.exec_v, ts.exec_a)
        out.append((ts, limiter, lp, rows, stop, ex))
    return out


@pytest.mark.parametrize("side", ["robot", "pc"])
@pytest.mark.parametrize("seed", range(3))
def test_robot_side_kernel_matches_the_python_steps(side, seed):
    cfg = LoopConfig(limiter_side=side, reflex_check=True)
    (ts, limiter, lp, rows, stop, ex), (kts, klim, klp, krows, kstop, _) = _pair(cfg)
    kern = T.make_kernel(cfg, PANDA_LIMITS, klim, klp)
    vnom = PANDA_LIMITS.velocity * (1 + 1e-9)
    kts.reflex_hi[:], kts.reflex_lo[:] = vnom, -vnom
    lim_step, lp_step = limiter.stepper(), lp.stepper()
    guard = F._make_joint_guard(PANDA_LIMITS, cfg, rows, stop)
    violates = F._make_reflex(PANDA_LIMITS, ex, 1e-3, stop, rows.q)
    rng = np.random.default_rng(seed)
    seen = {0: 0, 1: 0, 2: 0}
    jerk_active = at_vmax = 0
    cand = np.zeros(7)
    for k in range(3000):
        q = Q_HOME + rng.normal(0, 0.8 if k % 50 == 0 else 0.05, 7)
        # random steps (the jerk limit acts), then a hold beyond the velocity limits
        cmd = rng.uniform(-4, 4, 7) if k % 600 < 150 else np.full(7, 3.0 * (-1) ** (k // 600))
        fresh = bool(rng.random() > 0.1)
        b0 = limiter.velocity_change.copy()
        for r in (rows, krows):
            r.q[:] = q
            r.qd_ik[:] = cmd
        if side == "pc":  # the PC side smooths before the transport
            lp_step(rows.qd_ik, rows.qd_lp)
            lim_step(rows.qd_lp, ts.sent)
            kern.pc_step(krows.row, kts.buf)
        # the Python reference of one robot-side step while not stopping
        if fresh:
            ts.received[:] = rows.qd_ik if side == "robot" else ts.sent
        n0 = len(stop.reasons)
        guard(k)
        if len(stop.reasons) > n0:
            want = 1
        else:
            if side == "robot":
                lp_step(ts.received, rows.qd_lp)
                lim_step(rows.qd_lp, cand)
            else:
                cand[:] = ts.received
            want = 2 if violates(cand, k) else 0
            if want == 0:
                rows.qd_cmd[:] = cand
                ex.acceleration[:] = (cand - ex.velocity) * 1e3
                ex.velocity[:] = cand
        got = kern.step(krows.row, kts.buf, fresh)
        assert got == want, k
        seen[got] += 1
        np.testing.assert_array_equal(krows.row, rows.row)
        np.testing.assert_array_equal(kts.buf[:9], ts.buf[:9])  # every state row but the bounds
        if got == 2:
            np.testing.assert_array_equal(kts.cand, cand)
        if got:  # what a stop would do: start again from the executed command
            for lim_ in (limiter, klim):
                lim_.reset(ex.velocity, ex.acceleration)
            rows.qd_cmd[:] = krows.qd_cmd[:] = ex.velocity
        db = np.abs(limiter.velocity_change - b0)
        jerk_active += int(np.any(np.isclose(db, limiter._jh2, rtol=1e-12)))
        at_vmax += int(np.any(np.abs(limiter.velocity) >= limiter.v_max * (1 - 1e-12)))
    assert seen[0] > 1000 and seen[1] > 10  # executed ticks and guard trips
    assert jerk_active > 100 and at_vmax > 10  # the jerk and velocity limits were active
    if side == "pc":
        assert seen[2] > 10  # without the robot-side limiter the reflex trips


def test_robot_side_kernel_rejects_bad_arguments():
    cfg = LoopConfig()
    ts = T.TickState()
    cmd = PANDA_LIMITS.scaled(0.98)
    limiter = RateLimiter.from_limits(cmd, 1e-3, state=ts.limiter)
    lp = LowPassFilter(100.0, 1e-3, state=ts.lp_y)
    kern = T.make_kernel(cfg, PANDA_LIMITS, limiter, lp)
    rows = RowViews()
    rows.q[:] = Q_HOME
    before = ts.buf.copy()
    rows.q[2] = np.nan
    with pytest.raises(InvalidInputError, match="`q`.*entry 2"):
        kern.step(rows.row, ts.buf, True)
    rows.q[2] = Q_HOME[2]
    rows.qd_ik[4] = np.inf
    with pytest.raises(InvalidInputError, match="`command`.*entry 4"):
        kern.step(rows.row, ts.buf, True)
    np.testing.assert_array_equal(ts.buf, before)  # nothing written
    assert kern.step(rows.row, ts.buf, False) == 0  # a stale command is not read
    with pytest.raises(InvalidInputError, match="`qd_ik`"):
        kern.pc_step(rows.row, ts.buf)
    with pytest.raises(InvalidInputError, match="`state`"):
        kern.step(rows.row, np.zeros((11, 7)), True)
    with pytest.raises(InvalidInputError, match="`row`"):
        kern.step(np.zeros(10), ts.buf, True)
    opts = (True, True, True, False, False)
    good = [0.3, cmd.acceleration, cmd.jerk, 1e-3, -np.ones(7), np.ones(7)] + [np.ones(7)] * 4
    for i, name, bad in ((3, "dt", 0.0), (3, "dt", np.nan), (0, "alpha", 1.5), (1, "a_max", -1.0)):
        args = list(good)
        args[i] = np.full(7, bad) if i == 1 else bad
        with pytest.raises(InvalidParameterError, match=f"`{name}`"):
            dsmotion._core.RobotSideKernel(opts, *args, OFFSETS[:1] * 4)
    args = list(good)
    args[4] = np.full(7, np.nan)
    with pytest.raises(InvalidParameterError, match="`q_lo`"):
        dsmotion._core.RobotSideKernel(opts, *args, OFFSETS[:1] * 4)
    for name in ("exec_v", "received", "cand"):  # the views are the kernel's rows
        getattr(ts, name)[:] = 7.0
        assert (ts.buf[T.SLOTS.index(name)] == 7.0).all()
    assert np.shares_memory(limiter.velocity, ts.buf[T.SLOTS.index("lim_v")])
    with pytest.raises(InvalidParameterError, match="`state`"):
        RateLimiter.from_limits(cmd, 1e-3, state=np.zeros((3, 7)))


def _runs(panda, model, cfg, monkeypatch, faults=None, duration=1.5):
    from dsmotion.robot.loop import ControlLoop

    out = []
    for flag in (False, True):
        monkeypatch.setattr(T, "CORE_SMOOTHING", flag)
        loop = ControlLoop(panda, model, cfg, faults)
        loop.start(duration)
        uses_core = loop._steps.franka.step.__qualname__.startswith("make_core")
        loop._started = False
        assert uses_core == flag
        out.append(ControlLoop(panda, model, cfg, faults).run(duration))
    return out


@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"limiter_side": "pc"},
        {"reflex_check": True, "lowpass_cutoff": None},
        {"rate_limit": False, "soft_start": False},
    ],
)
def test_loop_with_the_core_smoothing_equals_the_python_smoothing(setup, monkeypatch, kw):
    from dsmotion.robot.loop import COLUMNS, FaultConfig

    panda, kin, _ = setup
    model = dsmotion.LinearDS(-6.0 * np.eye(3), kin.fk(Q_HOME)[0] + np.array([0.1, 0.25, -0.15]))
    runs = _runs(panda, model, LoopConfig(**kw), monkeypatch, FaultConfig(drop_rate=0.1, seed=4))
    keep = [i for i, c in enumerate(COLUMNS) if not c.endswith("_us")]
    a, b = (r.recording.data[:, keep] for r in runs)
    np.testing.assert_array_equal(a, b)  # bit for bit
    assert runs[0].stop_reason == runs[1].stop_reason
    assert [e["event"] for e in runs[0].events] == [e["event"] for e in runs[1].events]


def test_core_smoothing_stops_like_the_python_guard(setup, monkeypatch):
    """The joint-limit guard in the core: the same stop, tick and message as the Python one."""
    from dsmotion.robot.loop import COLUMNS

    _, kin, _ = setup
    q_max = PANDA_LIMITS.q_max.copy()
    q_max[0] = Q_HOME[0] + 0.15
    narrow = build_panda(limits=PandaLimits(q_max=q_max))
    model = dsmotion.LinearDS(-3.0 * np.eye(3), kin.fk(Q_HOME)[0] + np.array([0.0, 0.35, 0.0]))
    cfg = LoopConfig(soft_start=False, limit_gain=0.0)
    runs = _runs(narrow, model, cfg, monkeypatch, duration=3.0)
    assert [r.stop_reason for r in runs] == ["joint_limit"] * 2
    assert runs[0].stop_detail == runs[1].stop_detail and runs[0].n_ticks == runs[1].n_ticks
    keep = [i for i, c in enumerate(COLUMNS) if not c.endswith("_us")]
    np.testing.assert_array_equal(*(r.recording.data[:, keep] for r in runs))


def test_core_smoothing_switches(setup, monkeypatch):
    from dsmotion.robot.loop import ControlLoop

    panda, kin, _ = setup
    model = dsmotion.LinearDS(-2.0 * np.eye(3), kin.fk(Q_HOME)[0] + 0.05)
    monkeypatch.delenv("DSMOTION_CORE_SMOOTHING", raising=False)
    monkeypatch.delenv("DSMOTION_CORE_TICK", raising=False)

    def core_used(loop=None):
        loop = loop or ControlLoop(panda, model, LoopConfig())
        loop.start(0.1)
        loop._started = False
        return loop._steps.franka.step.__qualname__.startswith("make_core")

    assert T.CORE_SMOOTHING is True and core_used()
    monkeypatch.setenv("DSMOTION_CORE_SMOOTHING", "0")
    assert not core_used()
    monkeypatch.setenv("DSMOTION_CORE_SMOOTHING", "1")
    monkeypatch.setattr(C, "CORE_TICK", False)  # the whole tick in Python
    assert not core_used()
    monkeypatch.setattr(C, "CORE_TICK", True)
    from tests.robot_faults import failing_stepper

    loop = ControlLoop(panda, model, LoopConfig())
    loop.limiter.stepper = failing_stepper(loop.limiter, 10)  # a replaced stepper: Python path
    assert not core_used(loop)


def test_kernel_orientation_error_matches_pinocchios_log3(setup):
    """The orientation error in the core (``dsmotion_core::ik::log3``, Pinocchio's algorithm)
    against ``pinocchio.log3(R_d Rᵀ)``: random rotations, near the identity and near π."""
    import pinocchio as pin

    _, _, ik = setup
    rng = np.random.default_rng(7)
    model = dsmotion.LinearDS(-np.eye(3), np.zeros(3))
    rows = RowViews()
    for case in range(300):
        Rd = pin.exp3(rng.normal(0, 1.5, 3))
        if case % 3 == 0:
            w = rng.normal(0, 1, 3)
            w *= (np.pi - 10.0 ** rng.uniform(-9, -2)) / np.linalg.norm(w)  # near π
        else:
            w = rng.normal(0, 1, 3) * 10.0 ** rng.uniform(-10, 0)  # down to near the identity
        R = pin.exp3(w).T @ Rd  # R_d Rᵀ = exp(w)
        k = ik.dls_constants()
        kern = dsmotion._core.ControllerKernel(
            model, k["lo"], k["hi"], k["kl"], k["k_q"], k["damping2"], k["inv_vmax"],
            k["vmin2"], 1.0, 5.0, 1.0, OFFSETS, r_desired=Rd,
        )  # fmt: skip
        kern.orientation(rows.row, np.asfortranarray(R))  # any memory layout
        np.testing.assert_allclose(rows.oerr, pin.log3(Rd @ R.T), rtol=0, atol=1e-10)
    with pytest.raises(InvalidInputError, match="`rot`"):
        kern.orientation(rows.row, np.full((3, 3), np.nan))
    with pytest.raises(InvalidInputError, match="`rot`"):
        kern.orientation(rows.row, np.eye(2))
    with pytest.raises(InvalidInputError, match="`rot`"):  # built without r_desired
        kernel(model, ik).orientation(rows.row, np.eye(3))
    with pytest.raises(InvalidParameterError, match="`r_desired`"):
        dsmotion._core.ControllerKernel(
            model, k["lo"], k["hi"], k["kl"], k["k_q"], k["damping2"], k["inv_vmax"],
            k["vmin2"], 1.0, 5.0, 1.0, OFFSETS, r_desired=np.full((3, 3), np.inf),
        )  # fmt: skip
