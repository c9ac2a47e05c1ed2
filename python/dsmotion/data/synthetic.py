r"""Realistic synthetic recordings: the data a new user would bring, generated reproducibly.

Three families of demonstrations, each a named, seeded *case* of :data:`SYNTHETIC_CASES`
(:func:`synthetic_cases` builds them, :func:`make_case` one of them; ``dsmotion bench realistic``
and ``tests/test_realistic.py`` run every learner on them):

``reach_*``
    3-D point-to-point reaches (metres or millimetres) that rest at both ends and pass through a
    via point off the straight line (a "bump").  The path is the minimum-jerk trajectory through
    the via point (Flash & Hogan 1985, J. Neurosci. 5(7), Appendix): on τ = t / T ∈ [0, 1] each
    coordinate is

    .. math::

        x(τ) = \sum_{k=0}^{5} a_k τ^k + \sum_j c_j (τ - τ_j)_+^5,

    a quintic spline with knots at the via times τ_j, continuous up to the fourth derivative,
    with x, ẋ, ẍ prescribed at both ends (start and goal at rest) and x(τ_j) = via point j.
    The 3 + m unknowns (a_3, a_4, a_5, c_1..c_m; a_0 = x_0, a_1 = a_2 = 0) solve a (3 + m)² linear
    system (:func:`minimum_jerk_via`).  Each demonstration then rests 0.3–0.6 s at its start and
    at its end before and after the motion (1.2–2.0 s), as a recording started before and stopped
    after the motion does.
``panda*``
    The simulated Franka Emika Panda (MuJoCo) is driven along the teacher paths of
    :mod:`dsmotion.robot.demos` (patterns 1–3, minimum-jerk Bézier curves), its joint angles are
    recorded at 1 kHz (as ``franka_ros`` records them, Ahonen 2018, Sec. 5.1), the arm's rest
    before the teacher starts (0.4 s) and after it stops (0.5 s) is kept, and the recording is
    turned into Cartesian TCP positions by forward kinematics (Pinocchio), with velocities by
    Savitzky-Golay differentiation.  Needs the ``sim`` extras (mujoco, pinocchio).
``hand_*``
    2-D handwriting-like strokes (metres or millimetres, a 0.2 m letter), minimum-jerk through
    2–3 via points, at rest at both ends, 3 demonstrations, written to a CSV file in the documented
    format *without* velocity columns and read back with :func:`dsmotion.data.load_csv` (the
    velocities are estimated on loading, as for a user's own file).

Variants (the case name says which): sampling rate ``100hz`` / ``1khz`` / ``50hz``; units ``m`` /
``mm`` (a ``mm`` case is its ``m`` twin times 1000, same seed, so the two differ by the unit
only); 1, 3 or 5 demonstrations; ``noise<p>``: white Gaussian position noise whose standard
deviation is a fraction of the data's extent (``noise1`` = 1 %, ``noise01`` = 0.1 %,
``noise02`` = 0.2 %) on every sample, rests included, with velocities then estimated from the
noisy positions; ``goals``: each demonstration ends at its own goal, 0.25–0.5 % of the extent from
the nominal one (the set's goal is the mean of the final points); ``jitter``: encoder noise on the
recorded joint angles (Panda), 2·10⁻⁵ rad, tens of micrometres at the TCP, which makes the resting
ends jitter.

The *extent* of a case is the largest side of the bounding box of all its positions
(``dsmotion.learners._prepare.data_scale``), the length every tolerance is relative to.

Everything is deterministic: a case is a pure function of its :class:`CaseSpec` (the Panda
simulation included; MuJoCo is deterministic on one machine).  Cases are cached per process.

>>> from dsmotion.data import make_case, synthetic_case_names
>>> demos = make_case("reach_100hz_m_5")   # 5 demos, metres, 100 Hz
>>> demos.n_demos, demos.dim
(5, 3)
"""

from __future__ import annotations

