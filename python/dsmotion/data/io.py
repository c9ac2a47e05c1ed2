"""Reading and writing one's own demonstrations as CSV or NPZ.

CSV layout
----------
A UTF-8 text file with one header row, then one row per sample::

    # goal: 0.0,0.0          <- optional comment lines before the header
    demo,t,x1,x2,v1,v2
    0,0.00,10.0,5.0,-10.0,-5.0
    0,0.01,9.9,4.95,-9.9,-4.95
    ...
    1,0.00,12.0,-3.0,-12.0,3.0
    ...

* ``demo`` (required, first or anywhere): the demonstration's label; rows
  with the same label form one demonstration, in order of first appearance,
  their samples in row order.
* ``t`` (optional): sample time.  Without it every demonstration gets
  ``t = dt * arange(T)`` and ``dt`` must be passed to :func:`load_csv`.
* ``x1 .. xd`` (required): positions, d >= 1, numbered from 1 without gaps
  (an index has at most 9 digits; ``x1`` and ``x01`` together are an error).
* ``v1 .. vd`` (optional, all or none): velocities.  Without them velocities
  are estimated (``velocity_method``, see :mod:`dsmotion.data.preprocess`).
* Fields are separated by commas; a header with no comma but tabs or semicolons (a
  spreadsheet's export) sets that separator instead.  Decimals are written with a point.
* ``t`` may hold ISO 8601 dates and times (``2026-12-17T08:00:00.010``, read as seconds
  since 1970, UTC when they carry an offset).
* A UTF-8 byte-order mark at the start is ignored (spreadsheets write one);
  a quoted field may hold a newline, and messages name a record by the
  physical line it starts on.
* Lines that start with ``#`` before the header are comments;
  ``# goal: g1,...,gd`` sets the goal (else the mean of the final points, or
  the ``goal`` argument, which wins).  No other columns are allowed.

NPZ layout
----------
A NumPy ``.npz`` archive (read with ``allow_pickle=False``) holding, for
demonstrations i = 0 .. N-1 without gaps:

* ``positions_i``  (T_i, d) float, required;
* ``times_i``      (T_i,)   float, optional (for all or none);
* ``velocities_i`` (T_i, d) float, optional (for all or none);

and optionally ``goal`` (d,), ``labels`` (N,) str, ``dt`` scalar (used when
there are no ``times_i``).  No other keys are allowed, and two keys may not
name one index (``positions_0`` with ``positions_00``).

The archive is read with :mod:`zipfile` and NumPy's ``.npy`` header parser,
never through pickle: every member's header (dtype, shape) is checked against
the member's size before its array is read, and reading a member to its end
checks its CRC.

Limits
------
:data:`MAX_CSV_BYTES` (256 MiB) per CSV file; :data:`MAX_NPZ_BYTES` (1 GiB)
per NPZ file and for the total of its arrays uncompressed; :data:`MAX_DEMOS`
(10 000) demonstrations per file (NPZ indices 0 .. 9999).  A file over a
limit is a :class:`~dsmotion.errors.DemonstrationError` naming the limit; the
limits are module attributes a caller may raise.

Errors
------
Every problem with a file's content raises
:class:`~dsmotion.errors.DemonstrationError` naming the file (and the
demonstration, line or key): a missing or empty file, missing columns/keys,
non-numeric values, NaN or Inf, a demonstration with fewer than 2 samples,
arrays of mismatched lengths.  Bad call arguments raise
:class:`~dsmotion.errors.InvalidInputError`.

Saving is atomic: the data is written to a temporary file in the target's
folder, flushed to disk, then moved over the target with :func:`os.replace`,
so a reader never sees a half-written file.
"""

from __future__ import annotations

import csv
import io as _io
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from dsmotion._files import atomic_write
from dsmotion.data._csv import parse_csv, read_csv_text
from dsmotion.data._npz import parse_npz, read_members
from dsmotion.data.demonstrations import Demonstrations, Trajectory
from dsmotion.data.velocity import check_velocity_method, estimate_velocity_array
from dsmotion.errors import DemonstrationError, InvalidInputError

__all__ = [
    "MAX_CSV_BYTES",
    "MAX_DEMOS",
    "MAX_NPZ_BYTES",
    "load_csv",
    "load_npz",
    "save_csv",
    "save_npz",
]

PathLike = str | os.PathLike[str]

#: Largest CSV file :func:`load_csv` reads (bytes on disk).
MAX_CSV_BYTES = 256 * 2**20
#: Largest NPZ file :func:`load_npz` reads, and largest total of its arrays uncompressed (bytes).
MAX_NPZ_BYTES = 2**30
#: Most demonstrations in one CSV or NPZ file (NPZ indices 0 .. MAX_DEMOS-1).
MAX_DEMOS = 10_000


