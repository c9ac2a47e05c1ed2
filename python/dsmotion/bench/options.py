"""The checks of the benchmark's arguments: methods, learner options, shapes, protocols, numbers."""

from __future__ import annotations

import hashlib
import inspect
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dsmotion.bench.common import PROTOCOLS, error_text, jsonable
from dsmotion.errors import InvalidInputError, InvalidParameterError
from dsmotion.metrics import METRIC_NAMES

__all__ = [
    "check_int",
    "check_learner_options",
    "check_method_options",
    "check_methods",
    "check_metrics",
    "check_protocols",
    "check_shapes",
    "config_key",
    "learner_parameters",
]


def _load(method: str, what: str = "method") -> Any:
    from dsmotion import learners as registry

    info = registry.method_info(method)  # unknown -> InvalidParameterError naming the known ones
    try:
        return info.load()
    except (ImportError, AttributeError) as exc:
        raise InvalidParameterError(
            f"invalid parameter `{what}`: method {method!r} is not available ({error_text(exc)}); "
            f"available: {', '.join(registry.available_methods())}"
        ) from None


def check_methods(methods: Any) -> list[str]:
    """Registered, available method names, each once (default: every available one)."""
    from dsmotion import learners as registry

    if methods is None:
        names = registry.available_methods()
        if not names:
            raise InvalidParameterError(
                "invalid parameter `methods`: no learning method is available"
            )
        return names
    if isinstance(methods, str):
        methods = [m.strip() for m in methods.split(",") if m.strip()]
    names = list(methods)
    if not names:
        raise InvalidParameterError("invalid parameter `methods`: empty list")
    seen = set()
    for m in names:
        if not isinstance(m, str):
            raise InvalidParameterError(f"invalid parameter `methods`: {m!r} is not a method name")
        if m in seen:
            raise InvalidParameterError(f"invalid parameter `methods`: {m!r} appears twice")
        seen.add(m)
        _load(m, "methods")
    return names


def learner_parameters(method: str) -> list[str] | None:
    """The options the method's learner takes, or None when it takes any keyword.

    A :class:`dsmotion.learners._base.Learner` lists them itself (``parameter_names()``); for any
    other factory they are read from its signature.

    Raises
    ------
    InvalidParameterError
        Unknown or unavailable method.
    """
    from dsmotion.learners._base import Learner

    factory = _load(method)
    if isinstance(factory, type) and issubclass(factory, Learner):
        return list(factory.parameter_names())
    try:
        params = inspect.signature(factory).parameters
    except (TypeError, ValueError):
        return None
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return None
    return [
        n
        for n, p in params.items()
        if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and n != "self"
    ]


def check_learner_options(method: str, options: Mapping[str, Any]) -> None:
    """Reject options that the method's learner does not take, naming those it does take.

    Raises
    ------
    InvalidParameterError
        Unknown or unavailable method, or an option the learner has no parameter for (a factory
        that is not a :class:`~dsmotion.learners._base.Learner` and takes ``**kwargs`` accepts
        anything here).
    """
    accepted = learner_parameters(method)
    if accepted is None:
        return
    unknown = [k for k in options if k not in accepted]
    if unknown:
        raise InvalidParameterError(
            f"invalid parameter: method {method!r} takes no option {unknown[0]!r}; "
            f"its options: {', '.join(accepted) or '(none)'}"
        )


def check_method_options(
    method_options: Mapping[str, Any] | None, names: Sequence[str]
) -> dict[str, dict[str, Any]]:
    """``{method: options}`` for methods among ``names``, each option one the learner takes."""
    opts: dict[str, dict[str, Any]] = {}
    for m, o in (method_options or {}).items():
        if m not in names:
            raise InvalidParameterError(
                f"invalid parameter `method_options`: options given for {m!r}, which is not "
                f"among the methods run ({', '.join(names)})"
            )
        if not isinstance(o, Mapping):
            raise InvalidParameterError(
                f"invalid parameter `method_options`: options of {m!r} must be a mapping"
            )
        check_learner_options(m, o)
        opts[m] = dict(o)
    return opts


def check_shapes(shapes: Any, folder: str | None) -> list[str]:
    """Canonical LASA shape names, each once (default: all 30)."""
    from dsmotion.data import lasa_shapes
    from dsmotion.data.lasa import _canonical

    if shapes is None:
        return list(lasa_shapes())
    if isinstance(shapes, str):
        shapes = [s.strip() for s in shapes.split(",") if s.strip()]
    out: list[str] = []
    for s in shapes:
        if not isinstance(s, str):
            raise InvalidInputError(f"invalid `shapes`: {s!r} is not a shape name")
        c = _canonical(s)
        if c is None:
            if folder is not None and (Path(folder) / f"{s}.mat").is_file():
                c = s
            else:
                raise InvalidInputError(
                    f"unknown LASA shape {s!r}; valid names: {', '.join(lasa_shapes())}"
                )
        if c in out:
            raise InvalidInputError(f"invalid `shapes`: {c!r} appears twice")
        out.append(c)
    if not out:
        raise InvalidInputError("invalid `shapes`: empty list")
    return out


def check_protocols(protocols: Any) -> list[str]:
    """Protocol names among :data:`~dsmotion.bench.common.PROTOCOLS`, each once."""
    if isinstance(protocols, str):
        protocols = [p.strip() for p in protocols.split(",") if p.strip()]
    out = []
    for p in protocols:
        if p not in PROTOCOLS:
            raise InvalidInputError(f"unknown protocol {p!r}; valid: {', '.join(PROTOCOLS)}")
        if p not in out:
            out.append(p)
    if not out:
        raise InvalidInputError("invalid `protocols`: empty list")
    return out


def check_metrics(metrics: Any) -> list[str]:
    """Metric names among :data:`dsmotion.metrics.METRIC_NAMES` (default: all)."""
    if metrics is None:
        return list(METRIC_NAMES)
    metric_list = [metrics] if isinstance(metrics, str) else list(metrics)
    bad = [m for m in metric_list if m not in METRIC_NAMES]
    if bad or not metric_list:
        raise InvalidInputError(f"unknown metric(s) {bad}; valid names: {', '.join(METRIC_NAMES)}")
    return metric_list


def check_int(name: str, v: Any, lo: int, allow_none: bool = False) -> int | None:
    """``v`` as an int ``>= lo`` (or None when allowed)."""
    if v is None and allow_none:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
        raise InvalidInputError(f"invalid `{name}`: must be an int >= {lo}, got {v!r}")
    return int(v)


def config_key(job_fields: Mapping[str, Any]) -> str:
    """A short fingerprint of a job's configuration (its partial file is reused only when the
    fingerprint matches)."""
    text = json.dumps(jsonable(job_fields), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]
