"""Hyperparameter sweeps on LASA: method × grid of learner options × seeds × shapes × protocols.

A sweep is the LASA benchmark (:mod:`dsmotion.bench.lasa`) run on *variants*: each combination of
one method's option values is one variant, named ``method[key=value,...]`` in ``results.json``
(``config.variants`` maps each name to its method and options, ``config.sweep`` keeps the grid), so
the results, the resumable partial files, ``summary.md`` and every tool that reads them work
unchanged. ``seeds`` adds the learner's ``seed`` option to the grid of each method that takes one.

The jobs run where the benchmark's do (:mod:`dsmotion.bench.runner`): the local process pool, or an
existing Dask (``backend="dask", scheduler="tcp://host:8786"``) or Ray cluster.

For the command line, :func:`add_sweep_arguments` fills a parser (``dsmotion sweep``),
:func:`add_backend_arguments` adds only ``--backend``/``--scheduler`` (``dsmotion bench lasa``), and
:func:`run_sweep_from_args` runs a parsed sweep and prints its table.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

from dsmotion._markdown import md_table
from dsmotion.bench.common import format_value
from dsmotion.bench.lasa import make_plan, run_plan
from dsmotion.bench.options import (
    check_int,
    check_learner_options,
    check_methods,
    learner_parameters,
)
from dsmotion.bench.report import SHORT, method_means
from dsmotion.bench.runner import BACKENDS
from dsmotion.errors import InvalidInputError, InvalidParameterError

__all__ = [
    "add_backend_arguments",
    "add_sweep_arguments",
    "expand_grid",
    "parse_grid",
    "run_sweep",
    "run_sweep_from_args",
    "sweep_table",
]


# --------------------------------------------------------------------------
# the grid
# --------------------------------------------------------------------------
def _label_value(v: Any) -> str:
    return v if isinstance(v, str) else json.dumps(v, separators=(",", ":"))


def _variant_label(method: str, options: Mapping[str, Any]) -> str:
    if not options:
        return method
    return f"{method}[{','.join(f'{k}={_label_value(v)}' for k, v in options.items())}]"


def _axis(method: str, key: str, values: Any) -> list[Any]:
    if isinstance(values, (str, bytes)) or not isinstance(values, Sequence):
        raise InvalidParameterError(
            f"invalid parameter `grid`: {method}.{key} must be a list of values, got {values!r}"
        )
    if not values:
        raise InvalidParameterError(f"invalid parameter `grid`: {method}.{key} has no values")
    out: list[Any] = []
    for v in values:
        if any(v == w and type(v) is type(w) for w in out):
            raise InvalidParameterError(
                f"invalid parameter `grid`: {method}.{key} lists {v!r} twice"
            )
        out.append(v)
    return out


def expand_grid(
    methods: Sequence[str],
    grid: Mapping[str, Mapping[str, Sequence[Any]]] | None = None,
    *,
    seeds: Sequence[int] | None = None,
    method_options: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, tuple[str, dict[str, Any]]]:
    """The variants of a sweep: ``{name: (method, options)}``, in grid order.

    Parameters
    ----------
    methods : sequence of str
        The methods swept (each at least once, at its defaults when it has no grid).
    grid : mapping method -> {option: values}, optional
        Each method's options to vary; every combination is one variant.
    seeds : sequence of int, optional
        Values of the learner's ``seed`` option, for each method that takes one (others run once).
    method_options : mapping method -> options, optional
        Options every variant of that method gets (not part of its name).

    Raises
    ------
    InvalidParameterError
        A grid or fixed option for a method not swept, an option the learner does not take, an
        option both fixed and varied, an empty or repeated value list.
    """
    grid = dict(grid or {})
    fixed = {m: dict(o) for m, o in (method_options or {}).items()}
    for what, table in (("grid", grid), ("method_options", fixed)):
        for m in table:
            if m not in methods:
                raise InvalidParameterError(
                    f"invalid parameter `{what}`: {m!r} is not among the methods swept "
                    f"({', '.join(methods)})"
                )
    variants: dict[str, tuple[str, dict[str, Any]]] = {}
    for m in methods:
        axes = {k: _axis(m, k, v) for k, v in (grid.get(m) or {}).items()}
        if seeds is not None and "seed" not in axes and "seed" in (learner_parameters(m) or []):
            axes["seed"] = _axis(m, "seed", list(seeds))
        both = sorted(set(axes) & set(fixed.get(m, {})))
        if both:
            raise InvalidParameterError(
                f"invalid parameter `grid`: {m}.{both[0]} is both fixed and varied"
            )
        check_learner_options(m, {**axes, **fixed.get(m, {})})
        for values in itertools.product(*axes.values()):
            varied = dict(zip(axes, values))
            variants[_variant_label(m, varied)] = (m, {**fixed.get(m, {}), **varied})
    return variants


def _split_top_level(text: str) -> list[str]:
    """``text`` split at the commas outside brackets and quotes."""
    parts, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{(":
            depth += 1
        elif ch in "]})":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return [p.strip() for p in parts]


_PY_WORDS = {"True": True, "False": False, "None": None}


def _value(text: str) -> Any:
    """A JSON value, Python's True/False/None, or else the text itself."""
    if text in _PY_WORDS:
        return _PY_WORDS[text]
    try:
        parsed = json.loads(text)
    except ValueError:
        return text
    finite = not isinstance(parsed, float) or math.isfinite(parsed)
    return parsed if finite else text


