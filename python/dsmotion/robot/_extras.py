"""The optional dependencies of ``dsmotion[sim]``, imported in one place: without them,
``import dsmotion.robot...`` fails with an ImportError that names the extra."""

try:
    import eigenpy
    import mujoco
    import pinocchio as pin
except ImportError as _e:  # pragma: no cover - exercised only without the extras
    raise ImportError(
        "dsmotion.robot needs the simulation extras: pip install 'dsmotion[sim]' "
        "(mujoco, pin, example-robot-data)"
    ) from _e

__all__ = ["eigenpy", "mujoco", "pin"]
