"""JSON-ready copies of results, metadata and options, shared by every module that writes JSON
(benchmark results, model-file metadata, the learners' training summaries), and the ``default``
hook of :func:`json.dumps` for the robot's recordings and experiment files."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["json_default", "jsonable"]


def jsonable(x: Any) -> Any:
    """A JSON-ready copy: NumPy scalars and arrays to Python, non-finite floats to None, tuples to
    lists, keys to str, anything else to ``str``."""
    if x is None or isinstance(x, (bool, str)):
        return x
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        f = float(x)
        return f if math.isfinite(f) else None
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, Mapping):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple, set, frozenset)):
        items = sorted(x, key=str) if isinstance(x, (set, frozenset)) else x
        return [jsonable(v) for v in items]
    if isinstance(x, os.PathLike):
        return os.fspath(x)
    return str(x)


def json_default(o: Any) -> Any:
    """The ``default`` of :func:`json.dumps`: NumPy arrays to lists, NumPy scalars to Python,
    paths to str; anything else raises TypeError (as ``json.dumps`` itself would)."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, os.PathLike):
        return os.fspath(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
