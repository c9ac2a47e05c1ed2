"""The learning commands: ``fit``, ``eval``, ``rollout`` and ``methods``."""

from __future__ import annotations

import argparse
import inspect
import json
import math
import sys
import time
import warnings
from pathlib import Path
from typing import Any

from dsmotion import _progress
from dsmotion.cli.common import (
    add_data_args,
    check_dim,
    console,
    finite_float,
    floats,
    indices,
    load_data,
    load_model,
    names,
    now_iso,
    out_path,
    parse_options,
)
from dsmotion.cli.tables import print_metric_table
from dsmotion.errors import InvalidInputError, InvalidParameterError

__all__ = [
    "EXIT_NOT_ACCEPTED",
    "acceptance_line",
    "add_eval_parser",
    "add_fit_parser",
    "add_methods_parser",
    "add_rollout_parser",
    "cmd_eval",
    "cmd_fit",
    "cmd_methods",
    "cmd_rollout",
]

#: Exit code of ``dsmotion fit --strict`` when the fitted model fails the acceptance check.
EXIT_NOT_ACCEPTED = 3


# --------------------------------------------------------------------------
# fit
# --------------------------------------------------------------------------
def acceptance_line(report: Any) -> str:
    """One line summing up an :class:`~dsmotion.learners.acceptance.AcceptanceReport`."""
    ratios = [t / d for t, d in zip(report.arrival_times, report.demo_durations) if t is not None]
    arrived = sum(t is not None for t in report.arrival_times)
    worst = f", slowest at {max(ratios):.2f}x its duration" if ratios else ""
    probes = getattr(report, "probe_arrival_times", ())  # (a plugin learner's report: none)
    if probes:
        worst += f" ({sum(t is not None for t in probes)} with every point 1 % about it)"
    return (
        f"acceptance check {'passed' if report.accepted else 'FAILED'}: {arrived} of "
        f"{len(report.arrival_times)} demonstration starts reach the goal in time{worst}; "
        f"convergence rate {report.convergence_rate:.4f} ({report.n_random_starts} starts); "
        f"peak speed {report.peak_speed_ratio:.2f}x the demonstrations' ({report.seconds:.2f} s)"
    )


def _learner_parameters(method: str) -> list[str] | None:
    """The options the method's learner takes, or None when it takes any (``**kwargs``)."""
    from dsmotion.learners import method_info

    try:
        factory = method_info(method).load()
    except (ImportError, AttributeError):
        return []
    names_fn = getattr(factory, "parameter_names", None)
    if callable(names_fn):
        return list(names_fn())
    try:
        params = inspect.signature(factory).parameters
    except (TypeError, ValueError):
        return []
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return None
    return [n for n in params if n != "self"]


def _fit_options(args: argparse.Namespace) -> dict[str, Any]:
    """``--option`` items with ``--base`` and ``--trim-rest`` merged in."""
    options = parse_options(args.option)
    if args.base is not None:
        if "base" in options:
            raise InvalidInputError(
                "give the base either as --base or as --option base=..., not both"
            )
        options["base"] = args.base
    if args.trim_rest is not None:
        if "trim_rest" in options:
            raise InvalidInputError(
                "give rest trimming either as --trim-rest/--no-trim-rest or as "
                "--option trim_rest=..., not both"
            )
        params = _learner_parameters(args.method)
        if params is None or "trim_rest" in params:
            options["trim_rest"] = bool(args.trim_rest)
        elif not args.trim_rest:
            raise InvalidInputError(
                f"--no-trim-rest: method {args.method!r} has no trim_rest option"
            )
    return options


def _fit_recording_warnings(
    learner: Any, demos: Any, what: str
) -> tuple[Any, list[str], list[str]]:
    """Fit inside a progress task; returns the model, the FitWarning texts and the
    DemonstrationWarning texts (other warnings are re-issued)."""
    from dsmotion.errors import DemonstrationWarning, FitWarning

    with _progress.task(what), warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FitWarning)
        warnings.simplefilter("always", DemonstrationWarning)
        model = learner.fit(demos)
    texts, data = [], []
    for w in caught:
        if issubclass(w.category, (FitWarning, DemonstrationWarning)):  # named as such
            text = f"{w.category.__name__}: " + " ".join(str(w.message).split())
            (texts if issubclass(w.category, FitWarning) else data).append(text)
        else:  # not ours to swallow
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return model, texts, data


def _model_metadata(
    args: argparse.Namespace, options: dict[str, Any], demos: Any, source: str, secs: float
) -> dict[str, Any]:
    from dsmotion import __version__
    from dsmotion.bench.common import jsonable

    return {
        "method": args.method,
        "options": jsonable(options),
        "data": source,
        "n_demos": demos.n_demos,
        "train_seconds": secs,
        "created": now_iso(),
        "dsmotion_version": __version__,
        "bounds": jsonable([list(b) for b in demos.bounding_box()]),
    }


