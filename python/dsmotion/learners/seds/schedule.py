"""How a SEDS fit spends its time (docs/seds.md §11): the further candidate seeds on threads,
and two options, the screening of the initial guesses on threads and a coarse first phase of
:func:`~dsmotion.learners.seds.fitting.fit_k`.

The further candidates of :meth:`~dsmotion.learners.seds.SEDS._fit` (seeds ``seed + 1``, …) do
not depend on each other, and the work of each is the compiled objective kernel and the
integrators, which run with the GIL released.  :func:`run_seeds` therefore fits them on
:func:`candidate_threads` threads; each fit is the same computation in the same order as on one
thread, so the models are the same bit for bit; :func:`run_lazily` can do the same for the
screening runs of the initial guesses (opt-in, :func:`screen_threads`; the BLAS limit of
:func:`~dsmotion.learners.seds.fitting._blas_single_thread` is held by the calling thread for the
whole run, so a thread that ends cannot lift it while another still trains).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TypeVar

__all__ = [
    "CANDIDATES_ENV",
    "COARSE_ITER",
    "COARSE_MIN_POINTS",
    "EARLY_ENV",
    "PRECONDITION_ENV",
    "PROBE_ENV",
    "PROBE_ITER",
    "SCHEDULE_ENV",
    "SCREEN_THREADS_ENV",
    "THREADS_ENV",
    "Dropped",
    "candidate_threads",
    "coarse_iterations",
    "further_candidates",
    "preconditioned",
    "probing",
    "run_candidates",
    "run_lazily",
    "run_seeds",
    "screen_threads",
    "stop_requested",
]

#: Environment variable that sets the number of candidate threads (1: one after the other).
THREADS_ENV = "DSMOTION_SEDS_THREADS"

#: Environment variable that sets the number of threads screening the initial guesses (default
#: 1: on a shared machine the threads cost more than they saved, docs/seds.md §11).
SCREEN_THREADS_ENV = "DSMOTION_SEDS_SCREEN_THREADS"

#: Environment variable selecting the schedule of :func:`coarse_iterations`: ``coarse`` runs the
#: first :data:`COARSE_ITER` iterations on every other training point; anything else (the
#: default) trains on the full set from the first iteration.
SCHEDULE_ENV = "DSMOTION_SEDS_SCHEDULE"

#: Environment variable selecting when :meth:`~dsmotion.learners.seds.SEDS._candidates` fits the
#: further seeds: ``rejected`` only when the first fit fails the acceptance check, ``raised`` also
#: when its repair rounds raised the data term; anything else (the default) also when it needed
#: repair rounds of the convergence check (:func:`further_candidates`, docs/seds.md §11).
CANDIDATES_ENV = "DSMOTION_SEDS_CANDIDATES"

#: Environment variable: ``0`` starts the further candidates only after the first fit has ended
#: (the default starts them on threads as soon as the first fit begins a repair round, so they
#: train beside its repairs: :func:`run_candidates`).
EARLY_ENV = "DSMOTION_SEDS_EARLY"

#: Environment variable: ``1`` preconditions the continuation and the repair runs of a fit by
#: :func:`~dsmotion.learners.seds.fitting.diagonal_scale` (off by default: over the 26 LASA
#: shapes it lowers J and the "all" protocol's ē, but moves the fits into other optima, and on
#: JShape's split protocol into one whose held-out starts crawl; docs/seds.md §11).
PRECONDITION_ENV = "DSMOTION_SEDS_PRECONDITION"

#: Environment variable: ``0`` turns off the probe of the first fit at :data:`PROBE_ITER`
#: (:func:`~dsmotion.learners.seds.repair.failure_probe`), so the further seeds start no
#: earlier than the first repair round.
PROBE_ENV = "DSMOTION_SEDS_PROBE"

#: The iteration (screening included) at which the first fit's iterate is probed for a
#: demonstration start that does not arrive (:func:`probing`).  On the 26 LASA shapes a failure
#: there came before every first fit that needed repairs at the end, and never before one
#: that did not (docs/seds.md §11, session 7).
PROBE_ITER = 100

#: L-BFGS iterations of a K's fit (screening included) spent on every other training point,
#: under ``$DSMOTION_SEDS_SCHEDULE=coarse``.
COARSE_ITER = 250

#: Training sets (jittered copies included) with fewer rows train on all of them throughout.
COARSE_MIN_POINTS = 1000

T = TypeVar("T")
A = TypeVar("A")

_local = threading.local()


class Dropped(Exception):
    """Raised inside a further seed's fit once the first fit turned out not to want it
    (:func:`run_candidates`): the fit stops at its next L-BFGS iterate."""


def stop_requested() -> threading.Event | None:
    """The event that tells the fit running on this thread to stop (:class:`Dropped`), or None
    (the first fit, and every fit outside :func:`run_candidates`'s early start)."""
    return getattr(_local, "stop", None)


def _stoppable(fit: Callable[[int], T], stop: threading.Event) -> Callable[[int], T]:
    """``fit`` run with ``stop`` as this thread's :func:`stop_requested`."""

    def run(seed: int) -> T:
        _local.stop = stop
        try:
            return fit(seed)
        finally:
            _local.stop = None

    return run


def coarse_iterations(n_rows: int, max_iter: int) -> int:
    """How many of a K's ``max_iter`` L-BFGS iterations run on the coarse training set (every
    other point, :func:`~dsmotion.learners.seds.fitting.coarse`) before the rest polishes on
    the full one.

    0 by default.  With ``$DSMOTION_SEDS_SCHEDULE=coarse``: :data:`COARSE_ITER` when the set
    has at least :data:`COARSE_MIN_POINTS` rows and the remaining polish is at least a quarter
    of ``max_iter``, else 0.  It is not the default: over the 26 LASA shapes it raised the
    mean ē of the "all" protocol from 0.1873 to 0.1903 and the split protocol's DTW by 12 %, for
    a small part of a fit's time (docs/seds.md §11)."""
    if os.environ.get(SCHEDULE_ENV, "").strip().lower() != "coarse":
        return 0
    if n_rows < COARSE_MIN_POINTS or max_iter - COARSE_ITER < max_iter / 4:
        return 0
    return COARSE_ITER


def further_candidates(rounds: int, accepted: bool, raised: bool = True) -> bool:
    """Whether a first fit that needed ``rounds`` repair rounds, was ``accepted`` (or not) and
    whose repairs ``raised`` its data term (or not) calls for the further seeds: when it was not
    accepted, and by default also when it needed repairs.  ``$DSMOTION_SEDS_CANDIDATES``:
    ``rejected``, only when it was not accepted; ``raised``, also when its repairs raised the
    data term (a repair that did not cost data fit leaves the first fit as good as the seeds':
    on LASA the same models as the default, 36 instead of 40 fits on the "all" protocol,
    docs/seds.md §11)."""
    policy = os.environ.get(CANDIDATES_ENV, "").strip().lower()
    if policy == "rejected":
        return not accepted
    if policy == "raised":
        return (rounds > 0 and raised) or not accepted
    return rounds > 0 or not accepted


def preconditioned() -> bool:
    """Whether the continuation and the repair runs are preconditioned
    (``$DSMOTION_SEDS_PRECONDITION=1``; default no)."""
    return os.environ.get(PRECONDITION_ENV, "").strip() == "1"


def probing() -> bool:
    """Whether the first fit is probed at :data:`PROBE_ITER` (``$DSMOTION_SEDS_PROBE`` not
    ``0``; default yes)."""
    return os.environ.get(PROBE_ENV, "").strip() != "0"


def candidate_threads() -> int:
    """Threads for the further candidates: ``$DSMOTION_SEDS_THREADS`` when it is a positive
    integer, else the number of CPUs, at most 2 (a fit has at most ``n_candidates − 1``
    further seeds, 2 by default)."""
    raw = os.environ.get(THREADS_ENV, "").strip()
    if raw.isdigit() and int(raw) >= 1:
        return int(raw)
    return max(1, min(2, os.cpu_count() or 1))


def screen_threads() -> int:
    """Threads screening the initial guesses (:func:`run_lazily`): ``$DSMOTION_SEDS_SCREEN_THREADS``
    when it is a positive integer, else 1."""
    raw = os.environ.get(SCREEN_THREADS_ENV, "").strip()
    return int(raw) if raw.isdigit() and int(raw) >= 1 else 1


def run_seeds(
    fit: Callable[[int], T],
    seeds: Sequence[int],
    threads: int,
    advance: Callable[[], None] = lambda: None,
) -> list[T]:
    """``[fit(s) for s in seeds]``, on up to ``threads`` threads, in the order of ``seeds``;
    ``advance`` is called in this thread after each result.  An exception of a fit is raised
    here (after the other fits have ended)."""
    if threads <= 1 or len(seeds) <= 1:
        out = []
        for s in seeds:
            out.append(fit(s))
            advance()
        return out
    with ThreadPoolExecutor(max_workers=min(threads, len(seeds))) as pool:
        futures = [pool.submit(fit, s) for s in seeds]
        results = []
        for f in futures:
            results.append(f.result())
            advance()
    return results


def run_candidates(
    first: Callable[[Callable[[], None]], T],
    fit: Callable[[int], T],
    seeds: Sequence[int],
    threads: int,
    wanted: Callable[[T], bool],
    advance: Callable[[], None] = lambda: None,
) -> list[T]:
    """The first fit and, where ``wanted(its result)``, ``fit(s)`` for the further ``seeds``; the
    results in that order.

    ``first(start)`` runs in this thread and may call ``start()`` when it begins a repair round,
    or earlier when a probe predicts one (:func:`probing`): under a candidate policy by which
    any repair round calls for the further seeds (:func:`further_candidates`), they are then
    started on up to ``threads`` worker threads and train beside the first fit instead of
    after it.  Each fit is the same computation either way, and seeds started for a first fit
    that turns out not to want them are stopped (:class:`Dropped`) and dropped, so the results
    are those of
    one fit after the other; with ``threads`` 1 or ``$DSMOTION_SEDS_EARLY=0`` the seeds start
    when the first fit has ended (:func:`run_seeds`).  ``advance`` is called in this thread
    after each result; an exception of a fit is raised here (after the started fits have
    ended), unless the fit was dropped."""
    early = all(further_candidates(1, a, r) for a in (True, False) for r in (True, False))
    if threads <= 1 or not seeds or not early or os.environ.get(EARLY_ENV, "").strip() == "0":
        out = [first(lambda: None)]
        advance()
        if seeds and wanted(out[0]):
            out += run_seeds(fit, seeds, threads, advance)
        return out
    started: list[Future[T]] = []
    stop = threading.Event()
    with ThreadPoolExecutor(max_workers=min(threads, len(seeds))) as pool:

        def start() -> None:
            if not started:
                started.extend(pool.submit(_stoppable(fit, stop), s) for s in seeds)

        out = [first(start)]
        advance()
        if not wanted(out[0]):  # started on a probe's prediction that did not come true
            stop.set()
            for f in started:
                f.exception()  # wait (they stop at their next iterate); not one of the fits
            return out
        start()
        for f in started:
            out.append(f.result())
            advance()
    return out


def run_lazily(items: Iterable[A], fn: Callable[[A], T], threads: int) -> list[T]:
    """``[fn(x) for x in items]``, ``fn`` on up to ``threads`` worker threads while this thread
    produces the next item (the initial guesses: the EM guess is computed while the split
    guess is screened).  ``items`` is consumed in this thread, in order; an exception of ``fn``
    is raised here."""
    if threads <= 1:
        return [fn(x) for x in items]
    with ThreadPoolExecutor(max_workers=threads) as pool:
        futures = [pool.submit(fn, x) for x in items]
        return [f.result() for f in futures]
