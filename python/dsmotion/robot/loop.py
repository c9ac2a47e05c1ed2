r"""The 1 kHz control loop: a dynamical system drives the simulated Panda.

One tick (Δt = 1 ms), as a timed callback:

controller (what the user's real-time process does)
    1. read the joint state q, q̇ (optionally with sensor noise);
    2. Pinocchio: TCP pose x, R and Jacobian J in one ``computeFrameJacobian`` call;
    3. the DS: v = f(x) through the Rust core (``model.velocity_into(x, out)``, no allocation),
       times the logistic soft start s(t) = m/(1 + e^{−k(t − t₀)}) (Ahonen 2018, Eq. 2.24) and
       capped at a Cartesian speed; optional speed modulation g = μ f/(‖f‖ + ε) (Def. 2.18) by
       wrapping the model in :class:`dsmotion.SpeedModulatedDS`;
    4. differential IK (:class:`~dsmotion.robot.kinematics.DifferentialIK`): q̇_ik from [v; ω_hold];
    5. safety checks: NaN or too large a command, the model raising, workspace (box and reach
       sphere, for the TCP and for where the ramp to zero would stop it), goal reached.
robot side (what the Panda's controller does with the command)
    6. command transport: a *dropped* command (lost UDP packet, thesis Sec. 4.4) or a *late* one
       (the tick missed its deadline) is replaced by the previous command received;
    7. Franka-style smoothing: first-order low-pass (100 Hz default) then the jerk-limited
       :class:`~dsmotion.robot.limits.RateLimiter` with the Panda limits (×0.98);
    8. the joint-limit check: the stopping position q + q̇|q̇|/(2A) must stay inside the joint range
       minus a margin;
    9. the servo: q_d ← q_d + q̇ Δt, position reference q_d + ((k_v + d)/k_p) q̇ (position mode), or
       the joint-impedance torque with bias compensation (torque mode), plus the inertia
       feed-forward M(q) q̈; ``mj_step``.

``limiter_side="pc"`` moves the smoothing (7) before the transport (6), as when libfranka's rate
limiter runs on the PC: a lost packet then makes the robot see a velocity step that the limiter
never checked, and the robot's own backward-Euler check (the *reflex*) stops the arm — the failure
the thesis describes.  With ``"robot"`` (default) the limits hold whatever is lost.

Safety: a model that raises, a NaN or too large a command, any other exception in a tick, a
workspace or joint-limit violation (predicted: where the arm would stop), a reflex (limit
violation), 20 late commands in a row (Franka's "communication constraints violation") or a
contact stop the arm smoothly: the commanded joint velocity is ramped to zero by the rate limiter
(inside the acceleration and jerk limits), the recording and events are completed and flushed,
and the reason is reported (``RunResult.stop_reason``, :data:`SAFETY_REASONS`; with
``raise_on_stop=True`` a :class:`~dsmotion.errors.SafetyStop` carrying the result, and chaining
the model's exception, is raised after the ramp).  Contacts are checked during the ramp too.

Clocks: ``realtime=False`` runs as fast as possible in simulated time; ``realtime=True`` keeps a
1 kHz wall-clock schedule (deadline k = start + k·Δt, ``time.sleep`` until ``spin`` before it, then a
busy wait on ``time.perf_counter_ns``; the garbage collector is disabled during the run).  By
default (``spin`` = one period) the loop never sleeps: on the 2-vCPU VM of this project, ticks
that followed a sleep of most of the period computed in 76–93 µs (median; the vCPU halts while
idle and resumes with cold caches) against 27–39 µs after a busy wait, and 10 s runs missed
0.04–0.32 % of their deadlines against 0–0.01 %.  SCHED_FIFO (``rt_priority``) is opt-in: on the
idle VM it made things worse (stalls of 20–48 ms, 0.46–5 % misses, whatever the spin), while with
two CPU hogs running it kept the misses at 0.18 % where the default loop missed 29 %.  Under
SCHED_FIFO the loop still sleeps ``rt_min_sleep`` per period, since the kernel throttles a FIFO
task that never sleeps (``sched_rt_runtime_us``: 95 % of each second by default).  Every
tick's lateness (start − deadline), controller time, smoothing time and physics time are measured;
a tick whose command is ready later than ``budget`` after its deadline is a deadline miss.

Recording: see :class:`Recorder` (a streamed binary file that survives an interrupted run).
"""

from __future__ import annotations

import gc
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from dsmotion.errors import InvalidInputError, InvalidParameterError, ModelFileError, SafetyStop
from dsmotion.robot.kinematics import DifferentialIK, PandaKinematics
from dsmotion.robot.limits import LowPassFilter, PandaLimits, RateLimiter, _clip, limit_statistics

try:
    import mujoco
    import pinocchio as pin
except ImportError as _e:  # pragma: no cover
    raise ImportError("dsmotion.robot needs the simulation extras: pip install 'dsmotion[sim]'") from _e

__all__ = [
    "FaultConfig",
    "LoopConfig",
    "ControlLoop",
    "RunResult",
    "Recorder",
    "Recording",
    "load_recording",
    "COLUMNS",
    "FLAG_DROPPED",
    "FLAG_LATE",
    "FLAG_DELAYED",
    "FLAG_STOPPING",
    "FLAG_CONTACT",
    "MAX_DURATION",
    "MEASURED_TOLERANCE",
    "SAFETY_REASONS",
    "timing_summary",
]

#: Flag bits of the ``flags`` column.
FLAG_DROPPED = 1  # the command was lost (fault injection); the robot reused the previous one
FLAG_LATE = 2  # deadline miss: the command was ready too late and was not used
FLAG_DELAYED = 4  # a delay was injected in this tick
FLAG_STOPPING = 8  # the arm is being stopped (ramp to zero)
FLAG_CONTACT = 16  # MuJoCo reported a contact in the state the sensors read

#: Longest ``duration`` of one run [s] (one day of simulated or real time).
MAX_DURATION = 86400.0

#: Bounds on the *measured* joint motion (the simulated arm's q̇ and its backward-Euler
#: derivatives), as multiples of the Panda limits, that the safety tests hold the loop to.  The
#: command stays within ``limit_scale`` (0.98) × the limits by construction; the arm follows it
#: through the servo with the inertia feed-forward (``LoopConfig.inertia_feedforward``), which
#: leaves a tracking error of about 2 % of the commanded acceleration (no Coriolis feed-forward):
#: measured ≤ 1.003× the acceleration limit, 0.99× the jerk and 0.98× the velocity limit in the
#: tests (without the feed-forward 1.6× the acceleration limit; docs/robot.md §4).
MEASURED_TOLERANCE = {"velocity": 1.02, "acceleration": 1.02, "jerk": 1.02}


def _block(name: str, n: int) -> list[str]:
    return [f"{name}{i + 1}" for i in range(n)] if n > 1 else [name]


#: Columns of a recording, in order (float64 each).
COLUMNS: tuple[str, ...] = tuple(
    ["t"]
    + _block("q", 7)  # measured joint positions [rad] (with sensor noise, as the controller saw them)
    + _block("qd", 7)  # measured joint velocities [rad/s]
    + ["x", "y", "z"]  # TCP position [m]
    + ["vx", "vy", "vz", "wx", "wy", "wz"]  # task velocity: DS linear velocity (scaled) and orientation hold
    + _block("qd_ik", 7)  # IK output: the commanded joint velocity
    + _block("qd_lp", 7)  # after the low-pass filter
    + _block("qd_cmd", 7)  # after the rate limiter: what the robot executes
    + _block("q_des", 7)  # servo reference position
    + _block("tau", 7)  # actuator torques [N m]
    + ["ox", "oy", "oz"]  # orientation error log(R_d Rᵀ) [rad]
    + ["lateness_us", "controller_us", "smoothing_us", "physics_us", "flags"]
)
_C = {name: i for i, name in enumerate(COLUMNS)}
_MAGIC = b"DSMREC01"


def _sl(name: str, n: int) -> slice:
    i = _C[f"{name}1"] if n > 1 else _C[name]
    return slice(i, i + n)


