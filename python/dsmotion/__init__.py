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
    SpeedModulatedDS,
    TranslationChain,
    load_model,
    logistic_start,
    matrix_from_angle,
    matrix_from_compact_axis_angle,
    model_from_json,
)
from dsmotion.errors import (
    ConvergenceError,
    DemonstrationError,
    DsmotionError,
    InvalidInputError,
    InvalidParameterError,
    ModelFileError,
    NotFittedError,
    SafetyStop,
)

__version__ = "0.1.0"

__all__ = [
    "INVERTIBILITY_BOUND",
    "ConvergenceError",
    "DemonstrationError",
    "DiffeomorphicDS",
    "DsmotionError",
    "DynamicalSystem",
    "GaussianProcess",
    "GMRModel",
    "InvalidInputError",
    "InvalidParameterError",
    "LinearDS",
    "LMDSModel",
    "LocalTranslation",
    "ModelFileError",
    "NotFittedError",
    "SafetyStop",
    "SEDSModel",
    "SpeedModulatedDS",
    "TranslationChain",
    "load_model",
    "logistic_start",
    "matrix_from_angle",
    "matrix_from_compact_axis_angle",
    "model_from_json",
]
