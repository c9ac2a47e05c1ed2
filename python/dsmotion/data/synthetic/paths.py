"""The generators of the ``reach_*`` and ``hand_*`` cases (see :mod:`dsmotion.data.synthetic`):
minimum-jerk paths through via points (Flash & Hogan 1985), at rest at both ends."""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from dsmotion.data.demonstrations import Demonstrations
from dsmotion.data.io import load_csv, save_csv
from dsmotion.errors import InvalidParameterError

__all__ = [
    "check_n",
    "check_rate",
    "check_scale",
    "data_extent",
    "handwriting_demonstrations",
    "minimum_jerk_via",
    "reach_demonstrations",
]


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
    x0, g, V, tv = _check_via(start, goal, via_points, via_times)
    coef = _via_coefficients(x0, g, V, tv)  # (3 + m, d)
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


def _check_via(
    start: Any, goal: Any, via_points: Any, via_times: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The arguments of :func:`minimum_jerk_via` as float arrays, checked."""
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
    return x0, g, V, tv


def _via_coefficients(x0: np.ndarray, g: np.ndarray, V: np.ndarray, tv: np.ndarray) -> np.ndarray:
    """a_3, a_4, a_5, c_1..c_m of :func:`minimum_jerk_via` per coordinate, shape (3 + m, d): the
    equations x(1) = g, x'(1) = x''(1) = 0 and x(τ_j) = V_j (Flash & Hogan 1985, Appendix)."""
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
    B = np.zeros((3 + m, x0.shape[0]))
    B[0] = g - x0
    B[3:] = V - x0
    return np.linalg.solve(A, B)


def _times(total: float, rate_hz: float) -> np.ndarray:
    n = int(round(total * rate_hz)) + 1
    return np.arange(n, dtype=np.float64) / rate_hz


def check_rate(rate_hz: Any) -> float:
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


def check_scale(scale: Any) -> float:
    if (
        isinstance(scale, bool)
        or not isinstance(scale, (int, float))
        or not (math.isfinite(scale) and scale > 0)
    ):
        raise InvalidParameterError(
            f"invalid parameter `scale`: {scale!r} (need a finite number > 0)"
        )
    return float(scale)


def check_n(n_demos: Any) -> int:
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
    n_demos = check_n(n_demos)
    rate = check_rate(rate_hz)
    scale = check_scale(scale)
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
    if stroke not in _STROKES:
        raise InvalidParameterError(
            f"invalid parameter `stroke`: {stroke!r} (expected one of {sorted(_STROKES)})"
        )
    n_demos = check_n(n_demos)
    rate = check_rate(rate_hz)
    scale = check_scale(scale)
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
