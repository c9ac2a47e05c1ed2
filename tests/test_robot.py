"""Tests of dsmotion.robot: the simulated Panda (MuJoCo + Pinocchio), kinematics, IK, the rate
limiter, the 1 kHz loop's safety stops and fault handling, recording, demonstrations and the
experiment.  Skipped when mujoco or pinocchio is not installed.  No assertion on timings."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

mujoco = pytest.importorskip(
    "mujoco", reason="dsmotion.robot needs mujoco (pip install 'dsmotion[sim]')"
)
pin = pytest.importorskip(
    "pinocchio", reason="dsmotion.robot needs pinocchio (pip install 'dsmotion[sim]')"
)

import dsmotion  # noqa: E402
import dsmotion.reference  # noqa: E402
from dsmotion.errors import DemonstrationError, InvalidInputError, InvalidParameterError, SafetyStop  # noqa: E402
from dsmotion.robot.demos import (  # noqa: E402
    PATTERNS,
    JointRecording,
    joint_recordings_to_demonstrations,
    load_joint_recordings,
    record_demonstrations,
    save_joint_recordings,
    teacher_paths,
)
from dsmotion.robot.kinematics import DifferentialIK, dh_forward_kinematics  # noqa: E402
from dsmotion.robot.limits import (  # noqa: E402
    PANDA_LIMITS,
    LowPassFilter,
    PandaLimits,
    RateLimiter,
    backward_euler_derivatives,
    limit_statistics,
)
from dsmotion.robot.loop import (  # noqa: E402
    FLAG_DROPPED,
    FLAG_LATE,
    ControlLoop,
    FaultConfig,
    LoopConfig,
    load_recording,
)
from dsmotion.robot.panda import Q_HOME, build_mujoco_model, build_panda  # noqa: E402

RTOL = 1e-9  # rounding of the backward differences


def _within_limits(V, limits=PANDA_LIMITS, dt=1e-3, v0=None):
    a, j = backward_euler_derivatives(V, dt, v0=v0)
    return (
        np.max(np.abs(V) / limits.velocity),
        np.max(np.abs(a) / limits.acceleration),
        np.max(np.abs(j) / limits.jerk),
    )


def _seds(goal, offset):
    """A hand-built 2-component SEDS model around a goal (A_k + A_kᵀ ≺ 0)."""
    goal = np.asarray(goal, float)
    a1 = np.array([[-2.0, 1.0, 0.0], [-1.0, -2.0, 0.0], [0.0, 0.0, -2.0]])
    a2 = np.array([[-1.5, 0.0, 0.5], [0.0, -1.5, 0.0], [-0.5, 0.0, -1.5]])
    return dsmotion.SEDSModel(
        np.array([0.5, 0.5]),
        np.vstack([goal + offset, goal + 0.5 * offset]),
        np.stack([0.01 * np.eye(3), 0.01 * np.eye(3)]),
        np.stack([a1, a2]),
        goal,
    )


# ----------------------------------------------------------------------------------- model build
def test_model_build(panda):
    m = panda.mj_model
    assert m.nq == 7 and m.nv == 7 and m.nu == 7
    assert m.opt.timestep == pytest.approx(0.001)
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tcp") == panda.tcp_site
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor") >= 0
    assert all(
        mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"panda_finger_joint{i}") < 0
        for i in (1, 2)
    )
    assert np.allclose(m.jnt_range[:7, 0], PANDA_LIMITS.q_min) and np.allclose(
        m.jnt_range[:7, 1], PANDA_LIMITS.q_max
    )
    assert np.allclose(m.dof_armature[:7], 0.1) and np.allclose(m.dof_damping[:7], 1.0)
    assert np.allclose(m.actuator_gainprm[:4, 0], 4500) and np.allclose(
        m.actuator_gainprm[4:7, 0], 2000
    )
    assert np.allclose(m.actuator_forcerange[:, 1], PANDA_LIMITS.torque)
    assert panda.pin_model.nq == 7 and panda.pin_model.existFrame("panda_hand_tcp")
    # the servos with gravity compensation hold the arm where it is
    d, _ = panda.new_data()
    panda.set_state(d, Q_HOME)
    for _ in range(500):
        mujoco.mj_step(m, d)
    assert np.max(np.abs(d.qpos[:7] - Q_HOME)) < 1e-4
    # torque mode: motors limited to the torque limits
    mt, _ = build_mujoco_model(actuation="torque")
    assert mt.nu == 7 and np.allclose(mt.actuator_ctrlrange[:, 1], PANDA_LIMITS.torque)
    with pytest.raises(InvalidParameterError, match="actuation"):
        build_panda(actuation="velocity")
    with pytest.raises(InvalidParameterError, match="urdf"):
        build_panda(urdf="/no/such/panda.urdf")


def test_fk_jacobian_agree_mujoco_pinocchio_dh(panda, kin):
    d, _ = panda.new_data()
    rng = np.random.default_rng(0)
    lim = PANDA_LIMITS
    for i in range(25):
        q = (
            Q_HOME.copy()
            if i == 0
            else lim.q_min + (lim.q_max - lim.q_min) * rng.uniform(0.02, 0.98, 7)
        )
        panda.set_state(d, q)
        p_mj, R_mj = panda.tcp_pose_mujoco(d)
        J_mj = panda.tcp_jacobian_mujoco(d)
        p_pin, R_pin = kin.fk(q)
        J_pin = kin.jacobian(q)
        T = dh_forward_kinematics(q)
        assert np.max(np.abs(p_mj - p_pin)) < 1e-6
        assert np.max(np.abs(T[:3, 3] - p_pin)) < 1e-6
        assert np.max(np.abs(R_mj - R_pin)) < 1e-6 and np.max(np.abs(T[:3, :3] - R_pin)) < 1e-6
        assert np.max(np.abs(J_mj - J_pin)) < 1e-6
        # the Jacobian is the derivative of the pose (catches a frame-convention mistake)
        h = 1e-6
        for j in range(7):
            dq = np.zeros(7)
            dq[j] = h
            pp, Rp = kin.fk(q + dq)
            pm, Rm = kin.fk(q - dq)
            assert np.allclose((pp - pm) / (2 * h), J_pin[:3, j], atol=1e-6)
            w = pin.log3(Rp @ Rm.T) / (2 * h)
            assert np.allclose(w, J_pin[3:, j], atol=1e-6)
    # the flange is 0.107 + 0.1034 m behind the TCP along the TCP's z axis
    Tf = dh_forward_kinematics(Q_HOME, "flange")
    Tt = dh_forward_kinematics(Q_HOME, "tcp")
    assert np.allclose(Tt[:3, 3] - Tf[:3, 3], 0.1034 * Tt[:3, 2])
    with pytest.raises(InvalidInputError):
        kin.fk(np.zeros(6))
    with pytest.raises(InvalidInputError):
        dh_forward_kinematics([np.nan] * 7)


def test_user_mjcf(panda, tmp_path):
    _, spec = build_mujoco_model()
    path = tmp_path / "panda.xml"
    path.write_text(spec.to_xml())
    user = build_panda(mjcf=path)
    assert (
        user.actuation == "position" and np.allclose(user.kp, panda.kp) and user.source == str(path)
    )
    # a wrong TCP site is caught by the consistency check
    spec.site("tcp").pos = [0.0, 0.0, 0.2]
    bad = tmp_path / "bad.xml"
    bad.write_text(spec.to_xml())
    with pytest.raises(InvalidParameterError, match="TCP differs"):
        build_panda(mjcf=bad)
    with pytest.raises(InvalidParameterError, match="tcp_site"):
        build_panda(mjcf=path, tcp_site="flange")


# ----------------------------------------------------------------------------------- IK
def test_differential_ik_formula_and_null_space(kin):
    ik = DifferentialIK(PANDA_LIMITS, damping=1e-2)
    rng = np.random.default_rng(1)
    q = Q_HOME + rng.normal(0, 0.2, 7)
    ik.set_posture(Q_HOME)
    J = kin.jacobian(q)
    e = np.array([0.1, -0.05, 0.08, 0.0, 0.0, 0.0])
    out = np.zeros(7)
    ik.solve(J, q, e, out)
    lo, hi = PANDA_LIMITS.q_min + 0.2, PANDA_LIMITS.q_max - 0.2
    z = 1.0 * (Q_HOME - q) + 1.0 * (np.clip(q, lo, hi) - q) / 0.2
    Jp = J.T @ np.linalg.inv(J @ J.T + 1e-4 * np.eye(6))
    assert np.allclose(out, Jp @ e + (np.eye(7) - Jp @ J) @ z, atol=1e-12)
    assert np.linalg.norm(J @ out - e) < 0.01 * np.linalg.norm(
        e
    )  # the task is realised up to the damping
    # a command beyond the velocity limits keeps its direction
    ik.solve(J, q, 100 * e, out)
    assert np.max(np.abs(out) / PANDA_LIMITS.velocity) == pytest.approx(1.0)


def test_ik_tracking_realises_cartesian_velocity(panda, x_home):
    v = np.array([0.06, 0.05, -0.04])

    def ref(t, x, out):
        out[:] = v

    x0 = x_home
    cfg = LoopConfig(soft_start=False, stop_at_goal=False)
    res = ControlLoop(panda, config=cfg, reference=ref, goal=x0 + v).run(1.0)
    assert not res.safety_stop
    rec = res.recording
    P = rec.tcp
    i0, i1 = 300, 900  # after the limiter's ramp-up
    measured = (P[i1] - P[i0]) / (rec.t[i1] - rec.t[i0])
    assert np.allclose(measured, v, rtol=0.02, atol=2e-4)
    err = np.linalg.norm(rec.orientation_error, axis=1)
    assert np.max(err) < 3e-3  # a small transient while the limiter ramps the joints up unevenly
    # then the orientation is held: the transient (1.0e-3 rad at 22 ms) decays at the IK's
    # orientation gain k_o = 5/s (until the final ramp to zero)
    assert np.max(err[300:1000]) < 3e-4 and np.max(err[600:1000]) < 1e-4
    assert res.limits["jerk_violations"] == 0 and res.limits["acceleration_violations"] == 0


def test_position_ik(kin):
    target = np.array([0.5, 0.2, 0.3])
    R = np.diag([1.0, -1.0, -1.0])
    q = kin.inverse_kinematics(target, R)
    p, Rq = kin.fk(q)
    assert np.linalg.norm(p - target) < 1e-6 and np.allclose(Rq, R, atol=1e-6)
    with pytest.raises(dsmotion.ConvergenceError):
        kin.inverse_kinematics([3.0, 0.0, 0.5], R, max_iter=50)


# ----------------------------------------------------------------------------------- limiter
def test_rate_limiter_step_command_within_limits():
    lim = PANDA_LIMITS
    r = RateLimiter.from_limits(lim, 1e-3)
    step = np.array(
        [3.0, -3.0, 1.0, 0.5, -3.0, 3.0, 1.0]
    )  # beyond the velocity limits on some joints
    out = []
    for k in range(2000):
        out.append(r.step(step if k < 1000 else -step).copy())
    V = np.array(out)
    vr, ar, jr = _within_limits(V)
    assert vr <= 1 + RTOL and ar <= 1 + RTOL and jr <= 1 + RTOL
    assert ar > 0.99 and jr > 0.99  # and it uses them (time-optimal-like)
    assert np.allclose(V[999], np.clip(step, -lim.velocity, lim.velocity))
    stats = limit_statistics(V, 1e-3)
    assert (
        stats["velocity_violations"]
        == stats["acceleration_violations"]
        == stats["jerk_violations"]
        == 0
    )
    assert (
        limit_statistics(2 * V, 1e-3)["jerk_violations"] > 0
    )  # and the statistics see a violation
    assert np.allclose(V[-1], np.clip(-step, -lim.velocity, lim.velocity))
    # random targets, including ones far beyond the limits
    rng = np.random.default_rng(2)
    r.reset()
    V = np.array([r.step(rng.uniform(-4, 4, 7)).copy() for _ in range(3000)])
    vr, ar, jr = _within_limits(V)
    assert vr <= 1 + RTOL and ar <= 1 + RTOL and jr <= 1 + RTOL


def test_rate_limiter_under_dropped_commands():
    lim = PANDA_LIMITS
    r = RateLimiter.from_limits(lim, 1e-3)
    lp = LowPassFilter(100.0, 1e-3)
    rng = np.random.default_rng(3)
    drop = rng.random(3000) < 0.1
    rx = np.zeros(7)
    out = []
    for k in range(3000):
        cmd = 2.0 * np.sin(2 * np.pi * k / 400.0 + np.arange(7)) + rng.normal(0, 0.3, 7)
        if not drop[k]:
            rx[:] = cmd  # a dropped command: the previous one is reused
        out.append(r.step(lp.step(rx)).copy())
    vr, ar, jr = _within_limits(np.array(out))
    assert vr <= 1 + RTOL and ar <= 1 + RTOL and jr <= 1 + RTOL
    with pytest.raises(InvalidParameterError):
        RateLimiter([1.0] * 7, [1.0] * 7, [0.0] * 7, 1e-3)


def test_loop_with_10_percent_dropped_commands(panda, x_home):
    x0 = x_home
    ds = dsmotion.LinearDS(-6.0 * np.eye(3), x0 + np.array([0.1, 0.25, -0.15]))  # a fast motion
    res = ControlLoop(
        panda, ds, LoopConfig(soft_start=False), FaultConfig(drop_rate=0.1, seed=4)
    ).run(3.0)
    assert res.stop_reason == "goal_reached" and not res.safety_stop
    flags = res.recording.flags
    frac = np.mean((flags & FLAG_DROPPED) != 0)
    assert 0.07 < frac < 0.13
    L = res.limits
    assert (
        L["velocity_violations"] == 0
        and L["acceleration_violations"] == 0
        and L["jerk_violations"] == 0
    )
    assert L["jerk_ratio_max"] > 0.5  # the limiter was busy


def test_sensor_noise_is_injected_and_limits_still_hold(panda, x_home):
    x0 = x_home
    ds = dsmotion.LinearDS(-2.0 * np.eye(3), x0 + np.array([0.05, 0.1, -0.05]))
    cfg = LoopConfig(stop_at_goal=False)
    res = ControlLoop(
        panda, ds, cfg, FaultConfig(sensor_noise_q=1e-3, sensor_noise_qd=1e-2, seed=5)
    ).run(1.0)
    clean = ControlLoop(panda, ds, cfg).run(1.0)
    assert not res.safety_stop and res.limits["jerk_violations"] == 0
    # the measured angles carry white noise of std 1e-3 rad: their tick-to-tick differences have std √2·1e-3
    s_noisy = np.std(np.diff(res.recording.q[:1000], axis=0))
    s_clean = np.std(np.diff(clean.recording.q[:1000], axis=0))
    assert 1.2e-3 < s_noisy < 1.7e-3 and s_clean < 2e-4


def test_pc_side_limiter_with_lost_packets_triggers_reflex(panda, x_home):
    """The thesis's failure (Sec. 4.4): limits checked before a lossy link do not hold after it."""
    x0 = x_home
    ds = dsmotion.LinearDS(-6.0 * np.eye(3), x0 + np.array([0.1, 0.25, -0.15]))
    cfg = LoopConfig(soft_start=False, limiter_side="pc")
    res = ControlLoop(panda, ds, cfg, FaultConfig(drop_rate=0.1, seed=4)).run(3.0)
    assert res.safety_stop and res.stop_reason == "limit_violation"
    assert "reflex" in res.stop_detail
    # the same without losses runs through
    res2 = ControlLoop(panda, ds, cfg).run(3.0)
    assert res2.stop_reason == "goal_reached"