import functools
import importlib.util
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dsmotion.data.demonstrations import Demonstrations
from dsmotion.errors import InvalidInputError, InvalidParameterError

__all__ = [
    "DATASET_PREFIX",
    "SYNTHETIC_CASES",
    "CaseSpec",
    "case_info",
    "data_extent",
    "handwriting_demonstrations",
    "make_case",
    "minimum_jerk_via",
    "panda_demonstrations",
    "parse_dataset_name",
    "reach_demonstrations",
    "sim_available",
    "synthetic_case_names",
    "synthetic_cases",
]

#: Prefix of synthetic dataset names where a LASA shape name is accepted: ``synthetic:<case>``.
DATASET_PREFIX = "synthetic:"


def data_extent(demos: Demonstrations) -> float:
    """The data's extent: the largest side of the bounding box of all positions."""
    lo, hi = demos.bounding_box()
    return float(np.max(np.asarray(hi) - np.asarray(lo)))


# --------------------------------------------------------------------------
# minimum-jerk trajectories
# --------------------------------------------------------------------------
def minimum_jerk_via(
    tau: Any, start: Any, goal: Any, via_points: Any = None, via_times: Any = None
) -> tuple[np.ndarray, np.ndarray]:
    r"""The minimum-jerk path from rest at ``start`` to rest at ``goal`` through via points.

    Flash & Hogan (1985), Appendix: the minimiser of ∫₀¹ ‖d³x/dτ³‖² dτ with x, dx/dτ, d²x/dτ²
    fixed at both ends (zero velocity and acceleration) and x(τ_j) = via point j is, in each
    coordinate, x(τ) = Σ_{k≤5} a_k τ^k + Σ_j c_j (τ − τ_j)₊⁵.  Without via points it is the
    classic x₀ + (g − x₀)(10τ³ − 15τ⁴ + 6τ⁵).

    Parameters
    ----------
    tau : array_like, shape (T,)
        Normalised times t / duration; clipped to [0, 1] (rest outside).
    start, goal : array_like, shape (d,)
    via_points : array_like, shape (m, d), optional
    via_times : array_like, shape (m,), optional
        Strictly increasing, inside (0, 1).

    Returns
    -------
    positions : ndarray, shape (T, d)
    derivative : ndarray, shape (T, d)
        dx/dτ (divide by the duration for the velocity).

    Raises
    ------
    InvalidParameterError
        Mismatched shapes, non-finite values, or via times not strictly increasing in (0, 1).
    """
    x0 = np.atleast_1d(np.asarray(start, dtype=np.float64))
    g = np.atleast_1d(np.asarray(goal, dtype=np.float64))
    if (
        x0.ndim != 1
        or g.shape != x0.shape
        or not (np.all(np.isfinite(x0)) and np.all(np.isfinite(g)))
    ):
        raise InvalidParameterError(
            "invalid parameters `start`/`goal`: need two finite (d,) arrays, "
            f"got shapes {x0.shape}, {g.shape}"
        )
    d = x0.shape[0]
    if via_points is None:
        V = np.zeros((0, d))
        tv = np.zeros(0)
    else:
        V = np.atleast_2d(np.asarray(via_points, dtype=np.float64))
        tv = np.atleast_1d(np.asarray(via_times, dtype=np.float64))
    if V.shape[1:] != (d,) or tv.shape != (V.shape[0],) or not np.all(np.isfinite(V)):
        raise InvalidParameterError(
            f"invalid parameters `via_points`/`via_times`: need (m, {d}) and (m,), "
            f"got {V.shape}, {tv.shape}"
        )
    if tv.size and not (np.all(tv > 0) and np.all(tv < 1) and np.all(np.diff(tv) > 0)):
        raise InvalidParameterError(
            f"invalid parameter `via_times`: {tv.tolist()} (strictly increasing, in (0, 1))"
        )
    m = tv.shape[0]
    # Unknowns: a3, a4, a5, c_1..c_m.  Equations: x(1), x'(1), x''(1), x(tau_j).
    A = np.zeros((3 + m, 3 + m))
    A[0, :3] = [1.0, 1.0, 1.0]
    A[1, :3] = [3.0, 4.0, 5.0]
    A[2, :3] = [6.0, 12.0, 20.0]
    for j, tj in enumerate(tv):
        u = 1.0 - tj
        A[0, 3 + j] = u**5
        A[1, 3 + j] = 5 * u**4
        A[2, 3 + j] = 20 * u**3
        A[3 + j, :3] = [tj**3, tj**4, tj**5]
        for k, tk in enumerate(tv[:j]):
            A[3 + j, 3 + k] = (tj - tk) ** 5
    B = np.zeros((3 + m, d))
    B[0] = g - x0
    B[3:] = V - x0
    coef = np.linalg.solve(A, B)  # (3 + m, d)
    t = np.clip(np.atleast_1d(np.asarray(tau, dtype=np.float64)), 0.0, 1.0)[:, None]
    pos = x0 + t**3 * coef[0] + t**4 * coef[1] + t**5 * coef[2]
    der = 3 * t**2 * coef[0] + 4 * t**3 * coef[1] + 5 * t**4 * coef[2]
    for j, tj in enumerate(tv):
        r = np.maximum(t - tj, 0.0)
        pos = pos + r**5 * coef[3 + j]
        der = der + 5 * r**4 * coef[3 + j]
    # exact rests outside the motion (no rounding residue of the polynomial at tau = 1)
    done = t[:, 0] >= 1.0
    pos[done] = g
    der[done] = 0.0
    der[t[:, 0] <= 0.0] = 0.0
    return pos, der


