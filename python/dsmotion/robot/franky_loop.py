"""The control loop of :func:`~dsmotion.robot.franky_backend.run_franky`, one step per method.

A cycle reads the robot state, and only when libfranka has delivered a *new* one (its
``RobotState.time`` advanced) evaluates the DS there, applies the soft start and the caps, checks
the stop reasons, sends the motion update and records the row.  Every time in the run (the soft
start, the settle time, the duration, the recording's ``t``) is the **robot's clock**
(``RobotState.time``), as the in-process loop uses the simulation's clock: on a real robot it is
real time; franky-sim's MuJoCo runs slower than real time on a loaded machine, and a wall-clock
limit there cut runs short (docs/robot.md §10b).  A wall-clock limit stays as a guard against a
robot clock that stops.
"""

from __future__ import annotations

import contextlib
import math
import time
from typing import Any

import numpy as np

from dsmotion import _progress

from .loop import FLAG_STOPPING, SAFETY_REASONS, Recorder
from .robot_limits import joint_speed_scale

__all__ = ["FRANKY_SAFETY_REASONS", "FrankyRun"]

#: Stop reasons of a safety stop through franky (the in-process ones that apply, and libfranka's).
FRANKY_SAFETY_REASONS = (*SAFETY_REASONS, "libfranka_error", "interrupted")


def log3(R: np.ndarray) -> np.ndarray:
    """Rotation vector of R (axis × angle), robust near 0 and π."""
    c = max(-1.0, min(1.0, 0.5 * (np.trace(R) - 1.0)))
    th = math.acos(c)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if th < 1e-6:
        return 0.5 * v
    s = math.sin(th)
    if s < 1e-6:  # near π: axis from the diagonal
        ax = np.sqrt(np.maximum((np.diag(R) + 1.0) / 2.0, 0.0))
        return th * ax
    return (th / (2.0 * s)) * v


def franka_reason(exc: BaseException) -> str:
    """The stop reason of a libfranka/franky exception."""
    msg = str(exc).lower()
    if "communication_constraints_violation" in msg:
        return "communication_constraints_violation"
    if "reflex" in msg or "limit" in msg or "discontinuity" in msg:
        return "limit_violation"
    return "libfranka_error"


def finite(fn: Any, a: np.ndarray) -> float:
    """``fn`` over the finite values of ``a`` (NaN if there are none; no warning)."""
    a = np.asarray(a, float)
    a = a[np.isfinite(a)]
    return float(fn(a)) if a.size else float("nan")


def _percentiles(a: np.ndarray, name: str) -> dict[str, float]:
    a = a[np.isfinite(a)]
    if not a.size:
        return {}
    return {
        f"{name}_median_us": float(np.median(a)),
        f"{name}_p99_us": float(np.percentile(a, 99)),
        f"{name}_max_us": float(a.max()),
    }


