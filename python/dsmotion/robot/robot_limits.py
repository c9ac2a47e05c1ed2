"""The limits of the Franka robot models (Panda/FER and FR3) that the franky backend respects.

Cartesian translation limits (velocity [m/s], acceleration [m/s²], jerk [m/s³]) from libfranka's
``include/franka/rate_limiting.h``: FER 1.7, 13, 6500; FR3 3.0, 9, 4500.

Joint velocity limits.  The FER's are constant (Franka's "Limits for Panda":
2.175 rad/s for joints 1-4, 2.61 rad/s for joints 5-7).  The FR3's depend on the joint position:
libfranka's ``computeUpperLimitsJointVelocity`` / ``computeLowerLimitsJointVelocity``
(``rate_limiting.h``, after Franka's "Limits for Franka Research 3",
https://frankarobotics.github.io/docs/control_parameters.html) give, per joint i,

    q̇_max,i(q) = min(v_i, max(0, −a_i + sqrt(max(0, b_i (p_i − q_i))))) − ε
    q̇_min,i(q) = max(−v_i, min(0, a_i − sqrt(max(0, b_i (n_i + q_i))))) + ε

with ε = 10⁻³ rad/s and the constants of :data:`FR3_VELOCITY_LAW`: a joint may move towards a
position limit only as fast as it can still brake before reaching it (the square root of the
distance), and not at all at the limit.

Through the Cartesian velocity interface the robot maps our twist to joint velocities itself;
:func:`joint_speed_scale` predicts them with the damped least-squares inverse of the measured
Jacobian and scales the whole twist down (keeping its direction, so the DS's convergence holds)
when a predicted joint velocity would exceed ``margin`` times its limit at the measured position.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

__all__ = [
    "FER_JOINT_VELOCITY",
    "FR3_VELOCITY_LAW",
    "ROBOT_LIMITS",
    "detect_robot_model",
    "joint_speed_scale",
    "joint_velocity_limits",
]

#: Cartesian translation limits (v, a, j) per robot model (libfranka ``rate_limiting.h``).
ROBOT_LIMITS: dict[str, tuple[float, float, float]] = {
    "fer": (1.7, 13.0, 6500.0),
    "fr3": (3.0, 9.0, 4500.0),
}
#: FER (Panda) joint velocity limits [rad/s].
FER_JOINT_VELOCITY = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
#: FR3 position-dependent joint velocity law: per joint (v_i, a_i, b_i, p_i, n_i) as above.
FR3_VELOCITY_LAW = np.array(
    [
        [2.62, 0.30, 12.0, 2.75010, 2.75010],
        [2.62, 0.20, 5.17, 1.79180, 1.79180],
        [2.62, 0.20, 7.00, 2.90650, 2.90650],
        [2.62, 0.30, 8.00, -0.1458, 3.04810],
        [5.26, 0.35, 34.0, 2.81010, 2.81010],
        [4.18, 0.35, 11.0, 4.52050, -0.54092],
        [5.26, 0.35, 34.0, 3.01960, 3.01960],
    ]
)
_EPS = 1e-3  # libfranka kLimitEps (kTolNumberPacketsLost = 0 for the FR3)
_MODELS = ("fer", "fr3", "auto")


def joint_velocity_limits(robot_model: str, q: Any) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) joint velocity limits [rad/s] at joint position ``q``.

    ``"auto"`` (robot model unknown) is the tighter of both at every joint.
    """
    if robot_model not in _MODELS:
        raise ValueError(f"invalid parameter `robot_model`: {robot_model!r} (need fer, fr3, auto)")
    if robot_model == "fer":
        return -FER_JOINT_VELOCITY.copy(), FER_JOINT_VELOCITY.copy()
    q = np.asarray(q, float).reshape(7)
    v, a, b, p, n = FR3_VELOCITY_LAW.T
    up = np.minimum(v, np.maximum(0.0, -a + np.sqrt(np.maximum(0.0, b * (p - q))))) - _EPS
    lo = np.maximum(-v, np.minimum(0.0, a - np.sqrt(np.maximum(0.0, b * (n + q))))) + _EPS
    if robot_model == "auto":
        up = np.minimum(up, FER_JOINT_VELOCITY)
        lo = np.maximum(lo, -FER_JOINT_VELOCITY)
    return lo, up


def joint_speed_scale(
    robot_model: str,
    q: Any,
    jacobian: Any,
    v: np.ndarray,
    w: np.ndarray,
    margin: float = 0.9,
    damping: float = 1e-3,
) -> float:
    """The factor s ∈ [0, 1] to apply to the twist (v, w) so that the predicted joint velocity
    ``q̇ = Jᵀ (J Jᵀ + λ² I)⁻¹ [v; w]`` (solved, not inverted) stays within ``margin`` times the
    limits of :func:`joint_velocity_limits` at ``q``.  A joint moving towards a limit whose
    velocity limit is 0 there (the FR3 at its position limit) gives s = 0."""
    J = np.asarray(jacobian, float).reshape(6, 7)
    xi = np.concatenate([np.asarray(v, float), np.asarray(w, float)])
    if not np.any(xi):
        return 1.0
    qd = J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(6), xi)
    lo, up = joint_velocity_limits(robot_model, q)
    lim = np.where(qd > 0, np.maximum(up, 0.0), np.maximum(-lo, 0.0)) * margin
    need = np.abs(qd)
    over = need > lim
    if not np.any(over):
        return 1.0
    return float(np.min(np.where(over, lim / np.maximum(need, 1e-300), 1.0)))


def detect_robot_model(robot: Any) -> str:
    """``"fr3"`` or ``"fer"`` from the connected robot's URDF (libfranka's ``model_urdf``:
    ``<robot name="fr3">``, or a Panda/FER), else ``"auto"`` (the tighter of both applies)."""
    try:
        urdf = str(robot.model_urdf)
    except Exception:  # older libfranka / no model
        return "auto"
    m = re.search(r"<robot\s[^>]*name\s*=\s*[\"']([^\"']*)[\"']", urdf)
    name = m.group(1).lower() if m else ""
    if "fr3" in name:
        return "fr3"
    if "panda" in name or "fer" in name:
        return "fer"
    return "auto"