# ----------------------------------------------------------------------------------- safety
class _NaNAfter:
    """A 3-D vector field that turns NaN after ``n`` evaluations."""

    def __init__(self, goal, n):
        self.goal = np.asarray(goal, float)
        self.dim = 3
        self.n = n
        self.calls = 0

    def velocity(self, x):
        self.calls += 1
        if self.calls > self.n:
            return np.full(3, np.nan)
        return -3.0 * (np.asarray(x) - self.goal)

    def velocity_batch(self, X):
        return np.array([self.velocity(x) for x in X])


def _ramp_ok(res):
    V = res.recording.qd_cmd
    vr, ar, jr = _within_limits(V)
    assert vr <= 1 + RTOL and ar <= 1 + RTOL and jr <= 1 + RTOL
    assert np.max(np.abs(V[-1])) < 1e-8  # ramped to zero


def test_safety_stop_on_nan(panda, x_home):
    x0 = x_home
    model = _NaNAfter(x0 + np.array([0.1, 0.3, -0.1]), 600)
    res = ControlLoop(panda, model, LoopConfig(soft_start=False)).run(3.0)
    assert res.safety_stop and res.stop_reason == "nan_command"
    assert any(e["event"] == "stop" for e in res.events)
    assert 600 <= res.n_ticks < 1200
    _ramp_ok(res)
    model = _NaNAfter(x0 + np.array([0.1, 0.3, -0.1]), 600)
    with pytest.raises(SafetyStop, match="nan_command") as ei:
        ControlLoop(panda, model, LoopConfig(soft_start=False, raise_on_stop=True)).run(3.0)
    assert ei.value.result.stop_reason == "nan_command"


