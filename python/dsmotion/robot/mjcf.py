"""Your own MuJoCo model (MJCF) for the physics of :func:`~dsmotion.robot.panda.build_panda`.

Expected (names changeable by arguments): the 7 arm hinge joints, contiguous in ``qpos``/``qvel``;
a ``tcp`` site; optionally 7 actuators, one per arm joint and in joint order, either position
servos (``biastype="affine"``, the Menagerie style) or motors — without actuators ours are added.
:func:`tcp_mismatch` compares the MJCF's TCP with Pinocchio's (the URDF's).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dsmotion.errors import InvalidParameterError
from dsmotion.robot import actuators
from dsmotion.robot._extras import mujoco, pin

__all__ = ["arm_addresses", "load_mjcf", "tcp_mismatch"]


def load_mjcf(
    mjcf: Any, names: tuple[str, ...], actuation: str, kp: Any, kv: Any, torque: np.ndarray
) -> tuple[Any, str, np.ndarray, np.ndarray]:
    """Compile ``mjcf`` (adding our actuators if it has none); returns (MjModel, actuation,
    kp, kv)."""
    path = Path(mjcf)
    if not path.is_file():
        raise InvalidParameterError(f"invalid parameter `mjcf`: no such file {str(path)!r}")
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except Exception as e:  # mujoco raises ValueError with the parser's message
        raise InvalidParameterError(
            f"invalid parameter `mjcf`: MuJoCo cannot load {str(path)!r}: {e}"
        ) from None
    act, kp_, kv_ = _mjcf_actuators(spec, names, actuation, kp, kv, torque)
    return spec.compile(), act, kp_, kv_


def _mjcf_actuators(
    spec: Any, names: tuple[str, ...], actuation: str, kp: Any, kv: Any, torque: np.ndarray
) -> tuple[str, np.ndarray, np.ndarray]:
    """Read (or add) the MJCF's arm actuators; returns (actuation, kp, kv)."""
    acts = {a.target: a for a in spec.actuators if a.trntype == mujoco.mjtTrn.mjTRN_JOINT}
    if not any(n in acts for n in names):
        kp_ = actuators.gains(
            kp,
            actuators.DEFAULT_KP if actuation == "position" else actuators.DEFAULT_TORQUE_KP,
            "kp",
        )
        kv_ = actuators.gains(
            kv,
            actuators.DEFAULT_KV if actuation == "position" else actuators.DEFAULT_TORQUE_KD,
            "kv",
        )
        actuators.add_arm_actuators(
            spec, names, actuation, kp_, kv_, torque, prefix="dsmotion_actuator"
        )
        return actuation, kp_, kv_
    missing = [n for n in names if n not in acts]
    if missing:
        raise InvalidParameterError(f"invalid parameter `mjcf`: no actuator for joint(s) {missing}")
    kinds = set()
    kps, kvs = [], []
    for n in names:
        a = acts[n]
        if a.biastype == mujoco.mjtBias.mjBIAS_AFFINE:
            kinds.add("position")
            kps.append(float(a.gainprm[0]))
            kvs.append(float(-a.biasprm[2]))
        elif a.biastype == mujoco.mjtBias.mjBIAS_NONE and a.gaintype == mujoco.mjtGain.mjGAIN_FIXED:
            kinds.add("torque")
        else:
            raise InvalidParameterError(
                f"invalid parameter `mjcf`: the actuator of {n!r} is neither a position servo "
                "nor a motor"
            )
    if len(kinds) != 1:
        raise InvalidParameterError("invalid parameter `mjcf`: mixed position and torque actuators")
    act = kinds.pop()
    if act == "position":
        return act, np.array(kps), np.array(kvs)
    return (
        act,
        actuators.gains(kp, actuators.DEFAULT_TORQUE_KP, "kp"),
        actuators.gains(kv, actuators.DEFAULT_TORQUE_KD, "kv"),
    )


def _contiguous(adrs: list[int], what: str) -> int:
    if adrs != list(range(adrs[0], adrs[0] + len(adrs))):
        raise InvalidParameterError(
            f"invalid parameter `mjcf`: the arm's {what} addresses {adrs} are not contiguous"
        )
    return adrs[0]


def arm_addresses(
    m: Any, names: tuple[str, ...], tcp_site: str
) -> tuple[int, int, int, int, np.ndarray]:
    """(qpos address, qvel address, ctrl address, TCP site id, joint damping) of the arm."""
    jids = []
    for n in names:
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)
        if jid < 0:
            raise InvalidParameterError(f"invalid parameter `mjcf`: no joint named {n!r}")
        if m.jnt_type[jid] != mujoco.mjtJoint.mjJNT_HINGE:
            raise InvalidParameterError(f"invalid parameter `mjcf`: joint {n!r} is not a hinge")
        jids.append(jid)
    qadr = _contiguous([int(m.jnt_qposadr[j]) for j in jids], "qpos")
    vadr = _contiguous([int(m.jnt_dofadr[j]) for j in jids], "qvel")
    aids = []
    for j in jids:
        found = [
            a
            for a in range(m.nu)
            if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT and m.actuator_trnid[a, 0] == j
        ]
        if len(found) != 1:
            raise InvalidParameterError(
                f"invalid parameter `mjcf`: joint {m.joint(j).name!r} needs exactly one "
                f"actuator, has {len(found)}"
            )
        aids.append(found[0])
    cadr = _contiguous(aids, "actuator")
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, tcp_site)
    if sid < 0:
        raise InvalidParameterError(
            f"invalid parameter `tcp_site`: the MuJoCo model has no site {tcp_site!r}"
        )
    damping = np.array([float(m.dof_damping[int(m.jnt_dofadr[j])]) for j in jids])
    return qadr, vadr, cadr, sid, damping


def tcp_mismatch(panda: Any, n: int = 5, seed: int = 0) -> float:
    """Largest TCP position difference between MuJoCo and Pinocchio over ``n`` configurations
    (the home pose and random ones inside the joint range)."""
    rng = np.random.default_rng(seed)
    d, pd = panda.new_data()
    lim = panda.limits
    worst = 0.0
    for i in range(n):
        q = (
            panda.q_home.copy()
            if i == 0
            else lim.q_min + (lim.q_max - lim.q_min) * rng.uniform(0.1, 0.9, 7)
        )
        panda.set_state(d, q)
        pin.framesForwardKinematics(panda.pin_model, pd, q)
        tcp = pd.oMf[panda.tcp_frame].translation
        worst = max(worst, float(np.linalg.norm(d.site_xpos[panda.tcp_site] - tcp)))
    return worst