def _times(total: float, rate_hz: float) -> np.ndarray:
    n = int(round(total * rate_hz)) + 1
    return np.arange(n, dtype=np.float64) / rate_hz


def _check_rate(rate_hz: Any) -> float:
    if (
        isinstance(rate_hz, bool)
        or not isinstance(rate_hz, (int, float))
        or not (math.isfinite(rate_hz) and rate_hz > 0)
    ):
        raise InvalidParameterError(
            f"invalid parameter `rate_hz`: {rate_hz!r} (need a finite number > 0)"
        )
    return float(rate_hz)


def _check_fraction(name: str, value: Any, hi: float = 0.05) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0 <= value <= hi):
        raise InvalidParameterError(
            f"invalid parameter `{name}`: {value!r} (need a number in [0, {hi}])"
        )
    return float(value)


def _check_scale(scale: Any) -> float:
    if (
        isinstance(scale, bool)
        or not isinstance(scale, (int, float))
        or not (math.isfinite(scale) and scale > 0)
    ):
        raise InvalidParameterError(
            f"invalid parameter `scale`: {scale!r} (need a finite number > 0)"
        )
    return float(scale)


def _check_n(n_demos: Any) -> int:
    if isinstance(n_demos, bool) or not isinstance(n_demos, int) or n_demos < 1:
        raise InvalidParameterError(f"invalid parameter `n_demos`: {n_demos!r} (need an int >= 1)")
    return n_demos


def _add_noise(
    positions: list[np.ndarray], noise: float, rng: np.random.Generator
) -> list[np.ndarray]:
    """White Gaussian noise of standard deviation ``noise`` × the clean data's extent."""
    if noise == 0:
        return positions
    allp = np.vstack(positions)
    extent = float(np.max(allp.max(axis=0) - allp.min(axis=0)))
    return [p + rng.normal(0.0, noise * extent, p.shape) for p in positions]


#: Nominal reach [m], in a Panda's workspace: start, goal, and the direction of the via-point bump.
_REACH_START = np.array([0.40, -0.25, 0.25])
_REACH_GOAL = np.array([0.55, 0.20, 0.45])
_REACH_BUMP = np.array([0.5, 0.0, 1.0]) / math.sqrt(1.25)


