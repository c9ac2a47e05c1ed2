"""The parameter table of :class:`~dsmotion.learners.lmds.LMDS` and its cross-parameter rules
(:mod:`dsmotion.learners._validation`)."""

from __future__ import annotations

from numbers import Integral, Real
from types import SimpleNamespace
from typing import Any

import numpy as np

from dsmotion.core import DynamicalSystem
from dsmotion.errors import InvalidParameterError
from dsmotion.learners import available_methods, method_info
from dsmotion.learners._validation import BOOLEAN, DICT, NONE, Check, Interval, Options, invalid

from .targets import FRACTION, KAPPA_MAX, KAPPA_MIN, KINDS, NON_NEGATIVE

__all__ = ["DEFAULT_MAX_POINTS", "ORDERS", "PARAMETER_CONSTRAINTS", "SELECTIONS", "check_params"]

#: data-selection rules
SELECTIONS = ("sparse", "average", "all")
#: orders in which the sparse rule visits the demonstration points
ORDERS = ("time", "demo")

DEFAULT_MAX_POINTS = 200


def _is_base(value: Any) -> bool:
    return isinstance(value, (str, DynamicalSystem)) or callable(getattr(value, "fit", None))


def _length_scales(value: Any) -> np.ndarray:
    """``value`` as a float array of positive finite length scales (0-D or 1-D); raises
    otherwise (the :class:`Check` predicate)."""
    if isinstance(value, (str, bytes)):
        raise TypeError("a string is not a length scale")
    ls = np.asarray(value, dtype=np.float64)
    if ls.ndim > 1 or ls.size == 0 or not np.all(np.isfinite(ls)) or np.any(ls <= 0):
        raise ValueError("not positive finite length scales")
    return ls


def _count(lo: int) -> list[Any]:
    return [Interval(Integral, lo, None)]


_POSITIVE = [Interval(Real, 0.0, None, closed="neither")]
_POSITIVE_OR_NONE = [NONE, *_POSITIVE]
_NON_NEGATIVE_OR_NONE = [NONE, *NON_NEGATIVE]

#: parameter -> accepted forms
PARAMETER_CONSTRAINTS: dict[str, list[Any]] = {
    "base": [Check("a method name, a fitted dsmotion.DynamicalSystem or a learner", _is_base)],
    "base_options": [NONE, DICT],
    "kind": [NONE, Options(*KINDS)],
    "learn_speed": [BOOLEAN],
    "selection": [Options(*SELECTIONS)],
    "order": [Options(*ORDERS)],
    "max_points": _count(1),
    "angle_threshold": _POSITIVE,
    "speed_threshold": _POSITIVE,
    "min_gain": FRACTION,
    "n_passes": _count(1),
    "n_average": _count(1),
    "max_candidates": _count(2),
    "length_scale": [
        NONE,
        Check(
            "a positive number or a (d,) array of them",
            lambda v: _length_scales(v) is not None,
            _length_scales,
        ),
    ],
    "signal_variance": _POSITIVE_OR_NONE,
    "noise_variance": _POSITIVE_OR_NONE,
    "optimize": [BOOLEAN],
    "min_length_scale": _POSITIVE,
    "max_length_scale": _POSITIVE,
    "max_noise_ratio": [Interval(Real, 1e-4, None, closed="neither")],
    "hp_points": _count(2),
    "goal_radius": _NON_NEGATIVE_OR_NONE,
    "blend_width": _NON_NEGATIVE_OR_NONE,
    "goal_fraction": NON_NEGATIVE,
    "blend_fraction": NON_NEGATIVE,
    "kappa_min": KAPPA_MIN,
    "kappa_max": KAPPA_MAX,
    "min_speed": FRACTION,
    "max_overshoot": [NONE, Interval(Real, 1.0, None)],
    "check_convergence": [BOOLEAN],
    "n_check": _count(1),
    "check_horizon": _POSITIVE,
    "max_repairs": _count(0),
    "trim_rest": [BOOLEAN, DICT],
    "speed_limit_factor": _POSITIVE_OR_NONE,
}


def check_params(p: SimpleNamespace) -> None:
    """The rules relating several parameters (and a base name's registration)."""
    if isinstance(p.base, str):
        try:
            method_info(p.base)
        except InvalidParameterError:
            known = ", ".join(available_methods())
            raise invalid(
                "base", p.base, f"a fitted model, a learner or a method name: {known}"
            ) from None
    if p.base_options and not isinstance(p.base, str):
        raise invalid("base_options", p.base_options, "empty unless `base` is a method name")
    if p.max_length_scale < p.min_length_scale:
        raise invalid(
            "max_length_scale", p.max_length_scale, f">= min_length_scale = {p.min_length_scale}"
        )
