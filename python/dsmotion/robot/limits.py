"""Franka Emika Panda limits, a jerk-limited rate limiter and a first-order low-pass filter.

The numbers are those of the Franka control interface (FCI) documentation ("Robot and
interface specifications"), as collected in ``shared/DESIGN.md`` §7.  The robot checks a joint
velocity command by differentiating it with backward Euler,

    a_k = (v_k − v_{k−1}) / Δt,        j_k = (a_k − a_{k−1}) / Δt,

and stops with a reflex error when |v|, |a| or |j| exceeds a limit (Ahonen 2018, Sec. 4.4).
:class:`RateLimiter` produces commands whose backward-Euler derivatives stay inside given
limits *by construction* (see its docstring for the argument), whatever the input — a step, a
NaN-free random sequence, or the repeated commands of lost packets.

Everything here is pure NumPy (no MuJoCo, no Pinocchio) and the per-tick methods allocate
nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dsmotion.errors import InvalidInputError, InvalidParameterError

__all__ = [
    "CARTESIAN_LIMITS",
    "JOINT_ACCELERATION_LIMITS",
    "JOINT_JERK_LIMITS",
    "JOINT_TORQUE_LIMITS",
    "JOINT_VELOCITY_LIMITS",
    "N_JOINTS",
    "PANDA_LIMITS",
    "Q_MAX",
    "Q_MIN",
    "TORQUE_RATE_LIMIT",
    "LowPassFilter",
    "PandaLimits",
    "RateLimiter",
    "backward_euler_derivatives",
    "clip_into",
    "limit_statistics",
    "lowpass_alpha",
]

N_JOINTS = 7

#: Joint position limits [rad] (FCI docs).
Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
#: Joint velocity limits [rad/s].
JOINT_VELOCITY_LIMITS = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
#: Joint acceleration limits [rad/s²].
JOINT_ACCELERATION_LIMITS = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
#: Joint jerk limits [rad/s³].
JOINT_JERK_LIMITS = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])
#: Joint torque limits [N m].
JOINT_TORQUE_LIMITS = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
#: Torque rate limit [N m/s] (every joint).
TORQUE_RATE_LIMIT = 1000.0
#: Cartesian limits of the end effector: translation (m/s, m/s², m/s³) and rotation (rad/s, ...).
CARTESIAN_LIMITS = {
    "translation_velocity": 1.7,
    "translation_acceleration": 13.0,
    "translation_jerk": 6500.0,
    "rotation_velocity": 2.5,
    "rotation_acceleration": 25.0,
    "rotation_jerk": 12500.0,
}


def _check_q(q: Any, name: str = "q") -> np.ndarray:
    """``q`` as a float64 array of 7 joint values; InvalidInputError for a wrong shape or NaN/Inf."""
    try:
        a = np.asarray(q, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} must be 7 joint angles, got {q!r}") from None
    if a.shape != (7,):
        raise InvalidInputError(f"{name} must have shape (7,), got {np.shape(q)}")
    if not np.all(np.isfinite(a)):
        raise InvalidInputError(f"{name} contains NaN or Inf")
    return a


def _minmax_clip(x: np.ndarray, lo: Any, hi: Any, out: np.ndarray) -> np.ndarray:
    np.minimum(x, hi, out)
    return np.maximum(out, lo, out)


#: The clip ufunc (one call instead of minimum + maximum); NumPy keeps it in its private umath.
_clip = getattr(getattr(np, "_core", getattr(np, "core", None)), "umath", None)
_clip = getattr(_clip, "clip", None) if _clip is not None else None
if not isinstance(_clip, np.ufunc):  # pragma: no cover - older/newer NumPy layouts
    _clip = _minmax_clip
#: ``clip_into(x, lo, hi, out)``: out = min(max(x, lo), hi), elementwise, without allocating.
clip_into = _clip
_sub, _add, _mul, _abs, _sqrt, _copysign = (
    np.subtract,
    np.add,
    np.multiply,
    np.absolute,
    np.sqrt,
    np.copysign,
)

for _a in (
    Q_MIN,
    Q_MAX,
    JOINT_VELOCITY_LIMITS,
    JOINT_ACCELERATION_LIMITS,
    JOINT_JERK_LIMITS,
    JOINT_TORQUE_LIMITS,
):
    _a.setflags(write=False)


def _vec(value: Any, name: str, n: int = N_JOINTS, positive: bool = True) -> np.ndarray:
    try:
        a = np.array(value, dtype=np.float64, copy=True)
    except (TypeError, ValueError):
        raise InvalidParameterError(
            f"invalid parameter `{name}`: not numeric ({value!r})"
        ) from None
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise InvalidParameterError(
            f"invalid parameter `{name}`: expected shape ({n},), got {a.shape}"
        )
    if not np.all(np.isfinite(a)):
        raise InvalidParameterError(f"invalid parameter `{name}`: contains NaN or Inf")
    if positive and not np.all(a > 0):
        raise InvalidParameterError(
            f"invalid parameter `{name}`: every entry must be > 0, got {a.tolist()}"
        )
    return a


def _positive(value: Any, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidParameterError(
            f"invalid parameter `{name}`: {value!r} is not a number"
        ) from None
    if not (math.isfinite(v) and v > 0):
        raise InvalidParameterError(
            f"invalid parameter `{name}`: {value!r} (must be positive and finite)"
        )
    return v


def _state_block(state: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray:
    """``state`` checked (a writeable float64 array of ``shape``), or a new zero array."""
    if state is None:
        return np.zeros(shape)
    if not (
        isinstance(state, np.ndarray)
        and state.shape == shape
        and state.dtype == np.float64
        and state.flags.writeable
    ):
        raise InvalidParameterError(
            f"invalid parameter `state`: need a writeable float64 array of shape {shape}, got "
            f"{getattr(state, 'dtype', type(state).__name__)} {np.shape(state)}"
        )
    return state


@dataclass(frozen=True)
class PandaLimits:
    """The Panda's joint limits as arrays of shape (7,) (defaults: FCI documentation).

    Attributes
    ----------
    q_min, q_max : ndarray (7,)
        Joint ranges [rad].
    velocity, acceleration, jerk : ndarray (7,)
        Joint velocity [rad/s], acceleration [rad/s²] and jerk [rad/s³] limits.
    torque : ndarray (7,)
        Joint torque limits [N m].
    torque_rate : float
        [N m/s].
    velocity_law : {"constant", "fr3"}
        ``"fr3"``: the joint velocity limits also depend on the position
        (:func:`dsmotion.robot.robot_limits.fr3_velocity_bounds`); ``velocity`` is their maximum.
    """

    q_min: np.ndarray = field(default_factory=lambda: Q_MIN.copy())
    q_max: np.ndarray = field(default_factory=lambda: Q_MAX.copy())
    velocity: np.ndarray = field(default_factory=lambda: JOINT_VELOCITY_LIMITS.copy())
    acceleration: np.ndarray = field(default_factory=lambda: JOINT_ACCELERATION_LIMITS.copy())
    jerk: np.ndarray = field(default_factory=lambda: JOINT_JERK_LIMITS.copy())
    torque: np.ndarray = field(default_factory=lambda: JOINT_TORQUE_LIMITS.copy())
    torque_rate: float = TORQUE_RATE_LIMIT
    velocity_law: str = "constant"

    def __post_init__(self) -> None:
        if self.velocity_law not in ("constant", "fr3"):
            raise InvalidParameterError(
                f"invalid parameter `velocity_law`: {self.velocity_law!r} (need constant or fr3)"
            )
        for name in ("q_min", "q_max"):
            object.__setattr__(self, name, _vec(getattr(self, name), name, positive=False))
        for name in ("velocity", "acceleration", "jerk", "torque"):
            object.__setattr__(self, name, _vec(getattr(self, name), name))
        if not np.all(self.q_min < self.q_max):
            raise InvalidParameterError(
                "invalid parameter `q_min`/`q_max`: need q_min < q_max for every joint"
            )
        object.__setattr__(self, "torque_rate", _positive(self.torque_rate, "torque_rate"))
        for name in ("q_min", "q_max", "velocity", "acceleration", "jerk", "torque"):
            getattr(self, name).setflags(write=False)

    def scaled(self, factor: float) -> PandaLimits:
        """The same limits with velocity, acceleration and jerk multiplied by ``factor`` (0 < factor ≤ 1),
        e.g. to command strictly inside the robot's own limits."""
        f = _positive(factor, "factor")
        if f > 1:
            raise InvalidParameterError(
                f"invalid parameter `factor`: {factor!r} (must be in (0, 1])"
            )
        return PandaLimits(
            self.q_min,
            self.q_max,
            self.velocity * f,
            self.acceleration * f,
            self.jerk * f,
            self.torque,
            self.torque_rate,
            self.velocity_law,
        )

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict."""
        return {
            "q_min": self.q_min.tolist(),
            "q_max": self.q_max.tolist(),
            "velocity": self.velocity.tolist(),
            "acceleration": self.acceleration.tolist(),
            "jerk": self.jerk.tolist(),
            "torque": self.torque.tolist(),
            "torque_rate": self.torque_rate,
            "velocity_law": self.velocity_law,
        }


#: The FCI limits.
PANDA_LIMITS = PandaLimits()


class RateLimiter:
    r"""Jerk-, acceleration- and velocity-limited tracking of a velocity command.

    State: the last output velocity v and its backward-Euler acceleration a.  Each call takes a
    target velocity u and returns v' = v + a' Δt, with a' chosen per joint as

        u_c = clip(u, −V, V),          e = u_c − v
        a*  = sign(e) · J (√(Δt² + 2|e|/J) − Δt)                       (1)
        a'  = clip(a*, max(a − JΔt, −A), min(a + JΔt, A))               (2)

    (2) keeps |a'| ≤ A and |a' − a| ≤ JΔt, i.e. the backward-Euler acceleration and jerk of the
    output are inside the limits.  a* in (1) is the largest acceleration from which the jerk limit
    can still bring the acceleration back to zero without passing u_c: after applying a' ≥ 0 and
    then reducing the acceleration by JΔt per tick, the velocity rises by at most
    a'Δt + a'²/(2J), and (1) solves a'Δt + a'²/(2J) = |e|.  Hence the invariant

        v + max(a, 0)²/(2J) ≤ V     and     v − min(a, 0)²/(2J) ≥ −V           (3)

    holds after every tick: when a' ≤ a* it follows from (1) with u_c ≤ V; when the jerk bound
    forces a' = a − JΔt > a* (the target dropped faster than the jerk allows), substituting
    a' gives v' + a'²/(2J) = v + a²/(2J) − JΔt²/2, so (3) is inherited from the previous tick.
    (3) implies |v| ≤ V.  For small |e| (1) reduces to a* ≈ e/Δt, so a reachable target is hit
    exactly, without chattering.  This is the same structure as the rate limiter of libfranka
    (jerk clamp, then an acceleration bound that depends on the distance to the velocity limit),
    rewritten so that the jerk bound is never given up for the velocity bound.

    Parameters
    ----------
    v_max, a_max, j_max : array_like (n,) or float
        Velocity, acceleration and jerk limits (> 0).
    dt : float
        Tick length Δt [s].
    n : int
        Number of joints when the limits are scalars (default 7).
    state : ndarray (4, n), optional
        Where to keep the state (rows: velocity, velocity change aΔt, lower and upper velocity
        bound), e.g. rows of the loop's tick buffer that the core's robot-side step shares;
        default a new array.

    Notes
    -----
    :meth:`step` allocates nothing; ``target`` must be a float64 array of shape (n,) without
    NaN (the control loop checks commands before they reach the limiter).
    """

    def __init__(
        self,
        v_max: Any,
        a_max: Any,
        j_max: Any,
        dt: float,
        n: int = N_JOINTS,
        state: np.ndarray | None = None,
    ) -> None:
        self.dt = _positive(dt, "dt")
        v_lim = _vec(v_max, "v_max", n)
        self.a_max = _vec(a_max, "a_max", n)
        self.j_max = _vec(j_max, "j_max", n)
        self.n = int(v_lim.shape[0])
        block = _state_block(state, (4, self.n))
        self.velocity, self._b, self._neg_v, self.v_max = block
        self.velocity[:] = 0.0
        self._b[:] = 0.0
        np.negative(v_lim, out=self._neg_v)
        self.v_max[:] = v_lim
        h = self.dt
        # The state is kept as (v, b) with b = a Δt, the velocity increment of the last tick, so that
        # (1)-(2) become, in units of velocity:
        #   b* = sign(e) (√((JΔt²)² + 2JΔt²|e|) − JΔt²),
        #   b' = b + clip(clip(b*, −AΔt, AΔt) − b, −JΔt², JΔt²),   v' = v + b'.
        # (Clipping to [−AΔt, AΔt] and then to b ± JΔt² is the clip to their intersection, since
        # |b| ≤ AΔt.)
        self._v_base = v_lim
        self._bmax = self.a_max * h
        self._neg_bmax = -self._bmax
        self._jh2 = self.j_max * h * h
        self._neg_jh2 = -self._jh2
        self._jh2_sq = self._jh2 * self._jh2
        self._two_jh2 = 2.0 * self._jh2
        self._e = np.zeros(self.n)
        self._t = np.zeros(self.n)

    @property
    def acceleration(self) -> np.ndarray:
        """The backward-Euler acceleration of the last output, (v_k − v_{k−1})/Δt (a copy)."""
        return self._b / self.dt

    @property
    def velocity_change(self) -> np.ndarray:
        """The change of the last output, v_k − v_{k−1} = a Δt (a read-only view of the state,
        no division: what tells that a ramp has come to rest)."""
        b = self._b.view()
        b.flags.writeable = False
        return b

    def bound_velocity(self, lo: np.ndarray, hi: np.ndarray) -> None:
        """Narrow the velocity bounds of the next ticks to [max(lo, −V), min(hi, V)] (V the
        limiter's own limit; lo ≤ 0 ≤ hi), in place, so a :meth:`stepper` sees them: the FR3's
        position-dependent limits.  The braking invariant (3) holds for the bounds of the tick in
        which a target was clipped; bounds that shrink faster than the limiter can brake are
        followed within its acceleration and jerk limits."""
        np.maximum(lo, -self._v_base, out=self._neg_v)
        np.minimum(self._neg_v, 0.0, out=self._neg_v)
        np.minimum(hi, self._v_base, out=self.v_max)
        np.maximum(self.v_max, 0.0, out=self.v_max)

    @classmethod
    def from_limits(
        cls, limits: PandaLimits, dt: float, state: np.ndarray | None = None
    ) -> RateLimiter:
        """A limiter with the velocity, acceleration and jerk limits of ``limits``."""
        n = limits.velocity.shape[0]
        return cls(limits.velocity, limits.acceleration, limits.jerk, dt, n=n, state=state)

    def reset(self, velocity: Any = None, acceleration: Any = None) -> None:
        """Set the state (default zeros).  ``acceleration`` is clipped to ±A, and the pair is made
        to satisfy the braking invariant (3) by reducing |a| where needed."""
        v = (
            np.zeros(self.n)
            if velocity is None
            else _vec(velocity, "velocity", self.n, positive=False)
        )
        a = (
            np.zeros(self.n)
            if acceleration is None
            else _vec(acceleration, "acceleration", self.n, positive=False)
        )
        np.clip(v, self._neg_v, self.v_max, out=v)
        np.clip(a, -self.a_max, self.a_max, out=a)
        # largest |a| compatible with (3): a²/(2J) ≤ V ∓ v
        room_up = np.sqrt(np.maximum(self.v_max - v, 0.0) * 2.0 * self.j_max)
        room_dn = np.sqrt(np.maximum(v - self._neg_v, 0.0) * 2.0 * self.j_max)
        a = np.minimum(np.maximum(a, -room_dn), room_up)
        self.velocity[:] = v
        self._b[:] = a * self.dt

    def stepper(self) -> Any:
        """The hot-path form of :meth:`step`: a function ``f(target, out)`` over this limiter's state
        with every constant bound as a local (no attribute lookups per call).  It stays valid
        across :meth:`reset` (which updates the state arrays in place)."""
        v, b, e, t = self.velocity, self._b, self._e, self._t
        neg_v, v_max = self._neg_v, self.v_max
        two_jh2, jh2_sq, jh2, neg_jh2 = self._two_jh2, self._jh2_sq, self._jh2, self._neg_jh2
        neg_bmax, bmax = self._neg_bmax, self._bmax
        clip, sub, add, mul, absolute, sqrt, copysign = (
            _clip,
            _sub,
            _add,
            _mul,
            _abs,
            _sqrt,
            _copysign,
        )

        def step(target: np.ndarray, out: np.ndarray) -> np.ndarray:
            clip(target, neg_v, v_max, e)
            sub(e, v, e)
            absolute(e, t)
            mul(t, two_jh2, t)
            add(t, jh2_sq, t)
            sqrt(t, t)
            sub(t, jh2, t)
            copysign(t, e, t)
            clip(t, neg_bmax, bmax, t)
            sub(t, b, t)
            clip(t, neg_jh2, jh2, t)
            add(b, t, b)
            add(v, b, v)
            out[:] = v
            return out

        return step

    def step(self, target: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Advance one tick towards ``target`` (n,); returns the new velocity (``out`` if given,
        else the limiter's own state array — copy it if you keep it)."""
        f = self.__dict__.get("_own_step")
        if f is None:
            f = self._own_step = RateLimiter.stepper(self)
        return f(target, self.velocity if out is None else out)


def lowpass_alpha(cutoff_hz: float, dt: float) -> float:
    """Smoothing factor α = 2π f_c Δt / (2π f_c Δt + 1) of the first-order filter
    y_k = y_{k−1} + α (x_k − y_{k−1}) (the discretisation libfranka uses)."""
    fc = _positive(cutoff_hz, "cutoff_hz")
    h = _positive(dt, "dt")
    g = 2.0 * math.pi * fc * h
    return g / (g + 1.0)


class LowPassFilter:
    """First-order low-pass filter y_k = y_{k−1} + α (x_k − y_{k−1}), α from :func:`lowpass_alpha`.

    Parameters
    ----------
    cutoff_hz : float
        Cut-off frequency [Hz] (libfranka's default is 100 Hz).
    dt : float
        Sample time [s].
    n : int
        Signal dimension.
    state : ndarray (n,), optional
        Where to keep the filter's state (a row of the loop's tick buffer); default a new array.
    """

    def __init__(
        self, cutoff_hz: float, dt: float, n: int = N_JOINTS, state: np.ndarray | None = None
    ) -> None:
        self.alpha = lowpass_alpha(cutoff_hz, dt)
        self.cutoff_hz = float(cutoff_hz)
        self.n = int(n)
        self.state = _state_block(state, (self.n,))
        self.state[:] = 0.0
        self._t = np.zeros(self.n)

    def reset(self, value: Any = None) -> None:
        """Set the filter state (default zeros)."""
        self.state[:] = 0.0 if value is None else _vec(value, "value", self.n, positive=False)

    def stepper(self) -> Any:
        """The hot-path form of :meth:`step`: ``f(x, out)`` with the constants bound as locals."""
        y, t, alpha = self.state, self._t, self.alpha
        sub, mul, add = _sub, _mul, _add

        def step(x: np.ndarray, out: np.ndarray) -> np.ndarray:
            sub(x, y, t)
            mul(t, alpha, t)
            add(y, t, y)
            out[:] = y
            return out

        return step

    def step(self, x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Filter one sample ``x`` (n,); returns the state (or writes it into ``out``)."""
        y = self.state
        t = self._t
        _sub(x, y, t)
        _mul(t, self.alpha, t)
        _add(y, t, y)
        if out is None:
            return y
        out[:] = y
        return out


def backward_euler_derivatives(
    velocities: Any, dt: float, v0: Any = None, a0: Any = None
) -> tuple[np.ndarray, np.ndarray]:
    """Backward-Euler acceleration and jerk of a velocity sequence, as the robot computes them.

    Parameters
    ----------
    velocities : array_like (T, n)
        Commanded velocities v_1..v_T.
    dt : float
        Tick length.
    v0, a0 : array_like (n,), optional
        Velocity and acceleration before the first sample (default zeros: the robot at rest).

    Returns
    -------
    acc, jerk : ndarray (T, n)
    """
    V = np.asarray(velocities, dtype=np.float64)
    if V.ndim != 2:
        raise InvalidInputError(f"velocities must have shape (T, n), got {V.shape}")
    h = _positive(dt, "dt")
    n = V.shape[1]
    v0 = np.zeros(n) if v0 is None else np.asarray(v0, dtype=np.float64).reshape(n)
    a0 = np.zeros(n) if a0 is None else np.asarray(a0, dtype=np.float64).reshape(n)
    acc = np.diff(np.vstack([v0, V]), axis=0) / h
    jerk = np.diff(np.vstack([a0, acc]), axis=0) / h
    return acc, jerk


def limit_statistics(
    velocities: Any,
    dt: float,
    limits: PandaLimits = PANDA_LIMITS,
    positions: Any = None,
    torques: Any = None,
    rtol: float = 1e-9,
) -> dict[str, Any]:
    """How close a joint-velocity command sequence came to the Panda's limits.

    Parameters
    ----------
    velocities : array_like (T, 7)
        The commanded (executed) joint velocities, starting from rest.
    dt : float
        Tick length.
    limits : PandaLimits
    positions : array_like (T, 7), optional
        Measured joint positions, for the joint-range margin.
    torques : array_like (T, 7), optional
        Actuator torques, for the torque ratio.
    rtol : float
        Relative tolerance of the violation counts (rounding of the backward differences).

    Returns
    -------
    dict
        ``max_velocity_ratio``, ``max_acceleration_ratio``, ``max_jerk_ratio`` (max over time of
        |·|/limit, per joint, lists of 7), their overall maxima (``*_ratio_max``), the number of
        ticks with any violation (``velocity_violations``, ``acceleration_violations``,
        ``jerk_violations``), and where given ``min_joint_margin`` [rad] and
        ``max_torque_ratio``.
    """
    V = np.asarray(velocities, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != limits.velocity.shape[0]:
        raise InvalidInputError(
            f"velocities must have shape (T, {limits.velocity.shape[0]}), got {V.shape}"
        )
    out: dict[str, Any] = {"n_ticks": int(V.shape[0])}
    if V.shape[0] == 0:
        return out
    acc, jerk = backward_euler_derivatives(V, dt)
    for name, arr, lim in (
        ("velocity", V, limits.velocity),
        ("acceleration", acc, limits.acceleration),
        ("jerk", jerk, limits.jerk),
    ):
        ratio = np.abs(arr) / lim
        out[f"max_{name}_ratio"] = ratio.max(axis=0).tolist()
        out[f"{name}_ratio_max"] = float(ratio.max())
        out[f"{name}_violations"] = int(np.any(ratio > 1.0 + rtol, axis=1).sum())
    if positions is not None:
        Q = np.asarray(positions, dtype=np.float64)
        margin = np.minimum(Q - limits.q_min, limits.q_max - Q)
        out["min_joint_margin"] = float(margin.min())
        out["min_joint_margin_per_joint"] = margin.min(axis=0).tolist()
    if torques is not None:
        T = np.asarray(torques, dtype=np.float64)
        r = np.abs(T) / limits.torque
        out["max_torque_ratio"] = r.max(axis=0).tolist()
        out["torque_ratio_max"] = float(r.max())
    return out
