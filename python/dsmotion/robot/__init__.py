"""The simulated Franka Emika Panda at 1 kHz: MuJoCo physics, Pinocchio kinematics, Franka limits.

Needs the ``sim`` extras (``mujoco``, ``pin``, ``example-robot-data``); nothing else in dsmotion
imports this package, so the rest works without them.

========================  =====================================================================
module                    what
========================  =====================================================================
``robot.panda``           build the MuJoCo and Pinocchio models from example-robot-data's URDF
``robot.kinematics``      FK, Jacobian, modified-DH FK, position IK, damped-least-squares IK
``robot.limits``          Panda limits, jerk-limited rate limiter, low-pass filter, statistics
``robot.loop``            the 1 kHz loop (a package, one module per step): faults, safety stops,
                          clocks, streamed recording
``robot.demos``           teacher paths, joint-space demonstrations, joint → Cartesian
``robot.experiment``      the thesis's Ch. 5 experiment: train, reproduce, tables, figures
========================  =====================================================================

>>> from dsmotion.robot import build_panda, ControlLoop
>>> import dsmotion, numpy as np
>>> panda = build_panda()
>>> ds = dsmotion.LinearDS(-2.0 * np.eye(3), [0.45, 0.15, 0.35])
>>> result = ControlLoop(panda, ds).run(duration=4.0)
>>> result.stop_reason
'goal_reached'
"""

from __future__ import annotations

from dsmotion.robot.demos import (
    PATTERNS,
    JointRecording,
    joint_recordings_to_demonstrations,
    load_joint_recordings,
    record_demonstrations,
    save_joint_recordings,
    teacher_paths,
)
from dsmotion.robot.kinematics import DifferentialIK, PandaKinematics, dh_forward_kinematics
from dsmotion.robot.limits import (
    PANDA_LIMITS,
    LowPassFilter,
    PandaLimits,
    RateLimiter,
    limit_statistics,
)
from dsmotion.robot.loop import (
    ControlLoop,
    FaultConfig,
    LoopConfig,
    Recording,
    RunResult,
    load_recording,
)
from dsmotion.robot.panda import PandaModel, build_panda, panda_urdf_path

__all__ = [
    "PANDA_LIMITS",
    "PATTERNS",
    "ControlLoop",
    "DifferentialIK",
    "FaultConfig",
    "JointRecording",
    "LoopConfig",
    "LowPassFilter",
    "PandaKinematics",
    "PandaLimits",
    "PandaModel",
    "RateLimiter",
    "Recording",
    "RunResult",
    "build_panda",
    "dh_forward_kinematics",
    "joint_recordings_to_demonstrations",
    "limit_statistics",
    "load_joint_recordings",
    "load_recording",
    "panda_urdf_path",
    "record_demonstrations",
    "run_experiment",
    "save_joint_recordings",
    "teacher_paths",
]


def __getattr__(name: str):  # the experiment imports the learners' registry: load it on demand
    if name in ("run_experiment", "run_all", "experiment_tables"):
        from dsmotion.robot import experiment

        return getattr(experiment, name)
    raise AttributeError(f"module 'dsmotion.robot' has no attribute {name!r}")
