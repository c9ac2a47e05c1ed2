"""The FR3 in the in-process simulation: its model (franky-sim's URDF), its limits and the
position-dependent joint velocity limits in the robot-side rate limiter.

Needs the sim extras and franky-sim's URDF (the ``franka`` extra, installed in CI)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("mujoco", reason="needs the sim extra")
pytest.importorskip("pinocchio", reason="needs the sim extra")
pytest.importorskip("franky_sim", reason="the FR3 model is franky-sim's URDF (franka extra)")

import dsmotion
from dsmotion.data import load_npz
from dsmotion.errors import InvalidParameterError
from dsmotion.robot.kinematics import PandaKinematics, dh_forward_kinematics
from dsmotion.robot.limits import PANDA_LIMITS, RateLimiter
from dsmotion.robot.loop import ControlLoop, LoopConfig
from dsmotion.robot.loop.franka_side import _with_fr3_velocity_law
from dsmotion.robot.mjcf import tcp_mismatch
from dsmotion.robot.panda import Q_HOME, build_panda
from dsmotion.robot.robot_limits import FR3_LIMITS, joint_velocity_limits


@pytest.fixture(scope="module")
def fr3():
    return build_panda(robot_model="fr3")


def test_fr3_model_has_the_fr3s_names_limits_and_kinematics(fr3):
    assert fr3.robot_model == "fr3" and fr3.tcp_frame_name == "fr3_hand_tcp"
    assert fr3.limits is FR3_LIMITS and fr3.limits.velocity_law == "fr3"
    assert fr3.mj_model.joint(fr3.mj_model.jnt_qposadr.argmin()).name.startswith("fr3_")
    assert np.allclose(fr3.limits.q_max, [2.9007, 1.8361, 2.9007, -0.1169, 2.8763, 4.6216, 3.0508])
    assert np.allclose(fr3.limits.velocity, [2.62] * 4 + [5.26, 4.18, 5.26])
    assert np.all(fr3.limits.acceleration == 10.0) and np.all(fr3.limits.jerk == 5000.0)
    # MuJoCo and Pinocchio agree, and both follow Franka's DH parameters (same as the Panda's)
    assert tcp_mismatch(fr3) < 1e-9
    kin = PandaKinematics(fr3)
    for q in (Q_HOME, Q_HOME + 0.3):
        kin.update(q)
        T = dh_forward_kinematics(q, frame="tcp")
        assert np.allclose(kin.position, T[:3, 3], atol=1e-6)
    assert build_panda().limits is PANDA_LIMITS and build_panda().robot_model == "fer"
    with pytest.raises(InvalidParameterError, match="robot_model"):
        build_panda(robot_model="ur5")


def test_fr3_rate_limiter_follows_the_position_dependent_limits():
    # joint 1 pushed towards its upper limit at full speed: the robot-side limiter must slow it
    # down along the FR3's law (× the commanded fraction 0.98) and stop it before q_max
    scale, dt = 0.98, 1e-3
    lim = RateLimiter.from_limits(FR3_LIMITS.scaled(scale), dt)
    step = lim.stepper()
    q = Q_HOME.copy()
    q[0] = 1.5
    guard = _with_fr3_velocity_law(lambda k: None, lim, q, scale)
    target, out = np.zeros(7), np.zeros(7)
    target[0] = 5.0
    worst, over, q_peak = -np.inf, -np.inf, q[0]
    for k in range(4000):
        guard(k)
        step(target, out)
        lo, up = joint_velocity_limits("fr3", q)
        worst = max(worst, out[0] - scale * (up[0] + 1e-3))
        over = max(over, out[0] - (up[0] + 1e-3))  # against the law itself (without ε)
        q += out * dt
        q_peak = max(q_peak, q[0])
    # the commanded fraction of the law, up to the jerk-limited lag behind a bound that shrinks
    # as the joint approaches its limit; never over what the robot checks
    assert worst < 3e-3 and over <= 1e-12, (worst, over)
    assert 2.6 < q_peak < FR3_LIMITS.q_max[0]
    assert abs(out[0]) < 0.05  # it came to (near) rest at the limit


def _towards_joint_1_limit(fr3, q1):
    """The arm at Q_HOME with joint 1 at ``q1`` (near its upper limit) and a DS that moves the
    TCP 0.3 m tangentially, turning joint 1 towards that limit; the workspace opened wide."""
    q0 = Q_HOME.copy()
    q0[0] = q1
    kin = PandaKinematics(fr3)
    kin.update(q0)
    p = np.array(kin.position)
    d = np.array([-p[1], p[0], 0.0]) / np.hypot(p[0], p[1])
    ds = dsmotion.LinearDS(-6.0 * np.eye(3), p + 0.3 * d)
    wide = {"workspace_lo": [-1.0, -1.0, 0.05], "workspace_hi": [1.0, 1.0, 1.2], "reach": 1.5}
    return q0, ds, {**wide, "limit_gain": 0.0}


def test_fr3_reflex_checks_the_position_dependent_velocity_limits(fr3):
    # no rate limiter, reflex on: joint 1 turns towards its upper limit at ~0.2 rad/s, far under
    # the FR3's constant 2.62 rad/s but over its position-dependent limit there; the old reflex
    # (constant maxima) let it run on
    q0, ds, opts = _towards_joint_1_limit(fr3, 2.70)
    cfg = LoopConfig(**opts, rate_limit=False, reflex_check=True, lowpass_cutoff=20.0)
    res = ControlLoop(fr3, ds, cfg).run(2.0, q0=q0)
    assert res.safety_stop and res.stop_reason == "limit_violation", res.stop_detail
    assert "joint 1 velocity" in res.stop_detail and "position-dependent" in res.stop_detail
    rec = res.recording
    assert np.max(np.abs(rec.qd_cmd[:, 0])) < 0.5 * FR3_LIMITS.velocity[0]
    k = int(np.argmax(rec.qd_cmd[:, 0]))  # the fastest tick, where the law was exceeded
    assert rec.q[k, 0] > 2.7 and joint_velocity_limits("fr3", rec.q[k])[1][0] < rec.qd_cmd[k, 0]
    # the robot-side limiter keeps to the law: the same motion with it and the reflex runs through
    q0, ds, opts = _towards_joint_1_limit(fr3, 2.70)
    ok = ControlLoop(fr3, ds, LoopConfig(**opts, posture_gain=0.0, reflex_check=True)).run(
        2.0, q0=q0
    )
    assert ok.stop_reason == "goal_reached" and not ok.safety_stop, ok.stop_detail
    assert ok.recording.q[:, 0].max() > 2.74  # it did reach the zero of joint 1's law


def test_fr3_pc_side_limiter_keeps_libfrankas_margin_to_the_velocity_law(fr3):
    # the PC-side limiter smooths with the previous tick's bounds; without libfranka's 1e-3 rad/s
    # margin joint 1, driven into the zero of its law, tripped the reflex (on by default here)
    q0, ds, opts = _towards_joint_1_limit(fr3, 2.70)
    for soft_start in (True, False):
        cfg = LoopConfig(**opts, posture_gain=0.0, limiter_side="pc", soft_start=soft_start)
        assert cfg.franka.reflex
        res = ControlLoop(fr3, ds, cfg).run(2.0, q0=q0)
        assert res.stop_reason == "goal_reached" and not res.safety_stop, res.stop_detail
        rec = res.recording
        assert rec.q[:, 0].max() > 2.74
        for k in range(0, len(rec.q), 7):
            lo, up = joint_velocity_limits("fr3", rec.q[k])
            assert lo[0] - 1e-3 <= rec.qd_cmd[k, 0] <= up[0] + 1e-3 + 1e-9


def test_fr3_reproduction_in_process(fr3, tmp_path):
    kin = PandaKinematics(fr3)
    kin.update(Q_HOME)
    goal = np.array(kin.position) + np.array([0.1, -0.1, -0.1])
    cfg = LoopConfig(record=tmp_path / "fr3.dsrec")
    res = ControlLoop(fr3, dsmotion.LinearDS(-2.0 * np.eye(3), goal), cfg).run(4.0, q0=Q_HOME)
    assert res.stop_reason == "goal_reached" and not res.safety_stop, res.stop_detail
    assert res.limits["velocity_violations"] == 0 and res.limits["jerk_violations"] == 0
    header = json.loads(json.dumps(fr3.info()))
    assert header["robot_model"] == "fr3"


def test_cli_sim_runs_the_fr3(tmp_path, capsys):
    from dsmotion.cli import main

    out = tmp_path / "sim"
    argv = ["sim", "--method", "linear", "--pattern", "3", "--duration", "2", "--out", str(out)]
    assert main([*argv, "--robot-model", "fr3"]) == 0, capsys.readouterr()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["robot_model"] == "fr3" and len(summary["runs"]) == 5
    # the model file names the Cartesian demonstrations and their box (plot/eval open it)
    meta = json.loads((out / "model.json").read_text())["metadata"]
    assert meta["data"] == f"npz:{(out / 'demonstrations.npz').resolve()}"
    demos = load_npz(out / "demonstrations.npz")
    lo, hi = demos.bounding_box()
    assert np.allclose(meta["bounds"], [lo, hi])
    capsys.readouterr()
    assert main([*argv, "--robot-model", "ur5"]) == 2  # a usage error naming the choices
    assert "fr3" in capsys.readouterr().err


@pytest.mark.parametrize(
    "kw",
    [
        {"rate_limit": False, "reflex_check": True, "lowpass_cutoff": 20.0},
        {"posture_gain": 0.0, "reflex_check": True},
        {"posture_gain": 0.0, "limiter_side": "pc"},
    ],
)
def test_fr3_core_smoothing_equals_the_python_smoothing(fr3, monkeypatch, kw):
    """The FR3's velocity law with the robot side in the core (``robot.loop.core_tick``): the
    limiter's and the reflex's position-dependent bounds are set in Python each tick, the rest
    runs in the core; the recordings, stop reasons and messages equal the Python path's."""
    from dsmotion.robot.loop import COLUMNS
    from dsmotion.robot.loop import core_tick as T

    q0, ds, opts = _towards_joint_1_limit(fr3, 2.70)
    runs = []
    for flag in (False, True):
        monkeypatch.setattr(T, "CORE_SMOOTHING", flag)
        runs.append(ControlLoop(fr3, ds, LoopConfig(**opts, **kw)).run(2.0, q0=q0))
    keep = [i for i, c in enumerate(COLUMNS) if not c.endswith("_us")]
    np.testing.assert_array_equal(*(r.recording.data[:, keep] for r in runs))
    assert runs[0].stop_reason == runs[1].stop_reason and runs[0].stop_detail == runs[1].stop_detail