def test_safety_stop_on_joint_limit(x_home):
    # a narrowed range of joint 1, which a motion to +y needs; the null-space avoidance switched off
    q_max = PANDA_LIMITS.q_max.copy()
    q_max[0] = Q_HOME[0] + 0.15
    narrow = build_panda(limits=PandaLimits(q_max=q_max))
    x0 = x_home
    ds = dsmotion.LinearDS(-3.0 * np.eye(3), x0 + np.array([0.0, 0.35, 0.0]))
    res = ControlLoop(narrow, ds, LoopConfig(soft_start=False, limit_gain=0.0)).run(3.0)
    assert res.safety_stop and res.stop_reason == "joint_limit" and "joint 1" in res.stop_detail
    assert np.max(res.recording.q[:, 0]) < q_max[0]  # stopped before the limit
    _ramp_ok(res)


def test_safety_stop_on_workspace_limit(panda, x_home):
    x0 = x_home
    ds = dsmotion.LinearDS(
        -2.0 * np.eye(3), np.array([x0[0], x0[1], -0.2])
    )  # a goal below the floor: refused before the run, or stopped in it without the check
    with pytest.raises(InvalidParameterError, match=r"goal .* outside the workspace box"):
        ControlLoop(panda, ds, LoopConfig(soft_start=False))
    res = ControlLoop(panda, ds, LoopConfig(soft_start=False, goal_check=False)).run(4.0)
    assert res.safety_stop and res.stop_reason == "workspace_limit"
    assert np.min(res.recording.tcp[:, 2]) > 0.0
    _ramp_ok(res)


