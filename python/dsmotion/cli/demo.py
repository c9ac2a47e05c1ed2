"""``dsmotion demo``: the main job. Learn a few LASA shapes with every method, print the metrics,
draw the figures, reproduce one motion on the simulated Panda, and write ``report.md``."""

from __future__ import annotations

import argparse
import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dsmotion import _progress
from dsmotion.cli import robot as robot_cmd
from dsmotion.cli.bench import column_titles, print_means
from dsmotion.cli.common import console, names, out_dir, positive_int
from dsmotion.cli.demo_report import DemoRun, SimOutcome, write_report
from dsmotion.cli.tables import print_items, print_metric_table, table_width
from dsmotion.errors import DsmotionError, FitWarning, InvalidInputError

__all__ = ["DEMO_SHAPES", "add_demo_parser", "cmd_demo"]

#: Shapes of ``dsmotion demo`` (a corner, a wave, a zig-zag, a long double bend).
DEMO_SHAPES = ("Angle", "Sine", "WShape", "Snake")
_QUICK_SHAPES = ("Angle",)
_DEMO_STARTS = 200
_QUICK_STARTS = 50
_QUICK_TRAIN_POINTS = 100


@dataclass
class _Settings:
    out: Path
    shapes: list[str]
    methods: list[str]
    starts: int
    train_points: int | None
    missing: list[str] = field(default_factory=list)


def _settings(args: argparse.Namespace) -> _Settings:
    from dsmotion.learners import available_methods, registered_methods

    available = available_methods()
    starts = args.starts or (_QUICK_STARTS if args.quick else _DEMO_STARTS)
    train_points = args.train_points or (_QUICK_TRAIN_POINTS if args.quick else None)
    return _Settings(
        out=out_dir(args.out),
        shapes=names(args.shapes, "--shapes") or list(_QUICK_SHAPES if args.quick else DEMO_SHAPES),
        methods=names(args.methods, "--methods") or available,
        starts=starts,
        train_points=train_points,
        missing=[n for n in registered_methods() if n not in available],
    )


def _print_intro(con: Any, s: _Settings) -> None:
    resampled = (
        f"; training data resampled to {s.train_points} points per demonstration"
        if s.train_points
        else ""
    )
    con.print(
        f"[bold]dsmotion demo[/bold]: {len(s.shapes)} LASA shape(s) ({', '.join(s.shapes)}) × "
        f"{len(s.methods)} method(s) ({', '.join(s.methods)}); convergence from {s.starts} random "
        f"starts{resampled}"
    )
    if s.missing:
        con.print(f"not available in this installation: {', '.join(s.missing)}")


def _clear_partials(out: Path) -> None:
    part = out / "partial"
    if part.is_dir():
        for f in part.glob("*__*__*.json"):
            f.unlink()


def _extra_figures(con: Any, obj: Mapping[str, Any], s: _Settings) -> list[tuple[str, str]]:
    """Speed maps and Lyapunov functions of every method on the first shape."""
    from dsmotion import plotting
    from dsmotion.core import load_model
    from dsmotion.data import load_lasa

    first = s.shapes[0]
    demos = load_lasa(first)
    models: dict[str, Any] = {}
    for m in s.methods:
        e = obj["results"][first][m]["all"]
        ok = e.get("model") and not e.get("error")
        models[m] = load_model(str(s.out / e["model"])) if ok else (e.get("error") or "no model")
    figs: list[tuple[str, str]] = []
    kinds = (("speed", "speed ‖f(x)‖"), ("lyapunov", "Lyapunov function V(x)"))
    with _progress.task(f"drawing the speed and Lyapunov figures of {first}", total=2) as t:
        for kind, caption in kinds:
            try:
                fig = plotting.plot_methods(
                    models, demos, kind=kind, suptitle=f"{first}: {caption}", units="mm"
                )
                rel = f"figures/{first}_{kind}.png"
                plotting.save_figure(fig, s.out / rel, dpi=100)
                figs.append((rel, f"{first}: {caption} of each method"))
            except DsmotionError as exc:
                con.print(f"[yellow]figure {kind} skipped: {exc}[/yellow]")
            t.advance()
    return figs


