"""What every part of the LASA benchmark shares: its constants, JSON conversion, atomic files and
the text of numbers and errors."""

from __future__ import annotations

import datetime as _dt
import json
import math
import re
from pathlib import Path
from typing import Any

from dsmotion._files import atomic_write_text as _files_atomic_write_text
from dsmotion._json import jsonable
from dsmotion.metrics import METRIC_NAMES

__all__ = [
    "BETTER",
    "ENTRY_NUMBERS",
    "PARTIAL_SCHEMA",
    "PROTOCOLS",
    "SCHEMA_NAME",
    "SCHEMA_VERSION",
    "atomic_write_json",
    "atomic_write_text",
    "error_text",
    "format_value",
    "job_stem",
    "jsonable",
    "now_iso",
]

SCHEMA_NAME = "dsmotion-lasa-results"
SCHEMA_VERSION = 1
PARTIAL_SCHEMA = "dsmotion-lasa-partial"

#: Train/test demonstration indices of each protocol (LASA shapes have 7 demonstrations).
PROTOCOLS: dict[str, tuple[tuple[int, ...], tuple[int, ...]]] = {
    "all": (tuple(range(7)), tuple(range(7))),
    "split": ((0, 1, 2, 3), (4, 5, 6)),
}
#: The numbers of every results entry, in order: the metrics, then training time and query latency.
ENTRY_NUMBERS: tuple[str, ...] = (*METRIC_NAMES, "train_seconds", "query_us")

#: Which direction is better, for the summary's marks: +1 higher is better, -1 lower is better.
BETTER: dict[str, int] = {
    "cosine_similarity": +1,
    "cumulative_error": -1,
    "seds_error": -1,
    "swept_error_area": -1,
    "vrmse": -1,
    "dtw": -1,
    "endpoint_error": -1,
    "convergence_rate": +1,
    "train_seconds": -1,
    "query_us": -1,
}


def now_iso() -> str:
    """The local time, to the second, with its UTC offset (ISO 8601)."""
    return _dt.datetime.now(_dt.timezone.utc).astimezone().isoformat(timespec="seconds")


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically, creating the parent folders."""
    path.parent.mkdir(parents=True, exist_ok=True)
    _files_atomic_write_text(path, text)


def atomic_write_json(path: Path, obj: Any) -> None:
    """Write :func:`jsonable` ``(obj)`` to ``path`` atomically (indented, no NaN)."""
    text = json.dumps(jsonable(obj), indent=2, sort_keys=False, allow_nan=False)
    atomic_write_text(path, text + "\n")


_UNSAFE = re.compile(r"[^A-Za-z0-9._=,+\[\]-]")


def job_stem(shape: str, method: str, protocol: str) -> str:
    """The file name (without ``.json``) of one job's partial and model files; characters that do
    not belong in a file name (a sweep variant's label may hold any) become ``_``."""
    return f"{shape}__{_UNSAFE.sub('_', method)}__{protocol}"


def error_text(exc: BaseException) -> str:
    """``"<ExceptionType>: <first line of the message>"``."""
    msg = str(exc).strip().splitlines()
    first = msg[0] if msg else ""
    return f"{type(exc).__name__}: {first}" if first else type(exc).__name__


def format_value(name: str, value: Any) -> str:
    """The text of one number in tables (CLI, summary.md, the demo report): 4 significant digits,
    ``—`` for null."""
    if value is None:
        return "—"
    try:
        v = float(value)
    except (TypeError, ValueError):
        return str(value)
    if not math.isfinite(v):
        return "—"
    if name in ("cosine_similarity", "convergence_rate", "seds_error"):
        return f"{v:.4f}"
    if v != 0 and (abs(v) >= 1e5 or abs(v) < 1e-3):
        return f"{v:.3e}"
    return f"{v:.4g}"