def test_collision_stop_on_the_floor(panda, x_home):
    # with the workspace box and reach sphere opened, only the contact check stands between the
    # hand and the floor
    x0 = x_home
    ds = dsmotion.LinearDS(-2.0 * np.eye(3), np.array([x0[0], x0[1], -0.2]))
    cfg = LoopConfig(
        soft_start=False, workspace_lo=(-2.0, -2.0, -2.0), workspace_hi=(2.0, 2.0, 2.0), reach=3.0
    )
    res = ControlLoop(panda, ds, cfg).run(4.0)
    assert res.safety_stop and res.stop_reason == "collision"
    assert "world" in res.stop_detail and "finger" in res.stop_detail
    assert np.min(res.recording.tcp[:, 2]) > -0.01
    _ramp_ok(res)
    # switched off, the same motion goes on into the floor until the workspace check is the only one left
    cfg = LoopConfig(soft_start=False, collision_stop=False, goal_check=False)
    res = ControlLoop(panda, ds, cfg).run(4.0)
    assert res.stop_reason == "workspace_limit"


def test_collision_stop_on_self_contact(panda):
    # a configuration in which the hand touches link 1 (found by sampling the joint ranges)
    q_c = np.array([-0.283, 1.015, -1.534, -2.871, -0.544, 0.761, -2.33])
    ds = dsmotion.LinearDS(-1.0 * np.eye(3), np.array([0.4, 0.0, 0.4]))
    res = ControlLoop(panda, ds, LoopConfig(soft_start=False)).run(1.0, q0=q_c)
    assert res.safety_stop and res.stop_reason == "collision"
    assert "panda_link1" in res.stop_detail and "panda_hand" in res.stop_detail
    assert res.n_ticks < 50 and any(e["event"] == "stop" for e in res.events)


