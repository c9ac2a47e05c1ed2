"""The simulated Franka arm, built at run time for MuJoCo (physics) and Pinocchio (kinematics).

Both models come from the same URDF: for the Panda/FER (``robot_model="fer"``, the default) the one
``example-robot-data`` ships (``panda_description/urdf/panda.urdf`` under
``site-packages/cmeel.prefix/share/example-robot-data/robots``), for the FR3
(``robot_model="fr3"``) franky-sim's ``assets/fr3.urdf`` (:mod:`~dsmotion.robot.descriptions`);
nothing is downloaded and no model file is copied into this repository.  Names below are the
Panda's (``panda_*``); the FR3's are ``fr3_*``, its limits :data:`~dsmotion.robot.robot_limits.FR3_LIMITS`.

MuJoCo
    The URDF is loaded through :class:`mujoco.MjSpec` after injecting
    ``<mujoco><compiler meshdir=… discardvisual="true" strippath="true" balanceinertia="true"
    fusestatic="false"/></mujoco>`` (``fusestatic="false"`` keeps the ``panda_hand`` body).  The finger
    joints and their mimic equality are removed (the hand is rigid), and MjSpec adds: armature and
    damping on the 7 arm joints, 7 actuators ``actuator1..7``, a ``tcp`` site on ``panda_hand`` at
    z = 0.1034 m (the ``panda_hand_tcp`` frame of the URDF), a floor plane, and a 1 ms time step.

    ``actuation="position"``: joint position servos with the MuJoCo Menagerie Panda's gains
    (kp = 4500 N m/rad for J1–J4, 2000 for J5–J7; kv = 450 / 200 N m s/rad), force limited to the
    Panda's torque limits; gravity is compensated by MuJoCo (``gravcomp="1"`` on every body), as the
    Panda's own controller does.  ``actuation="torque"``: motors (gear 1, ctrl limited to the torque
    limits); the control loop then computes τ = bias(q, q̇) + K_p (q_d − q) + K_d (q̇_d − q̇) + d·q̇
    itself (gravity, Coriolis and damping compensation), see :meth:`PandaModel.torque_command`.

Pinocchio
    ``pin.buildModelFromUrdf`` and :func:`pinocchio.buildReducedModel` locking the two finger joints
    (at 0), so the model has the 7 arm joints and the frame ``panda_hand_tcp``.

Your own MJCF
    ``build_panda(mjcf="robot.xml")`` (:mod:`~dsmotion.robot.mjcf`) uses your MuJoCo model for the
    physics and still the URDF for Pinocchio.  Expected names (all changeable by arguments): the 7 arm hinge joints
    ``panda_joint1`` … ``panda_joint7`` (``joint_names``), contiguous in ``qpos``/``qvel``; a site
    ``tcp`` at the tool centre point (``tcp_site``); optionally 7 actuators, one per arm joint and in
    joint order, either position servos (``biastype="affine"``, the default Menagerie style) or motors
    — without actuators, ours are added.  The TCP pose of the MJCF is compared with Pinocchio's at a
    few configurations and a mismatch over ``consistency_tol`` raises
    :class:`~dsmotion.errors.InvalidParameterError`.  (The MuJoCo Menagerie ``franka_emika_panda``
    uses joint names ``joint1``…``joint7`` and has no ``tcp`` site: pass ``joint_names`` and add a
    site.)
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dsmotion.errors import InvalidParameterError
from dsmotion.robot._extras import mujoco, pin
from dsmotion.robot.actuators import (
    DEFAULT_KP,
    DEFAULT_KV,
    DEFAULT_TORQUE_KD,
    DEFAULT_TORQUE_KP,
    add_arm_actuators,
    gains,
)
from dsmotion.robot.descriptions import panda_description_dir, panda_urdf_path, robot_description
from dsmotion.robot.limits import PANDA_LIMITS, PandaLimits, _check_q

__all__ = [
    "ARM_JOINTS",
    "DEFAULT_KP",
    "DEFAULT_KV",
    "DEFAULT_TORQUE_KD",
    "DEFAULT_TORQUE_KP",
    "Q_HOME",
    "TCP_FRAME",
    "TCP_OFFSET",
    "PandaModel",
    "build_mujoco_model",
    "build_panda",
    "build_pinocchio_model",
    "mujoco_spec_from_urdf",
    "panda_description_dir",
    "panda_urdf_path",
]

ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
TCP_FRAME = "panda_hand_tcp"
#: The TCP is panda_hand + this offset along the hand's z axis [m] (URDF, FCI docs).
TCP_OFFSET = 0.1034
#: A comfortable "ready" configuration: the hand points down in front of the robot.
Q_HOME = np.array([0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4])
Q_HOME.setflags(write=False)


def _urdf(urdf: Any, robot_model: str = "fer") -> Path:
    p = robot_description(robot_model).urdf_path() if urdf is None else Path(urdf)
    if not p.is_file():
        raise InvalidParameterError(f"invalid parameter `urdf`: no such file {str(p)!r}")
    return p


def mujoco_spec_from_urdf(
    urdf: Any = None, meshdir: Any = None, robot_model: str = "fer"
) -> mujoco.MjSpec:
    """An :class:`mujoco.MjSpec` of the URDF as MuJoCo parses it (no actuators yet).

    Parameters
    ----------
    urdf : path, optional
        Default: the URDF of ``robot_model`` (:mod:`~dsmotion.robot.descriptions`).
    meshdir : path, optional
        Folder with the STL collision meshes; default: the model's own.
    robot_model : {"fer", "fr3"}
    """
    desc = robot_description(robot_model)
    path = _urdf(urdf, robot_model)
    mesh = Path(meshdir) if meshdir is not None else desc.meshdir(path)
    if not mesh.is_dir():
        raise InvalidParameterError(f"invalid parameter `meshdir`: no such folder {str(mesh)!r}")
    text = path.read_text()
    inject = (
        f'<mujoco><compiler meshdir="{mesh}" discardvisual="true" strippath="true" '
        'balanceinertia="true" fusestatic="false"/></mujoco>'
    )
    text, n = re.subn(r"(<robot\b[^>]*>)", lambda m: m.group(1) + inject, text, count=1)
    if n != 1:
        raise InvalidParameterError(
            f"invalid parameter `urdf`: {str(path)!r} has no <robot> element"
        )
    return mujoco.MjSpec.from_string(text)


def _add_scene(spec: Any, floor: bool, lights: bool) -> None:
    """A floor plane at z = 0; a light and the ``overview`` camera (offscreen rendering)."""
    if floor:
        g = spec.worldbody.add_geom()
        g.name = "floor"
        g.type = mujoco.mjtGeom.mjGEOM_PLANE
        g.size = [2.0, 2.0, 0.05]
        g.rgba = [0.75, 0.75, 0.72, 1.0]
    if lights:
        li = spec.worldbody.add_light()
        li.pos = [0.5, -0.5, 2.0]
        li.dir = [-0.2, 0.2, -1.0]
        target = spec.worldbody.add_body()  # a static, massless point the camera looks at
        target.name = "view_target"
        target.pos = [0.35, 0.0, 0.35]
        cam = spec.worldbody.add_camera()
        cam.name = "overview"
        cam.pos = [1.45, -1.05, 0.95]
        cam.mode = mujoco.mjtCamLight.mjCAMLIGHT_TARGETBODY
        cam.targetbody = "view_target"


def _check_physics(actuation: str, armature: float, damping: float, timestep: float) -> None:
    if actuation not in ("position", "torque"):
        raise InvalidParameterError(
            f"invalid parameter `actuation`: {actuation!r} (expected 'position' or 'torque')"
        )
    if not (math.isfinite(timestep) and 0 < timestep <= 0.01):
        raise InvalidParameterError(
            f"invalid parameter `timestep`: {timestep!r} (need 0 < timestep <= 0.01)"
        )
    for name, val in (("armature", armature), ("damping", damping)):
        if not (math.isfinite(val) and val >= 0):
            raise InvalidParameterError(
                f"invalid parameter `{name}`: {val!r} (need a finite value >= 0)"
            )


def build_mujoco_model(
    urdf: Any = None,
    actuation: str = "position",
    kp: Any = None,
    kv: Any = None,
    armature: float = 0.1,
    damping: float = 1.0,
    timestep: float = 0.001,
    floor: bool = True,
    lights: bool = True,
    robot_model: str = "fer",
) -> tuple[mujoco.MjModel, mujoco.MjSpec]:
    """Compile the MuJoCo arm from the URDF (see the module docstring).

    Parameters
    ----------
    urdf : path, optional
    actuation : {"position", "torque"}
    kp, kv : array_like (7,), optional
        Position-servo gains (``actuation="position"``); defaults :data:`DEFAULT_KP`, :data:`DEFAULT_KV`.
    armature : float
        Rotor inertia added to every arm joint [kg m²].
    damping : float
        Viscous joint damping [N m s/rad].
    timestep : float
        Physics step [s] (1 ms: one control tick per step).
    floor : bool
        Add a floor plane at z = 0.
    lights : bool
        Add a light and a camera ``overview`` (for offscreen rendering).
    robot_model : {"fer", "fr3"}
        Names, URDF and torque limits (:mod:`~dsmotion.robot.descriptions`).

    Returns
    -------
    (MjModel, MjSpec)
    """
    _check_physics(actuation, armature, damping, timestep)
    kp_ = gains(kp, DEFAULT_KP, "kp")
    kv_ = gains(kv, DEFAULT_KV, "kv")
    desc = robot_description(robot_model)
    spec = mujoco_spec_from_urdf(urdf, robot_model=robot_model)
    for eq in list(spec.equalities):  # the finger mimic constraint
        spec.delete(eq)
    for j in list(spec.joints):
        if j.name in desc.finger_joints:
            spec.delete(j)
    for name in desc.arm_joints:
        j = spec.joint(name)
        if j is None:
            raise InvalidParameterError(f"invalid parameter `urdf`: it has no joint {name!r}")
        j.armature = float(armature)
        j.damping = [float(damping), 0.0, 0.0]
    add_arm_actuators(spec, desc.arm_joints, actuation, kp_, kv_, desc.limits.torque)
    if actuation == "position":
        for b in spec.bodies:
            b.gravcomp = 1.0
    hand = spec.body(desc.hand_body)
    if hand is None:
        raise InvalidParameterError(f"invalid parameter `urdf`: it has no body {desc.hand_body!r}")
    s = hand.add_site()
    s.name = "tcp"
    s.pos = [0.0, 0.0, TCP_OFFSET]
    s.size = [0.01, 0.01, 0.01]
    _add_scene(spec, floor, lights)
    spec.option.timestep = float(timestep)
    # stable with stiff servos (as the Menagerie Panda)
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.modelname = f"{desc.prefix}_dsmotion"
    return spec.compile(), spec


def build_pinocchio_model(urdf: Any = None, robot_model: str = "fer") -> pin.Model:
    """The Pinocchio model of the 7 arm joints (finger joints locked at 0), with the TCP frame
    (``panda_hand_tcp`` / ``fr3_hand_tcp``)."""
    desc = robot_description(robot_model)
    path = _urdf(urdf, robot_model)
    full = pin.buildModelFromUrdf(str(path))
    lock = [full.getJointId(n) for n in desc.finger_joints if full.existJointName(n)]
    model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
    if model.nq != 7:
        raise InvalidParameterError(
            f"invalid parameter `urdf`: the reduced model has {model.nq} joints, expected 7"
        )
    if not model.existFrame(desc.tcp_frame):
        raise InvalidParameterError(f"invalid parameter `urdf`: it has no frame {desc.tcp_frame!r}")
    return model


@dataclass
class PandaModel:
    """The simulated Panda: a MuJoCo model for the physics and a Pinocchio model for the kinematics.

    Attributes
    ----------
    mj_model : mujoco.MjModel
    pin_model : pinocchio.Model
        7 joints, frame :data:`TCP_FRAME`.
    actuation : {"position", "torque"}
    kp, kv : ndarray (7,)
        Servo gains (position mode) or joint impedance gains (torque mode).
    damping : ndarray (7,)
        The MuJoCo joints' viscous damping (compensated by the servo command).
    qpos_adr, qvel_adr, ctrl_adr : int
        Start of the 7 arm joints in ``qpos``/``qvel`` and of the 7 actuators in ``ctrl``.
    tcp_site : int
        MuJoCo site id of the TCP.
    tcp_frame : int
        Pinocchio frame id of the TCP.
    limits : PandaLimits
    urdf : Path
    q_home : ndarray (7,)
    source : str
        ``"urdf"`` or the MJCF's path.
    robot_model : {"fer", "fr3"}
    tcp_frame_name : str
        The Pinocchio TCP frame (``panda_hand_tcp``, ``fr3_hand_tcp``).
    """

    mj_model: Any
    pin_model: Any
    actuation: str
    kp: np.ndarray
    kv: np.ndarray
    damping: np.ndarray
    qpos_adr: int
    qvel_adr: int
    ctrl_adr: int
    tcp_site: int
    tcp_frame: int
    urdf: Path
    limits: PandaLimits = PANDA_LIMITS
    q_home: np.ndarray = field(default_factory=lambda: Q_HOME.copy())
    source: str = "urdf"
    robot_model: str = "fer"
    tcp_frame_name: str = TCP_FRAME

    @property
    def dt(self) -> float:
        """The physics time step [s]."""
        return float(self.mj_model.opt.timestep)

    def new_data(self) -> tuple[Any, Any]:
        """Fresh ``(mujoco.MjData, pinocchio.Data)``."""
        return mujoco.MjData(self.mj_model), self.pin_model.createData()

    def check_q(self, q: Any, name: str = "q") -> np.ndarray:
        """``q`` as a float64 array (7,) (a copy); raises InvalidInputError for a wrong shape or NaN."""
        return _check_q(q, name).copy()

    def set_state(self, data: Any, q: Any, qd: Any = None) -> None:
        """Put the MuJoCo arm at ``q`` (7,) with velocity ``qd`` (default 0), the servos holding it
        there, and recompute the derived quantities (``mj_forward``)."""
        q = self.check_q(q)
        qd = np.zeros(7) if qd is None else self.check_q(qd, "qd")
        data.qpos[self.qpos_adr : self.qpos_adr + 7] = q
        data.qvel[self.qvel_adr : self.qvel_adr + 7] = qd
        data.qacc_warmstart[:] = 0.0
        if self.actuation == "position":
            data.ctrl[self.ctrl_adr : self.ctrl_adr + 7] = q
        else:
            data.ctrl[self.ctrl_adr : self.ctrl_adr + 7] = 0.0
        mujoco.mj_forward(self.mj_model, data)

    def tcp_pose_mujoco(self, data: Any) -> tuple[np.ndarray, np.ndarray]:
        """TCP position (3,) and rotation matrix (3, 3) from MuJoCo's last kinematics pass."""
        return data.site_xpos[self.tcp_site].copy(), data.site_xmat[self.tcp_site].reshape(
            3, 3
        ).copy()

    def tcp_jacobian_mujoco(self, data: Any) -> np.ndarray:
        """TCP Jacobian (6, 7) from MuJoCo (``mj_jacSite``: linear rows then angular rows, world
        frame), needs a kinematics pass (``mj_forward``) on ``data``."""
        jp = np.zeros((3, self.mj_model.nv))
        jr = np.zeros((3, self.mj_model.nv))
        mujoco.mj_jacSite(self.mj_model, data, jp, jr, self.tcp_site)
        s = slice(self.qvel_adr, self.qvel_adr + 7)
        return np.vstack([jp[:, s], jr[:, s]])

    def servo_offset(self) -> np.ndarray:
        """(kv + damping)/kp: the position-servo reference is q_d + offset·q̇_d, so that the servo's
        force kp(ref − q) − kv q̇ − d q̇ equals kp(q_d − q) + (kv + d)(q̇_d − q̇) (position mode)."""
        return (self.kv + self.damping) / self.kp

    def torque_command(
        self, data: Any, q_des: np.ndarray, qd_des: np.ndarray, out: np.ndarray
    ) -> np.ndarray:
        """τ = bias + K_p (q_d − q) + K_d (q̇_d − q̇) + d q̇, clipped to the torque limits (torque mode).

        ``bias`` is MuJoCo's ``qfrc_bias`` (gravity and Coriolis/centrifugal forces), valid after
        ``mj_step1`` (or ``mj_forward``) on ``data``.  Writes into ``out`` (7,).
        """
        qa, va = self.qpos_adr, self.qvel_adr
        q = data.qpos[qa : qa + 7]
        qd = data.qvel[va : va + 7]
        np.subtract(q_des, q, out=out)
        out *= self.kp
        out += self.kv * (qd_des - qd)
        out += data.qfrc_bias[va : va + 7]
        out += self.damping * qd
        np.clip(out, -self.limits.torque, self.limits.torque, out=out)
        return out

    def info(self) -> dict[str, Any]:
        """A JSON-able description (for run headers)."""
        return {
            "source": self.source,
            "robot_model": self.robot_model,
            "urdf": str(self.urdf),
            "actuation": self.actuation,
            "kp": self.kp.tolist(),
            "kv": self.kv.tolist(),
            "damping": self.damping.tolist(),
            "timestep": self.dt,
            "nq": int(self.mj_model.nq),
        }


