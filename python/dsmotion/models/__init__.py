"""Deprecated alias of :mod:`dsmotion.learners` (the learners were called ``dsmotion.models``
before 0.2; the models themselves are :class:`dsmotion.SEDSModel` & co.).

``import dsmotion.models`` and ``from dsmotion.models.seds import SEDS`` keep working, with a
:class:`DeprecationWarning`; new code imports :mod:`dsmotion.learners`.
"""

from __future__ import annotations

import importlib
import sys
import warnings

warnings.warn(
    "dsmotion.models is deprecated: import dsmotion.learners instead",
    DeprecationWarning,
    stacklevel=2,
)

from dsmotion.learners import *  # noqa: E402,F403
from dsmotion.learners import __all__  # noqa: E402,F401

_SUBMODULES = ("seds", "diffeo", "lmds", "linear", "acceptance")


def __getattr__(name: str):
    if name in _SUBMODULES:
        module = importlib.import_module(f"dsmotion.learners.{name}")
        sys.modules[f"{__name__}.{name}"] = module
        return module
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


for _name in _SUBMODULES:
    # `from dsmotion.models.seds import SEDS` resolves through sys.modules.
    sys.modules.setdefault(
        f"{__name__}.{_name}", importlib.import_module(f"dsmotion.learners.{_name}")
    )
