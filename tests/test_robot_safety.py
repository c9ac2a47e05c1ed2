"""Faults in the 1 kHz robot loop end in the recorded, ramped safe stop (issue 11: F4, F5, F10).

Every scenario runs on the simulated clock (``realtime=False``: deterministic, independent of
the machine's load) with fixed seeds, and checks the same three things:

* the stop: a safety stop with the expected reason, ramped to zero;
* the recording: the ``.dsrec`` file and the events file are complete (every simulated row up to
  the stop and the whole ramp; events ``start``, ``stop`` with the reason, ``end``) and equal
  to what the run returned;
* the limits (:func:`dsmotion.robot.limits.limit_statistics`): the commanded joint motion
  (``qd_cmd``, what the robot executes, and the servo reference ``q_des``) within every Panda
  limit — joint range, velocity, backward-Euler acceleration and jerk — to rounding (1e-9); the
  measured joint motion (``qd``,
  the simulated arm) within the joint range and within the limits times the tolerances of
  ``docs/robot.md`` §4 (:data:`MEASURED_TOLERANCE`, 1.02: the command uses 0.98× the limits and
  the servo with its inertia feed-forward runs up to ~2 % ahead of the commanded acceleration, so
  the measured acceleration of joint 2 peaks at 1.003× its limit; without the feed-forward it
  reached 1.6×, and 21× in the contact of the F5 repro).
"""

from __future__ import annotations

import json
import tracemalloc

import numpy as np
import pytest

mujoco = pytest.importorskip(
    "mujoco", reason="dsmotion.robot needs mujoco (pip install 'dsmotion[sim]')"
)
pin = pytest.importorskip(
    "pinocchio", reason="dsmotion.robot needs pinocchio (pip install 'dsmotion[sim]')"
)

import dsmotion  # noqa: E402
from dsmotion.errors import InvalidInputError, InvalidParameterError, SafetyStop  # noqa: E402
from dsmotion.robot.limits import PANDA_LIMITS, limit_statistics  # noqa: E402
from dsmotion.robot.loop import (  # noqa: E402
    FLAG_CONTACT,
    FLAG_STOPPING,
    MAX_DURATION,
    MEASURED_TOLERANCE,
    SAFETY_REASONS,
    ControlLoop,
    FaultConfig,
    LoopConfig,
    load_recording,
)
from dsmotion.robot.panda import Q_HOME  # noqa: E402
from tests.robot_faults import (  # noqa: E402
    CoreOverflowAfter,
    FailingIK,
    NaNAfter,
    RaiseAt,
    failing_stepper,
)

DT = 1e-3
RTOL = 1e-9  # rounding of the backward differences of the commanded velocity
FLOOR_GOAL_Z = -0.5  # a goal below the floor: a linear DS drives the TCP down at the speed cap


# ------------------------------------------------------------------------------------------ checks
def _check_stop(res, reason):
    assert res.safety_stop and res.stop_reason == reason, (res.stop_reason, res.stop_detail)
    assert reason in SAFETY_REASONS
    flags = res.recording.flags
    stopping = (flags & FLAG_STOPPING) != 0
    k0 = int(np.argmax(stopping))
    assert stopping[k0] and stopping[k0:].all() and not stopping[:k0].any()  # one ramp, to the end
    assert np.max(np.abs(res.recording.qd_cmd[-1])) < 1e-8  # ramped to zero
    return k0


def _check_recording(res, path, reason):
    """The file holds every row the run made, and the events start, stop (reason), end."""
    rec = load_recording(path)
    assert not rec.truncated and len(rec) == res.n_ticks == len(res.recording)
    assert np.array_equal(rec.data, res.recording.data)
    assert np.allclose(rec.t, np.arange(len(rec)) * DT, rtol=0, atol=1e-12)  # no row missing
    kinds = [e["event"] for e in rec.events]
    assert kinds == ["start", "stop", "end"], kinds
    stop = rec.events[kinds.index("stop")]
    assert stop["detail"].startswith(reason + ":")
    assert rec.events == json.loads(json.dumps(res.events))
    # the events file is whole JSON lines, flushed
    lines = _events_lines(path)
    assert len(lines) == len(kinds)


