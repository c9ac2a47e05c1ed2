"""Options of the control loop: one small frozen dataclass per concern, and :class:`LoopConfig`.

``LoopConfig(soft_start=False, record="run.dsrec")`` takes every option by its flat name (as
the docs show); each goes to its group (:data:`OPTION_GROUPS`).  The groups can also be given
whole, ``LoopConfig(safety=SafetyConfig(reach=0.8), soft_start=False)``, and a flat option
given with its group overrides that group's field.  ``config.soft_start`` reads through to
``config.controller.soft_start``; :meth:`LoopConfig.to_dict` is the flat dict the recordings
store.  Every group validates its fields on construction (:class:`InvalidParameterError`
naming the option).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from dsmotion.errors import InvalidParameterError

__all__ = [
    "OPTION_GROUPS",
    "ClockConfig",
    "ControllerConfig",
    "FaultConfig",
    "FrankaConfig",
    "IKConfig",
    "LoopConfig",
    "RecordingConfig",
    "SafetyConfig",
    "TerminationConfig",
]


def _is_number(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def _positive(obj: Any, *names: str) -> None:
    for name in names:
        v = getattr(obj, name)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise InvalidParameterError(
                f"invalid parameter `{name}`: {v!r} (need a positive finite number)"
            )


def _non_negative(obj: Any, *names: str) -> None:
    for name in names:
        v = getattr(obj, name)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise InvalidParameterError(
                f"invalid parameter `{name}`: {v!r} (need a finite number >= 0)"
            )


def _point(obj: Any, name: str) -> np.ndarray:
    """A 3-vector option, stored as a tuple; InvalidParameterError unless 3 finite numbers."""
    v = getattr(obj, name)
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        a = np.zeros(0)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise InvalidParameterError(f"invalid parameter `{name}`: {v!r} (need 3 finite numbers)")
    object.__setattr__(obj, name, tuple(v))
    return a


@dataclass(frozen=True)
class FaultConfig:
    """Fault injection.

    Attributes
    ----------
    drop_rate : float
        Fraction in [0, 1) of commands lost on the way to the robot (the robot reuses the previous).
    delay_rate : float
        Fraction of ticks delayed by ``delay`` seconds (real time: a busy wait inside the tick;
        simulated time: added to the tick's latency).  A delay longer than the loop's ``budget``
        makes the command late, so the robot reuses the previous one.
    delay : float
        [s].
    sensor_noise_q, sensor_noise_qd : float
        Standard deviations of Gaussian noise added to the measured q [rad] and q̇ [rad/s].
    seed : int
        Seed of the fault draws.  Drops, delays and sensor noise are drawn from three
        independent streams of this seed, a few thousand ticks at a time between ticks (memory
        does not grow with the duration).
    """

    drop_rate: float = 0.0
    delay_rate: float = 0.0
    delay: float = 0.0
    sensor_noise_q: float = 0.0
    sensor_noise_qd: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("drop_rate", "delay_rate"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 <= v < 1.0):
                raise InvalidParameterError(
                    f"invalid parameter `{name}`: {v!r} (need 0 <= {name} < 1)"
                )
        _non_negative(self, "delay", "sensor_noise_q", "sensor_noise_qd")

    @property
    def active(self) -> bool:
        return bool(
            self.drop_rate or self.delay_rate or self.sensor_noise_q or self.sensor_noise_qd
        )


@dataclass(frozen=True)
class ControllerConfig:
    """The PC-side command: the DS velocity, its soft start and its caps.

    Attributes
    ----------
    soft_start : bool
        Multiply the DS velocity by the logistic start s(t) (Ahonen 2018, Eq. 2.24).
    soft_start_params : (m, k, t0)
        Its maximum, steepness [1/s] and midpoint [s].
    speed : float, optional
        Constant speed μ [m/s] of a speed-modulated DS (Def. 2.18); needs a core model.
    brake_radius : float
        r_b [m] of the speed modulation's braking near the goal.
    max_cartesian_speed : float
        Cap on ‖v‖ [m/s] (shape-preserving scaling; the Panda's own limit is 1.7 m/s).
    max_model_speed : float
        A model velocity ‖f(x)‖ above this [m/s] (before the soft start and the cap) is a fault,
        not a command to scale down: the arm is stopped (``"command_too_large"``).  Default 100,
        60× the Panda's Cartesian limit; at most 1e100 (so that ‖f‖² cannot overflow).
    """

    soft_start: bool = True
    soft_start_params: tuple[float, float, float] = (1.0, 10.0, 0.5)
    speed: float | None = None
    brake_radius: float = 0.05
    max_cartesian_speed: float = 1.0
    max_model_speed: float = 100.0

    def __post_init__(self) -> None:
        _positive(self, "max_cartesian_speed")
        if self.brake_radius != 0:
            _positive(self, "brake_radius")
        v = self.max_model_speed
        if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 < v <= 1e100):
            raise InvalidParameterError(
                f"invalid parameter `max_model_speed`: {v!r} "
                "(need 0 < max_model_speed <= 1e100 m/s)"
            )
        if self.speed is not None and not (
            _is_number(self.speed) and math.isfinite(self.speed) and self.speed > 0
        ):
            raise InvalidParameterError(
                f"invalid parameter `speed`: {self.speed!r} (need a positive speed in m/s)"
            )
        p = self.soft_start_params
        try:
            t = tuple(p)
        except TypeError:
            t = ()
        if len(t) != 3 or not all(_is_number(v) and math.isfinite(v) and v > 0 for v in t):
            raise InvalidParameterError(
                f"invalid parameter `soft_start_params`: {p!r} (need positive (m, k, t0))"
            )
        object.__setattr__(self, "soft_start_params", t)


@dataclass(frozen=True)
class IKConfig:
    """Options of :class:`~dsmotion.robot.kinematics.DifferentialIK` (validated there)."""

    damping: float = 1e-2
    orientation_gain: float = 5.0
    posture_gain: float = 1.0
    limit_margin: float = 0.2
    limit_gain: float = 1.0


@dataclass(frozen=True)
class FrankaConfig:
    """The robot side: smoothing, rate limiter, reflex check, communication check, servo.

    Attributes
    ----------
    lowpass_cutoff : float or None
        Low-pass cut-off [Hz]; None disables the filter.
    rate_limit : bool
        Run the rate limiter (disable only to show what happens without it).
    limiter_side : {"robot", "pc"}
        Where filter and limiter sit relative to the lossy command transport (``docs/robot.md``).
    limit_scale : float
        The limiter (and the IK, and the stop prediction) use the Panda limits × this factor.
    reflex_check : bool or None
        Check the executed command's backward-Euler derivatives against the nominal limits every
        tick and stop on a violation; default (None): on when the limiter cannot guarantee them
        (``limiter_side="pc"`` or ``rate_limit=False``).
    max_consecutive_misses : int
        Late commands in a row that stop the arm (Franka: 20).
    inertia_feedforward : bool
        Add τ_ff = M(q) q̈_c to the servo (position mode: as ``qfrc_applied``; torque mode: to the
        joint torque), q̈_c the backward-Euler acceleration of the executed command.  It keeps
        the measured joint motion within ``MEASURED_TOLERANCE`` (1.02) × the limits
        (docs/robot.md §4; without it joint 2 measured 1.6× its acceleration limit).
    """

    lowpass_cutoff: float | None = 100.0
    rate_limit: bool = True
    limiter_side: str = "robot"
    limit_scale: float = 0.98
    reflex_check: bool | None = None
    max_consecutive_misses: int = 20
    inertia_feedforward: bool = True

    def __post_init__(self) -> None:
        if self.limiter_side not in ("robot", "pc"):
            raise InvalidParameterError(
                f"invalid parameter `limiter_side`: {self.limiter_side!r} "
                "(expected 'robot' or 'pc')"
            )
        if not (_is_number(self.limit_scale) and 0 < self.limit_scale <= 1):
            raise InvalidParameterError(
                f"invalid parameter `limit_scale`: {self.limit_scale!r} (need 0 < limit_scale <= 1)"
            )
        lp = self.lowpass_cutoff
        if lp is not None and not (_is_number(lp) and math.isfinite(lp) and lp > 0):
            raise InvalidParameterError(f"invalid parameter `lowpass_cutoff`: {lp!r}")
        m = self.max_consecutive_misses
        if not (isinstance(m, int) and not isinstance(m, bool) and m >= 1):
            raise InvalidParameterError(f"invalid parameter `max_consecutive_misses`: {m!r}")

    @property
    def robot_side(self) -> bool:
        """Filter and limiter run on the robot, after the transport."""
        return self.limiter_side == "robot"

    @property
    def reflex(self) -> bool:
        """``reflex_check`` resolved: by default on where the limiter cannot guarantee the limits."""
        if self.reflex_check is not None:
            return bool(self.reflex_check)
        return not self.robot_side or not self.rate_limit

    @property
    def tracks_executed(self) -> bool:
        """The executed command can differ from the limiter's output (reflex check on, PC-side
        limiter, or none): the robot side keeps it for the reflex and the ramp to zero."""
        return self.reflex or not self.robot_side or not self.rate_limit


@dataclass(frozen=True)
class SafetyConfig:
    """Where the arm may go: workspace box, reach sphere, joint margin, contacts.

    Attributes
    ----------
    workspace_lo, workspace_hi : (3,)
        Allowed TCP box [m].
    reach_center, reach : (3,), float
        The TCP must stay within ``reach`` of ``reach_center`` (the shoulder).
    stop_margin : float
        Every tick the loop predicts where the TCP would come to rest if the ramp to zero began
        now; that point must stay this far [m] inside the workspace box and the reach sphere,
        else the arm is stopped (``"workspace_limit"``).  The margin covers the step of the
        predicted point from one tick to the next (up to ~1 mm at full speed) and the servo's
        tracking error while decelerating (≤ 0.4 mm; 2.6 mm without the inertia feed-forward).
    joint_margin : float
        Safety stop when the predicted stopping position comes within this of a joint limit [rad].
    collision_stop : bool
        Stop the arm (``"collision"``) when MuJoCo reports a contact of a robot geom — with
        another link, the floor or any other geom of the scene — checked every tick on the state
        the sensors read, during the ramp to zero too (then a ``collision`` event; a normal end
        becomes a ``collision`` safety stop).
    goal_check : bool
        Refuse, before the first command, a model whose goal lies outside the workspace box or
        the reach sphere (:func:`dsmotion.robot.workspace.check_goal`: a model learnt in mm).
        False leaves only the in-run ``workspace_limit`` stop (the tests of that stop use it).
    """

    workspace_lo: tuple[float, float, float] = (-0.3, -0.85, 0.03)
    workspace_hi: tuple[float, float, float] = (0.95, 0.85, 1.2)
    reach_center: tuple[float, float, float] = (0.0, 0.0, 0.333)
    reach: float = 0.95
    stop_margin: float = 0.005
    joint_margin: float = 0.02
    collision_stop: bool = True
    goal_check: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.goal_check, (bool, np.bool_)):
            raise InvalidParameterError(
                f"invalid parameter `goal_check`: {self.goal_check!r} (need True or False)"
            )
        _positive(self, "reach")
        _non_negative(self, "joint_margin", "stop_margin")
        try:
            lo, hi = _point(self, "workspace_lo"), _point(self, "workspace_hi")
        except InvalidParameterError:
            lo = hi = np.zeros(0)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(lo < hi):
            raise InvalidParameterError(
                "invalid parameter `workspace_lo`/`workspace_hi`: need 3 values each with lo < hi"
            )
        _point(self, "reach_center")
        if not (2 * self.stop_margin < float(np.min(hi - lo)) and self.stop_margin < self.reach):
            raise InvalidParameterError(
                f"invalid parameter `stop_margin`: {self.stop_margin!r} "
                "(need 2·stop_margin below the workspace box's smallest "
                "side and stop_margin < reach)"
            )


@dataclass(frozen=True)
class TerminationConfig:
    """When and how a run ends.

    Attributes
    ----------
    goal_tolerance : float
        The goal counts as reached when ‖x − x*‖ ≤ this [m] for ``settle_time``.
    stop_at_goal : bool
        End the run (normally, with a ramp to zero) once the goal is reached.
    settle_time : float
        [s].
    max_stop_time : float
        Longest ramp to zero [s].
    raise_on_stop : bool
        Raise :class:`~dsmotion.errors.SafetyStop` after a safety stop.
    """

    goal_tolerance: float = 0.002
    stop_at_goal: bool = True
    settle_time: float = 0.05
    max_stop_time: float = 2.0
    raise_on_stop: bool = False

    def __post_init__(self) -> None:
        _positive(self, "goal_tolerance", "max_stop_time")
        _non_negative(self, "settle_time")


@dataclass(frozen=True)
class ClockConfig:
    """The 1 kHz schedule of real-time runs.

    Attributes
    ----------
    budget : float
        Deadline of a command after its tick's deadline [s] (default one tick).
    spin : float
        Busy-wait window before each deadline [s]; one period or more: never sleep.
    rt_min_sleep : float
        With SCHED_FIFO granted, the least sleep per period [s]: ``spin`` is capped at
        period − ``rt_min_sleep`` (an event records it).
    rt_priority : int or None
        Run the loop thread under ``SCHED_FIFO`` with this priority (1–99; Linux, needs the
        permission).  Not applied is reported as an event, not an error.
    cpu : int or None
        Pin the process to this CPU during the run.
    """

    budget: float = 0.001
    spin: float = 1e-3
    rt_min_sleep: float = 1e-4
    rt_priority: int | None = None
    cpu: int | None = None

    def __post_init__(self) -> None:
        _positive(self, "budget")
        _non_negative(self, "spin", "rt_min_sleep")
        p = self.rt_priority
        if p is not None and not (isinstance(p, int) and not isinstance(p, bool) and 1 <= p <= 99):
            raise InvalidParameterError(
                f"invalid parameter `rt_priority`: {p!r} (need an int in 1..99)"
            )
        if self.cpu is not None and not (
            isinstance(self.cpu, int) and not isinstance(self.cpu, bool) and self.cpu >= 0
        ):
            raise InvalidParameterError(
                f"invalid parameter `cpu`: {self.cpu!r} (need a CPU index >= 0)"
            )


@dataclass(frozen=True)
class RecordingConfig:
    """Recording of a run.

    Attributes
    ----------
    record : path or None
        Stream the run to this file (:class:`~dsmotion.robot.loop.recording.Recorder`).
    flush_every : int
        Ticks per recorded chunk (written and flushed between ticks).
    keep_in_memory : bool
        Keep the recorded rows in the result (``RunResult.recording``).
    """

    record: Any = None
    flush_every: int = 250
    keep_in_memory: bool = True

    def __post_init__(self) -> None:
        f = self.flush_every
        if not (isinstance(f, int) and not isinstance(f, bool) and f >= 1):
            raise InvalidParameterError(
                f"invalid parameter `flush_every`: {f!r} (need an int >= 1)"
            )


_GROUPS: tuple[tuple[str, type], ...] = (
    ("controller", ControllerConfig),
    ("ik", IKConfig),
    ("franka", FrankaConfig),
    ("safety", SafetyConfig),
    ("termination", TerminationConfig),
    ("clock", ClockConfig),
    ("recording", RecordingConfig),
)
#: The group of every flat option: ``OPTION_GROUPS["soft_start"] == "controller"``.
OPTION_GROUPS: dict[str, str] = {f.name: g for g, cls in _GROUPS for f in fields(cls)}
#: The flat options in the order of :meth:`LoopConfig.to_dict` (that of the recordings' headers).
_FLAT_ORDER = (
    "soft_start",
    "soft_start_params",
    "speed",
    "brake_radius",
    "max_cartesian_speed",
    "lowpass_cutoff",
    "rate_limit",
    "limiter_side",
    "limit_scale",
    "damping",
    "orientation_gain",
    "posture_gain",
    "limit_margin",
    "limit_gain",
    "workspace_lo",
    "workspace_hi",
    "reach_center",
    "reach",
    "joint_margin",
    "goal_tolerance",
    "stop_at_goal",
    "settle_time",
    "budget",
    "max_consecutive_misses",
    "spin",
    "rt_min_sleep",
    "reflex_check",
    "record",
    "flush_every",
    "keep_in_memory",
    "raise_on_stop",
    "max_stop_time",
    "rt_priority",
    "cpu",
    "collision_stop",
    "max_model_speed",
    "inertia_feedforward",
    "stop_margin",
    "goal_check",
)
assert sorted(_FLAT_ORDER) == sorted(OPTION_GROUPS)


@dataclass(frozen=True, init=False)
class LoopConfig:
    """Options of :class:`~dsmotion.robot.loop.ControlLoop` (all have working defaults).

    Keyword arguments: the flat options of the groups below (``LoopConfig(soft_start=False,
    reach=0.8, record="run.dsrec")``), and/or whole groups (``controller=ControllerConfig(...)``);
    a flat option overrides the field of a group given with it.  Unknown options raise
    :class:`InvalidParameterError`.  Reading ``config.<option>`` returns the group's field.

    Attributes
    ----------
    controller : ControllerConfig
        soft_start, soft_start_params, speed, brake_radius, max_cartesian_speed, max_model_speed.
    ik : IKConfig
        damping, orientation_gain, posture_gain, limit_margin, limit_gain.
    franka : FrankaConfig
        lowpass_cutoff, rate_limit, limiter_side, limit_scale, reflex_check,
        max_consecutive_misses, inertia_feedforward.
    safety : SafetyConfig
        workspace_lo, workspace_hi, reach_center, reach, stop_margin, joint_margin,
        collision_stop, goal_check.
    termination : TerminationConfig
        goal_tolerance, stop_at_goal, settle_time, max_stop_time, raise_on_stop.
    clock : ClockConfig
        budget, spin, rt_min_sleep, rt_priority, cpu.
    recording : RecordingConfig
        record, flush_every, keep_in_memory.
    """

    controller: ControllerConfig
    ik: IKConfig
    franka: FrankaConfig
    safety: SafetyConfig
    termination: TerminationConfig
    clock: ClockConfig
    recording: RecordingConfig

    def __init__(
        self,
        *,
        controller: ControllerConfig | None = None,
        ik: IKConfig | None = None,
        franka: FrankaConfig | None = None,
        safety: SafetyConfig | None = None,
        termination: TerminationConfig | None = None,
        clock: ClockConfig | None = None,
        recording: RecordingConfig | None = None,
        **options: Any,
    ) -> None:
        given = {
            "controller": controller,
            "ik": ik,
            "franka": franka,
            "safety": safety,
            "termination": termination,
            "clock": clock,
            "recording": recording,
        }
        per_group: dict[str, dict[str, Any]] = {g: {} for g, _ in _GROUPS}
        for name, value in options.items():
            group = OPTION_GROUPS.get(name)
            if group is None:
                raise InvalidParameterError(
                    f"invalid parameter `{name}`: not an option of "
                    f"LoopConfig (options: {', '.join(_FLAT_ORDER)})"
                )
            per_group[group][name] = value
        for group, cls in _GROUPS:
            base = given[group]
            if base is None:
                value = cls(**per_group[group])
            elif not isinstance(base, cls):
                raise InvalidParameterError(
                    f"invalid parameter `{group}`: expected a "
                    f"{cls.__name__}, got {type(base).__name__}"
                )
            else:
                value = replace(base, **per_group[group]) if per_group[group] else base
            object.__setattr__(self, group, value)

    def __getattr__(self, name: str) -> Any:
        group = OPTION_GROUPS.get(name)
        if group is None:
            raise AttributeError(f"'LoopConfig' object has no attribute {name!r}")
        return getattr(object.__getattribute__(self, group), name)

    def to_dict(self) -> dict[str, Any]:
        """The flat options (``record`` as a string), in a fixed order: what recordings store."""
        d = {name: getattr(getattr(self, OPTION_GROUPS[name]), name) for name in _FLAT_ORDER}
        d["record"] = None if self.recording.record is None else str(self.recording.record)
        return d
