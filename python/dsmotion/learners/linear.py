"""The ``linear`` baseline: ẋ = −k(x − x*), globally asymptotically stable, learned from nothing but
the goal of the demonstrations (and, by default, their time scale)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Real
from types import SimpleNamespace
from typing import Any, ClassVar

import numpy as np

from dsmotion.core import LinearDS, SpeedLimitedDS
from dsmotion.data.demonstrations import Demonstrations

from ._base import Learner
from ._prepare import data_scale, peak_speed, prepare
from ._validation import BOOLEAN, DICT, NONE, Interval
from .acceptance import GOAL_FRACTION, AcceptanceReport, finish_fit

__all__ = ["LinearBaseline", "LinearResult"]


@dataclass
class LinearResult:
    """Training summary of :class:`LinearBaseline` (``learner.result_``).

    Attributes
    ----------
    gain : float
        k (1/s).
    peak_speed : float
        The demonstrations' peak speed (data units / s).
    max_speed : float or None
        v_max of the final :class:`dsmotion.SpeedLimitedDS` (None: no limit).
    accepted : bool or None
    acceptance : AcceptanceReport or None
    """

    gain: float = float("nan")
    peak_speed: float = float("nan")
    max_speed: float | None = None
    accepted: bool | None = None
    acceptance: AcceptanceReport | None = None


class LinearBaseline(Learner):
    """ẋ = −k·(x − x*) with x* the demonstrations' goal.

    Parameters
    ----------
    gain : float or None
        Positive rate k (1/s).  ``None`` (the default) takes it from the data: the smallest k with
        which every demonstration's start reaches the goal tolerance of the acceptance check (1 %
        of the extent) within that demonstration's duration, k = max_n ln(‖x_n,0 − x*‖/tol)/T_n
        (e^{−kt} decay); 1.0 was the fixed rate of earlier versions.
    trim_rest : bool or dict
        Rest trimming of :func:`dsmotion.learners._prepare.prepare` before the durations are
        measured (default on).
    speed_limit_factor : float or None
        The model is :class:`dsmotion.SpeedLimitedDS` with v_max this factor times the
        demonstrations' peak speed (default 1.25; None: the bare linear system).
    """

    _parameter_constraints: ClassVar[dict[str, list[Any]]] = {
        "gain": [Interval(Real, 0.0, None, closed="neither"), NONE],
        "trim_rest": [BOOLEAN, DICT],
        "speed_limit_factor": [Interval(Real, 0.0, None, closed="neither"), NONE],
    }

    def __init__(
        self,
        gain: float | None = None,
        trim_rest: bool | dict[str, Any] = True,
        speed_limit_factor: float | None = 1.25,
    ) -> None:
        self.gain = gain
        self.trim_rest = trim_rest
        self.speed_limit_factor = speed_limit_factor
        self._validate_params()

    def _fit(self, demonstrations: Demonstrations, p: SimpleNamespace) -> LinearDS | SpeedLimitedDS:
        """The model for ``demonstrations``; also ``self.model_``.  ``self.result_`` gets the
        acceptance check (a :class:`~dsmotion.errors.FitWarning` when it fails)."""
        given = demonstrations
        demos = prepare(given, trim_rest=p.trim_rest)
        goal = np.asarray(demos.goal, dtype=float)
        res = LinearResult()
        if p.gain is None:
            tol = GOAL_FRACTION * data_scale(demos)
            k = 0.0
            for tr in demos:
                dist = float(np.linalg.norm((tr.start - goal) / tol))
                if dist > 1.0 and tr.duration > 0:
                    k = max(k, math.log(dist) / tr.duration)
            res.gain = k if k > 0 else 1.0
        else:
            res.gain = p.gain
        model: LinearDS | SpeedLimitedDS = LinearDS(-res.gain * np.eye(goal.size), goal)
        res.peak_speed = peak_speed(given)  # as the acceptance check measures it
        if p.speed_limit_factor is not None:
            res.max_speed = p.speed_limit_factor * res.peak_speed
            model = SpeedLimitedDS(model, res.max_speed)
        self.model_ = model
        self.result_ = res
        finish_fit(self, model, given)
        return model
