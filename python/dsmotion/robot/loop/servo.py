r"""The servo and the physics step: the executed joint velocity moves the simulated arm.

Position mode: the reference q_d ← q_d + q̇ Δt and the position target q_d + ((k_v + d)/k_p) q̇
of MuJoCo's position actuators; torque mode: the joint-impedance torque
τ = k_p (q_d − q) + k_v (q̇_c − q̇) + d q̇ + bias, clipped to the torque limits.  Both add the
inertia feed-forward τ_ff = M(q) q̈_c (:class:`InertiaFeedforward`), then ``mj_step``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from dsmotion.robot._extras import mujoco
from dsmotion.robot.limits import clip_into

from .recording import RowViews

__all__ = ["MEASURED_TOLERANCE", "InertiaFeedforward", "make_servo"]

#: Bounds on the *measured* joint motion (the simulated arm's q̇ and its backward-Euler
#: derivatives), as multiples of the Panda limits, that the safety tests hold the loop to.  The
#: command stays within ``limit_scale`` (0.98) × the limits by construction; the arm follows it
#: through the servo with the inertia feed-forward (``LoopConfig.inertia_feedforward``), which
#: leaves a tracking error of about 2 % of the commanded acceleration (no Coriolis feed-forward):
#: measured ≤ 1.003× the acceleration limit, 0.99× the jerk and 0.98× the velocity limit in the
#: tests (without the feed-forward 1.6× the acceleration limit; docs/robot.md §4).
MEASURED_TOLERANCE = {"velocity": 1.02, "acceleration": 1.02, "jerk": 1.02}


class InertiaFeedforward:
    """The servo's inertia feed-forward τ_ff = M(q) q̈_c, q̈_c = (q̇_c,k − q̇_c,k−1)/Δt.

    Without it the PD servo tracks a change of the commanded acceleration only through a
    tracking error, and the coupling of the joints through M(q) showed as measured
    accelerations up to 1.6× the limit of joint 2 while the command stayed at 0.98× (the
    Panda's own joint controller is model-based).

    Attributes
    ----------
    prev : ndarray (7,)
        The command of the last tick (the state).
    torque : callable
        ``torque(v)``: the arm rows of M(q) (v − prev)/Δt (a view; MuJoCo's ``mj_mulM`` with
        the inertia of the last step); sets ``prev`` to v.
    """

    def __init__(self, m: Any, d: Any, va: int, dt: float, v0: np.ndarray) -> None:
        self.prev = prev = np.array(v0, dtype=np.float64)
        acc, res = np.zeros(m.nv), np.zeros(m.nv)
        arm = slice(va, va + 7)
        acc_arm, res_arm = acc[arm], res[arm]
        inv_dt = 1.0 / dt
        mul_m, sub, mul = mujoco.mj_mulM, np.subtract, np.multiply

        def torque(v: np.ndarray) -> np.ndarray:
            sub(v, prev, acc_arm)
            mul(acc_arm, inv_dt, acc_arm)
            prev[:] = v
            mul_m(m, d, res, acc)
            return res_arm

        self.torque = torque


def make_servo(
    panda: Any, d: Any, rows: RowViews, ff: InertiaFeedforward | None, dt: float
) -> Callable[[], None]:
    """``servo()``: the executed command ``qd_cmd`` → the actuators, one ``mj_step``, the
    actuator torques into ``tau``.  ``mujoco.mj_step`` is looked up here (once per run)."""
    m = panda.mj_model
    va, ca = panda.qvel_adr, panda.ctrl_adr
    qpos_v = d.qpos[panda.qpos_adr : panda.qpos_adr + 7]
    qvel_v = d.qvel[va : va + 7]
    ctrl_v, force_v = d.ctrl[ca : ca + 7], d.actuator_force[ca : ca + 7]
    bias_v, ff_out = d.qfrc_bias[va : va + 7], d.qfrc_applied[va : va + 7]
    qd_cmd, q_des, tau = rows.qd_cmd, rows.q_des, rows.tau
    ff_torque = ff.torque if ff is not None else None
    t7, u7 = np.zeros(7), np.zeros(7)
    np_sub, np_mul, np_add = np.subtract, np.multiply, np.add
    mj_step, mj_step1, mj_step2 = mujoco.mj_step, mujoco.mj_step1, mujoco.mj_step2
    if panda.actuation == "torque":
        kp, kv, damp = panda.kp, panda.kv, panda.damping
        tau_max, neg_tau = panda.limits.torque, -panda.limits.torque

        def servo() -> None:
            np_mul(qd_cmd, dt, t7)
            np_add(q_des, t7, q_des)
            mj_step1(m, d)
            np_sub(q_des, qpos_v, t7)
            np_mul(t7, kp, t7)
            np_sub(qd_cmd, qvel_v, u7)
            np_mul(u7, kv, u7)
            np_add(t7, u7, t7)
            np_add(t7, bias_v, t7)
            np_mul(qvel_v, damp, u7)
            np_add(t7, u7, t7)
            if ff_torque is not None:
                np_add(t7, ff_torque(qd_cmd), t7)
            clip_into(t7, neg_tau, tau_max, ctrl_v)
            mj_step2(m, d)
            tau[:] = force_v

        return servo
    gain = panda.servo_offset() + dt

    def servo_position() -> None:
        # ctrl = q_d,new + off·q̇ = q_d,old + (Δt + off)·q̇
        if ff_torque is not None:
            ff_out[:] = ff_torque(qd_cmd)
        np_mul(qd_cmd, gain, t7)
        np_add(q_des, t7, ctrl_v)
        np_mul(qd_cmd, dt, t7)
        np_add(q_des, t7, q_des)
        mj_step(m, d)
        tau[:] = force_v

    return servo_position
