"""Checks of the arrays a demonstration is built from, shared by :class:`~dsmotion.data.Trajectory`
and :meth:`~dsmotion.data.Demonstrations.from_arrays`."""

from __future__ import annotations

import datetime
from typing import Any

import numpy as np

from dsmotion.errors import DemonstrationError

__all__ = ["check_real", "end_hint", "in_seconds", "multiple_of", "order_error", "unit_factor"]

_CLOCK_TYPES = (datetime.date, datetime.timedelta, np.datetime64, np.timedelta64)


def check_real(where: str, **arrays: Any) -> None:
    """DemonstrationError when one of ``arrays`` (by name) is complex: converting it to float
    would drop its imaginary part with only a NumPy warning; or when positions or velocities
    are clock values (datetime64, timedelta64), which ``float`` would turn into numbers of
    nanoseconds.  ``where`` names the demonstration."""
    for name, a in arrays.items():
        if a is not None and np.iscomplexobj(a):
            raise DemonstrationError(f"{where}: {name} must be real numbers, got a complex array")
        if name != "times" and getattr(getattr(a, "dtype", None), "kind", "") in ("m", "M"):
            raise DemonstrationError(f"{where}: {name} must be numbers, got {a.dtype} clock values")


def in_seconds(where: str, times: Any) -> Any:
    """``times`` as float seconds when they are clock values, else ``times`` unchanged.

    A ``numpy.datetime64`` array (a ROS bag's or a pandas frame's stamps) carries its unit:
    converted as plain numbers it would give nanoseconds, and a model whose velocities are per
    nanosecond (a robot 10⁹ times too slow).  It becomes seconds since its first sample; a
    ``numpy.timedelta64`` array becomes seconds, and so do sequences of ``datetime.datetime``
    (seconds since the first) or ``datetime.timedelta`` objects.  A missing stamp (NaT) or
    a mix of clock values and numbers is a :class:`DemonstrationError` naming ``where``."""
    if times is None or isinstance(times, (str, bytes)):
        return times
    try:
        a = np.asarray(times)
    except (TypeError, ValueError):
        return times  # ragged or odd: the caller's own conversion names the problem
    if a.dtype.kind == "O" and a.size and isinstance(a.flat[0], _CLOCK_TYPES):
        return _objects_in_seconds(where, a)
    if a.dtype.kind not in "mM":
        return times
    if a.size == 0:
        return np.zeros(a.shape)
    nat = np.isnat(a)
    if nat.any():
        bad = int(np.flatnonzero(nat.reshape(-1))[0])
        raise DemonstrationError(
            f"{where}: times contain a missing stamp (NaT, first at point {bad})"
        )
    if a.dtype.kind == "M":
        a = a - a.reshape(-1)[0]
    return a / np.timedelta64(1, "s")


def _objects_in_seconds(where: str, a: np.ndarray) -> np.ndarray:
    """An object array of ``datetime``/``timedelta`` values (or NumPy's) as float seconds."""
    flat = a.reshape(-1)
    try:
        if isinstance(flat[0], (datetime.timedelta, np.timedelta64)):
            secs = [_seconds(v) for v in flat]
        else:
            first = flat[0]
            secs = [_since(v, first) for v in flat]
    except (TypeError, ValueError, AttributeError) as exc:
        raise DemonstrationError(
            f"{where}: times of {type(flat[0]).__name__} values cannot be read as seconds ({exc})"
        ) from None
    return np.asarray(secs, dtype=np.float64).reshape(a.shape)


def _seconds(v: Any) -> float:
    if isinstance(v, np.timedelta64):
        return float(v / np.timedelta64(1, "s"))
    if not isinstance(v, datetime.timedelta):
        raise TypeError(f"{type(v).__name__} is not a duration")
    return v.total_seconds()


def _since(v: Any, first: Any) -> float:
    if isinstance(v, np.datetime64) or isinstance(first, np.datetime64):
        return float((np.datetime64(v, "ns") - np.datetime64(first, "ns")) / np.timedelta64(1, "s"))
    if not isinstance(v, datetime.date):
        raise TypeError(f"{type(v).__name__} is not a date")
    return (v - first).total_seconds()


