"""dsmotion: learn stable dynamical systems from demonstrations and run them in real time.

The evaluators live in a Rust core (``dsmotion._core``, re-exported by :mod:`dsmotion.core`);
training, data handling, metrics, plots and the robot loop are Python.
"""

from __future__ import annotations

from dsmotion.core import (
    INVERTIBILITY_BOUND,
    DiffeomorphicDS,
    DynamicalSystem,
    GaussianProcess,
    GMRModel,
    LinearDS,
    LMDSModel,
    LocalTranslation,
    SEDSModel,
    SpeedLimitedDS,
    SpeedModulatedDS,
    TranslationChain,
    load_model,
    load_model_with_metadata,
    logistic_start,
    matrix_from_angle,
    matrix_from_compact_axis_angle,
    model_from_json,
)
from dsmotion.errors import (
    ConvergenceError,
    DemonstrationError,
    DemonstrationWarning,
    DsmotionError,
    FitWarning,
    InvalidInputError,
    InvalidParameterError,
    ModelFileError,
    NotFittedError,
    SafetyStop,
    ShapeWarning,
)

__version__ = "0.1.0"

# Learners and data types are imported on first use, so `import dsmotion` stays light (the
# real-time path needs only the core).
_LAZY = {
    "SEDS": "dsmotion.learners.seds",
    "Diffeomorphic": "dsmotion.learners.diffeo",
    "LMDS": "dsmotion.learners.lmds",
    "LinearBaseline": "dsmotion.learners.linear",
    "make_learner": "dsmotion.learners",
    "available_methods": "dsmotion.learners",
    "Demonstrations": "dsmotion.data",
    "Trajectory": "dsmotion.data",
    "load_lasa": "dsmotion.data",
}


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'dsmotion' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "INVERTIBILITY_BOUND",
    "LMDS",
    "SEDS",
    "ConvergenceError",
    "DemonstrationError",
    "DemonstrationWarning",
    "Demonstrations",
    "Diffeomorphic",
    "DiffeomorphicDS",
    "DsmotionError",
    "DynamicalSystem",
    "FitWarning",
    "GMRModel",
    "GaussianProcess",
    "InvalidInputError",
    "InvalidParameterError",
    "LMDSModel",
    "LinearBaseline",
    "LinearDS",
    "LocalTranslation",
    "ModelFileError",
    "NotFittedError",
    "SEDSModel",
    "SafetyStop",
    "ShapeWarning",
    "SpeedLimitedDS",
    "SpeedModulatedDS",
    "Trajectory",
    "TranslationChain",
    "available_methods",
    "load_lasa",
    "load_model",
    "load_model_with_metadata",
    "logistic_start",
    "make_learner",
    "matrix_from_angle",
    "matrix_from_compact_axis_angle",
    "model_from_json",
]
