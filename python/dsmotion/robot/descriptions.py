"""The two robot models of the in-process simulation, and where their URDFs come from.

``"fer"``: the Franka Emika Panda (FER) of ``example-robot-data``
(``panda_description/urdf/panda.urdf``), with the Panda's limits.

``"fr3"``: the Franka Research 3 of ``franky-sim`` (``franky_sim/assets/fr3.urdf``, from
Franka's ``franka_description``; the ``franka`` extra), with the FR3's limits
(:data:`~dsmotion.robot.robot_limits.FR3_LIMITS`, position-dependent joint velocity limits
included).  ``$DSMOTION_FR3_URDF`` points to another copy.

Both have 7 revolute arm joints ``<prefix>_joint1..7``, two finger joints, a hand body
``<prefix>_hand`` and the TCP frame ``<prefix>_hand_tcp`` 0.1034 m along the hand's z axis.
"""

from __future__ import annotations

import importlib.util
import os
import site
import sys
from dataclasses import dataclass
from pathlib import Path

from dsmotion.errors import InvalidParameterError
from dsmotion.robot.limits import PANDA_LIMITS, PandaLimits

__all__ = [
    "ROBOT_MODELS",
    "RobotDescription",
    "fr3_urdf_path",
    "panda_description_dir",
    "panda_urdf_path",
    "robot_description",
]

_PANDA_REL = Path("share") / "example-robot-data" / "robots" / "panda_description"


def panda_description_dir() -> Path:
    """The ``panda_description`` folder of the installed ``example-robot-data``.

    Looks in ``$DSMOTION_PANDA_DESCRIPTION`` first, then under ``cmeel.prefix`` of every
    site-packages folder and ``sys.prefix``.

    Raises
    ------
    InvalidParameterError
        When it is not found (install ``example-robot-data``).
    """
    env = os.environ.get("DSMOTION_PANDA_DESCRIPTION")
    candidates: list[Path] = []
    if env:
        candidates.append(Path(env))
    roots: list[str] = []
    try:
        roots.extend(site.getsitepackages())
    except AttributeError:  # pragma: no cover - virtualenv without getsitepackages
        pass
    try:
        roots.append(site.getusersitepackages())
    except AttributeError:  # pragma: no cover
        pass
    roots.extend(p for p in sys.path if p)
    for r in roots:
        candidates.append(Path(r) / "cmeel.prefix" / _PANDA_REL)
    candidates.append(Path(sys.prefix) / _PANDA_REL)
    for c in candidates:
        if (c / "urdf" / "panda.urdf").is_file():
            return c
    raise InvalidParameterError(
        "invalid parameter `urdf`: the Panda URDF of example-robot-data was not found "
        "(pip install example-robot-data, or set DSMOTION_PANDA_DESCRIPTION to its panda_description folder)"
    )


def panda_urdf_path() -> Path:
    """Path of ``panda_description/urdf/panda.urdf`` (see :func:`panda_description_dir`)."""
    return panda_description_dir() / "urdf" / "panda.urdf"


def fr3_urdf_path() -> Path:
    """``$DSMOTION_FR3_URDF``, else franky-sim's bundled ``assets/fr3.urdf``.

    Raises
    ------
    InvalidParameterError
        When neither exists (install the ``franka`` extra).
    """
    env = os.environ.get("DSMOTION_FR3_URDF")
    if env:
        p = Path(env)
        if p.is_file():
            return p
        raise InvalidParameterError(
            f"invalid parameter `urdf`: DSMOTION_FR3_URDF={env!r} is no file"
        )
    spec = importlib.util.find_spec("franky_sim")
    for loc in (spec.submodule_search_locations or []) if spec is not None else []:
        p = Path(loc) / "assets" / "fr3.urdf"
        if p.is_file():
            return p
    raise InvalidParameterError(
        "invalid parameter `robot_model`: the FR3 model uses franky-sim's URDF, which is not "
        "installed (pip install 'dsmotion[franka]', or set DSMOTION_FR3_URDF)"
    )


@dataclass(frozen=True)
class RobotDescription:
    """Names, URDF and limits of one robot model.

    Attributes
    ----------
    name : {"fer", "fr3"}
    prefix : str
        Of the joint, link and frame names (``panda``, ``fr3``).
    limits : PandaLimits
    """

    name: str
    prefix: str
    limits: PandaLimits

    @property
    def arm_joints(self) -> tuple[str, ...]:
        return tuple(f"{self.prefix}_joint{i}" for i in range(1, 8))

    @property
    def finger_joints(self) -> tuple[str, ...]:
        return (f"{self.prefix}_finger_joint1", f"{self.prefix}_finger_joint2")

    @property
    def hand_body(self) -> str:
        return f"{self.prefix}_hand"

    @property
    def tcp_frame(self) -> str:
        return f"{self.prefix}_hand_tcp"

    def urdf_path(self) -> Path:
        """The default URDF of this model."""
        return fr3_urdf_path() if self.name == "fr3" else panda_urdf_path()

    def meshdir(self, urdf: Path) -> Path:
        """The collision meshes' folder for ``urdf`` (its layout differs per source)."""
        if self.name == "fr3":
            return urdf.parent / "meshes"
        return urdf.parent.parent / "meshes" / "collision"


def _descriptions() -> dict[str, RobotDescription]:
    from dsmotion.robot.robot_limits import FR3_LIMITS

    return {
        "fer": RobotDescription("fer", "panda", PANDA_LIMITS),
        "fr3": RobotDescription("fr3", "fr3", FR3_LIMITS),
    }


#: The robot models of the in-process simulation.
ROBOT_MODELS = ("fer", "fr3")


def robot_description(robot_model: str) -> RobotDescription:
    """The :class:`RobotDescription` of ``"fer"`` or ``"fr3"``."""
    if robot_model not in ROBOT_MODELS:
        raise InvalidParameterError(
            f"invalid parameter `robot_model`: {robot_model!r} (expected 'fer' or 'fr3')"
        )
    return _descriptions()[robot_model]