def cmd_fit(args: argparse.Namespace) -> int:
    """``dsmotion fit``: fit, check, save the model with its metadata."""
    from dsmotion.bench import check_learner_options
    from dsmotion.bench.common import jsonable
    from dsmotion.bench.job import learner_metadata
    from dsmotion.learners import make_learner

    options = _fit_options(args)
    check_learner_options(args.method, options)
    out = out_path(args.out, (".json",))
    demos, source = load_data(args.data, dt=args.dt, demos=indices(args.demos))
    learner = make_learner(args.method, **options)
    t0 = time.perf_counter()
    what = f"fitting {args.method} on {source} ({demos.n_demos} demonstrations)"
    model, fit_warnings, data_warnings = _fit_recording_warnings(learner, demos, what)
    secs = time.perf_counter() - t0
    res = getattr(learner, "result_", None)
    report = getattr(res, "acceptance", None)
    if not callable(getattr(model, "save", None)):
        raise InvalidParameterError(
            f"the {args.method!r} learner returned {type(model).__name__}, which cannot be saved"
        )
    meta = _model_metadata(args, options, demos, source, secs)
    lm = learner_metadata(learner)
    if lm is not None:
        meta["learner"] = lm
    if report is not None and callable(getattr(report, "to_dict", None)):
        meta["acceptance"] = jsonable(report.to_dict())
    try:
        model.save(str(out), metadata=meta)
    except InvalidParameterError:
        meta.pop("learner", None)  # learner info the model file cannot hold: keep the model
        model.save(str(out), metadata=meta)
    print(
        f"saved {out}: {model.kind} model, dim {model.dim}, fitted by {args.method} on {source} "
        f"in {secs:.2f} s"
    )
    if report is not None and hasattr(report, "arrival_times"):
        print(acceptance_line(report))
    for msg in data_warnings + fit_warnings:  # the data's (a stop on the way), then the model's
        print(f"dsmotion fit: warning: {msg}", file=sys.stderr)
    if args.strict and (fit_warnings or getattr(res, "accepted", None) is False):
        shape_only = getattr(res, "accepted", None) is not False and all(
            m.startswith("ShapeWarning") for m in fit_warnings
        )
        what = (
            "does not follow the demonstrations' shape (the acceptance check's fidelity criterion)"
            if shape_only
            else "failed the acceptance check"
        )
        print(
            f"dsmotion fit: the model {what} (--strict): exit code "
            f"{EXIT_NOT_ACCEPTED} (the model file {out} is written for inspection)",
            file=sys.stderr,
        )
        return EXIT_NOT_ACCEPTED
    return 0


def add_fit_parser(sub: Any) -> argparse.ArgumentParser:
    """The ``fit`` subcommand."""
    f = sub.add_parser(
        "fit",
        help="learn a model from demonstrations and save it",
        description="Fit a learning method to demonstrations and save the model file (with "
        "metadata: method, options, data source, training time, the learner's training info).",
    )
    f.add_argument(
        "data", metavar="DATA", help="LASA shape (lasa:Angle or Angle) or a .csv/.npz file"
    )
    f.add_argument("--method", required=True, help="learning method (see `dsmotion methods`)")
    f.add_argument(
        "--option",
        action="append",
        metavar="KEY=VALUE",
        help="a learner option (repeatable); values are JSON",
    )
    f.add_argument("--base", default=None, help="base method of LMDS (seds, diffeo, linear)")
    f.add_argument("--out", required=True, metavar="MODEL.json", help="model file to write")
    f.add_argument(
        "--trim-rest",
        dest="trim_rest",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="trim the resting samples (and the acceleration phase) at the demonstrations' start "
        "and end (default: on, as every learner does)",
    )
    f.add_argument(
        "--strict",
        action="store_true",
        help=f"exit with code {EXIT_NOT_ACCEPTED} when the model fails the acceptance check, "
        "its fidelity criterion included (the FitWarning or ShapeWarning is printed either way)",
    )
    add_data_args(f)
    f.set_defaults(func=cmd_fit)
    return f


# --------------------------------------------------------------------------
# eval
# --------------------------------------------------------------------------
def _wanted_metrics(text: str | None) -> tuple[list[str], bool]:
    """(metric names, whether query_us is wanted) of ``--metrics``."""
    from dsmotion.metrics import ARRIVAL_NAMES, METRIC_NAMES

    known = list(METRIC_NAMES) + list(ARRIVAL_NAMES)
    wanted = names(text, "--metrics") or known
    query = "query_us" in wanted
    wanted = [m for m in wanted if m != "query_us"]
    bad = [m for m in wanted if m not in known]
    if bad:
        raise InvalidInputError(
            f"bad --metrics: unknown metric(s) {', '.join(bad)}; valid: {', '.join(known)}, "
            "query_us"
        )
    return wanted, query


