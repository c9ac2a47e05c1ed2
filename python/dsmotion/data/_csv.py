"""CSV reading for :mod:`dsmotion.data.io` (the layout is described there).

:func:`read_csv_text` reads and decodes the file under a size limit; :func:`parse_csv` turns the
text into per-demonstration arrays, naming the physical line of every problem.  The limits are
passed in by the caller, so that :mod:`dsmotion.data.io`'s module attributes stay the ones that
count.
"""

from __future__ import annotations

import array
import csv
import datetime
import io as _io
import itertools
import math
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dsmotion.data.velocity import check_dt
from dsmotion.errors import DemonstrationError, InvalidInputError

__all__ = ["CsvData", "parse_csv", "read_csv_text"]

_X_RE = re.compile(r"^x([0-9]{1,9})$")  # (more digits: an unknown column, not a 10⁹⁹-wide file)
_V_RE = re.compile(r"^v([0-9]{1,9})$")
#: Column names other tools write, and the name this layout gives them (in the error).
_NAME_HINTS = {
    **dict.fromkeys(("time", "times", "timestamp", "stamp", "sec", "secs", "seconds"), "t"),
    **dict.fromkeys(("id", "trial", "episode", "demo_id", "demonstration", "label"), "demo"),
    **{a: f"x{k}" for k, a in enumerate("xyz", 1)},
    **{f"v{a}": f"v{k}" for k, a in enumerate("xyz", 1)},
    **{f"d{a}": f"v{k}" for k, a in enumerate("xyz", 1)},
}
_DECIMAL_COMMA = re.compile(r"^[+-]?[0-9]+,[0-9]+$")


@dataclass
class CsvData:
    """The arrays of a CSV file, one entry per demonstration (velocities None when absent)."""

    labels: list[str]
    times: list[np.ndarray]
    positions: list[np.ndarray]
    velocities: list[np.ndarray | None]
    goal: np.ndarray | None


class _Lines:
    """The file's lines, counting them as the csv module reads them (``no``: the last read)."""

    def __init__(self, text: str) -> None:
        # newline="" keeps quoted newlines inside their field and counts lines as csv does.
        self._source = _io.StringIO(text, newline="")
        self.no = 0

    def __iter__(self) -> Iterator[str]:
        return self

    def __next__(self) -> str:
        line = next(self._source)
        self.no += 1
        return line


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
            hint = _NAME_HINTS.get(h.lower())
            raise DemonstrationError(
                f"{path}: unknown column {h!r} (allowed: demo, t, x1..xd, v1..vd"
                + (f"; name it {hint!r}" if hint else "")
                + ")"
            )
    if demo_col is None:
        raise DemonstrationError(
            f"{path}: missing column 'demo' (the label of each row's demonstration; a file of "
            "one demonstration has it too, with one label on every row)"
        )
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


