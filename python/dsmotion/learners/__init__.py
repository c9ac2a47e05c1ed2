"""Learning methods, each registered under a short name.

A *learner* is an object with ``fit(demonstrations) -> DynamicalSystem`` (a model evaluated by the
Rust core). Learners are created by name with :func:`make_learner`, which is how the command line
and the LASA benchmark find them::

    from dsmotion.learners import make_learner, available_methods
    model = make_learner("seds", n_components=5).fit(demos)

The built-in names and where they live:

============== ===================================== ==========================================
name           learner                               what
============== ===================================== ==========================================
linear         dsmotion.learners.linear.LinearBaseline ẋ = −k(x − x*), k from the data, the baseline
seds           dsmotion.learners.seds.SEDS             SEDS (Khansari-Zadeh & Billard 2011)
diffeo         dsmotion.learners.diffeo.Diffeomorphic  fast diffeomorphic matching (Perrin 2016)
diffeo_refined dsmotion.learners.diffeo.Diffeomorphic  the same, refined by cosine similarity
lmds           dsmotion.learners.lmds.LMDS             LMDS over SEDS (Kronander et al. 2015)
lmds_diffeo    dsmotion.learners.lmds.LMDS             LMDS over the diffeomorphic DS
============== ===================================== ==========================================

A method whose module is not present (or fails to import) is simply not *available*;
:func:`register` adds third-party methods (any factory of an object with ``fit(demonstrations)``
returning a model; the built-in ones subclass :class:`Learner`, the shared base class of
:mod:`._base`: parameter tables, ``get_params`` / ``set_params``, ``fit`` from arrays).

Every built-in learner prepares the demonstrations the same way (:func:`._prepare.prepare`: rest
trimming on by default, ``trim_rest=True``), wraps its final model in :class:`dsmotion.SpeedLimitedDS`
at ``speed_limit_factor`` (default 1.25) times the demonstrations' peak speed, and ends ``fit`` with
the acceptance check (:mod:`.acceptance`): ``learner.result_.accepted`` / ``.acceptance``, and a
:class:`dsmotion.FitWarning` with the failing numbers when it fails.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from dsmotion.errors import InvalidParameterError
from dsmotion.learners._base import Learner

__all__ = [
    "Learner",
    "MethodInfo",
    "available_methods",
    "make_learner",
    "method_info",
    "register",
    "registered_methods",
]


@dataclass(frozen=True)
class MethodInfo:
    """A registered method: ``module.attribute(**defaults, **options)`` makes its learner."""

    name: str
    module: str
    attribute: str
    defaults: dict[str, Any] = field(default_factory=dict)
    description: str = ""

    def load(self) -> Callable[..., Learner]:
        return getattr(importlib.import_module(self.module), self.attribute)


_REGISTRY: dict[str, MethodInfo] = {}


def register(
    name: str,
    module: str,
    attribute: str,
    defaults: dict[str, Any] | None = None,
    description: str = "",
) -> None:
    """Register a learner factory ``module.attribute(**defaults, **options)`` under ``name``."""
    if not name or not name.replace("_", "").isalnum():
        raise InvalidParameterError(f"invalid parameter `name`: {name!r} is not a short identifier")
    _REGISTRY[name] = MethodInfo(name, module, attribute, dict(defaults or {}), description)


register(
    "linear", "dsmotion.learners.linear", "LinearBaseline", description="ẋ = −k(x − x*) baseline"
)
register(
    "seds", "dsmotion.learners.seds", "SEDS", description="Stable Estimator of Dynamical Systems"
)
register(
    "diffeo", "dsmotion.learners.diffeo", "Diffeomorphic", description="fast diffeomorphic matching"
)
register(
    "diffeo_refined",
    "dsmotion.learners.diffeo",
    "Diffeomorphic",
    {"refine": True},
    "diffeomorphic matching + cosine refinement",
)
register("lmds", "dsmotion.learners.lmds", "LMDS", {"base": "seds"}, "LMDS over SEDS")
register(
    "lmds_diffeo",
    "dsmotion.learners.lmds",
    "LMDS",
    {"base": "diffeo"},
    "LMDS over the diffeomorphic DS",
)


def method_info(name: str) -> MethodInfo:
    try:
        return _REGISTRY[name]
    except KeyError:
        raise InvalidParameterError(
            f"invalid parameter `method`: unknown method {name!r}; known: {', '.join(sorted(_REGISTRY))}"
        ) from None


def registered_methods() -> list[str]:
    """Every registered method name, available or not, in registration order."""
    return list(_REGISTRY)


def available_methods() -> list[str]:
    """Registered methods whose implementation imports, in registration order."""
    out = []
    for name, info in _REGISTRY.items():
        try:
            info.load()
        except (ImportError, AttributeError):
            continue
        out.append(name)
    return out


def make_learner(name: str, **options: Any) -> Learner:
    """A learner for method ``name``; ``options`` override the method's registered defaults."""
    info = method_info(name)
    try:
        factory = info.load()
    except (ImportError, AttributeError) as e:
        raise InvalidParameterError(
            f"invalid parameter `method`: method {name!r} is not available ({e})"
        ) from e
    return factory(**{**info.defaults, **options})