def build_panda(
    urdf: Any = None,
    mjcf: Any = None,
    actuation: str = "position",
    kp: Any = None,
    kv: Any = None,
    armature: float = 0.1,
    damping: float = 1.0,
    timestep: float = 0.001,
    joint_names: Any = None,
    tcp_site: str = "tcp",
    limits: PandaLimits | None = None,
    consistency_tol: float = 1e-4,
    robot_model: str = "fer",
) -> PandaModel:
    """Build the simulated arm (MuJoCo + Pinocchio) — see the module docstring.

    Parameters
    ----------
    urdf : path, optional
        The arm's URDF (default: that of ``robot_model``), for Pinocchio always, and for MuJoCo
        unless ``mjcf`` (your own MuJoCo model, :mod:`~dsmotion.robot.mjcf`) is given.
    mjcf : path, optional
    actuation : {"position", "torque"}
        For the URDF-built model; for an MJCF with actuators it is read from them.
    kp, kv : array_like (7,), optional
        Position-servo gains (position mode) or joint-impedance gains (torque mode; defaults
        :data:`DEFAULT_TORQUE_KP`, :data:`DEFAULT_TORQUE_KD`).
    armature, damping, timestep
        See :func:`build_mujoco_model` (an MJCF's own values are used).
    joint_names, tcp_site
        The MJCF's 7 arm joints (default ``<prefix>_joint1..7``) and TCP site.
    limits : PandaLimits, optional
        Default: the robot model's (``PANDA_LIMITS``, ``robot_limits.FR3_LIMITS``).
    consistency_tol : float
        Largest accepted TCP position difference [m] between MuJoCo and Pinocchio (MJCF only).
    robot_model : {"fer", "fr3"}
        The Panda/FER (example-robot-data) or the FR3 (franky-sim's URDF).

    Returns
    -------
    PandaModel
    """
    from dsmotion.robot.mjcf import load_mjcf, tcp_mismatch

    desc = robot_description(robot_model)
    pin_model = build_pinocchio_model(urdf, robot_model)
    names = tuple(joint_names) if joint_names is not None else desc.arm_joints
    if len(names) != 7 or (mjcf is None and names != desc.arm_joints):
        raise InvalidParameterError(
            f"invalid parameter `joint_names`: {joint_names!r} (7 names, only for an MJCF model)"
        )
    if mjcf is None:
        m, _ = build_mujoco_model(
            urdf, actuation, kp, kv, armature, damping, timestep, robot_model=robot_model
        )
        source, act, torque_mode = "urdf", actuation, actuation != "position"
        kp_ = gains(kp, DEFAULT_TORQUE_KP if torque_mode else DEFAULT_KP, "kp")
        kv_ = gains(kv, DEFAULT_TORQUE_KD if torque_mode else DEFAULT_KV, "kv")
    else:
        m, act, kp_, kv_ = load_mjcf(mjcf, names, actuation, kp, kv, desc.limits.torque)
        source = str(mjcf)
    panda = _assemble(m, pin_model, act, kp_, kv_, names, tcp_site, desc, limits)
    panda.source, panda.urdf = source, _urdf(urdf, robot_model)
    if mjcf is not None:
        err = tcp_mismatch(panda)
        if err > consistency_tol:
            raise InvalidParameterError(
                f"invalid parameter `mjcf`: its TCP differs from the URDF's by {err:.3g} m "
                f"(> consistency_tol = {consistency_tol}); check the joint names, the "
                f"`{tcp_site}` site and the kinematics"
            )
    return panda


def _assemble(
    m: Any,
    pin_model: Any,
    act: str,
    kp: np.ndarray,
    kv: np.ndarray,
    names: tuple[str, ...],
    tcp_site: str,
    desc: Any,
    limits: PandaLimits | None,
) -> PandaModel:
    """The :class:`PandaModel` of a compiled MuJoCo model and the Pinocchio model."""
    from dsmotion.robot.mjcf import arm_addresses

    qadr, vadr, cadr, sid, damping = arm_addresses(m, names, tcp_site)
    return PandaModel(
        mj_model=m,
        pin_model=pin_model,
        actuation=act,
        kp=kp,
        kv=kv,
        damping=damping,
        qpos_adr=qadr,
        qvel_adr=vadr,
        ctrl_adr=cadr,
        tcp_site=sid,
        tcp_frame=pin_model.getFrameId(desc.tcp_frame),
        urdf=Path(),
        limits=desc.limits if limits is None else limits,
        robot_model=desc.name,
        tcp_frame_name=desc.tcp_frame,
    )