def reach_demonstrations(
    n_demos: int = 5,
    rate_hz: float = 100.0,
    scale: float = 1.0,
    noise: float = 0.0,
    goal_spread: float = 0.0,
    seed: int = 0,
) -> Demonstrations:
    """3-D minimum-jerk reaches through a via point, resting at both ends.

    Demonstration i starts within ±4 cm (per axis) of (0.40, −0.25, 0.25) m, passes through a via
    point at τ ∈ [0.4, 0.6] that lies 6–12 cm off the straight line (up and forward, plus a
    random sideways part of up to 3 cm), and ends at (0.55, 0.20, 0.45) m; the motion lasts
    1.2–2.0 s, with 0.3–0.6 s of rest before and after (:func:`minimum_jerk_via`).  Peak speeds are
    0.5–0.9 m/s.

    Parameters
    ----------
    n_demos : int
    rate_hz : float
        Sampling rate (samples at t = k / rate_hz, from 0 to the end of the final rest).
    scale : float
        Unit factor: 1 for metres, 1000 for millimetres (positions and velocities scaled).
    noise : float
        Position noise as a fraction of the extent (standard deviation, at most 0.05).  With
        noise the velocities are estimated from the noisy positions (Savitzky-Golay, the
        package's default); without it they are the exact derivatives.
    goal_spread : float
        Each demonstration's goal is moved by a random vector of length up to this fraction of
        the extent (0.7 m · fraction); the set's goal is then the mean of the final points.
    seed : int

    Returns
    -------
    Demonstrations
        Labels ``reach_<i>``.
    """
    n_demos = _check_n(n_demos)
    rate = _check_rate(rate_hz)
    scale = _check_scale(scale)
    noise = _check_fraction("noise", noise)
    goal_spread = _check_fraction("goal_spread", goal_spread)
    rng = np.random.default_rng([17, int(seed)])
    line = _REACH_GOAL - _REACH_START
    side = np.cross(line, _REACH_BUMP)
    side /= np.linalg.norm(side)
    positions, velocities, times = [], [], []
    for _ in range(n_demos):
        start = _REACH_START + rng.uniform(-0.04, 0.04, 3)
        goal = _REACH_GOAL.copy()
        if goal_spread > 0:
            u = rng.normal(size=3)
            goal = goal + u / np.linalg.norm(u) * rng.uniform(0.5, 1.0) * goal_spread * 0.7
        tv = rng.uniform(0.4, 0.6)
        via = start + tv * (goal - start) + rng.uniform(0.06, 0.12) * _REACH_BUMP
        via = via + rng.uniform(-0.03, 0.03) * side
        T = rng.uniform(1.2, 2.0)
        rest0, rest1 = rng.uniform(0.3, 0.6, 2)
        t = _times(rest0 + T + rest1, rate)
        p, dp = minimum_jerk_via((t - rest0) / T, start, goal, via[None, :], [tv])
        positions.append(p * scale)
        velocities.append(dp / T * scale)
        times.append(t)
    labels = [f"reach_{i}" for i in range(n_demos)]
    if noise > 0:
        noisy = _add_noise(positions, noise, rng)
        return Demonstrations.from_arrays(noisy, times_list=times, labels=labels)
    return Demonstrations.from_arrays(
        positions, times_list=times, velocities_list=velocities, labels=labels
    )


def sim_available() -> bool:
    """Whether the Panda cases can be built (mujoco and pinocchio importable)."""
    return all(importlib.util.find_spec(m) is not None for m in ("mujoco", "pinocchio"))


@functools.lru_cache(maxsize=8)
def _panda_recordings(pattern: int, n_demos: int, seed: int) -> tuple[Any, ...]:
    from dsmotion.robot.demos import record_demonstrations
    from dsmotion.robot.panda import build_panda

    return tuple(
        record_demonstrations(build_panda(), pattern, n_demos=n_demos, seed=seed, hold=0.5)
    )


