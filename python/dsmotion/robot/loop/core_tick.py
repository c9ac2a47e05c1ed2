r"""The robot side of a tick as one core call (``dsmotion._core.RobotSideKernel``).

The Python steps of :mod:`~dsmotion.robot.loop.franka_side` (the joint-limit guard, the
low-pass filter, the rate limiter, the reflex check, the executed command's state) cost about
one NumPy call of ~0.5–1 µs per operation on a 7-vector, ~25 of them a tick; the core does the
same operations on fixed-size arrays in one call (``dsmotion_core::tick``), with the same
floating-point operations in the same order, so the two paths agree bit for bit
(``scripts/loop_equivalence.py --mode kernel``, ``tests/test_core_tick.py``).

The state is shared, not copied: :class:`TickState` is one (12, 7) float64 buffer, and the
loop's :class:`~dsmotion.robot.limits.RateLimiter` and
:class:`~dsmotion.robot.limits.LowPassFilter`, the executed command and the transport's last
received command are views of its rows, so the Python parts that stay (the transport's
counters, the ramp to zero, a stop's message, recovery from a fault) see what the core wrote.

Only the rare branches stay in Python: while stopping (the ramp), and in the tick where the
guard or the reflex trips (the core reports it; the Python check then triggers the stop with
its message and the ramp begins).  ``CORE_SMOOTHING = False`` or ``DSMOTION_CORE_SMOOTHING=0``
(read when a loop is built, the variable wins) selects the Python path; so does
``controller.CORE_TICK = False`` / ``DSMOTION_CORE_TICK=0`` (the whole tick in Python), and a
limiter whose ``stepper`` was replaced (a fault injector).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import numpy as np

from dsmotion import _core

from .recording import RowViews, column_slice

__all__ = [
    "CORE_SMOOTHING",
    "TickState",
    "core_smoothing_enabled",
    "make_core_franka_step",
    "make_core_pc_smoothing",
    "make_core_robot_side",
]

#: Run the robot-side smoothing (and the PC-side one) in the core (on by default).
CORE_SMOOTHING = True

#: The state buffer's rows (``dsmotion_core::tick::SLOT_NAMES``; the kernel checks the shape).
SLOTS = tuple(_core.RobotSideKernel.SLOTS)
_I = {name: i for i, name in enumerate(SLOTS)}


class TickState:
    """The tick's state buffer (12, 7) and its named row views (:data:`SLOTS`).

    Attributes
    ----------
    buf : ndarray (12, 7)
    limiter : ndarray (4, 7)
        Rows ``lim_v``, ``lim_b``, ``lim_lo``, ``lim_hi``: a :class:`RateLimiter`'s ``state``.
    lp_y, exec_v, exec_a, received, sent, reflex_lo, reflex_hi, cand : ndarray (7,)
    """

    def __init__(self) -> None:
        self.buf = np.zeros((len(SLOTS), 7))
        self.limiter = self.buf[_I["lim_v"] : _I["lim_hi"] + 1]
        for name in ("lp_y", "exec_v", "exec_a", "received", "sent"):
            setattr(self, name, self.buf[_I[name]])
        for name in ("reflex_lo", "reflex_hi", "cand"):
            setattr(self, name, self.buf[_I[name]])


def core_smoothing_enabled(limiter: Any) -> bool:
    """The core robot side applies: the core tick on (``controller.CORE_TICK`` /
    ``DSMOTION_CORE_TICK``), ``CORE_SMOOTHING`` / ``DSMOTION_CORE_SMOOTHING`` on, and the
    limiter's own ``stepper`` (not a replacement)."""
    from .controller import _core_tick_enabled

    env = os.environ.get("DSMOTION_CORE_SMOOTHING", "").strip()
    on = env == "1" if env in ("0", "1") else bool(CORE_SMOOTHING)
    return on and _core_tick_enabled() and "stepper" not in vars(limiter)


def make_kernel(c: Any, lim: Any, limiter: Any, lowpass: Any) -> Any:
    """The :class:`dsmotion._core.RobotSideKernel` of a loop: the constants of the guard
    (as ``franka_side._make_joint_guard``), the reflex (``_make_reflex``), filter and limiter."""
    f = c.franka
    margin = c.safety.joint_margin
    options = (f.robot_side, lowpass is not None, f.rate_limit, f.reflex, f.tracks_executed)
    offsets = tuple(column_slice(n).start for n in ("q", "qd_ik", "qd_lp", "qd_cmd"))
    return _core.RobotSideKernel(
        options,
        lowpass.alpha if lowpass is not None else 0.0,
        limiter.a_max,
        limiter.j_max,
        limiter.dt,
        lim.q_min + margin,
        lim.q_max - margin,
        1.0 / (2.0 * lim.acceleration * f.limit_scale),
        lim.acceleration / lim.jerk,
        lim.acceleration * (1 + 1e-6),
        lim.jerk * (1 + 1e-6),
        offsets,
    )


