"""Running benchmark jobs: a local process pool (the default), or a Dask or Ray cluster through
joblib's backends.

* ``backend="local"``: a :class:`concurrent.futures.ProcessPoolExecutor` (``forkserver`` start
  method where available, else ``spawn``); ``workers=1`` runs the jobs in this process. A worker
  process that dies takes only its own job with it: the jobs it shared the pool with are rerun one
  process each, and the one that still kills its process is recorded as failed.
* ``backend="dask"``: :func:`joblib.parallel_config` with joblib's ``"dask"`` backend, on a
  ``distributed.Client`` connected to ``scheduler`` (an address such as ``tcp://host:8786``), or,
  without one, on a ``distributed.LocalCluster`` started for the run.
* ``backend="ray"``: ``ray.util.joblib.register_ray()`` and joblib's ``"ray"`` backend, on the Ray
  cluster at ``scheduler`` (``ray.init(address=...)``; default: the ``RAY_ADDRESS`` cluster, else
  a local one).

Whatever the backend, every finished job is handed to the driving process as it comes back (Ray:
in rounds), which writes its model and partial file there (:func:`dsmotion.bench.job.store_record`):
the results, and what a rerun reuses, do not depend on the backend. A job whose call fails on the
cluster is retried alone, then recorded as failed; a cluster that runs no job at all raises
:class:`~dsmotion.errors.DsmotionError` (nothing is recorded, so a rerun tries again).

Known limitation: a job that kills its Dask worker process (a crash in native code, out of memory)
is retried by Dask on other workers and then marked failed by the scheduler, but joblib's dask
backend does not report that failure and waits forever (seen with joblib 1.6 and distributed
2026.11, with a plain ``joblib.Parallel`` too). Interrupt such a run (the finished jobs are kept in
``partial/``) and rerun with the local backend, which charges a crash to its job.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from dsmotion.bench.common import error_text
from dsmotion.bench.job import Job, failure_record, limit_threads, run_job, store_record
from dsmotion.bench.schedule import longest_first
from dsmotion.errors import DsmotionError, InvalidParameterError

__all__ = ["BACKENDS", "check_backend", "execute"]

#: The ways of running jobs.
BACKENDS: tuple[str, ...] = ("local", "dask", "ray")

Deliver = Callable[[Job, dict[str, Any]], None]
_DIED = "worker process died while running this job (a crash in native code, or out of memory)"


def check_backend(backend: Any, scheduler: Any) -> tuple[str, str | None]:
    """Validated ``(backend, scheduler)``.

    Raises
    ------
    InvalidParameterError
        An unknown backend, a scheduler for the local pool, or a backend whose package is missing
        (the message names the extra to install).
    """
    if backend not in BACKENDS:
        raise InvalidParameterError(
            f"invalid parameter `backend`: {backend!r} (must be one of {', '.join(BACKENDS)})"
        )
    if scheduler is not None and not (isinstance(scheduler, str) and scheduler.strip()):
        raise InvalidParameterError(
            f"invalid parameter `scheduler`: {scheduler!r} (must be an address string)"
        )
    if backend == "local" and scheduler is not None:
        raise InvalidParameterError(
            f"invalid parameter `scheduler`: {scheduler!r} (only the dask and ray backends "
            "connect to a scheduler)"
        )
    needed = {"dask": "distributed", "ray": "ray"}.get(backend)
    if needed is not None:
        try:
            __import__(needed)
        except ImportError:
            raise InvalidParameterError(
                f"invalid parameter `backend`: {backend!r} needs the {needed!r} package "
                "(pip install 'dsmotion[cluster]')"
            ) from None
    return backend, scheduler


def execute(
    jobs: Sequence[Job],
    on_done: Deliver,
    *,
    workers: int,
    backend: str = "local",
    scheduler: str | None = None,
    ordered: bool = False,
) -> None:
    """Run ``jobs``; store each finished one and pass its record to ``on_done(job, record)``.

    ``workers`` is the number of processes of the local pool, or the number of jobs a cluster
    runs at once (``-1``: as many as it has cores). The jobs are handed out longest first
    (:func:`dsmotion.bench.schedule.longest_first`), so the workers finish close together, or
    in the order given when ``ordered`` (e.g. :func:`dsmotion.bench.schedule.figures_first`).
    """
    if not jobs:
        return
    jobs = list(jobs) if ordered else longest_first(jobs)

    def deliver(job: Job, record: dict[str, Any]) -> None:
        on_done(job, store_record(job, record))

    if backend == "local":
        _execute_local(list(jobs), workers, deliver)
    else:
        _execute_joblib(list(jobs), workers, backend, scheduler, deliver)


# --------------------------------------------------------------------------
# the local process pool
# --------------------------------------------------------------------------
#: What the ``forkserver`` imports before it forks the first worker: the benchmark and the
#: learner registry.  (SciPy's signal module, which takes 0.6-1.6 s to import, was here; the
#: package no longer uses it: :func:`dsmotion.data.velocity.savgol_filter_array`.)
PRELOAD: tuple[str, ...] = ("dsmotion.bench.job", "dsmotion.learners")


def mp_context(preload: Sequence[str] = ()) -> Any:
    """``forkserver`` where the platform has it (a clean single-threaded server process that has
    imported the benchmark once, so each worker starts in milliseconds and no worker inherits this
    process's threads, e.g. the progress bar's), else ``spawn``. The server imports
    :data:`PRELOAD` and ``preload`` (e.g. the jobs' learner modules) once, for every worker."""
    if "forkserver" in multiprocessing.get_all_start_methods():
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(list(dict.fromkeys([*PRELOAD, *preload])))
        return ctx
    return multiprocessing.get_context("spawn")


def _pool(workers: int, preload: Sequence[str] = ()) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(
        max_workers=workers, mp_context=mp_context(preload), initializer=limit_threads
    )


def _unrecorded(job: Job, exc: BaseException) -> dict[str, Any]:
    return failure_record(job, f"the benchmark could not record this job: {error_text(exc)}")


def _execute_local(jobs: list[Job], workers: int, deliver: Deliver) -> None:
    if workers <= 1:
        for job in jobs:
            try:
                rec = run_job(job)
            except Exception as exc:
                rec = _unrecorded(job, exc)
            deliver(job, rec)
        return
    suspects: list[Job] = []
    modules = sorted({j.module for j in jobs})  # the learners', imported once by the server
    ex = _pool(min(workers, len(jobs)), modules)
    try:
        futs: dict[Future[Any], Job] = {ex.submit(run_job, j): j for j in jobs}
        while futs:
            done, _ = wait(list(futs), return_when=FIRST_COMPLETED)
            for fut in done:
                job = futs.pop(fut)
                try:
                    rec = fut.result()
                except BrokenProcessPool:
                    suspects.append(job)
                    continue
                except Exception as exc:
                    rec = _unrecorded(job, exc)
                deliver(job, rec)
    except BaseException:
        # Interrupted (Ctrl-C) or failing: drop the queued jobs; finished ones are in partial/.
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    ex.shutdown(wait=True)
    # Each job that was in flight or queued when a worker died runs alone in a fresh process, so a
    # crash is charged to the job that caused it only.
    for job in suspects:
        try:
            with _pool(1, modules) as solo:
                rec = solo.submit(run_job, job).result()
        except BrokenProcessPool:
            rec = failure_record(job, _DIED)
        deliver(job, rec)


# --------------------------------------------------------------------------
# clusters, through joblib
# --------------------------------------------------------------------------
def run_job_on_cluster(job: Job) -> dict[str, Any]:
    """:func:`run_job` in a cluster worker (one BLAS thread: the cluster runs jobs side by side)."""
    limit_threads()
    return run_job(job)


@contextlib.contextmanager
def _dask_session(scheduler: str | None, workers: int) -> Iterator[None]:
    from distributed import Client, LocalCluster

    if scheduler is not None:
        with Client(scheduler):
            yield
        return
    n = workers if workers > 0 else (os.cpu_count() or 1)
    with (
        LocalCluster(n_workers=n, threads_per_worker=1, processes=True) as cluster,
        Client(cluster),
    ):
        yield


@contextlib.contextmanager
def _ray_session(scheduler: str | None) -> Iterator[None]:
    import ray
    from ray.util.joblib import register_ray

    register_ray()
    started = False
    if not ray.is_initialized():
        ray.init(address=scheduler, ignore_reinit_error=True, log_to_driver=False)
        started = True
    try:
        yield
    finally:
        if started:
            ray.shutdown()


def _stream(jobs: Sequence[Job], backend: str, n_jobs: int) -> Iterator[dict[str, Any]]:
    """The records of ``jobs`` run on the joblib ``backend``, each as it finishes (or, for a
    backend that cannot stream its results, in rounds of two jobs per worker)."""
    import joblib

    with joblib.parallel_config(backend=backend, n_jobs=n_jobs):
        try:
            parallel = joblib.Parallel(return_as="generator_unordered", batch_size=1)
        except ValueError:  # the backend does not return generators (ray's)
            parallel = None
        if parallel is not None:
            yield from parallel(joblib.delayed(run_job_on_cluster)(j) for j in jobs)
            return
        with joblib.Parallel(batch_size=1) as par:
            width = 2 * max(1, joblib.effective_n_jobs(n_jobs))
            for lo in range(0, len(jobs), width):
                yield from par(joblib.delayed(run_job_on_cluster)(j) for j in jobs[lo : lo + width])


def _execute_joblib(
    jobs: list[Job], workers: int, backend: str, scheduler: str | None, deliver: Deliver
) -> None:
    session = _dask_session(scheduler, workers) if backend == "dask" else _ray_session(scheduler)
    n_jobs = workers if workers > 0 else -1
    pending = {(j.shape, j.method, j.protocol): j for j in jobs}
    with session:
        records = _stream(jobs, backend, n_jobs)
        while True:
            try:
                rec = next(records)
            except StopIteration:
                break
            except Exception:  # the cluster lost a job (its worker died): see below
                records.close()
                break
            deliver(pending.pop((rec["shape"], rec["method"], rec["protocol"])), rec)
        # What did not come back runs alone, so a failure is charged to the job that caused it
        # (n_jobs=2 for one job: with n_jobs=1 joblib would run it in this process).
        ran = len(jobs) - len(pending)
        for job in list(pending.values()):
            try:
                rec = next(iter(_stream([job], backend, 2)))
            except Exception as exc:
                if ran == 0:  # not one job ran: the cluster is at fault, not the job
                    raise DsmotionError(
                        f"the {backend} backend could not run a benchmark job: {error_text(exc)}"
                    ) from exc
                rec = failure_record(
                    job, f"the {backend} cluster could not run this job: {error_text(exc)}"
                )
            ran += 1
            deliver(job, rec)
