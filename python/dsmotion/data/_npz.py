"""NPZ reading for :mod:`dsmotion.data.io` (the layout is described there), never via pickle.

:func:`read_members` reads every ``.npy`` member of the archive with :mod:`zipfile` and NumPy's
``.npy`` header parser, checking each header (dtype, shape, size) before the array is read;
:func:`parse_npz` turns the members into per-demonstration arrays.  The limits are passed in by
the caller, so that :mod:`dsmotion.data.io`'s module attributes stay the ones that count.
"""

from __future__ import annotations

import math
import re
import struct
import tokenize
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dsmotion.data._checks import in_seconds
from dsmotion.data.velocity import check_dt
from dsmotion.errors import DemonstrationError, InvalidInputError

__all__ = ["NpzData", "parse_npz", "read_members"]

_NPZ_RE = re.compile(r"^(positions|times|velocities)_([0-9]+)$")
_ALLOWED_KEYS = "allowed: positions_i, times_i, velocities_i, goal, labels, dt"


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


@dataclass
class NpzData:
    """The arrays of an NPZ archive, one entry per demonstration (velocities None when absent)."""

    labels: list[str]
    times: list[np.ndarray]
    positions: list[np.ndarray]
    velocities: list[np.ndarray | None]
    goal: np.ndarray | None