def _make_fr3_bounds(
    ts: TickState, limiter: Any, q: np.ndarray, scale: float, margin: float, reflex: bool
) -> Callable[[], None]:
    """``bounds()``: the FR3's position-dependent velocity limits at ``q`` into the limiter's
    bounds (``franka_side._with_fr3_velocity_law``: × ``scale``, less ``margin``) and, with the
    reflex on, the reflex's (10⁻⁹ relative and ``_FR3_ABS_TOL`` absolute, as
    ``franka_side._make_velocity_check``)."""
    from dsmotion.robot.robot_limits import fr3_velocity_bounds

    from .franka_side import _FR3_ABS_TOL, _with_fr3_velocity_law

    narrow = _with_fr3_velocity_law(lambda k: None, limiter, q, scale, margin)
    lo, hi, s, u = np.zeros(7), np.zeros(7), np.zeros((2, 7)), np.zeros((2, 7))
    np_mul, np_add = np.multiply, np.add
    rlo, rhi = ts.reflex_lo, ts.reflex_hi

    def bounds() -> None:
        narrow(0)
        if reflex:
            fr3_velocity_bounds(q, lo, hi, s, u)
            np_mul(hi, 1 + 1e-9, rhi)
            np_add(rhi, _FR3_ABS_TOL, rhi)
            np_mul(lo, 1 + 1e-9, rlo)
            np_add(rlo, -_FR3_ABS_TOL, rlo)

    return bounds


def make_core_franka_step(
    franka: Any,
    kernel: Any,
    ts: TickState,
    parts: dict[str, Any],
    rows: RowViews,
    stop: Any,
    dt: float,
) -> Callable[[int, int, bool], tuple[int, bool]]:
    """``step(k, j, late) -> (flags, done)``: :attr:`FrankaSide.step` with everything after the
    transport in one core call while the arm is not stopping.

    ``parts``: ``receive`` (the transport without its copy: the core copies a fresh command),
    ``guard`` and ``violates`` (the Python checks, called only to stop the arm with their
    message when the core reports that they trip) and ``bounds`` (the FR3's velocity law, or
    None)."""
    py_step, state = franka.step, stop.state
    receive, guard, violates, bounds = (
        parts[k] for k in ("receive", "guard", "violates", "bounds")
    )
    brake, tick_done, track = franka.ramp.brake, franka.ramp.tick_done, franka.track
    kstep, row, buf, cand = kernel.step, rows.row, ts.buf, ts.cand
    qd_lp, qd_cmd = rows.qd_lp, rows.qd_cmd
    prev_v, prev_a = ts.exec_v, ts.exec_a
    t7, inv_dt, np_sub, np_mul = np.zeros(7), 1.0 / dt, np.subtract, np.multiply

    def track_executed() -> None:
        if track:
            np_sub(qd_cmd, prev_v, t7)
            np_mul(t7, inv_dt, prev_a)
            prev_v[:] = qd_cmd

    def step(k: int, j: int, late: bool) -> tuple[int, bool]:
        if state.stopping:
            return py_step(k, j, late)
        flags = receive(k, j, late)
        if not state.stopping:
            if bounds is not None:
                bounds()
            code = kstep(row, buf, not flags)
            if not code:
                return flags, False
            if code == 2:  # the reflex: stop (its message), brake from what was executed
                if violates(cand, k):
                    brake()
                else:  # pragma: no cover - the core and the check agree bit for bit
                    qd_cmd[:] = cand
                track_executed()
                return flags, False
            guard(k)  # code 1: the guard trips; the Python guard stops with its message
        brake()
        qd_lp[:] = qd_cmd
        track_executed()
        return flags, tick_done(qd_cmd)

    return step


def make_core_robot_side(
    franka: Any,
    c: Any,
    lim: Any,
    limiter: Any,
    lowpass: Any,
    rows: RowViews,
    draws: Any,
    stop: Any,
    ts: TickState,
) -> tuple[Callable[[int, int, bool], tuple[int, bool]], Any]:
    """``(step, kernel)``: the core robot-side step of a loop (:func:`make_core_franka_step`)
    over ``franka`` (built with ``buffers=ts``), its parts made by the factories of
    :mod:`~dsmotion.robot.loop.franka_side`, and the kernel (for the PC-side smoothing)."""
    from . import franka_side as fs

    f = c.franka
    kernel = make_kernel(c, lim, limiter, lowpass)
    vnom = lim.velocity * (1 + 1e-9)  # the constant law's reflex bounds (_make_velocity_check)
    ts.reflex_hi[:] = vnom
    np.negative(vnom, out=ts.reflex_lo)
    bounds = None
    if lim.velocity_law == "fr3":
        margin = 0.0 if f.robot_side else fs._PC_LIMITER_MARGIN
        bounds = _make_fr3_bounds(ts, limiter, rows.q, f.limit_scale, margin, f.reflex)
    parts = {
        "receive": fs._make_transport(
            franka.transport, franka.sent, draws, f.max_consecutive_misses, stop, copy=False
        ),
        "guard": fs._make_joint_guard(lim, c, rows, stop),
        "violates": fs._make_reflex(lim, franka.executed, limiter.dt, stop, rows.q),
        "bounds": bounds,
    }
    step = make_core_franka_step(franka, kernel, ts, parts, rows, stop, limiter.dt)
    return step, kernel


def make_core_pc_smoothing(kernel: Any, ts: TickState, rows: RowViews) -> Callable[[], None]:
    """``smooth()``: ``controller.make_pc_smoothing`` in one core call (``qd_ik`` → filter →
    ``qd_lp`` → limiter → ``ts.sent``, the command the PC sends)."""
    kpc, row, buf = kernel.pc_step, rows.row, ts.buf

    def smooth() -> None:
        kpc(row, buf)

    return smooth
