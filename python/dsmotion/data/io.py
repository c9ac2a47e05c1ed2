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

import array
import csv
import io as _io
import itertools
import math
import os
import re
import struct
import tokenize
import zipfile
import zlib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from dsmotion._files import atomic_write
from dsmotion.data.demonstrations import Demonstrations, Trajectory, _check_dt
from dsmotion.data.preprocess import _check_velocity_method, estimate_velocity_array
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

_X_RE = re.compile(r"^x([0-9]{1,9})$")  # (more digits: an unknown column, not a 10⁹⁹-wide file)
_V_RE = re.compile(r"^v([0-9]{1,9})$")
_NPZ_RE = re.compile(r"^(positions|times|velocities)_([0-9]+)$")
_ALLOWED_KEYS = "allowed: positions_i, times_i, velocities_i, goal, labels, dt"

#: Largest CSV file :func:`load_csv` reads (bytes on disk).
MAX_CSV_BYTES = 256 * 2**20
#: Largest NPZ file :func:`load_npz` reads, and largest total of its arrays uncompressed (bytes).
MAX_NPZ_BYTES = 2**30
#: Most demonstrations in one CSV or NPZ file (NPZ indices 0 .. MAX_DEMOS-1).
MAX_DEMOS = 10_000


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


# --------------------------------------------------------------------------
# CSV
# --------------------------------------------------------------------------
def _column_index(
    path: Path, header: list[str], cols: dict[int, int], k: int, j: int, kind: str
) -> None:
    """Record column j as x_k / v_k; two names for one index (x1 and x01) are an error."""
    if k in cols:
        raise DemonstrationError(
            f"{path}: columns {header[cols[k]].strip()!r} and {header[j].strip()!r} both name "
            f"{kind}{k}"
        )
    cols[k] = j


def _gaps(present: dict[int, int], d: int, limit: int = 5) -> list[int]:
    """The first missing indices of 1..d, walking the present ones only."""
    out: list[int] = []
    expect = 1
    for k in sorted(present):
        while expect < k and len(out) < limit:
            out.append(expect)
            expect += 1
        expect = k + 1
        if len(out) >= limit:
            break
    return out


def _parse_header(
    path: Path, header: list[str]
) -> tuple[int, int | None, list[int], list[int] | None]:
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
            _column_index(path, header, xs, int(m.group(1)), j, "x")
        elif (m := _V_RE.match(h)) is not None:
            _column_index(path, header, vs, int(m.group(1)), j, "v")
        else:
            raise DemonstrationError(
                f"{path}: unknown column {h!r} (allowed: demo, t, x1..xd, v1..vd)"
            )
    if demo_col is None:
        raise DemonstrationError(f"{path}: missing column 'demo'")
    if not xs:
        raise DemonstrationError(f"{path}: missing position columns x1..xd")
    d = max(xs)
    if 0 in xs:
        raise DemonstrationError(f"{path}: position columns are numbered from x1; x0 not allowed")
    if len(xs) != d:  # a gap; the first few are named without walking 1..d (d may be huge)
        missing = [f"x{k}" for k in _gaps(xs, d)]
        raise DemonstrationError(
            f"{path}: position columns must be x1..x{d} without gaps; missing {missing}"
        )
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


def _csv_text(p: Path) -> str:
    """The file's text: UTF-8, an optional byte-order mark dropped, at most MAX_CSV_BYTES."""
    try:
        size = p.stat().st_size
    except FileNotFoundError:
        raise DemonstrationError(f"{p}: file not found") from None
    except OSError as exc:
        raise DemonstrationError(f"{p}: cannot read ({exc.strerror or exc})") from None
    if not p.is_file():
        raise DemonstrationError(f"{p}: not a regular file")
    if size > MAX_CSV_BYTES:
        raise DemonstrationError(
            f"{p}: file is {size} bytes, more than the CSV limit of {MAX_CSV_BYTES} bytes "
            "(dsmotion.data.io.MAX_CSV_BYTES); store large data sets as NPZ"
        )
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise DemonstrationError(f"{p}: cannot read ({exc.strerror or exc})") from None
    try:
        # utf-8-sig drops a leading byte-order mark (Excel writes one) and is UTF-8 otherwise.
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise DemonstrationError(f"{p}: line {line}: not UTF-8 text (byte {exc.start})") from None


