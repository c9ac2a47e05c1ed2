"""A model whose goal the arm cannot reach is refused before the first command
(:func:`dsmotion.robot.workspace.check_goal`), in the in-process loop; the Franka backend's own
test is in ``tests/test_franky.py``.  The in-run ``workspace_limit`` stop stays, for paths that
leave the box on the way (``tests/test_robot_safety.py``, with ``goal_check=False``)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

import dsmotion
from dsmotion.errors import InvalidParameterError
from dsmotion.robot.loop import ControlLoop, LoopConfig
from dsmotion.robot.workspace import check_goal

BOX = ((-0.3, -0.85, 0.03), (0.95, 0.85, 1.2))
SHOULDER, REACH = (0.0, 0.0, 0.333), 0.95


def test_a_reachable_goal_passes_and_each_limit_is_named() -> None:
    check_goal([0.5, 0.0, 0.3], *BOX, SHOULDER, REACH)
    with pytest.raises(InvalidParameterError, match=r"outside the workspace box") as e:
        check_goal([0.5, 0.0, 0.01], *BOX, SHOULDER, REACH)  # below the box's floor
    assert "millimetres" not in str(e.value) and "not moved" in str(e.value)
    with pytest.raises(InvalidParameterError, match=r"1\.082 m from the shoulder.*reach 0.95"):
        check_goal([0.9, 0.6, 0.333], *BOX, SHOULDER, REACH)  # inside the box, out of reach
    with pytest.raises(InvalidParameterError, match=r"goal \[500.0, 0.0, 300.0\].*millimetres"):
        check_goal([500.0, 0.0, 300.0], *BOX, SHOULDER, REACH)


def test_the_loop_refuses_a_model_in_millimetres_before_it_moves(panda, x_home) -> None:
    mm = dsmotion.LinearDS(-2.0 * np.eye(3), 1000.0 * (x_home + [0.05, 0.0, -0.05]))
    with pytest.raises(InvalidParameterError, match=r"invalid parameter `model`.*millimetres"):
        ControlLoop(panda, mm, LoopConfig(soft_start=False))
    # the same model in metres runs
    m = dsmotion.LinearDS(-2.0 * np.eye(3), x_home + [0.05, 0.0, -0.05])
    res = ControlLoop(panda, m, LoopConfig(soft_start=False)).run(2.0)
    assert res.reached_goal and not res.safety_stop
    with pytest.raises(InvalidParameterError, match="goal_check"):
        LoopConfig(goal_check=1)
