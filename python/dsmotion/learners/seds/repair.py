"""SEDS's convergence check and repair (:func:`check_and_repair`): random starts of the 1.5×
bounding box and the demonstrations' own starts are integrated on the model as returned; where
some do not reach the goal in time, points of their paths join the convergence regulariser and
L-BFGS continues from the current θ."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

from dsmotion import _core, _progress
from dsmotion.data.demonstrations import Demonstrations
from dsmotion.learners import _convergence
from dsmotion.learners._convergence import box_starts, reach_arrival_times, reach_goal
from dsmotion.learners._prepare import data_scale
from dsmotion.learners.seds.fitting import KFit, diagonal_scale, minimize_lbfgs, model_from
from dsmotion.learners.seds.frame import _demo_reach, _speed_limited
from dsmotion.learners.seds.schedule import preconditioned, probing

__all__ = ["DP_SCREEN", "CheckSetup", "check_and_repair", "failure_probe"]

#: Screen the check's box starts by the core's adaptive Dormand–Prince arrivals before the fixed
#: RK4 steps (:func:`_box_reach`); ``DSMOTION_SEDS_DP_SCREEN=0`` in the environment sets it
#: False at import (the RK4 run always, for side-by-side comparisons).
DP_SCREEN = os.environ.get("DSMOTION_SEDS_DP_SCREEN", "1") != "0"


@dataclass(frozen=True)
class CheckSetup:
    """What the check needs besides the fit (normalised units)."""

    seed: int  #: the run's seed (check starts)
    #: (M, d) the demonstrations' starts and the probes about them (frame._demo_check)
    demo_starts: np.ndarray
    demo_dt: np.ndarray  #: (M,) the time step of each one's reproduction
    max_speed: float | None  #: the speed limit of the returned model
    #: called once, when the first repair round begins (schedule.run_candidates)
    on_repair: Callable[[], None] | None = None


def _new_rate_points(samples, d_samples, goal, sx, tol, rounds, dim):
    """Points of the failed paths (normalised) and their λ factors: 1 for box starts, 2^rounds
    for a demonstration start (arrival needs ln(r₀/tol)/time, more than λ near the goal)."""
    paths = np.vstack([samples.reshape(-1, dim), d_samples.reshape(-1, dim)])
    new = (paths - goal) / sx
    n_box = samples.shape[0] * samples.shape[1]
    n_demo = d_samples.shape[0] * d_samples.shape[1]
    scale = np.concatenate([np.ones(n_box), np.full(n_demo, float(2**rounds))])
    keep = np.linalg.norm(new, axis=1) > tol / sx
    return new[keep], scale[keep]


#: A start counts as arrived without the RK4 run when the adaptive pair brings it to the goal
#: by this fraction of the check's horizon (:func:`_box_reach`); later arrivals are left to RK4.
SCREEN_MARGIN = 0.9
#: The screen's local error per step, relative to the distance to the goal: the convergence-rate
#: metric's (``_core.REACH_STEP_TOL``, 1e-6).  The acceptance check's 1e-4 takes half the
#: evaluations but let a start of an LMDS base fit (CShape) step past a slow region that RK4
#: and the 1e-6 pair stall in (docs/seds.md §11).
SCREEN_STEP_TOL = _core.REACH_STEP_TOL


#: The screen first integrates this many box starts: a check that fails usually has a failing
#: start among them, and RK4 then takes over without the pair integrating the rest.
SCREEN_FIRST = 150


def _screen_dp(model: Any, starts: np.ndarray, goal, tol: float, dt: float, n_steps: int):
    """``(all_arrive, failed_first)``: whether the core's adaptive Dormand–Prince pair
    (``_core.integrate_dp_arrivals`` at :data:`SCREEN_STEP_TOL`, the convergence-rate metric's
    integrator) brings every start within ``tol`` of ``goal`` by :data:`SCREEN_MARGIN` ×
    ``n_steps`` × ``dt``, and the fraction of the first :data:`SCREEN_FIRST` starts that it does
    not (None when the screen did not run).  The first :data:`SCREEN_FIRST` starts go first and
    the rest only when those all arrive (the pair integrates each row on its own, so the verdict
    is that of one call on all of them).  ``(False, None)`` when the screen is off
    (:data:`DP_SCREEN`, ``_convergence.USE_CORE``), the model is not a core model (or is a chain
    in latent form), or its field overflows."""
    if not (DP_SCREEN and _convergence.USE_CORE and isinstance(model, _core.DynamicalSystem)):
        return False, None
    if _convergence.USE_LATENT and _core.latent_form(model) is not None:
        return False, None
    horizon = dt * n_steps
    first = None
    for part in (starts[:SCREEN_FIRST], starts[SCREEN_FIRST:]):
        if part.shape[0] == 0:
            continue
        times = reach_arrival_times(model, part, goal, tol, horizon, dt, SCREEN_STEP_TOL)
        if times is None:
            return False, first
        late = ~(times <= SCREEN_MARGIN * horizon)  # NaN: not arrived
        if first is None:
            first = float(np.mean(late))
        if late.any():
            return False, first
    return True, first


#: A repair round that is not the last, whose screen finds at least this fraction of its first
#: :data:`SCREEN_FIRST` box starts failing, takes its rate points from the RK4 paths of those
#: starts only (:func:`_box_reach`).
MASSIVE_FAILURE = float(os.environ.get("DSMOTION_SEDS_MASSIVE", "0.5"))


def _box_reach(
    model: Any, starts: np.ndarray, goal, tol: float, dt: float, n_steps: int, final: bool = True
):
    """:func:`~dsmotion.learners._convergence.reach_goal` of the box starts (RK4, ``n_steps``
    steps of ``dt``, 8 samples of each failed path), screened by :func:`_screen_dp`: when the
    adaptive pair brings every start to the goal well within the horizon, the RK4 run is skipped
    and every start counts as reached (what RK4 returns when they all arrive); when any start
    does not, RK4 integrates them all as before, so a repair's rate points and verdicts are RK4's.

    Only the all-arrive case is taken from the adaptive pair: start by start the two integrators
    can disagree (two starts of the LMDS base fit of LASA BendedLine arrive under the pair and
    stall under RK4), but on the 30 LASA shapes and the realistic suite no check had every start
    arrive under the pair and one fail under RK4, so the fits are the same bit for bit
    (docs/seds.md §11); the pair takes far fewer evaluations than the fixed steps.

    In a round that is not the ``final`` one, when the pair finds at least
    :data:`MASSIVE_FAILURE` of the first :data:`SCREEN_FIRST` starts failing, RK4 integrates
    those starts only (unless they all arrive under it): the round repairs and checks again
    anyway, and their failed paths are rate points enough.  Each failed row runs all
    ``n_steps``: a first SEDS fit on 7-D joint reaches failed from all 750 starts, 20-29 s per
    round.  The verdict of such a round is that of those starts."""
    ok, first = _screen_dp(model, starts, goal, tol, dt, n_steps)
    if ok:
        return np.ones(starts.shape[0], dtype=bool), np.empty((0, 8, starts.shape[1]))
    if not final and first is not None and first >= MASSIVE_FAILURE:
        head = starts[:SCREEN_FIRST]
        reached, samples = reach_goal(model, head, goal, tol, dt, n_steps, n_samples=8)
        if not reached.all():
            return reached, samples
    return reach_goal(model, starts, goal, tol, dt, n_steps, n_samples=8)


def failure_probe(
    demos: Demonstrations, goal: np.ndarray, sx: float, sv: float, setup: CheckSetup
) -> Callable[[Any, np.ndarray], None] | None:
    """A probe for :func:`~dsmotion.learners.seds.fitting.fit_k`: the demonstrations' starts
    reproduced on the model of an early iterate (the check's :func:`_demo_reach`, speed limit
    included); when one does not arrive, ``setup.on_repair`` is called, so the further seeds
    start then instead of at the first repair round (:func:`~.schedule.run_candidates`).  It
    only predicts: the fit goes on unchanged, and seeds started for a fit whose check then
    passes are dropped.  On the 26 LASA shapes the probe at iteration 100 failed on the first
    fits of BendedLine, DoubleBendedLine, Line, RShape and Sharpc, all of which need repairs
    at the end, and on no other (docs/seds.md §11, session 7).  None when there is nothing
    to start (no ``on_repair``) or :func:`~.schedule.probing` is off."""
    if setup.on_repair is None or not probing():
        return None
    start = setup.on_repair
    demo_tol = 0.01 * data_scale(demos)

    def probe(prob: Any, theta: np.ndarray) -> None:
        try:
            model = model_from(prob.parameters(theta), sx, sv, goal)
        except ValueError:  # a model the core refuses: the check at the end will tell
            return
        limited = _speed_limited(model, setup.max_speed)
        reached, _ = _demo_reach(limited, setup.demo_starts, setup.demo_dt, goal, demo_tol)
        if not reached.all():
            start()

    return probe


def check_and_repair(
    fit: KFit,
    model: Any,
    demos: Demonstrations,
    goal: np.ndarray,
    sx: float,
    sv: float,
    p: SimpleNamespace,
    setup: CheckSetup,
) -> tuple[Any, dict[str, Any]]:
    """Integrate random starts of the 1.5× bounding box; where some do not reach the goal in
    time, add points of their paths to the convergence regulariser and optimise further.

    The ``p.n_check`` starts (uniform in the box of :func:`dsmotion.metrics.convergence_rate`,
    own seed, plus ``n_check // 2`` uniform on the box's faces: :func:`box_starts`) are
    integrated by RK4 with the metric's step (5 × longest duration / 2000) for
    ``p.check_horizon`` × the longest duration (the metric allows 5×), tolerance 1 % of the box
    diagonal (skipped when the adaptive pair brings every start there: :func:`_box_reach`).
    A repair round adds 8 points of each failed path as rate points that
    must contract at rate λ and continues L-BFGS from the current θ for ``p.repair_iter``
    iterations.

    The demonstrations' own starts are reproduced too, each for 2 × its motion duration
    (:func:`~dsmotion.learners.seds.frame._demo_check`), tolerance 1 % of the extent: the
    acceptance criterion.  Both are integrated on the model as returned, i.e. under its speed
    limit.  ``fit`` is updated in place; returns the model and the check's summary (with the
    data term before the first repair round, ``data_before_repairs``, None without repairs).
    """
    limited = _speed_limited(model, setup.max_speed)
    demo_tol = 0.01 * data_scale(demos)
    tol = 0.01 * float(demos.bounding_box_diagonal())
    t_long = float(np.max(demos.durations()))
    dt = 5.0 * t_long / 2000.0
    n_steps = max(1, int(round(p.check_horizon * t_long / dt)))
    rng = np.random.default_rng(np.random.SeedSequence([setup.seed, 11]))
    starts = box_starts(demos, p.n_check, rng, n_faces=p.n_check // 2)
    can_repair = fit.problem.min_rate > 0 and p.rate_weight > 0
    rounds, before = 0, None
    with _progress.task("SEDS: convergence check", total=p.max_repairs + 1) as task:
        while True:
            final = rounds >= p.max_repairs or not can_repair
            reached, samples = _box_reach(limited, starts, goal, tol, dt, n_steps, final)
            frac = float(np.mean(reached)) if reached.size else 1.0
            d_reached, d_samples = _demo_reach(
                limited, setup.demo_starts, setup.demo_dt, goal, demo_tol
            )
            task.advance()
            if (reached.all() and d_reached.all()) or rounds >= p.max_repairs or not can_repair:
                break
            rounds += 1
            if rounds == 1:
                before = float(fit.problem.data_term()(fit.theta))
                if setup.on_repair is not None:
                    setup.on_repair()
            task.describe(f"SEDS: convergence repair {rounds}/{p.max_repairs}")
            new, scale = _new_rate_points(samples, d_samples, goal, sx, tol, rounds, demos.dim)
            prob = fit.problem.with_rate_points(new, scale)
            D, k = diagonal_scale(prob, fit.theta) if preconditioned() else (None, 0)
            theta, val, res = minimize_lbfgs(
                prob, fit.theta, p.repair_iter, p.tol, fit.max_slope, D
            )
            fit.update(prob, theta, val, res)
            fit.n_eval += k
            model = model_from(fit.params, sx, sv, goal)
            limited = _speed_limited(model, setup.max_speed)
    return model, {
        "rounds": rounds,
        "reached": frac,
        "n_starts": int(starts.shape[0]),
        "demo_starts_reached": float(np.mean(d_reached)),
        "data_before_repairs": before,
    }