def _print_tables(con: Any, obj: Mapping[str, Any], s: _Settings, run: DemoRun) -> None:
    """The means and per-shape tables, printed; the same strings go into the report."""
    from dsmotion.bench import ENTRY_NUMBERS, format_value

    title = f"mean over {len(s.shapes)} shape(s), protocol 'all' (train = test = 7 demonstrations)"
    run.mean_labels, run.headers, run.mean_cells = print_means(con, obj, "all", title)
    titles = column_titles()
    headers = [titles[c] for c in ENTRY_NUMBERS]
    for sh in s.shapes:
        for m in s.methods:
            e = obj["results"][sh][m]["all"]
            run.shape_labels.append(f"{sh} · {m}")
            run.shape_cells.append(
                ["failed"] + [""] * (len(headers) - 1)
                if e.get("error")
                else [format_value(c, e.get(c)) for c in ENTRY_NUMBERS]
            )
            if e.get("error"):
                run.failures.append((sh, m, e["error"]))
            run.warnings += [(sh, m, w) for w in e.get("warnings") or [] if "Warning" in w]
    label = "shape · method"
    if table_width(run.shape_labels, headers, run.shape_cells, label) <= con.width:
        print_metric_table(con, "per shape", run.shape_labels, headers, run.shape_cells, label)
    else:  # a narrow terminal: one table per shape
        k = len(s.methods)
        for i, sh in enumerate(s.shapes):
            rows = run.shape_cells[i * k : (i + 1) * k]
            print_metric_table(con, sh, list(s.methods), headers, rows, "method")
    for sh, m, err in run.failures:
        con.print(f"[red]{sh} · {m} failed:[/red] {err}")
    for sh, m, text in run.warnings:
        con.print(f"[yellow]{sh} · {m}:[/yellow] {_first_sentence(text)}", highlight=False)
    if run.warnings:
        con.print("(the warnings in full: report.md, 'Warnings of the fits')")


def _first_sentence(text: str) -> str:
    """A warning's category and its first sentence, for one console line."""
    head, _, rest = text.partition(": ")
    cut = rest.find(" (")
    return f"{head}: {rest[:cut] if cut > 0 else rest}"


def _sim_figure(out: Path, res: Any) -> str | None:
    if isinstance(res, Mapping) and isinstance(res.get("figure"), str):
        try:
            return Path(res["figure"]).resolve().relative_to(out.resolve()).as_posix()
        except ValueError:
            return None
    return None


def _run_sim(out: Path, methods: list[str], quick: bool) -> SimOutcome:
    """The short simulated reproduction (its failure is reported, not raised)."""
    try:
        run_experiment = robot_cmd.robot_runner()
    except InvalidInputError as exc:
        return SimOutcome(f"skipped: {exc}")
    method = "seds" if ("seds" in methods and not quick) else "linear"
    duration, runs = (2.0, 1) if quick else (5.0, 2)
    t0 = time.perf_counter()
    try:
        with (
            _progress.task(f"simulated Panda: {method}, pattern 1, {runs} reproduction(s)"),
            warnings.catch_warnings(record=True) as caught,
        ):
            warnings.simplefilter("always", FitWarning)
            res = robot_cmd.call_run_experiment(
                run_experiment,
                method=method,
                pattern=1,
                duration=duration,
                realtime=False,
                out_dir=str(out / "sim"),
                n_reproductions=runs,
            )
    except Exception as exc:
        msg = " ".join(str(exc).split())
        return SimOutcome(f"failed: {type(exc).__name__}: {msg}", method=method)
    secs = time.perf_counter() - t0
    status = (
        f"{method} learnt from demonstration pattern 1 (recorded on the simulated arm), then "
        f"{runs} reproduction(s) of at most {duration:g} s of simulated time in the 1 kHz loop; "
        f"{secs:.1f} s wall clock; output in `sim/`."
    )
    for w in caught:
        if issubclass(w.category, FitWarning):
            text = _first_sentence(f"{w.category.__name__}: {' '.join(str(w.message).split())}")
            status += f" The fit warned: {text}."
    return SimOutcome(status, robot_cmd.summary_items(res), method, _sim_figure(out, res))


