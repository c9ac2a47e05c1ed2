"""The ``linear`` baseline: ẋ = −k(x − x*), globally asymptotically stable, learned from nothing but
the goal of the demonstrations (and, by default, their time scale)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from dsmotion.core import LinearDS, SpeedLimitedDS
from dsmotion.errors import InvalidParameterError

from ._prepare import as_demonstrations, data_scale, peak_speed, prepare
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


class LinearBaseline:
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

    def __init__(
        self,
        gain: float | None = None,
        trim_rest: bool | dict[str, Any] = True,
        speed_limit_factor: float | None = 1.25,
    ) -> None:
        if gain is not None and not (
            isinstance(gain, (int, float, np.integer, np.floating))
            and not isinstance(gain, bool)
            and np.isfinite(gain)
            and gain > 0
        ):
            raise InvalidParameterError(
                f"invalid parameter `gain`: {gain!r} (must be positive and finite)"
            )
        if not isinstance(trim_rest, (bool, np.bool_, dict)):
            raise InvalidParameterError(
                f"invalid parameter `trim_rest`: {trim_rest!r} (expected True, False or a dict)"
            )
        if speed_limit_factor is not None and not (
            isinstance(speed_limit_factor, (int, float, np.integer, np.floating))
            and not isinstance(speed_limit_factor, bool)
            and np.isfinite(speed_limit_factor)
            and speed_limit_factor > 0
        ):
            raise InvalidParameterError(
                f"invalid parameter `speed_limit_factor`: {speed_limit_factor!r} (must be positive and finite, or None)"
            )
        self.gain = None if gain is None else float(gain)
        self.trim_rest = trim_rest if isinstance(trim_rest, dict) else bool(trim_rest)
        self.speed_limit_factor = None if speed_limit_factor is None else float(speed_limit_factor)

    def fit(self, demonstrations) -> LinearDS | SpeedLimitedDS:
        """The model for ``demonstrations`` (Demonstrations or Trajectory); also ``self.model_``.
        ``self.result_`` gets the acceptance check (a :class:`~dsmotion.errors.FitWarning` when
        it fails)."""
        given = as_demonstrations(demonstrations)
        demos = prepare(given, trim_rest=self.trim_rest)
        goal = np.asarray(demos.goal, dtype=float)
        res = LinearResult()
        if self.gain is None:
            tol = GOAL_FRACTION * data_scale(demos)
            k = 0.0
            for tr in demos:
                dist = float(np.linalg.norm((tr.start - goal) / tol))
                if dist > 1.0 and tr.duration > 0:
                    k = max(k, math.log(dist) / tr.duration)
            res.gain = k if k > 0 else 1.0
        else:
            res.gain = self.gain
        model: LinearDS | SpeedLimitedDS = LinearDS(-res.gain * np.eye(goal.size), goal)
        res.peak_speed = peak_speed(given)  # as the acceptance check measures it
        if self.speed_limit_factor is not None:
            res.max_speed = self.speed_limit_factor * res.peak_speed
            model = SpeedLimitedDS(model, res.max_speed)
        self.model_ = model
        self.result_ = res
        finish_fit(self, model, given)
        return model
