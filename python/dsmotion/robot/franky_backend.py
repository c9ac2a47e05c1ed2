"""Drive a learned DS on a Franka robot (Panda/FER or FR3) through franky and libfranka.

The DS is evaluated in our own control loop, once per cycle (1 ms), at the *measured* end-effector
position (``RobotState.O_T_EE``), and the resulting Cartesian velocity is handed to franky as a
real-time motion update: ``robot.move(CartesianVelocityMotion(Twist(v, w)), asynchronous=True)``
replaces the running motion, and franky's Ruckig trajectory generator, inside libfranka's 1 kHz
loop, moves the commanded velocity to the new target within the velocity, acceleration and jerk
limits (scaled by a :class:`franky.RelativeDynamicsFactor`).  franky's per-step callbacks only
observe (they cannot change the command) and its reaction conditions are built from constant
comparisons of measurements, so the update from Python is the mechanism that lets an arbitrary
DS set the command; see ``docs/robot.md`` §10 for the choice and the measured figures.

The velocity is the DS velocity times the logistic soft start of Ahonen (2018), Eq. 2.24,
``s(t) = m / (1 + exp(k (t0 - t)))``, capped to ``safety_factor`` times the translation
velocity limit of the connected robot model (libfranka ``rate_limiting.h``: FER 1.7 m/s,
13 m/s², 6500 m/s³; FR3 3.0 m/s, 9 m/s², 4500 m/s³).  The orientation is held at the start
orientation by a proportional angular velocity ``w = k_o log(R_d Rᵀ)``.

Stops (first reason wins; all but a libfranka error end with franky's
``CartesianVelocityStopMotion``, a jerk-limited ramp to zero): ``nan_command``,
``command_too_large``, ``model_error``, ``workspace_limit`` (box and reach sphere of
:class:`~dsmotion.robot.loop.SafetyConfig`), ``goal_reached``, ``duration`` and, from libfranka,
``limit_violation`` (a reflex), ``communication_constraints_violation`` or ``libfranka_error``
(the robot has already stopped itself).  ``interrupted`` (KeyboardInterrupt) also ramps to zero.

The recording is a ``.dsrec`` file with the in-process loop's :data:`COLUMNS` followed by
:data:`EXTRA_COLUMNS`; see :data:`NAN_COLUMNS` for the columns that do not apply.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dsmotion.errors import DsmotionError, InvalidParameterError

from .loop import COLUMNS, FLAG_STOPPING, SAFETY_REASONS, Recorder

__all__ = [
    "EXTRA_COLUMNS",
    "FRANKY_COLUMNS",
    "NAN_COLUMNS",
    "ROBOT_LIMITS",
    "FrankaExtraMissingError",
    "FrankyConfig",
    "FrankyRunResult",
    "connect",
    "import_franky",
    "run_franky",
]

#: Cartesian translation limits of libfranka's ``rate_limiting.h`` (velocity [m/s],
#: acceleration [m/s²], jerk [m/s³]) per robot model.
ROBOT_LIMITS: dict[str, tuple[float, float, float]] = {
    "fer": (1.7, 13.0, 6500.0),
    "fr3": (3.0, 9.0, 4500.0),
}
#: Stop reasons of a safety stop through franky (the in-process ones that apply, and libfranka's).
FRANKY_SAFETY_REASONS = tuple(SAFETY_REASONS) + ("libfranka_error", "interrupted")

#: Columns appended to :data:`COLUMNS`: libfranka's commanded Cartesian velocity
#: (``O_dP_EE_c``, linear part), the measured (estimated) one (``O_dP_EE_est``),
#: or, without an estimate (franky-sim), the measured positions differenced over the cycle,
#: ``control_command_success_rate`` and the time of the ``robot.move`` update [µs].
EXTRA_COLUMNS: tuple[str, ...] = (
    "vx_c",
    "vy_c",
    "vz_c",
    "vx_m",
    "vy_m",
    "vz_m",
    "success_rate",
    "update_us",
)
FRANKY_COLUMNS: tuple[str, ...] = tuple(COLUMNS) + EXTRA_COLUMNS
#: Columns of :data:`COLUMNS` that do not apply through franky and are NaN: there is no IK and
#: no PC-side smoothing of ours (``qd_ik*``, ``qd_lp*``), and no physics step of ours
#: (``physics_us``).  ``qd_cmd*`` holds libfranka's desired joint velocity ``dq_d``, ``q_des*``
#: its ``q_d``, ``tau*`` the measured ``tau_J``, ``smoothing_us`` is 0 and ``vx..wz`` is the
#: twist we sent.
NAN_COLUMNS: tuple[str, ...] = tuple(
    c for c in COLUMNS if c.startswith(("qd_ik", "qd_lp")) or c == "physics_us"
)
_I = {c: i for i, c in enumerate(FRANKY_COLUMNS)}


class FrankaExtraMissingError(DsmotionError, ImportError):
    """franky or franky-sim (the ``franka`` extra) is not installed."""


def import_franky() -> Any:
    """``import franky``, or :class:`FrankaExtraMissingError` naming the extra."""
    try:
        import franky
    except ImportError as e:
        raise FrankaExtraMissingError(
            "the Franka backend needs franky: pip install 'dsmotion[franka]' "
            f"(import franky failed: {e})"
        ) from e
    return franky


@dataclass(frozen=True)
class FrankyConfig:
    """Options of :func:`run_franky`.

    Parameters
    ----------
    duration : float
        Longest run [s] (stop reason ``duration``).
    period : float
        Our control period [s] (the DS is evaluated and the motion updated once per period).
    robot_model : {"auto", "fer", "fr3"}
        Whose translation limits apply; ``"auto"`` takes the element-wise minimum of both (safe on
        either).  franky's own configured limits cap them too.
    safety_factor : float
        Fraction (0, 1] of the velocity limit used as the speed cap.
    dynamics_factor : float
        Fraction (0, 1] of the acceleration and jerk limits given to franky's Ruckig.  Ruckig's
        response time to a new DS velocity grows as these shrink, and the DS, evaluated at the
        measured position, then lags: with 0.5 a fast SEDS field orbited 5 cm around its goal
        on franky-sim (pattern 1); with 0.9 or 1.0 it arrives.
    soft_start, soft_start_params : bool, (m, k, t0)
        The logistic soft start, Eq. 2.24 of Ahonen (2018).
    orientation_gain, max_angular_speed : float
        Orientation hold: ``w = k_o log(R_d Rᵀ)`` [1/s], capped [rad/s].
    max_model_speed : float
        ‖f(x)‖ above this [m/s] is ``command_too_large``.
    goal_tolerance, settle_time, stop_at_goal
        ``goal_reached`` after ``settle_time`` [s] within ``goal_tolerance`` [m].
    workspace_lo, workspace_hi, reach_center, reach
        The workspace box and reach sphere [m] (base frame), as in the in-process loop.
    brake_fraction : float
        Near the goal the speed is capped at ``sqrt(brake_fraction · a · ‖x − x*‖)`` (``a`` the
        acceleration limit used): then braking to the goal needs at most ``brake_fraction · a / 2``
        and turning around it ``brake_fraction · a``, so Ruckig can follow the DS.  A positive
        scalar factor keeps the DS's direction and its convergence (the Lyapunov function still
        decreases).  Without it a steep LMDS field (0.57 m/s at 4 cm) orbited its goal.  0: off.
    hold : float
        How long [s] franky holds the last target if no update arrives (then it stops).
    record : path or None
        ``.dsrec`` file (and ``<file>.events.jsonl``).
    """

    duration: float = 10.0
    period: float = 0.001
    robot_model: str = "auto"
    safety_factor: float = 0.5
    dynamics_factor: float = 0.9
    soft_start: bool = True
    soft_start_params: tuple[float, float, float] = (1.0, 10.0, 0.5)
    orientation_gain: float = 1.0
    max_angular_speed: float = 0.5
    max_model_speed: float = 100.0
    goal_tolerance: float = 0.002  # as TerminationConfig of the in-process loop
    settle_time: float = 0.05
    stop_at_goal: bool = True
    workspace_lo: tuple[float, float, float] = (-0.3, -0.85, 0.03)
    workspace_hi: tuple[float, float, float] = (0.95, 0.85, 1.2)
    reach_center: tuple[float, float, float] = (0.0, 0.0, 0.333)
    reach: float = 0.95
    brake_fraction: float = 0.25
    hold: float = 0.05
    record: Any = None

    def __post_init__(self) -> None:
        def bad(name: str, need: str) -> InvalidParameterError:
            return InvalidParameterError(
                f"invalid parameter `{name}`: {getattr(self, name)!r} ({need})"
            )

        if not (math.isfinite(self.duration) and 0 < self.duration <= 3600):
            raise bad("duration", "need 0 < duration <= 3600 s")
        if not (math.isfinite(self.period) and 1e-4 <= self.period <= 0.1):
            raise bad("period", "need 1e-4 <= period <= 0.1 s")
        if self.robot_model not in ("auto", "fer", "fr3"):
            raise bad("robot_model", "need 'auto', 'fer' or 'fr3'")
        for name in ("safety_factor", "dynamics_factor"):
            if not (0 < getattr(self, name) <= 1):
                raise bad(name, f"need 0 < {name} <= 1")
        p = tuple(float(v) for v in self.soft_start_params)
        if len(p) != 3 or not all(math.isfinite(v) and v > 0 for v in p):
            raise bad("soft_start_params", "need positive (m, k, t0)")
        for name in (
            "orientation_gain",
            "max_angular_speed",
            "goal_tolerance",
            "reach",
            "hold",
            "brake_fraction",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise bad(name, "need a finite value >= 0")
        if not (self.max_model_speed > 0 and math.isfinite(self.max_model_speed)):
            raise bad("max_model_speed", "need a finite value > 0")

    def limits(self, franky_limits: tuple[float, float, float]) -> tuple[float, float, float]:
        """The (velocity, acceleration, jerk) translation limits used (the model's, capped by
        franky's, times ``safety_factor`` for the velocity and ``dynamics_factor`` for the rest)."""
        if self.robot_model == "auto":
            base = tuple(min(a, b) for a, b in zip(ROBOT_LIMITS["fer"], ROBOT_LIMITS["fr3"]))
        else:
            base = ROBOT_LIMITS[self.robot_model]
        v, a, j = (min(x, y) for x, y in zip(base, franky_limits))
        return (self.safety_factor * v, self.dynamics_factor * a, self.dynamics_factor * j)


@dataclass
class FrankyRunResult:
    """What a run through franky did (the fields of ``RunResult`` that apply, and libfranka's).

    Attributes
    ----------
    stop_reason, safety_stop, stop_detail : str, bool, str
    reached_goal : bool
    start_distance, final_distance : float
        ‖x − x*‖ at the start and at the end [m].
    n_cycles : int
    wall_time : float
    success_rate_min, success_rate_mean : float
        libfranka's ``control_command_success_rate`` over the run.
    franka_errors : str
        libfranka's ``last_motion_errors`` / the exception text ("" if none).
    timing : dict
        Our code per cycle [µs]: median / p99 / max of the DS + checks and of the update call.
    limits_used : tuple
        (v, a, j) translation limits applied.
    speed : dict
        Peak and mean commanded (ours, libfranka's) and measured Cartesian speed [m/s].
    events : list of dict
    record_path : str or None
    """

    stop_reason: str
    safety_stop: bool
    stop_detail: str
    reached_goal: bool
    start_distance: float
    final_distance: float
    n_cycles: int
    wall_time: float
    success_rate_min: float
    success_rate_mean: float
    franka_errors: str
    timing: dict[str, float]
    limits_used: tuple[float, float, float]
    speed: dict[str, float]
    events: list[dict[str, Any]] = field(default_factory=list)
    record_path: str | None = None
    data: np.ndarray | None = None

    def summary(self) -> dict[str, Any]:
        """A JSON-able dict without the arrays."""
        d = {k: v for k, v in self.__dict__.items() if k != "data"}
        d["limits_used"] = list(self.limits_used)
        return d


def connect(ip: str, realtime: bool = False) -> Any:
    """A ``franky.Robot`` at ``ip``; ``realtime=False`` passes ``RealtimeConfig.Ignore`` (needed
    without a PREEMPT_RT kernel, e.g. against franky-sim)."""
    franky = import_franky()
    kw = {} if realtime else {"realtime_config": franky.RealtimeConfig.Ignore}
    return franky.Robot(ip, **kw)


def _log3(R: np.ndarray) -> np.ndarray:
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


def _franka_reason(exc: BaseException) -> str:
    msg = str(exc).lower()
    if "communication_constraints_violation" in msg:
        return "communication_constraints_violation"
    if "reflex" in msg or "limit" in msg or "discontinuity" in msg:
        return "limit_violation"
    return "libfranka_error"


def run_franky(model: Any, robot: Any, config: FrankyConfig | None = None) -> FrankyRunResult:
    """Reproduce ``model`` (a 3-D DS in the robot base frame, metres) on ``robot``.

    Parameters
    ----------
    model
        Anything with ``velocity(x)`` and ``goal`` (e.g. ``dm.load_model(path)``), dim 3.
    robot : franky.Robot
        Connected (see :func:`connect`).
    config : FrankyConfig

    Returns
    -------
    FrankyRunResult

    Raises
    ------
    InvalidParameterError
        A model that is not 3-D or has no finite goal.
    """
    franky = import_franky()
    c = config or FrankyConfig()
    goal = np.asarray(getattr(model, "goal", None), dtype=float).reshape(-1)
    if goal.shape != (3,) or not np.all(np.isfinite(goal)):
        raise InvalidParameterError(
            f"invalid parameter `model`: need a 3-D DS with a finite goal in the robot base frame "
            f"[m], got goal {goal.tolist()}"
        )
    fl = (
        float(robot.translation_velocity_limit.get()),
        float(robot.translation_acceleration_limit.get()),
        float(robot.translation_jerk_limit.get()),
    )
    vlim, alim, jlim = c.limits(fl)
    rdf = franky.RelativeDynamicsFactor(
        min(1.0, vlim / fl[0]), min(1.0, alim / fl[1]), min(1.0, jlim / fl[2])
    )
    brake_a = c.brake_fraction * alim
    hold = franky.Duration(max(1, int(round(c.hold * 1000))))
    Twist, Motion = franky.Twist, franky.CartesianVelocityMotion
    ss_m, ss_k, ss_t0 = (float(v) for v in c.soft_start_params)
    lo, hi = np.asarray(c.workspace_lo, float), np.asarray(c.workspace_hi, float)
    rc = np.asarray(c.reach_center, float)
    n_settle = max(1, int(round(c.settle_time / c.period)))
    n_max = int(math.ceil(c.duration / c.period)) + 1

    robot.recover_from_errors()
    st = robot.state
    T0 = np.asarray(st.O_T_EE.matrix, float)
    R_d = T0[:3, :3].copy()
    x_start = T0[:3, 3].copy()
    start_distance = float(np.linalg.norm(x_start - goal))

    rec = None
    if c.record is not None:
        rec = Recorder(
            c.record,
            columns=FRANKY_COLUMNS,
            dt=c.period,
            metadata={
                "backend": "franky",
                "goal": goal,
                "R_desired": R_d,
                "limits_used": [vlim, alim, jlim],
                "robot_model": c.robot_model,
                "nan_columns": list(NAN_COLUMNS),
                "budget": c.period,
            },
        )
    rows = np.full((n_max + 1, len(FRANKY_COLUMNS)), np.nan)
    events: list[dict[str, Any]] = []

    def event(kind: str, detail: str, k: int) -> None:
        ev = {"tick": int(k), "t": round(k * c.period, 6), "event": kind, "detail": detail}
        events.append(ev)
        if rec is not None:
            rec.event(ev)

    reason, detail, safety, ferr = "", "", False, ""
    event("start", f"franky, limits v={vlim:g} a={alim:g} j={jlim:g}", 0)
    k, settle, flushed = 0, 0, 0
    v = np.zeros(3)
    t_wall0 = time.perf_counter()
    next_t = t_wall0
    try:
        while True:
            t_cycle = time.perf_counter()
            lateness = max(0.0, t_cycle - next_t)
            t = t_cycle - t_wall0
            st = robot.state
            T = np.asarray(st.O_T_EE.matrix, float)
            x = T[:3, 3]
            row = rows[k]
            # --- the DS, soft start, cap (our code, timed) ---
            try:
                v = np.asarray(model.velocity(x), dtype=float).reshape(3)
                why = ""
            except Exception as e:
                v, why = np.zeros(3), f"model_error: {type(e).__name__}: {e}"
            n2 = float(v @ v)
            if not why and not math.isfinite(n2):
                why, v = f"nan_command: DS velocity {v.tolist()} at x = {x.tolist()}", np.zeros(3)
            elif not why and n2 > c.max_model_speed**2:
                why = f"command_too_large: ‖f(x)‖ = {math.sqrt(n2):.4g} m/s"
                v = np.zeros(3)
            s = ss_m / (1.0 + math.exp(ss_k * (ss_t0 - t))) if c.soft_start else 1.0  # Eq. 2.24
            sp = math.sqrt(float(v @ v)) * s
            d2 = float((x - goal) @ (x - goal))
            cap = min(vlim, math.sqrt(brake_a * math.sqrt(d2))) if brake_a > 0 else vlim
            if sp > cap:
                s *= cap / sp
            v = v * s
            oerr = _log3(R_d @ T[:3, :3].T)
            w = c.orientation_gain * oerr
            wn = float(np.linalg.norm(w))
            if wn > c.max_angular_speed:
                w *= c.max_angular_speed / wn
            if not why:
                if np.any(x < lo) or np.any(x > hi):
                    why = f"workspace_limit: TCP {np.round(x, 4).tolist()} left the workspace box"
                elif float((x - rc) @ (x - rc)) > c.reach**2:
                    why = f"workspace_limit: TCP {np.round(x, 4).tolist()} beyond the reach sphere"
            settle = settle + 1 if d2 <= c.goal_tolerance**2 else 0
            if not why and c.stop_at_goal and settle >= n_settle:
                why = f"goal_reached: within {c.goal_tolerance} m for {c.settle_time} s"
            if not why and t >= c.duration:
                why = f"duration: {c.duration:g} s elapsed"
            t_ctrl = time.perf_counter()
            if why:
                reason, detail = why.split(": ", 1)
                safety = reason in FRANKY_SAFETY_REASONS
                event("stop" if safety else "finish", why, k)
            else:
                robot.move(Motion(Twist(v.tolist(), w.tolist()), hold, rdf), asynchronous=True)
            t_upd = time.perf_counter()
            # --- the row ---
            row[_I["t"]] = t
            row[_I["q1"] : _I["q1"] + 7] = st.q
            row[_I["qd1"] : _I["qd1"] + 7] = st.dq
            row[_I["x"] : _I["x"] + 3] = x
            row[_I["vx"] : _I["vx"] + 3] = v
            row[_I["wx"] : _I["wx"] + 3] = w
            row[_I["qd_cmd1"] : _I["qd_cmd1"] + 7] = st.dq_d
            row[_I["q_des1"] : _I["q_des1"] + 7] = st.q_d
            row[_I["tau1"] : _I["tau1"] + 7] = st.tau_J
            row[_I["ox"] : _I["ox"] + 3] = oerr
            row[_I["lateness_us"]] = 1e6 * lateness
            row[_I["controller_us"]] = 1e6 * (t_ctrl - t_cycle)
            row[_I["smoothing_us"]] = 0.0
            row[_I["flags"]] = FLAG_STOPPING if why else 0
            row[_I["vx_c"] : _I["vx_c"] + 3] = st.O_dP_EE_c.linear
            est = st.O_dP_EE_est
            if est is not None:
                row[_I["vx_m"] : _I["vx_m"] + 3] = est.linear
            elif k:  # franky-sim sends no estimate: the measured positions, differenced
                rp = rows[k - 1]
                dtm = t - rp[_I["t"]]
                if dtm > 0:
                    row[_I["vx_m"] : _I["vx_m"] + 3] = (x - rp[_I["x"] : _I["x"] + 3]) / dtm
            row[_I["success_rate"]] = st.control_command_success_rate
            row[_I["update_us"]] = 1e6 * (t_upd - t_ctrl)
            k += 1
            if rec is not None and k - flushed >= 500:
                rec.write_rows(rows[flushed:k])
                flushed = k
            if why or k >= n_max:
                if not why:
                    reason, detail = "duration", f"{k} cycles"
                break
            robot.poll_motion()  # raises libfranka's error of the running motion
            next_t += c.period
            now = time.perf_counter()
            if next_t > now:
                time.sleep(max(0.0, next_t - now - 2e-4))
                while time.perf_counter() < next_t:
                    pass
            else:
                next_t = now  # late: no catching up in a burst
        # --- the ramp to zero (franky's jerk-limited stop motion) ---
        robot.move(franky.CartesianVelocityStopMotion(rdf), asynchronous=True)
        robot.join_motion()
    except KeyboardInterrupt:
        reason, detail, safety = "interrupted", "KeyboardInterrupt", True
        event("stop", "interrupted: KeyboardInterrupt", k)
        with _suppress():
            robot.move(franky.CartesianVelocityStopMotion(rdf), asynchronous=True)
            robot.join_motion()
        _finish(rec, rows, flushed, k, events, "end", c)
        raise
    except Exception as e:
        if not isinstance(e, franky.Exception):  # our code failed: stop the arm, then raise
            event("stop", f"tick_error: {type(e).__name__}: {e}", k)
            with _suppress():
                robot.move(franky.CartesianVelocityStopMotion(rdf), asynchronous=True)
                robot.join_motion()
            _finish(rec, rows, flushed, k, events, "end", c)
            raise
        # libfranka/franky: the robot has stopped itself (reflex)
        ferr = f"{type(e).__name__}: {e}"
        if not reason or not safety:
            reason, detail, safety = _franka_reason(e), ferr, True
        event("stop", f"{reason}: {ferr}", k)
        with _suppress():
            robot.recover_from_errors()
    wall = time.perf_counter() - t_wall0
    _finish(rec, rows, flushed, k, events, "end", c)
    st = robot.state
    x_end = np.asarray(st.O_T_EE.translation, float)
    if not ferr:
        errs = str(st.last_motion_errors)
        ferr = "" if "True" not in errs and "true" not in errs else errs
    data = rows[:k]
    sr = data[:, _I["success_rate"]]
    ctrl = data[:, _I["controller_us"]]
    upd = data[:, _I["update_us"]]
    ours = np.linalg.norm(data[:, _I["vx"] : _I["vx"] + 3], axis=1)
    cmd = np.linalg.norm(data[:, _I["vx_c"] : _I["vx_c"] + 3], axis=1)
    meas = np.linalg.norm(data[:, _I["vx_m"] : _I["vx_m"] + 3], axis=1)
    fd = float(np.linalg.norm(x_end - goal))

    def stats(a: np.ndarray, name: str) -> dict[str, float]:
        a = a[np.isfinite(a)]
        if not a.size:
            return {}
        return {
            f"{name}_median_us": float(np.median(a)),
            f"{name}_p99_us": float(np.percentile(a, 99)),
            f"{name}_max_us": float(a.max()),
        }

    timing = {"n_cycles": k, **stats(ctrl, "controller"), **stats(upd, "update")}
    lat = data[:, _I["lateness_us"]]
    if k:
        timing["cycles_per_s"] = k / max(wall, 1e-9)
        timing["late_cycles"] = int((lat > 1e6 * c.period).sum())
    speed = {}
    if k:
        speed = {
            "ours_max": _nan(np.nanmax, (ours)),
            "commanded_max": _nan(np.nanmax, (cmd)),
            "measured_max": _nan(np.nanmax, (meas)),
            "ours_mean": _nan(np.nanmean, (ours)),
            "commanded_mean": _nan(np.nanmean, (cmd)),
            "measured_mean": _nan(np.nanmean, (meas)),
            # the DS command we sent against libfranka's command 1 ms later (update lag)
            "ours_vs_commanded_rms": float(
                np.sqrt(
                    np.nanmean(
                        np.sum(
                            (
                                data[:-1, _I["vx"] : _I["vx"] + 3]
                                - data[1:, _I["vx_c"] : _I["vx_c"] + 3]
                            )
                            ** 2,
                            axis=1,
                        )
                    )
                )
            )
            if k > 1
            else float("nan"),
        }
    return FrankyRunResult(
        stop_reason=reason,
        safety_stop=safety,
        stop_detail=detail,
        reached_goal=fd <= c.goal_tolerance,
        start_distance=start_distance,
        final_distance=fd,
        n_cycles=k,
        wall_time=wall,
        success_rate_min=float(np.nanmin(sr)) if k else float("nan"),
        success_rate_mean=_nan(np.nanmean, (sr)) if k else float("nan"),
        franka_errors=ferr,
        timing=timing,
        limits_used=(vlim, alim, jlim),
        speed=speed,
        events=events,
        record_path=None if c.record is None else str(Path(c.record)),
        data=data,
    )


def _nan(fn: Any, a: np.ndarray) -> float:
    """``fn`` over the finite values of ``a`` (NaN if there are none; no warning)."""
    a = np.asarray(a, float)
    a = a[np.isfinite(a)]
    return float(fn(a)) if a.size else float("nan")


def _suppress() -> contextlib.AbstractContextManager:
    return contextlib.suppress(Exception)


def _finish(
    rec: Any, rows: np.ndarray, flushed: int, k: int, events: list, kind: str, c: FrankyConfig
) -> None:
    ev = {"tick": int(k), "t": round(k * c.period, 6), "event": kind, "detail": ""}
    events.append(ev)
    if rec is not None:
        if k > flushed:
            rec.write_rows(rows[flushed:k])
        rec.event(ev)
        rec.close()
