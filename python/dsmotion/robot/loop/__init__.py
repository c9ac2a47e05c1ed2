"""The 1 kHz control loop: a dynamical system drives the simulated Panda.

The loop is split along its data flow, one module per concern:

========================  =====================================================================
module                    what
========================  =====================================================================
``loop.config``           the options: one frozen dataclass per concern, the flat ``LoopConfig``
``loop.controller``       the PC side: kinematics, DS, soft start, caps, IK, checks, PC limiter
``loop.franka_side``      sensors, transport and fault draws, joint guard, smoothing, reflex, ramp
``loop.servo``            servo (position or torque) with the inertia feed-forward, ``mj_step``
``loop.recording``        the ``.dsrec`` format and its reader, the events, the row buffer
``loop.stop``             the stop logic (first reason wins, ramp start) and ``RunResult``
``loop.loop``             ``ControlLoop``: the tick, the clock, recovery from a fault
========================  =====================================================================

Everything users import lives here (``from dsmotion.robot.loop import ControlLoop, LoopConfig``).
"""

from __future__ import annotations

from .config import (
    OPTION_GROUPS,
    ClockConfig,
    ControllerConfig,
    FaultConfig,
    FrankaConfig,
    IKConfig,
    LoopConfig,
    RecordingConfig,
    SafetyConfig,
    TerminationConfig,
)
from .loop import MAX_DURATION, ControlLoop
from .recording import (
    COLUMNS,
    FLAG_CONTACT,
    FLAG_DELAYED,
    FLAG_DROPPED,
    FLAG_LATE,
    FLAG_STOPPING,
    Recorder,
    Recording,
    load_recording,
    timing_summary,
)
from .servo import MEASURED_TOLERANCE
from .stop import SAFETY_REASONS, RunResult

__all__ = [
    "COLUMNS",
    "FLAG_CONTACT",
    "FLAG_DELAYED",
    "FLAG_DROPPED",
    "FLAG_LATE",
    "FLAG_STOPPING",
    "MAX_DURATION",
    "MEASURED_TOLERANCE",
    "OPTION_GROUPS",
    "SAFETY_REASONS",
    "ClockConfig",
    "ControlLoop",
    "ControllerConfig",
    "FaultConfig",
    "FrankaConfig",
    "IKConfig",
    "LoopConfig",
    "Recorder",
    "Recording",
    "RecordingConfig",
    "RunResult",
    "SafetyConfig",
    "TerminationConfig",
    "load_recording",
    "timing_summary",
]
