r"""The robot side of a tick: sensors, command transport, smoothing, the reflex and the ramp.

What the Panda's controller does with the state it measures and the command it receives:

* sensors: the joint state q, q̇ (with injected sensor noise) and MuJoCo's contacts
  (:func:`make_sensor_read`);
* transport: a *dropped* command (lost UDP packet, thesis Sec. 4.4) or a *late* one (the tick
  missed its deadline) is replaced by the previous command received; too many late commands in
  a row stop the arm (Franka's "communication constraints violation");
* the joint-limit guard: the stopping position q + q̇ (|q̇|/(2A) + A/J) from the executed
  velocity must stay inside the joint range minus a margin;
* smoothing: first-order low-pass (100 Hz default) then the jerk-limited
  :class:`~dsmotion.robot.limits.RateLimiter` with the Panda limits (×0.98); with
  ``limiter_side="pc"`` both ran on the PC before the transport, and a lost packet makes the
  robot see a velocity step that no limiter checked;
* the reflex: the robot's own backward-Euler check of the executed command against the nominal
  limits (on where the limiter cannot guarantee them);
* the ramp to zero of a stop (:class:`RampToZero`), inside the acceleration and jerk limits.

Fault draws (:class:`FaultDraws`) come from three independent streams of the seed, refilled a
chunk of ticks at a time between ticks.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dsmotion.robot._extras import mujoco
from dsmotion.robot.limits import PandaLimits, RateLimiter, clip_into

from .config import FaultConfig, FrankaConfig, LoopConfig
from .recording import FLAG_CONTACT, FLAG_DROPPED, FLAG_LATE, RowViews
from .stop import StopControl

__all__ = [
    "ExecutedCommand",
    "FaultDraws",
    "FrankaSide",
    "RampToZero",
    "TransportState",
    "contact_detail",
    "make_sensor_read",
]


class FaultDraws:
    """The injected faults of the next ``chunk`` ticks: drops, delays, sensor noise.

    Three independent streams of ``faults.seed``; :meth:`refill` draws the next chunk (between
    ticks, so that memory does not grow with the duration).  Tick k uses entry ``k % chunk``.
    """

    def __init__(self, faults: FaultConfig, flush_every: int) -> None:
        self.faults = f = faults
        streams = np.random.SeedSequence(f.seed).spawn(3)
        self._rng_drop, self._rng_delay, self._rng_noise = (
            np.random.default_rng(s) for s in streams
        )
        self.chunk = nch = int(flush_every) * max(1, 4096 // int(flush_every))
        self.drop = np.zeros(nch, dtype=bool) if f.drop_rate > 0 else None
        self.delay = np.zeros(nch, dtype=bool) if f.delay_rate > 0 and f.delay > 0 else None
        self.delay_ns = int(round(f.delay * 1e9))
        self.noisy = f.sensor_noise_q > 0 or f.sensor_noise_qd > 0
        self.noise_q = np.zeros((nch, 7))
        self.noise_qd = np.zeros((nch, 7))
        self.refill()

    def refill(self) -> None:
        """Draw the next chunk of faults."""
        f = self.faults
        if self.drop is not None:
            np.less(self._rng_drop.random(self.drop.shape[0]), f.drop_rate, out=self.drop)
        if self.delay is not None:
            np.less(self._rng_delay.random(self.delay.shape[0]), f.delay_rate, out=self.delay)
        if f.sensor_noise_q > 0:
            self.noise_q[:] = self._rng_noise.normal(0.0, f.sensor_noise_q, self.noise_q.shape)
        if f.sensor_noise_qd > 0:
            self.noise_qd[:] = self._rng_noise.normal(0.0, f.sensor_noise_qd, self.noise_qd.shape)

    def refill_if_due(self, rows: int) -> None:
        """:meth:`refill` when ``rows`` ticks have used up the current chunk."""
        if rows % self.chunk == 0:
            self.refill()


def contact_detail(m: Any, d: Any) -> str:
    """The first three MuJoCo contacts of ``d`` as text (bodies and depth)."""
    parts = []
    for i in range(min(int(d.ncon), 3)):
        con = d.contact[i]
        names = []
        for g in (con.geom1, con.geom2):
            b = int(m.geom_bodyid[g])
            names.append(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or f"body {b}")
        parts.append(f"{names[0]} – {names[1]} (depth {max(0.0, -float(con.dist)) * 1e3:.2f} mm)")
    more = f" and {int(d.ncon) - 3} more" if d.ncon > 3 else ""
    return "contact " + ", ".join(parts) + more


def make_sensor_read(
    panda: Any, d: Any, rows: RowViews, draws: FaultDraws, check_contacts: bool, stop: StopControl
) -> Callable[[int, int], int]:
    """``sense(k, j)``: q, q̇ (+ the noise draws j) into the row; a contact stops the arm (or is
    reported during the ramp).  Returns the flag bits (:data:`FLAG_CONTACT`)."""
    m = panda.mj_model
    qpos_v = d.qpos[panda.qpos_adr : panda.qpos_adr + 7]
    qvel_v = d.qvel[panda.qvel_adr : panda.qvel_adr + 7]
    q, qd = rows.q, rows.qd
    noisy, nq, nqd = draws.noisy, draws.noise_q, draws.noise_qd
    state, np_add = stop.state, np.add

    def sense(k: int, j: int) -> int:
        q[:] = qpos_v
        qd[:] = qvel_v
        if noisy:
            np_add(q, nq[j], q)
            np_add(qd, nqd[j], qd)
        if not d.ncon:
            return 0
        if check_contacts and not state.stopping:
            stop.trigger("collision", contact_detail(m, d), True, k)
        elif check_contacts and not state.contact:
            stop.ramp_contact(k, contact_detail(m, d))
        return FLAG_CONTACT

    return sense


@dataclass
class ExecutedCommand:
    """The command the robot executed last and its backward-Euler acceleration (the reflex's
    state, and where a ramp to zero starts from)."""

    velocity: np.ndarray = field(default_factory=lambda: np.zeros(7))
    acceleration: np.ndarray = field(default_factory=lambda: np.zeros(7))


@dataclass
class TransportState:
    """The link to the robot: late commands in a row, and the command last received."""

    misses: int = 0
    received: np.ndarray = field(default_factory=lambda: np.zeros(7))


#: The ramp's scalar s ∈ [0, 1] counts as zero at or below this (:meth:`RampToZero.tick_done`).
RAMP_ZERO = 1e-15


class RampToZero:
    """The ramp to zero of a stop, inside the commanded acceleration and jerk limits.

    It keeps the direction of motion, q̇ = s(t) v₀, with a jerk-limited scalar s: 1 → 0 whose rate
    and curvature bounds (minᵢ Aᵢ/|v₀ᵢ|, minᵢ Jᵢ/|v₀ᵢ|) keep every joint inside its limits; for a
    joint-limit stop (or from rest) each joint brakes as fast as the limits allow.

    Parameters
    ----------
    limiter : RateLimiter
        The robot-side limiter (its state is the executed velocity once braking starts).
    lim_step : callable
        ``limiter.stepper()``.
    cmd_lim : PandaLimits
        The commanded limits.
    executed : ExecutedCommand or None
        Where braking starts from when the executed command differs from the limiter's state.
    out : ndarray (7,)
        The executed command (``qd_cmd``) the ramp writes.
    dt, max_stop_time : float
    """

    def __init__(
        self,
        limiter: RateLimiter,
        lim_step: Callable,
        cmd_lim: PandaLimits,
        executed: ExecutedCommand | None,
        out: np.ndarray,
        dt: float,
        max_stop_time: float,
    ) -> None:
        self.limiter, self.cmd_lim, self.executed, self.dt = limiter, cmd_lim, executed, dt
        self.coordinated = False
        self.scalar: RateLimiter | None = None
        self.ticks_left = int(math.ceil(max_stop_time / dt))
        self.direction = np.zeros(7)
        self.brake = self._make_brake(lim_step, out)

    def begin(self, reason: str) -> None:
        """Start braking from the velocity the robot executes now (its acceleration clipped)."""
        lim = self.limiter
        if self.executed is not None:
            lim.reset(self.executed.velocity, self.executed.acceleration)
        v0 = lim.velocity
        if not np.all(np.isfinite(v0)):  # cannot happen through the checks; be safe anyway
            lim.reset()
        self.direction[:] = v0
        if reason == "joint_limit" or not (np.abs(v0) > 0).any():
            self.coordinated = False
        else:
            av = np.abs(v0)
            nz = av > 0
            sdot = float(np.min(self.cmd_lim.acceleration[nz] / av[nz]))
            sddot = float(np.min(self.cmd_lim.jerk[nz] / av[nz]))
            self.coordinated = True
            self.scalar = RateLimiter([1.0], [sdot], [sddot], self.dt, n=1)
            self.scalar.reset([1.0])

    def _make_brake(self, lim_step: Callable, out: np.ndarray) -> Callable[[], None]:
        t7, zero7, zero1 = np.zeros(7), np.zeros(7), np.zeros(1)
        direction, np_mul = self.direction, np.multiply

        def brake() -> None:
            """One tick of the ramp into ``out``."""
            if self.coordinated:
                sv = self.scalar.step(zero1)[0]
                np_mul(direction, sv, t7)
                lim_step(t7, out)
            else:
                lim_step(zero7, out)

        return brake

    def tick_done(self, out: np.ndarray) -> bool:
        """Count a ramp tick; True once the ramp has reached zero (or ran out of time).

        The scalar s counts as zero below :data:`RAMP_ZERO` (1e-15, of the starting velocity):
        near its target the jerk-limited scalar limiter can settle into a cycle of ±2⁻⁵⁴ that
        never hits 0.0 exactly, which kept a finished stop ramping for ``max_stop_time``.
        """
        self.ticks_left -= 1
        b = self.limiter.velocity_change
        sc = self.scalar
        return (
            out.dot(out) < 1e-18
            and b.dot(b) < 1e-24
            and (sc is None or not self.coordinated or abs(sc.velocity[0]) <= RAMP_ZERO)
        ) or self.ticks_left <= 0


def _make_reflex(
    lim: PandaLimits,
    executed: ExecutedCommand,
    dt: float,
    stop: StopControl,
    q: np.ndarray | None = None,
) -> Callable[[np.ndarray, int], bool]:
    """``violates(v, k)``: the robot's backward-Euler check of the command v against the nominal
    limits; on a violation the arm is stopped (``limit_violation``) and True returned.

    With ``lim.velocity_law == "fr3"`` the velocity check uses the FR3's position-dependent
    joint velocity limits at the measured ``q`` (the same row the rate limiter narrows its bounds
    at, :func:`dsmotion.robot.robot_limits.fr3_velocity_bounds`: the tighter of libfranka's and
    Franka's documented law), as a real FR3 does, not its constant maxima."""
    prev_v, prev_a = executed.velocity, executed.acceleration
    alim_nom = lim.acceleration * (1 + 1e-6)
    jlim_nom = lim.jerk * (1 + 1e-6)
    t7, u7 = np.zeros(7), np.zeros(7)
    inv_dt = 1.0 / dt
    np_sub, np_mul, np_abs = np.subtract, np.multiply, np.absolute
    velocity_bad = _make_velocity_check(lim, q)

    def violates(v: np.ndarray, k: int) -> bool:
        np_sub(v, prev_v, t7)
        np_mul(t7, inv_dt, t7)  # acceleration
        np_sub(t7, prev_a, u7)
        np_mul(u7, inv_dt, u7)  # jerk
        np_abs(u7, u7)
        np_abs(t7, t7)
        if (u7 > jlim_nom).any() or (t7 > alim_nom).any():
            jj = int(np.argmax(np.maximum(u7 / lim.jerk, t7 / lim.acceleration)))
            stop.trigger(
                "limit_violation",
                f"reflex: joint {jj + 1} jerk {u7[jj]:.4g} rad/s³ (limit {lim.jerk[jj]:.4g}), "
                f"acceleration {t7[jj]:.4g} rad/s² (limit {lim.acceleration[jj]:.4g})",
                True,
                k,
            )
            return True
        vel = velocity_bad(v)
        if vel is not None:
            stop.trigger("limit_violation", vel, True, k)
            return True
        return False

    return violates


#: Absolute tolerance [rad/s] of the FR3's position-dependent velocity check (rounding of the
#: limiter's bound following; far below libfranka's own margin kLimitEps = 10⁻³ rad/s).
_FR3_ABS_TOL = 1e-6
#: libfranka's kLimitEps [rad/s]: the PC-side limiter's margin to the FR3's velocity law.
_PC_LIMITER_MARGIN = 1e-3


def _make_velocity_check(
    lim: PandaLimits, q: np.ndarray | None
) -> Callable[[np.ndarray], str | None]:
    """``bad(v)``: None if the joint velocity command v is inside the velocity limits, else the
    reflex's detail.  Constant limits ±``lim.velocity`` (relative tolerance 10⁻⁹), or for the FR3
    (``velocity_law="fr3"``) its position-dependent bounds at ``q`` (10⁻⁹ relative plus
    :data:`_FR3_ABS_TOL` absolute: the bound reaches 0 at a position limit, and the robot-side
    limiter follows a bound shrinking that fast only to rounding, ~2·10⁻⁹ rad/s); nothing is
    allocated per tick."""
    vlim_nom = lim.velocity * (1 + 1e-9)
    if lim.velocity_law != "fr3" or q is None:
        np_abs, t7 = np.absolute, np.zeros(7)

        def bad_constant(v: np.ndarray) -> str | None:
            np_abs(v, t7)
            if not (t7 > vlim_nom).any():
                return None
            jj = int(np.argmax(t7 / lim.velocity))
            return (
                f"reflex: joint {jj + 1} velocity {v[jj]:.4g} rad/s (limit {lim.velocity[jj]:.4g})"
            )

        return bad_constant
    from dsmotion.robot.robot_limits import fr3_velocity_bounds

    lo, hi, s, u = np.zeros(7), np.zeros(7), np.zeros((2, 7)), np.zeros((2, 7))
    lo_tol, hi_tol = np.zeros(7), np.zeros(7)

    def bad_fr3(v: np.ndarray) -> str | None:
        fr3_velocity_bounds(q, lo, hi, s, u)
        np.multiply(hi, 1 + 1e-9, out=hi_tol)
        np.add(hi_tol, _FR3_ABS_TOL, out=hi_tol)
        np.multiply(lo, 1 + 1e-9, out=lo_tol)
        np.subtract(lo_tol, _FR3_ABS_TOL, out=lo_tol)
        if not ((v > hi_tol).any() or (v < lo_tol).any()):
            return None
        over = np.maximum(v - hi, lo - v)
        jj = int(np.argmax(over))
        return (
            f"reflex: joint {jj + 1} velocity {v[jj]:.4g} rad/s outside the FR3's "
            f"position-dependent limits [{lo[jj]:.4g}, {hi[jj]:.4g}] at q = {q[jj]:.4f} rad "
            f"(constant maximum {lim.velocity[jj]:.4g})"
        )

    return bad_fr3


def _make_joint_guard(
    lim: PandaLimits, c: LoopConfig, rows: RowViews, stop: StopControl
) -> Callable[[int], None]:
    """``guard(k)``: where would the arm stop from the executed velocity v?
    s = q + v (|v|/(2A) + A/J) (the braking distance, the jerk phase included) must stay inside
    the joint range minus ``joint_margin``, else ``joint_limit``."""
    margin = c.safety.joint_margin
    qlo, qhi = lim.q_min + margin, lim.q_max - margin
    inv2a = 1.0 / (2.0 * lim.acceleration * c.franka.limit_scale)
    a_over_j = lim.acceleration / lim.jerk
    q, qd_cmd = rows.q, rows.qd_cmd
    t7, u7 = np.zeros(7), np.zeros(7)
    np_sub, np_mul, np_add, np_abs = np.subtract, np.multiply, np.add, np.absolute

    def guard(k: int) -> None:
        np_abs(qd_cmd, t7)
        np_mul(t7, inv2a, t7)
        np_add(t7, a_over_j, t7)
        np_mul(t7, qd_cmd, t7)
        np_add(t7, q, t7)
        clip_into(t7, qlo, qhi, u7)
        np_sub(t7, u7, u7)
        if u7.dot(u7) > 0.0:
            jj = int(np.argmax(np.maximum(t7 - qhi, qlo - t7)))
            stop.trigger(
                "joint_limit",
                f"joint {jj + 1} would stop at {t7[jj]:.4f} rad, range "
                f"[{lim.q_min[jj]:.4f}, {lim.q_max[jj]:.4f}] minus {margin} rad",
                True,
                k,
            )

    return guard


def _with_fr3_velocity_law(
    guard: Callable[[int], None],
    limiter: RateLimiter,
    q: np.ndarray,
    scale: float,
    margin: float = 0.0,
) -> Callable[[int], None]:
    """``guard`` preceded by narrowing the rate limiter's velocity bounds to the FR3's
    position-dependent joint velocity limits at the measured ``q`` (× ``scale``, the commanded
    fraction, less ``margin`` [rad/s]), as the FR3 requires (:mod:`dsmotion.robot.robot_limits`).

    A PC-side limiter (``limiter_side="pc"``) smooths with the bounds of the previous tick's q;
    it keeps libfranka's margin ``kLimitEps`` = 10⁻³ rad/s so that the robot's reflex check
    (:func:`_make_velocity_check`) at the current q does not trip on that lag."""
    from dsmotion.robot.robot_limits import fr3_velocity_bounds

    lo, hi, t, u = np.zeros(7), np.zeros(7), np.zeros((2, 7)), np.zeros((2, 7))
    np_mul, np_add, bound = np.multiply, np.add, limiter.bound_velocity

    def guard_fr3(k: int) -> None:
        fr3_velocity_bounds(q, lo, hi, t, u)
        np_mul(lo, scale, lo)
        np_mul(hi, scale, hi)
        if margin:
            np_add(lo, margin, lo)
            np_add(hi, -margin, hi)
        bound(lo, hi)
        guard(k)

    return guard_fr3


def _make_transport(
    transport: TransportState,
    sent: np.ndarray,
    draws: FaultDraws,
    max_miss: int,
    stop: StopControl,
    copy: bool = True,
) -> Callable[[int, int, bool], int]:
    """``receive(k, j, late)``: the command ``sent`` reaches the robot unless it is late or
    dropped (draw j); returns the flag bits (:data:`FLAG_LATE`, :data:`FLAG_DROPPED`).  With
    ``copy=False`` the caller copies a command that arrived (flags 0; the core tick)."""
    drop, rx, state = draws.drop, transport.received, stop.state

    def receive(k: int, j: int, late: bool) -> int:
        if late:
            transport.misses += 1
            if transport.misses >= max_miss:
                stop.trigger(
                    "communication_constraints_violation",
                    f"{transport.misses} late commands in a row",
                    True,
                    k,
                )
            return FLAG_LATE
        if transport.misses:
            transport.misses = 0
        if drop is not None and drop[j] and not state.stopping:
            return FLAG_DROPPED
        if copy:
            rx[:] = sent
        return 0

    return receive


class FrankaSide:
    """The robot side of the loop: transport, joint-limit guard, smoothing, reflex, ramp.

    Parameters
    ----------
    c : LoopConfig
    limiter : RateLimiter
        The rate limiter with the commanded limits; on the robot (``limiter_side="robot"``) it
        smooths every command, on the PC it only ramps to zero here.
    lim_step : callable
        ``limiter.stepper()`` (shared with the PC-side smoothing).
    lp_step : callable or None
        The robot-side low-pass filter's stepper.
    lim : PandaLimits
        The nominal limits (reflex, joint range).
    rows : RowViews
    draws : FaultDraws
    stop : StopControl
    executed : ExecutedCommand
        The executed command (updated every tick when ``FrankaConfig.tracks_executed``).
    ramp : RampToZero
    dt : float
    buffers : TickState, optional
        Where the last received and the PC-sent commands live (rows shared with the core).

    Attributes
    ----------
    executed : ExecutedCommand
    transport : TransportState
    ramp : RampToZero
    sent : ndarray (7,)
        The command the PC sends: ``qd_ik`` (robot side), or the PC-smoothed command (PC side).
    step : callable
        ``step(k, j, late) -> (flags, done)``: one tick; ``done`` once the ramp is over.
    """

    def __init__(
        self,
        c: LoopConfig,
        limiter: RateLimiter,
        lim_step: Callable,
        lp_step: Callable | None,
        lim: PandaLimits,
        rows: RowViews,
        draws: FaultDraws,
        stop: StopControl,
        executed: ExecutedCommand,
        ramp: RampToZero,
        dt: float,
        buffers: Any = None,
    ) -> None:
        f: FrankaConfig = c.franka
        self.robot_side, self.rate_limit, self.reflex = f.robot_side, f.rate_limit, f.reflex
        self.track = f.tracks_executed
        self.limiter = limiter
        self.executed = executed
        rx, sent = (buffers.received, buffers.sent) if buffers else (np.zeros(7), np.zeros(7))
        rx[:] = rows.qd_cmd
        self.transport = TransportState(received=rx)
        self.sent = rows.qd_ik if self.robot_side else sent
        self.ramp = ramp
        receive = _make_transport(self.transport, self.sent, draws, f.max_consecutive_misses, stop)
        guard = _make_joint_guard(lim, c, rows, stop)
        if lim.velocity_law == "fr3":
            margin = 0.0 if f.robot_side else _PC_LIMITER_MARGIN
            guard = _with_fr3_velocity_law(guard, limiter, rows.q, f.limit_scale, margin)
        smooth = self._make_smoothing(
            lim_step, lp_step, _make_reflex(lim, self.executed, dt, stop, rows.q), rows
        )
        self.step = self._make_step(receive, guard, smooth, rows, stop, dt)

    def restore(self, v: np.ndarray, a: np.ndarray) -> None:
        """Put the limiter and the executed state back to velocity v, acceleration a."""
        self.limiter.reset(v, a)
        self.executed.velocity[:] = self.limiter.velocity
        self.executed.acceleration[:] = self.limiter.acceleration

    def _make_smoothing(
        self,
        lim_step: Callable,
        lp_step: Callable | None,
        violates: Callable[[np.ndarray, int], bool],
        rows: RowViews,
    ) -> Callable[[int], None]:
        """``smooth(k)``: the received command → ``qd_lp`` → ``qd_cmd``, through the robot-side
        filter and limiter, and the reflex check (a violation brakes instead)."""
        robot_side, rate_limit, reflex = self.robot_side, self.rate_limit, self.reflex
        rx, brake = self.transport.received, self.ramp.brake
        qd_lp, qd_cmd = rows.qd_lp, rows.qd_cmd
        cand = np.zeros(7)  # the command the robot is about to execute

        def smooth(k: int) -> None:
            if robot_side:
                if lp_step is not None:
                    lp_step(rx, qd_lp)
                else:
                    qd_lp[:] = rx
                if rate_limit and not reflex:
                    lim_step(qd_lp, qd_cmd)
                    return
                if rate_limit:
                    lim_step(qd_lp, cand)
                else:
                    cand[:] = qd_lp
            else:
                cand[:] = rx
            if reflex and violates(cand, k):
                brake()
            else:
                qd_cmd[:] = cand

        return smooth

    def _make_step(
        self,
        receive: Callable,
        guard: Callable,
        smooth: Callable,
        rows: RowViews,
        stop: StopControl,
        dt: float,
    ) -> Callable[[int, int, bool], tuple[int, bool]]:
        state, track, brake, tick_done = (
            stop.state,
            self.track,
            self.ramp.brake,
            self.ramp.tick_done,
        )
        prev_v, prev_a = self.executed.velocity, self.executed.acceleration
        qd_lp, qd_cmd = rows.qd_lp, rows.qd_cmd
        t7, inv_dt, np_sub, np_mul = np.zeros(7), 1.0 / dt, np.subtract, np.multiply

        def step(k: int, j: int, late: bool) -> tuple[int, bool]:
            flags = receive(k, j, late)
            if not state.stopping:
                guard(k)
            ramping = state.stopping
            if ramping:
                brake()
                qd_lp[:] = qd_cmd
            else:
                smooth(k)
            if track:
                np_sub(qd_cmd, prev_v, t7)
                np_mul(t7, inv_dt, prev_a)
                prev_v[:] = qd_cmd
            return flags, ramping and tick_done(qd_cmd)

        return step
