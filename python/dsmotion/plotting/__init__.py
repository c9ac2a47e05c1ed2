r"""Figures of learnt dynamical systems: vector fields, Lyapunov contours, speed maps, 3-D trajectories.

The kinds of figures of Ahonen (2018), Figs. 3.1-3.5 and 5.1-5.12:

* :func:`plot_vector_field` -- streamlines of ẋ = f(x) on a grid (one ``velocity_batch`` call), the
  demonstrations (red, solid) and the reproductions from the demonstrations' starts (black, dashed),
  optionally with the contours of the model's Lyapunov function V(x);
* :func:`plot_lyapunov` -- contours of V(x) (``model.lyapunov_batch``) under the streamlines;
* :func:`plot_speed` -- the speed ‖f(x)‖ as a colour map;
* :func:`plot_trajectories` / :func:`plot_trajectories_3d` -- demonstrations and reproductions in 2-D
  or 3-D (the thesis's Panda figures 5.4-5.12);
* :func:`plot_speed_profile` -- the speed ‖ẋ(t)‖ against time, demonstrations and reproductions;
* :func:`plot_methods` -- one vector-field panel per method for one data set (the LASA benchmark's
  per-shape figures);
* :func:`save_figure` -- atomic PNG, PDF or SVG writing (by the file's suffix).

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

from dsmotion.plotting.base import DEMO_COLOR, REPRODUCTION_COLOR, new_figure
from dsmotion.plotting.fields import field_grid, plot_lyapunov, plot_speed, plot_vector_field
from dsmotion.plotting.panels import plot_methods
from dsmotion.plotting.paths import (
    plot_speed_profile,
    plot_trajectories,
    plot_trajectories_3d,
)
from dsmotion.plotting.save import FIGURE_FORMATS, save_figure

__all__ = [
    "DEMO_COLOR",
    "FIGURE_FORMATS",
    "REPRODUCTION_COLOR",
    "field_grid",
    "new_figure",
    "plot_lyapunov",
    "plot_methods",
    "plot_speed",
    "plot_speed_profile",
    "plot_trajectories",
    "plot_trajectories_3d",
    "plot_vector_field",
    "save_figure",
]
