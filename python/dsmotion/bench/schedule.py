"""The order in which a benchmark's jobs are handed to the workers: longest first.

A pool of w workers given jobs in plan order (shape after shape) can end with one worker still on
a long job while the others idle; handing out the longest jobs first (the LPT rule: R. L. Graham,
"Bounds on multiprocessing timing anomalies", SIAM J. Appl. Math. 17(2), 1969) leaves only short
jobs for the end, so the workers finish close together. The order changes nothing else: every
job is computed the same way, and ``results.json`` is written in plan order.

When the run draws figures, :func:`figures_first` hands out first the jobs the figures wait for
(one protocol's), shape after shape, so that the driving process draws each figure while the
workers go on, instead of all of them at the end of the run; the other jobs follow, longest
first.

The estimate is the method's typical job time (:data:`JOB_SECONDS`): a rough, relative figure (the
order is all it is used for), measured on LASA shapes with the default 1000 convergence starts.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence

from dsmotion.bench.job import Job

__all__ = ["JOB_SECONDS", "estimated_seconds", "figures_first", "longest_first"]

#: Typical seconds of one LASA job of each registered method (fit, metrics, 1000 convergence
#: starts) on this project's 2-vCPU machine, 2 workers; only their order matters. Chain-based
#: models are the slowest: their convergence rate integrates 1000 starts through the chain's
#: inverse (about a million evaluations per job).
JOB_SECONDS: dict[str, float] = {
    "lmds_diffeo": 40.0,
    "diffeo_refined": 37.0,
    "diffeo": 36.0,
    "lmds": 25.0,
    "seds": 8.0,
    "linear": 1.0,
}

#: The estimate of a method not in :data:`JOB_SECONDS` (a learner registered by the user).
DEFAULT_SECONDS = 10.0


def estimated_seconds(job: Job) -> float:
    """The rough duration of ``job``, from the method it runs (a sweep variant: its learner)."""
    return JOB_SECONDS.get(job.registered, DEFAULT_SECONDS)


def longest_first(jobs: Sequence[Job]) -> list[Job]:
    """``jobs`` in decreasing order of :func:`estimated_seconds` (ties keep their order)."""
    return sorted(jobs, key=estimated_seconds, reverse=True)


def figures_first(jobs: Sequence[Job], shapes: Collection[str], protocol: str) -> list[Job]:
    """The jobs of ``protocol`` on ``shapes`` (those the shapes' figures are drawn from) first,
    shape after shape in plan order and longest first within a shape, then the other jobs
    longest first (:func:`longest_first`).

    A shape's figure is then drawn as soon as its few jobs are done, while the workers run the
    next shapes' (the last figure waits for the last of them, not for the end of the run); the
    end of the run is still the shortest of the other jobs.
    """
    wanted = set(shapes)
    first = [j for j in jobs if j.shape in wanted and j.protocol == protocol]
    rest = [j for j in jobs if not (j.shape in wanted and j.protocol == protocol)]
    rank = {s: i for i, s in enumerate(dict.fromkeys(j.shape for j in first))}
    first.sort(key=lambda j: (rank[j.shape], -estimated_seconds(j)))
    return first + longest_first(rest)
