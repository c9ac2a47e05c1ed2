"""The ``linear`` baseline: ẋ = −(x − x*), globally asymptotically stable, learned from nothing but
the goal of the demonstrations."""

from __future__ import annotations

import numpy as np

from dsmotion.core import LinearDS
from dsmotion.errors import InvalidParameterError


class LinearBaseline:
    """ẋ = −gain·(x − x*) with x* the demonstrations' goal.

    Parameters
    ----------
    gain : float
        Positive rate (1/s). Default 1.
    """

    def __init__(self, gain: float = 1.0) -> None:
        if not (np.isfinite(gain) and gain > 0):
            raise InvalidParameterError(f"invalid parameter `gain`: {gain!r} (must be positive and finite)")
        self.gain = float(gain)

    def fit(self, demonstrations) -> LinearDS:
        goal = np.asarray(demonstrations.goal, dtype=float)
        return LinearDS(-self.gain * np.eye(goal.size), goal)
