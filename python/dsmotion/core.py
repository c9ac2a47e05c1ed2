"""The Rust real-time core, re-exported: every model class evaluated by ``dsmotion._core``.

All classes are immutable; parameters are validated and precomputed once, at construction.
See ``docs/math.md`` for the exact mathematics and ``docs/model-format.md`` for the file format.
"""

from __future__ import annotations

from dsmotion._core import (
    INVERTIBILITY_BOUND,
    SCHEMA_VERSION,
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

__all__ = [
    "INVERTIBILITY_BOUND",
    "SCHEMA_VERSION",
    "DiffeomorphicDS",
    "DynamicalSystem",
    "GMRModel",
    "GaussianProcess",
    "LMDSModel",
    "LinearDS",
    "LocalTranslation",
    "SEDSModel",
    "SpeedLimitedDS",
    "SpeedModulatedDS",
    "TranslationChain",
    "load_model",
    "load_model_with_metadata",
    "logistic_start",
    "matrix_from_angle",
    "matrix_from_compact_axis_angle",
    "model_from_json",
]
