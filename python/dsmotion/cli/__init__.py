"""The ``dsmotion`` command line.

Subcommands (``dsmotion <command> --help`` for each)::

    dsmotion demo      [--out DIR] [--shapes A,B] [--quick]         the main job: learn, measure, plot, report
    dsmotion fit       DATA --method NAME [--option k=v ...] --out MODEL.json
    dsmotion eval      MODEL.json DATA [--json] [--metrics a,b]
    dsmotion rollout   MODEL.json --start x,y[,z] [--dt] [--t-max] [--out traj.csv]
    dsmotion plot      MODEL.json [DATA] --out fig.png|.pdf|.svg [--kind field|speed|lyapunov|3d|speed-time]
    dsmotion bench lasa --out DIR [--methods ...] [--shapes ...] [--protocols all,split] [--workers N]
    dsmotion bench realistic --out DIR [--methods ...] [--cases ...] [--workers N]
    dsmotion sweep     --out DIR --grid METHOD.KEY=V1,V2 [--seeds 0,1] [--backend local|dask|ray]
    dsmotion sim       --method NAME --pattern 1|2|3 --duration S [--realtime] [--viewer] --out DIR
    dsmotion run       MODEL.json --robot franky (--ip ADDRESS | --start-sim) [--duration S]
    dsmotion methods                                                 the learning methods and their status

DATA is a LASA shape (``lasa:Angle`` or ``Angle``), a synthetic recording (``synthetic:reach_1khz_m_5``,
:mod:`dsmotion.data.synthetic`) or a CSV / NPZ file (layouts in
:mod:`dsmotion.data.io`). Exit codes: 0 success; 2 bad input (a :mod:`dsmotion.errors` error, printed as
one line on stderr, or an argument error); 1 any other failure (``--traceback`` prints it in full);
130 interrupted. Long steps show their progress on stderr (on a terminal). See ``docs/cli.md``.

The commands live in modules by concern: :mod:`.learning` (fit, eval, rollout, methods),
:mod:`.plot`, :mod:`.bench`, :mod:`.robot` (sim, run), :mod:`.demo` (with :mod:`.demo_report`);
each has an ``add_<command>_parser(sub)`` that builds its subparser, so a new option is one line in
the module of its command.
"""

from __future__ import annotations

import argparse
import re
import sys
import traceback
from collections.abc import Sequence
from typing import Any

from dsmotion.cli.bench import add_bench_parser, add_sweep_parser
from dsmotion.cli.common import (
    fill_deferred,
    load_data,
    parse_options,
    remove_created_dirs,
    reset_created_dirs,
)
from dsmotion.cli.demo import DEMO_SHAPES, add_demo_parser
from dsmotion.cli.learning import (
    add_eval_parser,
    add_fit_parser,
    add_methods_parser,
    add_rollout_parser,
)
from dsmotion.cli.plot import add_plot_parser
from dsmotion.cli.progress import command_display
from dsmotion.cli.robot import add_run_parser, add_sim_parser
from dsmotion.errors import DsmotionError

__all__ = ["DEMO_SHAPES", "build_parser", "load_data", "main", "parse_options"]

_NUMERIC_ARG = re.compile(r"^-[\d.]")
_VALUE_FLAGS = ("--start", "--bounds", "--slice-at")


class _Parser(argparse.ArgumentParser):
    """argparse with the program's name in one-line errors and exit code 2, and arguments that a
    command may add only when it is used (:func:`.common.defer_arguments`)."""

    def error(self, message: str) -> Any:
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")

    def parse_known_args(self, args: Any = None, namespace: Any = None) -> Any:
        fill_deferred(self)
        return super().parse_known_args(args, namespace)

    def format_usage(self) -> str:
        fill_deferred(self)
        return super().format_usage()

    def format_help(self) -> str:
        fill_deferred(self)
        return super().format_help()


def _version() -> str:
    from dsmotion import __version__

    return f"dsmotion {__version__}"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``dsmotion`` (one subparser per command)."""
    p = _Parser(
        prog="dsmotion",
        description="Learn provably stable dynamical systems from demonstrations (SEDS, "
        "diffeomorphic, LMDS); evaluate, plot, benchmark on LASA, and drive a simulated Panda.",
        epilog="Exit codes: 0 ok, 2 bad input, 1 other failure. `dsmotion demo` runs the main job.",
    )
    p.add_argument("--version", action="version", version=_version())
    p.add_argument("--traceback", action="store_true", help="print the full traceback on failure")
    p.add_argument(
        "--no-progress",
        dest="no_progress_display",
        action="store_true",
        help="show no progress display (it is shown on stderr when that is a terminal)",
    )
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    add_demo_parser(sub)
    add_fit_parser(sub)
    add_eval_parser(sub)
    add_rollout_parser(sub)
    add_plot_parser(sub)
    add_bench_parser(sub, _Parser)
    add_sweep_parser(sub)
    add_sim_parser(sub)
    add_run_parser(sub)
    add_methods_parser(sub)
    return p


def _join_negative_values(argv: list[str]) -> list[str]:
    """``--start -10,5`` -> ``--start=-10,5`` (argparse would read ``-10,5`` as an option)."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a in _VALUE_FLAGS and i + 1 < len(argv) and _NUMERIC_ARG.match(argv[i + 1]):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (0 ok, 2 bad input, 1 other failure, 130
    interrupted)."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        args = parser.parse_args(_join_negative_values(args_list))
    except SystemExit as exc:  # --help, --version (0) or an argument error (2)
        return int(exc.code) if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    if getattr(args, "command", None) is None:
        parser.print_help(sys.stderr)
        return 2
    if args.command == "bench" and getattr(args, "bench", None) is None:
        print(
            "dsmotion bench: error: name a benchmark: dsmotion bench lasa --out DIR",
            file=sys.stderr,
        )
        return 2
    name = f"dsmotion {args.command}" + (f" {args.bench}" if args.command == "bench" else "")
    reset_created_dirs()
    code = 1
    try:
        quiet = args.no_progress_display or getattr(args, "no_progress", False)
        with command_display(enabled=not quiet):
            code = _run_command(args, name)
        return code
    finally:
        if code != 0:
            remove_created_dirs()
        reset_created_dirs()


def _run_command(args: argparse.Namespace, name: str) -> int:
    """Run the parsed command; a failure becomes an exit code and one line on stderr."""
    try:
        return int(args.func(args) or 0)
    except DsmotionError as exc:
        if args.traceback:
            traceback.print_exc()
        print(f"{name}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 1
    except Exception as exc:
        if args.traceback:
            traceback.print_exc()
        print(
            f"{name}: failed: {type(exc).__name__}: {' '.join(str(exc).split())} (run with "
            "--traceback for details)",
            file=sys.stderr,
        )
        return 1