@dataclass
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
                raise InvalidParameterError(f"invalid parameter `{name}`: {v!r} (need 0 <= {name} < 1)")
        for name in ("delay", "sensor_noise_q", "sensor_noise_qd"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InvalidParameterError(f"invalid parameter `{name}`: {v!r} (need a finite number >= 0)")

    @property
    def active(self) -> bool:
        return bool(self.drop_rate or self.delay_rate or self.sensor_noise_q or self.sensor_noise_qd)


@dataclass
class LoopConfig:
    """Options of :class:`ControlLoop` (all have working defaults).

    Attributes
    ----------
    soft_start : bool
        Multiply the DS velocity by the logistic start s(t) (Eq. 2.24).
    soft_start_params : (m, k, t0)
        Its maximum, steepness [1/s] and midpoint [s].
    speed : float, optional
        Constant speed μ [m/s] of a speed-modulated DS (Def. 2.18); needs a core model.
    brake_radius : float
        r_b [m] of the speed modulation's braking near the goal.
    max_cartesian_speed : float
        Cap on ‖v‖ [m/s] (shape-preserving scaling; the Panda's own limit is 1.7 m/s).
    inertia_feedforward : bool
        Add τ_ff = M(q) q̈_c to the servo (position mode: as ``qfrc_applied``; torque mode: to the
        joint torque), q̈_c the backward-Euler acceleration of the executed command.  It keeps
        the measured joint motion within :data:`MEASURED_TOLERANCE` (1.02) × the limits
        (docs/robot.md §4; without it joint 2 measured 1.6× its acceleration limit); False
        gives the plain PD servo of the earlier versions.
    max_model_speed : float
        A model velocity ‖f(x)‖ above this [m/s] (before the soft start and the cap) is a fault,
        not a command to scale down: the arm is stopped (``"command_too_large"``).  Default 100,
        60× the Panda's Cartesian limit; at most 1e100 (so that ‖f‖² cannot overflow).
    lowpass_cutoff : float or None
        Low-pass cut-off [Hz]; None disables the filter.
    rate_limit : bool
        Run the rate limiter (disable only to show what happens without it).
    limiter_side : {"robot", "pc"}
        Where filter and limiter sit relative to the lossy command transport (module docstring).
    limit_scale : float
        The limiter uses the Panda limits × this factor.
    damping, orientation_gain, posture_gain, limit_margin, limit_gain
        Of :class:`~dsmotion.robot.kinematics.DifferentialIK`.
    workspace_lo, workspace_hi : (3,)
        Allowed TCP box [m].
    reach_center, reach : (3,), float
        The TCP must stay within ``reach`` of ``reach_center`` (the shoulder).
    stop_margin : float
        Every tick the loop predicts where the TCP would come to rest if the ramp to zero began
        now (:func:`_stop_predictor`); that point must stay this far [m] inside the workspace
        box and the reach sphere, else the arm is stopped (``"workspace_limit"``).  The margin
        covers the step of the predicted point from one tick to the next (up to ~1 mm at full
        speed) and the servo's tracking error while decelerating (≤ 0.4 mm; 2.6 mm without the
        inertia feed-forward); docs/robot.md §4.
    joint_margin : float
        Safety stop when the predicted stopping position comes within this of a joint limit [rad].
    goal_tolerance : float
        The goal counts as reached when ‖x − x*‖ ≤ this [m] for ``settle_time``.
    stop_at_goal : bool
        End the run (normally, with a ramp to zero) once the goal is reached.
    settle_time : float
        [s].
    budget : float
        Deadline of a command after its tick's deadline [s] (default one tick).
    max_consecutive_misses : int
        Late commands in a row that stop the arm (Franka: 20).
    spin : float
        Busy-wait window before each deadline [s] (real time; module docstring); one period or
        more: never sleep.
    rt_min_sleep : float
        With SCHED_FIFO granted, the least sleep per period [s]: ``spin`` is capped at
        period − ``rt_min_sleep`` (an event records it).
    reflex_check : bool or None
        Check the executed command's backward-Euler derivatives against the nominal limits every tick
        and stop on a violation; default: on when the limiter cannot guarantee them
        (``limiter_side="pc"`` or ``rate_limit=False``).
    record : path or None
        Stream the run to this file (:class:`Recorder`).
    flush_every : int
        Ticks per recorded chunk (written and flushed between ticks).
    keep_in_memory : bool
        Keep the recorded rows in the result (``RunResult.recording``).
    raise_on_stop : bool
        Raise :class:`~dsmotion.errors.SafetyStop` after a safety stop.
    max_stop_time : float
        Longest ramp to zero [s].
    collision_stop : bool
        Stop the arm (``"collision"``) when MuJoCo reports a contact of a robot geom — with
        another link (self-collision; MuJoCo already ignores parent–child pairs), the floor or
        any other geom of the scene.  Checked every tick on the state the sensors read (one
        integer read while there is no contact), during the ramp to zero too: a contact while
        stopping is recorded as a ``collision`` event (and turns a normal end into a
        ``collision`` safety stop).
    rt_priority : int or None
        Real-time runs only: run the loop thread under ``SCHED_FIFO`` with this priority (1–99;
        Linux, needs the permission — as libfranka asks for a real-time kernel and priority).  Not
        applied is reported as an event, not an error.
    cpu : int or None
        Real-time runs only: pin the process to this CPU during the run.
    """

    soft_start: bool = True
    soft_start_params: tuple[float, float, float] = (1.0, 10.0, 0.5)
    speed: float | None = None
    brake_radius: float = 0.05
    max_cartesian_speed: float = 1.0
    lowpass_cutoff: float | None = 100.0
    rate_limit: bool = True
    limiter_side: str = "robot"
    limit_scale: float = 0.98
    damping: float = 1e-2
    orientation_gain: float = 5.0
    posture_gain: float = 1.0
    limit_margin: float = 0.2
    limit_gain: float = 1.0
    workspace_lo: tuple[float, float, float] = (-0.3, -0.85, 0.03)
    workspace_hi: tuple[float, float, float] = (0.95, 0.85, 1.2)
    reach_center: tuple[float, float, float] = (0.0, 0.0, 0.333)
    reach: float = 0.95
    joint_margin: float = 0.02
    goal_tolerance: float = 0.002
    stop_at_goal: bool = True
    settle_time: float = 0.05
    budget: float = 0.001
    max_consecutive_misses: int = 20
    spin: float = 1e-3
    rt_min_sleep: float = 1e-4
    reflex_check: bool | None = None
    record: Any = None
    flush_every: int = 250
    keep_in_memory: bool = True
    raise_on_stop: bool = False
    max_stop_time: float = 2.0
    rt_priority: int | None = None
    cpu: int | None = None
    collision_stop: bool = True
    max_model_speed: float = 100.0
    inertia_feedforward: bool = True
    stop_margin: float = 0.005

    def __post_init__(self) -> None:
        if self.limiter_side not in ("robot", "pc"):
            raise InvalidParameterError(f"invalid parameter `limiter_side`: {self.limiter_side!r} (expected 'robot' or 'pc')")
        for name in ("max_cartesian_speed", "goal_tolerance", "budget", "reach", "max_stop_time", "brake_radius"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0) and not (name == "brake_radius" and v == 0):
                raise InvalidParameterError(f"invalid parameter `{name}`: {v!r} (need a positive finite number)")
        for name in ("settle_time", "spin", "joint_margin", "rt_min_sleep", "stop_margin"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InvalidParameterError(f"invalid parameter `{name}`: {v!r} (need a finite number >= 0)")
        v = self.max_model_speed
        if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 < v <= 1e100):
            raise InvalidParameterError(f"invalid parameter `max_model_speed`: {v!r} "
                                        "(need 0 < max_model_speed <= 1e100 m/s)")
        if not (0 < self.limit_scale <= 1):
            raise InvalidParameterError(f"invalid parameter `limit_scale`: {self.limit_scale!r} (need 0 < limit_scale <= 1)")
        if self.lowpass_cutoff is not None and not (math.isfinite(self.lowpass_cutoff) and self.lowpass_cutoff > 0):
            raise InvalidParameterError(f"invalid parameter `lowpass_cutoff`: {self.lowpass_cutoff!r}")
        if self.speed is not None and not (math.isfinite(self.speed) and self.speed > 0):
            raise InvalidParameterError(f"invalid parameter `speed`: {self.speed!r} (need a positive speed in m/s)")
        if len(self.soft_start_params) != 3 or not all(math.isfinite(p) and p > 0 for p in self.soft_start_params):
            raise InvalidParameterError(f"invalid parameter `soft_start_params`: {self.soft_start_params!r} (need positive (m, k, t0))")
        if not (isinstance(self.flush_every, int) and self.flush_every >= 1):
            raise InvalidParameterError(f"invalid parameter `flush_every`: {self.flush_every!r} (need an int >= 1)")
        if self.rt_priority is not None and not (isinstance(self.rt_priority, int) and 1 <= self.rt_priority <= 99):
            raise InvalidParameterError(f"invalid parameter `rt_priority`: {self.rt_priority!r} (need an int in 1..99)")
        if self.cpu is not None and not (isinstance(self.cpu, int) and self.cpu >= 0):
            raise InvalidParameterError(f"invalid parameter `cpu`: {self.cpu!r} (need a CPU index >= 0)")
        if not (isinstance(self.max_consecutive_misses, int) and self.max_consecutive_misses >= 1):
            raise InvalidParameterError(f"invalid parameter `max_consecutive_misses`: {self.max_consecutive_misses!r}")
        lo, hi = np.asarray(self.workspace_lo, float), np.asarray(self.workspace_hi, float)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(lo < hi):
            raise InvalidParameterError("invalid parameter `workspace_lo`/`workspace_hi`: need 3 values each with lo < hi")
        if not (2 * self.stop_margin < float(np.min(hi - lo)) and self.stop_margin < self.reach):
            raise InvalidParameterError(f"invalid parameter `stop_margin`: {self.stop_margin!r} "
                                        "(need 2·stop_margin below the workspace box's smallest "
                                        "side and stop_margin < reach)")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["record"] = None if self.record is None else str(self.record)
        return d


# --------------------------------------------------------------------------------------------
# recording
# --------------------------------------------------------------------------------------------
class Recorder:
    r"""Streams a run to disk so that an interrupted run keeps what it recorded.

    File layout (``.dsrec``)::

        8 bytes   magic  b"DSMREC01"
        4 bytes   header length H, little-endian uint32
        H bytes   header, UTF-8 JSON: {"columns": [...], "dtype": "<f8", "n_columns": C,
                  "dt": ..., "metadata": {...}}
        then      rows of C little-endian float64 values, appended in chunks of ``flush_every``
                  rows; each chunk is written and flushed between ticks

    Events (start, stops, misses in a row, end, with the tick and the reason) go to the sidecar
    ``<file>.events.jsonl``, one JSON object a line, written and flushed when they happen.  A run
    killed mid-way leaves a valid file with every completed chunk; :func:`load_recording` drops a
    trailing partial row.
    """

    def __init__(self, path: Any, columns: tuple[str, ...] = COLUMNS, dt: float = 0.001, metadata: dict | None = None) -> None:
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f = open(self.path, "wb")
            self._ev = open(self.events_path(self.path), "w", encoding="utf-8")
        except OSError as e:
            raise InvalidParameterError(f"invalid parameter `record`: cannot write {str(self.path)!r} ({e})") from None
        header = {
            "columns": list(columns),
            "dtype": "<f8",
            "n_columns": len(columns),
            "dt": dt,
            "metadata": metadata or {},
        }
        hb = json.dumps(header, default=_json_default).encode("utf-8")
        self._f.write(_MAGIC + len(hb).to_bytes(4, "little") + hb)
        self._f.flush()
        self.n_rows = 0
        self.n_columns = len(columns)

    @staticmethod
    def events_path(path: Any) -> Path:
        p = Path(path)
        return p.with_name(p.name + ".events.jsonl")

    def write_rows(self, rows: np.ndarray) -> None:
        """Append rows (n, C) and flush."""
        a = np.ascontiguousarray(rows, dtype="<f8")
        self._f.write(memoryview(a).cast("B"))
        self._f.flush()
        self.n_rows += a.shape[0]

    def event(self, ev: dict[str, Any]) -> None:
        """Append one event and flush."""
        self._ev.write(json.dumps(ev, default=_json_default) + "\n")
        self._ev.flush()

    def close(self) -> None:
        for f in (self._f, self._ev):
            try:
                f.flush()
                os.fsync(f.fileno())
            except (OSError, ValueError):
                pass
            f.close()


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


@dataclass
class Recording:
    """A recorded run: ``data`` (T, C) with ``columns``; named blocks as properties."""

    data: np.ndarray
    columns: tuple[str, ...] = COLUMNS
    header: dict[str, Any] = field(default_factory=dict)
    events: list[dict[str, Any]] = field(default_factory=list)
    truncated: bool = False

    def col(self, name: str) -> np.ndarray:
        """One column by name."""
        try:
            return self.data[:, self.columns.index(name)]
        except ValueError:
            raise InvalidInputError(f"no column {name!r}; columns: {', '.join(self.columns)}") from None

    def block(self, name: str, n: int = 7) -> np.ndarray:
        """Columns ``name1..name<n>`` as (T, n)."""
        i = self.columns.index(f"{name}1")
        return self.data[:, i:i + n]

    def __len__(self) -> int:
        return int(self.data.shape[0])

    t = property(lambda self: self.col("t"))
    q = property(lambda self: self.block("q"))
    qd = property(lambda self: self.block("qd"))
    qd_ik = property(lambda self: self.block("qd_ik"))
    qd_lp = property(lambda self: self.block("qd_lp"))
    qd_cmd = property(lambda self: self.block("qd_cmd"))
    q_des = property(lambda self: self.block("q_des"))
    tau = property(lambda self: self.block("tau"))
    flags = property(lambda self: self.col("flags").astype(np.int64))

    @property
    def tcp(self) -> np.ndarray:
        """TCP positions (T, 3)."""
        i = self.columns.index("x")
        return self.data[:, i:i + 3]

    @property
    def task_velocity(self) -> np.ndarray:
        """(T, 6): DS linear velocity and orientation-hold angular velocity."""
        i = self.columns.index("vx")
        return self.data[:, i:i + 6]

    @property
    def orientation_error(self) -> np.ndarray:
        """log(R_d Rᵀ) (T, 3)."""
        i = self.columns.index("ox")
        return self.data[:, i:i + 3]

    def tcp_rotations(self) -> np.ndarray:
        """TCP rotation matrices (T, 3, 3), R = exp(o)ᵀ R_d, from the recorded orientation error
        o = log(R_d Rᵀ) and the held orientation R_d of the header (``metadata.R_desired``)."""
        Rd = np.asarray(self.header.get("metadata", {}).get("R_desired", np.eye(3)), dtype=float).reshape(3, 3)
        O = self.orientation_error
        out = np.empty((len(O), 3, 3))
        for i, o in enumerate(O):
            out[i] = pin.exp3(o).T @ Rd
        return out

    def timing(self) -> dict[str, float]:
        """:func:`timing_summary` of the recorded ticks."""
        return timing_summary(self.data[:, _C["lateness_us"]], self.data[:, _C["controller_us"]],
                              self.data[:, _C["smoothing_us"]], self.data[:, _C["physics_us"]], self.flags,
                              budget_us=1e6 * float(self.header.get("metadata", {}).get("budget", 1e-3)))

    def to_csv(self, path: Any) -> None:
        """Write the rows as CSV with a header line of column names."""
        np.savetxt(path, self.data, delimiter=",", header=",".join(self.columns), comments="", fmt="%.10g")


def load_recording(path: Any) -> Recording:
    """Read a ``.dsrec`` file (and its events sidecar if present).

    Raises
    ------
    ModelFileError
        Missing file, wrong magic, or an unreadable header.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise ModelFileError(f"cannot read recording {str(p)!r}: {e}") from None
    if raw[:8] != _MAGIC or len(raw) < 12:
        raise ModelFileError(f"{str(p)!r} is not a dsmotion recording (bad magic)")
    hl = int.from_bytes(raw[8:12], "little")
    try:
        header = json.loads(raw[12:12 + hl].decode("utf-8"))
        cols = tuple(header["columns"])
    except (ValueError, KeyError, UnicodeDecodeError) as e:
        raise ModelFileError(f"{str(p)!r}: unreadable header ({e})") from None
    body = raw[12 + hl:]
    rb = 8 * len(cols)
    n = len(body) // rb
    data = np.frombuffer(body[: n * rb], dtype="<f8").reshape(n, len(cols)).copy()
    events: list[dict[str, Any]] = []
    ep = Recorder.events_path(p)
    if ep.is_file():
        for line in ep.read_text(encoding="utf-8").splitlines():
            line = line.strip()
            if line:
                try:
                    events.append(json.loads(line))
                except ValueError:
                    break  # a partially written last line
    return Recording(data=data, columns=cols, header=header, events=events, truncated=len(body) % rb != 0)


def timing_summary(lateness_us: Any, controller_us: Any, smoothing_us: Any, physics_us: Any, flags: Any = None,
                   budget_us: float = 1000.0) -> dict[str, float]:
    """Median / p99 / max of the per-tick times [µs] and the deadline-miss counts.

    ``compute`` = controller + smoothing (everything but the physics); ``total`` adds the physics.
    A deadline miss is a tick whose command was ready later than ``budget_us`` after its deadline
    (lateness + controller time).
    """
    L = np.asarray(lateness_us, float)
    C = np.asarray(controller_us, float)
    S = np.asarray(smoothing_us, float)
    P = np.asarray(physics_us, float)
    out: dict[str, float] = {"n_ticks": int(L.shape[0])}
    if L.shape[0] == 0:
        return out
    for name, a in (("controller", C), ("smoothing", S), ("compute", C + S), ("physics", P), ("total", C + S + P),
                    ("lateness", L)):
        out[f"{name}_median_us"] = float(np.median(a))
        out[f"{name}_p99_us"] = float(np.percentile(a, 99))
        out[f"{name}_max_us"] = float(a.max())
    miss = (L + C) > budget_us
    out["deadline_misses"] = int(miss.sum())
    out["deadline_miss_fraction"] = float(miss.mean())
    if flags is not None:
        F = np.asarray(flags).astype(np.int64)
        out["late_commands"] = int(((F & FLAG_LATE) != 0).sum())
        out["dropped_commands"] = int(((F & FLAG_DROPPED) != 0).sum())
        out["delayed_ticks"] = int(((F & FLAG_DELAYED) != 0).sum())
    return out


# --------------------------------------------------------------------------------------------
# result
# --------------------------------------------------------------------------------------------
@dataclass
class RunResult:
    """What a run did.

    Attributes
    ----------
    stop_reason : str
        ``"goal_reached"`` or ``"duration"`` (normal ends), ``"finished_early"`` (``finish()``
        called mid-run), or a safety reason (:data:`SAFETY_REASONS`): ``"nan_command"`` (a
        non-finite model velocity or joint command), ``"command_too_large"`` (‖f(x)‖ above
        ``max_model_speed``), ``"model_error"`` (the model raised), ``"tick_error"`` (any other
        exception in a tick), ``"workspace_limit"`` (the TCP, or where it would stop, is outside
        the workspace), ``"joint_limit"``, ``"limit_violation"`` (reflex),
        ``"communication_constraints_violation"`` (too many late commands in a row),
        ``"collision"`` (a MuJoCo contact: the arm touched itself, the floor or an obstacle).
        All but ``"finished_early"`` end with the ramp to zero; see ``docs/robot.md`` §4 for
        what each guarantees.
    safety_stop : bool
    stop_detail : str
    reached_goal : bool
        ‖x − x*‖ ≤ goal_tolerance at the end.
    final_distance : float
        ‖x − x*‖ at the end [m].
    n_ticks : int
    sim_time : float
        Simulated seconds.
    wall_time : float
    realtime : bool
    timing : dict
        :func:`timing_summary`.
    limits : dict
        :func:`~dsmotion.robot.limits.limit_statistics` of the executed command (``qd_cmd``).
    events : list of dict
    recording : Recording or None
    record_path : str or None
    exception : Exception or None
        For ``"model_error"``, ``"tick_error"`` and a ``"nan_command"`` raised by the model: the
        exception caught in the tick (``SafetyStop`` with ``raise_on_stop`` chains it).
    """

    stop_reason: str
    safety_stop: bool
    stop_detail: str
    reached_goal: bool
    final_distance: float
    n_ticks: int
    sim_time: float
    wall_time: float
    realtime: bool
    timing: dict[str, Any]
    limits: dict[str, Any]
    events: list[dict[str, Any]]
    recording: Recording | None = None
    record_path: str | None = None
    exception: BaseException | None = None

    def summary(self) -> dict[str, Any]:
        """A JSON-able dict without the arrays."""
        return {
            "stop_reason": self.stop_reason,
            "safety_stop": self.safety_stop,
            "stop_detail": self.stop_detail,
            "reached_goal": self.reached_goal,
            "final_distance": self.final_distance,
            "n_ticks": self.n_ticks,
            "sim_time": self.sim_time,
            "wall_time": self.wall_time,
            "realtime": self.realtime,
            "timing": self.timing,
            "limits": self.limits,
            "events": self.events,
            "record_path": self.record_path,
            "exception": (None if self.exception is None
                          else f"{type(self.exception).__name__}: {self.exception}"),
        }


#: Stop reasons of a safety stop (``RunResult.safety_stop`` is True).
SAFETY_REASONS = ("nan_command", "command_too_large", "model_error", "tick_error",
                  "workspace_limit", "joint_limit", "limit_violation",
                  "communication_constraints_violation", "collision")


# --------------------------------------------------------------------------------------------
# the loop
# --------------------------------------------------------------------------------------------
class _Reference:
    """Adapter: a time-varying Cartesian velocity source ``fn(t, x, out)`` (teacher paths)."""

    def __init__(self, fn: Callable[[float, np.ndarray, np.ndarray], None], goal: Any) -> None:
        self.fn = fn
        self.goal = np.asarray(goal, dtype=float)
        self.dim = 3


def _inertia_feedforward(m: Any, d: Any, va: int, dt: float,
                         v0: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """The servo's inertia feed-forward τ_ff = M(q) q̈_c, q̈_c = (q̇_c,k − q̇_c,k−1)/Δt.

    Without it the PD servo tracks a change of the commanded acceleration only through a
    tracking error, and the coupling of the joints through M(q) showed as measured
    accelerations up to 1.6× the limit of joint 2 while the command stayed at 0.98× (the
    Panda's own joint controller is model-based).  ``ff(v)`` returns the arm rows of
    M(q) (v − v_prev)/Δt (a view; MuJoCo's ``mj_mulM`` with the inertia of the last step) and
    remembers v; ``ff.prev`` is that state.
    """
    prev = np.array(v0, dtype=np.float64)
    acc = np.zeros(m.nv)
    res = np.zeros(m.nv)
    arm = slice(va, va + 7)
    acc_arm = acc[arm]
    res_arm = res[arm]
    inv_dt = 1.0 / dt
    mul_m, sub, mul = mujoco.mj_mulM, np.subtract, np.multiply

    def ff(v: np.ndarray) -> np.ndarray:
        sub(v, prev, acc_arm)
        mul(acc_arm, inv_dt, acc_arm)
        prev[:] = v
        mul_m(m, d, res, acc)
        return res_arm

    ff.prev = prev  # type: ignore[attr-defined]
    return ff


def _stop_predictor(kin: PandaKinematics, cmd_lim: PandaLimits, dt: float,
                    c: LoopConfig) -> Callable[..., str]:
    r"""Where the TCP would come to rest if the ramp to zero began now.

    The ramp (:meth:`ControlLoop` safety stop) scales the executed joint velocity v by a scalar
    s: 1 → 0 whose rate is at most ṡ = minᵢ Aᵢ/|vᵢ| and whose curvature is at most
    s̈ = minᵢ Jᵢ/|vᵢ| (A, J: the commanded limits).  Its rate profile is a trapezoid, so
    ∫s dt = 1/(2ṡ) + ṡ/(2s̈) ≤ maxᵢ |vᵢ|/(2Aᵢ) + maxᵢ Aᵢ/(2Jᵢ); the servo reference
    then ends at q_d + λ v with λ that bound plus 1.5 maxᵢ Aᵢ/Jᵢ + Δt (the limiter
    unwinding a current acceleration, and the tick).  The returned function
    ``f(q_d, v, x0, x1, x2)`` (x: the TCP now) does the forward kinematics of that configuration
    and returns "" when the TCP would stop inside the workspace box and reach sphere shrunk by
    ``c.stop_margin``, else a description.

    The prediction (≈ 4 µs) is skipped while the TCP is farther from that boundary than
    2 u λ_max + 2 cm, u its speed over the last tick and λ_max the bound above at the velocity
    limits: the ramp moves it by at most 0.73 u λ_max in the runs measured (the joint velocity
    is scaled down along its direction, so the TCP speed does not grow while braking); the 2 cm
    cover the servo's tracking offset.  The first call always predicts.
    """
    pm, fid = kin.model, kin.frame_id
    pdata = pm.createData()
    inv_a = 1.0 / cmd_lim.acceleration
    lag = float(2.0 * np.max(cmd_lim.acceleration / cmd_lim.jerk)) + dt
    qs = np.zeros(7)
    tmp = np.zeros(7)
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
        room = min(x0 - lo0, hi0 - x0, x1 - lo1, hi1 - x1, x2 - lo2, hi2 - x2,
                   reach_m - sqrt(r0 * r0 + r1 * r1 + r2 * r2))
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
        return (f"the TCP would stop at {[round(p0, 4), round(p1, 4), round(p2, 4)]} {where} "
                f"(less than stop_margin = {mg} m inside; ramp of {lam:.3f} s from the current "
                "speed)")

    return stop_exit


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
        Instead of ``model``: ``reference(t, x, out)`` writes a Cartesian velocity (3,) for time t and
        position x (a teacher path; see :mod:`dsmotion.robot.demos`).  ``goal`` is then required.

    Examples
    --------
    >>> panda = build_panda()                                          # doctest: +SKIP
    >>> ds = dsmotion.LinearDS(-2 * np.eye(3), [0.45, 0.1, 0.35])       # doctest: +SKIP
    >>> res = ControlLoop(panda, ds).run(duration=5.0)                  # doctest: +SKIP
    >>> res.stop_reason, res.final_distance                             # doctest: +SKIP
    """

    def __init__(self, panda: Any, model: Any = None, config: LoopConfig | None = None, faults: FaultConfig | None = None,
                 goal: Any = None, reference: Callable | None = None) -> None:
        self.panda = panda
        self.config = config if config is not None else LoopConfig()
        self.faults = faults if faults is not None else FaultConfig()
        if not isinstance(self.config, LoopConfig):
            raise InvalidParameterError(f"invalid parameter `config`: expected a LoopConfig, got {type(config).__name__}")
        if not isinstance(self.faults, FaultConfig):
            raise InvalidParameterError(f"invalid parameter `faults`: expected a FaultConfig, got {type(faults).__name__}")
        if (model is None) == (reference is None):
            raise InvalidParameterError("invalid parameter `model`: give exactly one of `model` and `reference`")
        if reference is not None:
            if goal is None:
                raise InvalidParameterError("invalid parameter `goal`: required with `reference`")
            model = _Reference(reference, goal)
        else:
            if not (hasattr(model, "velocity_into") or hasattr(model, "velocity")):
                raise InvalidParameterError(f"invalid parameter `model`: {type(model).__name__} has no velocity(x)")
            dim = getattr(model, "dim", 3)
            if dim != 3:
                raise InvalidParameterError(f"invalid parameter `model`: the loop needs a 3-D model of the TCP position, got dim = {dim}")
            if self.config.speed is not None:
                import dsmotion

                if not isinstance(model, dsmotion.DynamicalSystem):
                    raise InvalidParameterError("invalid parameter `speed`: speed modulation needs a core model (dsmotion.DynamicalSystem)")
                model = dsmotion.SpeedModulatedDS(model, float(self.config.speed), brake_radius=float(self.config.brake_radius))
        g = goal if goal is not None else getattr(model, "goal", None)
        if g is None:
            raise InvalidParameterError("invalid parameter `goal`: the model has no goal; pass one")
        g = np.asarray(g, dtype=np.float64).reshape(-1)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise InvalidParameterError(f"invalid parameter `goal`: need 3 finite numbers, got {goal!r}")
        self.model = model
        self.goal = g
        c = self.config
        self.kin = PandaKinematics(panda)
        lim: PandaLimits = panda.limits
        self.limits = lim
        cmd_lim = lim.scaled(c.limit_scale)
        self.ik = DifferentialIK(cmd_lim, damping=c.damping, orientation_gain=c.orientation_gain, posture_gain=c.posture_gain,
                                 limit_margin=c.limit_margin, limit_gain=c.limit_gain)
        self.dt = panda.dt
        self.limiter = RateLimiter.from_limits(cmd_lim, self.dt)
        self.lowpass = LowPassFilter(c.lowpass_cutoff, self.dt) if c.lowpass_cutoff is not None else None
        self.data, _ = panda.new_data()
        self._started = False

    # ---------------------------------------------------------------- public API
    def run(self, duration: float, realtime: bool = False, q0: Any = None, qd0: Any = None) -> RunResult:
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
        tick = self._tick
        n_max = self._n_max
        pc = time.perf_counter_ns
        period = self._period_ns
        spin = int(self.config.spin * 1e9)
        gc_was = gc.isenabled()
        sched = self._enter_realtime() if realtime else None
        if sched is not None and sched[0] is not None and spin > period - int(self.config.rt_min_sleep * 1e9):
            spin = max(0, period - int(self.config.rt_min_sleep * 1e9))
            self._event("scheduler", f"spin capped at {spin * 1e-3:.0f} µs under SCHED_FIFO (rt_min_sleep)")
        if realtime:
            gc.collect()  # a full collection can take 0.1 s: only where pauses matter
        gc.disable()
        interrupted = False
        try:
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
                except Exception as e:  # noqa: BLE001 - any fault in a tick ends in the safe stop
                    more = self._recover(k, dl, e)
                if not more:
                    break
                k += 1
                if self._pending:
                    self._service_safely()
        except KeyboardInterrupt:
            interrupted = True
            self._event("interrupted", "KeyboardInterrupt")
            raise
        finally:
            if gc_was:
                gc.enable()
            if sched is not None:
                self._leave_realtime(sched)
            if interrupted:
                self._close_files()
        return self.finish()

    def start(self, duration: float, q0: Any = None, qd0: Any = None, realtime: bool = False) -> None:
        """Prepare a run (state, buffers, fault draws, recorder); then call :meth:`step` per tick and
        :meth:`finish` (or use :meth:`run`)."""
        if not (isinstance(duration, (int, float)) and not isinstance(duration, bool)
                and math.isfinite(duration) and 0 < duration <= MAX_DURATION):
            raise InvalidParameterError(f"invalid parameter `duration`: {duration!r} (need a "
                                        f"number of seconds in (0, {MAX_DURATION:g}], "
                                        "MAX_DURATION)")
        c = self.config
        panda = self.panda
        q0 = panda.q_home.copy() if q0 is None else panda.check_q(q0, "q0")
        qd0 = np.zeros(7) if qd0 is None else panda.check_q(qd0, "qd0")
        lim = self.limits
        if np.any(q0 < lim.q_min) or np.any(q0 > lim.q_max):
            raise InvalidInputError(f"q0 is outside the joint range: {q0.tolist()}")
        self._realtime = bool(realtime)
        d = self.data
        mujoco.mj_resetData(panda.mj_model, d)
        panda.set_state(d, q0, qd0)
        p0, R0 = self.kin.fk(q0)
        self.ik.set_orientation(R0)
        self.ik.set_posture(q0)
        self.limiter.reset(qd0)
        if self.lowpass is not None:
            self.lowpass.reset(qd0)
        n = int(round(duration / self.dt))
        n_stop = int(math.ceil(c.max_stop_time / self.dt))
        self._n = n
        self._n_max = n + n_stop
        self._period_ns = int(round(self.dt * 1e9))
        f = self.faults
        # fault draws: three streams of the seed, refilled a chunk of ticks at a time (between
        # ticks), so that memory does not grow with the duration
        streams = np.random.SeedSequence(f.seed).spawn(3)
        rngs = [np.random.default_rng(s) for s in streams]
        self._rng_drop, self._rng_delay, self._noise_rng = rngs
        self._noise_chunk = nch = int(c.flush_every) * max(1, 4096 // int(c.flush_every))
        self._drop = np.zeros(nch, dtype=bool) if f.drop_rate > 0 else None
        self._delay = np.zeros(nch, dtype=bool) if f.delay_rate > 0 and f.delay > 0 else None
        self._noise_q = np.zeros((nch, 7))
        self._noise_qd = np.zeros((nch, 7))
        self._refill_noise()
        # recording
        self._chunk = int(c.flush_every)
        self._chunks: list[np.ndarray] = []
        self._buf = np.zeros((self._chunk, len(COLUMNS)))
        self._pending = False
        self._events: list[dict[str, Any]] = []
        meta = {
            "panda": panda.info(),
            "config": c.to_dict(),
            "faults": asdict(f),
            "goal": self.goal.tolist(),
            "q0": q0.tolist(),
            "R_desired": R0.tolist(),
            "model_kind": getattr(self.model, "kind", type(self.model).__name__),
            "realtime": bool(realtime),
            "budget": c.budget,
            "limits": lim.to_dict(),
        }
        self._meta = meta
        self._recorder = Recorder(c.record, COLUMNS, self.dt, meta) if c.record is not None else None
        self._wall0 = time.perf_counter()
        self._t_start = time.perf_counter_ns()
        self._stop_reason = ""
        self._stop_detail = ""
        self._safety = False
        self._exception: BaseException | None = None
        self._abort: BaseException | None = None
        self._q0, self._qd0 = q0.copy(), qd0.copy()
        self._rows = 0
        self._tick = self._make_tick(q0)
        self._started = True
        self._event("start", f"q0 = {np.round(q0, 4).tolist()}, x0 = {np.round(p0, 4).tolist()}")

    def step(self) -> bool:
        """One tick in simulated time; False once the run is over."""
        if not self._started:
            raise InvalidParameterError("invalid call: start() the loop before step()")
        if self._rows >= self._n_max or self._abort is not None:
            return False
        try:
            more = self._tick(self._rows, 0)
        except Exception as e:  # noqa: BLE001 - as in run()
            more = self._recover(self._rows, 0, e)
        if self._pending:
            self._service_safely()
        return bool(more) and self._rows < self._n_max

    def finish(self) -> RunResult:
        """Close the run and return its result (raises SafetyStop with ``raise_on_stop``).

        Called before the run is over (after some :meth:`step` calls) it ends the simulation
        where it is, with ``stop_reason = "finished_early"``."""
        c = self.config
        if not self._started:
            raise InvalidParameterError("invalid call: finish() without start()")
        if self._pending:
            self._service_safely()
        if not self._stop_reason:
            # finish() called by the user before the loop ended (start/step/finish use)
            self._stop_reason = "duration" if self._rows >= self._n else "finished_early"
        i = self._rows % self._chunk
        if i:
            part = self._buf[:i].copy()
            if c.keep_in_memory:
                self._chunks.append(part)
            if self._recorder is not None:
                try:
                    self._recorder.write_rows(part)
                except (OSError, ValueError) as e:
                    self._drop_recorder(e)
        data = np.concatenate(self._chunks, axis=0) if self._chunks else np.zeros((0, len(COLUMNS)))
        x = self.kin.fk(self.data.qpos[self.panda.qpos_adr:self.panda.qpos_adr + 7].copy())[0]
        dist = float(np.linalg.norm(x - self.goal))
        wall = time.perf_counter() - self._wall0
        self._event("end", f"reason = {self._stop_reason}, distance to goal = {dist:.6g} m")
        if self._recorder is not None:
            self._recorder.close()
        header = {"columns": list(COLUMNS), "dt": self.dt, "metadata": self._meta}
        rec = Recording(data=data, header=header, events=list(self._events)) if c.keep_in_memory else None
        if data.shape[0]:
            timing = timing_summary(data[:, _C["lateness_us"]], data[:, _C["controller_us"]], data[:, _C["smoothing_us"]],
                                    data[:, _C["physics_us"]], data[:, _C["flags"]], budget_us=c.budget * 1e6)
            lims = limit_statistics(data[:, _sl("qd_cmd", 7)], self.dt, self.limits, positions=data[:, _sl("q", 7)],
                                    torques=data[:, _sl("tau", 7)])
        else:
            timing, lims = {"n_ticks": 0}, {"n_ticks": 0}
        res = RunResult(
            stop_reason=self._stop_reason,
            safety_stop=self._safety,
            stop_detail=self._stop_detail,
            reached_goal=dist <= c.goal_tolerance,
            final_distance=dist,
            n_ticks=self._rows,
            sim_time=self._rows * self.dt,
            wall_time=wall,
            realtime=self._realtime,
            timing=timing,
            limits=lims,
            events=list(self._events),
            recording=rec,
            record_path=None if c.record is None else str(c.record),
            exception=self._exception,
        )
        self._started = False
        if self._abort is not None or (self._safety and c.raise_on_stop):
            what = "the ramp to zero failed" if self._abort is not None else "the arm was stopped"
            err = SafetyStop(f"{what}: {self._stop_reason} ({self._stop_detail})")
            err.result = res  # type: ignore[attr-defined]
            raise err from (self._abort if self._abort is not None else self._exception)
        return res

    # ---------------------------------------------------------------- internals
    def _enter_realtime(self) -> tuple[Any, Any] | None:
        """Apply ``rt_priority`` (SCHED_FIFO) and ``cpu`` (affinity) for a real-time run; returns what
        to restore.  Failures (no permission, not Linux) are recorded as an event, not raised."""
        c = self.config
        old_sched = old_aff = None
        if c.cpu is not None:
            try:
                old_aff = os.sched_getaffinity(0)
                os.sched_setaffinity(0, {int(c.cpu)})
                self._event("scheduler", f"pinned to CPU {c.cpu}")
            except (AttributeError, OSError, ValueError) as e:
                self._event("scheduler", f"could not pin to CPU {c.cpu}: {e}")
        if c.rt_priority is not None:
            try:
                old_sched = (os.sched_getscheduler(0), os.sched_getparam(0))
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(c.rt_priority)))
                self._event("scheduler", f"SCHED_FIFO priority {c.rt_priority}")
            except (AttributeError, OSError, ValueError) as e:
                old_sched = None
                self._event("scheduler", f"could not set SCHED_FIFO priority {c.rt_priority}: {e}")
        return (old_sched, old_aff)

    def _leave_realtime(self, saved: tuple[Any, Any]) -> None:
        old_sched, old_aff = saved
        try:
            if old_sched is not None:
                os.sched_setscheduler(0, old_sched[0], old_sched[1])
            if old_aff is not None:
                os.sched_setaffinity(0, old_aff)
        except (AttributeError, OSError, ValueError):
            pass

    def _event(self, kind: str, detail: str = "", tick: int | None = None) -> None:
        k = self._rows if tick is None else tick
        ev = {"tick": int(k), "t": round(k * self.dt, 6), "event": kind, "detail": detail}
        self._events.append(ev)
        if getattr(self, "_recorder", None) is not None:
            try:
                self._recorder.event(ev)
            except (OSError, ValueError) as e:  # the disk, not the arm: keep running, in memory
                self._drop_recorder(e)

    def _close_files(self) -> None:
        if self._pending:
            self._service()
        i = self._rows % self._chunk
        if self._recorder is not None:
            if i:
                self._recorder.write_rows(self._buf[:i])
            self._recorder.close()
            self._recorder = None

    def _refill_noise(self) -> None:
        """Draw the next chunk of faults: drops, delays and sensor noise (independent streams)."""
        f = self.faults
        if self._drop is not None:
            np.less(self._rng_drop.random(self._drop.shape[0]), f.drop_rate, out=self._drop)
        if self._delay is not None:
            np.less(self._rng_delay.random(self._delay.shape[0]), f.delay_rate, out=self._delay)
        if f.sensor_noise_q > 0:
            self._noise_q[:] = self._noise_rng.normal(0.0, f.sensor_noise_q, self._noise_q.shape)
        if f.sensor_noise_qd > 0:
            self._noise_qd[:] = self._noise_rng.normal(0.0, f.sensor_noise_qd, self._noise_qd.shape)

    def _service(self) -> None:
        """Between ticks: hand a full chunk to the recorder, refill the noise draws."""
        self._pending = False
        full = self._buf
        if self.config.keep_in_memory:
            self._chunks.append(full)
            self._buf = np.zeros_like(full)
            self._rebind_buf(self._buf)
        if self._rows % self._noise_chunk == 0:
            self._refill_noise()
        if self._recorder is not None:
            self._recorder.write_rows(full)

    # ---------------------------------------------------------------- faults in a tick
    def _drop_recorder(self, exc: BaseException) -> None:
        """The recording file failed (disk full, closed): close it and go on in memory."""
        rec, self._recorder = self._recorder, None
        try:
            rec.close()
        except (OSError, ValueError):
            pass
        self._events.append({"tick": int(self._rows), "t": round(self._rows * self.dt, 6),
                             "event": "recording_error", "detail": f"{type(exc).__name__}: {exc}"})

    def _service_safely(self) -> None:
        """:meth:`_service`; a failure there (the recorder) stops the arm (``tick_error``)."""
        try:
            self._service()
        except Exception as e:  # noqa: BLE001
            if self._recorder is not None:
                self._drop_recorder(e)
            if self._exception is None:
                self._exception = e
            self._trigger("tick_error", f"recording failed: {type(e).__name__}: {e}", True,
                          self._rows)

    def _model_fault(self, exc: BaseException, k: int, x: np.ndarray) -> None:
        """The model raised in tick ``k`` at the TCP position ``x``: stop the arm.  A core model
        raises :class:`InvalidInputError` at a finite point only when its velocity is not finite
        there (e.g. it overflows): that is ``nan_command``; anything else is ``model_error``."""
        self._exception = exc
        core = hasattr(self.model, "velocity_into") and not isinstance(self.model, _Reference)
        reason = "nan_command" if core and isinstance(exc, InvalidInputError) else "model_error"
        self._trigger(reason, f"{type(exc).__name__} from the model at t = {k * self.dt:.3f} s, "
                              f"x = {np.round(x, 4).tolist()}: {exc}", True, k)

    def _bad_velocity(self, v: np.ndarray, k: int) -> None:
        """The model velocity ``v`` of tick ``k`` is non-finite or above ``max_model_speed``."""
        vals = v.tolist()
        t = k * self.dt
        if not all(math.isfinite(a) for a in vals):
            self._trigger("nan_command", f"non-finite DS velocity {vals} at t = {t:.3f} s", True, k)
        else:
            speed = math.hypot(*vals)  # overflow-safe norm
            self._trigger("command_too_large", f"model speed {speed:.4g} m/s > max_model_speed = "
                          f"{self.config.max_model_speed:g} m/s at t = {t:.3f} s", True, k)

    def _ramp_contact(self, k: int, detail: str) -> None:
        """A contact during the ramp to zero: a ``collision`` event; a normal end becomes a
        ``collision`` safety stop, a safety stop keeps its reason and gets the detail."""
        self._state["contact"] = True
        was = self._stop_reason
        self._event("collision", f"during the ramp to zero ({was}): {detail}", tick=k)
        if not self._safety:
            self._stop_reason, self._safety = "collision", True
            self._stop_detail = (f"{detail} (during the ramp to zero after {was}: "
                                 f"{self._stop_detail})")
        else:
            self._stop_detail += f"; then, during the ramp, {detail}"

    def _committed_row(self, j: int) -> np.ndarray:
        """Row ``j`` of the recording, for j within the last two rows before the current tick."""
        c = self._chunk
        if j >= (self._rows // c) * c or not self.config.keep_in_memory:
            return self._buf[j % c]  # current chunk, or a reused buffer not yet overwritten there
        return self._chunks[-1][j % c]

    def _restore_executed(self, k: int) -> None:
        """Put the limiter, the servo reference and the reflex state back to what was executed
        up to tick k − 1 (an exception may have left tick k half done)."""
        qc, qdes = _sl("qd_cmd", 7), _sl("q_des", 7)
        v_prev = self._qd0
        if k >= 1:
            r1 = self._committed_row(k - 1)
            v, q_des = r1[qc].copy(), r1[qdes].copy()
            if k >= 2:
                v_prev = self._committed_row(k - 2)[qc]
        else:
            v, q_des = self._qd0.copy(), self._q0.copy()
        a = (v - v_prev) / self.dt if k >= 1 else np.zeros(7)
        self.limiter.reset(v, a)
        self._row[qc] = v
        self._row[qdes] = q_des
        prev_v, prev_a = self._exec_prev
        prev_v[:] = self.limiter.velocity
        prev_a[:] = self.limiter.acceleration
        if self._ff is not None:
            self._ff.prev[:] = v  # the command of the last executed tick

    def _recover(self, k: int, deadline: int, exc: BaseException) -> bool:
        """An exception escaped tick ``k``: start the safety stop (``tick_error``) and run the
        tick again, now braking.  If the tick fails while braking, the run is aborted (an
        ``abort`` event; :meth:`finish` raises :class:`SafetyStop` chaining the exception)."""
        if self._exception is None:
            self._exception = exc
        if self._state["stopping"]:
            return self._abort_run(k, exc)
        self._restore_executed(k)
        self._trigger("tick_error", f"{type(exc).__name__} at t = {k * self.dt:.3f} s: {exc}", True,
                      k)
        try:
            return bool(self._tick(k, deadline))
        except Exception as e:  # noqa: BLE001
            return self._abort_run(k, e)

    def _abort_run(self, k: int, exc: BaseException) -> bool:
        self._abort = exc
        if not self._stop_reason:
            self._stop_reason, self._safety = "tick_error", True
        self._stop_detail += (f"; the ramp to zero failed at t = {k * self.dt:.3f} s: "
                              f"{type(exc).__name__}: {exc}")
        self._event("abort", f"the ramp to zero could not run: {type(exc).__name__}: {exc}", tick=k)
        return False

    def _make_tick(self, q0: np.ndarray) -> Callable[[int, int], bool]:
        """Build the per-tick callback (a closure over preallocated arrays: no attribute lookups
        and no allocation beyond the few small arrays Pinocchio/eigenpy return)."""
        c = self.config
        panda = self.panda
        d = self.data
        m = panda.mj_model
        dt = self.dt
        qa, va, ca = panda.qpos_adr, panda.qvel_adr, panda.ctrl_adr
        qpos_v = d.qpos[qa:qa + 7]
        qvel_v = d.qvel[va:va + 7]
        ctrl_v = d.ctrl[ca:ca + 7]
        force_v = d.actuator_force[ca:ca + 7]
        bias_v = d.qfrc_bias[va:va + 7]
        torque_mode = panda.actuation == "torque"
        mj_step = mujoco.mj_step
        mj_step1 = mujoco.mj_step1
        mj_step2 = mujoco.mj_step2
        kin = self.kin
        pm, pdata, fid = kin.model, kin.data, kin.frame_id
        cfj = pin.computeFrameJacobian
        LWA = pin.LOCAL_WORLD_ALIGNED
        p_view = kin.position
        R_view = kin.rotation
        ik = self.ik
        ik_solve = ik.solver()
        limiter = self.limiter
        lim_step = limiter.stepper()
        lp = self.lowpass
        lp_step = lp.stepper() if lp is not None else None
        rate_limit = c.rate_limit
        robot_side = c.limiter_side == "robot"
        pc_side = not robot_side
        reflex = c.reflex_check if c.reflex_check is not None else (not robot_side or not rate_limit)
        track = reflex or not robot_side or not rate_limit  # executed state differs from the limiter's
        lim = self.limits
        model = self.model
        is_ref = isinstance(model, _Reference)
        ref_fn = model.fn if is_ref else None
        vel_into = getattr(model, "velocity_into", None)
        vel = getattr(model, "velocity", None)
        tol2 = c.goal_tolerance**2
        n_settle = max(1, int(round(c.settle_time / dt)))
        soft = c.soft_start
        ss_m, ss_k, ss_t0 = (float(v) for v in c.soft_start_params)
        vcap = float(c.max_cartesian_speed)
        vcap2 = vcap * vcap
        vbig2 = float(c.max_model_speed) ** 2
        model_fault, bad_velocity = self._model_fault, self._bad_velocity
        wlo0, wlo1, wlo2 = (float(v) for v in c.workspace_lo)
        whi0, whi1, whi2 = (float(v) for v in c.workspace_hi)
        rc0, rc1, rc2 = (float(v) for v in c.reach_center)
        goal0, goal1, goal2 = (float(v) for v in self.goal)
        stop_at_goal = bool(c.stop_at_goal)
        check_contacts = bool(c.collision_stop)
        reach2 = float(c.reach) ** 2
        qlo = lim.q_min + c.joint_margin
        qhi = lim.q_max - c.joint_margin
        inv2a = 1.0 / (2.0 * lim.acceleration * c.limit_scale)
        a_over_j = lim.acceleration / lim.jerk
        vlim_nom = lim.velocity * (1 + 1e-9)
        alim_nom = lim.acceleration * (1 + 1e-6)
        jlim_nom = lim.jerk * (1 + 1e-6)
        servo_gain = panda.servo_offset() + dt if not torque_mode else None
        kp, kv, damp = panda.kp, panda.kv, panda.damping
        tau_max = lim.torque
        neg_tau = -lim.torque
        budget_ns = int(round(c.budget * 1e9))
        max_miss = c.max_consecutive_misses
        n = self._n
        drop = self._drop
        delay = self._delay
        delay_ns = int(round(self.faults.delay * 1e9))
        noise = self.faults.sensor_noise_q > 0 or self.faults.sensor_noise_qd > 0
        nq_arr, nqd_arr = self._noise_q, self._noise_qd
        nchunk = self._noise_chunk
        realtime = self._realtime
        pc = time.perf_counter_ns
        isfinite = math.isfinite
        exp = math.exp
        sqrt = math.sqrt
        np_sub, np_mul, np_add, np_abs = np.subtract, np.multiply, np.add, np.absolute
        np_dot = np.dot
        uclip = _clip
        chunk = self._chunk

        # the row of the current tick; working vectors are views into it
        row = np.zeros(len(COLUMNS))
        q = row[_sl("q", 7)]
        qd = row[_sl("qd", 7)]
        x = row[_C["x"]:_C["x"] + 3]
        task = row[_C["vx"]:_C["vx"] + 6]
        v3 = task[:3]
        w3 = task[3:]
        qd_ik = row[_sl("qd_ik", 7)]
        qd_lp = row[_sl("qd_lp", 7)]
        qd_cmd = row[_sl("qd_cmd", 7)]
        q_des = row[_sl("q_des", 7)]
        tau = row[_sl("tau", 7)]
        oerr = row[_C["ox"]:_C["ox"] + 3]
        i_t, i_lat, i_ctl, i_smo, i_phy, i_flags = (_C[k] for k in ("t", "lateness_us", "controller_us", "smoothing_us", "physics_us", "flags"))
        q_des[:] = q0
        qd_cmd[:] = self.limiter.velocity
        qd_lp[:] = qd_cmd
        rx = np.zeros(7)  # the command the robot last received
        cand = np.zeros(7)  # the command the robot is about to execute
        pc_out = np.zeros(7)  # the PC-side smoothed command (limiter_side="pc")
        rx[:] = qd_cmd
        prev_v = qd_cmd.copy()  # reflex check state
        prev_a = np.zeros(7)
        t7 = np.zeros(7)
        u7 = np.zeros(7)
        zero7 = np.zeros(7)
        zero1 = np.zeros(1)
        stop_dir = np.zeros(7)
        cmd_lim = lim.scaled(c.limit_scale)
        stop_exit = _stop_predictor(kin, cmd_lim, dt, c)
        ff = (_inertia_feedforward(m, d, va, dt, self.limiter.velocity) if c.inertia_feedforward
              else None)
        self._ff = ff
        ff_out = d.qfrc_applied[va:va + 7]
        buf_holder = [self._buf]
        o_gain = ik.orientation_gain
        R_des = ik.R_desired
        Rerr = np.zeros((3, 3))
        log3 = pin.log3

        state: dict[str, Any] = {"stopping": False, "settle": 0, "misses": 0, "coordinated": False, "scalar": None,
                                 "brake_left": int(math.ceil(c.max_stop_time / dt)),
                                 "contact": False}
        loop = self
        self._state, self._row, self._exec_prev = state, row, (prev_v, prev_a)

        def rebind(buf: np.ndarray) -> None:
            buf_holder[0] = buf

        self._rebind_buf = rebind

        def trigger(reason: str, detail: str, safety: bool, k: int) -> None:
            if state["stopping"]:
                return
            state["stopping"] = True
            state["contact"] = state["contact"] or reason == "collision"
            loop._stop_reason = reason
            loop._stop_detail = detail
            loop._safety = safety
            # ramp from the velocity the robot executes now (its acceleration clipped to the limits)
            if track:
                limiter.reset(prev_v, prev_a)
            v0 = limiter.velocity
            if not np.all(np.isfinite(v0)):  # cannot happen through the checks above; be safe anyway
                limiter.reset()
            stop_dir[:] = v0
            if reason == "joint_limit" or not (np.abs(v0) > 0).any():
                state["coordinated"] = False  # each joint brakes as fast as the limits allow
            else:
                # keep the direction of motion: q̇ = s(t) v0 with a jerk-limited scalar s: 1 → 0 whose
                # rate and curvature bounds keep every joint inside its acceleration and jerk limits
                av = np.abs(v0)
                nz = av > 0
                sdot = float(np.min(cmd_lim.acceleration[nz] / av[nz]))
                sddot = float(np.min(cmd_lim.jerk[nz] / av[nz]))
                state["coordinated"] = True
                state["scalar"] = RateLimiter([1.0], [sdot], [sddot], dt, n=1)
                state["scalar"].reset([1.0])
            loop._event("stop" if safety else "finish", f"{reason}: {detail}", tick=k)

        self._trigger = trigger

        def brake() -> None:
            """One tick of the ramp to zero into qd_cmd."""
            if state["coordinated"]:
                sc = state["scalar"]
                sv = sc.step(zero1)[0]
                np_mul(stop_dir, sv, t7)
                lim_step(t7, qd_cmd)
            else:
                lim_step(zero7, qd_cmd)

        def violates(v: np.ndarray, k: int) -> bool:
            """The robot's backward-Euler check of a command v against the nominal limits; on a
            violation the arm is stopped (the command is not executed)."""
            np_sub(v, prev_v, t7)
            np_mul(t7, 1.0 / dt, t7)  # acceleration
            np_sub(t7, prev_a, u7)
            np_mul(u7, 1.0 / dt, u7)  # jerk
            np_abs(u7, u7)
            np_abs(t7, t7)
            if (u7 > jlim_nom).any() or (t7 > alim_nom).any() or (np_abs(v) > vlim_nom).any():
                jj = int(np.argmax(np.maximum(u7 / lim.jerk, t7 / lim.acceleration)))
                trigger("limit_violation", f"reflex: joint {jj + 1} jerk {u7[jj]:.4g} rad/s³ (limit {lim.jerk[jj]:.4g}), "
                        f"acceleration {t7[jj]:.4g} rad/s² (limit {lim.acceleration[jj]:.4g})", True, k)
                return True
            return False

        def contact_detail() -> str:
            parts = []
            for i in range(min(int(d.ncon), 3)):
                con = d.contact[i]
                b1 = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[con.geom1])) or f"body {int(m.geom_bodyid[con.geom1])}"
                b2 = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[con.geom2])) or f"body {int(m.geom_bodyid[con.geom2])}"
                parts.append(f"{b1} – {b2} (depth {max(0.0, -float(con.dist)) * 1e3:.2f} mm)")
            more = f" and {int(d.ncon) - 3} more" if d.ncon > 3 else ""
            return "contact " + ", ".join(parts) + more

        def joint_limit_detail() -> str:
            jj = int(np.argmax(np.maximum(t7 - qhi, qlo - t7)))
            return (f"joint {jj + 1} would stop at {t7[jj]:.4f} rad, range [{lim.q_min[jj]:.4f}, {lim.q_max[jj]:.4f}] "
                    f"minus {c.joint_margin} rad")

        def tick(k: int, deadline: int) -> bool:  # noqa: C901 - split up by issue 12
            t0 = pc()
            t = k * dt
            row[i_t] = t
            stopping = state["stopping"]
            flags = FLAG_STOPPING if stopping else 0
            # 1. sensors
            q[:] = qpos_v
            qd[:] = qvel_v
            j = k % nchunk
            if noise:
                np_add(q, nq_arr[j], q)
                np_add(qd, nqd_arr[j], qd)
            if d.ncon:
                flags |= FLAG_CONTACT
                if check_contacts and not stopping:
                    trigger("collision", contact_detail(), True, k)
                    stopping = True
                    flags |= FLAG_STOPPING
                elif check_contacts and not state["contact"]:
                    loop._ramp_contact(k, contact_detail())
            # 2. kinematics: J, and the TCP pose in the p_view / R_view views
            J = cfj(pm, pdata, q, fid, LWA)
            x[:] = p_view
            np_dot(R_des, R_view.T, Rerr)
            oerr[:] = log3(Rerr)
            if not stopping:
                # 3. the DS (or a teacher reference); a raise, or a velocity that is not finite or
                #    above max_model_speed, stops the arm
                try:
                    if vel_into is not None:
                        vel_into(x, v3)
                    elif is_ref:
                        ref_fn(t, x, v3)
                    else:
                        v3[:] = vel(x)
                except Exception as e:  # noqa: BLE001 - any model fault ends in the safe stop
                    model_fault(e, k, x)
                    v3[:] = 0.0
                a0, a1, a2 = v3.tolist()
                n2 = a0 * a0 + a1 * a1 + a2 * a2  # float overflow gives inf, caught next
                if not n2 <= vbig2:  # NaN, inf or too fast
                    bad_velocity(v3, k)
                    v3[:] = 0.0
                    n2 = 0.0
                s = ss_m / (1.0 + exp(ss_k * (ss_t0 - t))) if soft else 1.0
                n2 *= s * s
                if n2 > vcap2:
                    s *= vcap / sqrt(n2)
                if s != 1.0:
                    np_mul(v3, s, v3)
                # 4. IK: orientation hold + DLS with the null-space terms
                np_mul(oerr, o_gain, w3)
                ik_solve(J, q, task, qd_ik)
                # 5. safety and termination
                if not isfinite(qd_ik.dot(qd_ik)):
                    trigger("nan_command", f"non-finite command at t = {t:.3f} s (DS velocity {v3.tolist()})", True, k)
                    qd_ik[:] = 0.0
                else:
                    x0, x1, x2 = x.tolist()
                    if not (wlo0 <= x0 <= whi0 and wlo1 <= x1 <= whi1 and wlo2 <= x2 <= whi2):
                        trigger("workspace_limit", f"TCP {[round(x0, 4), round(x1, 4), round(x2, 4)]} left the workspace box", True, k)
                    else:
                        r0, r1, r2 = x0 - rc0, x1 - rc1, x2 - rc2
                        if r0 * r0 + r1 * r1 + r2 * r2 > reach2:
                            trigger("workspace_limit", f"TCP {[round(x0, 4), round(x1, 4), round(x2, 4)]} beyond the reach sphere", True, k)
                        else:  # where would the ramp to zero end if it began now?
                            why = stop_exit(q_des, qd_cmd, x0, x1, x2)
                            if why:
                                trigger("workspace_limit", why, True, k)
                    g0, g1, g2 = x0 - goal0, x1 - goal1, x2 - goal2
                    if g0 * g0 + g1 * g1 + g2 * g2 <= tol2:
                        state["settle"] += 1
                        if stop_at_goal and state["settle"] >= n_settle:
                            trigger("goal_reached", f"within {c.goal_tolerance} m of the goal for {c.settle_time} s", False, k)
                    elif state["settle"]:
                        state["settle"] = 0
                    if k >= n:
                        trigger("duration", f"{n * dt:.3f} s elapsed", False, k)
                stopping = state["stopping"]
            else:
                qd_ik[:] = 0.0
                task[:] = 0.0
            if delay is not None and delay[j]:
                flags |= FLAG_DELAYED
                if realtime:
                    te = pc() + delay_ns
                    while pc() < te:
                        pass
            # PC-side smoothing
            if pc_side and not stopping:
                if lp_step is not None:
                    lp_step(qd_ik, qd_lp)
                else:
                    qd_lp[:] = qd_ik
                if rate_limit:
                    lim_step(qd_lp, pc_out)
                else:
                    pc_out[:] = qd_lp
            t1 = pc()
            # 6. transport: dropped or late commands are replaced by the previous one
            if realtime:
                lateness = t0 - deadline
                late = (t1 - deadline) > budget_ns
            else:
                lateness = 0
                late = delay is not None and delay[j] and delay_ns > budget_ns
            if late:
                flags |= FLAG_LATE
                state["misses"] += 1
                if state["misses"] >= max_miss:
                    trigger("communication_constraints_violation", f"{state['misses']} late commands in a row", True, k)
                    stopping = True
                lost = True
            else:
                if state["misses"]:
                    state["misses"] = 0
                lost = drop is not None and drop[j] and not stopping
                if lost:
                    flags |= FLAG_DROPPED
            # 8. joint limits: where would the arm stop from its current velocity?
            #    s = q + v (|v|/(2A) + A/J)  (the braking distance, the jerk phase included)
            if not stopping:
                np_abs(qd_cmd, t7)
                np_mul(t7, inv2a, t7)
                np_add(t7, a_over_j, t7)
                np_mul(t7, qd_cmd, t7)
                np_add(t7, q, t7)
                uclip(t7, qlo, qhi, u7)
                np_sub(t7, u7, u7)
                if u7.dot(u7) > 0.0:
                    trigger("joint_limit", joint_limit_detail(), True, k)
                    stopping = True
            # 7. robot-side smoothing, or the ramp to zero
            if stopping:
                flags |= FLAG_STOPPING
                brake()
                qd_lp[:] = qd_cmd
            else:
                if robot_side:
                    if not lost:
                        rx[:] = qd_ik
                    if lp_step is not None:
                        lp_step(rx, qd_lp)
                    else:
                        qd_lp[:] = rx
                    if rate_limit and not reflex:
                        lim_step(qd_lp, qd_cmd)
                        cand_ok = True
                    elif rate_limit:
                        lim_step(qd_lp, cand)
                        cand_ok = False
                    else:
                        cand[:] = qd_lp
                        cand_ok = False
                else:
                    if not lost:
                        rx[:] = pc_out
                    cand[:] = rx
                    cand_ok = False
                if not cand_ok:
                    if reflex and violates(cand, k):
                        flags |= FLAG_STOPPING
                        brake()
                    else:
                        qd_cmd[:] = cand
            if track:
                np_sub(qd_cmd, prev_v, t7)
                np_mul(t7, 1.0 / dt, prev_a)
                prev_v[:] = qd_cmd
            # 9. servo + physics
            ts = pc()
            if torque_mode:
                np_mul(qd_cmd, dt, t7)
                np_add(q_des, t7, q_des)
                mj_step1(m, d)
                np_sub(q_des, qpos_v, t7)
                np_mul(t7, kp, t7)
                np_sub(qd_cmd, qvel_v, u7)
                np_mul(u7, kv, u7)
                np_add(t7, u7, t7)
                np_add(t7, bias_v, t7)
                np_mul(qvel_v, damp, u7)
                np_add(t7, u7, t7)
                if ff is not None:
                    np_add(t7, ff(qd_cmd), t7)
                uclip(t7, neg_tau, tau_max, ctrl_v)
                mj_step2(m, d)
            else:
                # ctrl = q_d,new + off·q̇ = q_d,old + (Δt + off)·q̇
                if ff is not None:
                    ff_out[:] = ff(qd_cmd)
                np_mul(qd_cmd, servo_gain, t7)
                np_add(q_des, t7, ctrl_v)
                np_mul(qd_cmd, dt, t7)
                np_add(q_des, t7, q_des)
                mj_step(m, d)
            t2 = pc()
            tau[:] = force_v
            row[i_lat] = lateness * 1e-3
            row[i_ctl] = (t1 - t0) * 1e-3
            row[i_smo] = (ts - t1) * 1e-3
            row[i_phy] = (t2 - ts) * 1e-3
            row[i_flags] = flags
            i = k % chunk
            buf_holder[0][i] = row
            loop._rows = k + 1
            if i == chunk - 1:
                loop._pending = True
            if stopping:
                # done once the ramp has reached zero
                state["brake_left"] -= 1
                sc = state["scalar"]
                if (qd_cmd.dot(qd_cmd) < 1e-18 and limiter._b.dot(limiter._b) < 1e-24
                        and (sc is None or not state["coordinated"] or sc.velocity[0] == 0.0)) or state["brake_left"] <= 0:
                    return False
            return True

        return tick
