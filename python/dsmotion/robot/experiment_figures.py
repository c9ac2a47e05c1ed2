"""Figures of the robot experiment: 3-D plots like the thesis's Figs. 5.1–5.12 and offscreen
renders of a recorded run."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dsmotion.robot.loop import Recording

__all__ = ["plot_demonstrations", "plot_reproductions", "render_run"]


def _robot_figure(demos: Any, paths: Sequence[np.ndarray], path: Any, title: str) -> Path:
    """A 3-D figure in the base frame (x, y, z in metres, the legend inside), seen from in front
    of the robot (negative y, its right, on the left), written atomically by the suffix of
    ``path`` (PNG, PDF or SVG)."""
    from dsmotion.plotting import plot_trajectories_3d, save_figure

    reps = [np.asarray(P) for P in paths if len(P)]
    fig = plot_trajectories_3d(
        demos, reps, title=title, units="m", axis_names=("x", "y", "z"), figsize=(7.0, 6.0)
    )
    fig.axes[0].view_init(elev=20, azim=15)
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)


def plot_demonstrations(demos: Any, path: Any, title: str = "") -> Path:
    """3-D plot of Cartesian demonstrations (red), like the thesis's Figs. 5.1–5.3."""
    return _robot_figure(demos, [], path, title)


def plot_reproductions(demos: Any, paths: Sequence[np.ndarray], path: Any, title: str = "") -> Path:
    """3-D plot: demonstrations red continuous, reproductions on the arm black dashed (Figs. 5.4–5.12)."""
    return _robot_figure(demos, paths, path, title)


def render_run(
    panda: Any,
    recording: Recording,
    out_dir: Any,
    every: int = 40,
    width: int = 320,
    height: int = 240,
    camera: str = "overview",
    max_frames: int = 200,
) -> tuple[list[Path], str]:
    """Render a recorded run offscreen to ``out_dir/frame_XXXX.png`` (one frame every ``every`` ticks).

    Needs an offscreen OpenGL context: set ``MUJOCO_GL=egl`` before MuJoCo is first imported.
    Where the machine cannot render, nothing is written and the message says why.

    Returns
    -------
    (paths, message)
    """
    import os

    import mujoco

    try:
        from matplotlib.image import imsave
    except ImportError:  # pragma: no cover
        return [], "skipped: matplotlib is not installed"
    import warnings

    backend = os.environ.get("MUJOCO_GL", "")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # GLFW warns before it fails without a display
            renderer = mujoco.Renderer(panda.mj_model, height, width)
    except Exception as e:
        return [], (
            f"skipped: MuJoCo cannot render offscreen here (MUJOCO_GL={backend or 'unset'}; "
            f"{type(e).__name__}: {e}). Set MUJOCO_GL=egl before importing mujoco on a machine with EGL."
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    d = mujoco.MjData(panda.mj_model)
    paths = []
    Q = recording.q
    idx = list(range(0, len(Q), max(1, every)))[:max_frames]
    try:
        for n, k in enumerate(idx):
            d.qpos[panda.qpos_adr : panda.qpos_adr + 7] = Q[k]
            mujoco.mj_forward(panda.mj_model, d)
            renderer.update_scene(d, camera=camera)
            img = renderer.render()
            p = out / f"frame_{n:04d}.png"
            imsave(p, img)
            paths.append(p)
    except Exception as e:
        return paths, f"stopped after {len(paths)} frames: {type(e).__name__}: {e}"
    finally:
        renderer.close()
    return paths, f"rendered {len(paths)} frames with MUJOCO_GL={backend or 'default'}"
