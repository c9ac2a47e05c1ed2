r"""Panda kinematics: forward kinematics and Jacobian (Pinocchio), the modified-DH forward
kinematics of the Franka documentation, a position-level inverse kinematics, and the
damped-least-squares differential IK of the 1 kHz loop.

Frames: the base frame is ``panda_link0`` (x forward, z up); the TCP is ``panda_hand_tcp``,
0.1034 m along the hand's z axis from the flange-mounted hand (which is turned −π/4 about z).
Jacobians are (6, 7), rows [linear; angular], expressed in the base frame at the TCP
(Pinocchio's ``LOCAL_WORLD_ALIGNED``), so ``J @ q̇ = [ṗ; ω]``.

Modified DH (Craig 2005, the convention of the Franka control interface docs, used by the thesis
in Sec. 5.1 to turn joint recordings into Cartesian paths): link i's frame is reached from
link i−1's by

    T_i = Rot_x(α_{i−1}) · Trans_x(a_{i−1}) · Rot_z(θ_i) · Trans_z(d_i)

with, for i = 1..7 and the flange (θ = 0),

    a = [0, 0, 0, 0.0825, −0.0825, 0, 0.088, 0]
    d = [0.333, 0, 0.316, 0, 0.384, 0, 0, 0.107]
    α = [0, −π/2, π/2, π/2, −π/2, π/2, π/2, 0]

then the hand Rot_z(−π/4) and the TCP Trans_z(0.1034).

Differential IK (damped least squares; Nakamura & Hanafusa 1986, Wampler 1986; null-space
projection of a secondary task, Liégeois 1977): with the task velocity
e = [v; k_o log(R_d Rᵀ)] (the DS's linear velocity and an orientation-hold term),

    z   = k_p (q_rest − q) + k_l (clip(q, q_min + m, q_max − m) − q) / m
    q̇   = z + Jᵀ (J Jᵀ + λ² I)⁻¹ (e − J z)

which equals J⁺_λ e + (I − J⁺_λ J) z with J⁺_λ = Jᵀ(JJᵀ + λ²I)⁻¹: the primary task e is
realised (up to the damping), and the posture/joint-limit term z acts in the null space.  The
6×6 system is solved by one Cholesky factorisation (Eigen's LLT through eigenpy).  A command
faster than the joint velocity limits is scaled down as a whole (its direction is kept).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from dsmotion.errors import ConvergenceError, InvalidInputError, InvalidParameterError
from dsmotion.robot._extras import eigenpy, pin
from dsmotion.robot.limits import PANDA_LIMITS, PandaLimits, _check_q, _clip

_sub, _add, _mul, _abs, _dot = np.subtract, np.add, np.multiply, np.absolute, np.dot

__all__ = [
    "DH_A",
    "DH_ALPHA",
    "DH_D",
    "HAND_ROTATION_Z",
    "DifferentialIK",
    "PandaKinematics",
    "dh_forward_kinematics",
    "dh_transforms",
    "rotation_error",
]

DH_A = np.array([0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088, 0.0])
DH_D = np.array([0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0, 0.107])
DH_ALPHA = np.array(
    [0.0, -math.pi / 2, math.pi / 2, math.pi / 2, -math.pi / 2, math.pi / 2, math.pi / 2, 0.0]
)
#: The hand is mounted on the flange turned by −π/4 about z.
HAND_ROTATION_Z = -math.pi / 4
for _a in (DH_A, DH_D, DH_ALPHA):
    _a.setflags(write=False)


def _mdh(a: float, d: float, alpha: float, theta: float) -> np.ndarray:
    ca, sa = math.cos(alpha), math.sin(alpha)
    ct, st = math.cos(theta), math.sin(theta)
    return np.array(
        [
            [ct, -st, 0.0, a],
            [st * ca, ct * ca, -sa, -d * sa],
            [st * sa, ct * sa, ca, d * ca],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def dh_transforms(q: Any) -> list[np.ndarray]:
    """Base-frame poses (4×4) of the link frames 1..7 and of the flange from the modified DH
    parameters (module docstring).

    Parameters
    ----------
    q : array_like (7,)

    Returns
    -------
    list of 8 ndarrays (4, 4)
    """
    qq = _check_q(q)
    theta = np.append(qq, 0.0)
    T = np.eye(4)
    out = []
    for i in range(8):
        T = T @ _mdh(DH_A[i], DH_D[i], DH_ALPHA[i], float(theta[i]))
        out.append(T.copy())
    return out


def dh_forward_kinematics(q: Any, frame: str = "tcp", tcp_offset: float = 0.1034) -> np.ndarray:
    """Pose (4×4) of ``frame`` ∈ {"flange", "hand", "tcp"} from the modified DH parameters.

    ``"hand"`` is the flange turned by −π/4 about z (the ``panda_hand`` frame); ``"tcp"`` is the hand
    translated by ``tcp_offset`` along its z axis (``panda_hand_tcp``).
    """
    if frame not in ("flange", "hand", "tcp"):
        raise InvalidParameterError(
            f"invalid parameter `frame`: {frame!r} (expected 'flange', 'hand' or 'tcp')"
        )
    T = dh_transforms(q)[-1]
    if frame == "flange":
        return T
    c, s = math.cos(HAND_ROTATION_Z), math.sin(HAND_ROTATION_Z)
    H = np.array([[c, -s, 0.0, 0.0], [s, c, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    T = T @ H
    if frame == "tcp":
        T = T.copy()
        T[:3, 3] += T[:3, 2] * tcp_offset
    return T


def rotation_error(R_desired: Any, R: Any) -> np.ndarray:
    """log(R_d Rᵀ) as a rotation vector (3,) in the base frame: the angular velocity that turns R
    into R_d in unit time."""
    Rd = np.asarray(R_desired, dtype=np.float64).reshape(3, 3)
    Rc = np.asarray(R, dtype=np.float64).reshape(3, 3)
    return np.asarray(pin.log3(Rd @ Rc.T))


class PandaKinematics:
    """Forward kinematics and TCP Jacobian of the 7-joint Panda through Pinocchio.

    Parameters
    ----------
    model : PandaModel or pinocchio.Model
        A :class:`~dsmotion.robot.panda.PandaModel` or a Pinocchio model with ``frame``.
    frame : str, optional
        The end-effector frame (default: the PandaModel's ``tcp_frame_name``, else
        ``panda_hand_tcp``).

    Notes
    -----
    :meth:`update` is the allocation-light hot-path call: one ``pinocchio.computeFrameJacobian``
    (forward kinematics of the joints, the frame placement and the frame Jacobian in one pass).
    Afterwards :attr:`position` (3,) and :attr:`rotation` (3, 3) are *views* into Pinocchio's data
    holding the TCP pose, and :attr:`J` is the (6, 7) Jacobian.
    """

    def __init__(self, model: Any, frame: str | None = None) -> None:
        if frame is None:
            frame = getattr(model, "tcp_frame_name", "panda_hand_tcp")
        pm = getattr(model, "pin_model", model)
        if not isinstance(pm, pin.Model):
            raise InvalidParameterError(
                f"invalid parameter `model`: expected a PandaModel or pinocchio.Model, got {type(model).__name__}"
            )
        if not pm.existFrame(frame):
            raise InvalidParameterError(
                f"invalid parameter `frame`: the model has no frame {frame!r}"
            )
        if pm.nq != 7 or pm.nv != 7:
            raise InvalidParameterError(
                f"invalid parameter `model`: expected 7 joints, got nq = {pm.nq}"
            )
        self.model = pm
        self.data = pm.createData()
        self.frame = frame
        self.frame_id = pm.getFrameId(frame)
        self.q_min = np.array(pm.lowerPositionLimit, dtype=np.float64)
        self.q_max = np.array(pm.upperPositionLimit, dtype=np.float64)
        self.J = pin.computeFrameJacobian(
            pm, self.data, np.zeros(7), self.frame_id, pin.LOCAL_WORLD_ALIGNED
        )
        M = self.data.oMf[self.frame_id]
        self.position = M.translation  # views into self.data
        self.rotation = M.rotation
        self._LWA = pin.LOCAL_WORLD_ALIGNED

    def update(self, q: np.ndarray) -> np.ndarray:
        """Kinematics at ``q`` (float64 (7,), not checked): returns J (6, 7) and refreshes the
        :attr:`position` / :attr:`rotation` views."""
        J = pin.computeFrameJacobian(self.model, self.data, q, self.frame_id, self._LWA)
        self.J = J
        return J

    def fk(self, q: Any) -> tuple[np.ndarray, np.ndarray]:
        """TCP position (3,) and rotation (3, 3) at ``q`` (copies)."""
        qq = _check_q(q)
        pin.framesForwardKinematics(self.model, self.data, qq)
        M = self.data.oMf[self.frame_id]
        return np.array(M.translation), np.array(M.rotation)

    def fk_batch(self, Q: Any) -> tuple[np.ndarray, np.ndarray]:
        """TCP positions (T, 3) and rotations (T, 3, 3) at every row of ``Q`` (T, 7)."""
        QQ = np.asarray(Q, dtype=np.float64)
        if QQ.ndim != 2 or QQ.shape[1] != 7:
            raise InvalidInputError(f"Q must have shape (T, 7), got {QQ.shape}")
        if not np.all(np.isfinite(QQ)):
            raise InvalidInputError("Q contains NaN or Inf")
        P = np.empty((QQ.shape[0], 3))
        R = np.empty((QQ.shape[0], 3, 3))
        fid = self.frame_id
        for i in range(QQ.shape[0]):
            pin.framesForwardKinematics(self.model, self.data, QQ[i])
            M = self.data.oMf[fid]
            P[i] = M.translation
            R[i] = M.rotation
        return P, R

    def jacobian(self, q: Any) -> np.ndarray:
        """TCP Jacobian (6, 7) at ``q`` (rows [linear; angular], base frame, at the TCP)."""
        qq = _check_q(q)
        return np.array(
            pin.computeFrameJacobian(self.model, self.data, qq, self.frame_id, self._LWA)
        )

    def inverse_kinematics(
        self,
        position: Any,
        rotation: Any = None,
        q0: Any = None,
        q_rest: Any = None,
        tol: float = 1e-6,
        max_iter: int = 500,
        damping: float = 1e-3,
        posture_gain: float = 0.05,
        margin: float = 0.05,
    ) -> np.ndarray:
        """A configuration q with the TCP at ``position`` (and ``rotation``, default: that at ``q0``).

        Closed-loop inverse kinematics: q ← q + J⁺_λ [p_d − p; log(R_d Rᵀ)] + null-space pull
        towards ``q_rest`` (default ``q0``), each step clipped to the joint range shrunk by
        ``margin``.

        Raises
        ------
        ConvergenceError
            If the pose error is still above ``tol`` (m / rad) after ``max_iter`` iterations
            (the target is out of reach or only reachable outside the margins).
        """
        from dsmotion.robot.panda import Q_HOME

        p_d = np.asarray(position, dtype=np.float64).reshape(-1)
        if p_d.shape != (3,) or not np.all(np.isfinite(p_d)):
            raise InvalidInputError(f"position must be 3 finite numbers, got {position!r}")
        q = Q_HOME.copy() if q0 is None else _check_q(q0, "q0").copy()
        rest = q.copy() if q_rest is None else _check_q(q_rest, "q_rest")
        if rotation is None:
            R_d = self.fk(q)[1]
        else:
            R_d = np.asarray(rotation, dtype=np.float64).reshape(3, 3)
            if not np.all(np.isfinite(R_d)) or not np.allclose(R_d @ R_d.T, np.eye(3), atol=1e-6):
                raise InvalidInputError("rotation must be a 3x3 rotation matrix")
        lo = self.q_min + margin
        hi = self.q_max - margin
        err = np.zeros(6)
        lam2 = damping * damping
        for _ in range(max_iter):
            J = pin.computeFrameJacobian(self.model, self.data, q, self.frame_id, self._LWA)
            M = self.data.oMf[self.frame_id]
            err[:3] = p_d - M.translation
            err[3:] = pin.log3(R_d @ M.rotation.T)
            if np.linalg.norm(err[:3]) < tol and np.linalg.norm(err[3:]) < tol:
                return q
            z = posture_gain * (rest - q)
            y = np.linalg.solve(J @ J.T + lam2 * np.eye(6), err - J @ z)
            step = z + J.T @ y
            n = np.linalg.norm(step)
            if n > 0.2:
                step *= 0.2 / n
            q = np.clip(q + step, lo, hi)
        raise ConvergenceError(
            f"inverse kinematics did not converge to {p_d.tolist()} (position error {np.linalg.norm(err[:3]):.3g} m, "
            f"orientation error {np.linalg.norm(err[3:]):.3g} rad after {max_iter} iterations)"
        )


class DifferentialIK:
    r"""Damped-least-squares differential IK with orientation hold, posture and joint-limit terms
    (equations in the module docstring).

    Parameters
    ----------
    limits : PandaLimits
        Joint ranges and velocity limits.
    damping : float
        λ of the damped least squares [m or rad]; small (1e-2) keeps the task accurate
        (σ²/(σ² + λ²) ≥ 0.99 for singular values σ ≥ 0.1) while bounding q̇ near singularities.
    orientation_gain : float
        k_o [1/s] of the orientation hold ω = k_o log(R_d Rᵀ).
    posture_gain : float
        k_p [1/s] of the null-space pull towards ``q_rest``.
    limit_margin : float
        m [rad]: the joint-limit term acts within m of a limit.
    limit_gain : float
        k_l [rad/s]: its strength at the limit.
    q_rest : array_like (7,), optional
        Posture (default: the Panda's home configuration; the loop sets the run's start).

    Notes
    -----
    :meth:`solve` allocates only the small vectors Pinocchio/eigenpy return.
    """

    def __init__(
        self,
        limits: PandaLimits = PANDA_LIMITS,
        damping: float = 1e-2,
        orientation_gain: float = 5.0,
        posture_gain: float = 1.0,
        limit_margin: float = 0.2,
        limit_gain: float = 1.0,
        q_rest: Any = None,
    ) -> None:
        for name, val in (
            ("damping", damping),
            ("orientation_gain", orientation_gain),
            ("posture_gain", posture_gain),
            ("limit_gain", limit_gain),
        ):
            if not (isinstance(val, (int, float)) and math.isfinite(val) and val >= 0):
                raise InvalidParameterError(
                    f"invalid parameter `{name}`: {val!r} (need a finite number >= 0)"
                )
        if not (
            isinstance(limit_margin, (int, float))
            and math.isfinite(limit_margin)
            and limit_margin > 0
        ):
            raise InvalidParameterError(
                f"invalid parameter `limit_margin`: {limit_margin!r} (need a positive number)"
            )
        from dsmotion.robot.panda import Q_HOME

        self.limits = limits
        self.damping = float(damping)
        self.orientation_gain = float(orientation_gain)
        self.posture_gain = float(posture_gain)
        self.limit_margin = float(limit_margin)
        self.limit_gain = float(limit_gain)
        self.q_rest = np.array(
            Q_HOME if q_rest is None else _check_q(q_rest, "q_rest"), dtype=np.float64
        )
        self.R_desired = np.eye(3)
        self._lo = limits.q_min + self.limit_margin
        self._hi = limits.q_max - self.limit_margin
        self._kl = self.limit_gain / self.limit_margin
        self._lam2I = self.damping**2 * np.eye(6)
        self._inv_vmax = 1.0 / limits.velocity
        self._vmin2 = float(limits.velocity.min()) ** 2
        self._kp_rest = self.posture_gain * self.q_rest
        self._k_q = self.posture_gain + self._kl
        self._A = np.zeros((6, 6))
        self._Rerr = np.zeros((3, 3))
        self._z = np.zeros(7)
        self._t7 = np.zeros(7)
        self._r6 = np.zeros(6)
        self._llt = eigenpy.LLT(np.eye(6))

    def set_posture(self, q_rest: Any) -> None:
        """Set the null-space posture target (7,)."""
        self.q_rest[:] = _check_q(q_rest, "q_rest")
        self._kp_rest[:] = self.posture_gain * self.q_rest

    def set_orientation(self, R_desired: Any) -> None:
        """Set the orientation to hold (3, 3)."""
        R = np.asarray(R_desired, dtype=np.float64).reshape(3, 3)
        if not np.all(np.isfinite(R)) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
            raise InvalidInputError("R_desired must be a 3x3 rotation matrix")
        self.R_desired[:] = R

    def orientation_into(self, R: np.ndarray, out: np.ndarray) -> np.ndarray:
        """out (3,) = k_o log(R_d Rᵀ)."""
        np.dot(self.R_desired, R.T, out=self._Rerr)
        np.multiply(pin.log3(self._Rerr), self.orientation_gain, out=out)
        return out

    def solver(self) -> Any:
        """The hot-path form of :meth:`solve`: a function ``f(J, q, task, out)`` with every constant
        bound as a local.  It stays valid across :meth:`set_posture` / :meth:`set_orientation`
        (which update the arrays in place); the gains are those at the time of the call."""
        z, t7, r6, A, llt = self._z, self._t7, self._r6, self._A, self._llt
        lo, hi, kl, kp_rest, k_q = self._lo, self._hi, self._kl, self._kp_rest, self._k_q
        lam2I, inv_vmax, vmin2 = self._lam2I, self._inv_vmax, self._vmin2
        clip, mul, add, sub, dot, absolute = _clip, _mul, _add, _sub, _dot, _abs
        compute, solve = llt.compute, llt.solve

        def f(J: np.ndarray, q: np.ndarray, task: np.ndarray, out: np.ndarray) -> np.ndarray:
            clip(q, lo, hi, z)
            mul(z, kl, z)
            add(z, kp_rest, z)
            mul(q, k_q, t7)
            sub(z, t7, z)
            dot(J, z, r6)
            sub(task, r6, r6)
            dot(J, J.T, A)
            add(A, lam2I, A)
            compute(A)
            dot(solve(r6), J, out)
            add(out, z, out)
            if out.dot(out) > vmin2:
                mul(out, inv_vmax, t7)
                absolute(t7, t7)
                r = t7.max()
                if r > 1.0:
                    mul(out, 1.0 / r, out)
            return out

        return f

    def dls_constants(self) -> dict[str, Any]:
        """The constants :meth:`solver` binds (for the core's one-call controller step,
        ``dsmotion._core.ControllerKernel``): ``lo``, ``hi``, ``kl``, ``k_q``, ``damping2``,
        ``inv_vmax``, ``vmin2``, and ``kp_rest`` (the array :meth:`set_posture` updates in place)."""
        return {
            "lo": self._lo,
            "hi": self._hi,
            "kl": float(self._kl),
            "k_q": float(self._k_q),
            "damping2": float(self._lam2I[0, 0]),
            "inv_vmax": self._inv_vmax,
            "vmin2": float(self._vmin2),
            "kp_rest": self._kp_rest,
        }

    def solve(self, J: np.ndarray, q: np.ndarray, task: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Joint velocities (7,) into ``out`` for the task velocity ``task`` = [v; ω] (6,) at
        configuration ``q`` with TCP Jacobian ``J`` (6, 7).  Returns ``out``; if the result exceeds a
        joint velocity limit it is scaled down uniformly."""
        z = self._z
        t7 = self._t7
        r6 = self._r6
        A = self._A
        # z = k_p q_rest − (k_p + k_l/m) q + (k_l/m) clip(q, lo, hi)
        _clip(q, self._lo, self._hi, z)
        _mul(z, self._kl, z)
        _add(z, self._kp_rest, z)
        _mul(q, self._k_q, t7)
        _sub(z, t7, z)
        # q̇ = z + Jᵀ (J Jᵀ + λ² I)⁻¹ (e − J z)
        _dot(J, z, r6)
        _sub(task, r6, r6)
        _dot(J, J.T, A)
        _add(A, self._lam2I, A)
        llt = self._llt
        llt.compute(A)
        _dot(llt.solve(r6), J, out)
        _add(out, z, out)
        if out.dot(out) > self._vmin2:  # maybe over a velocity limit: scale uniformly
            _mul(out, self._inv_vmax, t7)
            _abs(t7, t7)
            r = t7.max()
            if r > 1.0:
                out *= 1.0 / r
        return out