def _open_archive(p: Path, max_bytes: int) -> zipfile.ZipFile:
    """The archive, opened after its size and its first bytes are checked."""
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
    if size > max_bytes:
        raise DemonstrationError(
            f"{p}: file is {size} bytes, more than the NPZ limit of {max_bytes} bytes "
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
        return zipfile.ZipFile(p)
    except _NPZ_READ_ERRORS as exc:
        raise DemonstrationError(
            f"{p}: not a readable .npz archive: the file is not a zip archive "
            f"(an .npz is a zip of .npy members; {_describe(exc)})"
        ) from None


def _member_keys(
    p: Path, zf: zipfile.ZipFile, max_bytes: int, max_demos: int
) -> list[tuple[str, zipfile.ZipInfo]]:
    """``(key, info)`` of every member, after checking names, count and total size."""
    infos = zf.infolist()
    if len(infos) > 3 * max_demos + 3:
        raise DemonstrationError(
            f"{p}: the archive has {len(infos)} members; "
            f"at most {3 * max_demos + 3} are allowed "
            f"({max_demos} demonstrations, dsmotion.data.io.MAX_DEMOS)"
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
            raise DemonstrationError(f"{p}: member {name!r} is not a .npy array; " + _ALLOWED_KEYS)
        key = name[:-4]
        if _NPZ_RE.match(key) is None and key not in ("goal", "labels", "dt"):
            raise DemonstrationError(f"{p}: unknown key {key!r} ({_ALLOWED_KEYS})")
        total += info.file_size
        if total > max_bytes:
            raise DemonstrationError(
                f"{p}: the arrays hold more than {max_bytes} bytes uncompressed "
                "(dsmotion.data.io.MAX_NPZ_BYTES)"
            )
        headers.append((key, info))
    return headers


def read_members(p: Path, max_bytes: int, max_demos: int) -> dict[str, np.ndarray]:
    """Read every ``.npy`` member of the archive without NumPy's pickle path.

    Each member's header is parsed first and checked (a plain numeric or string dtype, a shape
    whose byte size matches the member's size, the archive's total under ``max_bytes``) before
    any array memory is allocated; reading to the end of a member makes zipfile check its CRC.
    """
    with _open_archive(p, max_bytes) as zf:
        arrays: dict[str, np.ndarray] = {}
        for key, info in _member_keys(p, zf, max_bytes, max_demos):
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
        # clock values (datetime64, timedelta64) only as times: Trajectory reads them as seconds
        kinds = "biufUSmM" if info.filename.startswith(("times_", "dt.")) else "biufUS"
        if dtype.names is not None or dtype.subdtype is not None or dtype.kind not in kinds:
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


def _npz_index(p: Path, keys: list[str], kind: str, max_demos: int) -> dict[int, str]:
    """Map each demonstration index of ``kind`` to its key; two keys for one index is an error."""
    by_index: dict[int, str] = {}
    for k in keys:
        m = _NPZ_RE.match(k)
        if m is None or m.group(1) != kind:
            continue
        digits = m.group(2)
        if len(digits) > 9 or int(digits) >= max_demos:
            raise DemonstrationError(
                f"{p}: key {k!r}: index {digits} is out of range; at most {max_demos} "
                f"demonstrations, numbered {kind}_0 .. {kind}_{max_demos - 1} "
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
    if a.dtype.kind not in "iufm":
        shown = a.reshape(-1)[:1].tolist() if a.size else []
        raise DemonstrationError(
            f"{p}: 'dt' must be a positive number, got a {a.dtype} array {shown}"
        )
    if a.size != 1:
        raise DemonstrationError(f"{p}: 'dt' must be a scalar, got shape {a.shape}")
    try:
        v = a.reshape(())
        return check_dt(v[()] if a.dtype.kind == "m" else float(v))  # a timedelta64 in seconds
    except InvalidInputError as exc:
        raise DemonstrationError(f"{p}: 'dt': {exc}") from None


def _labels(p: Path, extra: dict[str, np.ndarray], n: int) -> list[str]:
    if "labels" not in extra:
        return [f"demo_{i}" for i in range(n)]
    lab_arr = extra["labels"]
    if lab_arr.ndim != 1 or lab_arr.shape[0] != n or lab_arr.dtype.kind not in "US":
        raise DemonstrationError(
            f"{p}: 'labels' must be a 1-D array of {n} strings, got shape {lab_arr.shape}"
        )
    if lab_arr.dtype.kind == "S":
        return [bytes(s).decode("utf-8", "replace") for s in lab_arr]
    return [str(s) for s in lab_arr]


def _groups(p: Path, arrays: dict[str, np.ndarray], max_demos: int) -> dict[str, dict]:
    """``{kind: {index: array}}`` for positions, times, velocities, with the indices checked."""
    keys = list(arrays)
    idx = {
        kind: _npz_index(p, keys, kind, max_demos) for kind in ("positions", "times", "velocities")
    }
    groups = {kind: {i: arrays[k] for i, k in m.items()} for kind, m in idx.items()}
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
    return groups


def _demo_arrays(
    where: str, i: int, x: np.ndarray, t: np.ndarray | None, v: np.ndarray | None, dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Demonstration ``i``'s times, positions and velocities, checked and as float64."""
    if x.dtype.kind not in "fiu" or x.ndim not in (1, 2):
        raise DemonstrationError(
            f"{where}: positions_{i} must be a numeric (T, d) array, got {x.dtype} {x.shape}"
        )
    x = x.astype(np.float64)
    if x.ndim == 1:
        x = x[:, None]
    T = x.shape[0]
    if t is not None:
        if t.dtype.kind not in "fiumM" or t.ndim != 1:
            raise DemonstrationError(
                f"{where}: times_{i} must be a numeric (T,) array, got {t.dtype} {t.shape}"
            )
        if t.shape[0] != T:
            raise DemonstrationError(
                f"{where}: times_{i} has {t.shape[0]} entries but positions_{i} has {T}"
            )
        t = np.asarray(in_seconds(f"{where}: times_{i}", t), dtype=np.float64)
    else:
        t = dt * np.arange(T, dtype=np.float64)
    if v is not None:
        if v.dtype.kind not in "fiu":
            raise DemonstrationError(f"{where}: velocities_{i} must be numeric, got {v.dtype}")
        v = v.astype(np.float64)
        if v.ndim == 1:
            v = v[:, None]
        if v.shape != x.shape:
            raise DemonstrationError(
                f"{where}: velocities_{i} has shape {v.shape} but positions_{i} has {x.shape}"
            )
    return t, x, v


def _file_goal(p: Path, extra: dict[str, np.ndarray], d: int) -> np.ndarray | None:
    if "goal" not in extra:
        return None
    file_goal = extra["goal"]
    if file_goal.dtype.kind not in "fiu":
        raise DemonstrationError(f"{p}: 'goal' must be numeric")
    if file_goal.reshape(-1).shape != (d,):
        raise DemonstrationError(f"{p}: 'goal' has shape {file_goal.shape}, expected ({d},)")
    if not np.all(np.isfinite(file_goal)):
        raise DemonstrationError(f"{p}: 'goal' contains NaN or Inf")
    return file_goal.reshape(-1).astype(np.float64)


def parse_npz(p: Path, arrays: dict[str, np.ndarray], dt: float | None, max_demos: int) -> NpzData:
    """The demonstrations' arrays in the members ``arrays`` of the archive ``p``; ``dt`` (else a
    stored ``dt``) gives the times when there are no ``times_i``."""
    groups = _groups(p, arrays, max_demos)
    extra = {k: arrays[k] for k in ("goal", "labels", "dt") if k in arrays}
    n = len(groups["positions"])
    labels = _labels(p, extra, n)
    dt_f = 0.0
    if not groups["times"]:
        if dt is not None:
            dt_f = check_dt(dt)
        elif "dt" in extra:
            dt_f = _npz_scalar_dt(p, extra["dt"])
        else:
            raise DemonstrationError(f"{p}: no times_i arrays and no 'dt', so dt must be given")
    out = NpzData(labels, [], [], [], None)
    for i in range(n):
        t, x, v = _demo_arrays(
            f"{p}: demonstration {i} ({labels[i]!r})",
            i,
            groups["positions"][i],
            groups["times"].get(i),
            groups["velocities"].get(i),
            dt_f,
        )
        out.times.append(t)
        out.positions.append(x)
        out.velocities.append(v)
    out.goal = _file_goal(p, extra, out.positions[0].shape[1])
    return out
