"""Where a model may lead the arm: its goal is checked against the workspace box and the reach
sphere before the first command, in the in-process loop and on the Franka backend alike.

A model learnt in millimetres (or around another frame's origin) has a goal the arm cannot
reach; without this check the loop would command the arm towards it and stop only at the
workspace's edge (``workspace_limit``), after a motion nobody asked for.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dsmotion.errors import InvalidParameterError

__all__ = ["check_goal"]


def check_goal(goal: Any, lo: Any, hi: Any, reach_center: Any, reach: float) -> None:
    """:class:`InvalidParameterError` naming ``goal`` (3,) when it lies outside the box
    ``[lo, hi]`` or farther than ``reach`` from ``reach_center`` (metres, the robot's base
    frame), with the likely cause when the goal is 10 to 1000 times the box's size (a model
    learnt in millimetres or centimetres)."""
    g = np.asarray(goal, dtype=np.float64).reshape(-1)
    lo_, hi_ = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    c = np.asarray(reach_center, dtype=np.float64)
    r = float(np.linalg.norm(g - c))
    if np.all(g >= lo_) and np.all(g <= hi_) and r <= reach:
        return
    where = (
        f"outside the workspace box {lo_.tolist()} .. {hi_.tolist()} m"
        if not (np.all(g >= lo_) and np.all(g <= hi_))
        else f"{r:.4g} m from the shoulder {c.tolist()}, beyond the reach {reach:g} m"
    )
    size = float(np.max(np.abs(np.r_[lo_, hi_])))
    hint = ""
    if float(np.max(np.abs(g))) > 10 * size:
        hint = (
            "; a model learnt in millimetres or centimetres? the robot's frame is in metres: "
            "fit the demonstrations in metres (positions / 1000 for mm)"
        )
    raise InvalidParameterError(
        f"invalid parameter `model`: its goal {np.round(g, 6).tolist()} is {where}, so the arm "
        f"cannot reach it{hint}; the arm was not moved"
    )
