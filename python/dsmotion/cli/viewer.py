"""``dsmotion sim --viewer``: replay the recorded runs of a simulation in MuJoCo's interactive
(passive) viewer, at wall-clock speed.

The viewer needs a display. Without one (no ``DISPLAY``/``WAYLAND_DISPLAY`` on Linux, or a viewer
that fails to open) the replay is skipped with a message, and the command still succeeds: the
simulation's results are on disk either way.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["headless_reason", "replay", "show_runs"]

#: Frames per second of the replay (every ``1000 / FPS``-th sample of a 1 kHz recording).
FPS = 50


def headless_reason(environ: Any = None, platform: str | None = None) -> str | None:
    """Why no interactive window can open here (None: a display seems available)."""
    env = os.environ if environ is None else environ
    plat = sys.platform if platform is None else platform
    if plat.startswith("linux") and not (env.get("DISPLAY") or env.get("WAYLAND_DISPLAY")):
        return "no display (neither DISPLAY nor WAYLAND_DISPLAY is set)"
    if plat == "darwin" and "mjpython" not in Path(sys.executable).name:
        return "on macOS MuJoCo's passive viewer needs the mjpython launcher"
    return None


def replay(
    launch: Callable[[Any, Any], Any],
    mj_model: Any,
    qpos_adr: int,
    runs: list[Any],
    fps: int = FPS,
    sleep: Callable[[float], None] = time.sleep,
) -> int:
    """Show each run's joint positions ``q`` (T, 7) at 1 kHz in a viewer opened by
    ``launch(model, data)``; returns the number of frames shown. Stops when the window closes."""
    import mujoco

    data = mujoco.MjData(mj_model)
    step = max(1, round(1000 / fps))
    shown = 0
    with launch(mj_model, data) as view:
        for q in runs:
            for k in range(0, len(q), step):
                if not view.is_running():
                    return shown
                data.qpos[qpos_adr : qpos_adr + 7] = q[k]
                mujoco.mj_forward(mj_model, data)
                view.sync()
                shown += 1
                sleep(1.0 / fps)
    return shown


def show_runs(out: Path, launch: Callable[[Any, Any], Any] | None = None) -> str:
    """Replay ``out/run_*.dsrec`` in the viewer; returns a line saying what happened."""
    runs = sorted(Path(out).glob("run_*.dsrec"))
    if not runs:
        return f"viewer: skipped, no recorded run (run_*.dsrec) in {out}"
    if launch is None:
        reason = headless_reason()
        if reason is not None:
            return f"viewer: skipped, {reason}; the recordings are {out}/run_*.dsrec"
    try:
        import mujoco.viewer

        from dsmotion.robot.loop import load_recording
        from dsmotion.robot.panda import build_panda
    except ImportError as exc:
        return f"viewer: skipped, {exc}"
    panda = build_panda()
    qs = [load_recording(p).q for p in runs]
    try:
        frames = replay(launch or mujoco.viewer.launch_passive, panda.mj_model, panda.qpos_adr, qs)
    except Exception as exc:  # a window that cannot open (GLFW, GL context): say so, go on
        return f"viewer: skipped, it could not open ({type(exc).__name__}: {exc})"
    return f"viewer: replayed {len(runs)} run(s), {frames} frame(s)"
