"""``dsmotion plot``: figures of a model file (PNG, PDF or SVG by the suffix of ``--out``)."""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import Any

from dsmotion import _progress
from dsmotion.cli.common import (
    add_data_args,
    check_dim,
    floats,
    indices,
    load_data,
    load_model,
    out_path,
    positive_int,
)
from dsmotion.errors import DsmotionError, InvalidInputError

__all__ = ["KINDS", "add_plot_parser", "cmd_plot", "data_of_model"]

#: ``--kind`` values; ``auto`` is ``3d`` for a model of dimension 3, else ``field``.
KINDS = ("auto", "field", "speed", "lyapunov", "3d", "speed-time")
_SUBSET = re.compile(r"^(?P<spec>.*)\[(?P<idx>[\d,]+)\]$")


def data_of_model(meta: dict[str, Any]) -> tuple[Any, str] | None:
    """The demonstrations a model file was fitted on, reloaded from its ``data`` entry
    (``lasa:Angle``, ``synthetic:...``, ``csv:/path``, ``npz:/path``, with an optional ``[i,j]``
    subset); None when the entry is missing or the data cannot be loaded any more."""
    spec = meta.get("data")
    if not isinstance(spec, str) or not spec:
        return None
    idx = None
    m = _SUBSET.match(spec)
    if m:
        spec, idx = m.group("spec"), [int(i) for i in m.group("idx").split(",") if i]
    for prefix in ("csv:", "npz:"):
        if spec.startswith(prefix):
            spec = spec[len(prefix) :]
            if not Path(spec).is_file():
                return None
    try:
        return load_data(spec, demos=idx)
    except (DsmotionError, OSError):
        return None


def _recorded_box(meta: dict[str, Any], dim: int) -> tuple[Any, Any] | None:
    import numpy as np

    b: Any = meta.get("bounds")
    try:
        lo, hi = np.asarray(b[0], dtype=np.float64), np.asarray(b[1], dtype=np.float64)
    except (TypeError, IndexError, KeyError, ValueError):
        return None
    if lo.shape != (dim,) or hi.shape != (dim,) or not np.all(np.isfinite(lo) & np.isfinite(hi)):
        return None
    return lo, hi


def _plane_bounds(args: argparse.Namespace, meta: dict[str, Any], model: Any) -> Any:
    """The extent of a 2-D plot without DATA: ``--bounds``, else the recorded data box + 15 %."""
    if args.bounds is not None:
        vals = floats(args.bounds, "--bounds", 4)
        return ((vals[0], vals[1]), (vals[2], vals[3]))
    box = _recorded_box(meta, int(model.dim))
    if box is None:
        raise InvalidInputError(
            "nothing sets the plot's extent: give DATA or --bounds xmin,xmax,ymin,ymax "
            "(the model file records no data bounds)"
        )
    lo, hi = box
    m = 0.15 * max(float((hi - lo).max()), 1e-9)
    return ((lo[0] - m, hi[0] + m), (lo[1] - m, hi[1] + m))


def _title(args: argparse.Namespace, meta: dict[str, Any], model: Any, source: str | None) -> str:
    if args.title is not None:
        return args.title
    where = source or meta.get("data")
    return f"{meta.get('method') or model.kind}" + (f" · {where}" if where else "")


def _units(meta: dict[str, Any], source: str | None) -> str:
    units = meta.get("units")
    if isinstance(units, str):
        return units
    return "mm" if (source or str(meta.get("data", ""))).startswith("lasa:") else ""


def _plot_3d(args: argparse.Namespace, ctx: dict[str, Any]) -> Any:
    import numpy as np

    from dsmotion import plotting

    model, demos, meta = ctx["model"], ctx["demos"], ctx["meta"]
    if model.dim < 3:
        raise InvalidInputError(
            f"--kind 3d needs a model of dimension >= 3; this one has dimension {model.dim} "
            "(use --kind field)"
        )
    starts = None
    if demos is None:
        box = _recorded_box(meta, int(model.dim))
        if box is None:
            raise InvalidInputError(
                "--kind 3d without DATA needs a model file that records data bounds; give DATA"
            )
        lo, hi = box
        corners = [
            [lo[i] if (k >> i) & 1 == 0 else hi[i] for i in range(model.dim)]
            for k in range(2 ** min(model.dim, 3))
        ]
        starts = np.array(corners)
    names = ("x", "y", "z") if ctx["units"] == "m" and model.dim == 3 else None
    return plotting.plot_trajectories_3d(
        demos,
        ctx["reps"] if demos is not None else None,
        model=model,
        starts=starts,
        title=ctx["title"],
        units=ctx["units"],
        axis_names=names,
    )


