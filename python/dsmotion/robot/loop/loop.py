r"""The 1 kHz control loop: a dynamical system drives the simulated Panda.

One tick (Δt = 1 ms) runs its steps in data-flow order, each a closure over preallocated
arrays made once per run (no attribute lookups, no allocation beyond the few small arrays
Pinocchio returns), writing into the views of the tick's row (:class:`RowViews`):

======  ==========================================  ============================================
step    module                                      what
======  ==========================================  ============================================
1       :mod:`~dsmotion.robot.loop.franka_side`     sensors: q, q̇ (+ noise), contacts
2–5     :mod:`~dsmotion.robot.loop.controller`      kinematics, the DS (soft start, caps), IK,
                                                    checks; PC-side smoothing (``"pc"``)
—       this module                                 injected delay; the clock: lateness, late
6–8     :mod:`~dsmotion.robot.loop.franka_side`     transport (drops, late commands), joint-limit
                                                    guard, smoothing + reflex, or the ramp
9       :mod:`~dsmotion.robot.loop.servo`           servo (+ inertia feed-forward), ``mj_step``
10      :mod:`~dsmotion.robot.loop.recording`       the row into the run's record
======  ==========================================  ============================================

Safety: a model that raises, a NaN or too large a command, any other exception in a tick, a
workspace or joint-limit violation (predicted: where the arm would stop), a reflex (limit
violation), 20 late commands in a row or a contact stop the arm smoothly
(:mod:`~dsmotion.robot.loop.stop`): the commanded joint velocity is ramped to zero inside the
acceleration and jerk limits, the recording and events are completed and flushed, and the
reason is reported (``RunResult.stop_reason``, :data:`SAFETY_REASONS`; with
``raise_on_stop=True`` a :class:`~dsmotion.errors.SafetyStop` carrying the result, and chaining
the model's exception, is raised after the ramp).  Contacts are checked during the ramp too.

Clocks: ``realtime=False`` runs as fast as possible in simulated time; ``realtime=True`` keeps a
1 kHz wall-clock schedule (deadline k = start + k·Δt, ``time.sleep`` until ``spin`` before it,
then a busy wait on ``time.perf_counter_ns``; the garbage collector is disabled during the run).
By default (``spin`` = one period) the loop never sleeps; SCHED_FIFO (``rt_priority``) is
opt-in, and under it the loop still sleeps ``rt_min_sleep`` per period (measurements:
``docs/robot.md`` §4 and §7b).  Every tick's lateness (start − deadline), controller time,
smoothing time and physics time are measured; a tick whose command is ready later than
``budget`` after its deadline is a deadline miss.
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from dsmotion.errors import InvalidInputError, InvalidParameterError, SafetyStop
from dsmotion.robot._extras import mujoco
from dsmotion.robot.kinematics import DifferentialIK, PandaKinematics
from dsmotion.robot.limits import (
    LowPassFilter,
    PandaLimits,
    RateLimiter,
)
from dsmotion.robot.workspace import check_goal

from .config import FaultConfig, LoopConfig
from .controller import (
    make_checks,
    make_controller,
    make_ds_command,
    make_kinematics,
    make_pc_smoothing,
    make_stop_predictor,
    prepare_model,
)
from .core_tick import (
    TickState,
    core_smoothing_enabled,
    make_core_pc_smoothing,
    make_core_robot_side,
)
from .franka_side import (
    ExecutedCommand,
    FaultDraws,
    FrankaSide,
    RampToZero,
    make_sensor_read,
)
from .recording import (
    COLUMNS,
    FLAG_DELAYED,
    FLAG_STOPPING,
    Recorder,
    Recording,
    RowViews,
    RunRecord,
    column_slice,
    run_statistics,
)
from .scheduling import enter_realtime, leave_realtime, spin_ns
from .servo import InertiaFeedforward, make_servo
from .stop import SAFETY_REASONS, RunResult, StopControl, StopState

__all__ = ["MAX_DURATION", "SAFETY_REASONS", "ControlLoop", "RunResult"]

#: Longest ``duration`` of one run [s] (one day of simulated or real time).
MAX_DURATION = 86400.0


@dataclass
class _Steps:
    """The steps of one run's tick, and the state the recovery from a fault needs."""

    rows: RowViews
    sense: Callable[[int, int], int]
    control: Callable[[int, float], None]
    franka: FrankaSide
    servo: Callable[[], None]
    ff: InertiaFeedforward | None
    put: Callable[[int], None]


