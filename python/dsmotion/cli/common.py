"""Helpers every command shares: argument parsing, loading data and models, output paths."""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dsmotion.errors import InvalidInputError

__all__ = [
    "add_data_args",
    "check_dim",
    "console",
    "defer_arguments",
    "fill_deferred",
    "finite_float",
    "floats",
    "indices",
    "load_data",
    "load_model",
    "names",
    "now_iso",
    "out_dir",
    "out_path",
    "parse_options",
    "positive_int",
    "remove_created_dirs",
    "reset_created_dirs",
]

_OPTION_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def console(stderr: bool = False) -> Any:
    """A rich console on stdout (or stderr) that keeps tables whole outside a terminal."""
    from rich.console import Console

    stream = sys.stderr if stderr else sys.stdout
    # Outside a terminal rich would assume 80 columns and squeeze the tables; keep them whole.
    width = None if stream.isatty() else 200
    return Console(file=stream, width=width, highlight=False, soft_wrap=False)


def now_iso() -> str:
    """The local time with its UTC offset, to the second (ISO 8601)."""
    return _dt.datetime.now(_dt.timezone.utc).astimezone().isoformat(timespec="seconds")


# --------------------------------------------------------------------------
# argument values
# --------------------------------------------------------------------------
def parse_options(items: Sequence[str] | None, what: str = "--option") -> dict[str, Any]:
    """Parse ``key=value`` strings; values are JSON (numbers, true/false/null, lists, quoted strings),
    Python's True/False/None, or else plain strings.

    Raises
    ------
    InvalidInputError
        An item without ``=``, an empty or non-identifier key, or a key given twice.
    """
    out: dict[str, Any] = {}
    for item in items or ():
        if "=" not in item:
            raise InvalidInputError(
                f"bad {what} {item!r}: expected key=value, e.g. {what} n_components=5"
            )
        key, _, raw = item.partition("=")
        key = key.strip()
        if not _OPTION_KEY.match(key):
            raise InvalidInputError(f"bad {what} {item!r}: {key!r} is not a valid option name")
        if key in out:
            raise InvalidInputError(f"bad {what}: {key!r} is given twice")
        out[key] = _parse_value(raw.strip())
    return out


def _parse_value(raw: str) -> Any:
    py = {"True": True, "False": False, "None": None}
    if raw in py:
        return py[raw]
    try:
        v = json.loads(raw)
    except ValueError:
        return raw
    if isinstance(v, float) and not math.isfinite(v):
        return raw
    return v


def floats(text: str, what: str, n: int | None = None) -> list[float]:
    """Comma-separated finite numbers (``n`` of them if given)."""
    try:
        vals = [float(s) for s in text.replace(" ", "").split(",") if s != ""]
    except ValueError:
        raise InvalidInputError(
            f"bad {what} {text!r}: expected comma-separated numbers, e.g. {what} -10,5"
        ) from None
    if not vals or not all(math.isfinite(v) for v in vals):
        raise InvalidInputError(f"bad {what} {text!r}: expected finite comma-separated numbers")
    if n is not None and len(vals) != n:
        raise InvalidInputError(f"bad {what} {text!r}: expected {n} numbers, got {len(vals)}")
    return vals


def names(text: str | None, what: str) -> list[str] | None:
    """Comma-separated names, or None when ``text`` is None."""
    if text is None:
        return None
    out = [s.strip() for s in text.split(",") if s.strip()]
    if not out:
        raise InvalidInputError(f"bad {what} {text!r}: expected comma-separated names")
    return out


def indices(text: str | None) -> list[int] | None:
    """The demonstration indices of ``--demos``, or None."""
    if text is None:
        return None
    try:
        idx = [int(s) for s in text.split(",") if s.strip() != ""]
    except ValueError:
        raise InvalidInputError(
            f"bad --demos {text!r}: expected comma-separated demonstration indices, e.g. 0,1,2,3"
        ) from None
    if not idx:
        raise InvalidInputError(f"bad --demos {text!r}: no index given")
    return idx


def positive_int(text: str) -> int:
    """argparse type: an int >= 1."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v


def finite_float(text: str) -> float:
    """argparse type: a finite float."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return v


def defer_arguments(parser: argparse.ArgumentParser, fill: Any) -> None:
    """Have ``fill(parser)`` add arguments only when the parser is used (parsing or help).

    For options defined by a module that is slow to import (the benchmark's sweep), so that
    ``dsmotion --version`` or ``dsmotion fit`` do not pay for it. The parsers of
    :func:`dsmotion.cli.build_parser` call it before they parse or format help."""
    pending = list(getattr(parser, "deferred_arguments", []))
    parser.deferred_arguments = [*pending, fill]  # type: ignore[attr-defined]


