"""Training diagnostics of a SEDS fit (:class:`SEDSResult`, ``SEDS().result_``)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from dsmotion.core import SEDSModel

__all__ = ["SEDSResult"]


@dataclass
class SEDSResult:
    """Training diagnostics of :class:`SEDS` (``learner.result_``)."""

    objective: str
    objective_value: float  #: J of the kept solution (normalised units, regulariser included)
    n_components: int
    n_parameters: int  #: free parameters of the chosen model
    n_iter: int  #: L-BFGS iterations spent on the kept solution (screening and repairs included)
    n_evaluations: int  #: objective/gradient evaluations over all restarts and repairs
    n_restarts: int
    restart_values: list[float]  #: J of every initial guess after screening
    restart_inits: list[str]
    best_restart: int
    converged: bool  #: L-BFGS-B reported success on its last run
    message: str
    train_time_s: float  #: wall time of ``fit`` (all restarts, all K for BIC, the check)
    cpu_time_s: float  #: CPU time of ``fit`` in this process
    n_train_points: int
    subsample: int  #: block length of the subsampling
    position_scale: float  #: s_x (data units)
    velocity_scale: float  #: s_v (data units)
    bic: dict[int, float] | None = None  #: BIC per K when ``n_components="bic"``
    #: the internal convergence check: repair rounds used, fraction of its starts that reached
    #: the goal
    convergence_check: dict[str, Any] = field(default_factory=dict)
    seed: int = 0
    data_scale: float = 1.0  #: s of the normalised coordinates (the data's extent, data units)
    #: the ``trim_rest`` option of the kept fit (``LEARNER_TRIM``, or ``True`` when the check's
    #: repair refitted with the shared default trimming)
    trim_rest: Any = None
    #: the acceptance check (:mod:`dsmotion.learners.acceptance`) passed
    accepted: bool | None = None
    #: its report (``AcceptanceReport``)
    acceptance: Any = None
    #: J of the kept solution without the convergence regulariser (the data term alone)
    data_objective_value: float | None = None
    #: fits tried (``n_candidates`` seeds when the first needed repairs, plus the refit with
    #: the acceleration phase trimmed when none of them was accepted)
    n_candidates: int = 1

    def as_dict(self) -> dict[str, Any]:
        """JSON-able copy (BIC keys as strings)."""
        out = asdict(self)
        if self.bic is not None:
            out["bic"] = {str(k): float(v) for k, v in self.bic.items()}
        return out


@dataclass
class _Candidate:
    """One complete fit of :meth:`SEDS._fit` (a seed, a trimming) and its acceptance."""

    score: tuple[float, float]  #: fractions of the check's demo starts and box starts arriving
    model: SEDSModel  #: data units
    result: SEDSResult
    params: dict[str, np.ndarray]  #: normalised units
    accepted: bool
    rounds: int  #: repair rounds of the check
    data_value: float  #: the training objective without the regulariser
    #: ``check_acceptance(model under the speed limit, raw demonstrations)``, reused by
    #: ``finish_fit`` for the kept candidate
    report: Any = None

    @property
    def repairs_raised(self) -> bool:
        """The check's repair rounds raised the data term (False without repairs)."""
        before = self.result.convergence_check.get("data_before_repairs")
        return self.rounds > 0 and (before is None or self.data_value > before)
