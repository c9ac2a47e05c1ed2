"""LMDS's own convergence check: rollouts from random starts of the 1.5× box and from every
demonstration's start, whose failed paths become rate points of a refitted base.

The check only pays where it can repair (a base named by method whose learner takes
``extra_rate_points``, i.e. SEDS).  Over any other base (a fitted model, the diffeomorphic or
the linear learner) it could only report, and the acceptance check at the end of every fit
(:mod:`dsmotion.learners.acceptance`) measures the same two things on the final model anyway, so
its record is then taken from that report (:func:`record_from_acceptance`) instead of
integrating the model twice.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dsmotion.learners._convergence import box_starts, reach_goal

__all__ = ["box_setup", "demo_reach", "record_from_acceptance"]

#: steps of the demo-start reproductions: 2 × the motion duration at 1/400 of it per step
DEMO_STEPS = 800


def box_setup(demos: Any, n_check: int, check_horizon: float):
    """The box starts and the RK4 step and horizon (steps) of the convergence check: ``n_check``
    starts, ``check_horizon`` × the longest demonstration at twice the metric's step."""
    t_long = float(np.max(demos.durations()))
    dt = 5.0 * t_long / 1000.0  # twice the metric's step: RK4 still follows these smooth flows
    n_steps = max(1, int(round(check_horizon * t_long / dt)))
    starts = box_starts(demos, n_check, np.random.default_rng(np.random.SeedSequence([0, 13])))
    return starts, dt, n_steps


def demo_reach(
    model: Any,
    starts: np.ndarray,
    dts: np.ndarray,
    goal: np.ndarray,
    tol: float,
    n_samples: int = 8,
) -> tuple[np.ndarray, np.ndarray]:
    """RK4 from every demonstration start at once, each row with its own step ``dts[i]`` for
    :data:`DEMO_STEPS` steps (:func:`~dsmotion.learners._convergence.reach_goal` with a step per
    row): row by row the arithmetic of one start at a time (the core evaluates rows
    independently), with 4 core calls per step instead of 4 per step and start.

    Returns
    -------
    reached : ndarray of bool, shape (n,)
    samples : ndarray, shape (n_failed, n_samples, d)
        Positions of the failed rows at ``n_samples`` evenly spaced steps (the last is the end).
    """
    dts = np.asarray(dts, dtype=np.float64).reshape(-1)
    return reach_goal(model, starts, goal, tol, dts, DEMO_STEPS, n_samples=n_samples)


def record_from_acceptance(report: Any) -> dict[str, Any]:
    """The ``convergence_check`` record of a fit whose base cannot be repaired: the acceptance
    check's random-start rate and demo-start arrivals (module docstring)."""
    arrived = [t is not None for t in report.arrival_times]
    return {
        "rounds": 0,
        "reached": float(report.convergence_rate),
        "n_starts": int(report.n_random_starts),
        "demo_starts_reached": float(np.mean(arrived)) if arrived else 1.0,
        "repaired": False,
        "time_s": 0.0,
        "source": "acceptance",
    }
