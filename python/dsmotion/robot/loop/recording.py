"""The recording of a run: the ``.dsrec`` format, its reader, the events and the row buffer.

A run records one row of :data:`COLUMNS` (float64) per tick.  :class:`RowViews` holds the
row of the current tick and the named views into it that the steps of a tick write (the data
flow of the loop: the sensors fill ``q``/``qd``, the controller ``x``, the task velocity and
``qd_ik``, the robot side ``qd_lp``/``qd_cmd``, the servo ``q_des``/``tau``).
:class:`RunRecord` collects the rows in chunks of ``flush_every`` (handed to the
:class:`Recorder` between ticks), the events, and survives a failing disk (the run goes on in
memory, a ``recording_error`` event says so).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dsmotion._json import json_default as _json_default
from dsmotion.errors import InvalidInputError, InvalidParameterError, ModelFileError
from dsmotion.robot._extras import pin
from dsmotion.robot.limits import limit_statistics

__all__ = [
    "COLUMNS",
    "FLAG_CONTACT",
    "FLAG_DELAYED",
    "FLAG_DROPPED",
    "FLAG_LATE",
    "FLAG_STOPPING",
    "Recorder",
    "Recording",
    "RowViews",
    "RunRecord",
    "column_slice",
    "load_recording",
    "run_statistics",
    "timing_summary",
]

#: Flag bits of the ``flags`` column.
FLAG_DROPPED = 1  # the command was lost (fault injection); the robot reused the previous one
FLAG_LATE = 2  # deadline miss: the command was ready too late and was not used
FLAG_DELAYED = 4  # a delay was injected in this tick
FLAG_STOPPING = 8  # the arm is being stopped (ramp to zero)
FLAG_CONTACT = 16  # MuJoCo reported a contact in the state the sensors read


def _block(name: str, n: int) -> list[str]:
    return [f"{name}{i + 1}" for i in range(n)] if n > 1 else [name]


#: Columns of a recording, in order (float64 each).
COLUMNS: tuple[str, ...] = tuple(
    ["t"]
    + _block(
        "q", 7
    )  # measured joint positions [rad] (with sensor noise, as the controller saw them)
    + _block("qd", 7)  # measured joint velocities [rad/s]
    + ["x", "y", "z"]  # TCP position [m]
    + [
        "vx",
        "vy",
        "vz",
        "wx",
        "wy",
        "wz",
    ]  # task velocity: DS linear velocity (scaled) and orientation hold
    + _block("qd_ik", 7)  # IK output: the commanded joint velocity
    + _block("qd_lp", 7)  # after the low-pass filter
    + _block("qd_cmd", 7)  # after the rate limiter: what the robot executes
    + _block("q_des", 7)  # servo reference position
    + _block("tau", 7)  # actuator torques [N m]
    + ["ox", "oy", "oz"]  # orientation error log(R_d Rᵀ) [rad]
    + ["lateness_us", "controller_us", "smoothing_us", "physics_us", "flags"]
)
_C = {name: i for i, name in enumerate(COLUMNS)}
_MAGIC = b"DSMREC01"


def column_slice(name: str, n: int = 7) -> slice:
    """The columns ``name1..name<n>`` (or the single column ``name`` for n = 1) as a slice."""
    i = _C[f"{name}1"] if n > 1 else _C[name]
    return slice(i, i + n)


class Recorder:
    r"""Streams a run to disk so that an interrupted run keeps what it recorded.

    File layout (``.dsrec``)::

        8 bytes   magic  b"DSMREC01"
        4 bytes   header length H, little-endian uint32
        H bytes   header, UTF-8 JSON: {"columns": [...], "dtype": "<f8", "n_columns": C,
                  "dt": ..., "metadata": {...}}
        then      rows of C little-endian float64 values, appended in chunks of ``flush_every``
                  rows; each chunk is written and flushed between ticks

    Events (start, stops, misses in a row, end, with the tick and the reason) go to the sidecar
    ``<file>.events.jsonl``, one JSON object a line, written and flushed when they happen.  A run
    killed mid-way leaves a valid file with every completed chunk; :func:`load_recording` drops a
    trailing partial row.
    """

    def __init__(
        self,
        path: Any,
        columns: tuple[str, ...] = COLUMNS,
        dt: float = 0.001,
        metadata: dict | None = None,
    ) -> None:
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f = open(self.path, "wb")
            self._ev = open(self.events_path(self.path), "w", encoding="utf-8")
        except OSError as e:
            raise InvalidParameterError(
                f"invalid parameter `record`: cannot write {str(self.path)!r} ({e})"
            ) from None
        header = {
            "columns": list(columns),
            "dtype": "<f8",
            "n_columns": len(columns),
            "dt": dt,
            "metadata": metadata or {},
        }
        hb = json.dumps(header, default=_json_default).encode("utf-8")
        self._f.write(_MAGIC + len(hb).to_bytes(4, "little") + hb)
        self._f.flush()
        self.n_rows = 0
        self.n_columns = len(columns)

    @staticmethod
    def events_path(path: Any) -> Path:
        p = Path(path)
        return p.with_name(p.name + ".events.jsonl")

    def write_rows(self, rows: np.ndarray) -> None:
        """Append rows (n, C) and flush."""
        a = np.ascontiguousarray(rows, dtype="<f8")
        self._f.write(memoryview(a).cast("B"))
        self._f.flush()
        self.n_rows += a.shape[0]

    def event(self, ev: dict[str, Any]) -> None:
        """Append one event and flush."""
        self._ev.write(json.dumps(ev, default=_json_default) + "\n")
        self._ev.flush()

    def close(self) -> None:
        for f in (self._f, self._ev):
            try:
                f.flush()
                os.fsync(f.fileno())
            except (OSError, ValueError):
                pass
            f.close()


@dataclass
class Recording:
    """A recorded run: ``data`` (T, C) with ``columns``; named blocks as properties."""

    data: np.ndarray
    columns: tuple[str, ...] = COLUMNS
    header: dict[str, Any] = field(default_factory=dict)
    events: list[dict[str, Any]] = field(default_factory=list)
    truncated: bool = False

    def col(self, name: str) -> np.ndarray:
        """One column by name."""
        try:
            return self.data[:, self.columns.index(name)]
        except ValueError:
            raise InvalidInputError(
                f"no column {name!r}; columns: {', '.join(self.columns)}"
            ) from None

    def block(self, name: str, n: int = 7) -> np.ndarray:
        """Columns ``name1..name<n>`` as (T, n)."""
        i = self.columns.index(f"{name}1")
        return self.data[:, i : i + n]

    def __len__(self) -> int:
        return int(self.data.shape[0])

    t = property(lambda self: self.col("t"))
    q = property(lambda self: self.block("q"))
    qd = property(lambda self: self.block("qd"))
    qd_ik = property(lambda self: self.block("qd_ik"))
    qd_lp = property(lambda self: self.block("qd_lp"))
    qd_cmd = property(lambda self: self.block("qd_cmd"))
    q_des = property(lambda self: self.block("q_des"))
    tau = property(lambda self: self.block("tau"))
    flags = property(lambda self: self.col("flags").astype(np.int64))

    @property
    def tcp(self) -> np.ndarray:
        """TCP positions (T, 3)."""
        i = self.columns.index("x")
        return self.data[:, i : i + 3]

    @property
    def task_velocity(self) -> np.ndarray:
        """(T, 6): DS linear velocity and orientation-hold angular velocity."""
        i = self.columns.index("vx")
        return self.data[:, i : i + 6]

    @property
    def orientation_error(self) -> np.ndarray:
        """log(R_d Rᵀ) (T, 3)."""
        i = self.columns.index("ox")
        return self.data[:, i : i + 3]

    def tcp_rotations(self) -> np.ndarray:
        """TCP rotation matrices (T, 3, 3), R = exp(o)ᵀ R_d, from the recorded orientation error
        o = log(R_d Rᵀ) and the held orientation R_d of the header (``metadata.R_desired``)."""
        Rd = np.asarray(
            self.header.get("metadata", {}).get("R_desired", np.eye(3)), dtype=float
        ).reshape(3, 3)
        O = self.orientation_error
        out = np.empty((len(O), 3, 3))
        for i, o in enumerate(O):
            out[i] = pin.exp3(o).T @ Rd
        return out

    def timing(self) -> dict[str, float]:
        """:func:`timing_summary` of the recorded ticks."""
        return timing_summary(
            self.data[:, _C["lateness_us"]],
            self.data[:, _C["controller_us"]],
            self.data[:, _C["smoothing_us"]],
            self.data[:, _C["physics_us"]],
            self.flags,
            budget_us=1e6 * float(self.header.get("metadata", {}).get("budget", 1e-3)),
        )

    def to_csv(self, path: Any) -> None:
        """Write the rows as CSV with a header line of column names."""
        np.savetxt(
            path, self.data, delimiter=",", header=",".join(self.columns), comments="", fmt="%.10g"
        )


def load_recording(path: Any) -> Recording:
    """Read a ``.dsrec`` file (and its events sidecar if present).

    Raises
    ------
    ModelFileError
        Missing file, wrong magic, or an unreadable header.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise ModelFileError(f"cannot read recording {str(p)!r}: {e}") from None
    if raw[:8] != _MAGIC or len(raw) < 12:
        raise ModelFileError(f"{str(p)!r} is not a dsmotion recording (bad magic)")
    hl = int.from_bytes(raw[8:12], "little")
    try:
        header = json.loads(raw[12 : 12 + hl].decode("utf-8"))
        cols = tuple(header["columns"])
    except (ValueError, KeyError, UnicodeDecodeError) as e:
        raise ModelFileError(f"{str(p)!r}: unreadable header ({e})") from None
    body = raw[12 + hl :]
    rb = 8 * len(cols)
    n = len(body) // rb
    data = np.frombuffer(body[: n * rb], dtype="<f8").reshape(n, len(cols)).copy()
    events: list[dict[str, Any]] = []
    ep = Recorder.events_path(p)
    if ep.is_file():
        for line in ep.read_text(encoding="utf-8").splitlines():
            line = line.strip()
            if line:
                try:
                    events.append(json.loads(line))
                except ValueError:
                    break  # a partially written last line
    return Recording(
        data=data, columns=cols, header=header, events=events, truncated=len(body) % rb != 0
    )


