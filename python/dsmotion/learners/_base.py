"""The interface every learner shares: :class:`Learner`.

A learner is an estimator in the scikit-learn sense (Buitinck et al. 2013, "API design for machine
learning software: experiences from the scikit-learn project"):

- the constructor only *stores* its keyword arguments, under their own names and exactly as given
  (so ``sklearn.base.clone`` rebuilds an equal learner); it also validates them, so a typo fails
  where it was written, but it never replaces a value by a normalised copy;
- :meth:`get_params` / :meth:`set_params` read and change them (``set_params`` validates and
  leaves the learner unchanged on error);
- :meth:`fit` validates the parameters once more (they may have been set since), converts the
  data (:func:`to_demonstrations`: a :class:`~dsmotion.data.Demonstrations`, a
  :class:`~dsmotion.data.Trajectory`, or position arrays with ``dt`` or ``t``) and learns;
- what was learnt ends in an underscore: ``model_``, ``result_`` (with ``accepted`` and
  ``acceptance``), ``metadata_`` (a JSON-able training summary for model files).

One difference from scikit-learn, on purpose: ``fit`` returns the fitted *model* (a
:class:`dsmotion.DynamicalSystem` evaluated by the Rust core), not the learner.  A learner is used
once to produce a model, and ``model = SEDS().fit(demos)`` reads as what it does; the learner stays
reachable as usual (``learner.fit(demos)`` then ``learner.model_``).  Pipelines that need
``fit(...) is learner`` are not a use case here: a DS is not a transformer or a predictor of y.

Subclasses declare ``_parameter_constraints`` (:mod:`dsmotion.learners._validation`), implement
``_fit(demos, params)`` where ``params`` is the namespace of normalised values, and may override
``_check_params(params)`` for rules that relate several parameters.
"""

from __future__ import annotations

import contextvars
import functools
import inspect
from collections.abc import Mapping, Sequence
from types import SimpleNamespace
from typing import Any, ClassVar

import numpy as np

from dsmotion._json import jsonable
from dsmotion.data._checks import in_seconds
from dsmotion.data.demonstrations import Demonstrations, Trajectory
from dsmotion.errors import (
    DemonstrationError,
    InvalidInputError,
    InvalidParameterError,
    NotFittedError,
)
from dsmotion.learners._prepare import check_recordings
from dsmotion.learners._validation import validate_params

__all__ = ["Learner", "to_demonstrations"]


def to_demonstrations(data: Any, *, dt: Any = None, t: Any = None) -> Demonstrations:
    """The training data of :meth:`Learner.fit` as a :class:`Demonstrations`.

    Parameters
    ----------
    data : Demonstrations, Trajectory, array_like (T, d), or a sequence of them
        A set, one trajectory (its end is the goal), one (T, d) array of positions, or a list of
        (T_n, d) position arrays (velocities are estimated, as in
        :meth:`Demonstrations.from_arrays`).
    dt : float, optional
        Sample period of position arrays (seconds).
    t : array_like or sequence of array_like, optional
        Sample times instead of ``dt``: one (T,) array for one demonstration, or one per
        demonstration.

    Raises
    ------
    InvalidInputError
        ``dt``/``t`` given with a Demonstrations or Trajectory (they carry their times), both
        given, neither given for arrays, or data of another type.
    DemonstrationError
        Bad positions (the message names the demonstration).
    """
    if isinstance(data, (Demonstrations, Trajectory)):
        if dt is not None or t is not None:
            raise InvalidInputError(
                f"invalid argument `{'dt' if dt is not None else 't'}`: a "
                f"{type(data).__name__} carries its own times; pass dt or t only with arrays"
            )
        return data if isinstance(data, Demonstrations) else Demonstrations([data])
    if isinstance(data, (str, bytes, Mapping)) or data is None:
        raise InvalidInputError(
            "invalid argument `demonstrations`: expected a Demonstrations, a Trajectory, a (T, d) "
            f"array or a list of them, got {type(data).__name__}"
        )
    if dt is not None and t is not None:
        raise InvalidInputError("invalid arguments `dt` and `t`: give one of them, not both")
    if dt is None and t is None:
        raise InvalidInputError(
            "invalid argument `dt`: position arrays need their sample period dt (seconds) or "
            "their sample times t"
        )
    # a numeric 1-D array is one demonstration of 1-D positions, as in a list (from_arrays)
    single = isinstance(data, np.ndarray) and (
        data.ndim == 2 or (data.ndim == 1 and data.dtype != object)
    )
    if not single and isinstance(data, Sequence) and data and _is_row_list(data):
        single = True  # a nested list of rows, e.g. [[0, 0], [1, 1], ...]
    positions = [data] if single else list(data)
    if any(isinstance(p, (Trajectory, Demonstrations)) for p in positions):
        raise InvalidInputError(
            "invalid argument `demonstrations`: a list must hold position arrays, not "
            "Trajectory/Demonstrations objects (use Demonstrations([...]))"
        )
    times = None
    if t is not None:
        if isinstance(t, np.ndarray) and t.ndim == 2 and 1 in t.shape and len(positions) == 1:
            t = t.reshape(-1)  # a column (T, 1) or row (1, T) of one demonstration's times
        if isinstance(t, np.ndarray) and t.ndim == 2 and t.shape[0] != len(positions):
            raise InvalidInputError(
                f"invalid argument `t`: shape {t.shape} for {len(positions)} demonstration(s); "
                "give one row of times per demonstration"
                + (" (pass t.T)" if t.shape[1] == len(positions) else "")
            )
        # One flat time array goes with one demonstration; otherwise one array per demonstration.
        times = [t] if (single or len(positions) == 1) and _flat(t) else list(t)
    return Demonstrations.from_arrays(positions, times_list=times, dt=dt)


