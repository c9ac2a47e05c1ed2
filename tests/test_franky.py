"""The Franka backend through franky and libfranka, against franky-sim (an FR3 in MuJoCo).

CI installs the ``franka`` extra (``.ci/run``), so these tests run there: a franky-sim server is
started headless on a free loopback address (libfranka's ports 1337/1338 are fixed, the address is
free) and always stopped; a 2 s reproduction of a 3-D linear DS whose goal is a few cm from the
FR3's start pose must move toward the goal without a reflex or libfranka error, and its recording
must be complete.
"""

from __future__ import annotations

import json
import os
import socket
import sys

import numpy as np
import pytest

import dsmotion as dm
from dsmotion.cli import main
from dsmotion.robot.franky_backend import (
    FRANKY_COLUMNS,
    NAN_COLUMNS,
    FrankaExtraMissingError,
    FrankyConfig,
    connect,
    import_franky,
    run_franky,
)
from dsmotion.robot.franky_sim import FrankySim, FrankySimError
from dsmotion.robot.loop import load_recording
from dsmotion.robot.robot_limits import (
    FER_JOINT_VELOCITY,
    detect_robot_model,
    joint_speed_scale,
    joint_velocity_limits,
)

pytestmark = pytest.mark.timeout(180)

OFFSET = np.array([0.04, -0.03, -0.03])  # goal − start [m]: 5.8 cm away
DURATION = 2.0


@pytest.fixture(scope="module")
def sim():
    with FrankySim() as s:
        yield s


@pytest.fixture(scope="module")
def robot(sim):
    return connect(sim.hostname)


def _model(robot) -> tuple[object, np.ndarray]:
    x0 = np.asarray(robot.state.O_T_EE.translation, float)
    return dm.LinearDS(-2.0 * np.eye(3), x0 + OFFSET), x0