def _print_eval(args: argparse.Namespace, doc: dict[str, Any], kind: str) -> None:
    from dsmotion.bench import format_value

    con = console()
    values, arrivals = doc["metrics"], doc["arrivals"]
    title = (
        f"{Path(args.model).name} ({doc['method'] or kind}) on {doc['data']}, "
        f"{doc['n_demos']} demonstrations"
    )
    keys = list(values)
    rows = [[format_value(n, values[n])] for n in keys]
    print_metric_table(con, title, keys, ["value"], rows, "metric")
    if arrivals is not None:
        cells = [
            [
                f"{d:.3f}",
                "—" if t is None else f"{t:.3f}",
                f"{f:.4g}",
                "—" if p is None else f"{p:.3f}",
            ]
            for d, t, f, p in zip(
                arrivals["durations"],
                arrivals["arrival_times"],
                arrivals["final_distances"],
                arrivals["probe_arrival_times"],
                strict=True,
            )
        ]
        print_metric_table(
            con,
            f"arrival from each demonstration's start (goal tolerance {arrivals['tolerance']:.4g}, "
            "time limit 2x the duration; the probes "
            f"{arrivals['probe_radius']:.4g} about the start: the latest)",
            list(arrivals["labels"]),
            ["duration (s)", "arrival (s)", "final distance", "probes' arrival (s)"],
            cells,
            "demonstration",
        )
    if doc["disagreement"] is not None:
        con.print(f"[bold]NOTE[/bold]: {doc['disagreement']}")


def cmd_eval(args: argparse.Namespace) -> int:
    """``dsmotion eval``: the metrics of a model on demonstrations."""
    import numpy as np

    from dsmotion.bench import measure_query_us
    from dsmotion.bench.common import jsonable
    from dsmotion.errors import DemonstrationWarning
    from dsmotion.metrics import disagreement, evaluate, goal_mismatch

    model, meta = load_model(args.model)
    demos, source = load_data(args.data, dt=args.dt, demos=indices(args.demos))
    check_dim(model, demos)
    wanted, query = _wanted_metrics(args.metrics)
    if args.starts < 1:
        raise InvalidInputError(f"bad --starts {args.starts}: must be >= 1")
    values: dict[str, Any] = {}
    mismatch = goal_mismatch(model, demos)  # said once, below, instead of as evaluate's warning
    arrivals: dict[str, Any] = {}  # the per-demonstration arrivals, from evaluate's integration
    with _progress.task(f"evaluating {Path(args.model).name} on {source}"):
        if wanted:
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", DemonstrationWarning)
                got = evaluate(model, demos, wanted, n_starts=args.starts, arrivals=arrivals)
                values.update(got)
        if query:
            values["query_us"] = measure_query_us(model, demos.stacked()[0])
    doc = {
        "model": str(args.model),
        "method": meta.get("method"),
        "data": source,
        "n_demos": demos.n_demos,
        "n_starts": args.starts,
        "metrics": values,
        "arrivals": arrivals or None,
        "disagreement": disagreement(values),
        "goal_mismatch": mismatch,
    }
    if mismatch is not None:
        print(f"dsmotion eval: warning: {mismatch}", file=sys.stderr)
    if args.json:
        print(json.dumps(jsonable(doc), indent=2))
    else:
        _print_eval(args, doc, model.kind)
    return 0


def add_eval_parser(sub: Any) -> argparse.ArgumentParser:
    """The ``eval`` subcommand."""
    e = sub.add_parser(
        "eval",
        help="metrics of a model on demonstrations",
        description="Evaluate a model file on demonstrations: all metrics (or --metrics) as a "
        "table or JSON.",
    )
    e.add_argument("model", metavar="MODEL.json")
    e.add_argument("data", metavar="DATA")
    e.add_argument("--json", action="store_true", help="print JSON instead of a table")
    e.add_argument(
        "--metrics",
        default=None,
        metavar="A,B",
        help="comma-separated metric names (default: all); query_us adds the latency",
    )
    e.add_argument(
        "--starts", type=int, default=1000, help="random starts of convergence_rate (default 1000)"
    )
    add_data_args(e)
    e.set_defaults(func=cmd_eval)
    return e