def parse_grid(items: Sequence[str] | None) -> dict[str, dict[str, list[Any]]]:
    """``["seds.n_components=3,5", "seds.tol=1e-6"]`` -> ``{"seds": {"n_components": [3, 5], ...}}``.

    Values are comma-separated JSON values (lists in brackets are one value), Python's
    True/False/None, or plain strings.

    Raises
    ------
    InvalidInputError
        An item not of the form ``METHOD.KEY=V1,V2,...``, or a key given twice.
    """
    grid: dict[str, dict[str, list[Any]]] = {}
    for item in items or ():
        head, eq, raw = item.partition("=")
        method, dot, key = head.strip().partition(".")
        if not eq or not dot or not method or not key.isidentifier() or not raw.strip():
            raise InvalidInputError(
                f"bad --grid {item!r}: expected METHOD.KEY=V1,V2,..., e.g. seds.n_components=3,5,7"
            )
        if key in grid.setdefault(method, {}):
            raise InvalidInputError(f"bad --grid: {method}.{key} is given twice")
        grid[method][key] = [_value(v) for v in _split_top_level(raw)]
    return grid


# --------------------------------------------------------------------------
# the run
# --------------------------------------------------------------------------
#: The benchmark settings a sweep passes on, and their defaults.
_BENCH_SETTINGS: dict[str, Any] = {
    "n_starts": 1000,
    "metrics": None,
    "seed": 0,
    "train_points": None,
    "query_calls": 2000,
    "lasa_folder": None,
    "figures": False,
}


def run_sweep(
    methods: Sequence[str] | str | None = None,
    grid: Mapping[str, Mapping[str, Sequence[Any]]] | None = None,
    shapes: Sequence[str] | str | None = None,
    out_dir: str | os.PathLike[str] = "lasa-sweep",
    protocols: Sequence[str] | str = ("split",),
    *,
    seeds: Sequence[int] | None = None,
    method_options: Mapping[str, Mapping[str, Any]] | None = None,
    workers: int | None = None,
    backend: str = "local",
    scheduler: str | None = None,
    retry_failed: bool = False,
    progress: bool = True,
    console: Any = None,
    **bench: Any,
) -> dict[str, Any]:
    """Run a sweep (see the module notes) and write its results like the LASA benchmark's.

    ``methods`` defaults to the methods named in ``grid``; ``protocols`` to ``"split"`` (tuning is
    judged on held-out demonstrations); ``bench`` takes the remaining keyword arguments of
    :func:`~dsmotion.bench.lasa.run_lasa_benchmark` (``n_starts``, ``metrics``, ``seed``,
    ``train_points``, ``query_calls``, ``lasa_folder``, ``figures``; figures default to off).
    Every variant's learner is built once here, so a bad option value fails before any job runs.

    Returns
    -------
    dict
        The results object (``results.json``), with ``config.variants`` and ``config.sweep``.
    """
    from dsmotion.learners import make_learner

    if methods is None and grid:
        methods = list(grid)
    names = check_methods(methods)
    variants = expand_grid(names, grid, seeds=seeds, method_options=method_options)
    for method, options in variants.values():
        make_learner(method, **options)
    unknown = sorted(set(bench) - set(_BENCH_SETTINGS))
    if unknown:
        raise TypeError(f"run_sweep() got an unexpected keyword argument {unknown[0]!r}")
    settings = {**_BENCH_SETTINGS, **bench}
    sweep = {
        "grid": {m: {k: list(v) for k, v in axes.items()} for m, axes in (grid or {}).items()},
        "seeds": None if seeds is None else list(seeds),
    }
    fixed = {label: o for label, (_, o) in variants.items() if o}
    plan = make_plan(
        variants,
        shapes,
        out_dir,
        protocols,
        workers,
        backend=backend,
        scheduler=scheduler,
        method_options=fixed,
        sweep=sweep,
        **settings,
    )
    return run_plan(plan, retry_failed=retry_failed, progress=progress, console=console)


#: The columns of the sweep's table.
TABLE_COLUMNS = ("cosine_similarity", "seds_error", "vrmse", "dtw", "convergence_rate")