def _sim_step(con: Any, args: argparse.Namespace, s: _Settings) -> SimOutcome:
    if args.no_sim:
        return SimOutcome("skipped: --no-sim was given")
    sim = _run_sim(s.out, s.methods, args.quick)
    con.print(f"simulation: {sim.status}")
    if sim.items:
        print_items(con, f"simulated Panda ({sim.method})", sim.items)
    return sim


def cmd_demo(args: argparse.Namespace) -> int:
    """``dsmotion demo``: the main job (module docstring)."""
    from dsmotion.bench import run_lasa_benchmark

    t_start = time.perf_counter()
    s = _settings(args)
    con = console()
    _print_intro(con, s)
    if not args.resume:
        _clear_partials(s.out)
    obj = run_lasa_benchmark(
        methods=s.methods,
        shapes=s.shapes,
        out_dir=s.out,
        protocols=("all",),
        workers=args.workers,
        n_starts=s.starts,
        progress=not args.no_progress,
        figures=True,
        train_points=s.train_points,
    )
    run = DemoRun(quick=args.quick, shapes=s.shapes, methods=s.methods, missing=s.missing)
    run.starts, run.train_points, run.obj = s.starts, s.train_points, obj
    run.extra_figures = _extra_figures(con, obj, s)
    _print_tables(con, obj, s, run)
    run.sim = _sim_step(con, args, s)
    run.wall = time.perf_counter() - t_start
    path = write_report(s.out, run)
    print(f"wrote {path} ({run.wall:.1f} s)")
    return 0


def add_demo_parser(sub: Any) -> argparse.ArgumentParser:
    """The ``demo`` subcommand."""
    d = sub.add_parser(
        "demo",
        help="learn a few LASA shapes with every method, print metrics, write figures and "
        "report.md",
        description="The main job: learn a handful of LASA shapes with every available method, "
        "print the metric table, write figures and a report.md (with the printed metrics) to the "
        "output folder, and reproduce one motion on the simulated Panda (with the sim extra).",
    )
    d.add_argument(
        "--out", default="dsmotion-demo", help="output folder (default: ./dsmotion-demo)"
    )
    d.add_argument(
        "--shapes",
        default=None,
        help=f"comma-separated LASA shapes (default: {','.join(DEMO_SHAPES)})",
    )
    d.add_argument(
        "--methods", default=None, help="comma-separated methods (default: every available one)"
    )
    d.add_argument(
        "--quick",
        action="store_true",
        help=f"a smoke run: {','.join(_QUICK_SHAPES)} only, {_QUICK_STARTS} starts, training data "
        f"resampled to {_QUICK_TRAIN_POINTS} points",
    )
    d.add_argument(
        "--starts",
        type=positive_int,
        default=None,
        help=f"random starts for the convergence rate (default {_DEMO_STARTS})",
    )
    d.add_argument(
        "--train-points",
        type=positive_int,
        default=None,
        help="resample training demonstrations to this many points",
    )
    d.add_argument(
        "--workers", type=positive_int, default=None, help="worker processes (default: all cores)"
    )
    d.add_argument("--no-sim", action="store_true", help="skip the simulated Panda reproduction")
    d.add_argument(
        "--resume",
        action="store_true",
        help="reuse finished jobs of an earlier demo in the same folder",
    )
    d.add_argument("--no-progress", action="store_true", help="no progress display")
    d.set_defaults(func=cmd_demo)
    return d
