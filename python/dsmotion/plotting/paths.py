"""Demonstrations and reproductions without the field: in a plane, in 3-D, and speed over time."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.figure import Figure

from dsmotion.data.demonstrations import Demonstrations
from dsmotion.errors import InvalidInputError
from dsmotion.plotting.base import (
    DEMO_COLOR,
    REPRODUCTION_COLOR,
    as_demos,
    axes_of,
    check_dims,
    check_model,
    draw_paths,
    goal_of,
    model_dim,
    reproductions_of,
)

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["axis_labels", "plot_speed_profile", "plot_trajectories", "plot_trajectories_3d"]


def plot_trajectories(
    demos: Demonstrations | None = None,
    reproductions: Any = None,
    ax: Axes | None = None,
    *,
    model: Any = None,
    dims: Sequence[int] = (0, 1),
    title: str | None = None,
    legend: bool = True,
    units: str = "",
) -> Figure:
    """Demonstrations (red) and reproductions (black dashed) in a plane, without the field.

    Parameters
    ----------
    demos : Demonstrations, optional
    reproductions : "auto", None or list of (T, d) arrays
        ``"auto"`` needs ``model``.
    ax : matplotlib Axes, optional
    model : DynamicalSystem, optional
        Used for ``"auto"`` reproductions and the goal marker.
    dims, title, legend, units
        As in :func:`plot_vector_field`.

    Returns
    -------
    matplotlib.figure.Figure
    """
    demos = as_demos(demos)
    if model is not None:
        check_model(model)
    reps = reproductions_of(model, demos, reproductions)
    if demos is None and not reps:
        raise InvalidInputError("nothing to plot: pass demos or reproductions")
    d = demos.dim if demos is not None else reps[0].shape[1]
    dims_t = check_dims(dims, d, 2)
    goal = goal_of(model, demos, d)
    fig, ax = axes_of(ax)
    draw_paths(ax, demos, reps, dims_t, goal, legend)
    ax.set_aspect("equal", adjustable="datalim")
    u = f" [{units}]" if units else ""
    ax.set_xlabel(f"x{dims_t[0] + 1}{u}")
    ax.set_ylabel(f"x{dims_t[1] + 1}{u}")
    if title:
        ax.set_title(title, fontsize="medium")
    return fig


# --------------------------------------------------------------------------
# 3-D
# --------------------------------------------------------------------------
def _start_rollouts(
    model: Any, demos: Demonstrations | None, starts: Any, t_max: Any, d: int | None
) -> list[np.ndarray]:
    """RK4 rollouts of ``model`` from ``starts`` (1000 steps up to ``t_max``)."""
    if model is None:
        raise InvalidInputError("starts need a model to roll out")
    from dsmotion.rollout import rollout_batch

    S = np.asarray(starts, dtype=float)
    if S.ndim == 1:
        S = S[None, :]
    if d is not None and (S.ndim != 2 or S.shape[1] != d):
        raise InvalidInputError(f"starts must have shape (m, {d}), got {np.shape(starts)}")
    horizon = (
        t_max
        if t_max is not None
        else (2.0 * float(demos.durations().max()) if demos is not None else 10.0)
    )
    if not (isinstance(horizon, (int, float)) and math.isfinite(horizon) and horizon > 0):
        raise InvalidInputError(f"t_max must be a positive number, got {t_max!r}")
    n_steps = 1000
    goal0 = goal_of(model, demos, S.shape[1])
    with np.errstate(all="ignore"):
        paths, _ = rollout_batch(model, S, horizon / n_steps, n_steps, goal=goal0)
    return list(paths)


def axis_labels(dims: Sequence[int], units: str, names: Sequence[str] | None = None) -> list[str]:
    """``"x1 [mm]"``-style labels of the plotted coordinates (``names`` replace ``x1``, ``x2``...:
    e.g. ``("x", "y", "z")`` for a robot's base frame)."""
    u = f" [{units}]" if units else ""
    if names is not None:
        if len(names) != len(dims):
            raise InvalidInputError(f"axis_names must have {len(dims)} entries, got {names!r}")
        return [f"{n}{u}" for n in names]
    return [f"x{i + 1}{u}" for i in dims]


def _finish_3d(
    ax: Any,
    demos: Demonstrations | None,
    reps: list[np.ndarray],
    dims_t: tuple[int, ...],
    labels: list[str],
    title: str | None,
) -> None:
    """Equal scaling of the three axes, labels that read upright, the title."""
    chunks = [tr.positions[:, list(dims_t)] for tr in (demos or ())]
    chunks += [r[:, list(dims_t)][np.all(np.isfinite(r[:, list(dims_t)]), axis=1)] for r in reps]
    P = (
        np.vstack([c for c in chunks if c.size])
        if any(c.size for c in chunks)
        else np.zeros((1, 3))
    )
    lo, hi = P.min(axis=0), P.max(axis=0)
    mid, half = 0.5 * (lo + hi), 0.5 * max(float((hi - lo).max()), 1e-9) * 1.05
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    if hasattr(ax, "set_box_aspect"):
        ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    # Matplotlib turns the z label with the view, so that it can read "[m] z"; keep it upright.
    if hasattr(ax, "zaxis"):
        ax.zaxis.set_rotate_label(False)
    ax.set_zlabel(labels[2], rotation=90)
    if title:
        ax.set_title(title, fontsize="medium")


def plot_trajectories_3d(
    demos: Demonstrations | None = None,
    reproductions: Any = "auto",
    ax: Any = None,
    *,
    model: Any = None,
    starts: Any = None,
    t_max: float | None = None,
    dims: Sequence[int] = (0, 1, 2),
    title: str | None = None,
    legend: bool = True,
    units: str = "",
    axis_names: Sequence[str] | None = None,
    figsize: tuple[float, float] = (7.0, 6.0),
) -> Figure:
    """3-D demonstrations (red, solid) and reproductions (black, dashed), as in Ahonen (2018),
    Figs. 5.4-5.12.

    Parameters
    ----------
    demos : Demonstrations, optional
        Of dimension >= 3.
    reproductions : "auto", None or list of (T, d) arrays
        ``"auto"`` (needs ``model``): reproductions from the demonstrations' starts
        (:func:`dsmotion.metrics.reproduce`).
    ax : 3-D Axes, optional
    model : DynamicalSystem, optional
    starts : array_like, shape (m, d), optional
        Extra starts (needs ``model``): rolled out with RK4 until the goal (or ``t_max``) and drawn
        like the reproductions (e.g. the generalisation from unseen starts of the thesis's figures).
    t_max : float, optional
        Horizon of the ``starts`` rollouts; default twice the longest demonstration (or 10).
    dims : (int, int, int)
    title, legend, units
        The legend is drawn inside the axes.
    axis_names : (str, str, str), optional
        Names of the axes instead of ``x1``, ``x2``, ``x3`` (e.g. ``("x", "y", "z")``), followed by
        ``[units]``.
    figsize : (float, float)
        Inches, for a new figure (at the default 100 dpi: 700 × 600 pixels).

    Returns
    -------
    matplotlib.figure.Figure
    """
    demos = as_demos(demos)
    if model is not None:
        check_model(model)
        d: int | None = model_dim(model, demos)
    else:
        d = demos.dim if demos is not None else None
    reps = reproductions_of(model, demos, reproductions)
    if starts is not None:
        reps = reps + _start_rollouts(model, demos, starts, t_max, d)
    if demos is None and not reps:
        raise InvalidInputError(
            "nothing to plot: pass demos, or a model with reproductions or starts"
        )
    if d is None:
        d = reps[0].shape[1]
    if d < 3:
        raise InvalidInputError(
            f"a 3-D plot needs data of dimension >= 3, got {d}; use plot_vector_field"
        )
    dims_t = check_dims(dims, d, 3)
    labels = axis_labels(dims_t, units, axis_names)
    goal = goal_of(model, demos, d)
    fig, ax = axes_of(ax, projection="3d", figsize=figsize)
    draw_paths(ax, demos, reps, dims_t, goal, legend)
    _finish_3d(ax, demos, reps, dims_t, labels, title)
    return fig


# --------------------------------------------------------------------------
# speed over time
# --------------------------------------------------------------------------
def plot_speed_profile(
    demos: Demonstrations,
    model: Any = None,
    ax: Axes | None = None,
    *,
    reproductions: bool = True,
    title: str | None = None,
    legend: bool = True,
    units: str = "",
) -> Figure:
    """Speed against time: ‖ẋ(t)‖ of every demonstration (red) and, with a model, of the
    reproduction from its start (black, dashed), the speed the DS commands along the reproduced
    path, ‖f(x(t))‖, at the demonstration's own sample times (:func:`dsmotion.metrics.reproduce`).

    A speed profile shows what a phase plot hides: how fast the motion starts, its peak speed
    against the demonstrations', and how it slows down near the goal.

    Parameters
    ----------
    demos : Demonstrations or Trajectory
    model : DynamicalSystem, optional
    ax : matplotlib Axes, optional
    reproductions : bool
        Draw the model's reproductions (needs ``model``).
    title, legend, units
        ``units`` is the unit of length (the axis shows ``[units/s]``); the legend is drawn inside
        the axes.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    InvalidInputError
        No demonstrations, a model without ``velocity_batch``, or mismatched dimensions.
    """
    demos_c = as_demos(demos)
    if demos_c is None:
        raise InvalidInputError("plot_speed_profile needs demonstrations")
    reps: list[np.ndarray] = []
    if model is not None:
        check_model(model)
        model_dim(model, demos_c)
        if reproductions:
            reps = reproductions_of(model, demos_c, "auto")
    fig, ax = axes_of(ax, figsize=(7.0, 4.0))
    for i, tr in enumerate(demos_c):
        speed = np.linalg.norm(tr.velocities, axis=1)
        label = "demonstrations" if i == 0 else None
        ax.plot(tr.times, speed, color=DEMO_COLOR, lw=1.4, label=label)
    for i, (tr, path) in enumerate(zip(demos_c, reps)):
        with np.errstate(all="ignore"):
            v = np.asarray(model.velocity_batch(np.asarray(path, dtype=float)), dtype=float)
        speed = np.linalg.norm(v, axis=1)
        n = min(len(tr.times), len(speed))
        label = "reproductions" if i == 0 else None
        ax.plot(tr.times[:n], speed[:n], color=REPRODUCTION_COLOR, ls="--", lw=1.1, label=label)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"speed [{units}/s]" if units else "speed")
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    if legend:
        ax.legend(loc="upper right", fontsize="small", framealpha=0.8)
    if title:
        ax.set_title(title, fontsize="medium")
    return fig
