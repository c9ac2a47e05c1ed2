"""The cheaper figure drawing gives the same pixels: the streamline arrows added without data-limit
updates are Matplotlib's own, and ``save_figure`` draws a laid-out figure once, not twice."""

from __future__ import annotations

import io

import numpy as np
import pytest
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import FancyArrowPatch

import dsmotion as dm
from dsmotion.data import load_lasa
from dsmotion.plotting import plot_methods, save_figure
from dsmotion.plotting.base import new_figure
from dsmotion.plotting.fields import (
    ARROW_SIZE,
    _stream,
    _streamplot_has_num_arrows,
    field_grid,
)


@pytest.fixture(scope="module")
def angle():
    return load_lasa("Angle")


@pytest.fixture(scope="module")
def swirl():
    return dm.LinearDS(np.array([[-1.0, 2.0], [-2.0, -1.0]]), [0.0, 0.0])


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    return buf.getvalue()


def _panel(swirl, draw) -> Figure:
    fig = new_figure((4.0, 4.0), dpi=80)
    ax = fig.add_subplot(1, 1, 1)
    draw(ax, field_grid(swirl, [-3.0, -3.0], [3.0, 3.0], 30))
    ax.set_xlim(-3.0, 3.0)
    ax.set_ylim(-3.0, 3.0)
    return fig


def _matplotlib_streamplot(ax, grid):
    """The streamlines as Matplotlib draws them with its own arrows (the former ``_stream``)."""
    ax.streamplot(
        grid["xs"], grid["ys"], grid["U"], grid["V"], density=1.2, color="#7f8c9a",
        linewidth=0.7, arrowsize=ARROW_SIZE, zorder=2,
    )  # fmt: skip


@pytest.mark.skipif(not _streamplot_has_num_arrows(), reason="Matplotlib < 3.10 draws its arrows")
def test_streamline_arrows_are_matplotlibs_own(swirl):
    ours = _panel(swirl, lambda ax, g: _stream(ax, g, 1.2))
    theirs = _panel(swirl, _matplotlib_streamplot)
    a, b = ours.axes[0], theirs.axes[0]
    arrows = [c for c in a.get_children() if isinstance(c, FancyArrowPatch)]
    assert len(arrows) == len(a.collections[0].get_segments()) > 10  # one per streamline
    assert len(arrows) == sum(isinstance(c, FancyArrowPatch) for c in b.get_children())
    assert _png(ours) == _png(theirs)  # the same pixels, bytes even


@pytest.mark.skipif(not _streamplot_has_num_arrows(), reason="Matplotlib < 3.10 draws its arrows")
def test_streamline_arrows_do_not_update_the_data_limits(swirl, monkeypatch):
    """Each arrow ``streamplot`` adds itself costs a display-coordinate path for the limits."""
    seen = []
    original = Axes._update_patch_limits

    def counting(self, patch):
        seen.append(type(patch).__name__)
        return original(self, patch)

    monkeypatch.setattr(Axes, "_update_patch_limits", counting)
    _panel(swirl, lambda ax, g: _stream(ax, g, 1.2))
    assert "FancyArrowPatch" not in seen
    _panel(swirl, _matplotlib_streamplot)
    assert "FancyArrowPatch" in seen  # the check can fail


def test_save_figure_draws_a_laid_out_figure_once(tmp_path, angle, swirl, monkeypatch):
    fig = plot_methods({"a": swirl, "b": swirl}, angle, reproductions=None, resolution=20)
    assert fig.get_layout_engine() is not None  # tight_layout's placeholder
    reference = _png(fig)  # Matplotlib's savefig: a draw without output, then the file's
    draws = []
    original = Figure.draw

    def counting(self, renderer):
        draws.append(1)
        return original(self, renderer)

    monkeypatch.setattr(Figure, "draw", counting)
    engine = fig.get_layout_engine()
    path = save_figure(fig, tmp_path / "f.png", dpi=80)
    assert len(draws) == 1
    assert path.read_bytes() == reference
    assert fig.get_layout_engine() is engine  # put back
    draws.clear()
    _png(fig)
    assert len(draws) == 2  # without save_figure: twice (the check can fail)


def _methods_png(models, demos, monkeypatch, plain: bool, **kw) -> bytes:
    from dsmotion.plotting import panels

    if plain:
        monkeypatch.setattr(panels, "_tight_layout", lambda fig, ax: fig.tight_layout())
    fig = plot_methods(models, demos, reproductions=None, resolution=20, **kw)
    monkeypatch.undo()
    return _png(fig)


@pytest.mark.parametrize("panel_size", [3.6, 0.9])  # the legend fits its axes / it does not
def test_the_layout_without_legend_searches_is_the_same(angle, swirl, monkeypatch, panel_size):
    models = {"a": swirl, "b": swirl}
    ours = _methods_png(models, angle, monkeypatch, False, panel_size=panel_size)
    plain = _methods_png(models, angle, monkeypatch, True, panel_size=panel_size)
    assert ours == plain


def test_the_layout_does_not_search_the_legend_place(angle, swirl, monkeypatch):
    from matplotlib.legend import Legend

    if not hasattr(Legend, "set_loc"):
        pytest.skip("Matplotlib < 3.8")
    searches = []
    original = Legend._find_best_position

    def counting(self, *args, **kwargs):
        searches.append(1)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(Legend, "_find_best_position", counting)
    fig = plot_methods({"a": swirl}, angle, reproductions=None, resolution=20)
    assert searches == []  # the layout searched twice before
    assert fig.axes[0].get_legend()._loc == 0  # still "best", for the draw
    fig.tight_layout()
    assert len(searches) >= 1  # a plain tight_layout searches (the check can fail)