def test_too_many_late_commands_stop(panda, x_home):
    x0 = x_home
    ds = dsmotion.LinearDS(-2.0 * np.eye(3), x0 + np.array([0.1, 0.1, 0.0]))
    faults = FaultConfig(
        delay_rate=0.99, delay=0.002, seed=0
    )  # nearly every command misses its deadline
    res = ControlLoop(panda, ds, LoopConfig(), faults).run(2.0)
    assert res.stop_reason == "communication_constraints_violation"
    assert res.timing["late_commands"] >= 20


# ----------------------------------------------------------------------------------- reproduction
@pytest.mark.parametrize("actuation", ["position", "torque"])
def test_linear_reproduction_reaches_goal(actuation, x_home):
    p = build_panda(actuation=actuation)
    x0 = x_home
    goal = x0 + np.array([0.12, 0.2, -0.12])
    res = ControlLoop(p, dsmotion.LinearDS(-2.0 * np.eye(3), goal)).run(6.0)
    assert res.stop_reason == "goal_reached" and res.reached_goal
    assert res.final_distance < 2e-3
    assert res.limits["jerk_violations"] == 0 and res.limits["torque_ratio_max"] <= 1.0
    assert res.timing["n_ticks"] == res.n_ticks and res.timing["compute_median_us"] > 0


