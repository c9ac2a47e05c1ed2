"""The record of the acceptance check (:func:`dsmotion.learners.acceptance.check_acceptance`):
what it measured, per criterion, as ``learner.result_.acceptance``."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

__all__ = ["AcceptanceReport"]


@dataclass(frozen=True)
class AcceptanceReport:
    """What :func:`check_acceptance` measured (``learner.result_.acceptance``).

    Attributes
    ----------
    accepted : bool
    arrival_times : tuple of (float or None)
        Per demonstration start, seconds to reach the goal tolerance (None: not within
        ``DEMO_TIME_FACTOR`` times that demonstration's allowed duration).
    demo_durations : tuple of float
        The durations of the demonstrations' motions (rest excluded), seconds.
    final_distances : tuple of float
        Per demonstration start, distance to the goal at arrival or at the time limit (data units).
    goal_tolerance : float
        ``GOAL_FRACTION`` of the data's extent (data units).
    convergence_rate : float
        Fraction of the random starts that reached the goal tolerance.
    peak_speed_ratio : float
        Largest model speed met in the speed box over the demonstrations' peak speed (inf if the
        model gave a non-finite velocity).
    failures : tuple of str
        One line per failed criterion, with the numbers.
    seconds : float
        Time the check took.
    labels : tuple of str
        The demonstrations' labels, in the order of the per-demonstration fields.
    peak_speed : float
        The demonstrations' peak speed (data units / s).
    n_random_starts : int
    speed_bound : float
        When the model's own speed limit proves criterion 3 (:func:`speed_bound`): that limit over
        the demonstrations' peak speed, and the speed sample at the box points was not taken
        (``peak_speed_ratio`` is then the largest speed met on the rollouts); NaN when sampled.
    fidelity : tuple of float
        Per demonstration, DTW per point between its path and the reproduction from its start,
        over the extent (:mod:`dsmotion.learners.fidelity`; inf: the reproduction is not finite).
    worst_fidelity, fidelity_threshold : float
        The largest of them and the threshold it was compared with.
    faithful : bool
        ``worst_fidelity <= fidelity_threshold`` (independent of ``accepted``).
    allowed_durations : tuple of float
        Per demonstration, its duration less its margin (:func:`~._arrival.arrival_margins`):
        criterion 1 allows ``DEMO_TIME_FACTOR`` times this, seconds.
    probe_arrival_times : tuple of (float or None)
        Per demonstration, the latest arrival from the points about its start
        (:func:`~._arrival.start_probes`), seconds (None: one of them did not arrive in time).
    """

    accepted: bool
    arrival_times: tuple[float | None, ...]
    demo_durations: tuple[float, ...]
    final_distances: tuple[float, ...]
    goal_tolerance: float
    convergence_rate: float
    peak_speed_ratio: float
    failures: tuple[str, ...]
    seconds: float
    labels: tuple[str, ...] = field(default=())
    peak_speed: float = float("nan")
    n_random_starts: int = 0
    speed_bound: float = float("nan")
    fidelity: tuple[float, ...] = field(default=())
    worst_fidelity: float = float("nan")
    fidelity_threshold: float = float("nan")
    faithful: bool = True
    allowed_durations: tuple[float, ...] = field(default=())
    probe_arrival_times: tuple[float | None, ...] = field(default=())

    def message(self) -> str:
        """The failures on one line (empty when accepted)."""
        return "; ".join(self.failures)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict (non-finite numbers become None)."""

        def clean(v: Any) -> Any:
            if isinstance(v, float) and not math.isfinite(v):
                return None
            if isinstance(v, (list, tuple)):
                return [clean(u) for u in v]
            return v

        return {k: clean(v) for k, v in asdict(self).items()}
