"""Writing figures: PNG, PDF or SVG by the file's suffix, atomically."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

import matplotlib as mpl
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.layout_engine import PlaceHolderLayoutEngine

from dsmotion._files import atomic_write
from dsmotion.errors import InvalidInputError

__all__ = ["FIGURE_FORMATS", "save_figure"]

#: File suffixes :func:`save_figure` writes, and Matplotlib's name of each format.
FIGURE_FORMATS = {".png": "png", ".pdf": "pdf", ".svg": "svg"}


def save_figure(fig: Figure, path: str | os.PathLike[str], dpi: int = 120) -> Path:
    """Write a figure as PNG, PDF or SVG (by the file's suffix), atomically.

    The image is rendered into a temporary file in the target's folder (created if missing), flushed
    to disk and moved over the target with :func:`os.replace`, so a reader never sees a partial file.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : path-like
        Must end in ``.png``, ``.pdf`` or ``.svg`` (any case); PDF and SVG are vector formats
        (papers), PNG is rendered at ``dpi``.
    dpi : int
        Pixels per inch of a PNG (and of raster parts, e.g. a colour mesh, in PDF/SVG).

    Returns
    -------
    pathlib.Path
        The written path.

    Raises
    ------
    InvalidInputError
        Not a Figure, a path with another suffix, or a bad ``dpi``.
    """
    if not isinstance(fig, Figure):
        raise InvalidInputError(f"fig must be a matplotlib Figure, got {type(fig).__name__}")
    if not isinstance(path, (str, os.PathLike)):
        raise InvalidInputError(f"path must be a str or os.PathLike, got {type(path).__name__}")
    p = Path(path)
    fmt = FIGURE_FORMATS.get(p.suffix.lower())
    if fmt is None:
        raise InvalidInputError(f"path must end in {', '.join(FIGURE_FORMATS)}, got {str(p)!r}")
    if isinstance(dpi, bool) or not isinstance(dpi, (int, np.integer)) or not 10 <= dpi <= 1200:
        raise InvalidInputError(f"dpi must be an int in [10, 1200], got {dpi!r}")
    folder = p.parent if str(p.parent) else Path(".")
    folder.mkdir(parents=True, exist_ok=True)
    if fig.canvas is None or not hasattr(fig.canvas, "print_figure"):
        FigureCanvasAgg(fig)
    with _layout_done(fig):
        atomic_write(p, lambda fh: fig.savefig(fh, format=fmt, dpi=int(dpi)))
    return p


@contextlib.contextmanager
def _layout_done(fig: Figure) -> Iterator[None]:
    """No layout engine while saving a figure whose layout is already done.

    After :meth:`~matplotlib.figure.Figure.tight_layout` a figure keeps a placeholder engine,
    which does nothing, but for which ``savefig`` draws the whole figure once without output
    before drawing it into the file (for the layouts that are computed at draw time); without
    the engine the file is drawn once (the same bytes).
    """
    engine = fig.get_layout_engine()
    if not isinstance(engine, PlaceHolderLayoutEngine) or any(
        mpl.rcParams[k] for k in ("figure.autolayout", "figure.constrained_layout.use")
    ):
        yield
        return
    fig.set_layout_engine(None)
    try:
        yield
    finally:
        fig.set_layout_engine(engine)
