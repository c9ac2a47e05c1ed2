"""One LASA benchmark job: fit one method on one shape under one protocol, evaluate, time.

:func:`run_job` runs anywhere (this process, a local worker process, a Dask or Ray worker on
another machine): it reads only the LASA data and returns everything, the trained model's file
included, in one record; :func:`store_record` writes the model and the partial file in the process
that drives the run, so a cluster's workers need no shared folder.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import tempfile
import time
import traceback
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dsmotion.bench.common import (
    ENTRY_NUMBERS,
    PARTIAL_SCHEMA,
    PROTOCOLS,
    SCHEMA_VERSION,
    atomic_write_json,
    atomic_write_text,
    error_text,
    job_stem,
    jsonable,
    now_iso,
)
from dsmotion.errors import InvalidInputError, InvalidParameterError
from dsmotion.metrics import METRIC_NAMES

__all__ = [
    "Job",
    "failure_record",
    "learner_metadata",
    "limit_threads",
    "load_shape",
    "measure_query_us",
    "read_partial",
    "run_job",
    "store_record",
]


@dataclass(frozen=True)
class Job:
    """Everything one job needs, picklable (it travels to the workers)."""

    shape: str
    method: str  #: the name in results.json: a registered method, or a sweep variant's label
    protocol: str
    module: str
    attribute: str
    defaults: dict[str, Any]
    options: dict[str, Any]
    n_starts: int
    metrics: tuple[str, ...]
    seed: int
    train_points: int | None
    query_calls: int
    out_dir: str
    lasa_folder: str | None
    key: str
    learner: str = ""  #: the registered method (default: ``method``)
    #: Return the reproductions of the test demonstrations in the record (``"reproductions"``,
    #: not written to the partial file), for the shape's figure to reuse.
    keep_reproductions: bool = False

    @property
    def stem(self) -> str:
        return job_stem(self.shape, self.method, self.protocol)

    @property
    def registered(self) -> str:
        return self.learner or self.method


# --------------------------------------------------------------------------
# query latency
# --------------------------------------------------------------------------
def measure_query_us(
    model: Any, points: Any, calls: int = 2000, block: int = 20, warmup: int = 50
) -> float:
    """Median single-point latency of ``model.velocity(x)``, in microseconds.

    ``calls`` calls are made on the points in turn (each a contiguous float64 (d,) array, prepared
    beforehand), timed in blocks of ``block`` consecutive calls with :func:`time.perf_counter_ns`;
    the result is the median over blocks of (block time / ``block``), which removes the timer's own
    cost from each call and is robust to the odd interruption.

    Parameters
    ----------
    model : DynamicalSystem
    points : array_like, shape (n, d)
    calls, block, warmup : int

    Returns
    -------
    float
        µs per call.
    """
    P = np.ascontiguousarray(np.asarray(points, dtype=np.float64))
    if P.ndim != 2 or P.shape[0] == 0:
        raise InvalidInputError(f"points must be a non-empty (n, d) array, got shape {P.shape}")
    if isinstance(calls, bool) or not isinstance(calls, int) or calls < 1:
        raise InvalidInputError(f"calls must be an int >= 1, got {calls!r}")
    block = max(1, min(int(block), calls))
    pts = [np.ascontiguousarray(p) for p in P[: min(P.shape[0], 512)]]
    n = len(pts)
    f = model.velocity
    for i in range(warmup):
        f(pts[i % n])
    per_call = []
    k = 0
    for _ in range(max(1, calls // block)):
        t0 = time.perf_counter_ns()
        for _ in range(block):
            f(pts[k % n])
            k += 1
        per_call.append((time.perf_counter_ns() - t0) / block)
    return float(statistics.median(per_call)) / 1000.0


# --------------------------------------------------------------------------
# in the worker
# --------------------------------------------------------------------------
def ensure_registered(job: Job) -> None:
    """Make the method known in this process as in the parent (learners registered at run time by
    the caller are not registered in a freshly spawned worker)."""
    from dsmotion import learners as registry

    try:
        info = registry.method_info(job.registered)
    except InvalidParameterError:
        info = None
    if info is None or (info.module, info.attribute, info.defaults) != (
        job.module,
        job.attribute,
        job.defaults,
    ):
        registry.register(job.registered, job.module, job.attribute, job.defaults)


def limit_threads() -> None:
    """One BLAS thread and one thread per compiled SEDS objective call in each worker: the pool
    already uses the cores (``$DSMOTION_SEDS_KERNEL_THREADS``, unless it is set already)."""
    from dsmotion.learners.seds.features import KERNEL_THREADS_ENV

    os.environ.setdefault(KERNEL_THREADS_ENV, "1")
    try:  # optional
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except Exception:
        pass


def load_shape(shape: str, folder: str | None) -> Any:
    """The 7 demonstrations of one LASA shape."""
    from dsmotion.data import load_lasa

    return load_lasa(shape, folder=folder)


def _evaluate(
    model: Any, test: Any, job: Job, warnings_out: list[str], reps: list[Any] | None = None
) -> dict[str, float | None]:
    from dsmotion.metrics import evaluate

    values: dict[str, float | None] = {m: None for m in METRIC_NAMES}
    try:
        with np.errstate(all="ignore"):
            got = evaluate(
                model,
                test,
                list(job.metrics),
                n_starts=job.n_starts,
                seed=job.seed,
                reproductions=reps,
            )
    except Exception:
        if reps is not None:
            reps.clear()
        got = {}
        for name in job.metrics:  # one at a time: keep the metrics that do work
            try:
                with np.errstate(all="ignore"):
                    got.update(evaluate(model, test, [name], n_starts=job.n_starts, seed=job.seed))
            except Exception as exc:
                warnings_out.append(f"{name}: {error_text(exc)}")
    for name, v in got.items():
        fv = float(v)
        if math.isfinite(fv):
            values[name] = fv
        else:
            warnings_out.append(f"{name} is not finite ({fv})")
    return values


def learner_metadata(learner: Any) -> Any:
    """The learner's training metadata as JSON-able data, or None.

    A :class:`dsmotion.learners._base.Learner` says it itself (``training_metadata()``); for
    another learner the ``metadata_`` attribute is read (a mapping, or a method returning one).
    """
    method = getattr(learner, "training_metadata", None)
    if callable(method):
        try:
            meta = method()
        except Exception:
            return None
    else:
        meta = getattr(learner, "metadata_", None)
        if callable(meta):
            try:
                meta = meta()
            except Exception:
                return None
    return jsonable(meta) if isinstance(meta, Mapping) else None


def _record(job: Job, entry: dict[str, Any], **facts: Any) -> dict[str, Any]:
    record = {
        "schema": PARTIAL_SCHEMA,
        "version": SCHEMA_VERSION,
        "key": job.key,
        "shape": job.shape,
        "method": job.method,
        "protocol": job.protocol,
        "finished": now_iso(),
        "job_seconds": None,
        "cpu_seconds": None,
        "pid": None,
        "entry": entry,
        "learner_metadata": None,
        "traceback": None,
    }
    record.update(facts)
    return record


def _blank_entry() -> dict[str, Any]:
    entry: dict[str, Any] = {name: None for name in ENTRY_NUMBERS}
    entry.update(error=None, model=None)
    return entry


def run_job(job: Job) -> dict[str, Any]:
    """Train, evaluate, time one (shape, method, protocol) and return its record.

    Never raises for a failure of the method: the error goes into the record. The trained model's
    file is in the record's ``"model_file"`` (text) for :func:`store_record` to write.
    """
    entry = _blank_entry()
    warnings_out: list[str] = []
    tb = None
    t_job, cpu_job = time.perf_counter(), time.process_time()
    caught: list[warnings.WarningMessage] = []
    reps: list[Any] | None = [] if job.keep_reproductions else None
    try:
        with warnings.catch_warnings(record=True) as caught_now:
            warnings.simplefilter("always")
            try:
                model_file = _job_body(job, entry, warnings_out, reps)
            finally:
                caught = list(caught_now)
    except Exception as exc:
        entry["error"] = error_text(exc)
        for name in (*METRIC_NAMES, "query_us"):
            entry[name] = None
        model_file = None
        tb = traceback.format_exc(limit=20)
    learner_meta = entry.pop("_learner_meta", None)
    seen: set[str] = set()
    for w in caught:  # the learner's and the metrics' warnings, once each
        text = f"{w.category.__name__}: {' '.join(str(w.message).split())}"
        if text not in seen and len(seen) < 8:
            seen.add(text)
            warnings_out.append(text)
    if warnings_out:
        entry["warnings"] = warnings_out
    record = _record(
        job,
        entry,
        job_seconds=time.perf_counter() - t_job,
        cpu_seconds=time.process_time() - cpu_job,
        pid=os.getpid(),
        learner_metadata=learner_meta,
        traceback=tb,
    )
    record = jsonable(record)
    record["model_file"] = model_file
    if reps and model_file is not None:
        record["reproductions"] = reps
    return record


def _train_test(job: Job) -> tuple[Any, Any, Any]:
    from dsmotion.data import resample

    demos = load_shape(job.shape, job.lasa_folder)
    train_idx, test_idx = PROTOCOLS[job.protocol]
    needed = max(max(train_idx), max(test_idx)) + 1
    if demos.n_demos < needed:
        raise InvalidInputError(
            f"protocol {job.protocol!r} needs {needed} demonstrations, "
            f"shape {job.shape!r} has {demos.n_demos}"
        )
    train, test = demos.split(list(train_idx), list(test_idx))
    if job.train_points is not None:
        train = resample(train, job.train_points, mode="time")
    return demos, train, test


def _job_body(
    job: Job, entry: dict[str, Any], warnings_out: list[str], reps: list[Any] | None = None
) -> str | None:
    """The work of :func:`run_job`: fills ``entry`` (and ``entry["_learner_meta"]``) and ``reps``
    (the reproductions, when computed and asked for), returns the model file's text; raises on a
    failure of the method."""
    from dsmotion.learners import make_learner

    ensure_registered(job)
    demos, train, test = _train_test(job)
    learner = make_learner(job.registered, **job.options)
    t0 = time.perf_counter()
    model = learner.fit(train)
    entry["train_seconds"] = time.perf_counter() - t0
    entry["_learner_meta"] = learner_metadata(learner)
    if not callable(getattr(model, "velocity_batch", None)) or not callable(
        getattr(model, "velocity", None)
    ):
        raise InvalidParameterError(
            f"the {job.method!r} learner's fit returned {type(model).__name__}, "
            "not a dynamical system"
        )
    entry.update(_evaluate(model, test, job, warnings_out, reps))
    try:
        X, _ = test.stacked()
        entry["query_us"] = measure_query_us(model, X, calls=job.query_calls)
    except Exception as exc:
        warnings_out.append(f"query_us: {error_text(exc)}")
    return _model_file(job, model, demos, entry, warnings_out)


def _model_metadata(job: Job, demos: Any, entry: Mapping[str, Any]) -> dict[str, Any]:
    from dsmotion import __version__

    train_idx, test_idx = PROTOCOLS[job.protocol]
    meta = {
        "method": job.method,
        "options": jsonable({**job.defaults, **job.options}),
        "data": f"lasa:{job.shape}",
        "protocol": job.protocol,
        "train_demos": list(train_idx),
        "test_demos": list(test_idx),
        "train_points": job.train_points,
        "train_seconds": entry["train_seconds"],
        "created": now_iso(),
        "dsmotion_version": __version__,
        "bounds": jsonable(np.array(demos.bounding_box())),
        "units": "mm",
    }
    if job.registered != job.method:  # a sweep variant: its label, and the method it runs
        meta.update(method=job.registered, variant=job.method)
    return meta


def _model_file(
    job: Job, model: Any, demos: Any, entry: dict[str, Any], warnings_out: list[str]
) -> str | None:
    """The model's file (saved into a scratch folder and read back), or None with a warning."""
    save = getattr(model, "save", None)
    if not callable(save):
        warnings_out.append(f"model not saved: {type(model).__name__} has no save()")
        return None
    meta = _model_metadata(job, demos, entry)
    if entry.get("_learner_meta") is not None:
        meta["learner"] = entry["_learner_meta"]
    with tempfile.TemporaryDirectory(prefix="dsmotion-bench-") as tmp:
        path = str(Path(tmp) / "model.json")
        try:
            save(path, metadata=meta)
        except Exception as exc:
            try:  # the learner's metadata may be what the model file cannot take
                meta.pop("learner", None)
                save(path, metadata=meta)
                warnings_out.append(f"learner metadata not saved: {error_text(exc)}")
            except Exception as exc2:
                warnings_out.append(f"model not saved: {error_text(exc2)}")
                return None
        return Path(path).read_text(encoding="utf-8")


