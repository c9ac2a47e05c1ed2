"""The robot commands: ``sim`` (the simulated Panda in MuJoCo) and ``run`` (a Franka via franky)."""

from __future__ import annotations

import argparse
import contextlib
import inspect
import json
import math
import time
from collections.abc import Mapping
from typing import Any

from dsmotion import _progress
from dsmotion.cli.common import console, finite_float, load_model, out_dir
from dsmotion.cli.tables import print_items
from dsmotion.errors import InvalidInputError

__all__ = [
    "SIM_EXTRA_HINT",
    "add_run_parser",
    "add_sim_parser",
    "call_run_experiment",
    "cmd_run",
    "cmd_sim",
    "robot_runner",
    "summary_items",
]

#: How to install what the simulation needs (the ``sim`` extra of pyproject.toml).
SIM_EXTRA_HINT = "pip install 'dsmotion[sim]' (from a clone: pip install '.[sim]')"
_SKIP_SUMMARY_KEYS = {"runs", "config", "faults", "learner", "cumulative_error_per_demo"}


def _missing_module(exc: ImportError) -> str | None:
    """The module whose import failed at the root of ``exc`` (its ``__cause__`` chain)."""
    name = None
    seen: BaseException | None = exc
    while seen is not None:
        if isinstance(seen, ImportError) and getattr(seen, "name", None):
            name = seen.name
        seen = seen.__cause__ or seen.__context__
    return name


def robot_runner() -> Any:
    """``dsmotion.robot.experiment.run_experiment``, or InvalidInputError naming what is missing."""
    try:
        from dsmotion.robot.experiment import run_experiment
    except ImportError as exc:
        missing = _missing_module(exc)
        if missing is not None and missing.startswith("dsmotion"):
            hint = (
                "the robot simulation (dsmotion.robot.experiment) is not part of this installation"
            )
        else:
            what = f" ({missing})" if missing else ""
            hint = (
                f"a dependency of the robot simulation is missing{what}; install it with "
                f"{SIM_EXTRA_HINT}"
            )
        raise InvalidInputError(f"simulation not available: {hint} [{exc}]") from None
    return run_experiment


def _as_mapping(result: Any) -> Any:
    for attr in ("summary", "to_dict", "as_dict"):
        fn = getattr(result, attr, None)
        if isinstance(fn, Mapping):
            return fn
        if callable(fn):
            try:
                return fn()
            except TypeError:
                continue
    return result


