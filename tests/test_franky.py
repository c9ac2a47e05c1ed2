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
    # auto = min(FER, FR3) limits; speed cap x safety factor 0.5, the rest x dynamics factor 0.9
    assert res.limits_used == pytest.approx((0.85, 8.1, 4050.0))
    assert res.speed["ours_max"] <= 0.85 + 1e-9
    # our code per cycle is timed, and the loop updated the motion at a useful rate
    assert res.timing["controller_median_us"] > 0 and res.timing["update_median_us"] > 0
    assert res.n_cycles > 200

    rec = load_recording(rec_path)
    assert not rec.truncated and len(rec) == res.n_cycles
    assert rec.columns == FRANKY_COLUMNS
    assert [e["event"] for e in rec.events] == ["start", "finish", "end"]
    t = rec.col("t")
    assert np.all(np.diff(t) > 0) and t[-1] >= DURATION - 0.05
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
    assert abs(np.linalg.norm(np.asarray(robot.state.O_dP_EE_c.linear))) < 1e-3  # stopped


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