def test_seds_reproduction_with_soft_start_and_speed_modulation(panda, x_home):
    x0 = x_home
    goal = x0 + np.array([0.1, 0.25, -0.1])
    seds = _seds(goal, np.array([0.0, -0.1, 0.05]))
    res = ControlLoop(panda, seds).run(6.0)
    assert res.stop_reason == "goal_reached" and res.final_distance < 2e-3
    # soft start: the first 100 ms are slow (s(0.1) ≈ 0.018)
    v = np.linalg.norm(res.recording.task_velocity[:, :3], axis=1)
    assert v[50] < 0.05 * v.max()
    # speed modulation: a nearly constant 0.08 m/s away from the goal
    res = ControlLoop(panda, seds, LoopConfig(speed=0.08, soft_start=False)).run(8.0)
    assert res.stop_reason == "goal_reached"
    P = res.recording.tcp
    sp = np.linalg.norm(np.diff(P, axis=0), axis=1) / 1e-3
    far = np.linalg.norm(P[1:] - goal, axis=1) > 0.1
    assert np.max(sp) < 0.08 * 1.1 and abs(np.median(sp[far]) - 0.08) < 0.008
    # the NumPy reference twin of the same model drives the arm the same way
    ref = dsmotion.reference.SEDSModel(seds.priors, seds.means, seds.covariances, seds.a, seds.goal)
    r1 = ControlLoop(panda, seds, LoopConfig()).run(1.0)
    r2 = ControlLoop(panda, ref, LoopConfig()).run(1.0)
    assert np.allclose(r1.recording.q, r2.recording.q, atol=1e-9)


def test_realtime_clock(panda, x_home):
    x0 = x_home
    # on a loaded machine 20 late commands in a row would stop the arm (the right reaction, but
    # not what this test is about): allow any number here
    cfg = LoopConfig(max_consecutive_misses=10**9)
    res = ControlLoop(panda, dsmotion.LinearDS(-np.eye(3), x0 + 0.05), cfg).run(0.3, realtime=True)
    assert res.realtime and res.n_ticks >= 300, (res.stop_reason, res.n_ticks, res.timing)
    assert res.wall_time >= 0.29  # it kept the wall clock (not a performance assertion)
    rec = res.recording
    lateness = rec.col("lateness_us")
    assert lateness.min() >= 0.0  # no tick starts before its deadline (the busy wait)
    # a deadline miss is a command ready more than `budget` (1 ms) after the deadline, and the
    # robot side treated exactly those commands as late (FLAG_LATE: the previous one was reused)
    ready = lateness + rec.col("controller_us")
    assert res.timing["deadline_misses"] == int(np.sum(ready > 1000.0))
    assert res.timing["late_commands"] == res.timing["deadline_misses"]
    late = (rec.flags & FLAG_LATE) != 0
    assert np.array_equal(late, ready > 1000.0)


def test_callback_api_and_rendering(panda, tmp_path, x_home):
    from dsmotion.robot.experiment import render_run

    x0 = x_home
    loop = ControlLoop(panda, dsmotion.LinearDS(-2 * np.eye(3), x0 + 0.05))
    loop.start(1.0)
    for _ in range(120):
        assert loop.step()
    res = loop.finish()
    assert res.n_ticks == 120 and res.stop_reason == "finished_early" and len(res.recording) == 120
    # offscreen rendering works where the machine can render, else it is skipped with a message
    frames, msg = render_run(panda, res.recording, tmp_path / "frames", every=60)
    if frames:
        assert len(frames) == 2 and all(f.stat().st_size > 0 for f in frames)
    else:
        assert msg.startswith("skipped") and "MUJOCO_GL" in msg


def test_recording_survives_interruption(panda, kin, tmp_path, x_home):
    x0 = x_home
    path = tmp_path / "run.dsrec"
    res = ControlLoop(
        panda,
        dsmotion.LinearDS(-2 * np.eye(3), x0 + 0.08),
        LoopConfig(record=path, flush_every=100),
    ).run(2.0)
    rec = load_recording(path)
    assert np.array_equal(rec.data, res.recording.data) and not rec.truncated
    assert rec.events[0]["event"] == "start" and rec.events[-1]["event"] == "end"
    assert rec.header["metadata"]["goal"] == pytest.approx((x0 + 0.08).tolist())
    Rs = rec.tcp_rotations()
    assert np.allclose(Rs[-1], kin.fk(rec.q[-1])[1], atol=1e-9)
    # a file cut in the middle of a row keeps every complete row
    raw = path.read_bytes()
    cut = tmp_path / "cut.dsrec"
    cut.write_bytes(raw[: len(raw) - 1000])
    part = load_recording(cut)
    assert part.truncated and 0 < len(part) < len(rec)
    assert np.array_equal(part.data, rec.data[: len(part)])
    csv = tmp_path / "run.csv"
    rec.to_csv(csv)
    assert csv.read_text().splitlines()[0].startswith("t,q1,")
    with pytest.raises(dsmotion.ModelFileError):
        load_recording(csv)