def _fmt(v: Any) -> str | None:
    """A scalar (or a short list of numbers) as text; None for anything bulky."""
    if isinstance(v, bool) or v is None or isinstance(v, str):
        return str(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return f"{v:.6g}"
    if (
        isinstance(v, (list, tuple))
        and 0 < len(v) <= 8
        and all(isinstance(a, (int, float)) and not isinstance(a, bool) for a in v)
    ):
        return "[" + ", ".join(f"{a:.4g}" for a in v) + "]"
    return None


def summary_items(result: Any, limit: int = 40) -> list[tuple[str, str]]:
    """Printable (key, value) pairs of whatever run_experiment returned: scalars, and the scalars of
    nested mappings under dotted keys; long lists and bulky entries are left out."""
    if result is None:
        return []
    result = _as_mapping(result)
    if not isinstance(result, Mapping):
        return [("result", str(result))]
    items: list[tuple[str, str]] = []
    nested: list[tuple[str, Mapping[str, Any]]] = []
    for k, v in result.items():  # the top level's scalars first, then those of nested mappings
        if str(k) in _SKIP_SUMMARY_KEYS:
            continue
        if isinstance(v, Mapping):
            nested.append((str(k), v))
            continue
        text = _fmt(v)
        if text is not None:
            items.append((str(k), text))
    for k, sub in nested:
        for k2, v2 in sub.items():
            skip = str(k2) in _SKIP_SUMMARY_KEYS or isinstance(v2, Mapping)
            text = None if skip else _fmt(v2)
            if text is not None:
                items.append((f"{k}.{k2}", text))
    return items[:limit]


def call_run_experiment(run_experiment: Any, **kwargs: Any) -> Any:
    """Call with the keyword arguments its signature accepts (the optional ones may not exist)."""
    required = ("method", "pattern", "duration", "realtime", "out_dir")
    try:
        params = inspect.signature(run_experiment).parameters
    except (TypeError, ValueError):
        params = None
    if params is not None and not any(
        p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()
    ):
        kwargs = {k: v for k, v in kwargs.items() if k in params or k in required}
    return run_experiment(**kwargs)


def _check_duration(duration: float) -> None:
    if not (duration > 0 and math.isfinite(duration)):
        raise InvalidInputError(f"bad --duration {duration}: must be a positive number of seconds")


# --------------------------------------------------------------------------
# sim
# --------------------------------------------------------------------------
def cmd_sim(args: argparse.Namespace) -> int:
    """``dsmotion sim``: learn a pattern on the simulated Panda and reproduce it."""
    _check_duration(args.duration)
    run_experiment = robot_runner()
    out = out_dir(args.out)
    extra = {}
    if getattr(args, "robot_model", None) is not None:
        extra["robot_model"] = args.robot_model
    t0 = time.perf_counter()
    with _progress.task(f"simulated Panda: {args.method}, pattern {args.pattern}"):
        result = call_run_experiment(
            run_experiment,
            method=args.method,
            pattern=args.pattern,
            duration=args.duration,
            realtime=args.realtime,
            out_dir=str(out),
            **extra,
        )
    secs = time.perf_counter() - t0
    con = console()
    title = f"simulated Panda: {args.method}, pattern {args.pattern}, {args.duration:g} s"
    print_items(con, title, summary_items(result))
    print(f"finished in {secs:.1f} s wall clock; output in {out}")
    if getattr(args, "viewer", False):
        from dsmotion.cli.viewer import show_runs

        print(show_runs(out))
    return 0


def add_sim_parser(sub: Any) -> argparse.ArgumentParser:
    """The ``sim`` subcommand."""
    s = sub.add_parser(
        "sim",
        help="reproduce a learnt motion on a simulated Panda (MuJoCo)",
        description="Learn a demonstration pattern and run it on a simulated Franka Emika Panda "
        "at 1 kHz (dsmotion.robot.experiment.run_experiment; needs the sim extra: "
        f"{SIM_EXTRA_HINT}). Writes the model, the demonstrations (Cartesian and joint space), "
        "the recordings, figures and summary.json to --out.",
    )
    s.add_argument("--method", required=True, help="learning method (seds, diffeo, lmds, ...)")
    s.add_argument(
        "--pattern",
        type=int,
        choices=(1, 2, 3),
        required=True,
        help="demonstration pattern of the thesis",
    )
    s.add_argument("--duration", type=finite_float, required=True, help="simulated seconds")
    s.add_argument("--realtime", action="store_true", help="pace the loop at wall-clock time")
    s.add_argument(
        "--robot-model",
        choices=("fer", "fr3"),
        default="fer",
        help="the simulated arm: fer (Panda, example-robot-data) or fr3 (franky-sim's URDF, "
        "needs the franka extra), each with its own limits",
    )
    s.add_argument(
        "--viewer",
        action="store_true",
        help="afterwards, replay the runs in MuJoCo's interactive viewer (skipped without a "
        "display)",
    )
    s.add_argument("--out", required=True, metavar="DIR")
    s.set_defaults(func=cmd_sim)
    return s


# --------------------------------------------------------------------------
# run
# --------------------------------------------------------------------------
def cmd_run(args: argparse.Namespace) -> int:
    """``dsmotion run MODEL.json --robot franky``: the model on a Franka (or franky-sim)."""
    from dsmotion._files import atomic_write_text
    from dsmotion.robot.franky_backend import FrankyConfig, connect, import_franky, run_franky
    from dsmotion.robot.franky_sim import FrankySim

    _check_duration(args.duration)
    if not args.start_sim and not args.ip:
        raise InvalidInputError("--ip is required (the robot's address), or pass --start-sim")
    import_franky()
    model, _meta = load_model(args.model)
    if int(model.dim) != 3:
        raise InvalidInputError(
            f"bad MODEL {args.model!r}: dimension {model.dim}; a robot needs a 3-D model in the "
            "base frame [m]"
        )
    out = out_dir(args.out)
    config = FrankyConfig(
        duration=args.duration, robot_model=args.robot_model, record=str(out / "run.dsrec")
    )
    with FrankySim(hostname=args.ip) if args.start_sim else contextlib.nullcontext() as sim:
        ip = sim.hostname if sim is not None else args.ip
        robot = connect(ip, realtime=args.realtime_kernel)
        with _progress.task(f"franky at {ip}: {args.model}"):
            result = run_franky(model, robot, config)
    summary = result.summary()
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=1, default=str))
    title = f"franky at {ip}: {args.model}, {args.duration:g} s"
    print_items(console(), title, summary_items(summary))
    print(f"recording {out / 'run.dsrec'}; summary {out / 'summary.json'}")
    return 1 if result.safety_stop else 0


def add_run_parser(sub: Any) -> argparse.ArgumentParser:
    """The ``run`` subcommand."""
    rn = sub.add_parser(
        "run",
        help="run a model on a Franka robot (or franky-sim) through franky",
        description="Drive a 3-D model (robot base frame, metres) on a Franka Panda/FR3 through "
        "franky's Cartesian velocity interface; needs pip install 'dsmotion[franka]'. Exit code 1 "
        "on a safety stop.",
    )
    rn.add_argument("model", metavar="MODEL.json")
    rn.add_argument("--robot", choices=("franky",), default="franky", help="robot backend")
    rn.add_argument(
        "--ip",
        default=None,
        help="the robot's (FCI) address; with --start-sim the simulator's (default: a free "
        "127.0.0.z)",
    )
    rn.add_argument(
        "--start-sim",
        action="store_true",
        help="start franky-sim (MuJoCo, headless) and stop it at the end",
    )
    rn.add_argument(
        "--duration", type=finite_float, default=10.0, help="longest run [s] (default 10)"
    )
    rn.add_argument(
        "--robot-model",
        choices=("auto", "fer", "fr3"),
        default="auto",
        help="whose limits apply (auto: detected from the robot's URDF, else the smaller of "
        "FER and FR3)",
    )
    rn.add_argument(
        "--realtime-kernel",
        action="store_true",
        help="require libfranka's realtime kernel (a real robot)",
    )
    rn.add_argument("--out", default="dsmotion-run", metavar="DIR")
    rn.set_defaults(func=cmd_run)
    return rn
