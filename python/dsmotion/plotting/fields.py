"""Figures of a model on a plane: streamlines, Lyapunov contours, speed maps."""

from __future__ import annotations

import functools
import inspect
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.colors import LogNorm, Normalize
from matplotlib.figure import Figure
from matplotlib.patches import FancyArrowPatch

from dsmotion.data.demonstrations import Demonstrations
from dsmotion.errors import InvalidInputError
from dsmotion.plotting.base import (
    MARGIN,
    STREAM_COLOR,
    as_demos,
    axes_of,
    check_dims,
    check_model,
    check_resolution,
    draw_paths,
    figsize_for,
    finish_2d,
    goal_of,
    model_dim,
    plane_bounds,
    reproductions_of,
    slice_point,
)

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["field_grid", "plot_lyapunov", "plot_speed", "plot_vector_field"]


def field_grid(
    model: Any,
    lo: Any,
    hi: Any,
    resolution: int = 60,
    dims: Sequence[int] = (0, 1),
    slice_at: Any = None,
    lyapunov: bool = False,
) -> dict[str, Any]:
    """Evaluate a model on a regular grid of a plane.

    Parameters
    ----------
    model : DynamicalSystem (anything with ``velocity_batch``)
    lo, hi : array_like, shape (2,)
        Corners of the plane (in the coordinates ``dims``).
    resolution : int
        Grid points per axis (the grid has ``resolution**2`` points).
    dims : (int, int)
        The two coordinates that vary.
    slice_at : array_like, shape (d,), optional
        Values of the other coordinates (default: the model's goal, else 0).
    lyapunov : bool
        Also evaluate ``model.lyapunov_batch`` (``None`` in the result if the model has no V).

    Returns
    -------
    dict
        ``xs (r,)``, ``ys (r,)``, ``U, V (r, r)`` the in-plane components of f (rows follow ``ys``),
        ``speed (r, r)`` ‖f‖ over all d components, ``lyap (r, r)`` or None, ``finite (r, r)`` bool
        (points where f is finite; elsewhere U, V are 0 and speed NaN).
    """
    check_model(model)
    r = check_resolution(resolution)
    d = model_dim(model, None)
    dims_t = check_dims(dims, d, 2)
    lo_a = np.asarray(lo, dtype=float).reshape(-1)
    hi_a = np.asarray(hi, dtype=float).reshape(-1)
    if lo_a.shape != (2,) or hi_a.shape != (2,) or not np.all(hi_a > lo_a):
        raise InvalidInputError(
            f"lo and hi must be (2,) with lo < hi, got {lo_a.tolist()} and {hi_a.tolist()}"
        )
    base = slice_point(slice_at, goal_of(model, None, d), None, d)
    xs = np.linspace(lo_a[0], hi_a[0], r)
    ys = np.linspace(lo_a[1], hi_a[1], r)
    GX, GY = np.meshgrid(xs, ys)
    X = np.tile(base, (r * r, 1))
    X[:, dims_t[0]] = GX.ravel()
    X[:, dims_t[1]] = GY.ravel()
    with np.errstate(all="ignore"):
        F = np.asarray(model.velocity_batch(X), dtype=float)
    if F.shape != X.shape:
        raise InvalidInputError(
            f"model.velocity_batch returned shape {F.shape} for input of shape {X.shape}"
        )
    finite = np.all(np.isfinite(F), axis=1)
    F = np.where(finite[:, None], F, 0.0)
    speed = np.where(finite, np.linalg.norm(F, axis=1), np.nan)
    lyap = None
    if lyapunov:
        fn = getattr(model, "lyapunov_batch", None)
        if callable(fn):
            with np.errstate(all="ignore"):
                vals = fn(X)
            if vals is not None:
                lyap = np.asarray(vals, dtype=float).reshape(r, r)
    return {
        "xs": xs,
        "ys": ys,
        "U": F[:, dims_t[0]].reshape(r, r),
        "V": F[:, dims_t[1]].reshape(r, r),
        "speed": speed.reshape(r, r),
        "lyap": lyap,
        "finite": finite.reshape(r, r),
    }