def test_bad_inputs(panda):
    ds2 = dsmotion.LinearDS(-np.eye(2), np.zeros(2))
    with pytest.raises(InvalidParameterError, match="3-D"):
        ControlLoop(panda, ds2)
    with pytest.raises(InvalidParameterError, match="limiter_side"):
        LoopConfig(limiter_side="cloud")
    with pytest.raises(InvalidParameterError, match="drop_rate"):
        FaultConfig(drop_rate=1.5)
    ds = dsmotion.LinearDS(-np.eye(3), np.array([0.5, 0.0, 0.4]))
    with pytest.raises(InvalidParameterError, match="duration"):
        ControlLoop(panda, ds).run(-1.0)
    with pytest.raises(InvalidInputError, match="q0"):
        ControlLoop(panda, ds).run(1.0, q0=np.zeros(7))  # joint 4 outside its range
    with pytest.raises(InvalidParameterError, match="speed"):
        ControlLoop(panda, _NaNAfter([0.5, 0, 0.4], 10), LoopConfig(speed=0.1))


def test_loop_config_groups_and_flat_options(tmp_path):
    """LoopConfig: flat options (as the docs show) go to their frozen group; groups can be given
    whole and a flat option overrides their field; to_dict is the flat dict of the recordings."""
    from dataclasses import FrozenInstanceError, replace

    from dsmotion.robot.loop import OPTION_GROUPS, ControllerConfig, SafetyConfig

    c = LoopConfig(soft_start=False, reach=0.8, record=tmp_path / "r.dsrec", limiter_side="pc")
    assert c.controller.soft_start is False and c.soft_start is False
    assert c.safety.reach == 0.8 and c.franka.limiter_side == "pc" and c.franka.reflex
    assert c.recording.record == tmp_path / "r.dsrec"
    with pytest.raises(FrozenInstanceError):
        c.soft_start = True
    with pytest.raises(FrozenInstanceError):
        c.controller.soft_start = True
    g = LoopConfig(
        safety=SafetyConfig(reach=0.7, joint_margin=0.05),
        reach=0.9,
        controller=ControllerConfig(speed=0.1),
    )
    assert g.reach == 0.9 and g.joint_margin == 0.05 and g.speed == 0.1
    # the copies callers make: through the flat dict, the groups' __dict__ (robot/experiment.py)
    # and dataclasses.replace
    assert LoopConfig(**{**c.to_dict(), "record": c.record}) == c
    assert LoopConfig(**{**c.__dict__, "keep_in_memory": False}).keep_in_memory is False
    assert replace(c, soft_start=True).soft_start is True and c.soft_start is False
    d = LoopConfig().to_dict()
    assert set(d) == set(OPTION_GROUPS) and json.loads(json.dumps(d))["reach"] == 0.95
    assert list(d)[:3] == ["soft_start", "soft_start_params", "speed"]  # the recorded order
    assert LoopConfig(workspace_lo=[-1, -1, 0.1]).workspace_lo == (-1, -1, 0.1)  # stored frozen
    with pytest.raises(InvalidParameterError, match="soft_strat"):
        LoopConfig(soft_strat=False)
    with pytest.raises(InvalidParameterError, match="`safety`"):
        LoopConfig(safety={"reach": 0.8})


def test_loop_config_reach_center_is_validated(panda):
    """reach_center was not checked: two values failed at run() with a ValueError from unpacking
    inside the tick's setup; NaN passed and disabled the reach-sphere check."""
    for bad in ((0.0, 0.0), (0.0, float("nan"), 0.3), "abc", None):
        with pytest.raises(InvalidParameterError, match="reach_center"):
            LoopConfig(reach_center=bad)


