"""Checks of the arrays a demonstration is built from, shared by :class:`~dsmotion.data.Trajectory`
and :meth:`~dsmotion.data.Demonstrations.from_arrays`."""

from __future__ import annotations

from typing import Any

import numpy as np

from dsmotion.errors import DemonstrationError

__all__ = ["check_real"]


def check_real(where: str, **arrays: Any) -> None:
    """DemonstrationError when one of ``arrays`` (by name) is complex: converting it to float
    would drop its imaginary part with only a NumPy warning.  ``where`` names the
    demonstration."""
    for name, a in arrays.items():
        if a is not None and np.iscomplexobj(a):
            raise DemonstrationError(f"{where}: {name} must be real numbers, got a complex array")