def timing_summary(
    lateness_us: Any,
    controller_us: Any,
    smoothing_us: Any,
    physics_us: Any,
    flags: Any = None,
    budget_us: float = 1000.0,
) -> dict[str, float]:
    """Median / p99 / max of the per-tick times [µs] and the deadline-miss counts.

    ``compute`` = controller + smoothing (everything but the physics); ``total`` adds the physics.
    A deadline miss is a tick whose command was ready later than ``budget_us`` after its deadline
    (lateness + controller time).
    """
    L = np.asarray(lateness_us, float)
    C = np.asarray(controller_us, float)
    S = np.asarray(smoothing_us, float)
    P = np.asarray(physics_us, float)
    out: dict[str, float] = {"n_ticks": int(L.shape[0])}
    if L.shape[0] == 0:
        return out
    for name, a in (
        ("controller", C),
        ("smoothing", S),
        ("compute", C + S),
        ("physics", P),
        ("total", C + S + P),
        ("lateness", L),
    ):
        out[f"{name}_median_us"] = float(np.median(a))
        out[f"{name}_p99_us"] = float(np.percentile(a, 99))
        out[f"{name}_max_us"] = float(a.max())
    miss = (L + C) > budget_us
    out["deadline_misses"] = int(miss.sum())
    out["deadline_miss_fraction"] = float(miss.mean())
    if flags is not None:
        F = np.asarray(flags).astype(np.int64)
        out["late_commands"] = int(((F & FLAG_LATE) != 0).sum())
        out["dropped_commands"] = int(((F & FLAG_DROPPED) != 0).sum())
        out["delayed_ticks"] = int(((F & FLAG_DELAYED) != 0).sum())
    return out


