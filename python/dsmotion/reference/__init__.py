"""Plain NumPy reference twin of every evaluator of the compiled core.

Each class here is written directly from ``docs/math.md`` (and the equations
it cites: Ahonen 2018; Khansari-Zadeh & Billard 2011; Perrin &
Schlehüser-Caissier 2016; Kronander, Khansari & Billard 2015; Rasmussen &
Williams 2006) and shares no code with ``dsmotion._core``.  The names and
constructor signatures match the core's, so a test can swap one for the other.
It favours readability over speed and is meant for parity tests and as an
executable specification, not for control loops.
"""

from .gmm import GMRModel, SEDSModel
from .gp import GaussianProcess
from .linear import LinearDS
from .lmds import LMDSModel, smoothstep
from .modulation import SpeedModulatedDS, logistic_start
from .rotation import (
    SERIES_THRESHOLD,
    matrix_from_angle,
    matrix_from_angle_batch,
    matrix_from_compact_axis_angle,
    matrix_from_compact_axis_angle_batch,
    skew,
)
from .saturation import SpeedLimitedDS
from .translation import INVERTIBILITY_BOUND, DiffeomorphicDS, LocalTranslation, TranslationChain

__all__ = [
    "INVERTIBILITY_BOUND",
    "SERIES_THRESHOLD",
    "DiffeomorphicDS",
    "GMRModel",
    "GaussianProcess",
    "LMDSModel",
    "LinearDS",
    "LocalTranslation",
    "SEDSModel",
    "SpeedLimitedDS",
    "SpeedModulatedDS",
    "TranslationChain",
    "logistic_start",
    "matrix_from_angle",
    "matrix_from_angle_batch",
    "matrix_from_compact_axis_angle",
    "matrix_from_compact_axis_angle_batch",
    "skew",
    "smoothstep",
]
