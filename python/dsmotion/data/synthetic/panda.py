"""The generator of the ``panda*`` cases (see :mod:`dsmotion.data.synthetic`): demonstrations
played back on the simulated Panda, recorded in joint space, converted by forward kinematics.
Needs the ``sim`` extras (mujoco, pinocchio), imported only when a case is built."""

from __future__ import annotations

import functools
import importlib.util
from typing import Any

import numpy as np

from dsmotion.data.demonstrations import Demonstrations
from dsmotion.data.synthetic.paths import check_n, check_rate, check_scale
from dsmotion.errors import InvalidInputError, InvalidParameterError

__all__ = ["panda_demonstrations", "sim_available"]


def sim_available() -> bool:
    """Whether the Panda cases can be built (mujoco and pinocchio importable)."""
    return all(importlib.util.find_spec(m) is not None for m in ("mujoco", "pinocchio"))


@functools.lru_cache(maxsize=8)
def _panda_recordings(pattern: int, n_demos: int, seed: int) -> tuple[Any, ...]:
    from dsmotion.robot.demos import record_demonstrations
    from dsmotion.robot.panda import build_panda

    return tuple(
        record_demonstrations(build_panda(), pattern, n_demos=n_demos, seed=seed, hold=0.5)
    )


def panda_demonstrations(
    pattern: int = 1,
    n_demos: int = 5,
    rate_hz: float = 1000.0,
    scale: float = 1.0,
    joint_noise: float = 0.0,
    rest_before: float = 0.4,
    seed: int = 0,
) -> Demonstrations:
    """Demonstrations played back on the simulated Panda, recorded in joint space, converted by
    forward kinematics.

    The teacher paths of :func:`dsmotion.robot.demos.teacher_paths` (pattern 1, 2 or 3: a cubic
    Bézier curve with the minimum-jerk time law, 2.5–3.5 s) are tracked by the simulated arm
    (:func:`dsmotion.robot.demos.record_demonstrations`, 1 kHz, 0.5 s of hold at the goal); the
    arm's ``rest_before`` seconds standing at the start before the teacher begins are prepended
    (the first joint sample repeated), optional encoder noise is added to the joint angles, the
    recording is downsampled to ``rate_hz`` (1 kHz divided by an integer) and converted by
    :func:`dsmotion.robot.demos.joint_recordings_to_demonstrations` (Pinocchio forward kinematics,
    Savitzky-Golay velocities) **without** its rest trimming: the rests stay in the data.

    Parameters
    ----------
    pattern : {1, 2, 3}
    n_demos : int
    rate_hz : float
        1000 / k for an integer k (1000, 500, 100, 50, ...).
    scale : float
        1 for metres, 1000 for millimetres.
    joint_noise : float
        Standard deviation [rad] of white noise added to every recorded joint angle.
    rest_before : float
        Seconds of rest before the motion, >= 0.
    seed : int
        Seed of the teacher paths (and of the encoder noise).

    Returns
    -------
    Demonstrations
        Labels ``pattern<p>_demo<i>``; the goal is the mean of the final points.

    Raises
    ------
    InvalidInputError
        mujoco or pinocchio is not installed.
    """
    if not sim_available():
        raise InvalidInputError(
            "the Panda cases need mujoco and pinocchio: pip install 'dsmotion[sim]'"
        )
    from dsmotion.robot.demos import joint_recordings_to_demonstrations

    n_demos, k, scale = _check_panda_args(n_demos, rate_hz, scale, joint_noise, rest_before)
    recs = _panda_recordings(int(pattern), n_demos, int(seed))
    out = _with_rest(recs, rest_before, joint_noise, seed)
    demos = joint_recordings_to_demonstrations(out, downsample=int(round(k)), trim_rest_speed=None)
    if scale == 1.0:
        return demos
    return Demonstrations.from_arrays(
        [tr.positions * scale for tr in demos],
        times_list=[tr.times for tr in demos],
        velocities_list=[tr.velocities * scale for tr in demos],
        labels=list(demos.labels),
    )


def _check_panda_args(
    n_demos: Any, rate_hz: Any, scale: Any, joint_noise: Any, rest_before: Any
) -> tuple[int, float, float]:
    """The checked ``n_demos``, the downsampling factor 1000 / ``rate_hz`` and ``scale``."""
    n_demos = check_n(n_demos)
    rate = check_rate(rate_hz)
    scale = check_scale(scale)
    k = 1000.0 / rate
    if abs(k - round(k)) > 1e-9 or round(k) < 1:
        raise InvalidParameterError(
            f"invalid parameter `rate_hz`: {rate_hz!r} (need 1000 / k for an integer k)"
        )
    if not (isinstance(joint_noise, (int, float)) and 0 <= joint_noise <= 1e-2):
        raise InvalidParameterError(
            f"invalid parameter `joint_noise`: {joint_noise!r} (need [0, 0.01] rad)"
        )
    if not (isinstance(rest_before, (int, float)) and 0 <= rest_before <= 10):
        raise InvalidParameterError(
            f"invalid parameter `rest_before`: {rest_before!r} (need [0, 10] s)"
        )
    return n_demos, k, scale


def _with_rest(recs: Any, rest_before: float, joint_noise: float, seed: int) -> list[Any]:
    """The joint recordings with ``rest_before`` seconds of rest prepended and encoder noise."""
    from dsmotion.robot.demos import JointRecording

    rng = np.random.default_rng([29, int(seed)])
    out = []
    for r in recs:
        dt = float(np.median(np.diff(r.t)))
        n0 = int(round(rest_before / dt))
        t = np.concatenate([r.t[0] + dt * np.arange(n0), r.t + n0 * dt])
        q = np.vstack([np.repeat(r.q[:1], n0, axis=0), r.q])
        if joint_noise > 0:
            q = q + rng.normal(0.0, joint_noise, q.shape)
        out.append(JointRecording(t, q, r.label))
    return out