def run_statistics(
    data: np.ndarray, dt: float, limits: Any, budget: float
) -> tuple[dict[str, Any], dict[str, Any]]:
    """:func:`timing_summary` and :func:`~dsmotion.robot.limits.limit_statistics` of recorded
    rows ``data`` (T, C) (``{"n_ticks": 0}`` each for no rows); ``budget`` [s]."""
    if not data.shape[0]:
        return {"n_ticks": 0}, {"n_ticks": 0}
    col = _C.__getitem__
    timing = timing_summary(
        data[:, col("lateness_us")],
        data[:, col("controller_us")],
        data[:, col("smoothing_us")],
        data[:, col("physics_us")],
        data[:, col("flags")],
        budget_us=budget * 1e6,
    )
    lims = limit_statistics(
        data[:, column_slice("qd_cmd")],
        dt,
        limits,
        positions=data[:, column_slice("q")],
        torques=data[:, column_slice("tau")],
    )
    return timing, lims


class RowViews:
    """The row of the current tick and the named views into it that the steps write.

    Attributes
    ----------
    row : ndarray (len(COLUMNS),)
    q, qd, qd_ik, qd_lp, qd_cmd, q_des, tau : ndarray (7,)
        Views of their columns.
    x, oerr : ndarray (3,)
        TCP position and orientation error.
    task, v3, w3 : ndarray (6,), (3,), (3,)
        The task velocity [v; ω] and its two halves.
    """

    def __init__(self) -> None:
        self.row = row = np.zeros(len(COLUMNS))
        self.q = row[column_slice("q")]
        self.qd = row[column_slice("qd")]
        self.x = row[_C["x"] : _C["x"] + 3]
        self.task = row[_C["vx"] : _C["vx"] + 6]
        self.v3 = self.task[:3]
        self.w3 = self.task[3:]
        self.qd_ik = row[column_slice("qd_ik")]
        self.qd_lp = row[column_slice("qd_lp")]
        self.qd_cmd = row[column_slice("qd_cmd")]
        self.q_des = row[column_slice("q_des")]
        self.tau = row[column_slice("tau")]
        self.oerr = row[_C["ox"] : _C["ox"] + 3]

    @staticmethod
    def index(name: str) -> int:
        """The index of a single column (``"t"``, ``"flags"``, the timing columns)."""
        return _C[name]