def panda_demonstrations(
    pattern: int = 1,
    n_demos: int = 5,
    rate_hz: float = 1000.0,
    scale: float = 1.0,
    joint_noise: float = 0.0,
    rest_before: float = 0.4,
    seed: int = 0,
) -> Demonstrations:
    """Demonstrations played back on the simulated Panda, recorded in joint space, converted by
    forward kinematics.

    The teacher paths of :func:`dsmotion.robot.demos.teacher_paths` (pattern 1, 2 or 3: a cubic
    Bézier curve with the minimum-jerk time law, 2.5–3.5 s) are tracked by the simulated arm
    (:func:`dsmotion.robot.demos.record_demonstrations`, 1 kHz, 0.5 s of hold at the goal); the
    arm's ``rest_before`` seconds standing at the start before the teacher begins are prepended
    (the first joint sample repeated), optional encoder noise is added to the joint angles, the
    recording is downsampled to ``rate_hz`` (1 kHz divided by an integer) and converted by
    :func:`dsmotion.robot.demos.joint_recordings_to_demonstrations` (Pinocchio forward kinematics,
    Savitzky-Golay velocities) **without** its rest trimming: the rests stay in the data.

    Parameters
    ----------
    pattern : {1, 2, 3}
    n_demos : int
    rate_hz : float
        1000 / k for an integer k (1000, 500, 100, 50, ...).
    scale : float
        1 for metres, 1000 for millimetres.
    joint_noise : float
        Standard deviation [rad] of white noise added to every recorded joint angle.
    rest_before : float
        Seconds of rest before the motion, >= 0.
    seed : int
        Seed of the teacher paths (and of the encoder noise).

    Returns
    -------
    Demonstrations
        Labels ``pattern<p>_demo<i>``; the goal is the mean of the final points.

    Raises
    ------
    InvalidInputError
        mujoco or pinocchio is not installed.
    """
    if not sim_available():
        raise InvalidInputError(
            "the Panda cases need mujoco and pinocchio: pip install 'dsmotion[sim]'"
        )
    from dsmotion.robot.demos import JointRecording, joint_recordings_to_demonstrations

    n_demos = _check_n(n_demos)
    rate = _check_rate(rate_hz)
    scale = _check_scale(scale)
    k = 1000.0 / rate
    if abs(k - round(k)) > 1e-9 or round(k) < 1:
        raise InvalidParameterError(
            f"invalid parameter `rate_hz`: {rate_hz!r} (need 1000 / k for an integer k)"
        )
    if not (isinstance(joint_noise, (int, float)) and 0 <= joint_noise <= 1e-2):
        raise InvalidParameterError(
            f"invalid parameter `joint_noise`: {joint_noise!r} (need [0, 0.01] rad)"
        )
    if not (isinstance(rest_before, (int, float)) and 0 <= rest_before <= 10):
        raise InvalidParameterError(
            f"invalid parameter `rest_before`: {rest_before!r} (need [0, 10] s)"
        )
    recs = _panda_recordings(int(pattern), n_demos, int(seed))
    rng = np.random.default_rng([29, int(seed)])
    out = []
    for r in recs:
        dt = float(np.median(np.diff(r.t)))
        n0 = int(round(rest_before / dt))
        t = np.concatenate([r.t[0] + dt * np.arange(n0), r.t + n0 * dt])
        q = np.vstack([np.repeat(r.q[:1], n0, axis=0), r.q])
        if joint_noise > 0:
            q = q + rng.normal(0.0, joint_noise, q.shape)
        out.append(JointRecording(t, q, r.label))
    demos = joint_recordings_to_demonstrations(out, downsample=int(round(k)), trim_rest_speed=None)
    if scale == 1.0:
        return demos
    return Demonstrations.from_arrays(
        [tr.positions * scale for tr in demos],
        times_list=[tr.times for tr in demos],
        velocities_list=[tr.velocities * scale for tr in demos],
        labels=list(demos.labels),
    )


