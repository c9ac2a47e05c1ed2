"""Several methods side by side: one panel per method for one data set."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from dsmotion.data.demonstrations import Demonstrations
from dsmotion.errors import InvalidInputError
from dsmotion.plotting.base import MARGIN, as_demos, draw_paths, finish_2d, new_figure, plane_bounds
from dsmotion.plotting.fields import field_grid, plot_lyapunov, plot_speed, plot_vector_field

__all__ = ["plot_methods"]


def plot_methods(
    models: Mapping[str, Any],
    demos: Demonstrations,
    *,
    kind: str = "field",
    reproductions: Mapping[str, Any] | str | None = "auto",
    ncols: int | None = None,
    panel_size: float = 3.6,
    resolution: int = 50,
    density: float = 1.0,
    suptitle: str | None = None,
    units: str = "",
    subtitles: Mapping[str, str] | None = None,
) -> Figure:
    """One panel per method for one data set (the LASA benchmark's per-shape figure).

    Parameters
    ----------
    models : mapping name -> model, or name -> str / exception
        A value that is not a model (a failure message or an exception) gives a panel that says so.
    demos : Demonstrations
        Drawn in every panel; the bounds are shared.
    kind : {"field", "speed", "lyapunov"}
        What each panel shows: :func:`plot_vector_field`, :func:`plot_speed` or :func:`plot_lyapunov`
        (a model without a Lyapunov function gets a panel that says so).
    reproductions : "auto", None, or mapping name -> list of arrays
        Per-method reproductions (``"auto"``: computed, see :func:`plot_vector_field`).
    ncols : int, optional
        Panels per row (default: up to 3).
    panel_size : float
        Inches per panel.
    resolution, density
        Of each panel's grid and streamlines.
    suptitle : str, optional
    units : str
    subtitles : mapping name -> str, optional
        A second title line per panel (e.g. a metric).

    Returns
    -------
    matplotlib.figure.Figure
        The first panel that shows a model carries the legend (demonstrations, reproductions,
        goal), inside its axes (``loc="best"``).
    """
    demos, ncols, nrows = _check_methods_args(models, demos, kind, ncols)
    lo, hi = plane_bounds(None, demos, np.asarray(demos.goal, dtype=float), (0, 1), MARGIN)
    ratio = min(max(float((hi[1] - lo[1]) / (hi[0] - lo[0])), 0.45), 1.6)
    fig = new_figure(
        (panel_size * ncols, (panel_size * ratio + 0.9) * nrows + (0.4 if suptitle else 0.0))
    )
    shared_vmax = _shared_speed_max(models, lo, hi, resolution) if kind == "speed" else None
    style = dict(resolution=resolution, units=units, legend=False, bounds=np.column_stack([lo, hi]))
    legend_ax = None
    for k, (name, model) in enumerate(models.items()):
        ax = fig.add_subplot(nrows, ncols, k + 1)
        sub = (subtitles or {}).get(name)
        title = name if not sub else f"{name}\n{sub}"
        if not callable(getattr(model, "velocity_batch", None)):
            text = "failed:\n" + _wrap(str(model) if model is not None else "no model", 30)
            _failed_panel(ax, demos, text, lo, hi, title, units)
            continue
        reps = reproductions.get(name) if isinstance(reproductions, Mapping) else reproductions
        if kind == "field":
            plot_vector_field(model, demos, reps, ax, density=density, title=title, **style)
        elif kind == "speed":
            plot_speed(model, demos, ax, title=title, log=False, vmax=shared_vmax, **style)
        elif _has_lyapunov(model, demos):
            plot_lyapunov(model, demos, ax, title=title, colorbar=False, **style)
        else:
            _failed_panel(ax, demos, "no Lyapunov function", lo, hi, title, units, color="#555")
            continue
        if legend_ax is None:  # one legend, inside the first drawn panel
            _panel_legend(ax)
            legend_ax = ax
    if suptitle:
        fig.suptitle(suptitle)
    _tight_layout(fig, legend_ax)
    return fig


def _check_methods_args(
    models: Any, demos: Any, kind: Any, ncols: Any
) -> tuple[Demonstrations, int, int]:
    """(demonstrations, columns, rows) of :func:`plot_methods`, or InvalidInputError."""
    if not isinstance(models, Mapping) or len(models) == 0:
        raise InvalidInputError("models must be a non-empty mapping of method name -> model")
    if kind not in ("field", "speed", "lyapunov"):
        raise InvalidInputError(f"kind must be 'field', 'speed' or 'lyapunov', got {kind!r}")
    checked = as_demos(demos)
    if checked is None:
        raise InvalidInputError("plot_methods needs demonstrations")
    n = len(models)
    if ncols is None:
        ncols = min(n, 3)
    if isinstance(ncols, bool) or not isinstance(ncols, (int, np.integer)) or ncols < 1:
        raise InvalidInputError(f"ncols must be an int >= 1, got {ncols!r}")
    ncols = min(int(ncols), n)
    return checked, ncols, int(math.ceil(n / ncols))


def _shared_speed_max(
    models: Mapping[str, Any], lo: np.ndarray, hi: np.ndarray, resolution: int
) -> float | None:
    """One linear colour scale for every speed panel (the 99th percentile), so that they compare."""
    speeds = [
        field_grid(m, lo, hi, min(int(resolution), 40))["speed"]
        for m in models.values()
        if callable(getattr(m, "velocity_batch", None))
    ]
    vals = np.concatenate([s_[np.isfinite(s_)].ravel() for s_ in speeds]) if speeds else np.zeros(0)
    if vals.size and np.quantile(vals, 0.99) > 0:
        return float(np.quantile(vals, 0.99))
    return None


def _has_lyapunov(model: Any, demos: Demonstrations) -> bool:
    fn = getattr(model, "lyapunov_batch", None)
    return callable(fn) and fn(np.asarray(demos.goal, dtype=float)[None, :]) is not None


def _tight_layout(fig: Figure, legend_ax: Any) -> None:
    """``fig.tight_layout()`` without the two searches of the legend's ``"best"`` place it makes
    (each tests every line and arrow of the panel; the draw searches once more, for the place
    it shows).

    When the legend fits inside its axes at two opposite corners, it is inside them wherever
    "best" puts it, so the union of boxes the layout computes is that of the legend at a fixed
    corner: the layout is done with it there, and ``"best"`` put back for the draw. Otherwise,
    and with Matplotlib < 3.8 (no ``Legend.set_loc``), a plain ``tight_layout``.
    """
    leg = legend_ax.get_legend() if legend_ax is not None else None
    if leg is None or not callable(getattr(leg, "set_loc", None)):
        fig.tight_layout()
        return
    renderer = fig.canvas.get_renderer()
    legend_ax.apply_aspect()  # the layout measures the axes so adjusted, as here
    inside = all(_legend_inside(leg, legend_ax, c, renderer) for c in ("lower left", "upper right"))
    if not inside:
        leg.set_loc("best")
    try:
        fig.tight_layout()
    finally:
        leg.set_loc("best")


def _legend_inside(leg: Any, ax: Any, loc: str, renderer: Any) -> bool:
    leg.set_loc(loc)
    b, a = leg.get_tightbbox(renderer), ax.get_window_extent(renderer)
    return a.x0 <= b.x0 and b.x1 <= a.x1 and a.y0 <= b.y0 and b.y1 <= a.y1


def _panel_legend(ax: Any) -> None:
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(handles, labels, loc="best", fontsize="x-small", framealpha=0.8)


def _failed_panel(
    ax: Any,
    demos: Demonstrations,
    text: str,
    lo: np.ndarray,
    hi: np.ndarray,
    title: str,
    units: str,
    color: str = "#a00",
) -> None:
    draw_paths(ax, demos, [], (0, 1), np.asarray(demos.goal), legend=False)
    ax.text(
        0.5,
        0.5,
        text,
        transform=ax.transAxes,
        ha="center",
        va="center",
        fontsize="small",
        color=color,
        zorder=10,
        bbox=dict(facecolor="white", alpha=0.9, edgecolor=color),
    )
    finish_2d(ax, lo, hi, (0, 1), title, units)


def _wrap(text: str, width: int) -> str:
    words, lines, cur = text.split(), [], ""
    for w in words:
        if len(cur) + len(w) + 1 > width and cur:
            lines.append(cur)
            cur = w
        else:
            cur = f"{cur} {w}".strip()
    if cur:
        lines.append(cur)
    return "\n".join(lines[:6]) + ("\n…" if len(lines) > 6 else "")