class FrankyRun:
    """One reproduction of ``model`` on ``robot`` (see :func:`run_franky` for the parameters).

    The constructor derives everything a cycle needs once (limits, franky's dynamics factor,
    the workspace, the recorder); :meth:`run` runs the cycles and returns the raw arrays and
    stop information, from which ``run_franky`` builds its result.
    """

    def __init__(
        self,
        model: Any,
        robot: Any,
        c: Any,
        franky: Any,
        goal: np.ndarray,
        cols: Any,
        robot_model: str,
    ) -> None:
        self.model, self.robot, self.c, self.franky, self.goal = model, robot, c, franky, goal
        self.robot_model = robot_model
        self.I = {n: i for i, n in enumerate(cols)}
        fl = (
            float(robot.translation_velocity_limit.get()),
            float(robot.translation_acceleration_limit.get()),
            float(robot.translation_jerk_limit.get()),
        )
        self.vlim, self.alim, self.jlim = c.limits(fl, robot_model)
        self.rdf = franky.RelativeDynamicsFactor(
            min(1.0, self.vlim / fl[0]), min(1.0, self.alim / fl[1]), min(1.0, self.jlim / fl[2])
        )
        self.brake_a = c.brake_fraction * self.alim
        self.hold = franky.Duration(max(1, int(round(c.hold * 1000))))
        self.lo, self.hi = np.asarray(c.workspace_lo, float), np.asarray(c.workspace_hi, float)
        self.rc = np.asarray(c.reach_center, float)
        self.n_max = int(math.ceil(c.duration * 1000.0)) + 2  # one row per robot ms at most
        self.wall_limit = c.wall_limit if c.wall_limit is not None else 5.0 * c.duration + 10.0
        self.rows = np.full((self.n_max + 1, len(cols)), np.nan)
        self.events: list[dict[str, Any]] = []
        self.k = self.settle = self.flushed = 0
        self.reason, self.detail, self.safety, self.ferr = "", "", False, ""
        self.rec: Recorder | None = None
        self.jacobian = None
        self.joint_scale_min, self.joint_scaled = 1.0, 0
        self._task, self._shown = _progress.Task(None, None), 0.0
        if c.joint_limits == "on":
            self.jacobian = lambda st: robot.model.zero_jacobian(franky.Frame.EndEffector, st)

    # --- the parts of a run ---------------------------------------------------------------
    def open(self, cols: Any, metadata: dict[str, Any]) -> None:
        """Record to ``c.record`` (if set), and take the start pose."""
        self.robot.recover_from_errors()
        st = self.robot.state
        T0 = np.asarray(st.O_T_EE.matrix, float)
        self.R_d = T0[:3, :3].copy()
        self.x_start = T0[:3, 3].copy()
        self.ms0 = st.time.to_msec()
        if self.c.record is not None:
            meta = {"R_desired": self.R_d, "limits_used": [self.vlim, self.alim, self.jlim]}
            self.rec = Recorder(self.c.record, columns=cols, dt=0.001, metadata=metadata | meta)
        self.event("start", f"franky, limits v={self.vlim:g} a={self.alim:g} j={self.jlim:g}")

    def event(self, kind: str, detail: str) -> None:
        t = self.rows[self.k - 1, 0] if self.k else 0.0
        ev = {"tick": int(self.k), "t": round(float(t), 6), "event": kind, "detail": detail}
        self.events.append(ev)
        if self.rec is not None:
            self.rec.event(ev)

    def run(self) -> float:
        """Run to a stop; the wall time [s].  Re-raises KeyboardInterrupt and our own errors
        after ramping the arm to zero; a libfranka error ends the run (the robot stopped)."""
        franky = self.franky
        t_wall0 = time.perf_counter()
        try:
            label = f"reproduction through franky ({self.c.duration:g} s, robot clock)"
            with _progress.task(label, total=round(self.c.duration, 1)) as self._task:
                self._cycles(t_wall0)
            self._ramp()
        except KeyboardInterrupt:
            self.reason, self.detail, self.safety = "interrupted", "KeyboardInterrupt", True
            self.event("stop", "interrupted: KeyboardInterrupt")
            self._ramp(quiet=True)
            self.close()
            raise
        except Exception as e:
            if not isinstance(e, franky.Exception):  # our code failed: stop the arm, raise
                self.event("stop", f"tick_error: {type(e).__name__}: {e}")
                self._ramp(quiet=True)
                self.close()
                raise
            self.ferr = f"{type(e).__name__}: {e}"  # libfranka: the robot stopped itself
            if not self.reason or not self.safety:
                self.reason, self.detail, self.safety = franka_reason(e), self.ferr, True
            self.event("stop", f"{self.reason}: {self.ferr}")
            with contextlib.suppress(Exception):
                self.robot.recover_from_errors()
        wall = time.perf_counter() - t_wall0
        self.close()
        return wall

    def _ramp(self, quiet: bool = False) -> None:
        """franky's jerk-limited ramp to zero velocity."""
        ctx = contextlib.suppress(Exception) if quiet else contextlib.nullcontext()
        with ctx:
            stop = self.franky.CartesianVelocityStopMotion(self.rdf)
            self.robot.move(stop, asynchronous=True)
            self.robot.join_motion()

    def close(self) -> None:
        """Write the last rows, the ``end`` event, and close the recording."""
        self.event("end", "")
        if self.rec is not None:
            if self.k > self.flushed:
                self.rec.write_rows(self.rows[self.flushed : self.k])
            self.rec.close()
            self.rec = None

    def _cycles(self, t_wall0: float) -> None:
        """Pace at ``c.period`` (wall clock); a new robot state makes a cycle."""
        period, last_ms, next_t = self.c.period, None, t_wall0
        while True:
            t_cycle = time.perf_counter()
            st = self.robot.state
            ms = st.time.to_msec()
            if ms != last_ms:
                last_ms = ms
                if self._cycle(st, (ms - self.ms0) / 1000.0, t_cycle, max(0.0, t_cycle - next_t)):
                    return
                self.robot.poll_motion()  # raises libfranka's error of the running motion
            elif t_cycle - t_wall0 > self.wall_limit:
                self._stop(f"duration: wall-clock limit {self.wall_limit:g} s (robot clock idle)")
                return
            next_t += period
            now = time.perf_counter()
            if next_t > now:
                time.sleep(max(0.0, next_t - now - 2e-4))
                while time.perf_counter() < next_t:
                    pass
            else:
                next_t = now  # late: no catching up in a burst

    def _stop(self, why: str) -> None:
        self.reason, self.detail = why.split(": ", 1)
        self.safety = self.reason in FRANKY_SAFETY_REASONS
        self.event("stop" if self.safety else "finish", why)

    # --- one cycle ----------------------------------------------------------------------
    def _cycle(self, st: Any, t: float, t_cycle: float, lateness: float) -> bool:
        """Command, check, update, record; True when the run stops here."""
        T = np.asarray(st.O_T_EE.matrix, float)
        x = T[:3, 3]
        v, why = self._ds(x)
        d2 = float((x - self.goal) @ (x - self.goal))
        v = self._scale(v, t, d2)
        oerr = log3(self.R_d @ T[:3, :3].T)
        w = self.c.orientation_gain * oerr
        wn = float(np.linalg.norm(w))
        if wn > self.c.max_angular_speed:
            w *= self.c.max_angular_speed / wn
        if self.jacobian is not None and not why:
            J = self.jacobian(st)
            sj = joint_speed_scale(self.robot_model, st.q, J, v, w, self.c.joint_limit_margin)
            if sj < 1.0:
                v, w = v * sj, w * sj
                self.joint_scaled += 1
                self.joint_scale_min = min(self.joint_scale_min, sj)
        why = why or self._check(x, d2, t)
        t_ctrl = time.perf_counter()
        if why:
            self._stop(why)
        else:
            motion = self.franky.CartesianVelocityMotion(
                self.franky.Twist(v.tolist(), w.tolist()), self.hold, self.rdf
            )
            self.robot.move(motion, asynchronous=True)
        t_upd = time.perf_counter()
        self._record(st, t, x, v, w, oerr, bool(why))
        if t >= self._shown + 0.1:  # progress in steps of 0.1 s of the robot's clock
            step = math.floor((t - self._shown) * 10.0) / 10.0
            self._task.advance(step)
            self._shown += step
        row = self.rows[self.k - 1]
        row[self.I["lateness_us"]] = 1e6 * lateness
        row[self.I["controller_us"]] = 1e6 * (t_ctrl - t_cycle)
        row[self.I["update_us"]] = 1e6 * (t_upd - t_ctrl)
        row[self.I["t_wall"]] = t_cycle
        if self.rec is not None and self.k - self.flushed >= 500:
            self.rec.write_rows(self.rows[self.flushed : self.k])
            self.flushed = self.k
        if not why and self.k >= self.n_max:
            self._stop(f"duration: {self.k} cycles")
            return True
        return bool(why)

    def _ds(self, x: np.ndarray) -> tuple[np.ndarray, str]:
        """The DS velocity at ``x`` and the stop reason it gives ("" if none)."""
        try:
            v = np.asarray(self.model.velocity(x), dtype=float).reshape(3)
        except Exception as e:
            return np.zeros(3), f"model_error: {type(e).__name__}: {e}"
        n2 = float(v @ v)
        if not math.isfinite(n2):
            return np.zeros(3), f"nan_command: DS velocity {v.tolist()} at x = {x.tolist()}"
        if n2 > self.c.max_model_speed**2:
            return np.zeros(3), f"command_too_large: ‖f(x)‖ = {math.sqrt(n2):.4g} m/s"
        return v, ""

    def _scale(self, v: np.ndarray, t: float, d2: float) -> np.ndarray:
        """Soft start (Ahonen 2018, Eq. 2.24: ``s(t) = m / (1 + exp(k (t0 − t)))``), then the
        speed cap ``min(v_max, sqrt(brake_a ‖x − x*‖))``."""
        c = self.c
        m, k, t0 = (float(p) for p in c.soft_start_params)
        s = m / (1.0 + math.exp(k * (t0 - t))) if c.soft_start else 1.0
        sp = math.sqrt(float(v @ v)) * s
        cap = (
            min(self.vlim, math.sqrt(self.brake_a * math.sqrt(d2)))
            if self.brake_a > 0
            else self.vlim
        )
        if sp > cap:
            s *= cap / sp
        return v * s

    def _check(self, x: np.ndarray, d2: float, t: float) -> str:
        """Workspace, arrival and duration (first reason wins; "" if none)."""
        c = self.c
        if np.any(x < self.lo) or np.any(x > self.hi):
            return f"workspace_limit: TCP {np.round(x, 4).tolist()} left the workspace box"
        if float((x - self.rc) @ (x - self.rc)) > c.reach**2:
            return f"workspace_limit: TCP {np.round(x, 4).tolist()} beyond the reach sphere"
        if d2 <= c.goal_tolerance**2:
            if self.settle == 0:
                self.t_in = t
            self.settle += 1
        else:
            self.settle = 0
        if c.stop_at_goal and self.settle and t - self.t_in >= c.settle_time - 1e-9:
            return f"goal_reached: within {c.goal_tolerance} m for {c.settle_time} s"
        if t >= c.duration:
            return f"duration: {c.duration:g} s elapsed on the robot's clock"
        return ""

    def _record(self, st: Any, t: float, x, v, w, oerr, stopping: bool) -> None:
        I, row = self.I, self.rows[self.k]
        row[I["t"]] = t
        row[I["q1"] : I["q1"] + 7] = st.q
        row[I["qd1"] : I["qd1"] + 7] = st.dq
        row[I["x"] : I["x"] + 3] = x
        row[I["vx"] : I["vx"] + 3] = v
        row[I["wx"] : I["wx"] + 3] = w
        row[I["qd_cmd1"] : I["qd_cmd1"] + 7] = st.dq_d
        row[I["q_des1"] : I["q_des1"] + 7] = st.q_d
        row[I["tau1"] : I["tau1"] + 7] = st.tau_J
        row[I["ox"] : I["ox"] + 3] = oerr
        row[I["smoothing_us"]] = 0.0
        row[I["flags"]] = FLAG_STOPPING if stopping else 0
        row[I["vx_c"] : I["vx_c"] + 3] = st.O_dP_EE_c.linear
        est = st.O_dP_EE_est
        if est is not None:
            row[I["vx_m"] : I["vx_m"] + 3] = est.linear
        elif self.k:  # franky-sim sends no estimate: the measured positions over the robot's clock
            rp = self.rows[self.k - 1]
            dtm = t - rp[I["t"]]
            if dtm > 0:
                row[I["vx_m"] : I["vx_m"] + 3] = (x - rp[I["x"] : I["x"] + 3]) / dtm
        row[I["success_rate"]] = st.control_command_success_rate
        self.k += 1

    # --- the figures of a run -------------------------------------------------------------
    def timing(self, wall: float) -> dict[str, float]:
        """Our code per cycle [µs] and the clocks."""
        I, data, k = self.I, self.rows[: self.k], self.k
        out: dict[str, float] = {
            "n_cycles": k,
            **_percentiles(data[:, I["controller_us"]], "controller"),
            **_percentiles(data[:, I["update_us"]], "update"),
        }
        if k:
            robot_t = float(data[-1, I["t"]])
            out["cycles_per_s"] = k / max(wall, 1e-9)
            out["late_cycles"] = int((data[:, I["lateness_us"]] > 1e6 * self.c.period).sum())
            out["robot_time_s"] = robot_t
            out["robot_clock_rate"] = robot_t / max(wall, 1e-9)
        return out

    def speeds(self) -> dict[str, float]:
        """Peak and mean Cartesian speed: ours, libfranka's command, measured [m/s]."""
        I, data = self.I, self.rows[: self.k]
        if not self.k:
            return {}
        sl = {n: slice(I[n], I[n] + 3) for n in ("vx", "vx_c", "vx_m")}
        ours, cmd, meas = (np.linalg.norm(data[:, s], axis=1) for s in sl.values())
        lag = float("nan")
        if self.k > 1:  # the DS command we sent against libfranka's at the next state
            diff = data[:-1, sl["vx"]] - data[1:, sl["vx_c"]]
            lag = float(np.sqrt(np.nanmean(np.sum(diff**2, axis=1))))
        return {
            "ours_max": finite(np.max, ours),
            "commanded_max": finite(np.max, cmd),
            "measured_max": finite(np.max, meas),
            "ours_mean": finite(np.mean, ours),
            "commanded_mean": finite(np.mean, cmd),
            "measured_mean": finite(np.mean, meas),
            "ours_vs_commanded_rms": lag,
            "joint_limit_scale_min": self.joint_scale_min,
            "joint_limit_scaled_cycles": self.joint_scaled,
        }