# --------------------------------------------------------------------------
# rollout
# --------------------------------------------------------------------------
def _check_rollout_args(args: argparse.Namespace, dim: int) -> Any:
    import numpy as np

    start = np.array(floats(args.start, "--start"))
    if start.shape[0] != dim:
        raise InvalidInputError(
            f"bad --start {args.start!r}: the model has dimension {dim}, got {start.shape[0]} "
            "numbers"
        )
    if not (args.dt > 0 and math.isfinite(args.dt)):
        raise InvalidInputError(f"bad --dt {args.dt}: must be a positive number")
    if not (args.t_max > 0 and math.isfinite(args.t_max)):
        raise InvalidInputError(f"bad --t-max {args.t_max}: must be a positive number")
    if args.t_max / args.dt > 5e6:
        raise InvalidInputError(
            f"--t-max / --dt = {args.t_max / args.dt:.3g} steps is too many (at most 5e6)"
        )
    return start


def _rollout_csv(r: Any, goal: Any, d: int) -> str:
    header = ["demo", "t"] + [f"x{k}" for k in range(1, d + 1)] + [f"v{k}" for k in range(1, d + 1)]
    lines = ["# goal: " + ",".join(repr(float(g)) for g in goal), ",".join(header)]
    for t, x, v in zip(r.times, r.positions, r.velocities):
        lines.append(
            ",".join(
                ["rollout", repr(float(t))]
                + [repr(float(a)) for a in x]
                + [repr(float(a)) for a in v]
            )
        )
    return "\n".join(lines) + "\n"


def cmd_rollout(args: argparse.Namespace) -> int:
    """``dsmotion rollout``: integrate a model from a start point, write CSV."""
    import numpy as np

    from dsmotion._files import atomic_write_text
    from dsmotion.rollout import rollout

    model, _ = load_model(args.model)
    start = _check_rollout_args(args, int(model.dim))
    out = out_path(args.out, (".csv",)) if args.out else None
    goal = np.asarray(model.goal, dtype=float)
    with np.errstate(all="ignore"):
        r = rollout(
            model, start, dt=args.dt, t_max=args.t_max, method=args.method, goal=goal, tol=args.tol
        )
    text = _rollout_csv(r, goal, int(model.dim))
    dist = float(np.linalg.norm(r.final - goal))
    summary = (
        f"{r.n_points} samples over {float(r.times[-1]):.4g} s; final point "
        f"[{', '.join(f'{v:.6g}' for v in r.final)}], {dist:.4g} from the goal; "
        + ("reached the goal" if r.reached_goal else "did not reach the goal tolerance")
    )
    if out is not None:
        atomic_write_text(out, text)
        print(f"wrote {out}: {summary}")
    else:
        sys.stdout.write(text)
        print(summary, file=sys.stderr)
    return 0


def add_rollout_parser(sub: Any) -> argparse.ArgumentParser:
    """The ``rollout`` subcommand."""
    r = sub.add_parser(
        "rollout",
        help="integrate a model from a start point",
        description="Integrate ẋ = f(x) from --start until the goal (or --t-max); write the "
        "trajectory as CSV (the dsmotion CSV layout: demo,t,x1..xd,v1..vd), to --out or stdout.",
    )
    r.add_argument("model", metavar="MODEL.json")
    r.add_argument(
        "--start",
        required=True,
        metavar="X,Y[,Z]",
        help="start point (negative first value: --start=-10,5 or --start -10,5)",
    )
    r.add_argument("--dt", type=finite_float, default=0.01, help="time step in s (default 0.01)")
    r.add_argument("--t-max", type=finite_float, default=10.0, help="horizon in s (default 10)")
    r.add_argument(
        "--method",
        choices=("rk4", "euler", "adaptive"),
        default="rk4",
        help="integrator (default rk4)",
    )
    r.add_argument(
        "--tol",
        type=finite_float,
        default=None,
        help="goal tolerance (default 1e-3 × start distance)",
    )
    r.add_argument(
        "--out", default=None, metavar="traj.csv", help="CSV file to write (default: stdout)"
    )
    r.set_defaults(func=cmd_rollout)
    return r


# --------------------------------------------------------------------------
# methods
# --------------------------------------------------------------------------
def cmd_methods(args: argparse.Namespace) -> int:
    """``dsmotion methods``: the registered learning methods."""
    from rich.table import Table

    from dsmotion.learners import method_info, registered_methods

    t = Table(title="learning methods")
    for c in ("name", "status", "learner", "defaults", "what"):
        t.add_column(c)
    for name in registered_methods():
        info = method_info(name)
        try:
            info.load()
            status = "available"
        except (ImportError, AttributeError) as exc:
            status = f"not available ({type(exc).__name__})"
        t.add_row(
            name,
            status,
            f"{info.module}.{info.attribute}",
            json.dumps(info.defaults) if info.defaults else "",
            info.description,
        )
    console().print(t)
    return 0


def add_methods_parser(sub: Any) -> argparse.ArgumentParser:
    """The ``methods`` subcommand."""
    m = sub.add_parser(
        "methods",
        help="list the learning methods",
        description="List the registered learning methods and whether each is available.",
    )
    m.set_defaults(func=cmd_methods)
    return m