def read_csv_text(p: Path, max_bytes: int) -> str:
    """The file's text: UTF-8, an optional byte-order mark dropped, at most ``max_bytes``."""
    try:
        size = p.stat().st_size
    except FileNotFoundError:
        raise DemonstrationError(f"{p}: file not found") from None
    except OSError as exc:
        raise DemonstrationError(f"{p}: cannot read ({exc.strerror or exc})") from None
    if not p.is_file():
        raise DemonstrationError(f"{p}: not a regular file")
    if size > max_bytes:
        raise DemonstrationError(
            f"{p}: file is {size} bytes, more than the CSV limit of {max_bytes} bytes "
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


def _preamble(p: Path, lines: _Lines) -> tuple[np.ndarray | None, str]:
    """The goal of a ``# goal:`` comment (or None) and the header line."""
    file_goal: np.ndarray | None = None
    for ln in lines:
        body = ln.strip()
        if body == "":
            continue
        if not body.startswith("#"):
            return file_goal, ln
        body = body[1:].strip()
        if body.lower().startswith("goal:"):
            try:
                file_goal = np.array([float(s) for s in re.split(r"[,;\t]", body[5:])])
            except ValueError:
                raise DemonstrationError(
                    f"{p}: line {lines.no}: cannot parse the goal {body[5:].strip()!r}"
                ) from None
            if not np.all(np.isfinite(file_goal)):
                raise DemonstrationError(f"{p}: line {lines.no}: the goal contains NaN or Inf")
    raise DemonstrationError(f"{p}: no header row")


def _values(
    p: Path,
    where: str,
    header: list[str],
    row: list[str],
    cols: list[int],
    label: str,
    t_col: int | None,
):
    """The numbers of ``row`` in ``cols``, each checked finite; an ISO 8601 date and time in
    the ``t`` column (``2026-12-17T08:00:00.010``) is its seconds since 1970 (UTC when it has
    an offset, else as written)."""
    for j in cols:
        cell = row[j].strip()
        try:
            val = float(cell)
        except ValueError:
            iso = _iso_seconds(cell) if j == t_col else None
            if iso is None:
                hint = (
                    " (a decimal comma? write '.' decimals)" if _DECIMAL_COMMA.match(cell) else ""
                )
                raise DemonstrationError(
                    f"{p}: {where}, column {header[j].strip()!r} (demo {label!r}): "
                    f"not a number: {cell!r}{hint}"
                ) from None
            val = iso
        if not math.isfinite(val):
            raise DemonstrationError(
                f"{p}: {where}, column {header[j].strip()!r} (demo {label!r}): value is {cell}"
            )
        yield val


def _iso_seconds(cell: str) -> float | None:
    """Seconds since 1970-01-01 of an ISO 8601 date and time, or None if it is not one."""
    try:
        v = datetime.datetime.fromisoformat(cell)
    except ValueError:
        return None
    if v.tzinfo is not None:
        return v.timestamp()
    return (v - _EPOCH).total_seconds()


_EPOCH = datetime.datetime(1970, 1, 1)


def _rows(
    p: Path,
    reader,
    lines: _Lines,
    header: list[str],
    demo_col: int,
    cols: list[int],
    max_demos: int,
    t_col: int | None,
) -> tuple[dict[str, array.array[float]], dict[str, int]]:
    """The values in ``cols`` of every data row, per label, and each label's first line."""
    ncol = len(header)
    rows: dict[str, array.array[float]] = {}
    first_line: dict[str, int] = {}
    while True:
        first = lines.no + 1
        try:
            row = next(reader)
        except StopIteration:
            break
        except csv.Error as exc:
            raise DemonstrationError(
                f"{p}: {_where(first, lines.no)}: malformed CSV ({exc})"
            ) from None
        where = _where(first, lines.no)
        if not row or all(c.strip() == "" for c in row):
            continue
        if len(row) != ncol:
            raise DemonstrationError(f"{p}: {where}: expected {ncol} fields, got {len(row)}")
        label = row[demo_col].strip()
        if label == "":
            raise DemonstrationError(f"{p}: {where}: empty 'demo' field")
        if label not in rows:
            if len(rows) >= max_demos:
                raise DemonstrationError(
                    f"{p}: {where}: more than {max_demos} demonstrations "
                    "(dsmotion.data.io.MAX_DEMOS)"
                )
            rows[label] = array.array("d")
            first_line[label] = first
        rows[label].extend(_values(p, where, header, row, cols, label, t_col))
    if not rows:
        raise DemonstrationError(f"{p}: no data rows after the header")
    return rows, first_line


def parse_csv(p: Path, text: str, dt: float | None, max_demos: int) -> CsvData:
    """The demonstrations' arrays in ``text`` (the file ``p``'s content); see the layout in
    :mod:`dsmotion.data.io`.  ``dt`` gives the times when there is no ``t`` column."""
    if text.strip() == "":
        raise DemonstrationError(f"{p}: file is empty")
    lines = _Lines(text)
    file_goal, header_line = _preamble(p, lines)
    # a header without commas but with tabs or semicolons (a spreadsheet's export) sets them
    delim = next((c for c in ",\t;" if c in header_line), ",")
    reader = csv.reader(itertools.chain([header_line], lines), delimiter=delim, strict=True)
    first = lines.no
    try:
        header = next(reader)
    except csv.Error as exc:
        raise DemonstrationError(f"{p}: {_where(first, lines.no)}: malformed CSV ({exc})") from None
    demo_col, t_col, xcols, vcols = _parse_header(p, header)
    d = len(xcols)
    dt_f = 0.0
    if t_col is None:
        if dt is None:
            raise DemonstrationError(f"{p}: no 't' column, so dt must be given")
        try:
            dt_f = check_dt(dt)
        except InvalidInputError as exc:
            raise InvalidInputError(f"{p}: {exc}") from None
    cols = ([t_col] if t_col is not None else []) + xcols + (vcols or [])
    rows, first_line = _rows(p, reader, lines, header, demo_col, cols, max_demos, t_col)
    out = CsvData([], [], [], [], None)
    for label, r in rows.items():
        a = np.frombuffer(r, dtype=np.float64).reshape(-1, len(cols)).copy()
        if a.shape[0] < 2:
            raise DemonstrationError(
                f"{p}: demonstration {label!r} (line {first_line[label]}) has {a.shape[0]} sample; "
                "at least 2 needed"
            )
        off = 1 if t_col is not None else 0
        out.labels.append(label)
        out.times.append(a[:, 0] if off else dt_f * np.arange(a.shape[0], dtype=np.float64))
        out.positions.append(a[:, off : off + d])
        out.velocities.append(a[:, off + d : off + 2 * d] if vcols is not None else None)
    if file_goal is not None and file_goal.shape != (d,):
        raise DemonstrationError(
            f"{p}: the '# goal:' comment has {file_goal.shape[0]} values, expected {d}"
        )
    out.goal = file_goal
    return out