def _check_path(path: Any, what: str = "path") -> Path:
    if not isinstance(path, (str, os.PathLike)):
        raise InvalidInputError(f"{what} must be a str or os.PathLike, got {type(path).__name__}")
    return Path(path)


def _atomic_write(path: Path, write: Callable[[IO[bytes]], None]) -> None:
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise InvalidInputError(
            f"cannot write {str(path)!r}: folder {str(folder)!r} does not exist"
        )
    atomic_write(path, write)


def _build(
    path: Path,
    labels: Sequence[str],
    times: Sequence[np.ndarray],
    positions: Sequence[np.ndarray],
    velocities: Sequence[np.ndarray | None],
    goal: Any,
    velocity_method: str,
    goal_tolerance: float | None,
) -> Demonstrations:
    trajs = []
    for lab, t, x, v in zip(labels, times, positions, velocities):
        try:
            if v is None:
                probe = Trajectory(t, x, np.zeros_like(x), lab)
                v = _estimate(probe, velocity_method)
            trajs.append(Trajectory(t, x, v, lab))
        except DemonstrationError as exc:
            raise DemonstrationError(f"{path}: {exc}") from None
    try:
        return Demonstrations(trajs, goal=goal, goal_tolerance=goal_tolerance)
    except DemonstrationError as exc:
        raise DemonstrationError(f"{path}: {exc}") from None


def _estimate(tr: Trajectory, method: str) -> np.ndarray:
    """Estimated velocities; non-finite ones (a time step so small that dx/dt overflows) are a
    DemonstrationError naming the demonstration, not a NumPy/SciPy ValueError."""
    try:
        with np.errstate(all="ignore"):
            v = estimate_velocity_array(tr.times, tr.positions, method)
    except DemonstrationError:
        raise
    except (ValueError, FloatingPointError, ArithmeticError) as exc:
        raise DemonstrationError(
            f"demonstration {tr.label!r}: cannot estimate velocities ({exc})"
        ) from None
    if not np.all(np.isfinite(v)):
        step = float(np.min(np.diff(tr.times)))
        raise DemonstrationError(
            f"demonstration {tr.label!r}: the estimated velocities overflow "
            f"(smallest time step {step:.3g}); give times or velocities on a usable scale"
        )
    return v


def _fmt(v: float) -> str:
    return repr(float(v))


def load_csv(
    path: PathLike,
    dt: float | None = None,
    goal: Any = None,
    velocity_method: str = "savgol",
    goal_tolerance: float | None = None,
) -> Demonstrations:
    """Read demonstrations from a CSV file (layout in the module docstring).

    A UTF-8 byte-order mark at the start is ignored.  Line numbers in messages
    are the file's physical lines; a record whose quoted field holds a newline
    is named by the line it starts on.

    Parameters
    ----------
    path : path-like
    dt : float, optional
        Time step; required when the file has no ``t`` column, ignored
        otherwise.
    goal : array_like, shape (d,), optional
        Overrides a ``# goal:`` comment and the default (mean of final points).
    velocity_method : {"savgol", "gradient"}
        Velocity estimator when the file has no ``v`` columns.
    goal_tolerance : float, optional
        See :class:`~dsmotion.data.Demonstrations`.

    Returns
    -------
    Demonstrations

    Raises
    ------
    DemonstrationError
        Missing/empty file, a file over :data:`MAX_CSV_BYTES`, text that is
        not UTF-8, missing or unknown columns, a row with the wrong number of
        fields, malformed CSV quoting, a non-numeric or NaN value (the message
        names the line and column), a demonstration with < 2 samples, no ``t``
        column and no ``dt``.
    """
    p = _check_path(path)
    check_velocity_method(velocity_method)
    data = parse_csv(p, read_csv_text(p, MAX_CSV_BYTES), dt, MAX_DEMOS)
    use_goal = goal if goal is not None else data.goal
    return _build(
        p,
        data.labels,
        data.times,
        data.positions,
        data.velocities,
        use_goal,
        velocity_method,
        goal_tolerance,
    )


