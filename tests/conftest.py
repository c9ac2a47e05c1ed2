"""Shared fixtures of the test suite.

The robot fixtures build the simulated Panda once per session; they import ``dsmotion.robot``
only when a test asks for them (the robot tests skip themselves without the ``sim`` extras).
"""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def panda():
    """The simulated Panda (position servos), shared read-only by the robot tests."""
    from dsmotion.robot.panda import build_panda

    return build_panda()


@pytest.fixture(scope="session")
def kin(panda):
    """Pinocchio kinematics of ``panda``."""
    from dsmotion.robot.kinematics import PandaKinematics

    return PandaKinematics(panda)


@pytest.fixture(scope="session")
def x_home(kin):
    """The TCP position [m] of the Panda's home configuration (a fresh copy per use is not
    needed: tests only add offsets to it)."""
    from dsmotion.robot.panda import Q_HOME

    x = kin.fk(Q_HOME)[0]
    x.setflags(write=False)
    return x