class ControlLoop:
    """A dynamical system driving the simulated Panda at 1 kHz (module docstring).

    Parameters
    ----------
    panda : PandaModel
        From :func:`dsmotion.robot.panda.build_panda`.
    model : DynamicalSystem or VectorField
        A 3-D model of the TCP position in metres (base frame): a core model
        (``velocity_into`` is used) or anything with ``velocity(x)`` (e.g. a
        :mod:`dsmotion.reference` twin, for comparison).
    config : LoopConfig, optional
    faults : FaultConfig, optional
    goal : array_like (3,), optional
        Default: ``model.goal``.
    reference : callable, optional
        Instead of ``model``: ``reference(t, x, out)`` writes a Cartesian velocity (3,) for time
        t and position x (a teacher path; see :mod:`dsmotion.robot.demos`).  ``goal`` is then required.

    Attributes
    ----------
    kin : PandaKinematics
    ik : DifferentialIK
        Its ``solver()`` is taken at :meth:`start`.
    limiter : RateLimiter
        With the commanded limits (``limit_scale`` × the Panda's); its ``stepper()`` is taken at
        :meth:`start`.
    lowpass : LowPassFilter or None

    Examples
    --------
    >>> panda = build_panda()                                          # doctest: +SKIP
    >>> ds = dsmotion.LinearDS(-2 * np.eye(3), [0.45, 0.1, 0.35])       # doctest: +SKIP
    >>> res = ControlLoop(panda, ds).run(duration=5.0)                  # doctest: +SKIP
    >>> res.stop_reason, res.final_distance                             # doctest: +SKIP
    """

    def __init__(
        self,
        panda: Any,
        model: Any = None,
        config: LoopConfig | None = None,
        faults: FaultConfig | None = None,
        goal: Any = None,
        reference: Callable | None = None,
    ) -> None:
        self.panda = panda
        self.config = config if config is not None else LoopConfig()
        self.faults = faults if faults is not None else FaultConfig()
        if not isinstance(self.config, LoopConfig):
            raise InvalidParameterError(
                f"invalid parameter `config`: expected a LoopConfig, got {type(config).__name__}"
            )
        if not isinstance(self.faults, FaultConfig):
            raise InvalidParameterError(
                f"invalid parameter `faults`: expected a FaultConfig, got {type(faults).__name__}"
            )
        c = self.config
        self.model, self.goal = prepare_model(model, reference, goal, c.controller)
        sc = c.safety
        if sc.goal_check:
            check_goal(self.goal, sc.workspace_lo, sc.workspace_hi, sc.reach_center, sc.reach)
        self.kin = PandaKinematics(panda)
        lim: PandaLimits = panda.limits
        self.limits = lim
        cmd_lim = lim.scaled(c.franka.limit_scale)
        self.ik = DifferentialIK(
            cmd_lim,
            damping=c.ik.damping,
            orientation_gain=c.ik.orientation_gain,
            posture_gain=c.ik.posture_gain,
            limit_margin=c.ik.limit_margin,
            limit_gain=c.ik.limit_gain,
        )
        self.dt = panda.dt
        self._ts = ts = TickState()  # the state the core's robot-side step shares (core_tick)
        self.limiter = RateLimiter.from_limits(cmd_lim, self.dt, state=ts.limiter)
        cutoff = c.franka.lowpass_cutoff
        lp = LowPassFilter(cutoff, self.dt, state=ts.lp_y) if cutoff is not None else None
        self.lowpass = lp
        self.data, _ = panda.new_data()
        self._started = False

    # ---------------------------------------------------------------- public API
    def run(
        self, duration: float, realtime: bool = False, q0: Any = None, qd0: Any = None
    ) -> RunResult:
        """Run for at most ``duration`` seconds of simulated time (plus the final ramp to zero).

        Parameters
        ----------
        duration : float
            [s] (> 0).
        realtime : bool
            Wall-clock 1 kHz schedule (True) or as fast as possible (False).
        q0, qd0 : array_like (7,), optional
            Initial state (default: the Panda's home configuration, at rest).

        Returns
        -------
        RunResult
            Also after a fault in a tick: an exception raised by the model (``"model_error"``, or
            ``"nan_command"`` when a core model reports a non-finite velocity) or anywhere else in
            the tick (``"tick_error"``) is caught, the arm is ramped to zero like for any safety
            stop, and the result carries the reason, the exception text in ``stop_detail`` and the
            exception itself in ``exception``.  The recording and the events file are complete
            and flushed (every row up to the fault, the ramp, and the ``start``, ``stop`` and
            ``end`` events).

        Raises
        ------
        SafetyStop
            With ``config.raise_on_stop`` after any safety stop (``err.result`` holds the
            RunResult; the model's exception, if any, is chained as ``__cause__``); and always
            when the ramp to zero itself could not run (a second exception while stopping: an
            ``abort`` event is recorded, the files are closed, the exception is chained).
        InvalidParameterError
            ``duration`` not a number in (0, :data:`MAX_DURATION`].
        """
        self.start(duration, q0, qd0, realtime=realtime)
        gc_was = gc.isenabled()
        event = self._record.event
        sched = enter_realtime(self.config.clock, event) if realtime else None
        spin = spin_ns(self.config.clock, self._period_ns, sched, event)
        if realtime:
            gc.collect()  # a full collection can take 0.1 s: only where pauses matter
        gc.disable()
        interrupted = False
        try:
            self._clock(realtime, spin)
        except KeyboardInterrupt:
            interrupted = True
            self._record.event("interrupted", "KeyboardInterrupt")
            raise
        finally:
            if gc_was:
                gc.enable()
            if sched is not None:
                leave_realtime(sched)
            if interrupted:
                self._close_files()
        return self.finish()

    def start(
        self, duration: float, q0: Any = None, qd0: Any = None, realtime: bool = False
    ) -> None:
        """Prepare a run (state, buffers, fault draws, recorder); then call :meth:`step` per tick
        and :meth:`finish` (or use :meth:`run`)."""
        if not (
            isinstance(duration, (int, float))
            and not isinstance(duration, bool)
            and math.isfinite(duration)
            and 0 < duration <= MAX_DURATION
        ):
            raise InvalidParameterError(
                f"invalid parameter `duration`: {duration!r} (need a "
                f"number of seconds in (0, {MAX_DURATION:g}], "
                "MAX_DURATION)"
            )
        c, panda, lim = self.config, self.panda, self.limits
        q0 = panda.q_home.copy() if q0 is None else panda.check_q(q0, "q0")
        qd0 = np.zeros(7) if qd0 is None else panda.check_q(qd0, "qd0")
        if np.any(q0 < lim.q_min) or np.any(q0 > lim.q_max):
            raise InvalidInputError(f"q0 is outside the joint range: {q0.tolist()}")
        self._realtime = bool(realtime)
        mujoco.mj_resetData(panda.mj_model, self.data)
        panda.set_state(self.data, q0, qd0)
        p0, R0 = self.kin.fk(q0)
        self.ik.set_orientation(R0)
        self.ik.set_posture(q0)
        self.limiter.reset(qd0)
        if self.lowpass is not None:
            self.lowpass.reset(qd0)
        self._n = int(round(duration / self.dt))
        self._n_max = self._n + int(math.ceil(c.termination.max_stop_time / self.dt))
        self._period_ns = int(round(self.dt * 1e9))
        self._draws = FaultDraws(self.faults, c.recording.flush_every)
        self._meta = {
            "panda": panda.info(),
            "config": c.to_dict(),
            "faults": asdict(self.faults),
            "goal": self.goal.tolist(),
            "q0": q0.tolist(),
            "R_desired": R0.tolist(),
            "model_kind": getattr(self.model, "kind", type(self.model).__name__),
            "realtime": bool(realtime),
            "budget": c.clock.budget,
            "limits": lim.to_dict(),
        }
        rc = c.recording
        recorder = (
            Recorder(rc.record, COLUMNS, self.dt, self._meta) if rc.record is not None else None
        )
        self._record = RunRecord(self.dt, rc.flush_every, rc.keep_in_memory, recorder)
        self._wall0 = time.perf_counter()
        self._t_start = time.perf_counter_ns()
        self._q0, self._qd0 = q0.copy(), qd0.copy()
        self._steps = self._build_steps(q0)
        self._tick = self._make_tick(self._steps)
        self._started = True
        self._record.event(
            "start", f"q0 = {np.round(q0, 4).tolist()}, x0 = {np.round(p0, 4).tolist()}"
        )

    def step(self) -> bool:
        """One tick in simulated time; False once the run is over."""
        if not self._started:
            raise InvalidParameterError("invalid call: start() the loop before step()")
        rec = self._record
        if rec.rows >= self._n_max or self._stop.state.abort is not None:
            return False
        try:
            more = self._tick(rec.rows, 0)
        except Exception as e:
            more = self._recover(rec.rows, 0, e)
        if rec.pending:
            self._service_safely()
        return bool(more) and rec.rows < self._n_max

    def finish(self) -> RunResult:
        """Close the run and return its result (raises SafetyStop with ``raise_on_stop``).

        Called before the run is over (after some :meth:`step` calls) it ends the simulation
        where it is, with ``stop_reason = "finished_early"``."""
        if not self._started:
            raise InvalidParameterError("invalid call: finish() without start()")
        c, rec, st = self.config, self._record, self._stop.state
        if rec.pending:
            self._service_safely()
        self._stop.end(rec.rows, self._n)
        rec.write_tail()
        data = rec.data()
        qa = self.panda.qpos_adr
        x = self.kin.fk(self.data.qpos[qa : qa + 7].copy())[0]
        dist = float(np.linalg.norm(x - self.goal))
        wall = time.perf_counter() - self._wall0
        rec.event("end", f"reason = {st.reason}, distance to goal = {dist:.6g} m")
        rec.close()
        header = {"columns": list(COLUMNS), "dt": self.dt, "metadata": self._meta}
        keep = c.recording.keep_in_memory
        recording = Recording(data=data, header=header, events=list(rec.events)) if keep else None
        timing, lims = run_statistics(data, self.dt, self.limits, c.clock.budget)
        res = RunResult(
            stop_reason=st.reason,
            safety_stop=st.safety,
            stop_detail=st.detail,
            reached_goal=dist <= c.termination.goal_tolerance,
            final_distance=dist,
            n_ticks=rec.rows,
            sim_time=rec.rows * self.dt,
            wall_time=wall,
            realtime=self._realtime,
            timing=timing,
            limits=lims,
            events=list(rec.events),
            recording=recording,
            record_path=None if c.record is None else str(c.record),
            exception=st.exception,
        )
        self._started = False
        if st.abort is not None or (st.safety and c.termination.raise_on_stop):
            what = "the ramp to zero failed" if st.abort is not None else "the arm was stopped"
            err = SafetyStop(f"{what}: {st.reason} ({st.detail})")
            err.result = res  # type: ignore[attr-defined]
            raise err from (st.abort if st.abort is not None else st.exception)
        return res

    # ---------------------------------------------------------------- the clock
    def _clock(self, realtime: bool, spin: int) -> None:
        """Call the tick until the run is over: on the wall clock (sleep, then busy wait until
        each deadline) or as fast as possible; between ticks, hand over full chunks."""
        tick, n_max, period, pc = self._tick, self._n_max, self._period_ns, time.perf_counter_ns
        t_start = pc() + 200_000  # first deadline 0.2 ms from now
        self._t_start = t_start
        k = 0
        while k < n_max:
            if realtime:
                dl = t_start + k * period
                now = pc()
                if dl - now > spin:
                    time.sleep((dl - now - spin) * 1e-9)
                while pc() < dl:
                    pass
            else:
                dl = 0
            try:
                more = tick(k, dl)
            except Exception as e:
                more = self._recover(k, dl, e)
            if not more:
                break
            k += 1
            if self._record.pending:
                self._service_safely()

    # ---------------------------------------------------------------- the tick
    def _build_steps(self, q0: np.ndarray) -> _Steps:
        """The steps of a run, wired along the data flow (and the stop control they share)."""
        c, panda, d, dt = self.config, self.panda, self.data, self.dt
        rows = RowViews()
        rows.q_des[:] = q0
        rows.qd_cmd[:] = self.limiter.velocity
        rows.qd_lp[:] = rows.qd_cmd
        cmd_lim = self.limits.scaled(c.franka.limit_scale)
        lim_step = self.limiter.stepper()
        lp_step = self.lowpass.stepper() if self.lowpass is not None else None
        ts = self._ts
        ts.exec_v[:] = rows.qd_cmd
        ts.exec_a[:] = 0.0
        executed = ExecutedCommand(ts.exec_v, ts.exec_a)
        ramp = RampToZero(
            self.limiter,
            lim_step,
            cmd_lim,
            executed if c.franka.tracks_executed else None,
            rows.qd_cmd,
            dt,
            c.termination.max_stop_time,
        )
        self._stop = stop = StopControl(StopState(), ramp.begin, self._record.event, dt)
        franka = FrankaSide(
            c, self.limiter, lim_step, lp_step, self.limits, rows, self._draws, stop, executed,
            ramp, dt, buffers=ts,
        )  # fmt: skip
        core = core_smoothing_enabled(self.limiter)
        if core:
            franka.step, kernel = make_core_robot_side(
                franka, c, self.limits, self.limiter, self.lowpass, rows, self._draws, stop, ts
            )
        observe = make_kinematics(self.kin, self.ik.R_desired, rows)
        command = make_ds_command(self.model, c.controller, rows, stop, dt)
        check = make_checks(
            c,
            self.goal,
            make_stop_predictor(self.kin, cmd_lim, dt, c.safety),
            rows,
            stop,
            self._n,
            dt,
        )
        smooth = None
        if not c.franka.robot_side and core:
            smooth = make_core_pc_smoothing(kernel, ts, rows)
        elif not c.franka.robot_side:
            smooth = make_pc_smoothing(
                lp_step, lim_step if c.franka.rate_limit else None, rows, franka.sent
            )
        control = make_controller(observe, command, self.ik, check, smooth, rows, stop)
        ff = None
        if c.franka.inertia_feedforward:
            ff = InertiaFeedforward(panda.mj_model, d, panda.qvel_adr, dt, self.limiter.velocity)
        return _Steps(
            rows=rows,
            sense=make_sensor_read(
                panda, d, rows, self._draws, bool(c.safety.collision_stop), stop
            ),
            control=control,
            franka=franka,
            servo=make_servo(panda, d, rows, ff, dt),
            ff=ff,
            put=self._record.writer(rows.row),
        )

    def _make_tick(self, s: _Steps) -> Callable[[int, int], bool]:
        """The tick ``tick(k, deadline) -> more``: the steps in data-flow order, timed."""
        sense, control, franka, servo, put = s.sense, s.control, s.franka.step, s.servo, s.put
        row, state, dt, realtime = s.rows.row, self._stop.state, self.dt, self._realtime
        i_t, i_lat, i_ctl, i_smo, i_phy, i_flags = (
            RowViews.index(k)
            for k in ("t", "lateness_us", "controller_us", "smoothing_us", "physics_us", "flags")
        )
        draws = self._draws
        delay, delay_ns, nchunk = draws.delay, draws.delay_ns, draws.chunk
        budget_ns = int(round(self.config.clock.budget * 1e9))
        delay_is_late = delay_ns > budget_ns  # simulated time: an injected delay over budget
        pc = time.perf_counter_ns

        def tick(k: int, deadline: int) -> bool:
            t0 = pc()
            t = k * dt
            row[i_t] = t
            j = k % nchunk
            flags = sense(k, j)  # 1. sensors
            control(k, t)  # 2-5. the PC side
            delayed = delay is not None and delay[j]
            if delayed:  # the injected delay
                flags |= FLAG_DELAYED
                if realtime:
                    te = pc() + delay_ns
                    while pc() < te:
                        pass
            t1 = pc()
            if realtime:
                lateness = t0 - deadline
                late = (t1 - deadline) > budget_ns
            else:
                lateness = 0
                late = delayed and delay_is_late
            f, done = franka(k, j, late)  # 6-8. the robot side
            ts = pc()
            servo()  # 9. servo + physics
            t2 = pc()
            row[i_lat] = lateness * 1e-3
            row[i_ctl] = (t1 - t0) * 1e-3
            row[i_smo] = (ts - t1) * 1e-3
            row[i_phy] = (t2 - ts) * 1e-3
            row[i_flags] = flags | f | (FLAG_STOPPING if state.stopping else 0)
            put(k)  # 10. record
            return not done

        return tick

    # ---------------------------------------------------------------- between ticks, faults
    def _service(self) -> None:
        """Between ticks: hand a full chunk to the recorder, refill the fault draws."""
        full = self._record.hand_over()
        self._draws.refill_if_due(self._record.rows)
        self._record.write(full)

    def _service_safely(self) -> None:
        """:meth:`_service`; a failure there (the recorder) stops the arm (``tick_error``)."""
        try:
            self._service()
        except Exception as e:
            if self._record.recorder is not None:
                self._record.drop_file(e)
            self._stop.fault(
                "tick_error", f"recording failed: {type(e).__name__}: {e}", e, self._record.rows
            )

    def _close_files(self) -> None:
        if self._record.pending:
            self._service()
        self._record.close_interrupted()

    def _restore_executed(self, k: int) -> None:
        """Put the limiter, the servo reference and the reflex state back to what was executed
        up to tick k − 1 (an exception may have left tick k half done)."""
        rec, rows = self._record, self._steps.rows
        qc, qdes = column_slice("qd_cmd"), column_slice("q_des")
        v_prev = self._qd0
        if k >= 1:
            r1 = rec.committed_row(k - 1)
            v, q_des = r1[qc].copy(), r1[qdes].copy()
            if k >= 2:
                v_prev = rec.committed_row(k - 2)[qc]
        else:
            v, q_des = self._qd0.copy(), self._q0.copy()
        a = (v - v_prev) / self.dt if k >= 1 else np.zeros(7)
        self._steps.franka.restore(v, a)
        rows.qd_cmd[:] = v
        rows.q_des[:] = q_des
        if self._steps.ff is not None:
            self._steps.ff.prev[:] = v  # the command of the last executed tick

    def _recover(self, k: int, deadline: int, exc: BaseException) -> bool:
        """An exception escaped tick ``k``: start the safety stop (``tick_error``) and run the
        tick again, now braking.  If the tick fails while braking, the run is aborted (an
        ``abort`` event; :meth:`finish` raises :class:`SafetyStop` chaining the exception)."""
        st = self._stop.state
        if st.exception is None:
            st.exception = exc
        if st.stopping:
            return self._stop.abort(k, exc)
        self._restore_executed(k)
        self._stop.trigger(
            "tick_error", f"{type(exc).__name__} at t = {k * self.dt:.3f} s: {exc}", True, k
        )
        try:
            return bool(self._tick(k, deadline))
        except Exception as e:
            return self._stop.abort(k, e)
