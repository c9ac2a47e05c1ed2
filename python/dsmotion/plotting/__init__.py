r"""Figures of learnt dynamical systems: vector fields, Lyapunov contours, speed maps, 3-D trajectories.

The kinds of figures of Ahonen (2018), Figs. 3.1-3.5 and 5.1-5.12:

* :func:`plot_vector_field` -- streamlines of ẋ = f(x) on a grid (one ``velocity_batch`` call), the
  demonstrations (red, solid) and the reproductions from the demonstrations' starts (black, dashed),
  optionally with the contours of the model's Lyapunov function V(x);
* :func:`plot_lyapunov` -- contours of V(x) (``model.lyapunov_batch``) under the streamlines;
* :func:`plot_speed` -- the speed ‖f(x)‖ as a colour map;
* :func:`plot_trajectories` / :func:`plot_trajectories_3d` -- demonstrations and reproductions in 2-D
  or 3-D (the thesis's Panda figures 5.4-5.12);
* :func:`plot_methods` -- one vector-field panel per method for one data set (the LASA benchmark's
  per-shape figures);
* :func:`save_figure` -- atomic PNG writing.

Every plotting function takes an optional ``ax`` (a Matplotlib Axes to draw into; a 3-D Axes for
:func:`plot_trajectories_3d`) and returns the :class:`~matplotlib.figure.Figure`.

No display is ever needed: figures are created with the object-oriented API and rendered by the Agg
canvas (:class:`matplotlib.backends.backend_agg.FigureCanvasAgg`), which this module attaches to each
figure it creates. It does not call ``matplotlib.use`` and never touches ``pyplot``, so importing it
does not change the backend of an interactive session; a figure drawn into an ``ax`` the caller made
keeps the caller's canvas.

For models of dimension d > 2 the 2-D plots show a plane: the coordinates ``dims`` vary over the grid
and the others are fixed at ``slice_at`` (default: the goal); the in-plane components of f are drawn
and the demonstrations are projected on the plane.

Conventions: demonstrations are :class:`~dsmotion.data.Demonstrations`; a model is anything with
``velocity_batch(X)`` (n, d) -> (n, d) (every :class:`dsmotion.DynamicalSystem`); reproductions are a
list of (T_n, d) arrays or ``"auto"`` (integrate from every demonstration's first point, sampled at the
demonstration's own times, exactly as the metrics do: :func:`dsmotion.metrics.reproduce`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LogNorm, Normalize
from matplotlib.figure import Figure

from dsmotion._files import atomic_write
from dsmotion.data.demonstrations import Demonstrations, Trajectory
from dsmotion.errors import InvalidInputError

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = [
    "DEMO_COLOR",
    "REPRODUCTION_COLOR",
    "field_grid",
    "new_figure",
    "plot_lyapunov",
    "plot_methods",
    "plot_speed",
    "plot_trajectories",
    "plot_trajectories_3d",
    "plot_vector_field",
    "save_figure",
]

#: Colour of demonstrations (the thesis draws them as red continuous lines).
DEMO_COLOR = "#d62728"
#: Colour of reproductions (black dashed lines in the thesis).
REPRODUCTION_COLOR = "black"
_STREAM_COLOR = "#7f8c9a"
_GOAL_KW = dict(marker="*", s=140, color="black", zorder=6, label="goal")
_MARGIN = 0.15


# --------------------------------------------------------------------------
# figures and checks
# --------------------------------------------------------------------------
def new_figure(figsize: tuple[float, float] = (6.0, 5.0), dpi: int = 100) -> Figure:
    """A Figure rendered by the Agg canvas (no display, no pyplot state).

    Parameters
    ----------
    figsize : (float, float)
        Width and height in inches.
    dpi : int

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = Figure(figsize=figsize, dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def _axes(
    ax: Any, projection: str | None = None, figsize: tuple[float, float] = (6.0, 5.0)
) -> tuple[Figure, Any]:
    if ax is None:
        fig = new_figure(figsize)
        return fig, fig.add_subplot(1, 1, 1, projection=projection)
    owner = getattr(ax, "figure", None)
    if owner is None or not hasattr(ax, "plot"):
        raise InvalidInputError(f"ax must be a matplotlib Axes, got {type(ax).__name__}")
    if projection == "3d" and getattr(ax, "name", "") != "3d":
        raise InvalidInputError("ax must be a 3-D Axes (projection='3d') for a 3-D plot")
    return owner, ax


def _figsize(
    lo: np.ndarray, hi: np.ndarray, width: float = 6.0, extra: float = 0.0
) -> tuple[float, float]:
    """A figure size whose axes box follows the plotted region's aspect ratio (clipped)."""
    ratio = float((hi[1] - lo[1]) / (hi[0] - lo[0]))
    ratio = min(max(ratio, 0.45), 1.6)
    return (width + extra, max(2.5, width * ratio + 0.9))


def _check_model(model: Any) -> None:
    if not callable(getattr(model, "velocity_batch", None)):
        raise InvalidInputError(
            f"model must have a velocity_batch(X) method; {type(model).__name__} has none"
        )


def _model_dim(model: Any, demos: Demonstrations | None) -> int:
    d = getattr(model, "dim", None)
    if isinstance(d, (int, np.integer)) and not isinstance(d, bool):
        if demos is not None and demos.dim != d:
            raise InvalidInputError(
                f"the model has dimension {d} but the demonstrations have dimension {demos.dim}"
            )
        return int(d)
    if demos is not None:
        return demos.dim
    goal = getattr(model, "goal", None)
    if goal is not None:
        return int(np.asarray(goal).size)
    raise InvalidInputError(
        "cannot tell the model's dimension: pass demos, or a model with `dim` or `goal`"
    )


def _as_demos(demos: Any) -> Demonstrations | None:
    if demos is None or isinstance(demos, Demonstrations):
        return demos
    if isinstance(demos, Trajectory):
        return Demonstrations([demos], goal=demos.end)
    raise InvalidInputError(
        f"demos must be a Demonstrations, a Trajectory or None, got {type(demos).__name__}"
    )


def _check_dims(dims: Any, d: int, n: int) -> tuple[int, ...]:
    try:
        t = tuple(int(i) for i in dims)
    except (TypeError, ValueError):
        raise InvalidInputError(f"dims must be a sequence of {n} ints, got {dims!r}") from None
    if len(t) != n or len(set(t)) != n or any(i < 0 or i >= d for i in t):
        raise InvalidInputError(f"dims must be {n} distinct indices in [0, {d}), got {dims!r}")
    return t


def _goal(model: Any, demos: Demonstrations | None, d: int) -> np.ndarray | None:
    g = getattr(model, "goal", None) if model is not None else None
    if g is not None:
        g = np.asarray(g, dtype=float).reshape(-1)
        if g.shape == (d,) and np.all(np.isfinite(g)):
            return g
    if demos is not None:
        return np.asarray(demos.goal, dtype=float)
    return None


def _bounds(
    bounds: Any,
    demos: Demonstrations | None,
    goal: np.ndarray | None,
    dims: tuple[int, ...],
    margin: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) of the plotted plane, each shape (len(dims),)."""
    k = len(dims)
    if bounds is not None:
        try:
            b = np.asarray(bounds, dtype=float)
        except (TypeError, ValueError):
            raise InvalidInputError(f"bounds must be numeric, got {bounds!r}") from None
        if b.shape == (2 * k,):
            b = b.reshape(k, 2)
        if b.shape != (k, 2):
            raise InvalidInputError(
                f"bounds must be {k} (min, max) pairs, e.g. ((xmin, xmax), (ymin, ymax)), got shape {np.shape(bounds)}"
            )
        if not np.all(np.isfinite(b)) or np.any(b[:, 1] <= b[:, 0]):
            raise InvalidInputError(
                f"bounds must be finite with min < max in every pair, got {b.tolist()}"
            )
        return b[:, 0].copy(), b[:, 1].copy()
    pts = []
    if demos is not None:
        lo, hi = demos.bounding_box()
        pts += [lo[list(dims)], hi[list(dims)]]
    if goal is not None:
        pts.append(goal[list(dims)])
    if not pts:
        raise InvalidInputError("cannot choose the plot's bounds: pass demos or bounds")
    P = np.array(pts)
    lo, hi = P.min(axis=0), P.max(axis=0)
    span = hi - lo
    size = float(span.max())
    if not size > 1e-12 * max(1.0, float(np.abs(P).max())):
        span = np.full(k, 2.0 * max(1.0, float(np.abs(P).max())))  # a single point: a box around it
    # Never a degenerate axis; add the margin on every side.
    span = np.maximum(span, 0.25 * float(span.max()))
    mid = 0.5 * (lo + hi)
    half = 0.5 * span * (1.0 + 2.0 * margin)
    return mid - half, mid + half


def _slice_point(
    slice_at: Any, goal: np.ndarray | None, demos: Demonstrations | None, d: int
) -> np.ndarray:
    if slice_at is not None:
        try:
            s = np.asarray(slice_at, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise InvalidInputError(f"slice_at must be numeric, got {slice_at!r}") from None
        if s.shape != (d,) or not np.all(np.isfinite(s)):
            raise InvalidInputError(
                f"slice_at must be a finite point of shape ({d},), got {np.shape(slice_at)}"
            )
        return s
    if goal is not None:
        return goal.copy()
    if demos is not None:
        return np.asarray(demos.goal, dtype=float).copy()
    return np.zeros(d)


def _check_resolution(resolution: Any) -> int:
    if (
        isinstance(resolution, bool)
        or not isinstance(resolution, (int, np.integer))
        or not 4 <= resolution <= 2000
    ):
        raise InvalidInputError(f"resolution must be an int in [4, 2000], got {resolution!r}")
    return int(resolution)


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
    _check_model(model)
    r = _check_resolution(resolution)
    d = _model_dim(model, None)
    dims_t = _check_dims(dims, d, 2)
    lo_a = np.asarray(lo, dtype=float).reshape(-1)
    hi_a = np.asarray(hi, dtype=float).reshape(-1)
    if lo_a.shape != (2,) or hi_a.shape != (2,) or not np.all(hi_a > lo_a):
        raise InvalidInputError(
            f"lo and hi must be (2,) with lo < hi, got {lo_a.tolist()} and {hi_a.tolist()}"
        )
    base = _slice_point(slice_at, _goal(model, None, d), None, d)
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


def _reproductions(
    model: Any, demos: Demonstrations | None, reproductions: Any
) -> list[np.ndarray]:
    if reproductions is None or reproductions is False:
        return []
    if isinstance(reproductions, str) or reproductions is True:
        if reproductions not in ("auto", True):
            raise InvalidInputError(
                f"reproductions must be 'auto', None or a list of (T, d) arrays, got {reproductions!r}"
            )
        if demos is None or model is None:
            return []
        from dsmotion.metrics import reproduce

        with np.errstate(all="ignore"):
            return [np.asarray(r) for r in reproduce(model, demos)]
    out = []
    for i, r in enumerate(reproductions):
        a = np.asarray(r, dtype=float)
        if a.ndim != 2 or a.shape[0] < 1:
            raise InvalidInputError(
                f"reproductions[{i}] must be a (T, d) array, got shape {a.shape}"
            )
        out.append(a)
    return out


def _draw_paths(
    ax: Any,
    demos: Demonstrations | None,
    reps: list[np.ndarray],
    dims: tuple[int, ...],
    goal: np.ndarray | None,
    legend: bool,
) -> None:
    three = len(dims) == 3
    for i, tr in enumerate(demos or ()):
        P = tr.positions[:, list(dims)]
        ax.plot(
            *P.T, color=DEMO_COLOR, lw=1.6, zorder=4, label="demonstrations" if i == 0 else None
        )
        if three:
            ax.scatter(*P[0], color=DEMO_COLOR, s=14, zorder=5)
        else:
            ax.plot(*P[0], "o", color=DEMO_COLOR, ms=3.5, zorder=5)
    for i, r in enumerate(reps):
        if r.shape[1] <= max(dims):
            raise InvalidInputError(
                f"reproductions[{i}] has dimension {r.shape[1]}, too few for dims {dims}"
            )
        P = r[:, list(dims)]
        P = P[np.all(np.isfinite(P), axis=1)]
        if P.shape[0] == 0:
            continue
        ax.plot(
            *P.T,
            color=REPRODUCTION_COLOR,
            lw=1.2,
            ls="--",
            zorder=5,
            label="reproductions" if i == 0 else None,
        )
    if goal is not None:
        g = goal[list(dims)]
        if three:
            ax.scatter(*g, **_GOAL_KW)
        else:
            ax.scatter(g[0], g[1], **_GOAL_KW)
    if legend and (demos is not None or reps):
        ax.legend(loc="best", fontsize="small", framealpha=0.8)


def _finish_2d(
    ax: Any, lo: np.ndarray, hi: np.ndarray, dims: tuple[int, ...], title: str | None, units: str
) -> None:
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal", adjustable="box")
    u = f" [{units}]" if units else ""
    ax.set_xlabel(f"x{dims[0] + 1}{u}")
    ax.set_ylabel(f"x{dims[1] + 1}{u}")
    if title:
        ax.set_title(title, fontsize="medium")


def _stream(
    ax: Any, grid: dict[str, Any], density: float, color: str = _STREAM_COLOR, lw: float = 0.7
) -> None:
    U, V = grid["U"], grid["V"]
    if not np.any(np.hypot(U, V) > 0):
        return  # nothing to draw (zero field or all non-finite)
    ax.streamplot(
        grid["xs"],
        grid["ys"],
        U,
        V,
        density=density,
        color=color,
        linewidth=lw,
        arrowsize=0.8,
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
    margin: float = _MARGIN,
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
    _check_model(model)
    demos = _as_demos(demos)
    d = _model_dim(model, demos)
    dims_t = _check_dims(dims, d, 2)
    dens = _check_density(density)
    goal = _goal(model, demos, d)
    lo, hi = _bounds(bounds, demos, goal, dims_t, margin)
    base = _slice_point(slice_at, goal, demos, d)
    grid = field_grid(model, lo, hi, resolution, dims_t, base, lyapunov=lyapunov)
    reps = _reproductions(model, demos, reproductions)
    fig, ax = _axes(ax, figsize=_figsize(lo, hi))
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
    _draw_paths(ax, demos, reps, dims_t, goal, legend)
    _finish_2d(ax, lo, hi, dims_t, title, units)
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
    margin: float = _MARGIN,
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
    _check_model(model)
    if (
        isinstance(levels, bool)
        or not isinstance(levels, (int, np.integer))
        or not 2 <= levels <= 200
    ):
        raise InvalidInputError(f"levels must be an int in [2, 200], got {levels!r}")
    demos = _as_demos(demos)
    d = _model_dim(model, demos)
    dims_t = _check_dims(dims, d, 2)
    goal = _goal(model, demos, d)
    lo, hi = _bounds(bounds, demos, goal, dims_t, margin)
    base = _slice_point(slice_at, goal, demos, d)
    grid = field_grid(model, lo, hi, resolution, dims_t, base, lyapunov=True)
    if grid["lyap"] is None:
        kind = getattr(model, "kind", type(model).__name__)
        raise InvalidInputError(
            f"the {kind} model has no Lyapunov function (lyapunov_batch returned None)"
        )
    lev = _lyapunov_levels(grid["lyap"], int(levels))
    fig, ax = _axes(ax, figsize=_figsize(lo, hi, extra=1.2 if colorbar else 0.0))
    if lev is not None:
        cf = ax.contourf(
            grid["xs"],
            grid["ys"],
            grid["lyap"],
            levels=lev,
            cmap="viridis",
            alpha=0.55,
            zorder=1,
            extend="both",
        )
        ax.contour(
            grid["xs"],
            grid["ys"],
            grid["lyap"],
            levels=lev,
            colors="k",
            linewidths=0.4,
            alpha=0.6,
            zorder=1,
        )
        if colorbar:
            fig.colorbar(cf, ax=ax, label="V(x)", shrink=0.85)
    if streamlines:
        _stream(ax, grid, 1.0, color="white", lw=0.6)
    reps = _reproductions(model, demos, reproductions)
    _draw_paths(ax, demos, reps, dims_t, goal, legend)
    _finish_2d(ax, lo, hi, dims_t, title, units)
    return fig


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
    margin: float = _MARGIN,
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
    _check_model(model)
    if vmax is not None and not (
        isinstance(vmax, (int, float, np.floating)) and math.isfinite(vmax) and vmax > 0
    ):
        raise InvalidInputError(f"vmax must be a positive number, got {vmax!r}")
    demos = _as_demos(demos)
    d = _model_dim(model, demos)
    dims_t = _check_dims(dims, d, 2)
    goal = _goal(model, demos, d)
    lo, hi = _bounds(bounds, demos, goal, dims_t, margin)
    base = _slice_point(slice_at, goal, demos, d)
    grid = field_grid(model, lo, hi, resolution, dims_t, base)
    S = grid["speed"]
    fig, ax = _axes(ax, figsize=_figsize(lo, hi, extra=1.2 if colorbar else 0.0))
    vals = S[np.isfinite(S)]
    pos = vals[vals > 0]
    if log is None:
        log = bool(pos.size and pos.max() / max(pos.min(), 1e-300) > 100.0)
    norm: Normalize
    top = float(vmax) if vmax is not None else (float(vals.max()) if vals.size else 1.0)
    top = top if top > 0 else 1.0
    if log and pos.size:
        vmin = min(max(float(pos.min()), top * 1e-6), 0.5 * top)
        norm = LogNorm(vmin=vmin, vmax=top)
        S = np.where(S > 0, S, vmin)
    else:
        norm = Normalize(vmin=0.0, vmax=top)
    mesh = ax.pcolormesh(
        grid["xs"],
        grid["ys"],
        np.ma.masked_invalid(S),
        shading="auto",
        cmap=cmap,
        norm=norm,
        zorder=1,
    )
    if colorbar:
        u = f" [{units}/s]" if units else ""
        fig.colorbar(mesh, ax=ax, label=f"‖f(x)‖{u}", shrink=0.85)
    if streamlines:
        _stream(ax, grid, 0.9, color="white", lw=0.5)
    reps = _reproductions(model, demos, reproductions)
    _draw_paths(ax, demos, reps, dims_t, goal, legend)
    _finish_2d(ax, lo, hi, dims_t, title, units)
    return fig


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
    demos = _as_demos(demos)
    if model is not None:
        _check_model(model)
    reps = _reproductions(model, demos, reproductions)
    if demos is None and not reps:
        raise InvalidInputError("nothing to plot: pass demos or reproductions")
    d = demos.dim if demos is not None else reps[0].shape[1]
    dims_t = _check_dims(dims, d, 2)
    goal = _goal(model, demos, d)
    fig, ax = _axes(ax)
    _draw_paths(ax, demos, reps, dims_t, goal, legend)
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

    Returns
    -------
    matplotlib.figure.Figure
    """
    demos = _as_demos(demos)
    if model is not None:
        _check_model(model)
        d = _model_dim(model, demos)
    elif demos is not None:
        d = demos.dim
    else:
        d = None
    reps = _reproductions(model, demos, reproductions)
    if starts is not None:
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
        goal0 = _goal(model, demos, S.shape[1])
        with np.errstate(all="ignore"):
            paths, _ = rollout_batch(model, S, horizon / n_steps, n_steps, goal=goal0)
        reps = reps + [p for p in paths]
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
    dims_t = _check_dims(dims, d, 3)
    goal = _goal(model, demos, d)
    fig, ax = _axes(ax, projection="3d", figsize=(6.5, 5.5))
    _draw_paths(ax, demos, reps, dims_t, goal, legend)
    # Equal scaling of the three axes.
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
    u = f" [{units}]" if units else ""
    ax.set_xlabel(f"x{dims_t[0] + 1}{u}")
    ax.set_ylabel(f"x{dims_t[1] + 1}{u}")
    ax.set_zlabel(f"x{dims_t[2] + 1}{u}")
    if title:
        ax.set_title(title, fontsize="medium")
    return fig


# --------------------------------------------------------------------------
# several methods side by side
# --------------------------------------------------------------------------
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
    """
    if not isinstance(models, Mapping) or len(models) == 0:
        raise InvalidInputError("models must be a non-empty mapping of method name -> model")
    if kind not in ("field", "speed", "lyapunov"):
        raise InvalidInputError(f"kind must be 'field', 'speed' or 'lyapunov', got {kind!r}")
    checked = _as_demos(demos)
    if checked is None:
        raise InvalidInputError("plot_methods needs demonstrations")
    demos = checked
    n = len(models)
    if ncols is None:
        ncols = min(n, 3)
    if isinstance(ncols, bool) or not isinstance(ncols, (int, np.integer)) or ncols < 1:
        raise InvalidInputError(f"ncols must be an int >= 1, got {ncols!r}")
    ncols = min(int(ncols), n)
    nrows = int(math.ceil(n / ncols))
    lo, hi = _bounds(None, demos, np.asarray(demos.goal, dtype=float), (0, 1), _MARGIN)
    ratio = min(max(float((hi[1] - lo[1]) / (hi[0] - lo[0])), 0.45), 1.6)
    fig = new_figure(
        (panel_size * ncols, (panel_size * ratio + 0.9) * nrows + (0.4 if suptitle else 0.0))
    )
    shared_vmax = None
    if kind == "speed":  # one linear colour scale for every panel, so that they compare
        speeds = [
            field_grid(m, lo, hi, min(int(resolution), 40))["speed"]
            for m in models.values()
            if callable(getattr(m, "velocity_batch", None))
        ]
        vals = (
            np.concatenate([s_[np.isfinite(s_)].ravel() for s_ in speeds])
            if speeds
            else np.zeros(0)
        )
        if vals.size and np.quantile(vals, 0.99) > 0:
            shared_vmax = float(np.quantile(vals, 0.99))
    for k, (name, model) in enumerate(models.items()):
        ax = fig.add_subplot(nrows, ncols, k + 1)
        sub = (subtitles or {}).get(name)
        title = name if not sub else f"{name}\n{sub}"
        if not callable(getattr(model, "velocity_batch", None)):
            _failed_panel(
                ax,
                demos,
                "failed:\n" + _wrap(str(model) if model is not None else "no model", 30),
                lo,
                hi,
                title,
                units,
            )
            continue
        if isinstance(reproductions, Mapping):
            reps: Any = reproductions.get(name)
        else:
            reps = reproductions
        box = np.column_stack([lo, hi])
        if kind == "field":
            plot_vector_field(
                model,
                demos,
                reps,
                ax,
                bounds=box,
                resolution=resolution,
                density=density,
                title=title,
                legend=False,
                units=units,
            )
        elif kind == "speed":
            plot_speed(
                model,
                demos,
                ax,
                bounds=box,
                resolution=resolution,
                title=title,
                legend=False,
                units=units,
                colorbar=True,
                log=False,
                vmax=shared_vmax,
            )
        else:
            fn = getattr(model, "lyapunov_batch", None)
            if not callable(fn) or fn(np.asarray(demos.goal, dtype=float)[None, :]) is None:
                _failed_panel(ax, demos, "no Lyapunov function", lo, hi, title, units, color="#555")
                continue
            plot_lyapunov(
                model,
                demos,
                ax,
                bounds=box,
                resolution=resolution,
                title=title,
                legend=False,
                units=units,
                colorbar=False,
            )
    if suptitle:
        fig.suptitle(suptitle)
    fig.tight_layout()
    return fig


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
    _draw_paths(ax, demos, [], (0, 1), np.asarray(demos.goal), legend=False)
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
    _finish_2d(ax, lo, hi, (0, 1), title, units)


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


# --------------------------------------------------------------------------
# saving
# --------------------------------------------------------------------------
def save_figure(fig: Figure, path: str | os.PathLike[str], dpi: int = 120) -> Path:
    """Write a figure as PNG, atomically.

    The image is rendered into a temporary file in the target's folder (created if missing), flushed
    to disk and moved over the target with :func:`os.replace`, so a reader never sees a partial file.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : path-like
        Must end in ``.png``.
    dpi : int

    Returns
    -------
    pathlib.Path
        The written path.

    Raises
    ------
    InvalidInputError
        Not a Figure, a path that does not end in ``.png``, or a bad ``dpi``.
    """
    if not isinstance(fig, Figure):
        raise InvalidInputError(f"fig must be a matplotlib Figure, got {type(fig).__name__}")
    if not isinstance(path, (str, os.PathLike)):
        raise InvalidInputError(f"path must be a str or os.PathLike, got {type(path).__name__}")
    p = Path(path)
    if p.suffix.lower() != ".png":
        raise InvalidInputError(f"path must end in .png, got {str(p)!r}")
    if isinstance(dpi, bool) or not isinstance(dpi, (int, np.integer)) or not 10 <= dpi <= 1200:
        raise InvalidInputError(f"dpi must be an int in [10, 1200], got {dpi!r}")
    folder = p.parent if str(p.parent) else Path(".")
    folder.mkdir(parents=True, exist_ok=True)
    if fig.canvas is None or not hasattr(fig.canvas, "print_figure"):
        FigureCanvasAgg(fig)
    atomic_write(p, lambda fh: fig.savefig(fh, format="png", dpi=int(dpi)))
    return p
