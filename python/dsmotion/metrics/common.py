"""Argument handling shared by the metrics of :mod:`dsmotion.metrics`."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from dsmotion.data.demonstrations import Demonstrations, Trajectory
from dsmotion.errors import InvalidInputError
from dsmotion.rollout.checks import check_model

if TYPE_CHECKING:
    from dsmotion.typing import FloatArray


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------
def as_demos(demos: Any) -> Demonstrations:
    if isinstance(demos, Demonstrations):
        return demos
    if isinstance(demos, Trajectory):
        return Demonstrations([demos], goal=demos.end)
    raise InvalidInputError(
        f"demos must be a Demonstrations or a Trajectory, got {type(demos).__name__}"
    )


def eval_batch(model: Any, X: FloatArray) -> FloatArray:
    F = np.asarray(model.velocity_batch(X), dtype=np.float64)
    if F.shape != X.shape:
        raise InvalidInputError(
            f"model.velocity_batch returned shape {F.shape} for input of shape {X.shape}"
        )
    return F


def prepare_demos(model: Any, demos: Any) -> Demonstrations:
    check_model(model)
    return as_demos(demos)
