"""Declarative parameter checks: one table per learner instead of hand-written ``_check_*`` helpers.

A learner declares ``_parameter_constraints = {"max_iter": [Interval(Integral, 1, None)], ...}``
(the same shape as scikit-learn's tables): each parameter maps to a list of accepted forms, and a
value is valid when any of them accepts it.  :func:`validate_params` checks a whole table and
returns the *normalised* values (ints as ``int``, numbers as ``float``, pairs as tuples) without
touching the object, so the learner keeps its constructor arguments exactly as given
(``sklearn.base.clone`` relies on that) and works with the normalised copy.

Every failure is one :class:`~dsmotion.errors.InvalidParameterError` whose message names the
parameter, repeats the value and lists what is accepted::

    invalid parameter `max_iter`: 0 (must be an int in [1, ∞))

The forms
---------
:class:`Interval`   an int or a real number within bounds (finite; ``bool`` is never a number)
:class:`Options`    one of a fixed set of values (strings, ``None``, …)
:class:`Pair`       a number or a ``(first, last)`` pair of numbers, each within an interval
:data:`BOOLEAN`     ``True``/``False`` (also NumPy booleans)
:data:`NONE`        ``None``
:data:`DICT`        a dict (options passed on to another function)
:class:`Points`     a non-empty (m, d) array of finite numbers
:class:`Check`      any predicate with its own description, for what the others do not cover

Cross-parameter rules (``reg > eps_sigma``, ``rho_max > rho_min``) stay in the learner's
``_check_params`` hook, which :meth:`dsmotion.learners._base.Learner._validate_params` calls
after the table.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from numbers import Integral, Real
from typing import Any

import numpy as np

from dsmotion.errors import InvalidParameterError

__all__ = [
    "BOOLEAN",
    "DICT",
    "NONE",
    "Check",
    "Interval",
    "Options",
    "Pair",
    "Points",
    "invalid",
    "validate_params",
    "validate_value",
]


class _Reject(Exception):
    """Internal: a form does not accept the value."""


def invalid(name: str, value: Any, expected: str) -> InvalidParameterError:
    """The one message format: ``invalid parameter `name`: value (must be expected)``."""
    return InvalidParameterError(f"invalid parameter `{name}`: {value!r} (must be {expected})")


def _is_number(value: Any) -> bool:
    return isinstance(value, (Real, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    )


@dataclass(frozen=True)
class Interval:
    """An ``int`` (``kind=Integral``) or finite real (``kind=Real``) within ``[lo, hi]``.

    ``closed`` is ``"both"`` (default), ``"left"``, ``"right"`` or ``"neither"``; ``None`` bounds
    are open-ended.  Reals are normalised to ``float``, ints to ``int``; an integral float
    (``3.0``) is not an int.
    """

    kind: type
    lo: float | None = None
    hi: float | None = None
    closed: str = "both"

    def __post_init__(self) -> None:
        if self.kind not in (Integral, Real):
            raise TypeError("Interval kind must be numbers.Integral or numbers.Real")
        if self.closed not in ("both", "left", "right", "neither"):
            raise TypeError(f"Interval closed={self.closed!r}")

    def describe(self) -> str:
        left = "[" if self.closed in ("both", "left") and self.lo is not None else "("
        right = "]" if self.closed in ("both", "right") and self.hi is not None else ")"
        lo = "-∞" if self.lo is None else f"{self.lo:g}"
        hi = "∞" if self.hi is None else f"{self.hi:g}"
        what = "an int" if self.kind is Integral else "a number"
        return f"{what} in {left}{lo}, {hi}{right}"

    def accept(self, value: Any) -> Any:
        if self.kind is Integral:
            if not isinstance(value, (Integral, np.integer)) or isinstance(value, (bool, np.bool_)):
                raise _Reject
            v: Any = int(value)
        else:
            if not _is_number(value):
                raise _Reject
            v = float(value)
            if not math.isfinite(v):
                raise _Reject
        if self.lo is not None:
            if v < self.lo or (v == self.lo and self.closed in ("right", "neither")):
                raise _Reject
        if self.hi is not None:
            if v > self.hi or (v == self.hi and self.closed in ("left", "neither")):
                raise _Reject
        return v


@dataclass(frozen=True)
class Options:
    """One of ``values`` (compared with ``==``; ``True`` never matches ``1``)."""

    values: tuple[Any, ...]

    def __init__(self, *values: Any) -> None:
        object.__setattr__(self, "values", tuple(values))

    def describe(self) -> str:
        return "one of " + ", ".join(repr(v) for v in self.values)

    def accept(self, value: Any) -> Any:
        for option in self.values:
            if type(value) is type(option) and value == option:
                return option
            if isinstance(option, str) and isinstance(value, str) and value == option:
                return option
        raise _Reject


@dataclass(frozen=True)
class Pair:
    """A number or a ``(first, last)`` pair (list, tuple or length-2 array), each in ``interval``;
    normalised to a ``tuple`` of two floats."""

    interval: Interval

    def describe(self) -> str:
        return f"{self.interval.describe()}, or a (first, last) pair of them"

    def accept(self, value: Any) -> Any:
        if isinstance(value, (list, tuple, np.ndarray)):
            if len(value) != 2:
                raise _Reject
            a, b = value[0], value[1]
        else:
            a = b = value
        return (float(self.interval.accept(a)), float(self.interval.accept(b)))


@dataclass(frozen=True)
class _Simple:
    description: str
    test: Callable[[Any], bool]
    normalise: Callable[[Any], Any]

    def describe(self) -> str:
        return self.description

    def accept(self, value: Any) -> Any:
        if not self.test(value):
            raise _Reject
        return self.normalise(value)


BOOLEAN = _Simple("a bool", lambda v: isinstance(v, (bool, np.bool_)), bool)
NONE = _Simple("None", lambda v: v is None, lambda v: None)
DICT = _Simple("a dict", lambda v: isinstance(v, Mapping), dict)


@dataclass(frozen=True)
class Points:
    """A non-empty (m, d) array of finite numbers (one row per point), normalised to a float
    array; ``min_rows`` rows at least."""

    min_rows: int = 1

    def describe(self) -> str:
        return f"a (m, d) array of finite positions with m >= {self.min_rows}"

    def accept(self, value: Any) -> Any:
        if isinstance(value, (str, bytes)):
            raise _Reject
        try:
            a = np.array(value, dtype=np.float64, ndmin=2)
        except (TypeError, ValueError):
            raise _Reject from None
        if a.ndim != 2 or a.shape[0] < self.min_rows or a.shape[1] == 0:
            raise _Reject
        if not np.all(np.isfinite(a)):
            raise _Reject
        return a


@dataclass(frozen=True)
class Check:
    """``predicate(value)`` true; ``normalise`` (default identity) gives the stored form."""

    description: str
    predicate: Callable[[Any], bool]
    normalise: Callable[[Any], Any] | None = None

    def describe(self) -> str:
        return self.description

    def accept(self, value: Any) -> Any:
        try:
            ok = bool(self.predicate(value))
        except Exception:  # a predicate that cannot even look at the value rejects it
            ok = False
        if not ok:
            raise _Reject
        return value if self.normalise is None else self.normalise(value)


def validate_value(name: str, value: Any, forms: Iterable[Any]) -> Any:
    """The normalised ``value`` if one of ``forms`` accepts it, else :class:`InvalidParameterError`."""
    forms = list(forms)
    for form in forms:
        try:
            return form.accept(value)
        except _Reject:
            continue
    raise invalid(name, value, " or ".join(f.describe() for f in forms))


def validate_params(
    params: Mapping[str, Any], table: Mapping[str, Iterable[Any]]
) -> dict[str, Any]:
    """Check every entry of ``params`` against ``table``; return the normalised values.

    A parameter missing from ``table`` is returned as given (a learner may leave one to its
    ``_check_params`` hook); a table entry with no parameter is a programming error.
    """
    unknown = set(table) - set(params)
    if unknown:
        raise TypeError(f"constraints for parameters that do not exist: {sorted(unknown)}")
    return {
        name: validate_value(name, value, table[name]) if name in table else value
        for name, value in params.items()
    }
