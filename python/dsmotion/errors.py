"""Exception classes of dsmotion.

Every error the package raises on bad input is one of these.  They are plain
Python classes; the compiled core (``dsmotion._core``) imports them from here
and raises the same classes, so one ``except`` clause catches an error whether
it came from Rust or from Python.

Hierarchy::

    DsmotionError
    ├── InvalidParameterError   (also ValueError)  a model parameter is wrong
    ├── InvalidInputError       (also ValueError, TypeError)  a call argument is wrong
    ├── ModelFileError          (also ValueError)  a model file is missing, truncated, corrupt or unstable
    ├── DemonstrationError      (also ValueError)  demonstration data is unusable
    ├── ConvergenceError        (also RuntimeError) a numerical solve did not converge
    ├── NotFittedError          (also RuntimeError) a learner was used before ``fit``
    └── SafetyStop              (also RuntimeError) the robot loop stopped the arm

    FitWarning                  (a UserWarning)  a fitted model failed the acceptance check
    └── ShapeWarning            a fitted model's reproductions do not follow the demonstrations
    DemonstrationWarning        (a UserWarning)  the demonstrations hold a motion no dynamical
                                system reproduces (a stop on the way, paths that part from one
                                start); the fit goes on
"""

from __future__ import annotations

import os
import sys

__all__ = [
    "ConvergenceError",
    "DemonstrationError",
    "DemonstrationWarning",
    "DsmotionError",
    "FitWarning",
    "InvalidInputError",
    "InvalidParameterError",
    "ModelFileError",
    "NotFittedError",
    "SafetyStop",
    "ShapeWarning",
]


class DsmotionError(Exception):
    """Base class of every exception raised by dsmotion."""


class InvalidParameterError(DsmotionError, ValueError):
    """A model parameter has the wrong shape, a non-finite value, or violates a
    constraint (SPD covariance, stable A_k, invertibility bound, ...).

    The message names the parameter and says what was wrong.
    """


class InvalidInputError(DsmotionError, ValueError, TypeError):
    """An argument of a call (a query point, a batch of points, a path) has the
    wrong shape, dtype, or contains NaN/Inf."""


class ModelFileError(DsmotionError, ValueError):
    """A model file (or JSON string) cannot be read: missing, truncated, not
    JSON, unknown schema version, or its parameters fail validation."""


class DemonstrationError(DsmotionError, ValueError):
    """A demonstration set cannot be used; the message names the demonstration
    (by index or label) and the problem."""


class ConvergenceError(DsmotionError, RuntimeError):
    """A numerical solve (a Newton inverse, an optimiser) did not reach its
    tolerance."""


class NotFittedError(DsmotionError, RuntimeError):
    """A learner was asked for its model before ``fit`` was called."""


class SafetyStop(DsmotionError, RuntimeError):
    """The control loop stopped the arm (NaN command, limit violation, ...)."""


class FitWarning(UserWarning):
    """A fitted model failed the acceptance check (:mod:`dsmotion.learners.acceptance`): it does
    not reach the goal from a demonstration's start in time, does not converge from every sampled
    start, or is too fast.  The fit still returned; the message states the failing numbers and
    ``learner.result_.accepted`` is False."""


class ShapeWarning(FitWarning):
    """A fitted model passed or failed the acceptance check's safety criteria, but its
    reproduction from a demonstration's start does not follow that demonstration: the fidelity
    (:mod:`dsmotion.learners.fidelity`, DTW per point over the data's extent) is above the
    threshold.  The message names the demonstration, the figure and the threshold and says what to
    try; ``learner.result_.acceptance.faithful`` is False.  A subclass of :class:`FitWarning`, so
    ``warnings.simplefilter("error", FitWarning)`` catches it too."""


class DemonstrationWarning(UserWarning):
    """The demonstrations hold something no dynamical system ẋ = f(x) reproduces, and ``fit``
    goes on: a stop on the way to the goal (:func:`dsmotion.data.glitches.find_stop`), which the
    model passes without stopping, or two demonstrations that start together and part
    (:func:`dsmotion.data.glitches.parting_paths`), of which the model follows at most one.  The
    message names the demonstrations, the times or distances, and says what to record instead.  Not a :class:`FitWarning`: it is about
    the data, raised before the model exists."""


#: The package's folder: a warning is attributed to the first frame outside it.
_PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__)) + os.sep


def user_stacklevel() -> int:
    """The ``stacklevel`` that makes a warning raised by the caller of this function point at the
    first frame outside dsmotion (the user's ``fit`` call, however deep the learner's own calls)."""
    frame, level = sys._getframe(1), 1
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(_PACKAGE_DIR):
        frame, level = frame.f_back, level + 1
    return level