def test_rate_limiter_velocity_change_is_a_read_only_view():
    r = RateLimiter.from_limits(PANDA_LIMITS, 1e-3)
    r.reset(np.full(7, 0.1), np.full(7, 2.0))
    b = r.velocity_change
    assert np.allclose(b, r.acceleration * 1e-3, rtol=0, atol=1e-18)
    with pytest.raises(ValueError):
        b[0] = 1.0
    r.step(np.zeros(7))
    assert np.allclose(r.velocity_change, r.acceleration * 1e-3, rtol=0, atol=1e-18)


# ----------------------------------------------------------------------------------- demos
def test_teacher_paths_minimum_jerk():
    for p in PATTERNS:
        paths = teacher_paths(p, 5, seed=0)
        goals = np.array([tp.goal for tp in paths])
        assert np.allclose(goals, goals[0])
        for tp in paths:
            assert 2.0 <= tp.duration <= 4.0
            pos, vel = tp.at([0.0, tp.duration])
            assert np.allclose(vel, 0.0) and np.allclose(pos[1], tp.goal)
    # pattern 1 runs from negative y to positive y
    tp = teacher_paths(1, 1)[0]
    assert tp.start[1] < -0.2 and tp.goal[1] > 0.2


def test_demonstrations_from_joint_recordings(panda, tmp_path):
    recs = record_demonstrations(panda, 2, n_demos=2, seed=1)
    assert all(r.q.shape[1] == 7 and np.allclose(np.diff(r.t), 1e-3) for r in recs)
    demos = joint_recordings_to_demonstrations(recs, panda, downsample=10)
    assert demos.n_demos == 2 and demos.dim == 3
    assert np.linalg.norm(demos.goal - np.array(PATTERNS[2].goal)) < 1e-3  # metres
    speeds = np.concatenate([np.linalg.norm(tr.velocities, axis=1) for tr in demos])
    assert 0.1 < speeds.max() < 1.0  # m/s
    dh = joint_recordings_to_demonstrations(recs, fk="dh", downsample=10)
    assert np.allclose(dh[0].positions, demos[0].positions, atol=1e-9)
    for suffix in ("npz", "csv"):
        path = tmp_path / f"demos.{suffix}"
        save_joint_recordings(recs, path)
        back = load_joint_recordings(path)
        assert [r.label for r in back] == [r.label for r in recs]
        assert np.allclose(back[1].q, recs[1].q) and np.allclose(back[1].t, recs[1].t)
    # a user's own CSV with just t, q1..q7
    own = tmp_path / "own.csv"
    rows = ["t," + ",".join(f"q{j}" for j in range(1, 8))]
    rows += [
        f"{float(t)!r}," + ",".join(repr(float(v)) for v in q) for t, q in zip(recs[0].t, recs[0].q)
    ]
    own.write_text("\n".join(rows) + "\n")
    mine = joint_recordings_to_demonstrations(load_joint_recordings(own), panda, downsample=10)
    assert np.allclose(mine[0].positions, demos[0].positions)
    bad = tmp_path / "bad.csv"
    bad.write_text("t,q1,q2\n0,0,0\n")
    with pytest.raises(DemonstrationError, match="missing column"):
        load_joint_recordings(bad)
    with pytest.raises(DemonstrationError):
        JointRecording(np.array([0.0, 0.0]), np.zeros((2, 7)))


def test_experiment_small(tmp_path):
    from dsmotion.robot.experiment import experiment_tables, run_experiment

    s = run_experiment(
        "linear", 3, duration=5.0, out_dir=tmp_path, n_reproductions=2, n_demos=2, figure=True
    )
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved["method"] == "linear" and saved["pattern"] == 3 and len(saved["runs"]) == 2
    for key in ("cumulative_error", "cumulative_similarity", "cosine_similarity"):
        assert math.isfinite(saved["measures"][key])
    assert saved["measures"]["cumulative_similarity"] == pytest.approx(
        100 / (1 + saved["measures"]["cumulative_error"])
    )
    for key in ("compute_median_us", "compute_p99_us", "compute_max_us", "deadline_misses"):
        assert key in saved["timing"]
    assert saved["limits"]["jerk_violations"] == 0
    assert all(
        r["stop_reason"] in ("goal_reached", "duration") or r["safety_stop"] for r in saved["runs"]
    )
    assert (tmp_path / "reproductions.png").stat().st_size > 1000 and (
        tmp_path / "run_0.dsrec"
    ).is_file()
    md = experiment_tables([s])
    assert "Table 5.1" in md and "| pattern 3 |" in md and "Table 5.3" in md
