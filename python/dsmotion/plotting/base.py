"""Shared pieces of the figures: the Agg figure, argument checks, bounds, drawing demonstrations and
reproductions."""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from dsmotion.data.demonstrations import Demonstrations, Trajectory
from dsmotion.errors import InvalidInputError

#: Colour of demonstrations (the thesis draws them as red continuous lines).
DEMO_COLOR = "#d62728"
#: Colour of reproductions (black dashed lines in the thesis).
REPRODUCTION_COLOR = "black"
STREAM_COLOR = "#7f8c9a"
GOAL_STYLE = dict(marker="*", s=140, color="black", zorder=6, label="goal")
MARGIN = 0.15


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


def axes_of(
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


def figsize_for(
    lo: np.ndarray, hi: np.ndarray, width: float = 6.0, extra: float = 0.0
) -> tuple[float, float]:
    """A figure size whose axes box follows the plotted region's aspect ratio (clipped)."""
    ratio = float((hi[1] - lo[1]) / (hi[0] - lo[0]))
    ratio = min(max(ratio, 0.45), 1.6)
    return (width + extra, max(2.5, width * ratio + 0.9))


def check_model(model: Any) -> None:
    if not callable(getattr(model, "velocity_batch", None)):
        raise InvalidInputError(
            f"model must have a velocity_batch(X) method; {type(model).__name__} has none"
        )


def model_dim(model: Any, demos: Demonstrations | None) -> int:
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


def as_demos(demos: Any) -> Demonstrations | None:
    if demos is None or isinstance(demos, Demonstrations):
        return demos
    if isinstance(demos, Trajectory):
        return Demonstrations([demos], goal=demos.end)
    raise InvalidInputError(
        f"demos must be a Demonstrations, a Trajectory or None, got {type(demos).__name__}"
    )


def check_dims(dims: Any, d: int, n: int) -> tuple[int, ...]:
    try:
        t = tuple(int(i) for i in dims)
    except (TypeError, ValueError):
        raise InvalidInputError(f"dims must be a sequence of {n} ints, got {dims!r}") from None
    if len(t) != n or len(set(t)) != n or any(i < 0 or i >= d for i in t):
        raise InvalidInputError(f"dims must be {n} distinct indices in [0, {d}), got {dims!r}")
    return t


def goal_of(model: Any, demos: Demonstrations | None, d: int) -> np.ndarray | None:
    g = getattr(model, "goal", None) if model is not None else None
    if g is not None:
        g = np.asarray(g, dtype=float).reshape(-1)
        if g.shape == (d,) and np.all(np.isfinite(g)):
            return g
    if demos is not None:
        return np.asarray(demos.goal, dtype=float)
    return None


def plane_bounds(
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


def slice_point(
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


def check_resolution(resolution: Any) -> int:
    if (
        isinstance(resolution, bool)
        or not isinstance(resolution, (int, np.integer))
        or not 4 <= resolution <= 2000
    ):
        raise InvalidInputError(f"resolution must be an int in [4, 2000], got {resolution!r}")
    return int(resolution)


def reproductions_of(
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


def draw_paths(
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
            ax.scatter(*g, **GOAL_STYLE)
        else:
            ax.scatter(g[0], g[1], **GOAL_STYLE)
    if legend and (demos is not None or reps):
        ax.legend(loc="best", fontsize="small", framealpha=0.8)


def finish_2d(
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