#: Handwriting-like strokes [m]: start, via points (with their times), goal.
_STROKES: dict[
    str, tuple[tuple[float, float], list[tuple[float, float]], list[float], tuple[float, float]]
] = {
    "s": ((0.16, 0.20), [(0.03, 0.16), (0.14, 0.07)], [0.33, 0.66], (0.0, 0.0)),
    "hook": ((0.0, 0.20), [(0.17, 0.15), (0.12, 0.02)], [0.4, 0.75], (0.0, 0.0)),
    "w": ((0.0, 0.18), [(0.05, 0.02), (0.10, 0.12), (0.15, 0.02)], [0.25, 0.5, 0.75], (0.20, 0.16)),
}


def handwriting_demonstrations(
    stroke: str = "s",
    n_demos: int = 3,
    rate_hz: float = 100.0,
    scale: float = 1.0,
    seed: int = 0,
    csv_folder: str | os.PathLike[str] | None = None,
) -> Demonstrations:
    """2-D handwriting-like demonstrations at rest at both ends, through a CSV file.

    Each demonstration follows the minimum-jerk path (:func:`minimum_jerk_via`) from a start
    within ±1 cm of the stroke's nominal start, through its via points (each moved within
    ±1 cm, times within ±0.03), to the stroke's goal, in 1.5–2.5 s, with 0.3–0.6 s of rest before
    and after.  The set is written with :func:`dsmotion.data.save_csv` in the documented layout
    (``demo, t, x1, x2`` and the ``# goal:`` line, no velocity columns) and read back with
    :func:`dsmotion.data.load_csv`, which estimates the velocities: exactly what
    ``dsmotion fit mine.csv`` sees.

    Parameters
    ----------
    stroke : {"s", "hook", "w"}
    n_demos : int
    rate_hz : float
    scale : float
        1 for metres, 1000 for millimetres.
    seed : int
    csv_folder : path-like, optional
        Where the CSV file is written (kept); default a temporary folder (removed).

    Returns
    -------
    Demonstrations
        Labels ``<stroke>_<i>``.
    """
    from dsmotion.data.io import load_csv, save_csv

    if stroke not in _STROKES:
        raise InvalidParameterError(
            f"invalid parameter `stroke`: {stroke!r} (expected one of {sorted(_STROKES)})"
        )
    n_demos = _check_n(n_demos)
    rate = _check_rate(rate_hz)
    scale = _check_scale(scale)
    s0, vias, tvs, goal = _STROKES[stroke]
    rng = np.random.default_rng([31, int(seed), sorted(_STROKES).index(stroke)])
    positions, times = [], []
    for _ in range(n_demos):
        start = np.array(s0) + rng.uniform(-0.01, 0.01, 2)
        V = np.array(vias) + rng.uniform(-0.01, 0.01, (len(vias), 2))
        tv = np.array(tvs) + rng.uniform(-0.03, 0.03, len(tvs))
        T = rng.uniform(1.5, 2.5)
        rest0, rest1 = rng.uniform(0.3, 0.6, 2)
        t = _times(rest0 + T + rest1, rate)
        p, _ = minimum_jerk_via((t - rest0) / T, start, goal, V, tv)
        positions.append(p * scale)
        times.append(t)
    labels = [f"{stroke}_{i}" for i in range(n_demos)]
    clean = Demonstrations.from_arrays(
        positions, times_list=times, labels=labels, goal=np.array(goal) * scale
    )

    def roundtrip(folder: Path) -> Demonstrations:
        path = folder / f"hand_{stroke}.csv"
        save_csv(clean, path, include_velocity=False)
        return load_csv(path)

    if csv_folder is not None:
        return roundtrip(Path(csv_folder))
    with tempfile.TemporaryDirectory(prefix="dsmotion-hand-") as tmp:
        return roundtrip(Path(tmp))