def _is_row_list(data: Sequence[Any]) -> bool:
    first = data[0]
    return isinstance(first, Sequence) and bool(first) and np.isscalar(first[0])


def _flat(t: Any) -> bool:
    """True when ``t`` is one demonstration's times (numbers or clock values), not a list."""
    try:
        a = np.asarray(in_seconds("times", t))
        if a.dtype.kind not in "biufc":  # complex is one flat array, refused by name later
            a = a.astype(np.float64)
    except (TypeError, ValueError, DemonstrationError):
        return False
    return a.ndim == 1


#: True while a ``fit`` runs: the fits it makes of base learners (LMDS's SEDS or diffeo base)
#: skip :func:`check_recordings`, which the outer fit ran on the data as given (its warnings
#: came once per demonstration, not twice).
_RECORDINGS_CHECKED: contextvars.ContextVar[bool] = contextvars.ContextVar(
    "dsmotion_recordings_checked", default=False
)


class Learner:
    """Base class of the learners (module docstring)."""

    #: parameter name -> accepted forms (:mod:`dsmotion.learners._validation`).
    _parameter_constraints: ClassVar[dict[str, list[Any]]] = {}

    # --- parameters ---------------------------------------------------------------------------
    @classmethod
    def _get_param_names(cls) -> list[str]:
        """The constructor's keyword parameters (no ``*args``/``**kwargs`` allowed), read from its
        signature once per class and constructor (``inspect.signature`` costs ~0.1 ms, and every
        fit asks three times)."""
        return list(_param_names(cls, cls.__init__))

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """The constructor arguments, as given (``deep`` is accepted for scikit-learn; learners hold
        no nested estimators)."""
        return {name: getattr(self, name) for name in self._get_param_names()}

    def set_params(self, **params: Any) -> Learner:
        """Change constructor arguments; validated at once, and nothing changes when one is
        invalid.  Returns the learner."""
        names = self._get_param_names()
        for name in params:
            if name not in names:
                raise InvalidParameterError(
                    f"invalid parameter `{name}`: {type(self).__name__} has no such option; "
                    f"options: {', '.join(names)}"
                )
        self._validate_params({**self.get_params(), **params})
        for name, value in params.items():
            setattr(self, name, value)
        return self

    def _validate_params(self, params: Mapping[str, Any] | None = None) -> SimpleNamespace:
        """The normalised parameters (``params`` or the learner's own) as a namespace."""
        raw = self.get_params() if params is None else dict(params)
        p = SimpleNamespace(**validate_params(raw, self._parameter_constraints))
        self._check_params(p)
        return p

    def _check_params(self, p: SimpleNamespace) -> None:
        """Rules relating several parameters; raise :class:`InvalidParameterError`."""

    @classmethod
    def parameter_names(cls) -> list[str]:
        """The options this learner takes (for command lines and benches)."""
        return cls._get_param_names()

    def params_jsonable(self) -> dict[str, Any]:
        """The parameters as JSON-able values (:func:`dsmotion._json.jsonable`: tuples and arrays
        as lists, non-finite numbers as None)."""
        return {k: jsonable(v) for k, v in self.get_params().items()}

    def __repr__(self) -> str:
        sig = inspect.signature(type(self).__init__)
        shown = []
        for name, value in self.get_params().items():
            default = sig.parameters[name].default
            if _differs(value, default):
                shown.append(f"{name}={value!r}")
        return f"{type(self).__name__}({', '.join(shown)})"

    # --- fitting ------------------------------------------------------------------------------
    def fit(self, demonstrations: Any, *, dt: Any = None, t: Any = None) -> Any:
        """Learn a model from ``demonstrations`` (see :func:`to_demonstrations` for the forms) and
        return it (a :class:`dsmotion.DynamicalSystem`); also stored as ``model_``."""
        p = self._validate_params()
        demos = to_demonstrations(demonstrations, dt=dt, t=t)
        if _RECORDINGS_CHECKED.get():  # a base learner's fit inside LMDS's: checked once already
            return self._fit(demos, p)
        check_recordings(demos)
        token = _RECORDINGS_CHECKED.set(True)
        try:
            return self._fit(demos, p)
        finally:
            _RECORDINGS_CHECKED.reset(token)

    def _fit(self, demos: Demonstrations, p: SimpleNamespace) -> Any:  # pragma: no cover
        raise NotImplementedError

    def training_metadata(self) -> dict[str, Any] | None:
        """``metadata_`` as JSON-able data, or None before ``fit`` / for a learner without one."""
        try:
            meta = self.metadata_
        except (AttributeError, NotFittedError):
            return None
        if callable(meta):
            meta = meta()
        return jsonable(meta) if isinstance(meta, Mapping) else None


@functools.lru_cache(maxsize=256)
def _param_names(cls: type, init: Any) -> tuple[str, ...]:
    """:meth:`Learner._get_param_names` of ``cls`` whose constructor is ``init`` (part of the
    key, so a class whose ``__init__`` is replaced is read again)."""
    sig = inspect.signature(init)
    names = []
    for name, p in sig.parameters.items():
        if name == "self":
            continue
        if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            raise TypeError(f"{cls.__name__}.__init__ must not take *args or **kwargs")
        names.append(name)
    return tuple(names)


def _differs(value: Any, default: Any) -> bool:
    if default is inspect.Parameter.empty:
        return True
    try:
        same = value is default or bool(np.all(value == default))
        if isinstance(value, (list, tuple)) != isinstance(default, (list, tuple)):
            same = False
    except (TypeError, ValueError):
        same = False
    return not same
