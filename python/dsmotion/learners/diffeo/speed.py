r"""The speed profile of the diffeomorphic models (Ahonen 2018, Def. 2.18 and Theorem 2.21).

``speed="learned"`` wraps the diffeomorphic DS in :class:`dsmotion.SpeedModulatedDS` with a
Gaussian process of the demonstrated speed ‖ẋ‖ along the demonstrations (a floor keeps it moving
away from the data, tanh braking stops it at the goal); ``"constant"`` uses the demonstrations'
mean speed with the same braking.  Speed modulation is a positive scaling of f, so the chain's
Lyapunov function stays one (Theorem 2.21).
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

import numpy as np

from dsmotion.core import DiffeomorphicDS, GaussianProcess, SpeedModulatedDS
from dsmotion.data.demonstrations import Demonstrations

if TYPE_CHECKING:
    from dsmotion.learners.diffeo.result import DiffeoResult

__all__ = ["BRAKE_FRACTION", "SPEED_FLOOR_FRACTION", "SPEED_GP_MAX", "SPEED_OPTIONS", "speed_model"]

#: Values accepted by ``speed``.
SPEED_OPTIONS = (None, "learned", "constant")
#: Default speed floor of the speed-modulated models, as a fraction of the demonstrations' mean speed
#: (0.3 left one of 1000 random starts on Multi_Models_1 short of the goal within 5 durations).
SPEED_FLOOR_FRACTION = 0.5
#: Default brake radius, as a fraction of the bounding-box diagonal.
BRAKE_FRACTION = 0.03
#: ε of f_b/(‖f_b‖ + ε), as a fraction of the data's mean speed.
_EPS_FRACTION = 1e-6
#: The most points the speed GP takes in all: the core's limit on a GP (``MAX_GP_POINTS`` of
#: ``rust/core/src/gp.rs``).  With more demonstrations than it allows ``speed_points`` each
#: (100 demonstrations of 30), every demonstration gives ``SPEED_GP_MAX // n`` points.
SPEED_GP_MAX = 2048


def speed_model(
    diffeo: DiffeomorphicDS,
    demos: Demonstrations,
    goal: np.ndarray,
    L: float,
    res: DiffeoResult,
    p: SimpleNamespace | Any,
    box: tuple[np.ndarray, np.ndarray] | None = None,
) -> SpeedModulatedDS:
    """The speed-modulated model over ``diffeo`` (data units).

    It is learned from the *normalised* ``demos`` (goal 0, positions and velocities divided by
    L); every length is computed there and multiplied by L, so nothing overflows or underflows
    with the unit.  ``p`` holds the learner's normalised ``speed``, ``speed_floor``,
    ``brake_radius``, ``speed_points`` and ``speed_length_scale``; ``res`` receives the floor
    and the brake radius used.  ``box``: ``demos.bounding_box()`` when the caller has it.
    """
    lo, hi = demos.bounding_box() if box is None else box
    diag = float(np.linalg.norm(hi - lo))
    brake = p.brake_radius if p.brake_radius is not None else BRAKE_FRACTION * diag * L
    mean_speed = float(np.mean([tr.arc_length() / tr.duration for tr in demos]))
    floor = p.speed_floor if p.speed_floor is not None else SPEED_FLOOR_FRACTION * mean_speed * L
    res.speed_floor = float(floor)
    res.brake_radius = float(brake)
    # ε of f_b/(‖f_b‖ + ε), relative to the data's speed (the core's default 1e-6 is absolute)
    eps = _EPS_FRACTION * mean_speed * L
    if p.speed == "constant":
        return SpeedModulatedDS(
            diffeo, mean_speed * L, goal=goal, floor=floor, epsilon=eps, brake_radius=brake
        )
    pts, out = [], []
    per_demo = max(2, min(int(p.speed_points), SPEED_GP_MAX // demos.n_demos))
    for tr in demos:
        idx = np.unique(np.linspace(0, tr.n_points - 1, per_demo).round().astype(int))
        pts.append(tr.positions[idx])
        out.append(np.linalg.norm(tr.velocities[idx], axis=1))
    Xg = np.concatenate(pts)
    Yg = np.concatenate(out)[:, None]
    ell = p.speed_length_scale * np.maximum(hi - lo, 1e-3 * diag)
    # the posterior mean depends on the signal and noise variances only through their ratio,
    # so they stay in normalised units while the data are in the user's
    sig2 = float(np.mean(Yg**2))
    if not sig2 > 0:
        sig2 = float(np.mean(np.linalg.norm(demos.stacked()[1], axis=1) ** 2)) or 1.0
    gp = GaussianProcess(Xg * L + goal, Yg * L, ell * L, sig2, 1e-2 * sig2)
    return SpeedModulatedDS(diffeo, gp, goal=goal, floor=floor, epsilon=eps, brake_radius=brake)
