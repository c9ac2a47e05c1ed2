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
* ``x1 .. xd`` (required): positions, d >= 1, numbered from 1 without gaps.
* ``v1 .. vd`` (optional, all or none): velocities.  Without them velocities
  are estimated (``velocity_method``, see :mod:`dsmotion.data.preprocess`).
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
there are no ``times_i``).  No other keys are allowed.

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
import re
import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from dsmotion.data.demonstrations import Demonstrations, Trajectory, _check_dt
from dsmotion.data.preprocess import _check_velocity_method, estimate_velocity_array
from dsmotion._files import atomic_write
from dsmotion.errors import DemonstrationError, InvalidInputError

__all__ = ["load_csv", "save_csv", "load_npz", "save_npz"]

PathLike = str | os.PathLike[str]

_X_RE = re.compile(r"^x(\d+)$")
_V_RE = re.compile(r"^v(\d+)$")
_NPZ_RE = re.compile(r"^(positions|times|velocities)_(\d+)$")


# --------------------------------------------------------------------------
# shared
# --------------------------------------------------------------------------
def _check_path(path: Any, what: str = "path") -> Path:
    if not isinstance(path, (str, os.PathLike)):
        raise InvalidInputError(f"{what} must be a str or os.PathLike, got {type(path).__name__}")
    return Path(path)


def _atomic_write(path: Path, write: Callable[[IO[bytes]], None]) -> None:
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise InvalidInputError(f"cannot write {str(path)!r}: folder {str(folder)!r} does not exist")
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
                v = estimate_velocity_array(probe.times, probe.positions, velocity_method)
            trajs.append(Trajectory(t, x, v, lab))
        except DemonstrationError as exc:
            raise DemonstrationError(f"{path}: {exc}") from None
    try:
        return Demonstrations(trajs, goal=goal, goal_tolerance=goal_tolerance)
    except DemonstrationError as exc:
        raise DemonstrationError(f"{path}: {exc}") from None


def _fmt(v: float) -> str:
    return repr(float(v))


# --------------------------------------------------------------------------
# CSV
# --------------------------------------------------------------------------
def _parse_header(path: Path, header: list[str]) -> tuple[int, int | None, list[int], list[int] | None]:
    """Column indices of demo, t, x1..xd, v1..vd."""
    names = [h.strip() for h in header]
    seen: set[str] = set()
    demo_col = t_col = None
    xs: dict[int, int] = {}
    vs: dict[int, int] = {}
    for j, h in enumerate(names):
        if h in seen:
            raise DemonstrationError(f"{path}: column {h!r} appears twice in the header")
        seen.add(h)
        if h == "demo":
            demo_col = j
        elif h == "t":
            t_col = j
        elif (m := _X_RE.match(h)) is not None:
            xs[int(m.group(1))] = j
        elif (m := _V_RE.match(h)) is not None:
            vs[int(m.group(1))] = j
        else:
            raise DemonstrationError(
                f"{path}: unknown column {h!r} (allowed: demo, t, x1..xd, v1..vd)"
            )
    if demo_col is None:
        raise DemonstrationError(f"{path}: missing column 'demo'")
    if not xs:
        raise DemonstrationError(f"{path}: missing position columns x1..xd")
    d = max(xs)
    missing = [f"x{k}" for k in range(1, d + 1) if k not in xs]
    if missing or 0 in xs:
        raise DemonstrationError(f"{path}: position columns must be x1..x{d} without gaps; missing {missing or ['x0 not allowed']}")
    vcols: list[int] | None = None
    if vs:
        want = set(range(1, d + 1))
        if set(vs) != want:
            missing_v = sorted(f"v{k}" for k in want - set(vs))
            extra_v = sorted(f"v{k}" for k in set(vs) - want)
            raise DemonstrationError(
                f"{path}: velocity columns must be v1..v{d} to match x1..x{d}; "
                f"missing {missing_v}, unexpected {extra_v}"
            )
        vcols = [vs[k] for k in range(1, d + 1)]
    return demo_col, t_col, [xs[k] for k in range(1, d + 1)], vcols