# --------------------------------------------------------------------------
# the registry
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class CaseSpec:
    """One named synthetic case: which generator, with which arguments.

    Attributes
    ----------
    name : str
    family : {"reach", "panda", "hand"}
    params : dict
        Keyword arguments of the family's generator.
    description : str
    """

    name: str
    family: str
    params: dict[str, Any] = field(default_factory=dict)
    description: str = ""

    @property
    def needs_sim(self) -> bool:
        """Whether building the case needs the ``sim`` extras."""
        return self.family == "panda"

    @property
    def units(self) -> str:
        """``"m"`` or ``"mm"``."""
        return "mm" if self.params.get("scale", 1.0) == 1000.0 else "m"

    @property
    def rate_hz(self) -> float:
        """The sampling rate."""
        default = 1000.0 if self.family == "panda" else 100.0
        return float(self.params.get("rate_hz", default))

    @property
    def n_demos(self) -> int:
        """The number of demonstrations."""
        default = 3 if self.family == "hand" else 5
        return int(self.params.get("n_demos", default))

    def build(self) -> Demonstrations:
        """Generate the case (not cached; :func:`make_case` caches)."""
        gen = {
            "reach": reach_demonstrations,
            "panda": panda_demonstrations,
            "hand": handwriting_demonstrations,
        }
        return gen[self.family](**self.params)


def _reach(name: str, description: str, **params: Any) -> CaseSpec:
    return CaseSpec(name, "reach", params, description)


def _panda(name: str, description: str, **params: Any) -> CaseSpec:
    return CaseSpec(name, "panda", params, description)


def _hand(name: str, description: str, **params: Any) -> CaseSpec:
    return CaseSpec(name, "hand", params, description)


_MM = 1000.0

#: Every named case, in table order.
SYNTHETIC_CASES: dict[str, CaseSpec] = {
    c.name: c
    for c in (
        _reach("reach_1khz_m_5", "5 reaches, 1 kHz, metres", n_demos=5, rate_hz=1000.0, seed=1),
        _reach("reach_100hz_m_5", "5 reaches, 100 Hz, metres", n_demos=5, rate_hz=100.0, seed=1),
        _reach(
            "reach_1khz_mm_5",
            "reach_1khz_m_5 in millimetres",
            n_demos=5,
            rate_hz=1000.0,
            scale=_MM,
            seed=1,
        ),
        _reach(
            "reach_100hz_mm_5",
            "reach_100hz_m_5 in millimetres",
            n_demos=5,
            rate_hz=100.0,
            scale=_MM,
            seed=1,
        ),
        _reach("reach_1khz_m_1", "1 reach, 1 kHz, metres", n_demos=1, rate_hz=1000.0, seed=2),
        _reach(
            "reach_100hz_mm_1",
            "1 reach, 100 Hz, millimetres",
            n_demos=1,
            rate_hz=100.0,
            scale=_MM,
            seed=2,
        ),
        _reach(
            "reach_100hz_m_5_noise1",
            "5 reaches, 100 Hz, noise 1 % of the extent",
            n_demos=5,
            rate_hz=100.0,
            noise=0.01,
            seed=3,
        ),
        _reach(
            "reach_1khz_m_5_noise01",
            "5 reaches, 1 kHz, noise 0.1 % of the extent",
            n_demos=5,
            rate_hz=1000.0,
            noise=0.001,
            seed=3,
        ),
        _reach(
            "reach_100hz_m_5_goals",
            "5 reaches, 100 Hz, goals up to 0.5 % of the extent apart",
            n_demos=5,
            rate_hz=100.0,
            goal_spread=0.005,
            seed=4,
        ),
        _reach(
            "reach_1khz_mm_5_goals_noise02",
            "5 reaches, 1 kHz, mm, goals 0.5 % apart, noise 0.2 %",
            n_demos=5,
            rate_hz=1000.0,
            scale=_MM,
            goal_spread=0.005,
            noise=0.002,
            seed=5,
        ),
        _panda(
            "panda1_1khz_m_5",
            "Panda pattern 1, 5 demos, 1 kHz, metres",
            pattern=1,
            n_demos=5,
            rate_hz=1000.0,
        ),
        _panda(
            "panda2_100hz_m_5",
            "Panda pattern 2, 5 demos, 100 Hz, metres",
            pattern=2,
            n_demos=5,
            rate_hz=100.0,
        ),
        _panda(
            "panda3_100hz_mm_5",
            "Panda pattern 3, 5 demos, 100 Hz, millimetres",
            pattern=3,
            n_demos=5,
            rate_hz=100.0,
            scale=_MM,
        ),
        _panda(
            "panda1_100hz_m_1",
            "Panda pattern 1, 1 demo, 100 Hz, metres",
            pattern=1,
            n_demos=1,
            rate_hz=100.0,
        ),
        _panda(
            "panda2_1khz_m_5_jitter",
            "Panda pattern 2, 5 demos, 1 kHz, encoder noise 2e-5 rad",
            pattern=2,
            n_demos=5,
            rate_hz=1000.0,
            joint_noise=2e-5,
        ),
        _hand("hand_s_100hz_m_3", "handwriting 'S', 3 demos, 100 Hz, metres, via CSV", stroke="s"),
        _hand(
            "hand_hook_100hz_m_3",
            "handwriting hook, 3 demos, 100 Hz, metres, via CSV",
            stroke="hook",
        ),
        _hand(
            "hand_w_50hz_mm_3",
            "handwriting 'W', 3 demos, 50 Hz, millimetres, via CSV",
            stroke="w",
            rate_hz=50.0,
            scale=_MM,
        ),
    )
}


