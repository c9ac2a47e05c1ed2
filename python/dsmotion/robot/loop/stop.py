"""The stop logic: why and when a run ends, and the start of the ramp to zero.

Every step of a tick that finds a reason to stop calls :meth:`StopControl.trigger`; the first
reason wins (later ones in the same run are ignored), the robot side starts the ramp to zero
(:class:`~dsmotion.robot.loop.franka_side.RampToZero`) and a ``stop`` (safety) or ``finish``
(normal end) event is recorded.  The state is a plain dataclass, :class:`StopState`; what a
run did, its end included, is a :class:`RunResult`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from .recording import Recording

__all__ = ["SAFETY_REASONS", "RunResult", "StopControl", "StopState"]

#: Stop reasons of a safety stop (``RunResult.safety_stop`` is True).
SAFETY_REASONS = (
    "nan_command",
    "command_too_large",
    "model_error",
    "tick_error",
    "workspace_limit",
    "joint_limit",
    "limit_violation",
    "communication_constraints_violation",
    "collision",
)


@dataclass
class StopState:
    """Where a run is in its end.

    Attributes
    ----------
    stopping : bool
        The ramp to zero runs (from the tick of the trigger to the end).
    reason, detail : str
        The first stop reason and its description ("" while running).
    safety : bool
        The reason is a safety stop (:data:`SAFETY_REASONS`).
    contact : bool
        A contact has been reported while stopping (or was the reason): later contacts during
        the ramp are not reported again.
    exception : BaseException or None
        The exception behind a ``model_error``/``tick_error``/``nan_command``.
    abort : BaseException or None
        The exception that kept the ramp to zero from running.
    """

    stopping: bool = False
    reason: str = ""
    detail: str = ""
    safety: bool = False
    contact: bool = False
    exception: BaseException | None = None
    abort: BaseException | None = None


class StopControl:
    """Triggers the stop, and records what happened during the ramp.

    Parameters
    ----------
    state : StopState
    begin_ramp : callable
        ``begin_ramp(reason)``: the robot side starts braking from what it executes now.
    event : callable
        ``event(kind, detail, tick=k)`` records an event.
    dt : float
        Tick length [s].
    """

    def __init__(
        self,
        state: StopState,
        begin_ramp: Callable[[str], None],
        event: Callable[..., None],
        dt: float,
    ) -> None:
        self.state = state
        self._begin_ramp = begin_ramp
        self._event = event
        self.dt = dt

    def trigger(self, reason: str, detail: str, safety: bool, k: int) -> None:
        """Stop the arm for ``reason`` at tick ``k`` (no-op once stopping)."""
        st = self.state
        if st.stopping:
            return
        st.stopping = True
        st.contact = st.contact or reason == "collision"
        st.reason, st.detail, st.safety = reason, detail, safety
        self._begin_ramp(reason)
        self._event("stop" if safety else "finish", f"{reason}: {detail}", tick=k)

    def fault(self, reason: str, detail: str, exc: BaseException, k: int) -> None:
        """A safety stop caused by ``exc``: keep the first exception, then :meth:`trigger`."""
        if self.state.exception is None:
            self.state.exception = exc
        self.trigger(reason, detail, True, k)

    def ramp_contact(self, k: int, detail: str) -> None:
        """A contact during the ramp to zero: a ``collision`` event; a normal end becomes a
        ``collision`` safety stop, a safety stop keeps its reason and gets the detail."""
        st = self.state
        st.contact = True
        was = st.reason
        self._event("collision", f"during the ramp to zero ({was}): {detail}", tick=k)
        if not st.safety:
            st.reason, st.safety = "collision", True
            st.detail = f"{detail} (during the ramp to zero after {was}: {st.detail})"
        else:
            st.detail += f"; then, during the ramp, {detail}"

    def abort(self, k: int, exc: BaseException) -> bool:
        """The ramp to zero could not run (an ``abort`` event); returns False (the run is over)."""
        st = self.state
        st.abort = exc
        if not st.reason:
            st.reason, st.safety = "tick_error", True
        st.detail += (
            f"; the ramp to zero failed at t = {k * self.dt:.3f} s: {type(exc).__name__}: {exc}"
        )
        self._event("abort", f"the ramp to zero could not run: {type(exc).__name__}: {exc}", tick=k)
        return False

    def end(self, rows: int, n: int) -> None:
        """At the end of a run without a stop reason: ``duration`` or ``finished_early``."""
        if not self.state.reason:
            self.state.reason = "duration" if rows >= n else "finished_early"

    def result_fields(self) -> dict[str, Any]:
        """stop_reason, safety_stop, stop_detail and exception for the RunResult."""
        st = self.state
        return {
            "stop_reason": st.reason,
            "safety_stop": st.safety,
            "stop_detail": st.detail,
            "exception": st.exception,
        }


@dataclass
class RunResult:
    """What a run did.

    Attributes
    ----------
    stop_reason : str
        ``"goal_reached"`` or ``"duration"`` (normal ends), ``"finished_early"`` (``finish()``
        called mid-run), or a safety reason (:data:`SAFETY_REASONS`): ``"nan_command"`` (a
        non-finite model velocity or joint command), ``"command_too_large"`` (‖f(x)‖ above
        ``max_model_speed``), ``"model_error"`` (the model raised), ``"tick_error"`` (any other
        exception in a tick), ``"workspace_limit"`` (the TCP, or where it would stop, is outside
        the workspace), ``"joint_limit"``, ``"limit_violation"`` (reflex),
        ``"communication_constraints_violation"`` (too many late commands in a row),
        ``"collision"`` (a MuJoCo contact: the arm touched itself, the floor or an obstacle).
        All but ``"finished_early"`` end with the ramp to zero; see ``docs/robot.md`` §4 for
        what each guarantees.
    safety_stop : bool
    stop_detail : str
    reached_goal : bool
        ‖x − x*‖ ≤ goal_tolerance at the end.
    final_distance : float
        ‖x − x*‖ at the end [m].
    n_ticks : int
    sim_time : float
        Simulated seconds.
    wall_time : float
    realtime : bool
    timing : dict
        :func:`timing_summary`.
    limits : dict
        :func:`~dsmotion.robot.limits.limit_statistics` of the executed command (``qd_cmd``).
    events : list of dict
    recording : Recording or None
    record_path : str or None
    exception : Exception or None
        For ``"model_error"``, ``"tick_error"`` and a ``"nan_command"`` raised by the model: the
        exception caught in the tick (``SafetyStop`` with ``raise_on_stop`` chains it).
    """

    stop_reason: str
    safety_stop: bool
    stop_detail: str
    reached_goal: bool
    final_distance: float
    n_ticks: int
    sim_time: float
    wall_time: float
    realtime: bool
    timing: dict[str, Any]
    limits: dict[str, Any]
    events: list[dict[str, Any]]
    recording: Recording | None = None
    record_path: str | None = None
    exception: BaseException | None = None

    def summary(self) -> dict[str, Any]:
        """A JSON-able dict without the arrays."""
        return {
            "stop_reason": self.stop_reason,
            "safety_stop": self.safety_stop,
            "stop_detail": self.stop_detail,
            "reached_goal": self.reached_goal,
            "final_distance": self.final_distance,
            "n_ticks": self.n_ticks,
            "sim_time": self.sim_time,
            "wall_time": self.wall_time,
            "realtime": self.realtime,
            "timing": self.timing,
            "limits": self.limits,
            "events": self.events,
            "record_path": self.record_path,
            "exception": (
                None
                if self.exception is None
                else f"{type(self.exception).__name__}: {self.exception}"
            ),
        }