def _events_lines(path):
    text = (path.parent / (path.name + ".events.jsonl")).read_text(encoding="utf-8")
    assert text.endswith("\n")
    return [json.loads(line) for line in text.splitlines()]


def _check_limits(res):
    """Commanded motion inside every limit; measured motion inside the limits × tolerance (of a
    RunResult or a Recording)."""
    r = getattr(res, "recording", res)
    cmd = limit_statistics(r.qd_cmd, DT, PANDA_LIMITS, positions=r.q_des)  # commanded positions
    assert cmd["velocity_violations"] == 0 and cmd["acceleration_violations"] == 0
    assert cmd["jerk_violations"] == 0 and cmd["min_joint_margin"] > 0, cmd
    meas = limit_statistics(r.qd, DT, PANDA_LIMITS, positions=r.q)
    assert meas["min_joint_margin"] > 0
    for name in ("velocity", "acceleration", "jerk"):
        assert meas[f"{name}_ratio_max"] <= MEASURED_TOLERANCE[name], (
            name,
            meas[f"{name}_ratio_max"],
        )
    return cmd, meas


def _no_contact(res):
    assert not ((res.recording.flags & FLAG_CONTACT) != 0).any()
    assert not any(e["event"] == "collision" for e in res.events)


def _run(panda, model, tmp_path, cfg=None, faults=None, duration=3.0, q0=None, name="run"):
    path = tmp_path / f"{name}.dsrec"
    kw = dict(cfg or {})
    res = ControlLoop(panda, model, LoopConfig(record=path, **kw), faults).run(duration, q0=q0)
    return res, path


# ------------------------------------------------------------------------------------------ models
# ---------------------------------------------------------------------------------------------- F4
def test_model_that_raises_ends_in_recorded_safe_stop(panda, tmp_path, x_home):
    """F4: a Python model raising at t = 0.8 s used to escape `run` with no ramp; the recording
    stopped at 750 rows and the events held only `start`."""
    goal = x_home + np.array([0.1, 0.3, -0.1])
    res, path = _run(panda, RaiseAt(goal, 800), tmp_path)
    k0 = _check_stop(res, "model_error")
    assert k0 == 800 and res.n_ticks > 850  # every row up to the fault, then the ramp
    assert "RuntimeError" in res.stop_detail and "model failed" in res.stop_detail
    assert isinstance(res.exception, RuntimeError)
    _check_recording(res, path, "model_error")
    _check_limits(res)
    # with raise_on_stop: SafetyStop after the ramp, the model's exception chained
    with pytest.raises(SafetyStop, match="model_error") as ei:
        ControlLoop(panda, RaiseAt(goal, 800), LoopConfig(raise_on_stop=True)).run(3.0)
    assert isinstance(ei.value.__cause__, RuntimeError) and ei.value.result.n_ticks == res.n_ticks


def test_nan_velocity_stops(panda, tmp_path, x_home):
    goal = x_home + np.array([0.1, 0.3, -0.1])
    res, path = _run(panda, NaNAfter(goal, 600), tmp_path, cfg={"soft_start": False})
    assert _check_stop(res, "nan_command") == 600
    _check_recording(res, path, "nan_command")
    _check_limits(res)


def test_core_model_non_finite_output_is_nan_command(panda, tmp_path, x_home):
    """F4: the core raises InvalidInputError for a non-finite velocity; that is `nan_command`
    (it used to escape the loop, so `nan_command` could never fire for a core model)."""
    goal = x_home + np.array([0.1, 0.3, -0.1])
    res, path = _run(panda, CoreOverflowAfter(goal, 700), tmp_path)
    assert _check_stop(res, "nan_command") == 700
    assert "InvalidInputError" in res.stop_detail and isinstance(res.exception, InvalidInputError)
    _check_recording(res, path, "nan_command")
    _check_limits(res)


def test_exception_outside_the_model_ends_in_safe_stop(panda, tmp_path, x_home):
    goal = x_home + np.array([0.1, 0.3, -0.1])
    path = tmp_path / "ik.dsrec"
    loop = ControlLoop(panda, dsmotion.LinearDS(-2 * np.eye(3), goal), LoopConfig(record=path))
    loop.ik = FailingIK(loop.ik, 900)
    res = loop.run(3.0)
    assert _check_stop(res, "tick_error") == 900
    assert "LinAlgError" in res.stop_detail
    _check_recording(res, path, "tick_error")
    _check_limits(res)


