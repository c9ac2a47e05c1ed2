r"""The PC-side step of a tick: from the measured joint state to the joint-velocity command.

What the user's real-time process does each tick (Ahonen 2018, Ch. 4):

1. kinematics: TCP pose x, R and Jacobian J in one Pinocchio ``computeFrameJacobian`` call,
   and the orientation error log(R_d Rᵀ);
2. the DS: v = f(x) (``model.velocity_into(x, out)``, no allocation), times the logistic soft
   start s(t) = m/(1 + e^{−k(t − t₀)}) (Eq. 2.24) and capped at a Cartesian speed; a model that
   raises, or a velocity that is not finite or above ``max_model_speed``, stops the arm;
3. differential IK: q̇_ik from [v; ω_hold] (:class:`~dsmotion.robot.kinematics.DifferentialIK`);
4. checks: a non-finite command, the workspace box and reach sphere (for the TCP and for where
   the ramp to zero would stop it, :func:`make_stop_predictor`), the goal, the duration;
5. with ``limiter_side="pc"``: the low-pass filter and the rate limiter, before the transport.

:func:`make_controller` returns the step as a closure over preallocated arrays (no attribute
lookups in the hot path); its parts are made by the ``make_*`` functions below.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from dsmotion.errors import InvalidInputError, InvalidParameterError
from dsmotion.robot.kinematics import DifferentialIK, PandaKinematics
from dsmotion.robot.limits import PandaLimits

from .config import ControllerConfig, LoopConfig, SafetyConfig
from .recording import RowViews, column_slice
from .stop import StopControl

try:
    import pinocchio as pin
except ImportError as _e:  # pragma: no cover
    raise ImportError(
        "dsmotion.robot needs the simulation extras: pip install 'dsmotion[sim]'"
    ) from _e

__all__ = ["Reference", "make_controller", "make_stop_predictor", "prepare_model"]

#: Run the DS command and the IK of a tick as one core call (``dsmotion._core.ControllerKernel``)
#: when the model is a core model and the IK a ``DifferentialIK`` (on by default).  The core sums
#: the IK's products in another order than NumPy's BLAS and Eigen's LLT, so the joint commands
#: agree with the Python path to rounding (≈ 1e-16 rad/s per tick), not bit for bit:
#: ``scripts/loop_equivalence.py --mode kernel`` checks the two paths against each other (same
#: stop reasons and events, rows within 1e-9), its default mode checks the Python path bit for
#: bit against the reference loop.  ``CORE_TICK = False`` or ``DSMOTION_CORE_TICK=0`` (read when
#: a loop is built; the variable, when set to 0 or 1, wins over this flag) selects the Python path.
CORE_TICK = True


class Reference:
    """Adapter: a time-varying Cartesian velocity source ``fn(t, x, out)`` (teacher paths)."""

    #: ``model_kind`` in the recordings' metadata (the class's name before issue 12's split)
    kind = "_Reference"

    def __init__(self, fn: Callable[[float, np.ndarray, np.ndarray], None], goal: Any) -> None:
        self.fn = fn
        self.goal = np.asarray(goal, dtype=float)
        self.dim = 3


def prepare_model(
    model: Any, reference: Callable | None, goal: Any, c: ControllerConfig
) -> tuple[Any, np.ndarray]:
    """The velocity source of a loop and its goal, checked: a 3-D model (wrapped in
    :class:`dsmotion.SpeedModulatedDS` with ``c.speed``) or a :class:`Reference`."""
    if (model is None) == (reference is None):
        raise InvalidParameterError(
            "invalid parameter `model`: give exactly one of `model` and `reference`"
        )
    if reference is not None:
        if goal is None:
            raise InvalidParameterError("invalid parameter `goal`: required with `reference`")
        model = Reference(reference, goal)
    else:
        if not (hasattr(model, "velocity_into") or hasattr(model, "velocity")):
            raise InvalidParameterError(
                f"invalid parameter `model`: {type(model).__name__} has no velocity(x)"
            )
        dim = getattr(model, "dim", 3)
        if dim != 3:
            raise InvalidParameterError(
                f"invalid parameter `model`: the loop needs a 3-D model of the TCP position, "
                f"got dim = {dim}"
            )
        if c.speed is not None:
            import dsmotion

            if not isinstance(model, dsmotion.DynamicalSystem):
                raise InvalidParameterError(
                    "invalid parameter `speed`: speed modulation needs a core model "
                    "(dsmotion.DynamicalSystem)"
                )
            model = dsmotion.SpeedModulatedDS(
                model, float(c.speed), brake_radius=float(c.brake_radius)
            )
    g = goal if goal is not None else getattr(model, "goal", None)
    if g is None:
        raise InvalidParameterError("invalid parameter `goal`: the model has no goal; pass one")
    g = np.asarray(g, dtype=np.float64).reshape(-1)
    if g.shape != (3,) or not np.all(np.isfinite(g)):
        raise InvalidParameterError(
            f"invalid parameter `goal`: need 3 finite numbers, got {goal!r}"
        )
    return model, g


def make_stop_predictor(
    kin: PandaKinematics, cmd_lim: PandaLimits, dt: float, c: SafetyConfig
) -> Callable[..., str]:
    r"""Where the TCP would come to rest if the ramp to zero began now.

    The ramp scales the executed joint velocity v by a scalar s: 1 → 0 whose rate is at most
    ṡ = minᵢ Aᵢ/|vᵢ| and whose curvature is at most s̈ = minᵢ Jᵢ/|vᵢ| (A, J: the commanded
    limits).  Its rate profile is a trapezoid, so ∫s dt = 1/(2ṡ) + ṡ/(2s̈) ≤ maxᵢ |vᵢ|/(2Aᵢ) +
    maxᵢ Aᵢ/(2Jᵢ); the servo reference then ends at q_d + λ v with λ that bound plus
    1.5 maxᵢ Aᵢ/Jᵢ + Δt (the limiter unwinding a current acceleration, and the tick).  The
    returned function ``f(q_d, v, x0, x1, x2)`` (x: the TCP now) does the forward kinematics of
    that configuration and returns "" when the TCP would stop inside the workspace box and reach
    sphere shrunk by ``c.stop_margin``, else a description.

    The prediction (≈ 4 µs) is skipped while the TCP is farther from that boundary than
    2 u λ_max + 2 cm, u its speed over the last tick and λ_max the bound above at the velocity
    limits: the ramp moves it by at most 0.73 u λ_max in the runs measured; the 2 cm cover the
    servo's tracking offset.  The first call always predicts.
    """
    pm, fid = kin.model, kin.frame_id
    pdata = pm.createData()
    inv_a = 1.0 / cmd_lim.acceleration
    lag = float(2.0 * np.max(cmd_lim.acceleration / cmd_lim.jerk)) + dt
    qs, tmp = np.zeros(7), np.zeros(7)
    fk, place = pin.forwardKinematics, pin.updateFramePlacement
    mg = float(c.stop_margin)
    lo0, lo1, lo2 = (float(v) + mg for v in c.workspace_lo)
    hi0, hi1, hi2 = (float(v) - mg for v in c.workspace_hi)
    rc0, rc1, rc2 = (float(v) for v in c.reach_center)
    reach_m = float(c.reach) - mg
    reach2 = reach_m**2
    np_mul, np_add = np.multiply, np.add
    lam_max = 0.5 * float(np.max(cmd_lim.velocity * inv_a)) + lag
    gate_k, gate_c = 2.0 * lam_max, 0.02
    inv_dt = 1.0 / dt
    prev = [math.nan, math.nan, math.nan]
    sqrt = math.sqrt

    def stop_exit(q_des: np.ndarray, v: np.ndarray, x0: float, x1: float, x2: float) -> str:
        d0, d1, d2 = x0 - prev[0], x1 - prev[1], x2 - prev[2]
        prev[0], prev[1], prev[2] = x0, x1, x2
        r0, r1, r2 = x0 - rc0, x1 - rc1, x2 - rc2
        room = min(
            x0 - lo0,
            hi0 - x0,
            x1 - lo1,
            hi1 - x1,
            x2 - lo2,
            hi2 - x2,
            reach_m - sqrt(r0 * r0 + r1 * r1 + r2 * r2),
        )
        if room > gate_k * sqrt(d0 * d0 + d1 * d1 + d2 * d2) * inv_dt + gate_c:  # False on NaN
            return ""
        np_mul(v, inv_a, tmp)
        tl = tmp.tolist()  # max/min of 7 floats in Python: cheaper than ndarray.max()
        lam = 0.5 * max(max(tl), -min(tl)) + lag
        np_mul(v, lam, qs)
        np_add(qs, q_des, qs)
        fk(pm, pdata, qs)
        p0, p1, p2 = place(pm, pdata, fid).translation.tolist()
        if lo0 <= p0 <= hi0 and lo1 <= p1 <= hi1 and lo2 <= p2 <= hi2:
            r0, r1, r2 = p0 - rc0, p1 - rc1, p2 - rc2
            if r0 * r0 + r1 * r1 + r2 * r2 <= reach2:
                return ""
            where = "beyond the reach sphere"
        else:
            where = "outside the workspace box"
        return (
            f"the TCP would stop at {[round(p0, 4), round(p1, 4), round(p2, 4)]} {where} "
            f"(less than stop_margin = {mg} m inside; ramp of {lam:.3f} s from the current "
            "speed)"
        )

    return stop_exit


def make_kinematics(kin: PandaKinematics, R_des: np.ndarray, rows: RowViews) -> Callable[[], Any]:
    """``observe()``: J of the measured q (returned), the TCP x and the orientation error."""
    pm, pdata, fid = kin.model, kin.data, kin.frame_id
    cfj, LWA, log3 = pin.computeFrameJacobian, pin.LOCAL_WORLD_ALIGNED, pin.log3
    p_view, R_view = kin.position, kin.rotation
    q, x, oerr = rows.q, rows.x, rows.oerr
    Rerr = np.zeros((3, 3))
    np_dot = np.dot

    def observe() -> Any:
        J = cfj(pm, pdata, q, fid, LWA)
        x[:] = p_view
        np_dot(R_des, R_view.T, Rerr)
        oerr[:] = log3(Rerr)
        return J

    def jacobian() -> Any:
        J = cfj(pm, pdata, q, fid, LWA)
        x[:] = p_view
        return J

    # the core tick computes the orientation error itself (from the rotation view)
    observe.core = (jacobian, R_view)  # type: ignore[attr-defined]
    return observe


def _model_fault(stop: StopControl, is_core: bool, dt: float) -> Callable[..., None]:
    """The model raised in tick ``k`` at ``x``: stop.  A core model raises
    :class:`InvalidInputError` at a finite point only when its velocity is not finite there
    (e.g. it overflows): that is ``nan_command``; anything else is ``model_error``."""

    def fault(exc: BaseException, k: int, x: np.ndarray) -> None:
        stop.state.exception = exc
        reason = "nan_command" if is_core and isinstance(exc, InvalidInputError) else "model_error"
        stop.trigger(
            reason,
            f"{type(exc).__name__} from the model at t = {k * dt:.3f} s, "
            f"x = {np.round(x, 4).tolist()}: {exc}",
            True,
            k,
        )

    return fault


def _bad_velocity(stop: StopControl, max_model_speed: float, dt: float) -> Callable[..., None]:
    """The model velocity ``v`` of tick ``k`` is non-finite or above ``max_model_speed``."""

    def bad(v: np.ndarray, k: int) -> None:
        vals = v.tolist()
        t = k * dt
        if not all(math.isfinite(a) for a in vals):
            stop.trigger("nan_command", f"non-finite DS velocity {vals} at t = {t:.3f} s", True, k)
        else:
            speed = math.hypot(*vals)  # overflow-safe norm
            stop.trigger(
                "command_too_large",
                f"model speed {speed:.4g} m/s > max_model_speed = "
                f"{max_model_speed:g} m/s at t = {t:.3f} s",
                True,
                k,
            )

    return bad


def make_ds_command(
    model: Any, c: ControllerConfig, rows: RowViews, stop: StopControl, dt: float
) -> Callable[[int, float], None]:
    """``command(k, t)``: the DS velocity at x into ``rows.v3``, checked, soft-started, capped."""
    is_ref = isinstance(model, Reference)
    ref_fn = model.fn if is_ref else None
    vel_into = getattr(model, "velocity_into", None)
    vel = getattr(model, "velocity", None)
    model_fault = _model_fault(stop, vel_into is not None and not is_ref, dt)
    bad_velocity = _bad_velocity(stop, c.max_model_speed, dt)
    soft = c.soft_start
    ss_m, ss_k, ss_t0 = (float(v) for v in c.soft_start_params)
    vcap = float(c.max_cartesian_speed)
    vcap2 = vcap * vcap
    vbig2 = float(c.max_model_speed) ** 2
    x, v3 = rows.x, rows.v3
    exp, sqrt, np_mul = math.exp, math.sqrt, np.multiply

    def command(k: int, t: float) -> None:
        try:
            if vel_into is not None:
                vel_into(x, v3)
            elif is_ref:
                ref_fn(t, x, v3)
            else:
                v3[:] = vel(x)
        except Exception as e:
            model_fault(e, k, x)
            v3[:] = 0.0
        a0, a1, a2 = v3.tolist()
        n2 = a0 * a0 + a1 * a1 + a2 * a2  # float overflow gives inf, caught next
        if not n2 <= vbig2:  # NaN, inf or too fast
            bad_velocity(v3, k)
            v3[:] = 0.0
            n2 = 0.0
        s = ss_m / (1.0 + exp(ss_k * (ss_t0 - t))) if soft else 1.0  # Eq. 2.24
        n2 *= s * s
        if n2 > vcap2:
            s *= vcap / sqrt(n2)
        if s != 1.0:
            np_mul(v3, s, v3)

    # what the one-call core step needs (None: the model is not a core model)
    command.core = None  # type: ignore[attr-defined]
    if vel_into is not None and not is_ref and _is_core_model(model):
        command.core = (model, model_fault, bad_velocity, c)  # type: ignore[attr-defined]
    return command


def _is_core_model(model: Any) -> bool:
    import dsmotion

    return isinstance(model, dsmotion.DynamicalSystem)


def _core_tick_enabled() -> bool:
    """``DSMOTION_CORE_TICK`` when it is "0" or "1", else :data:`CORE_TICK`."""
    import os

    env = os.environ.get("DSMOTION_CORE_TICK", "").strip()
    if env in ("0", "1"):
        return env == "1"
    return bool(CORE_TICK)


def make_core_step(
    command: Callable[[int, float], None],
    ik: Any,
    rows: RowViews,
    stop: StopControl,
    rot: np.ndarray | None = None,
) -> Callable[[int, float, Any], None] | None:
    """``step(k, t, J)``: the DS command, the orientation hold and the DLS IK of a tick in one
    core call (:data:`CORE_TICK`), or None where it does not apply (no core model, another IK).
    A model error or a bad DS velocity takes the Python path for that tick, as before.  With
    ``rot`` (the TCP rotation's view) the core also computes the orientation error
    log(R_d rotᵀ) into ``rows.oerr`` first (``ik.R_desired``; Pinocchio's ``log3``, reproduced
    in ``dsmotion_core::ik::log3``), and ``step.orient()`` does that alone."""
    core = getattr(command, "core", None)
    # only the IK whose solver the kernel reproduces (a wrapper or subclass with its own solver,
    # e.g. a fault injector, keeps the Python path)
    own_solver = isinstance(ik, DifferentialIK) and type(ik).solver is DifferentialIK.solver
    if core is None or not own_solver or not _core_tick_enabled():
        return None
    constants = ik.dls_constants
    from dsmotion._core import ControllerKernel

    model, model_fault, bad_velocity, c = core
    k = constants()
    offsets = (
        column_slice("q").start,
        RowViews.index("x"),
        RowViews.index("ox"),
        RowViews.index("vx"),
        column_slice("qd_ik").start,
    )
    kernel = ControllerKernel(
        model, k["lo"], k["hi"], k["kl"], k["k_q"], k["damping2"], k["inv_vmax"], k["vmin2"],
        ik.orientation_gain, float(c.max_model_speed), float(c.max_cartesian_speed), offsets,
        r_desired=None if rot is None else ik.R_desired,
    )  # fmt: skip
    kstep, kp_rest, ik_solve, o_gain = kernel.step, k["kp_rest"], ik.solver(), ik.orientation_gain
    row, x, q, v3, w3, oerr, task, qd_ik = (
        rows.row, rows.x, rows.q, rows.v3, rows.w3, rows.oerr, rows.task, rows.qd_ik
    )  # fmt: skip
    np_mul, exp = np.multiply, math.exp
    soft = bool(c.soft_start)  # the soft start, as `command` computes it (inline: no call a tick)
    ss_m, ss_k, ss_t0 = (float(v) for v in c.soft_start_params)

    def step(k: int, t: float, J: Any) -> None:
        s = ss_m / (1.0 + exp(ss_k * (ss_t0 - t))) if soft else 1.0  # Eq. 2.24
        try:
            ok = kstep(row, J, kp_rest, s, rot)
        except Exception as e:
            model_fault(e, k, x)
            ok = None
        if ok is not True:  # the Python path of `command` from its `v3[:] = 0` on
            if ok is False:
                bad_velocity(v3, k)
            v3[:] = 0.0
            if s != 1.0:
                np_mul(v3, s, v3)
            np_mul(oerr, o_gain, w3)
            ik_solve(J, q, task, qd_ik)

    step.orient = lambda: kernel.orientation(row, rot)  # type: ignore[attr-defined]
    return step


def make_checks(
    c: LoopConfig,
    goal: np.ndarray,
    stop_exit: Callable[..., str],
    rows: RowViews,
    stop: StopControl,
    n: int,
    dt: float,
) -> Callable[[int, float], None]:
    """``check(k, t)``: the command (finite), the workspace (now and where the arm would stop),
    the goal (reached for ``settle_time``) and the duration (tick ``n``)."""
    s, tm = c.safety, c.termination
    wlo0, wlo1, wlo2 = (float(v) for v in s.workspace_lo)
    whi0, whi1, whi2 = (float(v) for v in s.workspace_hi)
    rc0, rc1, rc2 = (float(v) for v in s.reach_center)
    reach2 = float(s.reach) ** 2
    goal0, goal1, goal2 = (float(v) for v in goal)
    tol2 = tm.goal_tolerance**2
    n_settle = max(1, int(round(tm.settle_time / dt)))
    stop_at_goal = bool(tm.stop_at_goal)
    qd_ik, v3, x, q_des, qd_cmd = rows.qd_ik, rows.v3, rows.x, rows.q_des, rows.qd_cmd
    trigger, isfinite = stop.trigger, math.isfinite
    settle = [0]  # ticks within the goal tolerance in a row

    def check(k: int, t: float) -> None:
        if not isfinite(qd_ik.dot(qd_ik)):
            trigger(
                "nan_command",
                f"non-finite command at t = {t:.3f} s (DS velocity {v3.tolist()})",
                True,
                k,
            )
            qd_ik[:] = 0.0
            return
        x0, x1, x2 = x.tolist()
        if not (wlo0 <= x0 <= whi0 and wlo1 <= x1 <= whi1 and wlo2 <= x2 <= whi2):
            trigger(
                "workspace_limit",
                f"TCP {[round(x0, 4), round(x1, 4), round(x2, 4)]} left the workspace box",
                True,
                k,
            )
        else:
            r0, r1, r2 = x0 - rc0, x1 - rc1, x2 - rc2
            if r0 * r0 + r1 * r1 + r2 * r2 > reach2:
                trigger(
                    "workspace_limit",
                    f"TCP {[round(x0, 4), round(x1, 4), round(x2, 4)]} beyond the reach sphere",
                    True,
                    k,
                )
            else:  # where would the ramp to zero end if it began now?
                why = stop_exit(q_des, qd_cmd, x0, x1, x2)
                if why:
                    trigger("workspace_limit", why, True, k)
        g0, g1, g2 = x0 - goal0, x1 - goal1, x2 - goal2
        if g0 * g0 + g1 * g1 + g2 * g2 <= tol2:
            settle[0] += 1
            if stop_at_goal and settle[0] >= n_settle:
                trigger(
                    "goal_reached",
                    f"within {tm.goal_tolerance} m of the goal for {tm.settle_time} s",
                    False,
                    k,
                )
        elif settle[0]:
            settle[0] = 0
        if k >= n:
            trigger("duration", f"{n * dt:.3f} s elapsed", False, k)

    return check


def make_pc_smoothing(
    lp_step: Callable | None, lim_step: Callable | None, rows: RowViews, out: np.ndarray
) -> Callable[[], None]:
    """``smooth()``: the PC-side low-pass filter and rate limiter, ``qd_ik`` → ``qd_lp`` → ``out``
    (``lim_step`` None: no limiter)."""
    qd_ik, qd_lp = rows.qd_ik, rows.qd_lp

    def smooth() -> None:
        if lp_step is not None:
            lp_step(qd_ik, qd_lp)
        else:
            qd_lp[:] = qd_ik
        if lim_step is not None:
            lim_step(qd_lp, out)
        else:
            out[:] = qd_lp

    return smooth


def make_controller(
    observe: Callable[[], Any],
    command: Callable[[int, float], None],
    ik: Any,
    check: Callable[[int, float], None],
    smooth: Callable[[], None] | None,
    rows: RowViews,
    stop: StopControl,
) -> Callable[[int, float], None]:
    """The PC-side step ``control(k, t)``: kinematics always; while not stopping the DS command,
    the IK (orientation hold + damped least squares with the null-space terms), the checks and
    the PC-side smoothing (``smooth``, ``limiter_side="pc"``); while stopping a zero command."""
    ik_solve, o_gain = ik.solver(), ik.orientation_gain
    q, task, w3, oerr, qd_ik = rows.q, rows.task, rows.w3, rows.oerr, rows.qd_ik
    state = stop.state
    np_mul = np.multiply
    jacobian, rot = getattr(observe, "core", (observe, None))
    core_step = make_core_step(command, ik, rows, stop, rot)
    if core_step is not None:
        if rot is None:  # the orientation error from `observe`
            jacobian, orient = observe, lambda: None
        else:
            orient = core_step.orient  # type: ignore[attr-defined]

        def control_core(k: int, t: float) -> None:
            J = jacobian()
            if state.stopping:
                orient()
                qd_ik[:] = 0.0
                task[:] = 0.0
                return
            core_step(k, t, J)
            check(k, t)
            if smooth is not None and not state.stopping:
                smooth()

        return control_core

    def control(k: int, t: float) -> None:
        J = observe()
        if state.stopping:
            qd_ik[:] = 0.0
            task[:] = 0.0
            return
        command(k, t)
        np_mul(oerr, o_gain, w3)
        ik_solve(J, q, task, qd_ik)
        check(k, t)
        if smooth is not None and not state.stopping:
            smooth()

    return control
