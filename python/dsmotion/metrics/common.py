"""Argument handling shared by the metrics of :mod:`dsmotion.metrics`."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from dsmotion.data._checks import multiple_of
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


#: The model's goal and the data's differ when they are farther apart than this fraction of
#: the diagonal of the data's bounding box (the demonstrations' default goal tolerance).
GOAL_MISMATCH_FRACTION = 0.05


def goal_mismatch(model: Any, demos: Demonstrations) -> str | None:
    """A sentence when the goal of ``demos`` is far from ``model``'s (more than
    :data:`GOAL_MISMATCH_FRACTION` of the data's bounding-box diagonal): the metrics then
    compare a model with data of another frame or unit, and every figure is off.  Names the
    ratio when the data's goal is a multiple of the model's (mm data on a model in m).  None
    when they agree or the model has no goal."""
    g = getattr(model, "goal", None)
    if g is None:
        return None
    g = np.asarray(g, dtype=np.float64).reshape(-1)
    dg = np.asarray(demos.goal, dtype=np.float64)
    if g.shape != dg.shape or not np.all(np.isfinite(g)):
        return None
    X = np.concatenate([tr.positions for tr in demos])
    diag = float(np.linalg.norm(X.max(axis=0) - X.min(axis=0)))
    dist = float(np.linalg.norm(dg - g))
    if not dist > GOAL_MISMATCH_FRACTION * diag:
        return None
    msg = (
        f"the data's goal {np.round(dg, 6).tolist()} is {dist:.4g} from the model's goal "
        f"{np.round(g, 6).tolist()} ({dist / diag:.0%} of the data's extent {diag:.4g}): the "
        "metrics compare the model with data it was not fitted in (another frame or unit?)"
    )
    factor = multiple_of(dg, g)
    if factor is not None:
        msg += f"; the data's goal is {factor:.4g}x the model's (mm data, a model in m?)"
    return msg