@pytest.mark.parametrize("fail_at, keep", [(20, True), (250, True), (250, False)])
def test_exception_after_the_limiter_step_is_undone(
    panda, x_home, tmp_path, monkeypatch, fail_at, keep
):
    """A fault in the physics step leaves the tick half done (limiter stepped, servo reference
    moved, feed-forward state updated): the loop puts them back to the last executed command
    before braking — at tick 20, while accelerating at the limits (without that the command
    jumped by two ticks' acceleration: 2.9× the jerk limit), and right after a chunk of the
    recording was handed over (tick 250 = flush_every), also with the rows only on disk."""
    goal = x_home + np.array([0.1, 0.3, -0.1])
    path = tmp_path / "phys.dsrec"
    real = mujoco.mj_step
    calls = [0]

    def mj_step(m, d):
        calls[0] += 1
        if calls[0] == fail_at + 1:
            raise RuntimeError("physics failed")
        real(m, d)

    monkeypatch.setattr(mujoco, "mj_step", mj_step)
    cfg = LoopConfig(record=path, keep_in_memory=keep, soft_start=False)
    res = ControlLoop(panda, dsmotion.LinearDS(-2 * np.eye(3), goal), cfg).run(3.0)
    assert (
        res.safety_stop and res.stop_reason == "tick_error" and "physics failed" in res.stop_detail
    )
    rec = load_recording(path)
    assert len(rec) == res.n_ticks and np.allclose(rec.t, np.arange(len(rec)) * DT, atol=1e-12)
    stopping = (rec.flags & FLAG_STOPPING) != 0
    assert int(np.argmax(stopping)) == fail_at and stopping[fail_at:].all()
    assert [e["event"] for e in rec.events] == ["start", "stop", "end"]
    if keep:
        assert np.array_equal(rec.data, res.recording.data)
    _check_limits(rec)


def test_step_api_after_a_model_fault(panda, x_home):
    goal = x_home + np.array([0.1, 0.3, -0.1])
    loop = ControlLoop(panda, RaiseAt(goal, 300), LoopConfig())
    loop.start(2.0)
    n = 0
    while loop.step():
        n += 1
    res = loop.finish()
    assert res.stop_reason == "model_error" and res.n_ticks == n + 1 > 300
    _check_limits(res.recording)


def test_failure_while_stopping_aborts_with_safety_stop(panda, tmp_path, x_home):
    """If the ramp itself cannot run, `run` raises SafetyStop (always), with the files closed."""
    goal = x_home + np.array([0.1, 0.3, -0.1])
    path = tmp_path / "abort.dsrec"
    loop = ControlLoop(panda, dsmotion.LinearDS(-2 * np.eye(3), goal), LoopConfig(record=path))
    loop.limiter.stepper = failing_stepper(loop.limiter, 500)
    with pytest.raises(SafetyStop, match="ramp to zero failed") as ei:
        loop.run(2.0)
    assert isinstance(ei.value.__cause__, FloatingPointError)
    res = ei.value.result
    rec = load_recording(path)
    assert len(rec) == res.n_ticks == 500 and not rec.truncated
    assert [e["event"] for e in rec.events] == ["start", "stop", "abort", "end"]


# --------------------------------------------------------------------------------------------- F10
def test_near_infinite_ds_stops_instead_of_freezing(panda, tmp_path):
    """F10: ‖v‖² of LinearDS(diag(−1e308)) overflowed, the speed cap scaled the command to 0 and
    the run ended with `duration`, no safety stop."""
    model = dsmotion.LinearDS(np.diag([-1e308] * 3), [0.45, 0.15, 0.35])
    res, path = _run(panda, model, tmp_path, duration=1.0)
    assert _check_stop(res, "command_too_large") == 0
    assert "e+307 m/s" in res.stop_detail  # the overflow-safe norm of the velocity
    _check_recording(res, path, "command_too_large")
    _check_limits(res)