def load_csv(
    path: PathLike,
    dt: float | None = None,
    goal: Any = None,
    velocity_method: str = "savgol",
    goal_tolerance: float | None = None,
) -> Demonstrations:
    """Read demonstrations from a CSV file (layout in the module docstring).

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
        Missing/empty file, missing or unknown columns, a row with the wrong
        number of fields, a non-numeric or NaN value (the message names the
        line and column), a demonstration with < 2 samples, no ``t`` column and
        no ``dt``.
    """
    p = _check_path(path)
    _check_velocity_method(velocity_method)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DemonstrationError(f"{p}: file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DemonstrationError(f"{p}: cannot read ({exc})") from None
    if text.strip() == "":
        raise DemonstrationError(f"{p}: file is empty")
    lines = text.splitlines()
    file_goal: np.ndarray | None = None
    start = 0
    while start < len(lines) and (lines[start].lstrip().startswith("#") or lines[start].strip() == ""):
        body = lines[start].lstrip()[1:].strip() if lines[start].strip() else ""
        if body.lower().startswith("goal:"):
            try:
                file_goal = np.array([float(s) for s in body[5:].split(",")])
            except ValueError:
                raise DemonstrationError(f"{p}: line {start + 1}: cannot parse the goal {body[5:].strip()!r}") from None
        start += 1
    if start == len(lines):
        raise DemonstrationError(f"{p}: no header row")
    reader = csv.reader(_io.StringIO("\n".join(lines[start:])))
    header = next(reader)
    demo_col, t_col, xcols, vcols = _parse_header(p, header)
    ncol = len(header)
    d = len(xcols)
    if t_col is None:
        if dt is None:
            raise DemonstrationError(f"{p}: no 't' column, so dt must be given")
        try:
            dt_f = _check_dt(dt)
        except InvalidInputError as exc:
            raise InvalidInputError(f"{p}: {exc}") from None
    rows: dict[str, list[list[float]]] = {}
    first_line: dict[str, int] = {}
    for k, row in enumerate(reader):
        line_no = start + 2 + k
        if not row or all(c.strip() == "" for c in row):
            continue
        if len(row) != ncol:
            raise DemonstrationError(f"{p}: line {line_no}: expected {ncol} fields, got {len(row)}")
        label = row[demo_col].strip()
        if label == "":
            raise DemonstrationError(f"{p}: line {line_no}: empty 'demo' field")
        vals = []
        cols = ([t_col] if t_col is not None else []) + xcols + (vcols or [])
        for j in cols:
            cell = row[j].strip()
            try:
                val = float(cell)
            except ValueError:
                raise DemonstrationError(
                    f"{p}: line {line_no}, column {header[j].strip()!r} (demo {label!r}): "
                    f"not a number: {cell!r}"
                ) from None
            if not np.isfinite(val):
                raise DemonstrationError(
                    f"{p}: line {line_no}, column {header[j].strip()!r} (demo {label!r}): value is {cell}"
                )
            vals.append(val)
        rows.setdefault(label, []).append(vals)
        first_line.setdefault(label, line_no)
    if not rows:
        raise DemonstrationError(f"{p}: no data rows after the header")
    labels, times, positions, velocities = [], [], [], []
    for label, r in rows.items():
        a = np.array(r, dtype=np.float64)
        if a.shape[0] < 2:
            raise DemonstrationError(
                f"{p}: demonstration {label!r} (line {first_line[label]}) has {a.shape[0]} sample; at least 2 needed"
            )
        off = 0
        if t_col is not None:
            t = a[:, 0]
            off = 1
        else:
            t = dt_f * np.arange(a.shape[0], dtype=np.float64)
        labels.append(label)
        times.append(t)
        positions.append(a[:, off : off + d])
        velocities.append(a[:, off + d : off + 2 * d] if vcols is not None else None)
    if file_goal is not None and file_goal.shape != (d,):
        raise DemonstrationError(f"{p}: the '# goal:' comment has {file_goal.shape[0]} values, expected {d}")
    use_goal = goal if goal is not None else file_goal
    return _build(p, labels, times, positions, velocities, use_goal, velocity_method, goal_tolerance)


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


# --------------------------------------------------------------------------
# NPZ
# --------------------------------------------------------------------------
def load_npz(
    path: PathLike,
    goal: Any = None,
    velocity_method: str = "savgol",
    goal_tolerance: float | None = None,
    dt: float | None = None,
) -> Demonstrations:
    """Read demonstrations from an NPZ archive (layout in the module docstring).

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
        Missing, empty or not-an-NPZ file, unknown keys, gaps in the indices,
        ``times_i``/``velocities_i`` for some demonstrations only or without
        ``positions_i``, mismatched lengths, NaN, < 2 samples, wrong ``labels``.
    """
    p = _check_path(path)
    _check_velocity_method(velocity_method)
    if not p.exists():
        raise DemonstrationError(f"{p}: file not found")
    if p.stat().st_size == 0:
        raise DemonstrationError(f"{p}: file is empty")
    try:
        with np.load(p, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise DemonstrationError(f"{p}: not a readable .npz archive ({type(exc).__name__}: {exc})") from None
    groups: dict[str, dict[int, np.ndarray]] = {"positions": {}, "times": {}, "velocities": {}}
    extra: dict[str, np.ndarray] = {}
    for k, a in arrays.items():
        m = _NPZ_RE.match(k)
        if m is not None:
            groups[m.group(1)][int(m.group(2))] = a
        elif k in ("goal", "labels", "dt"):
            extra[k] = a
        else:
            raise DemonstrationError(
                f"{p}: unknown key {k!r} (allowed: positions_i, times_i, velocities_i, goal, labels, dt)"
            )
    pos = groups["positions"]
    if not pos:
        raise DemonstrationError(f"{p}: no positions_0 array")
    n = max(pos) + 1
    missing = [f"positions_{i}" for i in range(n) if i not in pos]
    if missing:
        raise DemonstrationError(f"{p}: missing {', '.join(missing)}")
    for kind in ("times", "velocities"):
        g = groups[kind]
        stray = sorted(i for i in g if i not in pos)
        if stray:
            raise DemonstrationError(f"{p}: {kind}_{stray[0]} has no matching positions_{stray[0]}")
        if g and len(g) != n:
            lacking = [f"{kind}_{i}" for i in range(n) if i not in g]
            raise DemonstrationError(f"{p}: {kind} given for some demonstrations only; missing {', '.join(lacking)}")
    if "labels" in extra:
        lab_arr = extra["labels"]
        if lab_arr.ndim != 1 or lab_arr.shape[0] != n or lab_arr.dtype.kind not in "US":
            raise DemonstrationError(f"{p}: 'labels' must be a 1-D array of {n} strings, got shape {lab_arr.shape}")
        labels = [str(s) for s in lab_arr]
    else:
        labels = [f"demo_{i}" for i in range(n)]
    if not groups["times"]:
        use_dt = dt
        if use_dt is None and "dt" in extra:
            if extra["dt"].size != 1:
                raise DemonstrationError(f"{p}: 'dt' must be a scalar")
            use_dt = float(extra["dt"].reshape(()))
        if use_dt is None:
            raise DemonstrationError(f"{p}: no times_i arrays and no 'dt', so dt must be given")
        try:
            dt_f = _check_dt(use_dt)
        except InvalidInputError as exc:
            raise DemonstrationError(f"{p}: {exc}") from None
    times, positions, velocities = [], [], []
    for i in range(n):
        where = f"{p}: demonstration {i} ({labels[i]!r})"
        x = pos[i]
        if x.dtype.kind not in "fiu" or x.ndim not in (1, 2):
            raise DemonstrationError(f"{where}: positions_{i} must be a numeric (T, d) array, got {x.dtype} {x.shape}")
        x = x.astype(np.float64)
        if x.ndim == 1:
            x = x[:, None]
        T = x.shape[0]
        if groups["times"]:
            t = groups["times"][i]
            if t.dtype.kind not in "fiu" or t.ndim != 1:
                raise DemonstrationError(f"{where}: times_{i} must be a numeric (T,) array, got {t.dtype} {t.shape}")
            if t.shape[0] != T:
                raise DemonstrationError(f"{where}: times_{i} has {t.shape[0]} entries but positions_{i} has {T}")
            t = t.astype(np.float64)
        else:
            t = dt_f * np.arange(T, dtype=np.float64)
        v = None
        if groups["velocities"]:
            v = groups["velocities"][i]
            if v.dtype.kind not in "fiu":
                raise DemonstrationError(f"{where}: velocities_{i} must be numeric, got {v.dtype}")
            v = v.astype(np.float64)
            if v.ndim == 1:
                v = v[:, None]
            if v.shape != x.shape:
                raise DemonstrationError(f"{where}: velocities_{i} has shape {v.shape} but positions_{i} has {x.shape}")
        times.append(t)
        positions.append(x)
        velocities.append(v)
    file_goal = None
    if "goal" in extra:
        file_goal = extra["goal"]
        if file_goal.dtype.kind not in "fiu":
            raise DemonstrationError(f"{p}: 'goal' must be numeric")
        d = positions[0].shape[1]
        if file_goal.reshape(-1).shape != (d,):
            raise DemonstrationError(f"{p}: 'goal' has shape {file_goal.shape}, expected ({d},)")
        if not np.all(np.isfinite(file_goal)):
            raise DemonstrationError(f"{p}: 'goal' contains NaN or Inf")
        file_goal = file_goal.reshape(-1).astype(np.float64)
    use_goal = goal if goal is not None else file_goal
    return _build(p, labels, times, positions, velocities, use_goal, velocity_method, goal_tolerance)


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