def sweep_table(obj: Mapping[str, Any], protocol: str, columns: Sequence[str] = TABLE_COLUMNS):
    """The per-variant means of one protocol as a Markdown table, best ``columns[0]`` first."""
    means = method_means(obj, protocol)
    key = columns[0]
    sign = -1.0 if key in ("cosine_similarity", "convergence_rate") else 1.0

    def order(name: str) -> tuple[bool, float]:
        v = means[name][key]
        return (v is None, sign * v if v is not None else 0.0)

    rows = [
        [name, f"{means[name]['ok']}/{means[name]['ok'] + means[name]['failed']}"]
        + [format_value(c, means[name][c]) for c in columns]
        + [format_value("train_seconds", means[name]["train_seconds"])]
        for name in sorted(means, key=order)
    ]
    return md_table(["variant", "ok", *(SHORT[c] for c in columns), SHORT["train_seconds"]], rows)


# --------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------
def add_backend_arguments(parser: argparse.ArgumentParser) -> None:
    """``--backend {local,dask,ray}`` and ``--scheduler ADDRESS``."""
    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        default="local",
        help="where the jobs run: local process pool (default), an existing Dask cluster "
        "(with --scheduler) or a Ray cluster; the results do not depend on it",
    )
    parser.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="the Dask scheduler (tcp://host:8786) or Ray cluster address "
        "(default: a local cluster started for the run)",
    )


def _positive_int(text: str) -> int:
    """argparse type: a count (an int >= 1), checked as the benchmark checks its own."""
    try:
        return int(check_int("count", int(text), 1) or 1)
    except (ValueError, InvalidInputError):
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None


def _names(text: str | None) -> list[str] | None:
    return [s.strip() for s in text.split(",") if s.strip()] if text else None


def add_sweep_arguments(parser: argparse.ArgumentParser) -> None:
    """Every argument of ``dsmotion sweep``; :func:`run_sweep_from_args` reads them."""
    a = parser.add_argument
    a("--out", required=True, metavar="DIR", help="output folder (results.json, summary.md)")
    a("--grid", action="append", metavar="METHOD.KEY=V1,V2,...", help="option values to sweep")
    a("--option", action="append", metavar="METHOD.KEY=VALUE", help="a fixed learner option")
    a("--seeds", default=None, help="comma-separated learner seeds (methods taking `seed`)")
    a("--methods", default=None, help="comma-separated methods (default: those in --grid)")
    a("--shapes", default=None, help="comma-separated LASA shapes (default: all 30)")
    a("--protocols", default="split", help="all, split (default) or all,split")
    a("--workers", type=_positive_int, default=None, help="jobs at once (default: all cores)")
    a("--starts", type=_positive_int, default=1000, help="convergence starts (default 1000)")
    a("--metrics", default=None, help="comma-separated subset of the metrics (default: all)")
    a("--train-points", type=_positive_int, default=None, help="resample the training demos")
    a("--lasa-folder", default=None, help="folder of LASA .mat files")
    a("--retry-failed", action="store_true", help="recompute jobs recorded as failed")
    a("--figures", action="store_true", help="draw the per-shape figures (default: none)")
    a("--no-progress", action="store_true")
    add_backend_arguments(parser)


def _fixed_options(items: Sequence[str] | None) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for method, axes in parse_grid(items).items():
        for key, values in axes.items():
            if len(values) != 1:
                raise InvalidInputError(f"bad --option {method}.{key}: give one value (or --grid)")
            out.setdefault(method, {})[key] = values[0]
    return out


def run_sweep_from_args(args: argparse.Namespace, console: Any = None) -> dict[str, Any]:
    """Run the sweep a parser filled by :func:`add_sweep_arguments` describes; print its table.

    Returns the results object. Errors are typed (InvalidInputError, InvalidParameterError).
    """
    seeds = None
    if args.seeds:
        try:
            seeds = [int(s) for s in _split_top_level(args.seeds)]
        except ValueError:
            raise InvalidInputError(f"bad --seeds {args.seeds!r}: expected integers") from None
    obj = run_sweep(
        _names(args.methods),
        parse_grid(args.grid),
        _names(args.shapes),
        args.out,
        _names(args.protocols) or (),
        seeds=seeds,
        method_options=_fixed_options(args.option),
        workers=args.workers,
        backend=args.backend,
        scheduler=args.scheduler,
        retry_failed=args.retry_failed,
        progress=not args.no_progress,
        console=console,
        n_starts=args.starts,
        metrics=_names(args.metrics),
        train_points=args.train_points,
        lasa_folder=args.lasa_folder,
        figures=args.figures,
    )

    def write(text: str) -> None:  # plain text: variant names hold brackets, not rich markup
        if console is None:
            print(text)
        else:
            console.print(text, markup=False, highlight=False)

    for p in obj["config"]["protocols"]:
        write(f"\nSweep, protocol {p!r}, mean over {len(obj['config']['shapes'])} shape(s):\n")
        write(sweep_table(obj, p))
    run = obj["run"]
    write(
        f"\n{run['computed']} job(s) computed, {run['reused']} reused, "
        f"{run['wall_seconds']:.1f} s on {run['backend']}; wrote {args.out}/results.json"
    )
    return obj