def test_model_speed_above_max_model_speed_stops(panda, tmp_path, x_home):
    # 5 m/s of a gain-50 DS is scaled by the cap; with max_model_speed = 2 it is a fault
    goal = x_home + np.array([0.0, 0.1, 0.0])
    ds = dsmotion.LinearDS(-50.0 * np.eye(3), goal)
    ok = ControlLoop(panda, ds, LoopConfig(soft_start=False)).run(2.0)
    assert not ok.safety_stop
    res, path = _run(panda, ds, tmp_path, cfg={"soft_start": False, "max_model_speed": 2.0})
    assert _check_stop(res, "command_too_large") == 0
    _check_recording(res, path, "command_too_large")


def test_duration_is_validated_and_faults_are_not_preallocated(panda, x_home):
    """F10: run(1e9) with drop_rate > 0 tried to allocate 7 TiB for the fault draws."""
    ds = dsmotion.LinearDS(-2 * np.eye(3), x_home + 0.05)
    loop = ControlLoop(
        panda,
        ds,
        LoopConfig(stop_at_goal=False),
        FaultConfig(drop_rate=0.1, delay_rate=0.1, delay=0.002, seed=3),
    )
    for bad in (1e9, MAX_DURATION * 1.001, 0.0, -1.0, float("nan"), float("inf"), True, "3"):
        with pytest.raises(InvalidParameterError, match="`duration`"):
            loop.run(bad)
    tracemalloc.start()
    loop.start(MAX_DURATION)  # one day: the fault draws are refilled in chunks
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 20e6, peak
    for _ in range(5000):  # across a refill of the draws (every 4000 ticks)
        assert loop.step()
    res = loop.finish()
    assert res.stop_reason == "finished_early" and res.n_ticks == 5000
    assert 0.07 < res.timing["dropped_commands"] / 5000 < 0.13


def test_max_model_speed_is_validated():
    for bad in (0.0, -1.0, float("inf"), float("nan"), 1e101):
        with pytest.raises(InvalidParameterError, match="max_model_speed"):
            LoopConfig(max_model_speed=bad)


# -------------------------------------------------------------------------------- transport faults
def test_dropped_commands_with_pc_side_limiter_stop(panda, tmp_path, x_home):
    x0 = x_home
    ds = dsmotion.LinearDS(-6.0 * np.eye(3), x0 + np.array([0.1, 0.25, -0.15]))
    res, path = _run(
        panda,
        ds,
        tmp_path,
        cfg={"soft_start": False, "limiter_side": "pc"},
        faults=FaultConfig(drop_rate=0.1, seed=4),
    )
    _check_stop(res, "limit_violation")
    _check_recording(res, path, "limit_violation")
    _check_limits(res)


def test_delayed_commands_stop(panda, tmp_path, x_home):
    x0 = x_home
    ds = dsmotion.LinearDS(-2.0 * np.eye(3), x0 + np.array([0.1, 0.1, 0.0]))
    res, path = _run(panda, ds, tmp_path, faults=FaultConfig(delay_rate=0.9, delay=0.002, seed=0))
    _check_stop(res, "communication_constraints_violation")
    assert res.timing["late_commands"] >= 20
    _check_recording(res, path, "communication_constraints_violation")
    _check_limits(res)


# ---------------------------------------------------------------------------------------------- F5
def test_workspace_stop_keeps_the_arm_inside(panda, tmp_path):
    """F5, the exact repro: the stop used to start at z = 0.03 m, the finger touched the floor
    during the ramp (unreported) and the measured acceleration reached 21× the limit."""
    ds = dsmotion.LinearDS(-2 * np.eye(3), [0.45, 0.15, -0.5])
    res, path = _run(panda, ds, tmp_path, cfg={"goal_check": False})  # the in-run stop
    _check_stop(res, "workspace_limit")
    assert "would stop" in res.stop_detail
    assert np.min(res.recording.tcp[:, 2]) >= LoopConfig().workspace_lo[2]
    _no_contact(res)
    _check_recording(res, path, "workspace_limit")
    _check_limits(res)