def _plot_2d(args: argparse.Namespace, ctx: dict[str, Any]) -> Any:
    import numpy as np

    from dsmotion import plotting

    model, demos, kind = ctx["model"], ctx["demos"], ctx["kind"]
    if kind == "speed-time":
        if demos is None:
            raise InvalidInputError(
                "--kind speed-time needs demonstrations: give DATA (the model file's data "
                f"{ctx['meta'].get('data')!r} cannot be loaded)"
            )
        return plotting.plot_speed_profile(
            demos,
            model,
            reproductions=ctx["reps"] is not None,
            title=ctx["title"],
            units=ctx["units"],
        )
    bounds = (
        None
        if demos is not None and args.bounds is None
        else _plane_bounds(args, ctx["meta"], model)
    )
    slice_at = np.array(floats(args.slice_at, "--slice-at", model.dim)) if args.slice_at else None
    common = dict(
        bounds=bounds,
        resolution=args.resolution,
        title=ctx["title"],
        units=ctx["units"],
        slice_at=slice_at,
    )
    if kind == "field":
        return plotting.plot_vector_field(
            model, demos, ctx["reps"], lyapunov=args.lyapunov, **common
        )
    if kind == "speed":
        return plotting.plot_speed(model, demos, reproductions=ctx["reps"], **common)
    return plotting.plot_lyapunov(model, demos, reproductions=ctx["reps"], **common)


def cmd_plot(args: argparse.Namespace) -> int:
    """``dsmotion plot``: a figure of a model file, with the demonstrations when given."""
    from dsmotion import plotting

    model, meta = load_model(args.model)
    out = out_path(args.out, tuple(plotting.FIGURE_FORMATS), what="--out")
    demos = source = None
    if args.data is not None:
        demos, source = load_data(args.data, dt=args.dt, demos=indices(args.demos))
        check_dim(model, demos)
    kind = args.kind if args.kind != "auto" else ("3d" if int(model.dim) == 3 else "field")
    if demos is None and kind == "speed-time":
        found = data_of_model(meta)
        if found is not None and int(found[0].dim) == int(model.dim):
            demos, source = found
    ctx = {
        "model": model,
        "meta": meta,
        "demos": demos,
        "kind": kind,
        "title": _title(args, meta, model, source),
        "units": _units(meta, source),
        "reps": None if args.no_reproductions else "auto",
    }
    with _progress.task(f"drawing {kind} of {Path(args.model).name}"):
        fig = _plot_3d(args, ctx) if kind == "3d" else _plot_2d(args, ctx)
        plotting.save_figure(fig, out, dpi=args.dpi)
    print(f"wrote {out} ({kind})")
    return 0


def add_plot_parser(sub: Any) -> argparse.ArgumentParser:
    """The ``plot`` subcommand."""
    pl = sub.add_parser(
        "plot",
        help="draw a model's vector field, speed, Lyapunov function, 3-D paths or speed profile",
        description="Draw a figure of a model (PNG, PDF or SVG, by the suffix of --out): "
        "streamlines with demonstrations and reproductions (field), the speed map (speed), "
        "Lyapunov contours (lyapunov), 3-D trajectories (3d) or the speed against time of the "
        "demonstrations and reproductions (speed-time). The default, auto, is 3d for a 3-D model "
        "and field otherwise.",
    )
    pl.add_argument("model", metavar="MODEL.json")
    pl.add_argument(
        "data", metavar="DATA", nargs="?", default=None, help="demonstrations to draw (optional)"
    )
    pl.add_argument("--out", required=True, metavar="fig.png|fig.pdf|fig.svg")
    pl.add_argument("--kind", choices=KINDS, default="auto")
    pl.add_argument(
        "--bounds",
        default=None,
        metavar="XMIN,XMAX,YMIN,YMAX",
        help="plot extent (default: from DATA or the model file)",
    )
    pl.add_argument(
        "--slice-at",
        default=None,
        metavar="X,Y,Z",
        help="for d > 2: the point whose x1-x2 plane is drawn",
    )
    pl.add_argument(
        "--resolution", type=positive_int, default=80, help="grid points per axis (default 80)"
    )
    pl.add_argument("--lyapunov", action="store_true", help="(field) overlay the Lyapunov contours")
    pl.add_argument("--no-reproductions", action="store_true", help="do not draw reproductions")
    pl.add_argument("--title", default=None)
    pl.add_argument("--dpi", type=positive_int, default=120)
    add_data_args(pl)
    pl.set_defaults(func=cmd_plot)
    return pl