def save_csv(
    demos: Demonstrations,
    path: PathLike,
    include_time: bool = True,
    include_velocity: bool = True,
    include_goal: bool = True,
) -> None:
    """Write demonstrations as CSV (layout in the module docstring), atomically.

    Values are written with ``repr`` (17 significant digits), so
    :func:`load_csv` reads back the same floats.

    Parameters
    ----------
    demos : Demonstrations
        Labels must be distinct (they are the ``demo`` column).
    path : path-like
    include_time : bool
        Write the ``t`` column.  Without it a reader needs ``dt`` (only exact
        for uniformly sampled data).
    include_velocity : bool
        Write ``v1..vd``.
    include_goal : bool
        Write a ``# goal:`` comment line.

    Raises
    ------
    DemonstrationError
        Two demonstrations share a label.
    InvalidInputError
        ``demos`` is not a Demonstrations or the folder does not exist.
    """
    if not isinstance(demos, Demonstrations):
        raise InvalidInputError(f"expected a Demonstrations, got {type(demos).__name__}")
    p = _check_path(path)
    labels = demos.labels
    if len(set(labels)) != len(labels):
        dup = sorted({lab for lab in labels if labels.count(lab) > 1})
        raise DemonstrationError(f"cannot save {p}: labels must be distinct, repeated: {dup}")
    d = demos.dim
    header = ["demo"] + (["t"] if include_time else []) + [f"x{k}" for k in range(1, d + 1)]
    if include_velocity:
        header += [f"v{k}" for k in range(1, d + 1)]
    buf = _io.StringIO()
    if include_goal:
        buf.write("# goal: " + ",".join(_fmt(g) for g in demos.goal) + "\n")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for tr in demos:
        for i in range(tr.n_points):
            row = [tr.label]
            if include_time:
                row.append(_fmt(tr.times[i]))
            row += [_fmt(v) for v in tr.positions[i]]
            if include_velocity:
                row += [_fmt(v) for v in tr.velocities[i]]
            w.writerow(row)
    data = buf.getvalue().encode("utf-8")

    def write(fh: IO[bytes]) -> None:
        fh.write(data)

    _atomic_write(p, write)


def load_npz(
    path: PathLike,
    goal: Any = None,
    velocity_method: str = "savgol",
    goal_tolerance: float | None = None,
    dt: float | None = None,
) -> Demonstrations:
    """Read demonstrations from an NPZ archive (layout in the module docstring).

    The archive is read member by member with :mod:`zipfile` and NumPy's ``.npy`` header parser,
    never with pickle: each header is checked (dtype, shape, size) before the array is read.

    Parameters
    ----------
    path : path-like
    goal : array_like, shape (d,), optional
        Overrides a stored ``goal``.
    velocity_method : {"savgol", "gradient"}
        Velocity estimator when there are no ``velocities_i``.
    goal_tolerance : float, optional
    dt : float, optional
        Time step when there are no ``times_i`` (overrides a stored ``dt``).

    Returns
    -------
    Demonstrations

    Raises
    ------
    DemonstrationError
        Missing, empty, too large (:data:`MAX_NPZ_BYTES`) or not-a-zip file, a corrupt member,
        unknown keys, two keys for one index (``positions_0`` and ``positions_00``), an index at
        or over :data:`MAX_DEMOS`, gaps in the indices, ``times_i``/``velocities_i`` for some
        demonstrations only or without ``positions_i``, a non-numeric or non-positive ``dt``,
        mismatched lengths, NaN, < 2 samples, wrong ``labels``.
    """
    p = _check_path(path)
    check_velocity_method(velocity_method)
    data = parse_npz(p, read_members(p, MAX_NPZ_BYTES, MAX_DEMOS), dt, MAX_DEMOS)
    use_goal = goal if goal is not None else data.goal
    return _build(
        p,
        data.labels,
        data.times,
        data.positions,
        data.velocities,
        use_goal,
        velocity_method,
        goal_tolerance,
    )


def save_npz(demos: Demonstrations, path: PathLike, compressed: bool = True) -> None:
    """Write demonstrations as NPZ (layout in the module docstring), atomically.

    Writes ``positions_i``, ``times_i``, ``velocities_i`` for every
    demonstration, plus ``goal`` and ``labels``.

    Parameters
    ----------
    demos : Demonstrations
    path : path-like
        Written exactly as given (no ``.npz`` suffix is added).
    compressed : bool
        Use :func:`numpy.savez_compressed`.
    """
    if not isinstance(demos, Demonstrations):
        raise InvalidInputError(f"expected a Demonstrations, got {type(demos).__name__}")
    p = _check_path(path)
    arrays: dict[str, np.ndarray] = {}
    for i, tr in enumerate(demos):
        arrays[f"positions_{i}"] = np.asarray(tr.positions)
        arrays[f"times_{i}"] = np.asarray(tr.times)
        arrays[f"velocities_{i}"] = np.asarray(tr.velocities)
    arrays["goal"] = np.asarray(demos.goal)
    arrays["labels"] = np.array(demos.labels, dtype=np.str_)

    def write(fh: IO[bytes]) -> None:
        if compressed:
            np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]
        else:
            np.savez(fh, **arrays)  # type: ignore[arg-type]

    _atomic_write(p, write)