def _stream(
    ax: Any, grid: dict[str, Any], density: float, color: str = STREAM_COLOR, lw: float = 0.7
) -> None:
    """Streamlines of the grid's field, each with one arrow half-way along it.

    The arrows are Matplotlib's own (:meth:`~matplotlib.axes.Axes.streamplot` with one arrow per
    line: the same place, style and drawing order), added here without updating the axes' data
    limits: ``streamplot`` adds each arrow with ``add_patch``, which computes the arrow's path in
    display coordinates for the limits, that the panel then sets itself (a third of the
    streamlines' cost; the same pixels).
    """
    U, V = grid["U"], grid["V"]
    if not np.any(np.hypot(U, V) > 0):
        return  # nothing to draw (zero field or all non-finite)
    own_arrows = _streamplot_has_num_arrows()
    lines = ax.streamplot(
        grid["xs"],
        grid["ys"],
        U,
        V,
        density=density,
        color=color,
        linewidth=lw,
        arrowsize=ARROW_SIZE,
        zorder=2,
        **({"num_arrows": 0} if own_arrows else {}),
    ).lines
    if own_arrows:
        for seg in lines.get_segments():
            ax.add_artist(_midway_arrow(ax, seg, color, lw))


#: Streamline arrow size (of :meth:`matplotlib.axes.Axes.streamplot`).
ARROW_SIZE = 0.8


@functools.cache
def _streamplot_has_num_arrows() -> bool:
    """Whether this Matplotlib's ``streamplot`` takes ``num_arrows`` (3.10 and later)."""
    from matplotlib.axes import Axes

    return "num_arrows" in inspect.signature(Axes.streamplot).parameters


def _midway_arrow(ax: Any, seg: np.ndarray, color: str, lw: float) -> FancyArrowPatch:
    """The arrow ``streamplot`` puts on a streamline (vertices ``seg``) with one arrow: from the
    vertex where half the line's length is reached to the middle of the next segment."""
    tx, ty = seg[:, 0], seg[:, 1]
    s = np.cumsum(np.hypot(np.diff(tx), np.diff(ty)))
    i = np.searchsorted(s, s[-1] * 0.5)
    return FancyArrowPatch(
        (tx[i], ty[i]),
        (np.mean(tx[i : i + 2]), np.mean(ty[i : i + 2])),
        transform=ax.transData,
        arrowstyle="-|>",
        mutation_scale=10 * ARROW_SIZE,
        color=color,
        linewidth=lw,
        zorder=2,
    )


def _check_density(density: Any) -> float:
    if isinstance(density, bool) or not isinstance(density, (int, float, np.floating, np.integer)):
        raise InvalidInputError(f"density must be a positive number, got {density!r}")
    if not (math.isfinite(density) and 0 < density <= 10):
        raise InvalidInputError(f"density must be in (0, 10], got {density!r}")
    return float(density)


def _lyapunov_levels(L: np.ndarray, n: int) -> np.ndarray | None:
    vals = L[np.isfinite(L)]
    if vals.size < 4:
        return None
    # Quantile levels: readable for quadratic and for strongly warped V alike.
    levels = np.unique(np.quantile(vals, np.linspace(0.02, 0.98, n)))
    return levels if levels.size >= 2 else None


# --------------------------------------------------------------------------
# 2-D plots
# --------------------------------------------------------------------------
def plot_vector_field(
    model: Any,
    demos: Demonstrations | None = None,
    reproductions: Any = "auto",
    ax: Axes | None = None,
    *,
    bounds: Any = None,
    resolution: int = 60,
    density: float = 1.2,
    dims: Sequence[int] = (0, 1),
    slice_at: Any = None,
    lyapunov: bool = False,
    title: str | None = None,
    legend: bool = True,
    units: str = "",
    margin: float = MARGIN,
) -> Figure:
    """Streamlines of ẋ = f(x) with the demonstrations and reproductions over them.

    Parameters
    ----------
    model : DynamicalSystem
        Evaluated once on the whole grid with ``velocity_batch``.
    demos : Demonstrations, optional
        Drawn in red (solid), starts marked; they also set the default bounds.
    reproductions : "auto", None or list of (T_n, d) arrays
        ``"auto"``: reproductions from every demonstration's first point, sampled at its times
        (:func:`dsmotion.metrics.reproduce`), drawn black dashed.
    ax : matplotlib Axes, optional
    bounds : ((xmin, xmax), (ymin, ymax)), optional
        Default: the demonstrations' bounding box (and the goal) with ``margin`` on each side.
    resolution : int
        Grid points per axis.
    density : float
        Streamline density (:meth:`matplotlib.axes.Axes.streamplot`).
    dims : (int, int)
        Plotted coordinates (for d > 2, see the module notes).
    slice_at : array_like, shape (d,), optional
        Other coordinates of the plane (d > 2); default the goal.
    lyapunov : bool
        Overlay the contours of V(x) when the model has one (``lyapunov_batch`` not None).
    title, legend, units, margin
        Cosmetics; ``units`` labels the axes (e.g. ``"mm"``).

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    InvalidInputError
        A model without ``velocity_batch``, mismatched dimensions, bad bounds/dims/resolution.
    """
    check_model(model)
    demos = as_demos(demos)
    d = model_dim(model, demos)
    dims_t = check_dims(dims, d, 2)
    dens = _check_density(density)
    goal = goal_of(model, demos, d)
    lo, hi = plane_bounds(bounds, demos, goal, dims_t, margin)
    base = slice_point(slice_at, goal, demos, d)
    grid = field_grid(model, lo, hi, resolution, dims_t, base, lyapunov=lyapunov)
    reps = reproductions_of(model, demos, reproductions)
    fig, ax = axes_of(ax, figsize=figsize_for(lo, hi))
    _stream(ax, grid, dens)
    if lyapunov and grid["lyap"] is not None:
        levels = _lyapunov_levels(grid["lyap"], 12)
        if levels is not None:
            ax.contour(
                grid["xs"],
                grid["ys"],
                grid["lyap"],
                levels=levels,
                cmap="viridis",
                linewidths=0.8,
                zorder=3,
            )
    draw_paths(ax, demos, reps, dims_t, goal, legend)
    finish_2d(ax, lo, hi, dims_t, title, units)
    return fig


