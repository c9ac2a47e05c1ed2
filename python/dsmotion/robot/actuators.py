"""The arm's actuators in MuJoCo: the default gains and one actuator per arm joint (position servos
or motors), shared by the URDF-built model (:mod:`~dsmotion.robot.panda`) and an MJCF without
actuators (:mod:`~dsmotion.robot.mjcf`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from dsmotion.errors import InvalidParameterError
from dsmotion.robot._extras import mujoco

__all__ = [
    "DEFAULT_KP",
    "DEFAULT_KV",
    "DEFAULT_TORQUE_KD",
    "DEFAULT_TORQUE_KP",
    "add_arm_actuators",
    "gains",
]

#: Position-servo gains (MuJoCo Menagerie Panda).
DEFAULT_KP = np.array([4500.0, 4500.0, 4500.0, 4500.0, 2000.0, 2000.0, 2000.0])
DEFAULT_KV = np.array([450.0, 450.0, 450.0, 450.0, 200.0, 200.0, 200.0])
#: Joint impedance gains of the torque mode (those of libfranka's joint impedance example).
DEFAULT_TORQUE_KP = np.array([600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0])
DEFAULT_TORQUE_KD = np.array([50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 15.0])


def gains(value: Any, default: np.ndarray, name: str) -> np.ndarray:
    if value is None:
        return default.copy()
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidParameterError(
            f"invalid parameter `{name}`: not numeric ({value!r})"
        ) from None
    if a.ndim == 0:
        a = np.full(7, float(a))
    if a.shape != (7,) or not np.all(np.isfinite(a)) or not np.all(a >= 0):
        raise InvalidParameterError(
            f"invalid parameter `{name}`: need 7 finite values >= 0, got {value!r}"
        )
    return a


def add_arm_actuators(
    spec: Any,
    joints: tuple[str, ...],
    actuation: str,
    kp: np.ndarray,
    kv: np.ndarray,
    torque: np.ndarray,
    prefix: str = "actuator",
) -> None:
    """One actuator per arm joint (``<prefix>1..7``): position servos with gains kp, kv, force
    limited to ``torque``, or motors with ctrl limited to ``torque``."""
    for i, n in enumerate(joints):
        a = spec.add_actuator()
        a.name = f"{prefix}{i + 1}"
        a.trntype = mujoco.mjtTrn.mjTRN_JOINT
        a.target = n
        if actuation == "position":
            a.set_to_position(kp=float(kp[i]), kv=float(kv[i]))
            a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            a.forcerange = [-float(torque[i]), float(torque[i])]
        else:
            a.set_to_motor()
            a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
            a.ctrlrange = [-float(torque[i]), float(torque[i])]