def order_error(where: str, t: np.ndarray) -> DemonstrationError:
    """The error for times ``t`` that do not strictly increase: the first offending pair, how
    many stamps repeat or go back, and the likely cause of each."""
    dt = t[1:] - t[:-1]
    bad = int(np.argmax(~(dt > 0)))
    msg = (
        f"{where}: times must be strictly increasing "
        f"(t[{bad}] = {float(t[bad])!r}, t[{bad + 1}] = {float(t[bad + 1])!r})"
    )
    same, back = int(np.count_nonzero(dt == 0)), int(np.count_nonzero(dt < 0))
    if same:
        msg += (
            f"; {same} of {t.size} stamps repeat the one before (stamps taken on receipt, in "
            "bursts, or too coarse a clock: float32 seconds since the epoch step by 128 s): use "
            "the sensor's own stamps, or dt for a fixed rate"
        )
    if back:
        msg += f"; {back} go back in time (samples out of order: sort them with their positions)"
    return DemonstrationError(msg)


def _clock(c: np.ndarray) -> bool:
    """Whether the values ``c`` step up like a clock: every step positive, the largest under
    twice the smallest (a fixed rate with jitter; a reach's steps follow its bell-shaped speed)."""
    if c.shape[0] < 3:
        return False
    step = np.diff(c)
    return bool(step.min() > 0 and step.max() < 2.0 * step.min())


def end_hint(positions: list[np.ndarray], i: int, goal: Any = None) -> str:
    """A likely cause of demonstration ``i`` ending away from the others (positions (T, d) each):
    a coordinate that steps up like a clock in every demonstration (a time column passed as a
    position), an end that is a multiple of the others' (another unit), or coordinates whose
    sign is flipped against the other ends (a unit quaternion's q and −q, one rotation); with
    the ``goal`` the user gave, a goal that is a multiple of the ends'.  Empty when none
    applies."""
    hints = []
    if goal is not None:
        ends = np.median([x[-1] for x in positions], axis=0)
        factor = multiple_of(np.asarray(goal, dtype=np.float64), ends)
        if factor is not None:
            hints.append(f"the goal is {factor:.4g}x the demonstrations' ends: in another unit?")
    rising = [j for j in range(positions[0].shape[1]) if all(_clock(x[:, j]) for x in positions)]
    if rising:
        hints.append(
            f"coordinate {rising[0]} steps up like a clock in every demonstration: a time "
            "column? pass the times as t (or a Trajectory's times), not as a position"
        )
    others = [x[-1] for k, x in enumerate(positions) if k != i]
    if others:
        ref, end = np.median(others, axis=0), positions[i][-1]
        big = _big(ref)
        flipped = np.flatnonzero(big & (np.abs(end + ref) <= 0.05 * np.abs(ref)))
        factor = multiple_of(end, ref)
        if factor is not None:
            hints.append(
                f"it ends at {factor:.4g}x the other ends: in another unit (mm with m, "
                "cm with m)? convert it before fitting"
            )
        if flipped.size:
            cause = (
                "a quaternion's sign flip (q and -q are one rotation)? make the sign continuous "
                "(negate q where its dot product with the previous sample's is negative)"
                if ref.size >= 4
                else "an axis mirrored (another frame's convention)?"
            )
            hints.append(
                f"its coordinates {flipped.tolist()} end at the other ends' negatives: {cause}"
            )
    return "; ".join(hints)


#: Ratios between units of length a recording may mix up (10, 100, 1000 and inches: 25.4 mm,
#: 2.54 cm, 0.0254 m), each way.
UNIT_FACTORS = tuple(f for u in (10.0, 100.0, 1000.0, 25.4, 2.54, 1 / 0.0254) for f in (u, 1 / u))


def _big(ref: np.ndarray) -> np.ndarray:
    """The coordinates of ``ref`` over a tenth of its largest (a ratio of the others is noise)."""
    return np.abs(ref) > 0.1 * max(float(np.abs(ref).max()), 1e-300)


def multiple_of(x: np.ndarray, ref: np.ndarray) -> float | None:
    """The :func:`unit_factor` of ``x`` over ``ref`` on ``ref``'s large coordinates, or None."""
    big = _big(ref)
    return unit_factor(x[big] / ref[big])


def unit_factor(ratios: Any) -> float | None:
    """The factor of :data:`UNIT_FACTORS` that every ratio (one per coordinate compared) is
    within 3 % of, or None: a demonstration (or a data set) that is another's times 1000 is in
    another unit; one that is merely far is not."""
    r = np.asarray(ratios, dtype=np.float64).reshape(-1)
    if r.size == 0 or not np.all(np.isfinite(r)):
        return None
    for f in UNIT_FACTORS:
        if np.all(np.abs(r / f - 1.0) <= 0.03):
            return f
    return None