def plot_lyapunov(
    model: Any,
    demos: Demonstrations | None = None,
    ax: Axes | None = None,
    *,
    bounds: Any = None,
    resolution: int = 100,
    levels: int = 15,
    streamlines: bool = True,
    reproductions: Any = None,
    dims: Sequence[int] = (0, 1),
    slice_at: Any = None,
    title: str | None = None,
    legend: bool = True,
    units: str = "",
    margin: float = MARGIN,
    colorbar: bool = True,
) -> Figure:
    """Contours of the model's Lyapunov function V(x), with the flow and the demonstrations.

    V is the certificate the method provides (``model.lyapunov_batch``): for SEDS the quadratic
    V = ‖x − x*‖² of Khansari-Zadeh & Billard (2011, Thm. 1); for the diffeomorphic DS
    V = ‖Φ⁻¹(x)‖² (the base's V pulled back, Ahonen 2018 Sec. 3.2); for LMDS the base's V.
    Levels are quantiles of V over the grid so that warped functions stay readable.

    Parameters
    ----------
    model : DynamicalSystem
    demos : Demonstrations, optional
    ax : matplotlib Axes, optional
    bounds, resolution, dims, slice_at, title, legend, units, margin
        As in :func:`plot_vector_field`.
    levels : int
        Number of contour levels (>= 2).
    streamlines : bool
        Draw the flow's streamlines too.
    reproductions : "auto", None or list of arrays
        As in :func:`plot_vector_field` (default: none).
    colorbar : bool

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    InvalidInputError
        The model has no Lyapunov function (``lyapunov_batch`` missing or returning None), or bad
        arguments.
    """
    check_model(model)
    if (
        isinstance(levels, bool)
        or not isinstance(levels, (int, np.integer))
        or not 2 <= levels <= 200
    ):
        raise InvalidInputError(f"levels must be an int in [2, 200], got {levels!r}")
    demos = as_demos(demos)
    d = model_dim(model, demos)
    dims_t = check_dims(dims, d, 2)
    goal = goal_of(model, demos, d)
    lo, hi = plane_bounds(bounds, demos, goal, dims_t, margin)
    base = slice_point(slice_at, goal, demos, d)
    grid = field_grid(model, lo, hi, resolution, dims_t, base, lyapunov=True)
    if grid["lyap"] is None:
        kind = getattr(model, "kind", type(model).__name__)
        raise InvalidInputError(
            f"the {kind} model has no Lyapunov function (lyapunov_batch returned None)"
        )
    lev = _lyapunov_levels(grid["lyap"], int(levels))
    fig, ax = axes_of(ax, figsize=figsize_for(lo, hi, extra=1.2 if colorbar else 0.0))
    if lev is not None:
        _lyapunov_contours(fig, ax, grid, lev, colorbar)
    if streamlines:
        _stream(ax, grid, 1.0, color="white", lw=0.6)
    reps = reproductions_of(model, demos, reproductions)
    draw_paths(ax, demos, reps, dims_t, goal, legend)
    finish_2d(ax, lo, hi, dims_t, title, units)
    return fig