def synthetic_case_names(include_sim: bool | None = None) -> list[str]:
    """The names of the cases, in table order.

    Parameters
    ----------
    include_sim : bool, optional
        Include the Panda cases; default: when :func:`sim_available`.
    """
    if include_sim is None:
        include_sim = sim_available()
    return [n for n, c in SYNTHETIC_CASES.items() if include_sim or not c.needs_sim]


def case_info(name: str) -> CaseSpec:
    """The :class:`CaseSpec` of a case (``synthetic:`` prefix allowed).

    Raises
    ------
    InvalidInputError
        Unknown name; the message lists the known ones.
    """
    if not isinstance(name, str):
        raise InvalidInputError(f"a synthetic case name must be a str, got {type(name).__name__}")
    key = name.removeprefix(DATASET_PREFIX)
    try:
        return SYNTHETIC_CASES[key]
    except KeyError:
        raise InvalidInputError(
            f"unknown synthetic case {name!r}; known: {', '.join(SYNTHETIC_CASES)}"
        ) from None


@functools.cache
def _cached(name: str) -> Demonstrations:
    return SYNTHETIC_CASES[name].build()


def make_case(name: str) -> Demonstrations:
    """The demonstrations of a named case (built once per process; Demonstrations are immutable).

    Parameters
    ----------
    name : str
        A key of :data:`SYNTHETIC_CASES`, optionally prefixed with ``synthetic:``.

    Raises
    ------
    InvalidInputError
        Unknown name, or a Panda case without the sim extras.
    """
    return _cached(case_info(name).name)


def synthetic_cases(
    names: Any = None, include_sim: bool | None = None
) -> dict[str, Demonstrations]:
    """Name → Demonstrations for the given cases (default: every case, see
    :func:`synthetic_case_names`)."""
    if names is None:
        names = synthetic_case_names(include_sim)
    elif isinstance(names, str):
        names = [s.strip() for s in names.split(",") if s.strip()]
    return {case_info(n).name: make_case(n) for n in names}


def parse_dataset_name(name: str) -> str | None:
    """The case name of a ``synthetic:<case>`` dataset name, None for any other string.

    Raises
    ------
    InvalidInputError
        A ``synthetic:`` name whose case is unknown.
    """
    if isinstance(name, str) and name.startswith(DATASET_PREFIX):
        return case_info(name).name
    return None
