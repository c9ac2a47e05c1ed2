"""The limits of the two Franka robot models, Panda/FER and FR3 (both backends use them).

Cartesian translation limits (velocity [m/s], acceleration [m/s²], jerk [m/s³]) from libfranka's
``include/franka/rate_limiting.h``: FER 1.7, 13, 6500; FR3 3.0, 9, 4500.

Joint limits.  The FER's are constant (:data:`~dsmotion.robot.limits.PANDA_LIMITS`, Franka's
"Limits for Panda").  The FR3's (:data:`FR3_LIMITS`) are Franka's "Limits for Franka Research 3"
(https://frankarobotics.github.io/docs/control_parameters.html, ``control-parameters-joint-fr3.csv``:
q ranges, q̇_max = 2.62 / 5.26 / 4.18 rad/s, q̈_max = 10 rad/s², q⃛_max = 5000 rad/s³, τ_max), and
its joint velocity limits depend on the joint position: a joint may move towards a position limit
only as fast as it can still brake before reaching it.  Two published forms of the law exist,

* libfranka 0.21 (the one franky bundles), ``computeUpperLimitsJointVelocity`` /
  ``computeLowerLimitsJointVelocity`` in ``rate_limiting.h``:
  ``q̇_max,i(q) = min(v_i, max(0, −a_i + sqrt(max(0, b_i (p_i − q_i))))) − 10⁻³`` and
  ``q̇_min,i(q) = max(−v_i, min(0, a_i − sqrt(max(0, b_i (n_i + q_i))))) + 10⁻³``
  (:data:`FR3_LAW_LIBFRANKA`: v, a, b, p, n per joint);
* Franka's current documentation (system image >= 5.9, ``Robot::getUpperJointVelocityLimits``):
  ``q̇_max,i(q) = min(q̇_max,i, max(0, −q̇_offset,i + sqrt(max(0, 2 q̈_dec,i (q_max,i − q_i)))))``
  and its mirror image (:data:`FR3_LAW_DOCS`: q̇_max, q̇_offset, q̈_dec, q_max, q_min).

Neither is tighter everywhere (up to 0.08 rad/s apart), so :func:`joint_velocity_limits` takes the
tighter of both at every joint and position: safe whichever the connected robot applies.

Through franky's Cartesian velocity interface the robot maps our twist to joint velocities itself;
:func:`joint_speed_scale` predicts them with the damped least-squares inverse of the measured
Jacobian and scales the whole twist down (keeping its direction, so the DS's convergence holds)
when a predicted joint velocity would exceed ``margin`` times its limit at the measured position.
The in-process loop applies the same bounds in its rate limiter (:func:`fr3_velocity_bounds`).
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from dsmotion.robot.limits import JOINT_TORQUE_LIMITS, PANDA_LIMITS, PandaLimits

__all__ = [
    "FER_JOINT_VELOCITY",
    "FR3_LAW_DOCS",
    "FR3_LAW_LIBFRANKA",
    "FR3_LIMITS",
    "ROBOT_LIMITS",
    "detect_robot_model",
    "fr3_velocity_bounds",
    "joint_limits_of",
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
FER_JOINT_VELOCITY.setflags(write=False)
#: libfranka 0.21 ``rate_limiting.h``: per joint (v_i, a_i, b_i, p_i, n_i).
FR3_LAW_LIBFRANKA = np.array(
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
#: Franka's documentation: per joint (q̇_max, q̇_offset, q̈_dec, q_max, q_min).
FR3_LAW_DOCS = np.array(
    [
        [2.62, 0.6599, 6.0, 2.9007, -2.9007],
        [2.62, 0.2517, 2.585, 1.8361, -1.8361],
        [2.62, 0.2000, 3.5, 2.9007, -2.9007],
        [2.62, 0.3533, 4.0, -0.1169, -3.0770],
        [5.26, 0.5757, 17.0, 2.8763, -2.8763],
        [4.18, 0.4878, 5.5, 4.6216, 0.4398],
        [5.26, 0.4628, 17.0, 3.0508, -3.0508],
    ]
)
for _a in (FR3_LAW_LIBFRANKA, FR3_LAW_DOCS):
    _a.setflags(write=False)
_EPS = 1e-3  # libfranka kLimitEps (kTolNumberPacketsLost = 0 for the FR3)

#: The FR3's joint limits (Franka's "Limits for Franka Research 3"); the velocity entry is the
#: position-independent maximum, the position law applies on top (``velocity_law="fr3"``).
FR3_LIMITS = PandaLimits(
    q_min=FR3_LAW_DOCS[:, 4],
    q_max=FR3_LAW_DOCS[:, 3],
    velocity=FR3_LAW_DOCS[:, 0],
    acceleration=np.full(7, 10.0),
    jerk=np.full(7, 5000.0),
    torque=JOINT_TORQUE_LIMITS,
    torque_rate=1000.0,
    velocity_law="fr3",
)
_MODELS = ("fer", "fr3", "auto")


def joint_limits_of(robot_model: str) -> PandaLimits:
    """:data:`~dsmotion.robot.limits.PANDA_LIMITS` (``"fer"``) or :data:`FR3_LIMITS`."""
    if robot_model not in ("fer", "fr3"):
        raise ValueError(f"invalid parameter `robot_model`: {robot_model!r} (need fer or fr3)")
    return FR3_LIMITS if robot_model == "fr3" else PANDA_LIMITS


# Both laws have the form  q̇_max = clip(sqrt(max(0, B (P − q))) − A, 0, V),
# q̇_min = −clip(sqrt(max(0, B (N + q))) − A, 0, V); row 0 libfranka's, row 1 the docs'.
_B = np.stack([FR3_LAW_LIBFRANKA[:, 2], 2.0 * FR3_LAW_DOCS[:, 2]])
_P = np.stack([FR3_LAW_LIBFRANKA[:, 3], FR3_LAW_DOCS[:, 3]])
_N = np.stack([FR3_LAW_LIBFRANKA[:, 4], -FR3_LAW_DOCS[:, 4]])
_A = np.stack([FR3_LAW_LIBFRANKA[:, 1], FR3_LAW_DOCS[:, 1]])
_V = np.stack([FR3_LAW_LIBFRANKA[:, 0], FR3_LAW_DOCS[:, 0]])


def fr3_velocity_bounds(
    q: np.ndarray, lo: np.ndarray, hi: np.ndarray, t: np.ndarray, u: np.ndarray
) -> None:
    """The FR3's position-dependent joint velocity bounds at ``q`` into ``lo``/``hi`` (7,): the
    tighter of :data:`FR3_LAW_LIBFRANKA` and :data:`FR3_LAW_DOCS`.  ``t``, ``u`` are (2, 7)
    scratch arrays; nothing is allocated (the in-process loop calls it every tick)."""
    for s, side in ((t, _P), (u, _N)):
        if side is _P:
            np.subtract(_P, q, out=s)
        else:
            np.add(_N, q, out=s)
        np.multiply(s, _B, out=s)
        np.maximum(s, 0.0, out=s)
        np.sqrt(s, out=s)
        np.subtract(s, _A, out=s)
        np.clip(s, 0.0, _V, out=s)
    np.min(t, axis=0, out=hi)
    np.min(u, axis=0, out=lo)
    np.negative(lo, out=lo)


def joint_velocity_limits(robot_model: str, q: Any) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) joint velocity limits [rad/s] at joint position ``q``.

    ``"fr3"``: :func:`fr3_velocity_bounds` with libfranka's tolerance of 10⁻³ rad/s;
    ``"fer"``: constant; ``"auto"`` (robot model unknown): the tighter of both at every joint.
    """
    if robot_model not in _MODELS:
        raise ValueError(f"invalid parameter `robot_model`: {robot_model!r} (need fer, fr3, auto)")
    if robot_model == "fer":
        return -FER_JOINT_VELOCITY.copy(), FER_JOINT_VELOCITY.copy()
    q = np.asarray(q, float).reshape(7)
    lo, up = np.empty(7), np.empty(7)
    fr3_velocity_bounds(q, lo, up, np.empty((2, 7)), np.empty((2, 7)))
    up -= _EPS
    lo += _EPS
    if robot_model == "auto":
        np.minimum(up, FER_JOINT_VELOCITY, out=up)
        np.maximum(lo, -FER_JOINT_VELOCITY, out=lo)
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
    xi = np.empty(6)
    xi[:3], xi[3:] = v, w
    if not xi.any():
        return 1.0
    J = np.asarray(jacobian, float).reshape(6, 7)
    A = J @ J.T
    A.flat[::7] += damping * damping
    qd = J.T @ np.linalg.solve(A, xi)
    lo, up = joint_velocity_limits(robot_model, q)
    np.copyto(up, -lo, where=qd < 0)  # the bound in the direction of motion
    np.maximum(up, 0.0, out=up)
    up *= margin
    need = np.abs(qd)
    if (need <= up).all():
        return 1.0
    return float(np.min(up[need > up] / need[need > up]))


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