def _lyapunov_contours(
    fig: Figure, ax: Any, grid: dict[str, Any], lev: np.ndarray, colorbar: bool
) -> None:
    """Filled contours of V with thin black lines between them (and a colour bar)."""
    xyz = (grid["xs"], grid["ys"], grid["lyap"])
    cf = ax.contourf(*xyz, levels=lev, cmap="viridis", alpha=0.55, zorder=1, extend="both")
    ax.contour(*xyz, levels=lev, colors="k", linewidths=0.4, alpha=0.6, zorder=1)
    if colorbar:
        fig.colorbar(cf, ax=ax, label="V(x)", shrink=0.85)


def _speed_norm(S: np.ndarray, log: bool | None, vmax: Any) -> tuple[np.ndarray, Normalize]:
    """The colour scale of a speed map (logarithmic when asked, or by default when the speeds span
    more than a factor 100), and the speeds to draw with it."""
    vals = S[np.isfinite(S)]
    pos = vals[vals > 0]
    if log is None:
        log = bool(pos.size and pos.max() / max(pos.min(), 1e-300) > 100.0)
    top = float(vmax) if vmax is not None else (float(vals.max()) if vals.size else 1.0)
    top = top if top > 0 else 1.0
    if log and pos.size:
        vmin = min(max(float(pos.min()), top * 1e-6), 0.5 * top)
        return np.where(S > 0, S, vmin), LogNorm(vmin=vmin, vmax=top)
    return S, Normalize(vmin=0.0, vmax=top)


def plot_speed(
    model: Any,
    demos: Demonstrations | None = None,
    ax: Axes | None = None,
    *,
    bounds: Any = None,
    resolution: int = 100,
    log: bool | None = None,
    cmap: str = "viridis",
    streamlines: bool = True,
    reproductions: Any = None,
    dims: Sequence[int] = (0, 1),
    slice_at: Any = None,
    title: str | None = None,
    legend: bool = True,
    units: str = "",
    margin: float = MARGIN,
    colorbar: bool = True,
    vmax: float | None = None,
) -> Figure:
    """The speed ‖f(x)‖ as a colour map (with light streamlines and the demonstrations).

    Parameters
    ----------
    model : DynamicalSystem
    demos : Demonstrations, optional
    ax : matplotlib Axes, optional
    bounds, resolution, dims, slice_at, title, legend, units, margin
        As in :func:`plot_vector_field`.
    log : bool, optional
        Logarithmic colour scale; default: when the finite speeds span more than two decades.
    cmap : str
        Matplotlib colour map name.
    streamlines : bool
    reproductions : "auto", None or list of arrays
        As in :func:`plot_vector_field` (default: none).
    colorbar : bool
    vmax : float, optional
        Top of the colour scale (default: the largest finite speed on the grid); speeds above it
        saturate. Give the same value to several plots to compare them.

    Returns
    -------
    matplotlib.figure.Figure
    """
    check_model(model)
    if vmax is not None and not (
        isinstance(vmax, (int, float, np.floating)) and math.isfinite(vmax) and vmax > 0
    ):
        raise InvalidInputError(f"vmax must be a positive number, got {vmax!r}")
    demos = as_demos(demos)
    d = model_dim(model, demos)
    dims_t = check_dims(dims, d, 2)
    goal = goal_of(model, demos, d)
    lo, hi = plane_bounds(bounds, demos, goal, dims_t, margin)
    base = slice_point(slice_at, goal, demos, d)
    grid = field_grid(model, lo, hi, resolution, dims_t, base)
    S = grid["speed"]
    fig, ax = axes_of(ax, figsize=figsize_for(lo, hi, extra=1.2 if colorbar else 0.0))
    S, norm = _speed_norm(S, log, vmax)
    xy = (grid["xs"], grid["ys"])
    mesh = ax.pcolormesh(
        *xy, np.ma.masked_invalid(S), shading="auto", cmap=cmap, norm=norm, zorder=1
    )
    if colorbar:
        u = f" [{units}/s]" if units else ""
        fig.colorbar(mesh, ax=ax, label=f"‖f(x)‖{u}", shrink=0.85)
    if streamlines:
        _stream(ax, grid, 0.9, color="white", lw=0.5)
    reps = reproductions_of(model, demos, reproductions)
    draw_paths(ax, demos, reps, dims_t, goal, legend)
    finish_2d(ax, lo, hi, dims_t, title, units)
    return fig