# --------------------------------------------------------------------------
# in the driving process
# --------------------------------------------------------------------------
def failure_record(job: Job, message: str) -> dict[str, Any]:
    """The record of a job that produced none (its worker died, or the cluster lost it)."""
    entry = _blank_entry()
    entry["error"] = message
    return _record(job, entry)


def store_record(job: Job, record: dict[str, Any]) -> dict[str, Any]:
    """Write a finished job's model file and partial file (atomically) into its output folder.

    Returns the record without the model's text, as the partial file holds it (the
    reproductions, if any, stay in the returned record only).
    """
    out = Path(job.out_dir)
    record = dict(record)
    text = record.pop("model_file", None)
    reps = record.pop("reproductions", None)
    if text is not None:
        rel = f"models/{job.stem}.json"
        try:
            atomic_write_text(out / rel, text)
            record["entry"] = {**record["entry"], "model": rel}
        except OSError as exc:
            notes = [*record["entry"].get("warnings", []), f"model not saved: {error_text(exc)}"]
            record["entry"] = {**record["entry"], "warnings": notes}
    try:
        atomic_write_json(out / "partial" / f"{job.stem}.json", record)
    except OSError:
        pass  # the record still goes into results.json; the job is recomputed next time
    if reps is not None:
        record["reproductions"] = reps
    return record


def read_partial(path: Path, key: str) -> dict[str, Any] | None:
    """A finished job's record from an earlier run with the same configuration, or None."""
    try:
        rec = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None  # unreadable -> recompute
    if not isinstance(rec, dict) or rec.get("schema") != PARTIAL_SCHEMA or rec.get("key") != key:
        return None
    if not isinstance(rec.get("entry"), dict):
        return None
    return rec