@pytest.fixture(scope="module")
def starts(kin):
    """Five start configurations over the front of the workspace (position IK, held hand
    orientation of the home pose)."""
    R = kin.fk(Q_HOME)[1]
    pts = [
        (0.3, 0.0, 0.5),
        (0.5, 0.3, 0.35),
        (0.55, -0.3, 0.45),
        (0.4, 0.15, 0.25),
        (0.6, 0.0, 0.3),
    ]
    return [kin.inverse_kinematics(np.array(p), R, q0=Q_HOME) for p in pts]


@pytest.mark.parametrize("i", range(5))
def test_drive_into_the_floor_at_full_speed(panda, kin, starts, tmp_path, i):
    q0 = starts[i]
    x0 = kin.fk(q0)[0]
    ds = dsmotion.LinearDS(-4.0 * np.eye(3), [x0[0], x0[1], FLOOR_GOAL_Z])
    cfg = {"soft_start": False, "goal_check": False}  # the in-run stop, not the goal's check
    res, path = _run(panda, ds, tmp_path, cfg=cfg, q0=q0, name=f"floor{i}")
    k0 = _check_stop(res, "workspace_limit")
    speed = np.linalg.norm(np.diff(res.recording.tcp, axis=0), axis=1) / DT
    assert np.max(speed[:k0]) > 0.4  # at the speed the joint limits allow (1 m/s commanded)
    assert np.min(res.recording.tcp[:, 2]) >= LoopConfig().workspace_lo[2]
    _no_contact(res)
    _check_recording(res, path, "workspace_limit")
    _check_limits(res)


def test_contact_during_the_ramp_is_reported(panda, tmp_path, x_home):
    """F5: contacts were not checked while stopping.  With the workspace opened, a `duration`
    end 40 ms before the hand reaches the floor ramps it into the floor: that is a collision."""
    x0 = x_home
    ds = dsmotion.LinearDS(-4.0 * np.eye(3), [x0[0], x0[1], FLOOR_GOAL_Z])
    opened = {
        "soft_start": False,
        "workspace_lo": (-2.0, -2.0, -2.0),
        "workspace_hi": (2.0, 2.0, 2.0),
        "reach": 3.0,
    }
    first = ControlLoop(panda, ds, LoopConfig(**opened)).run(3.0)
    assert first.stop_reason == "collision"
    k_contact = _check_stop(first, "collision")
    res, path = _run(panda, ds, tmp_path, cfg=opened, duration=(k_contact - 40) * DT)
    assert (
        res.safety_stop and res.stop_reason == "collision" and "during the ramp" in res.stop_detail
    )
    ev = [e for e in res.events if e["event"] == "collision"]
    assert len(ev) == 1 and ev[0]["tick"] > k_contact - 40
    rec = load_recording(path)
    assert [e["event"] for e in rec.events] == ["start", "finish", "collision", "end"]
    assert ((rec.flags & FLAG_CONTACT) != 0).any()


@pytest.mark.parametrize(
    "goal, bounds",
    [
        ((0.3, 2.0, 0.45), {"workspace_hi": (0.95, 0.3, 1.2)}),  # a side of the box
        ((-2.0, 0.0, 0.45), {"workspace_lo": (0.15, -0.85, 0.03)}),  # the back of the box
        ((2.0, 0.0, 0.45), {"reach": 0.7}),  # the reach sphere, forward
    ],
)
def test_drive_out_of_the_workspace_sideways_stops_inside(panda, tmp_path, goal, bounds):
    """The predicted stop guards the box's sides and the reach sphere as it guards the floor
    (narrowed here so that the arm can reach them at speed)."""
    cfg = {"soft_start": False, "goal_check": False, **bounds}
    res, path = _run(panda, dsmotion.LinearDS(-4.0 * np.eye(3), goal), tmp_path, cfg=cfg)
    _check_stop(res, "workspace_limit")
    assert "would stop" in res.stop_detail
    c = LoopConfig(**cfg)
    tcp = res.recording.tcp
    assert np.max(np.linalg.norm(tcp - np.asarray(c.reach_center), axis=1)) <= c.reach
    assert np.all(tcp >= np.asarray(c.workspace_lo)) and np.all(tcp <= np.asarray(c.workspace_hi))
    _no_contact(res)
    _check_recording(res, path, "workspace_limit")
    _check_limits(res)