class RunRecord:
    """The rows and events of one run, in memory and (optionally) streamed to a :class:`Recorder`.

    Rows go into a buffer of ``chunk`` rows (:meth:`writer`); a full buffer is marked
    ``pending`` and handed over between ticks (:meth:`hand_over`, then :meth:`write`).  A
    recorder that fails (disk full, closed file) is closed and dropped (:meth:`drop_file`): the
    run goes on, in memory, and a ``recording_error`` event says so.

    Parameters
    ----------
    dt : float
        Tick length [s] (for the events' times).
    chunk : int
        Rows per chunk (``flush_every``).
    keep_in_memory : bool
        Keep every chunk (else the buffer is reused and only the file has the rows).
    recorder : Recorder or None
    """

    def __init__(
        self, dt: float, chunk: int, keep_in_memory: bool, recorder: Recorder | None
    ) -> None:
        self.dt = dt
        self.chunk = int(chunk)
        self.keep = bool(keep_in_memory)
        self.recorder = recorder
        self.buf = np.zeros((self.chunk, len(COLUMNS)))
        self._holder = [self.buf]
        self.chunks: list[np.ndarray] = []
        self.events: list[dict[str, Any]] = []
        self.rows = 0
        self.pending = False

    def writer(self, row: np.ndarray) -> Callable[[int], None]:
        """``put(k)``: store ``row`` as row k (hot path: no allocation)."""
        holder, chunk = self._holder, self.chunk

        def put(k: int) -> None:
            i = k % chunk
            holder[0][i] = row
            self.rows = k + 1
            if i == chunk - 1:
                self.pending = True

        return put

    def event(self, kind: str, detail: str = "", tick: int | None = None) -> None:
        """Record an event (at ``tick``, default: the rows so far), in memory and on disk."""
        k = self.rows if tick is None else tick
        ev = {"tick": int(k), "t": round(k * self.dt, 6), "event": kind, "detail": detail}
        self.events.append(ev)
        if self.recorder is not None:
            try:
                self.recorder.event(ev)
            except (OSError, ValueError) as e:  # the disk, not the arm: keep running, in memory
                self.drop_file(e)

    def drop_file(self, exc: BaseException) -> None:
        """The recording file failed: close it and go on in memory (a ``recording_error`` event)."""
        rec, self.recorder = self.recorder, None
        try:
            rec.close()
        except (OSError, ValueError):
            pass
        self.events.append(
            {
                "tick": int(self.rows),
                "t": round(self.rows * self.dt, 6),
                "event": "recording_error",
                "detail": f"{type(exc).__name__}: {exc}",
            }
        )

    def hand_over(self) -> np.ndarray:
        """Between ticks: take the full buffer (kept in memory if asked; a new one replaces it)."""
        self.pending = False
        full = self.buf
        if self.keep:
            self.chunks.append(full)
            self.buf = np.zeros_like(full)
            self._holder[0] = self.buf
        return full

    def write(self, rows: np.ndarray) -> None:
        """Append rows to the file, if there is one (exceptions propagate)."""
        if self.recorder is not None:
            self.recorder.write_rows(rows)

    def committed_row(self, j: int) -> np.ndarray:
        """Row ``j``, for j within the last two rows recorded."""
        c = self.chunk
        if j >= (self.rows // c) * c or not self.keep:
            return self.buf[j % c]  # current chunk, or a reused buffer not yet overwritten there
        return self.chunks[-1][j % c]

    def write_tail(self) -> None:
        """The partial last chunk, in memory and to the file (a failing file is dropped)."""
        i = self.rows % self.chunk
        if i:
            part = self.buf[:i].copy()
            if self.keep:
                self.chunks.append(part)
            if self.recorder is not None:
                try:
                    self.recorder.write_rows(part)
                except (OSError, ValueError) as e:
                    self.drop_file(e)

    def data(self) -> np.ndarray:
        """Every row kept in memory (T, C)."""
        return np.concatenate(self.chunks, axis=0) if self.chunks else np.zeros((0, len(COLUMNS)))

    def close_interrupted(self) -> None:
        """An interrupted run: write the partial chunk to the file and close it."""
        i = self.rows % self.chunk
        if self.recorder is not None:
            if i:
                self.recorder.write_rows(self.buf[:i])
            self.recorder.close()
            self.recorder = None

    def close(self) -> None:
        """Close the file (flushed and synced)."""
        if self.recorder is not None:
            self.recorder.close()
