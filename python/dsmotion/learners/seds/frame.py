"""What SEDS shares with the learners built on it (LMDS): the normalised coordinates, the speed
limit, rest trimming and the learners' own demo-start check.

Every length a learner uses is relative to the data's extent: training runs in the coordinates
(x − x*)/s of :class:`dsmotion.learners._prepare.Frame`, so a fit in millimetres is the fit in
metres up to the unit.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from dsmotion.core import SpeedLimitedDS
from dsmotion.data.demonstrations import Demonstrations
from dsmotion.errors import InvalidParameterError
from dsmotion.learners._arrival import START_RADIUS, allowed_durations, start_probes
from dsmotion.learners._convergence import reach_goal
from dsmotion.learners._prepare import Frame, data_scale, peak_speed, prepare, rest_starts
from dsmotion.learners.acceptance import motion_durations

__all__ = ["LEARNER_TRIM"]


def _speed_limit(demos: Demonstrations, factor: float | None) -> float | None:
    """``factor`` × the demonstrations' peak speed (:func:`~dsmotion.learners._prepare.peak_speed`
    of the demonstrations as given, before any trimming: the speed the acceptance check compares
    with), or None when ``factor`` is None."""
    return None if factor is None else float(factor) * peak_speed(demos)


def _speed_limited(model: Any, max_speed: float | None) -> Any:
    """``model`` wrapped in :class:`~dsmotion.SpeedLimitedDS` (interfaces §3), or ``model`` itself
    when ``max_speed`` is None."""
    return model if max_speed is None else SpeedLimitedDS(model, max_speed)


def _demo_check(frame: Frame, raw: Demonstrations) -> tuple[np.ndarray, np.ndarray]:
    """Starts (normalised) and time steps of the learners' own demo-start check: those of the
    acceptance check's criterion 1 (:mod:`dsmotion.learners._arrival`), so that the repairs
    answer what the check asks.  The demonstrations' starts as the check takes them (the mean of
    a resting start, :func:`~dsmotion.learners._prepare.rest_start`), then the probes about each
    (:func:`~dsmotion.learners._arrival.start_probes`, 1 % of the data's extent), and 1/400 of
    each one's allowed duration (its motion duration,
    :func:`~dsmotion.learners.acceptance.motion_durations`, less its margin,
    :func:`~dsmotion.learners._arrival.arrival_margins`); :func:`_demo_reach` integrates 800
    steps, the acceptance criterion's 2 × the allowed duration."""
    dts = allowed_durations(raw, motion_durations(raw)) / 400.0
    starts = rest_starts(raw)
    probes, owner = start_probes(starts, START_RADIUS * data_scale(raw))
    return frame.positions(np.vstack([starts, probes])), np.concatenate([dts, dts[owner]])


def _demo_reach(model: Any, starts: np.ndarray, dts: np.ndarray, goal: np.ndarray, tol: float):
    """:func:`~dsmotion.learners._convergence.reach_goal` from every demonstration start for 800
    steps of its own ``dt`` (2 × its motion duration), all starts in one call (a step per row:
    the same as one call per start).  Returns (reached, samples of the failed)."""
    dts = np.asarray(dts, dtype=np.float64).reshape(-1)
    return reach_goal(model, starts, goal, tol, dts, 800, n_samples=8)


#: What ``trim_rest=True`` trims in SEDS and LMDS: the rests at both ends (speed below 5 % of
#: the demonstration's peak, :data:`~dsmotion.learners._prepare.TRIM_DEFAULTS`), but not the start's
#: acceleration phase.  Dropping it too (the shared default's start threshold of 20 %) makes the
#: field fast where the demonstrations start slowly: on LASA (6 shapes) SEDS's ē rose from 0.148
#: to 0.220 (CShape 0.184 → 0.380), and the reaches of the realistic suite arrive from their
#: starts within 2× the motion's duration either way.
LEARNER_TRIM: dict[str, Any] = {"start_relative_threshold": None}


def _prepared(demos: Demonstrations, trim_rest: bool | dict[str, Any]) -> Demonstrations:
    """:func:`~dsmotion.learners._prepare.prepare` with ``trim_rest=True`` meaning
    :data:`LEARNER_TRIM` (a dict is passed on as it is)."""
    on = isinstance(trim_rest, (bool, np.bool_)) and bool(trim_rest)
    opt = dict(LEARNER_TRIM) if on else trim_rest
    return prepare(demos, trim_rest=opt)


def _check_limit_options(trim_rest: Any, speed_limit_factor: Any) -> None:
    """The checks of ``trim_rest`` and ``speed_limit_factor`` for learners without a parameter
    table (SEDS itself declares them in :attr:`SEDS._parameter_constraints`)."""
    if not isinstance(trim_rest, (bool, np.bool_, dict)):
        raise InvalidParameterError(
            f"invalid parameter `trim_rest`: {trim_rest!r} (expected True, False or a dict of "
            "dsmotion.data.preprocess.trim_rest options)"
        )
    if speed_limit_factor is not None:
        v = speed_limit_factor
        number = isinstance(v, (int, float, np.integer, np.floating))
        if isinstance(v, (bool, np.bool_)) or not number or not (math.isfinite(v) and v > 0):
            raise InvalidParameterError(
                f"invalid parameter `speed_limit_factor`: {v!r} (must be a positive finite number "
                "or None)"
            )
