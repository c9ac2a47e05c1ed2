"""The evaluation box and batch RK4: the two pieces every convergence and speed check shares.

*The box.*  Convergence is checked from starts in the demonstrations' bounding box scaled
:data:`EVALUATION_SCALE` (1.5×) about its centre (the LASA convention of
:func:`dsmotion.metrics.convergence_rate`, SEDS's and LMDS's repairs and the acceptance check), and
speed in the box scaled 2× (:data:`dsmotion.learners.acceptance.SPEED_BOX`).  :func:`scaled_box`
computes both; it was written out in four places before (issue 12).

*RK4 over a batch.*  :func:`rk4_step` advances every row of a batch by one classical 4th-order
Runge-Kutta step (k₁ = f(x), k₂ = f(x + h/2 k₁), k₃ = f(x + h/2 k₂), k₄ = f(x + h k₃),
x ← x + h/6 (k₁ + 2k₂ + 2k₃ + k₄)) with one ``velocity_batch`` call per stage.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["EVALUATION_SCALE", "KnownBox", "rk4_step", "scaled_box"]

#: Scale of the box of the random starts, about the bounding box's centre.
EVALUATION_SCALE = 1.5


def scaled_box(demos: Any, scale: float = EVALUATION_SCALE, floor: float = 0.0):
    """Centre and half-widths of the demonstrations' bounding box scaled ``scale`` about its centre.

    Parameters
    ----------
    demos : Demonstrations
        Anything with ``bounding_box() -> (lo, hi)``.
    scale : float
        1.5 for the convergence box, 2 for the speed box.
    floor : float
        Smallest half-width of the *unscaled* box per dimension (a planar motion in 3-D still
        gets a box of ``2 * floor`` across its flat dimension).

    Returns
    -------
    centre, half : ndarray, shape (d,)
        The box is ``centre ± half``.
    """
    lo, hi = demos.bounding_box()
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    half = 0.5 * (hi - lo)
    if floor:
        half = np.maximum(half, floor)
    return 0.5 * (lo + hi), scale * half


class KnownBox:
    """A demonstration set (anything) whose ``bounding_box()`` the caller knows already: it returns
    (copies of) ``box``, every other attribute is the set's own. For a box that is exactly the
    set's but cheaper to map than to search (NumPy's min over axis 0 of a (1000, 2) array takes
    ~36 µs: it runs row by row)."""

    def __init__(self, demos: Any, box: tuple[np.ndarray, np.ndarray]) -> None:
        self._demos, self._box = demos, box

    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        return self._box[0].copy(), self._box[1].copy()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._demos, name)


def rk4_step(
    f: Callable[[np.ndarray], Any], Y: np.ndarray, h: Any, k1: np.ndarray | None = None
) -> np.ndarray:
    """One classical RK4 step of every row of ``Y`` (module docstring).

    Parameters
    ----------
    f : callable
        ``f(Y) -> (n, d)``: a model's ``velocity_batch``.
    Y : ndarray, shape (n, d)
    h : float or ndarray, shape (n, 1)
        The step, one for all rows or one per row.
    k1 : ndarray, shape (n, d), optional
        ``f(Y)`` when the caller has it already (saves a call).

    Returns
    -------
    ndarray, shape (n, d)
    """
    if k1 is None:
        k1 = np.asarray(f(Y))
    k2 = np.asarray(f(Y + 0.5 * h * k1))
    k3 = np.asarray(f(Y + 0.5 * h * k2))
    k4 = np.asarray(f(Y + h * k3))
    return Y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
