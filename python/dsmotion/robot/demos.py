r"""Demonstrations on the simulated Panda: teacher paths, joint-space recording at 1 kHz, and the
conversion to Cartesian demonstrations by forward kinematics.

The thesis recorded its demonstrations in joint space (time and 7 joint angles, 1 kHz, through
``franka_ros``) and turned them into Cartesian positions with the modified DH parameters
(Ahonen 2018, Sec. 5.1).  Here a *teacher* drives the simulated arm along a smooth path and the
arm's joint angles are recorded the same way; :func:`joint_recordings_to_demonstrations` then
applies forward kinematics (Pinocchio, or the DH parameters) and gives a
:class:`dsmotion.data.Demonstrations` in metres and m/s.  A joint recording of your own (CSV or NPZ
with columns ``t, q1..q7``) goes through :func:`load_joint_recordings` and the same conversion.

Teacher paths (:data:`PATTERNS`): three 3-D patterns like those of the thesis's Figs. 5.1–5.3, in
front of the robot (base frame: x forward, y to the robot's left, z up), all demonstrations of a
pattern ending at its common goal:

1. left to right (from negative y to positive y), arching forward and up;
2. lower left to upper right;
3. upper left to lower centre.

Each demonstration is a cubic Bézier curve from a varied start (and varied inner control points)
to the goal, followed with the minimum-jerk time law s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ (Flash & Hogan 1985)
over a duration of 2–4 s, so it starts and ends at rest.  The teacher commands the Cartesian
velocity ṗ_d(t) + K (p_d(t) − x) through the same loop, IK and limits as the reproductions, with the
hand pointing down.
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dsmotion.data.demonstrations import Demonstrations
from dsmotion.errors import DemonstrationError, InvalidInputError, InvalidParameterError

__all__ = [
    "HAND_DOWN",
    "PATTERNS",
    "JointRecording",
    "Pattern",
    "TeacherPath",
    "joint_recordings_to_demonstrations",
    "load_joint_recordings",
    "minimum_jerk",
    "obtain_joint_recordings",
    "record_demonstrations",
    "save_joint_recordings",
    "start_configuration",
    "teacher_paths",
]

#: Hand orientation of the demonstrations: TCP z axis pointing down, x axis forward.
HAND_DOWN = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
HAND_DOWN.setflags(write=False)


@dataclass(frozen=True)
class Pattern:
    """A demonstration pattern: a nominal Bézier path ``start → c1 → c2 → goal`` [m] and how the
    demonstrations vary around it."""

    number: int
    description: str
    start: tuple[float, float, float]
    c1: tuple[float, float, float]
    c2: tuple[float, float, float]
    goal: tuple[float, float, float]
    start_spread: tuple[float, float, float] = (0.03, 0.04, 0.04)
    control_spread: float = 0.03


PATTERNS: dict[int, Pattern] = {
    1: Pattern(
        1,
        "left to right",
        (0.42, -0.30, 0.30),
        (0.60, -0.16, 0.52),
        (0.60, 0.12, 0.50),
        (0.45, 0.25, 0.36),
    ),
    2: Pattern(
        2,
        "lower left to upper right",
        (0.40, -0.25, 0.18),
        (0.58, -0.06, 0.20),
        (0.52, 0.24, 0.36),
        (0.45, 0.22, 0.58),
    ),
    3: Pattern(
        3,
        "upper left to lower centre",
        (0.40, -0.28, 0.60),
        (0.56, -0.30, 0.38),
        (0.62, -0.06, 0.26),
        (0.50, 0.0, 0.22),
    ),
}


def _pattern(pattern: Any) -> Pattern:
    if isinstance(pattern, Pattern):
        return pattern
    try:
        return PATTERNS[int(pattern)]
    except (KeyError, TypeError, ValueError):
        raise InvalidParameterError(
            f"invalid parameter `pattern`: {pattern!r} (expected 1, 2 or 3)"
        ) from None


def minimum_jerk(tau: Any) -> tuple[np.ndarray, np.ndarray]:
    """s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ and ds/dτ = 30τ² − 60τ³ + 30τ⁴, with τ clipped to [0, 1]."""
    t = np.clip(np.asarray(tau, dtype=np.float64), 0.0, 1.0)
    return t**3 * (10.0 - 15.0 * t + 6.0 * t * t), 30.0 * t * t * (1.0 - t) ** 2


class TeacherPath:
    """A cubic Bézier path P0..P3 followed with the minimum-jerk time law over ``duration`` seconds.

    Calling ``path(t, x, out)`` writes the teacher's Cartesian velocity ṗ_d(t) + gain·(p_d(t) − x)
    into ``out`` (3,): the signature :class:`~dsmotion.robot.loop.ControlLoop` takes as a
    ``reference``.
    """

    def __init__(self, control_points: Any, duration: float, gain: float = 20.0) -> None:
        P = np.asarray(control_points, dtype=np.float64)
        if P.shape != (4, 3) or not np.all(np.isfinite(P)):
            raise InvalidParameterError(
                f"invalid parameter `control_points`: need a finite (4, 3) array, got shape {P.shape}"
            )
        if not (math.isfinite(duration) and duration > 0):
            raise InvalidParameterError(f"invalid parameter `duration`: {duration!r}")
        self.P = P
        self.duration = float(duration)
        self.gain = float(gain)
        self._p = np.zeros(3)

    @property
    def start(self) -> np.ndarray:
        return self.P[0].copy()

    @property
    def goal(self) -> np.ndarray:
        return self.P[3].copy()

    def at(self, t: Any) -> tuple[np.ndarray, np.ndarray]:
        """Desired positions and velocities at times ``t`` ((T,) → (T, 3), (T, 3))."""
        tt = np.atleast_1d(np.asarray(t, dtype=np.float64))
        s, ds = minimum_jerk(tt / self.duration)
        s = s[:, None]
        ds = ds[:, None] / self.duration
        P0, P1, P2, P3 = self.P
        u = 1.0 - s
        pos = u**3 * P0 + 3 * u * u * s * P1 + 3 * u * s * s * P2 + s**3 * P3
        dpos = 3 * u * u * (P1 - P0) + 6 * u * s * (P2 - P1) + 3 * s * s * (P3 - P2)
        return pos, dpos * ds

    def __call__(self, t: float, x: np.ndarray, out: np.ndarray) -> None:
        tau = min(max(t / self.duration, 0.0), 1.0)
        s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau)
        ds = 30.0 * tau * tau * (1.0 - tau) ** 2 / self.duration
        u = 1.0 - s
        P0, P1, P2, P3 = self.P
        p = self._p
        p[:] = u * u * u * P0 + 3 * u * u * s * P1 + 3 * u * s * s * P2 + s * s * s * P3
        out[:] = (
            3 * u * u * (P1 - P0) + 6 * u * s * (P2 - P1) + 3 * s * s * (P3 - P2)
        ) * ds + self.gain * (p - x)


def teacher_paths(
    pattern: Any, n_demos: int = 5, seed: int = 0, duration_range: tuple[float, float] = (2.5, 3.5)
) -> list[TeacherPath]:
    """The ``n_demos`` teacher paths of a pattern: varied starts and inner control points, varied
    durations, a common goal."""
    pat = _pattern(pattern)
    if not (isinstance(n_demos, int) and n_demos >= 1):
        raise InvalidParameterError(f"invalid parameter `n_demos`: {n_demos!r} (need an int >= 1)")
    lo, hi = duration_range
    if not (0 < lo <= hi):
        raise InvalidParameterError(f"invalid parameter `duration_range`: {duration_range!r}")
    rng = np.random.default_rng(1000 * pat.number + seed)
    out = []
    for _ in range(n_demos):
        start = np.array(pat.start) + rng.uniform(-1, 1, 3) * np.array(pat.start_spread)
        c1 = np.array(pat.c1) + rng.uniform(-1, 1, 3) * pat.control_spread
        c2 = np.array(pat.c2) + rng.uniform(-1, 1, 3) * pat.control_spread
        T = float(rng.uniform(lo, hi))
        out.append(TeacherPath(np.vstack([start, c1, c2, np.array(pat.goal)]), T))
    return out


@dataclass
class JointRecording:
    """One joint-space recording: ``t`` (T,) [s] and ``q`` (T, 7) [rad]."""

    t: np.ndarray
    q: np.ndarray
    label: str = ""

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=np.float64).reshape(-1)
        q = np.asarray(self.q, dtype=np.float64)
        where = f"joint recording {self.label!r}" if self.label else "joint recording"
        if q.ndim != 2 or q.shape[1] != 7:
            raise DemonstrationError(f"{where}: q must have shape (T, 7), got {q.shape}")
        if q.shape[0] != t.shape[0]:
            raise DemonstrationError(f"{where}: {t.shape[0]} times but {q.shape[0]} rows of q")
        if t.shape[0] < 2:
            raise DemonstrationError(f"{where}: needs at least 2 samples")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
            raise DemonstrationError(f"{where}: contains NaN or Inf")
        if not np.all(np.diff(t) > 0):
            raise DemonstrationError(f"{where}: times must be strictly increasing")
        self.t, self.q = t, q


def start_configuration(
    panda: Any, position: Any, rotation: Any = HAND_DOWN, q_seed: Any = None
) -> np.ndarray:
    """A joint configuration with the TCP at ``position`` and the given hand ``rotation`` (default
    pointing down), found by inverse kinematics from ``q_seed`` (default the home configuration)."""
    from dsmotion.robot.kinematics import PandaKinematics

    kin = PandaKinematics(panda)
    return kin.inverse_kinematics(
        position, rotation, q0=panda.q_home if q_seed is None else q_seed, q_rest=panda.q_home
    )


def record_demonstrations(
    panda: Any,
    pattern: Any = 1,
    n_demos: int = 5,
    seed: int = 0,
    hold: float = 0.25,
    config: Any = None,
) -> list[JointRecording]:
    """Drive the simulated arm along the pattern's teacher paths and record q at 1 kHz.

    Parameters
    ----------
    panda : PandaModel
    pattern : int (1, 2, 3) or Pattern
    n_demos : int
    seed : int
    hold : float
        Seconds recorded after the path ends (the arm settles at the goal).
    config : LoopConfig, optional
        Loop options (default: no soft start, no early stop).

    Returns
    -------
    list of JointRecording
        The measured joint angles, one per demonstration (label ``pattern<p>_demo<i>``).
    """
    from dsmotion.robot.loop import ControlLoop, LoopConfig

    pat = _pattern(pattern)
    cfg = (
        config
        if config is not None
        else LoopConfig(soft_start=False, stop_at_goal=False, max_cartesian_speed=1.5)
    )
    out = []
    for i, path in enumerate(teacher_paths(pat, n_demos, seed)):
        q0 = start_configuration(panda, path.start)
        loop = ControlLoop(panda, config=cfg, reference=path, goal=path.goal)
        res = loop.run(path.duration + hold, realtime=False, q0=q0)
        if res.safety_stop:
            raise DemonstrationError(
                f"pattern {pat.number}, demo {i}: the teacher run was stopped ({res.stop_reason}: {res.stop_detail})"
            )
        rec = res.recording
        keep = rec.t <= path.duration + hold + 1e-9
        out.append(
            JointRecording(rec.t[keep].copy(), rec.q[keep].copy(), f"pattern{pat.number}_demo{i}")
        )
    return out


def joint_recordings_to_demonstrations(
    recordings: Sequence[JointRecording],
    panda: Any = None,
    fk: str = "pinocchio",
    downsample: int = 1,
    velocity_method: str = "savgol",
    goal: Any = None,
    trim_rest_speed: float | None = 1e-3,
) -> Demonstrations:
    """Cartesian demonstrations (metres, m/s) of joint recordings by forward kinematics.

    Parameters
    ----------
    recordings : sequence of JointRecording
    panda : PandaModel, optional
        For ``fk="pinocchio"`` (default: built from the URDF).
    fk : {"pinocchio", "dh"}
        Pinocchio's TCP frame, or the modified DH parameters of the Franka docs (as the thesis).
    downsample : int
        Keep every ``downsample``-th sample (e.g. 10: 1 kHz → 100 Hz).
    velocity_method : {"savgol", "gradient"}
        Velocity estimate from the positions (:meth:`Demonstrations.from_arrays`).
    goal : array_like (3,), optional
        Default: the mean of the final points.
    trim_rest_speed : float or None
        Drop the samples at the start and the end where the TCP moves slower than this [m/s]
        (the rest before and after the motion), keeping one at each end.

    Returns
    -------
    Demonstrations
    """
    if fk not in ("pinocchio", "dh"):
        raise InvalidParameterError(
            f"invalid parameter `fk`: {fk!r} (expected 'pinocchio' or 'dh')"
        )
    if not (isinstance(downsample, int) and downsample >= 1):
        raise InvalidParameterError(
            f"invalid parameter `downsample`: {downsample!r} (need an int >= 1)"
        )
    recs = list(recordings)
    if not recs:
        raise DemonstrationError("no joint recordings")
    if fk == "pinocchio":
        from dsmotion.robot.kinematics import PandaKinematics
        from dsmotion.robot.panda import build_pinocchio_model

        kin = PandaKinematics(panda if panda is not None else build_pinocchio_model())
    positions, times, labels = [], [], []
    for i, r in enumerate(recs):
        if not isinstance(r, JointRecording):
            raise DemonstrationError(
                f"recording {i}: expected a JointRecording, got {type(r).__name__}"
            )
        if fk == "pinocchio":
            P = kin.fk_batch(r.q)[0]
        else:
            from dsmotion.robot.kinematics import dh_forward_kinematics

            P = np.array([dh_forward_kinematics(q)[:3, 3] for q in r.q])
        t = r.t
        if trim_rest_speed is not None and P.shape[0] > 2:
            sp = np.linalg.norm(np.diff(P, axis=0), axis=1) / np.diff(t)
            moving = np.nonzero(sp > trim_rest_speed)[0]
            if moving.size:
                a, b = int(moving[0]), int(moving[-1]) + 1
                P, t = P[a : b + 1], t[a : b + 1]
        P, t = P[::downsample], t[::downsample]
        positions.append(P)
        times.append(t - t[0])
        labels.append(r.label or f"demo_{i}")
    return Demonstrations.from_arrays(
        positions, times_list=times, goal=goal, labels=labels, velocity_method=velocity_method
    )


def save_joint_recordings(recordings: Sequence[JointRecording], path: Any) -> None:
    """Write joint recordings to ``.npz`` (arrays ``<label>__t``, ``<label>__q``) or ``.csv``
    (columns ``demo,t,q1..q7``)."""
    p = Path(path)
    recs = list(recordings)
    if p.suffix == ".npz":
        arrays: dict[str, np.ndarray] = {
            "labels": np.array([r.label or f"demo_{i}" for i, r in enumerate(recs)])
        }
        for i, r in enumerate(recs):
            lab = r.label or f"demo_{i}"
            arrays[f"{lab}__t"] = r.t
            arrays[f"{lab}__q"] = r.q
        np.savez_compressed(p, **arrays)
    elif p.suffix == ".csv":
        with open(p, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["demo", "t"] + [f"q{j}" for j in range(1, 8)])
            for i, r in enumerate(recs):
                lab = r.label or f"demo_{i}"
                for t, q in zip(r.t, r.q):
                    w.writerow([lab, repr(float(t))] + [repr(float(v)) for v in q])
    else:
        raise InvalidParameterError(
            f"invalid parameter `path`: {str(p)!r} (expected a .npz or .csv file)"
        )


def load_joint_recordings(path: Any) -> list[JointRecording]:
    """Read joint recordings (your own or :func:`save_joint_recordings`').

    Accepted layouts:

    * CSV with a header containing ``t`` and ``q1`` … ``q7`` (any order, extra columns ignored); an
      optional ``demo`` column splits the rows into several recordings;
    * NPZ with arrays ``t`` (T,) and ``q`` (T, 7) (one recording), or pairs ``<label>__t`` /
      ``<label>__q`` (several), or one array ``data`` (T, 8) with columns t, q1..q7.

    Raises
    ------
    DemonstrationError
        Missing columns or unusable data (the message names the file and the problem).
    """
    p = Path(path)
    if not p.is_file():
        raise DemonstrationError(f"no such joint recording file {str(p)!r}")
    if p.suffix == ".csv":
        with open(p, newline="") as f:
            reader = csv.reader(f)
            try:
                header = [h.strip() for h in next(reader)]
            except StopIteration:
                raise DemonstrationError(f"{str(p)!r}: empty file") from None
            rows = list(reader)
        need = ["t"] + [f"q{j}" for j in range(1, 8)]
        missing = [c for c in need if c not in header]
        if missing:
            raise DemonstrationError(
                f"{str(p)!r}: missing column(s) {missing}; expected t, q1..q7 (and optionally demo)"
            )
        idx = [header.index(c) for c in need]
        di = header.index("demo") if "demo" in header else None
        groups: dict[str, list[list[float]]] = {}
        for n, row in enumerate(rows, start=2):
            if not row:
                continue
            try:
                vals = [float(row[i]) for i in idx]
            except (ValueError, IndexError):
                raise DemonstrationError(f"{str(p)!r}, line {n}: not numeric") from None
            groups.setdefault(row[di] if di is not None else p.stem, []).append(vals)
        out = []
        for lab, vals in groups.items():
            a = np.array(vals)
            out.append(JointRecording(a[:, 0], a[:, 1:], lab))
        return out
    if p.suffix == ".npz":
        with np.load(p) as z:
            keys = list(z.keys())
            if "t" in keys and "q" in keys:
                return [JointRecording(z["t"], z["q"], p.stem)]
            if "data" in keys:
                a = z["data"]
                if a.ndim != 2 or a.shape[1] < 8:
                    raise DemonstrationError(
                        f"{str(p)!r}: `data` must have columns t, q1..q7, got shape {a.shape}"
                    )
                return [JointRecording(a[:, 0], a[:, 1:8], p.stem)]
            labels = (
                [str(v) for v in z["labels"]]
                if "labels" in keys
                else sorted({k[:-3] for k in keys if k.endswith("__t")})
            )
            if not labels:
                raise DemonstrationError(
                    f"{str(p)!r}: expected arrays t and q, data, or <label>__t/<label>__q; found {keys}"
                )
            out = []
            for lab in labels:
                if f"{lab}__q" not in keys:
                    raise DemonstrationError(f"{str(p)!r}: {lab}__t has no {lab}__q")
                out.append(JointRecording(z[f"{lab}__t"], z[f"{lab}__q"], lab))
            return out
    raise InvalidInputError(f"{str(p)!r}: expected a .csv or .npz file")


def obtain_joint_recordings(
    panda: Any, demos: Any, pattern: int, n_demos: int, seed: int
) -> tuple[list[JointRecording], float]:
    """The joint recordings of an experiment and the time spent recording them [s]: recorded
    (:func:`record_demonstrations`) when ``demos`` is None, else loaded from a ``.npz``/``.csv``
    file (:func:`load_joint_recordings`) or taken from a sequence of :class:`JointRecording`."""
    if demos is None:
        t0 = time.perf_counter()
        recs = record_demonstrations(panda, pattern, n_demos, seed)
        return recs, time.perf_counter() - t0
    recs = load_joint_recordings(demos) if isinstance(demos, (str, Path)) else list(demos)
    if not all(isinstance(r, JointRecording) for r in recs):
        raise InvalidParameterError(
            "invalid parameter `demos`: expected JointRecording objects or a recording file"
        )
    return recs, 0.0