def fill_deferred(parser: argparse.ArgumentParser) -> None:
    """Run the fills :func:`defer_arguments` registered on ``parser`` (once)."""
    pending = getattr(parser, "deferred_arguments", None)
    if pending:
        parser.deferred_arguments = []  # type: ignore[attr-defined]
        for fill in pending:
            fill(parser)


def add_data_args(sp: argparse.ArgumentParser) -> None:
    """``--dt`` and ``--demos``, the options of a command that reads DATA."""
    sp.add_argument(
        "--dt",
        type=finite_float,
        default=None,
        help="time step of a data file without a t column",
    )
    sp.add_argument(
        "--demos",
        default=None,
        metavar="I,J,...",
        help="use only these demonstrations (0-based indices)",
    )


# --------------------------------------------------------------------------
# data and models
# --------------------------------------------------------------------------
def _lasa_name(name: str) -> str | None:
    from dsmotion.data import lasa_shapes

    return {n.lower(): n for n in lasa_shapes()}.get(name.lower())


#: Every ``downsample``-th sample of a joint recording is kept (1 kHz -> 100 Hz), as ``dsmotion
#: sim`` does before learning.
JOINT_DOWNSAMPLE = 10


def _is_joint_npz(p: Path) -> bool:
    """Whether an .npz holds joint recordings (``<label>__q`` or ``q`` arrays, as ``dsmotion sim``
    writes to ``demonstrations_joint.npz``)."""
    import zipfile

    try:
        with zipfile.ZipFile(p) as z:
            members = z.namelist()
    except (OSError, zipfile.BadZipFile):
        return False
    return any(m.endswith("__q.npy") for m in members) or {"t.npy", "q.npy"} <= set(members)


def _load_joint_npz(p: Path) -> Any:
    """Cartesian demonstrations (metres) of joint recordings, by the Panda's forward kinematics."""
    try:
        from dsmotion.robot.demos import joint_recordings_to_demonstrations, load_joint_recordings
    except ImportError as exc:
        raise InvalidInputError(
            f"DATA {str(p)!r} holds joint recordings; converting them to Cartesian positions needs "
            f"the robot model: pip install 'dsmotion[sim]' [{exc}]"
        ) from None
    recs = load_joint_recordings(p)
    return joint_recordings_to_demonstrations(recs, downsample=JOINT_DOWNSAMPLE)


def _load_file(p: Path, spec: str, dt: float | None) -> tuple[Any, str]:
    from dsmotion.data import load_csv, load_npz

    suffix = p.suffix.lower()
    if suffix in (".csv", ".tsv"):  # a .tsv is the CSV layout with tabs (load_csv reads both)
        d = load_csv(p, dt=dt)
    elif suffix == ".npz" and _is_joint_npz(p):
        return _load_joint_npz(p), f"npz-joint:{p.resolve()}"
    elif suffix == ".npz":
        d = load_npz(p, dt=dt)
    else:
        raise InvalidInputError(
            f"DATA {spec!r}: unknown file type {suffix or '(none)'!r}; expected .csv, .tsv or .npz"
        )
    return d, f"{suffix[1:]}:{p.resolve()}"


def _load_file_naming_dt(p: Path, spec: str, dt: float | None) -> tuple[Any, str]:
    """:func:`_load_file`; a file without times and no ``dt`` gets an error naming ``--dt``."""
    from dsmotion.errors import DemonstrationError

    try:
        return _load_file(p, spec, dt)
    except DemonstrationError as exc:
        if dt is None and "dt must be given" in str(exc):
            raise DemonstrationError(
                f"{exc}: give the sample period with --dt SECONDS (e.g. --dt 0.01 for 100 Hz)"
            ) from None
        raise


