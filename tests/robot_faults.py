"""Faulty models and components for the robot-loop tests and ``scripts/loop_equivalence.py``.

Each fails in a fixed tick, so that a test (or the equivalence check) can put a fault at a known
place of a run: a model that raises, turns NaN or overflows the core, an IK solver or a rate
limiter that raises.
"""

from __future__ import annotations

import numpy as np

import dsmotion


class RaiseAt:
    """A Python vector field that raises after ``n`` calls (t = n ms)."""

    def __init__(self, goal, n, exc=None):
        self.goal = np.asarray(goal, float)
        self.dim = 3
        self.n = n
        self.exc = RuntimeError("model failed") if exc is None else exc
        self.calls = 0

    def velocity(self, x):
        self.calls += 1
        if self.calls > self.n:
            raise self.exc
        return -2.0 * (np.asarray(x) - self.goal)


class NaNAfter(RaiseAt):
    def velocity(self, x):
        self.calls += 1
        if self.calls > self.n:
            return np.full(3, np.nan)
        return -2.0 * (np.asarray(x) - self.goal)


class CoreOverflowAfter:
    """Core models (Rust, ``velocity_into``): a gain-2 LinearDS for ``n`` calls, then a
    LinearDS(−1e300·I) asked at a point 1e10 m from its goal, where the velocity overflows and
    the core raises InvalidInputError."""

    def __init__(self, goal, n):
        self.ok = dsmotion.LinearDS(-2.0 * np.eye(3), goal)
        self.huge = dsmotion.LinearDS(-1e300 * np.eye(3), goal)
        self.goal = self.ok.goal
        self.dim = 3
        self.n = n
        self.calls = 0
        self.far = self.goal + 1e10

    def velocity_into(self, x, out):
        self.calls += 1
        if self.calls <= self.n:
            return self.ok.velocity_into(x, out)
        return self.huge.velocity_into(self.far, out)


class FailingIK:
    """Wraps the loop's DifferentialIK; its solver raises after ``n`` calls (a fault outside the
    model)."""

    def __init__(self, ik, n):
        self._ik = ik
        self.n = n

    def __getattr__(self, name):
        return getattr(self._ik, name)

    def solver(self):
        f = self._ik.solver()
        calls = [0]

        def g(J, q, task, out):
            calls[0] += 1
            if calls[0] > self.n:
                raise np.linalg.LinAlgError("IK failed")
            return f(J, q, task, out)

        return g


def failing_stepper(limiter, n):
    """A replacement for ``limiter.stepper``: its steppers raise FloatingPointError after ``n``
    calls in all (set ``limiter.stepper = failing_stepper(limiter, n)`` before the run)."""
    good, calls = limiter.stepper, [0]

    def stepper():
        f = good()

        def step(target, out):
            calls[0] += 1
            if calls[0] > n:
                raise FloatingPointError("limiter failed")
            return f(target, out)

        return step

    return stepper
