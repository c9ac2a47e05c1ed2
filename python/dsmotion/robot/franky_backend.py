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

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dsmotion.errors import DsmotionError, InvalidParameterError

from .franky_loop import FRANKY_SAFETY_REASONS, FrankyRun, finite
from .loop import COLUMNS
from .robot_limits import ROBOT_LIMITS, detect_robot_model
from .workspace import check_goal

__all__ = [
    "EXTRA_COLUMNS",
    "FRANKY_COLUMNS",
    "FRANKY_SAFETY_REASONS",
    "NAN_COLUMNS",
    "ROBOT_LIMITS",
    "FrankaExtraMissingError",
    "FrankyConfig",
    "FrankyRunResult",
    "connect",
    "import_franky",
    "run_franky",
]

#: Columns appended to :data:`COLUMNS`: libfranka's commanded Cartesian velocity
#: (``O_dP_EE_c``, linear part), the measured (estimated) one (``O_dP_EE_est``),
#: or, without an estimate (franky-sim), the measured positions differenced over the robot's
#: clock, ``control_command_success_rate``, the time of the ``robot.move`` update [µs] and the
#: wall-clock time of the cycle [s] (``perf_counter``; ``t`` is the robot's clock).
EXTRA_COLUMNS: tuple[str, ...] = (
    "vx_c",
    "vy_c",
    "vz_c",
    "vx_m",
    "vy_m",
    "vz_m",
    "success_rate",
    "update_us",
    "t_wall",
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
        Longest run [s] on the robot's clock (``RobotState.time``; stop reason ``duration``).
    period : float
        Our control period [s] (wall clock): the state is read once per period and, when it is
        new, the DS is evaluated there and the motion updated.
    robot_model : {"auto", "fer", "fr3"}
        Whose limits apply; ``"auto"`` detects the connected robot from its URDF
        (:func:`~dsmotion.robot.robot_limits.detect_robot_model`) and, if that fails, takes the
        tighter of both (safe on either).  franky's own configured limits cap them too.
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
    goal_check : bool
        Refuse a model whose goal lies outside them before the first command (a model in mm).
    brake_fraction : float
        Near the goal the speed is capped at ``sqrt(brake_fraction · a · ‖x − x*‖)`` (``a`` the
        acceleration limit used): then braking to the goal needs at most ``brake_fraction · a / 2``
        and turning around it ``brake_fraction · a``, so Ruckig can follow the DS.  A positive
        scalar factor keeps the DS's direction and its convergence (the Lyapunov function still
        decreases).  Without it a steep LMDS field (0.57 m/s at 4 cm) orbited its goal.  0: off.
    joint_limits : {"on", "off"}
        ``"on"``: scale the twist so that its predicted joint velocities stay within
        ``joint_limit_margin`` times the robot model's joint velocity limits at the measured
        position (the FR3's depend on it; :mod:`~dsmotion.robot.robot_limits`).
    joint_limit_margin : float
        Fraction (0, 1] of the joint velocity limits.
    hold : float
        How long [s] franky holds the last target if no update arrives (then it stops).
    wall_limit : float or None
        Wall-clock guard [s] (stop reason ``duration``) for a robot clock that stops; default
        ``5 · duration + 10``.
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
    goal_check: bool = True
    brake_fraction: float = 0.25
    joint_limits: str = "on"
    joint_limit_margin: float = 0.9
    hold: float = 0.05
    wall_limit: float | None = None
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
        if self.joint_limits not in ("on", "off"):
            raise bad("joint_limits", "need 'on' or 'off'")
        if not isinstance(self.goal_check, (bool, np.bool_)):
            raise bad("goal_check", "need True or False")
        for name in ("safety_factor", "dynamics_factor", "joint_limit_margin"):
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
        if self.wall_limit is not None and not (
            math.isfinite(self.wall_limit) and self.wall_limit > 0
        ):
            raise bad("wall_limit", "need None or a finite value > 0 s")

    def limits(
        self, franky_limits: tuple[float, float, float], robot_model: str | None = None
    ) -> tuple[float, float, float]:
        """The (velocity, acceleration, jerk) translation limits used: those of ``robot_model``
        (default ``self.robot_model``; ``"auto"``: the tighter of FER and FR3), capped by
        franky's, times ``safety_factor`` for the velocity and ``dynamics_factor`` for the rest."""
        model = robot_model or self.robot_model
        if model == "auto":
            base = tuple(min(a, b) for a, b in zip(ROBOT_LIMITS["fer"], ROBOT_LIMITS["fr3"]))
        else:
            base = ROBOT_LIMITS[model]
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
    robot_model : str
        The robot model whose limits applied (``"auto"``: the tighter of both).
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
    robot_model: str = "auto"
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
        A model that is not 3-D or has no finite goal, or (``goal_check``) whose goal lies
        outside the workspace box or the reach sphere; the arm is not moved.
    """
    franky = import_franky()
    c = config or FrankyConfig()
    goal = np.asarray(getattr(model, "goal", None), dtype=float).reshape(-1)
    if goal.shape != (3,) or not np.all(np.isfinite(goal)):
        raise InvalidParameterError(
            f"invalid parameter `model`: need a 3-D DS with a finite goal in the robot base frame "
            f"[m], got goal {goal.tolist()}"
        )
    if c.goal_check:
        check_goal(goal, c.workspace_lo, c.workspace_hi, c.reach_center, c.reach)
    robot_model = detect_robot_model(robot) if c.robot_model == "auto" else c.robot_model
    run = FrankyRun(model, robot, c, franky, goal, FRANKY_COLUMNS, robot_model)
    meta = {
        "backend": "franky",
        "goal": goal,
        "robot_model": robot_model,
        "nan_columns": list(NAN_COLUMNS),
        "budget": c.period,
        "clock": "robot",
    }
    run.open(FRANKY_COLUMNS, meta)
    wall = run.run()
    x_end = np.asarray(robot.state.O_T_EE.translation, float)
    ferr = run.ferr
    if not ferr:
        errs = str(robot.state.last_motion_errors)
        ferr = "" if "True" not in errs and "true" not in errs else errs
    data = run.rows[: run.k]
    sr = data[:, _I["success_rate"]]
    fd = float(np.linalg.norm(x_end - goal))
    return FrankyRunResult(
        stop_reason=run.reason,
        safety_stop=run.safety,
        stop_detail=run.detail,
        reached_goal=fd <= c.goal_tolerance,
        start_distance=float(np.linalg.norm(run.x_start - goal)),
        final_distance=fd,
        n_cycles=run.k,
        wall_time=wall,
        success_rate_min=finite(np.min, sr),
        success_rate_mean=finite(np.mean, sr),
        franka_errors=ferr,
        timing=run.timing(wall),
        limits_used=(run.vlim, run.alim, run.jlim),
        speed=run.speeds(),
        robot_model=robot_model,
        events=run.events,
        record_path=None if c.record is None else str(Path(c.record)),
        data=data,
    )