def _where(first: int, last: int) -> str:
    """'line 7', or 'line 6 (a quoted field runs to line 7)' for a record over several lines."""
    if last <= first:
        return f"line {first}"
    return f"line {first} (a quoted field runs to line {last})"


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
    _check_velocity_method(velocity_method)
    text = _csv_text(p)
    if text.strip() == "":
        raise DemonstrationError(f"{p}: file is empty")
    # newline="" keeps quoted newlines inside their field and counts lines as the csv module does.
    source = _io.StringIO(text, newline="")
    line_no = 0

    def numbered() -> Any:
        nonlocal line_no
        for ln in source:
            line_no += 1
            yield ln

    lines = numbered()
    file_goal: np.ndarray | None = None
    header_line: str | None = None
    for ln in lines:
        body = ln.strip()
        if body == "":
            continue
        if not body.startswith("#"):
            header_line = ln
            break
        body = body[1:].strip()
        if body.lower().startswith("goal:"):
            try:
                file_goal = np.array([float(s) for s in body[5:].split(",")])
            except ValueError:
                raise DemonstrationError(
                    f"{p}: line {line_no}: cannot parse the goal {body[5:].strip()!r}"
                ) from None
            if not np.all(np.isfinite(file_goal)):
                raise DemonstrationError(f"{p}: line {line_no}: the goal contains NaN or Inf")
    if header_line is None:
        raise DemonstrationError(f"{p}: no header row")
    reader = csv.reader(itertools.chain([header_line], lines), strict=True)
    first = line_no
    try:
        header = next(reader)
    except csv.Error as exc:
        raise DemonstrationError(f"{p}: {_where(first, line_no)}: malformed CSV ({exc})") from None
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
    cols = ([t_col] if t_col is not None else []) + xcols + (vcols or [])
    rows: dict[str, array.array[float]] = {}
    first_line: dict[str, int] = {}
    while True:
        first = line_no + 1
        try:
            row = next(reader)
        except StopIteration:
            break
        except csv.Error as exc:
            raise DemonstrationError(
                f"{p}: {_where(first, line_no)}: malformed CSV ({exc})"
            ) from None
        where = _where(first, line_no)
        if not row or all(c.strip() == "" for c in row):
            continue
        if len(row) != ncol:
            raise DemonstrationError(f"{p}: {where}: expected {ncol} fields, got {len(row)}")
        label = row[demo_col].strip()
        if label == "":
            raise DemonstrationError(f"{p}: {where}: empty 'demo' field")
        if label not in rows:
            if len(rows) >= MAX_DEMOS:
                raise DemonstrationError(
                    f"{p}: {where}: more than {MAX_DEMOS} demonstrations "
                    "(dsmotion.data.io.MAX_DEMOS)"
                )
            rows[label] = array.array("d")
            first_line[label] = first
        vals = rows[label]
        for j in cols:
            cell = row[j].strip()
            try:
                val = float(cell)
            except ValueError:
                raise DemonstrationError(
                    f"{p}: {where}, column {header[j].strip()!r} (demo {label!r}): "
                    f"not a number: {cell!r}"
                ) from None
            if not math.isfinite(val):
                raise DemonstrationError(
                    f"{p}: {where}, column {header[j].strip()!r} (demo {label!r}): value is {cell}"
                )
            vals.append(val)
    if not rows:
        raise DemonstrationError(f"{p}: no data rows after the header")
    labels, times, positions, velocities = [], [], [], []
    for label, r in rows.items():
        a = np.frombuffer(r, dtype=np.float64).reshape(-1, len(cols)).copy()
        if a.shape[0] < 2:
            raise DemonstrationError(
                f"{p}: demonstration {label!r} (line {first_line[label]}) has {a.shape[0]} sample; "
                "at least 2 needed"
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
        raise DemonstrationError(
            f"{p}: the '# goal:' comment has {file_goal.shape[0]} values, expected {d}"
        )
    use_goal = goal if goal is not None else file_goal
    return _build(
        p, labels, times, positions, velocities, use_goal, velocity_method, goal_tolerance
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


# --------------------------------------------------------------------------
# NPZ
# --------------------------------------------------------------------------
_NPZ_READ_ERRORS = (
    zipfile.BadZipFile,
    zlib.error,
    EOFError,
    OSError,
    ValueError,
    TypeError,
    KeyError,
    IndexError,
    OverflowError,
    SyntaxError,
    tokenize.TokenError,
    NotImplementedError,
    RuntimeError,
    struct.error,
)


_CORRUPT_DATA = (zipfile.BadZipFile, zlib.error, EOFError, OSError)


def _describe(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {' '.join(str(exc).split())}"[:300]


def _npz_members(p: Path) -> dict[str, np.ndarray]:
    """Read every ``.npy`` member of the archive without NumPy's pickle path.

    Each member's header is parsed first and checked (a plain numeric or string dtype, a shape
    whose byte size matches the member's size, the archive's total under MAX_NPZ_BYTES) before
    any array memory is allocated; reading to the end of a member makes zipfile check its CRC.
    """
    try:
        size = p.stat().st_size
        is_file = p.is_file()
    except FileNotFoundError:
        raise DemonstrationError(f"{p}: file not found") from None
    except OSError as exc:
        raise DemonstrationError(f"{p}: cannot read ({exc.strerror or exc})") from None
    if not is_file:
        raise DemonstrationError(f"{p}: not a regular file")
    if size == 0:
        raise DemonstrationError(f"{p}: file is empty")
    if size > MAX_NPZ_BYTES:
        raise DemonstrationError(
            f"{p}: file is {size} bytes, more than the NPZ limit of {MAX_NPZ_BYTES} bytes "
            "(dsmotion.data.io.MAX_NPZ_BYTES)"
        )
    try:
        with open(p, "rb") as fh:
            magic = fh.read(6)
    except OSError as exc:
        raise DemonstrationError(f"{p}: cannot read ({exc.strerror or exc})") from None
    if magic == b"\x93NUMPY":
        raise DemonstrationError(
            f"{p}: not a readable .npz archive: this is a single-array .npy file, not a zip "
            "archive of .npy members (write it with numpy.savez)"
        )
    try:
        zf = zipfile.ZipFile(p)
    except _NPZ_READ_ERRORS as exc:
        raise DemonstrationError(
            f"{p}: not a readable .npz archive: the file is not a zip archive "
            f"(an .npz is a zip of .npy members; {_describe(exc)})"
        ) from None
    with zf:
        infos = zf.infolist()
        if len(infos) > 3 * MAX_DEMOS + 3:
            raise DemonstrationError(
                f"{p}: the archive has {len(infos)} members; "
                f"at most {3 * MAX_DEMOS + 3} are allowed "
                f"({MAX_DEMOS} demonstrations, dsmotion.data.io.MAX_DEMOS)"
            )
        names: set[str] = set()
        total = 0
        headers = []
        for info in infos:
            name = info.filename
            if name in names:
                raise DemonstrationError(f"{p}: member {name!r} appears twice in the archive")
            names.add(name)
            if not name.endswith(".npy") or info.is_dir():
                raise DemonstrationError(
                    f"{p}: member {name!r} is not a .npy array; " + _ALLOWED_KEYS
                )
            key = name[:-4]
            if _NPZ_RE.match(key) is None and key not in ("goal", "labels", "dt"):
                raise DemonstrationError(f"{p}: unknown key {key!r} ({_ALLOWED_KEYS})")
            total += info.file_size
            if total > MAX_NPZ_BYTES:
                raise DemonstrationError(
                    f"{p}: the arrays hold more than {MAX_NPZ_BYTES} bytes uncompressed "
                    "(dsmotion.data.io.MAX_NPZ_BYTES)"
                )
            headers.append((key, info))
        arrays: dict[str, np.ndarray] = {}
        for key, info in headers:
            try:
                arrays[key] = _read_npy_member(zf, info)
            except DemonstrationError as exc:
                raise DemonstrationError(f"{p}: member {info.filename!r}: {exc}") from None
            except _NPZ_READ_ERRORS as exc:
                raise DemonstrationError(
                    f"{p}: member {info.filename!r}: is corrupt ({_describe(exc)})"
                ) from None
    return arrays


def _read_npy_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> np.ndarray:
    with zf.open(info) as fh:
        try:
            version = np.lib.format.read_magic(fh)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
            elif version == (2, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
            else:
                raise DemonstrationError(f"unsupported .npy format version {version}")
        except _CORRUPT_DATA as exc:  # small members are read (and CRC-checked) with the header
            raise DemonstrationError(f"is corrupt ({_describe(exc)})") from None
        except _NPZ_READ_ERRORS as exc:
            raise DemonstrationError(f"has a corrupt .npy header ({_describe(exc)})") from None
        if dtype.hasobject:
            raise DemonstrationError(
                "holds Python objects (pickled data), which dsmotion never loads"
            )
        if dtype.names is not None or dtype.subdtype is not None or dtype.kind not in "biufUS":
            raise DemonstrationError(f"unsupported dtype {dtype} (expected numbers or strings)")
        if not isinstance(shape, tuple) or any(
            not isinstance(n, int) or isinstance(n, bool) or n < 0 for n in shape
        ):
            raise DemonstrationError(f"bad shape {shape!r} in the .npy header")
        count = math.prod(shape)
        nbytes = count * dtype.itemsize
        offset = fh.tell()
        if offset + nbytes != info.file_size:
            raise DemonstrationError(
                f"is truncated or corrupt: its header says shape {shape} of {dtype} "
                f"({nbytes} bytes) but the member holds {info.file_size - offset} data bytes"
            )
        data = fh.read(nbytes)
        if len(data) != nbytes or fh.read(1) != b"":  # reading to the end checks the CRC
            raise DemonstrationError(f"is truncated: {len(data)} of {nbytes} data bytes")
    flat = np.frombuffer(data, dtype=dtype, count=count)
    if fortran:
        return flat.reshape(shape[::-1]).T.copy()
    return flat.reshape(shape).copy()


def _npz_index(p: Path, keys: list[str], kind: str) -> dict[int, str]:
    """Map each demonstration index of ``kind`` to its key; two keys for one index is an error."""
    by_index: dict[int, str] = {}
    for k in keys:
        m = _NPZ_RE.match(k)
        if m is None or m.group(1) != kind:
            continue
        digits = m.group(2)
        if len(digits) > 9 or int(digits) >= MAX_DEMOS:
            raise DemonstrationError(
                f"{p}: key {k!r}: index {digits} is out of range; at most {MAX_DEMOS} "
                f"demonstrations, numbered {kind}_0 .. {kind}_{MAX_DEMOS - 1} "
                "(dsmotion.data.io.MAX_DEMOS)"
            )
        i = int(digits)
        if i in by_index:
            raise DemonstrationError(
                f"{p}: keys {by_index[i]!r} and {k!r} both name demonstration {i}; keep one of them"
            )
        by_index[i] = k
    return by_index


def _first_missing(present: Any, n: int, kind: str, limit: int = 5) -> str:
    """Names of the first missing indices in 0..n-1 (walks the present indices, not range(n))."""
    missing: list[str] = []
    expect = 0
    for i in sorted(present):
        while expect < i and len(missing) < limit:
            missing.append(f"{kind}_{expect}")
            expect += 1
        if len(missing) >= limit:
            break
        expect = i + 1
    while expect < n and len(missing) < limit:
        missing.append(f"{kind}_{expect}")
        expect += 1
    return ", ".join(missing) + (", ..." if len(missing) == limit else "")


def _npz_scalar_dt(p: Path, a: np.ndarray) -> float:
    if a.dtype.kind not in "iuf":
        shown = a.reshape(-1)[:1].tolist() if a.size else []
        raise DemonstrationError(
            f"{p}: 'dt' must be a positive number, got a {a.dtype} array {shown}"
        )
    if a.size != 1:
        raise DemonstrationError(f"{p}: 'dt' must be a scalar, got shape {a.shape}")
    try:
        return _check_dt(float(a.reshape(())))
    except InvalidInputError as exc:
        raise DemonstrationError(f"{p}: 'dt': {exc}") from None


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
    _check_velocity_method(velocity_method)
    arrays = _npz_members(p)
    keys = list(arrays)
    idx = {kind: _npz_index(p, keys, kind) for kind in ("positions", "times", "velocities")}
    groups = {kind: {i: arrays[k] for i, k in m.items()} for kind, m in idx.items()}
    extra = {k: arrays[k] for k in ("goal", "labels", "dt") if k in arrays}
    pos = groups["positions"]
    if not pos:
        raise DemonstrationError(f"{p}: no positions_0 array")
    n = len(pos)
    if max(pos) != n - 1:
        raise DemonstrationError(
            f"{p}: missing {_first_missing(pos, max(pos) + 1, 'positions')} "
            f"(positions_i must be numbered 0 .. N-1 without gaps)"
        )
    for kind in ("times", "velocities"):
        g = groups[kind]
        stray = sorted(i for i in g if i not in pos)
        if stray:
            raise DemonstrationError(f"{p}: {kind}_{stray[0]} has no matching positions_{stray[0]}")
        if g and len(g) != n:
            raise DemonstrationError(
                f"{p}: {kind} given for some demonstrations only; "
                f"missing {_first_missing(g, n, kind)}"
            )
    if "labels" in extra:
        lab_arr = extra["labels"]
        if lab_arr.ndim != 1 or lab_arr.shape[0] != n or lab_arr.dtype.kind not in "US":
            raise DemonstrationError(
                f"{p}: 'labels' must be a 1-D array of {n} strings, got shape {lab_arr.shape}"
            )
        if lab_arr.dtype.kind == "S":
            labels = [bytes(s).decode("utf-8", "replace") for s in lab_arr]
        else:
            labels = [str(s) for s in lab_arr]
    else:
        labels = [f"demo_{i}" for i in range(n)]
    if not groups["times"]:
        if dt is not None:
            dt_f = _check_dt(dt)
        elif "dt" in extra:
            dt_f = _npz_scalar_dt(p, extra["dt"])
        else:
            raise DemonstrationError(f"{p}: no times_i arrays and no 'dt', so dt must be given")
    times, positions, velocities = [], [], []
    for i in range(n):
        where = f"{p}: demonstration {i} ({labels[i]!r})"
        x = pos[i]
        if x.dtype.kind not in "fiu" or x.ndim not in (1, 2):
            raise DemonstrationError(
                f"{where}: positions_{i} must be a numeric (T, d) array, got {x.dtype} {x.shape}"
            )
        x = x.astype(np.float64)
        if x.ndim == 1:
            x = x[:, None]
        T = x.shape[0]
        if groups["times"]:
            t = groups["times"][i]
            if t.dtype.kind not in "fiu" or t.ndim != 1:
                raise DemonstrationError(
                    f"{where}: times_{i} must be a numeric (T,) array, got {t.dtype} {t.shape}"
                )
            if t.shape[0] != T:
                raise DemonstrationError(
                    f"{where}: times_{i} has {t.shape[0]} entries but positions_{i} has {T}"
                )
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
                raise DemonstrationError(
                    f"{where}: velocities_{i} has shape {v.shape} but positions_{i} has {x.shape}"
                )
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
    return _build(
        p, labels, times, positions, velocities, use_goal, velocity_method, goal_tolerance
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