def load_data(
    spec: str, dt: float | None = None, demos: Sequence[int] | None = None
) -> tuple[Any, str]:
    """Load demonstrations named on the command line.

    Parameters
    ----------
    spec : str
        ``lasa:<Shape>``, a LASA shape name, ``synthetic:<case>`` (:mod:`dsmotion.data.synthetic`),
        or the path of a ``.csv`` / ``.npz`` file.
    dt : float, optional
        Time step for files without times.
    demos : sequence of int, optional
        Keep these demonstrations only.

    Returns
    -------
    (Demonstrations, str)
        The data and a canonical description of its source (``lasa:Angle``, ``csv:/abs/path``).

    Raises
    ------
    InvalidInputError, DemonstrationError
    """
    from dsmotion.data import lasa_shapes, load_lasa

    if not isinstance(spec, str) or spec.strip() == "":
        raise InvalidInputError("DATA must be a LASA shape name or a .csv/.npz file")
    p = Path(spec)
    if spec.lower().startswith("lasa:"):
        name = spec[5:]
        d = load_lasa(name)
        source = f"lasa:{_lasa_name(name) or name}"
    elif spec.startswith("synthetic:"):  # a case of dsmotion.data.synthetic
        from dsmotion.data.synthetic import make_case, parse_dataset_name

        d = make_case(spec)
        source = f"synthetic:{parse_dataset_name(spec)}"
    elif p.is_file():
        d, source = _load_file_naming_dt(p, spec, dt)
    elif _lasa_name(spec) is not None:
        d = load_lasa(spec)
        source = f"lasa:{_lasa_name(spec)}"
    elif p.suffix.lower() in (".csv", ".tsv", ".npz") or os.sep in spec:
        raise InvalidInputError(f"DATA {spec!r}: file not found")
    else:
        raise InvalidInputError(
            f"DATA {spec!r}: no such file, and not a LASA shape (valid: {', '.join(lasa_shapes())})"
        )
    if demos is not None:
        d = d[list(demos)]
        source += "[" + ",".join(str(i) for i in demos) + "]"
    return d, source


def load_model(path: str) -> tuple[Any, dict[str, Any]]:
    """(model, metadata dict) of a model file."""
    from dsmotion.core import load_model_with_metadata

    if not isinstance(path, str) or not path:
        raise InvalidInputError("MODEL must be the path of a model file")
    model, meta = load_model_with_metadata(path)
    return model, dict(meta or {})


def check_dim(model: Any, demos: Any) -> None:
    """InvalidInputError unless the model and the data have the same dimension."""
    if int(model.dim) != int(demos.dim):
        raise InvalidInputError(
            f"the model has dimension {model.dim} but the data has dimension {demos.dim}"
        )


# --------------------------------------------------------------------------
# output paths
# --------------------------------------------------------------------------
#: Output folders this command created (:func:`out_dir`); removed again, if still empty, when it
#: fails.
_CREATED_DIRS: list[Path] = []


def out_path(path: str, suffixes: tuple[str, ...], what: str = "--out") -> Path:
    """Check an output file's name and folder; creates nothing.

    The folder must exist already (as for ``cp`` or ``numpy.save``): a typo such as
    ``/nonexistent/m.json`` is an error, not a new folder tree. The file itself is written atomically
    later, so a command that fails leaves nothing behind."""
    p = Path(path)
    if p.suffix.lower() not in suffixes:
        raise InvalidInputError(
            f"bad {what} {path!r}: the file name must end in {' or '.join(suffixes)}"
        )
    if p.is_dir():
        raise InvalidInputError(f"bad {what} {path!r}: is a folder")
    folder = p.parent
    if not folder.is_dir():
        what_is = "is not a folder" if folder.exists() else "does not exist (create it first)"
        raise InvalidInputError(f"bad {what} {path!r}: folder {str(folder)!r} {what_is}")
    if not os.access(folder, os.W_OK):
        raise InvalidInputError(f"bad {what} {path!r}: folder {str(folder)!r} is not writable")
    return p


def out_dir(path: str, what: str = "--out") -> Path:
    """The output folder, created if missing; its parent must exist. A folder created here is removed
    again (if still empty) when the command fails (see :func:`dsmotion.cli.main`)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InvalidInputError(f"bad {what} {path!r}: exists and is not a folder")
    if not p.exists():
        parent = p.parent
        if not parent.is_dir():
            raise InvalidInputError(
                f"bad {what} {path!r}: its parent folder {str(parent)!r} does not exist "
                "(create it first)"
            )
        try:
            p.mkdir()
        except FileExistsError:
            pass
        except OSError as exc:
            raise InvalidInputError(
                f"bad {what} {path!r}: cannot create it ({exc.strerror})"
            ) from None
        else:
            _CREATED_DIRS.append(p)
    if not os.access(p, os.W_OK):
        raise InvalidInputError(f"bad {what} {path!r}: not writable")
    return p


def reset_created_dirs() -> None:
    """Forget the folders of an earlier command (in-process callers run several)."""
    _CREATED_DIRS.clear()


def remove_created_dirs() -> None:
    """Remove the output folders this command created, where they are still empty."""
    while _CREATED_DIRS:
        d = _CREATED_DIRS.pop()
        try:
            d.rmdir()
        except OSError:
            pass  # not empty (partial results a rerun resumes from) or already gone