def test_reproduction_moves_toward_the_goal_without_reflex(robot, tmp_path):
    model, x0 = _model(robot)
    rec_path = tmp_path / "run.dsrec"
    res = run_franky(model, robot, FrankyConfig(duration=DURATION, record=rec_path))
    d0 = float(np.linalg.norm(OFFSET))
    assert res.start_distance == pytest.approx(d0, abs=2e-3)
    # Linear DS, rate 2/s with a 0.5 s soft start: about e^-3 of the distance is left after
    # 2 s; require at least half of it covered (robust to a loaded machine).
    assert res.final_distance < 0.5 * d0, res.summary()
    assert not res.safety_stop and res.stop_reason in ("duration", "goal_reached"), res.summary()
    assert res.franka_errors == ""
    assert not robot.has_errors
    # libfranka's success rate is reported but not tight on a loaded 2-core machine
    assert 0.0 < res.success_rate_min <= res.success_rate_mean <= 1.0
    # auto detects franky-sim's FR3 from its URDF: its 9 m/s² and 4500 m/s³ (not the FER's 13
    # and 6500) x dynamics factor 0.9; its 3.0 m/s is capped by franky 2.0's own maximum
    # (1.7 m/s, which it cannot raise), x safety factor 0.5
    assert res.robot_model == "fr3"
    assert res.limits_used == pytest.approx((0.85, 8.1, 4050.0))
    assert res.speed["ours_max"] <= 0.85 + 1e-9
    # our code per cycle is timed, and the loop updated the motion at a useful rate
    assert res.timing["controller_median_us"] > 0 and res.timing["update_median_us"] > 0
    assert res.n_cycles > 200

    rec = load_recording(rec_path)
    assert not rec.truncated and len(rec) == res.n_cycles
    assert rec.columns == FRANKY_COLUMNS
    assert [e["event"] for e in rec.events] == ["start", "finish", "end"]
    # one row per new robot state, on the robot's clock (1 ms steps), which ran the full 2 s
    t = rec.col("t")
    assert np.all(np.diff(t) >= 0.001 - 1e-9) and t[-1] >= DURATION - 0.002
    assert rec.header["metadata"]["clock"] == "robot"
    assert res.timing["robot_time_s"] == pytest.approx(t[-1])
    x = rec.tcp
    assert np.allclose(x[0], x0, atol=2e-3)
    dist = np.linalg.norm(x - (x0 + OFFSET), axis=1)
    assert dist[-1] < 0.5 * d0 and dist[-1] < dist[len(dist) // 2] < dist[0]
    for c in NAN_COLUMNS:
        assert np.all(np.isnan(rec.col(c))), c
    applies = [
        c for c in FRANKY_COLUMNS if c not in NAN_COLUMNS and c not in ("vx_m", "vy_m", "vz_m")
    ]
    assert np.all(np.isfinite(rec.data[:, [FRANKY_COLUMNS.index(c) for c in applies]]))
    # the soft start (Eq. 2.24): the command at t≈0 is m/(1+e^{k t0}) = 1/(1+e^5) of f(x0)
    v0 = np.linalg.norm(rec.task_velocity[0, :3])
    assert v0 < 0.05 * np.linalg.norm(2.0 * OFFSET)
    # libfranka's commanded velocity follows ours
    assert res.speed["commanded_max"] == pytest.approx(res.speed["ours_max"], rel=0.1)
    # orientation held within a few mrad
    assert np.max(np.linalg.norm(rec.orientation_error, axis=1)) < 0.02


def test_model_error_stops_with_the_ramp(robot, tmp_path):
    model, _ = _model(robot)

    class Faulty:
        goal = model.goal
        dim = 3

        def __init__(self) -> None:
            self.n = 0

        def velocity(self, x):
            self.n += 1
            if self.n > 300:
                raise RuntimeError("boom")
            return model.velocity(x)

    res = run_franky(Faulty(), robot, FrankyConfig(duration=DURATION, record=tmp_path / "f.dsrec"))
    assert res.stop_reason == "model_error" and res.safety_stop
    assert "boom" in res.stop_detail
    assert res.franka_errors == "" and not robot.has_errors
    ev = load_recording(tmp_path / "f.dsrec").events
    assert [e["event"] for e in ev] == ["start", "stop", "end"]
    _assert_at_rest(robot)


def _assert_at_rest(robot, window_ms: int = 50) -> None:
    """The ramp ended: libfranka's last command is (nearly) zero and the hand does not move
    over ``window_ms`` of the robot's clock."""
    st0 = robot.state
    assert np.linalg.norm(np.asarray(st0.O_dP_EE_c.linear)) < 2e-3
    x0, t0 = np.asarray(st0.O_T_EE.translation, float), st0.time.to_msec()
    while (st := robot.state).time.to_msec() < t0 + window_ms:
        pass
    assert np.linalg.norm(np.asarray(st.O_T_EE.translation, float) - x0) < 1e-4


def test_nan_model_is_a_safety_stop(robot):
    model, _ = _model(robot)

    class NaNModel:
        goal = model.goal
        dim = 3

        def velocity(self, x):
            return np.array([np.nan, 0.0, 0.0])

    res = run_franky(NaNModel(), robot, FrankyConfig(duration=DURATION))
    assert res.stop_reason == "nan_command" and res.safety_stop and res.n_cycles == 1


def test_bad_model_and_config_are_typed_errors(robot):
    with pytest.raises(ValueError, match="model"):
        run_franky(dm.LinearDS(-np.eye(2), np.zeros(2)), robot, FrankyConfig(duration=1.0))
    # a model learnt in millimetres: refused before the arm moves, with the likely cause
    x0 = np.asarray(robot.state.O_T_EE.translation, float)
    mm = dm.LinearDS(-2.0 * np.eye(3), 1000.0 * (x0 + OFFSET))
    with pytest.raises(dm.InvalidParameterError, match=r"outside the workspace box.*millimetres"):
        run_franky(mm, robot, FrankyConfig(duration=1.0))
    np.testing.assert_allclose(np.asarray(robot.state.O_T_EE.translation, float), x0, atol=1e-4)
    with pytest.raises(ValueError, match="goal_check"):
        FrankyConfig(goal_check="yes")
    with pytest.raises(ValueError, match="robot_model"):
        FrankyConfig(robot_model="ur5")
    with pytest.raises(ValueError, match="safety_factor"):
        FrankyConfig(safety_factor=1.5)
    assert FrankyConfig(robot_model="fr3", safety_factor=1.0, dynamics_factor=1.0).limits(
        (9.9, 99.0, 9e4)
    ) == (
        3.0,
        9.0,
        4500.0,
    )
    assert FrankyConfig(robot_model="fer", safety_factor=0.5, dynamics_factor=1.0).limits(
        (9.9, 99.0, 9e4)
    ) == (
        0.85,
        13.0,
        6500.0,
    )


def test_cli_start_sim_runs_and_writes_the_recording(robot, tmp_path, capsys):
    # a second simulator (libfranka allows one client per robot): on the next free address;
    # its FR3 starts in the same pose as the fixture's
    model, _ = _model(robot)
    mp = tmp_path / "m.json"
    model.save(str(mp))
    out = tmp_path / "out"
    code = main(
        ["run", str(mp), "--robot", "franky", "--start-sim", "--duration", "1", "--out", str(out)]
    )
    assert code == 0, capsys.readouterr()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["final_distance"] < summary["start_distance"] - 0.01
    assert len(load_recording(out / "run.dsrec")) > 100


def test_cli_start_sim_on_a_taken_address_fails_clearly(sim, tmp_path, capsys):
    mp = tmp_path / "m.json"
    dm.LinearDS(-np.eye(3), np.array([0.5, 0.0, 0.5])).save(str(mp))
    code = main(["run", str(mp), "--start-sim", "--ip", sim.hostname, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and "already in use" in err and "1337" in err
    with pytest.raises(FrankySimError, match="already in use"):
        FrankySim(hostname=sim.hostname).start()


def test_sim_is_killed_on_an_exception():
    with pytest.raises(RuntimeError, match="inside"):
        with FrankySim() as s:
            pid, host = s.proc.pid, s.hostname
            with socket.create_connection((host, 1337), timeout=2):
                pass
            raise RuntimeError("inside")
    assert s.proc.poll() is not None
    with pytest.raises(ProcessLookupError):
        os.killpg(pid, 0)  # the whole process group is gone


def test_missing_extra_is_a_typed_error(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "franky", None)
    with pytest.raises(FrankaExtraMissingError, match=r"pip install 'dsmotion\[franka\]'"):
        import_franky()
    mp = tmp_path / "m.json"
    dm.LinearDS(-np.eye(3), np.array([0.5, 0.0, 0.5])).save(str(mp))
    assert main(["run", str(mp), "--ip", "127.0.0.1", "--out", str(tmp_path / "o")]) == 2
    assert "dsmotion[franka]" in capsys.readouterr().err


def test_steep_field_is_braked_near_the_goal_and_arrives(robot):
    # A steep field (40/s: 2.3 m/s at 5.8 cm) through Ruckig's finite acceleration overshoots and
    # oscillates about the goal if the command is not capped; the braking cap
    # ‖v‖ <= sqrt(brake_fraction · a · ‖x − x*‖) keeps it within what the robot can follow.
    x0 = np.asarray(robot.state.O_T_EE.translation, float)
    model = dm.LinearDS(-40.0 * np.eye(3), x0 + OFFSET)
    c = FrankyConfig(duration=3.0)
    res = run_franky(model, robot, c)
    assert res.stop_reason == "goal_reached" and not res.safety_stop, res.summary()
    assert res.franka_errors == ""
    d = res.data
    i = FRANKY_COLUMNS.index
    v = np.linalg.norm(d[:, i("vx") : i("vx") + 3], axis=1)
    dist = np.linalg.norm(d[:, i("x") : i("x") + 3] - (x0 + OFFSET), axis=1)
    cap = np.sqrt(c.brake_fraction * res.limits_used[1] * dist)
    assert np.all(v <= cap + 1e-9)
    # it did not pass through the goal: the distance decreases monotonically (up to noise)
    assert np.all(np.diff(dist) < 1e-4)


# --- the robot models' limits (libfranka rate_limiting.h; no robot needed) -----------------


def test_fr3_joint_velocity_limits_are_the_tighter_of_the_two_published_laws():
    # libfranka computeUpperLimitsJointVelocity / computeLowerLimitsJointVelocity, joint 1:
    # min(2.62, max(0, -0.30 + sqrt(12 (2.7501 - q)))) - 1e-3 and its mirror image
    q = np.array([2.5, -1.0, 0.0, -2.0, 0.0, 1.5, 3.0])
    lo, up = joint_velocity_limits("fr3", q)
    assert up[0] == pytest.approx(min(2.62, -0.30 + np.sqrt(12.0 * (2.7501 - 2.5))) - 1e-3)
    assert lo[0] == pytest.approx(-2.62 + 1e-3)  # far from the lower position limit
    assert up[1] == pytest.approx(2.62 - 1e-3)
    assert lo[1] == pytest.approx(0.20 - np.sqrt(5.17 * (1.7918 - 1.0)) + 1e-3)
    assert up[3] == pytest.approx(min(2.62, -0.30 + np.sqrt(8.0 * (-0.1458 + 2.0))) - 1e-3)
    assert lo[5] == pytest.approx(max(-4.18, 0.35 - np.sqrt(11.0 * (-0.54092 + 1.5))) + 1e-3)
    assert up[6] == pytest.approx(max(0.0, -0.35 + np.sqrt(34.0 * (3.0196 - 3.0))) - 1e-3)
    # at joint 1 = 2.04 rad Franka's documented law binds (offset 0.6599, 2 q̈_dec = 12, q_max
    # 2.9007): 2.5527 rad/s where libfranka's header allows 2.6178
    lo, up = joint_velocity_limits("fr3", np.array([2.04, 0.0, 0.0, -1.5, 0.0, 2.0, 0.0]))
    docs = -0.6599 + np.sqrt(12.0 * (2.9007 - 2.04))
    assert docs < -0.30 + np.sqrt(12.0 * (2.7501 - 2.04))
    assert up[0] == pytest.approx(docs - 1e-3)
    # at a position limit a joint may not move further (velocity limit <= 0 towards it)
    at_limit = np.array([2.7501, 0.0, 0.0, -1.5, 0.0, 2.0, 0.0])
    lo, up = joint_velocity_limits("fr3", at_limit)
    assert up[0] <= 0.0 and lo[0] == pytest.approx(-2.62 + 1e-3)
    # the FER's are constant; "auto" is the tighter of both
    lo_f, up_f = joint_velocity_limits("fer", q)
    assert np.array_equal(up_f, FER_JOINT_VELOCITY) and np.array_equal(lo_f, -up_f)
    lo_a, up_a = joint_velocity_limits("auto", q)
    lo3, up3 = joint_velocity_limits("fr3", q)
    assert np.array_equal(up_a, np.minimum(up3, up_f))
    assert np.array_equal(lo_a, np.maximum(lo3, lo_f))
    with pytest.raises(ValueError, match="robot_model"):
        joint_velocity_limits("ur5", q)


def test_joint_speed_scale_keeps_predicted_joint_velocities_within_the_limits():
    rng = np.random.default_rng(3)
    J = rng.normal(size=(6, 7))
    q = np.array([0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 0.0])
    lo, up = joint_velocity_limits("fr3", q)

    def predicted(xi):
        return J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), xi)

    small = np.array([0.01, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert joint_speed_scale("fr3", q, J, small[:3], small[3:]) == 1.0
    big = np.array([5.0, -3.0, 2.0, 1.0, 0.0, 0.5])
    s = joint_speed_scale("fr3", q, J, big[:3], big[3:], margin=0.9)
    assert 0.0 < s < 1.0
    qd = predicted(s * big)
    lim = np.where(qd > 0, up, -lo) * 0.9
    assert np.all(np.abs(qd) <= lim + 1e-9)
    assert np.max(np.abs(qd) / lim) == pytest.approx(1.0)  # the binding joint is at its limit
    # at joint 1's upper position limit, a twist that moves joint 1 further is stopped
    q_lim = q.copy()
    q_lim[0] = 2.7501
    J1 = np.zeros((6, 7))
    J1[0, 0] = J1[1, 1] = J1[2, 2] = J1[3, 3] = J1[4, 4] = J1[5, 5] = 1.0
    assert joint_speed_scale("fr3", q_lim, J1, np.array([0.1, 0, 0]), np.zeros(3)) == 0.0
    assert joint_speed_scale("fr3", q_lim, J1, np.array([-0.1, 0, 0]), np.zeros(3)) == 1.0


def test_robot_model_is_detected_from_the_urdf():
    class R:
        def __init__(self, urdf):
            self.model_urdf = urdf

    assert detect_robot_model(R('<?xml version="1.0" ?> <robot name="fr3"> <link/>')) == "fr3"
    assert detect_robot_model(R("<robot name='panda'>")) == "fer"
    assert detect_robot_model(R("<robot name='ur5'>")) == "auto"
    assert detect_robot_model(object()) == "auto"
    # the Cartesian limits of each model (libfranka rate_limiting.h), franky's own as the cap
    fr3 = FrankyConfig(safety_factor=1.0, dynamics_factor=1.0).limits((9.9, 99.0, 9e4), "fr3")
    fer = FrankyConfig(safety_factor=1.0, dynamics_factor=1.0).limits((9.9, 99.0, 9e4), "fer")
    assert fr3 == (3.0, 9.0, 4500.0) and fer == (1.7, 13.0, 6500.0)


def test_joint_limits_scale_the_twist_on_the_robot(robot):
    # a margin of 2 % of the FR3's joint velocity limits binds for a 5.8 cm reach at up to
    # 0.12 m/s: the twist is scaled (recorded) and the measured joint velocities stay near it
    model, _ = _model(robot)
    c = FrankyConfig(duration=1.0, joint_limit_margin=0.02)
    res = run_franky(model, robot, c)
    assert res.franka_errors == "" and not res.safety_stop, res.summary()
    assert res.speed["joint_limit_scaled_cycles"] > 0 and res.speed["joint_limit_scale_min"] < 1
    d = res.data
    i = FRANKY_COLUMNS.index
    q, qd = d[:, i("q1") : i("q1") + 7], d[:, i("qd1") : i("qd1") + 7]
    lim = np.array([np.maximum(*np.abs(joint_velocity_limits("fr3", qq))) for qq in q])
    # the robot's own IK and Ruckig's smoothing differ a little from our prediction
    assert np.max(np.abs(qd) / lim) < 0.02 * 1.5
    free = run_franky(model, robot, FrankyConfig(duration=1.0, joint_limits="off"))
    assert free.speed["joint_limit_scaled_cycles"] == 0
    assert free.final_distance < res.final_distance  # the limit slowed the reach down


class _SlowClockRobot:
    """A stand-in for franky.Robot whose clock runs at ``rate`` × real time (franky-sim on a
    loaded machine): a state every robot millisecond, the hand still (enough to check the clock
    of the loop: the soft start, the duration and the rows follow the robot's time).  Its clock
    never skips a state (at most 1 ms per read), so a stall of the test process on a loaded CI
    machine (a 160 ms pause once put the last row at 0.44 s) delays the robot's time instead of
    jumping it past the run's end."""

    class _Limit:
        def __init__(self, v):
            self.v = v

        def get(self):
            return self.v

    def __init__(self, franky, rate):
        import time

        self._franky, self._rate, self._perf = franky, rate, time.perf_counter
        self._t0 = time.perf_counter()
        self._ms = 0
        self.translation_velocity_limit = self._Limit(1.7)
        self.translation_acceleration_limit = self._Limit(13.0)
        self.translation_jerk_limit = self._Limit(6500.0)
        self.model_urdf = '<robot name="fr3">'
        self.moves = 0

    @property
    def state(self):
        from types import SimpleNamespace

        f = self._franky
        wall_ms = int((self._perf() - self._t0) * self._rate * 1000.0)
        self._ms = ms = max(self._ms, min(wall_ms, self._ms + 1))
        zero = f.Twist([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        return SimpleNamespace(
            time=f.Duration(ms),
            O_T_EE=f.Affine([0.3, 0.0, 0.5], [1.0, 0.0, 0.0, 0.0]),
            q=list(Q_FR3),
            dq=[0.0] * 7,
            dq_d=[0.0] * 7,
            q_d=list(Q_FR3),
            tau_J=[0.0] * 7,
            O_dP_EE_c=zero,
            O_dP_EE_est=None,
            control_command_success_rate=1.0,
            last_motion_errors="",
        )

    @property
    def model(self):
        from types import SimpleNamespace

        J = np.hstack([np.eye(6), np.zeros((6, 1))])
        return SimpleNamespace(zero_jacobian=lambda frame, st: J)

    def move(self, motion, asynchronous=False):
        self.moves += 1

    def poll_motion(self):
        pass

    def join_motion(self):
        pass

    def recover_from_errors(self):
        pass


Q_FR3 = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)


def test_the_run_follows_the_robots_clock_not_the_wall_clock():
    # Regression: the duration was wall-clock time, so on franky-sim at ~0.4 x real time a 10 s
    # run ended after ~4 s of the robot's time (9 of 45 runs of the experiment "crawled").
    franky = import_franky()
    robot = _SlowClockRobot(franky, rate=0.25)
    goal = np.array([0.35, 0.0, 0.5])
    res = run_franky(dm.LinearDS(-np.eye(3), goal), robot, FrankyConfig(duration=0.4))
    assert res.stop_reason == "duration" and not res.safety_stop, res.summary()
    t = res.data[:, FRANKY_COLUMNS.index("t")]
    assert t[-1] == pytest.approx(0.4, abs=2e-3)  # 0.4 s of the robot's clock ...
    assert res.wall_time > 1.4  # ... took 1.6 s of wall clock at rate 0.25
    assert res.timing["robot_clock_rate"] == pytest.approx(0.25, rel=0.15)
    # one row per robot state (1 ms), each a motion update; the soft start on the robot's clock
    assert np.all(np.diff(t) >= 0.001 - 1e-9) and res.n_cycles > 300
    v = np.linalg.norm(
        res.data[:, FRANKY_COLUMNS.index("vx") : FRANKY_COLUMNS.index("vx") + 3], axis=1
    )
    s = 1.0 / (1.0 + np.exp(10.0 * (0.5 - t)))  # Eq. 2.24 with (m, k, t0) = (1, 10, 0.5)
    assert np.allclose(v, s * 0.05, rtol=1e-9, atol=1e-12)
    assert robot.moves >= res.n_cycles  # the updates, then the stop motion


def test_the_run_reports_progress_on_the_robots_clock():
    from dsmotion import _progress

    class Display:
        def __init__(self):
            self.tasks = {}

        def start(self, description, total):
            self.tasks[description] = [total, 0.0]
            return description

        def advance(self, handle, n):
            self.tasks[handle][1] += n

        def update(self, handle, description):
            pass

        def stop(self, handle):
            pass

    franky, display = import_franky(), Display()
    robot = _SlowClockRobot(franky, rate=1.0)
    with _progress.displaying(display):
        run_franky(dm.LinearDS(-np.eye(3), np.array([0.35, 0.0, 0.5])), robot, FrankyConfig(0.5))
    [(total, done)] = display.tasks.values()
    assert total == 0.5 and done == pytest.approx(0.5, abs=0.1 + 1e-9)
