"""The acceptance check run at the end of every fit (issue 10).

A learned model ẋ = f(x) is *accepted* when

1. **arrival** — from every demonstration's start, and from ``2 d`` points 1 % of the extent
   about it (:func:`dsmotion.learners._arrival.start_probes`), it reaches the goal, within
   ``GOAL_FRACTION`` (1 %) of the data's extent (:func:`dsmotion.learners._prepare.data_scale`),
   within ``DEMO_TIME_FACTOR`` (2×) that demonstration's duration less the duration's
   uncertainty (:func:`dsmotion.learners._arrival.arrival_margins`: a sample period at either
   end and a part growing with the noise; 0.7 % on LASA);
2. **convergence** — every one of ``N_BOX`` random starts in the demonstrations' bounding box
   scaled 1.5× about its centre (and ``N_FACES`` on that box's faces, where slow regions hide;
   :func:`dsmotion.learners._convergence.box_starts`) reaches the same tolerance within
   ``CONVERGENCE_TIME_FACTOR`` (5×) the longest duration, as
   :func:`dsmotion.metrics.convergence_rate` counts it;
3. **speed** — its speed at ``N_SPEED`` random points of the bounding box scaled 2×, at the
   demonstration points and at every integration stage point inside that box is at most
   ``SPEED_FACTOR`` (1.5×) the demonstrations' peak speed (:func:`dsmotion.learners._prepare.peak_speed`);
   a core model whose own speed limit is at most that proves it at every point, and its box and
   demonstration points are not sampled (:func:`speed_bound`).

Beside these safety criteria it measures **fidelity** (:mod:`.fidelity`): DTW per point, over
the extent, between each demonstration's path and the model's path from its start, both
resampled in arc length. Above ``fidelity_threshold`` (``FIDELITY_THRESHOLD``) the report's
``faithful`` is False and :func:`finish_fit` warns :class:`~dsmotion.errors.ShapeWarning`;
``accepted`` stays the safety verdict (a model that follows a path loosely is still safe to run).

A demonstration's *duration* here is that of its motion: the resting samples at either end are
not counted (:func:`motion_durations`: the distances to the rests against the position noise,
not a speed threshold that the noise raises), so a recording that rests for a second
before it moves does not buy the model an extra two seconds.  The start is the demonstration's
first sample, where the user's arm was.

Everything is relative to the data's own length and time scales, so the verdict does not depend
on the unit.  The integration (:func:`dsmotion.learners._convergence.arrivals`) is Dormand and
Prince's embedded RK5(4) pair with a step per row, each step's local error at most 10⁻⁴ of the
row's distance to the goal (at least of the goal tolerance), the first step
``min(duration)/STEPS_PER_DURATION`` (at least ``5·max(duration)/MAX_STEPS``) and none shorter
than 1/64 of it, at most ``STEP_BUDGET`` attempts per row (a row that needs more fails: the
field is too stiff to integrate there, and the check says so in seconds instead of crawling at
the shortest step); a core model is integrated by the core's kernel (``dsmotion._core.integrate_dp_arrivals``, every row on its own, the GIL
released), anything else by the NumPy reference (all rows at once through ``velocity_batch``,
arrived rows dropped), the two equal to rounding; the random draws come from
``numpy.random.default_rng(seed)``, so the check is deterministic.  The smoothed speeds behind the
durations and the peak speed are computed once per demonstration (kept by
:func:`dsmotion.data.velocity.smoothed_speed_and_noise`): the learner and the check share them.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from dsmotion import _progress
from dsmotion._core import DynamicalSystem
from dsmotion.data.demonstrations import Demonstrations
from dsmotion.data.motion import motion_span_array
from dsmotion.errors import FitWarning, InvalidInputError, user_stacklevel

from . import _prepare
from ._arrival import START_RADIUS, allowed_durations, latest_probe_arrivals, start_probes
from ._box import KnownBox, scaled_box
from ._convergence import arrivals, box_starts
from ._prepare import SPEED_WINDOW_FRACTION, as_demonstrations, box_extent, data_scale, peak_speed
from ._report import AcceptanceReport
from .fidelity import FIDELITY_THRESHOLD, check_threshold, report_fields, shape_message

__all__ = [
    "CONVERGENCE_TIME_FACTOR",
    "DEMO_TIME_FACTOR",
    "FIDELITY_THRESHOLD",
    "GOAL_FRACTION",
    "SPEED_FACTOR",
    "AcceptanceReport",
    "arrivals_from_starts",
    "check_acceptance",
    "finish_fit",
    "motion_durations",
    "speed_bound",
]

#: Goal tolerance as a fraction of the data's extent.
GOAL_FRACTION = 0.01
#: Time allowed from a demonstration's start, in multiples of its duration.
DEMO_TIME_FACTOR = 2.0
#: Time allowed from a random start, in multiples of the longest duration.
CONVERGENCE_TIME_FACTOR = 5.0
#: Box of the random starts, about the bounding box's centre.
CONVERGENCE_BOX = 1.5
#: Random starts inside that box and on its faces.
N_BOX, N_FACES = 32, 16
#: Box of the speed samples, about the bounding box's centre.
SPEED_BOX = 2.0
#: Largest allowed speed, in multiples of the demonstrations' peak speed.
SPEED_FACTOR = 1.5
#: Random speed sample points in the speed box.
N_SPEED = 1024
#: Integration steps per shortest duration, and the most steps of the longest row.
STEPS_PER_DURATION, MAX_STEPS = 40, 800
#: Most Dormand–Prince attempts (accepted and rejected steps) of one row of the check: a row
#: that needs more stops there and fails (the field is too stiff to integrate: its steps fell to
#: the shortest, ``dt``/64, and crawl).  The rows of fitted LASA models (30 shapes × SEDS,
#: diffeo, LMDS, LMDS-diffeo) need at most 304 attempts, those of the realistic suite's 108
#: cells at most 135; the stiff LMDS-diffeo fits of the unseen cases overshoot_2d, loop_2d and
#: spiral_2d (``benches/unseen_suite.py``) up to 14 690, 13 679 and 20 785 without a budget.
STEP_BUDGET = 4 * MAX_STEPS
#: Replace the speed sample at the box points by the model's own speed limit where that proves
#: criterion 3 (:func:`speed_bound`); False: always sample (for tests and side-by-side timings).
USE_SPEED_BOUND = True


def motion_durations(demos: Any) -> np.ndarray:
    """Each demonstration's duration without its resting samples at either end (seconds): the
    span from the time its path leaves the starting rest to the time it reaches the final rest
    (:func:`dsmotion.data.motion.motion_span_array`: distances to the rests against the position
    noise, the onset extrapolated under the minimum-jerk law, smoothing windows at most
    ``SPEED_WINDOW_FRACTION`` of the duration).  A speed threshold, which has to rise above the
    speed noise, measured noisy reaches 25-30 % short (``benches/unseen_cases.py``:
    ``noise_2p5mm``, ``noise_heavy_spike``).  A demonstration that does not move, or has fewer
    than 5 samples, keeps its whole duration."""
    d = as_demonstrations(demos)
    out = []
    for tr in d:
        a, b = motion_span_array(tr.times, tr.positions, SPEED_WINDOW_FRACTION)
        out.append(b - a)
    return np.array(out, dtype=np.float64)


class _Unit:
    """The model seen in units of the data: z = (x − x*)/L, ż = f(x* + L z)/L, so every norm of
    the check is of order 1 whatever the unit (no square overflows at 1e200 or underflows at
    1e-200), and the verdict cannot depend on the unit."""

    def __init__(self, model: Any, goal: np.ndarray, L: float) -> None:
        self.model, self.goal, self.L = model, goal, L

    def velocity_batch(self, Z: np.ndarray) -> np.ndarray:
        return np.asarray(self.model.velocity_batch(self.goal + self.L * Z)) / self.L

    def core_frame(self) -> tuple[Any, np.ndarray, float] | None:
        """``(core model, goal, L)`` for the core's integration kernels (the same map, evaluated
        in the same order), or None when the model is not a core model."""
        if isinstance(self.model, DynamicalSystem):
            return self.model, self.goal, float(self.L)
        return None


def _unit_sets(demos: Demonstrations, lo, hi, goal: np.ndarray, scale: float):
    """``(zdemos, boxed, sbox)``: ``_unit_demos`` of the set with its rest starts; that set with
    its box (lo, hi) mapped, ((lo − x*)/L, (hi − x*)/L), when no start moved (the mapped positions'
    box exactly: fl(fl(x − x*)/L) is monotone in x; not searched again); the speed box."""
    rested = _prepare.with_rest_starts(demos)
    zdemos, zbox = _unit_demos(rested, goal, scale), ((lo - goal) / scale, (hi - goal) / scale)
    centre, half = scaled_box(KnownBox(None, zbox), SPEED_BOX, floor=0.005)
    boxed = KnownBox(zdemos, zbox) if rested is demos else zdemos
    return zdemos, boxed, (centre - half, centre + half)


def _fmt_point(x: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in x) + "]"


def _unit_demos(demos: Demonstrations, goal: np.ndarray, L: float) -> Demonstrations:
    return Demonstrations(
        [
            tr.replace(positions=(tr.positions - goal) / L, velocities=tr.velocities / L)
            for tr in demos
        ],
        goal=np.zeros(demos.dim),
        goal_tolerance=np.inf,
    )


def arrivals_from_starts(model: Any, demonstrations: Any) -> dict[str, Any]:
    """Criterion 1 (for :func:`dsmotion.metrics.demo_arrivals`): the reproduction from every
    demonstration's start (a resting one's mean) and from the probes about it
    (:func:`~._arrival.start_probes`, ``START_RADIUS`` of the extent along ± each axis), each up
    to ``DEMO_TIME_FACTOR`` × the start's allowed duration (:func:`~._arrival.arrival_margins`):
    the acceptance check's rows for criterion 1, integrated the same way.  The starts' figures
    (``arrival_times``, ``rate``, ``worst_time_ratio``, …) and the probes' (``probe_arrival_times``:
    per demonstration the latest probe arrival, None when one does not arrive; ``probe_rate``;
    ``worst_probe_time_ratio``, inf when one does not arrive; ``probe_radius``, data units)."""
    demos = as_demonstrations(demonstrations)
    goal = np.asarray(getattr(model, "goal", demos.goal), dtype=np.float64).reshape(-1)
    if goal.shape != (demos.dim,):
        goal = np.asarray(demos.goal, dtype=np.float64)
    scale = data_scale(demos)
    durations = motion_durations(demos)
    allowed = allowed_durations(demos, durations)
    unit = _Unit(model, goal, scale)
    starts = (_prepare.rest_starts(demos) - goal) / scale
    probes, owner = start_probes(starts, START_RADIUS)
    n = starts.shape[0]
    times, final = arrivals(
        unit,
        np.vstack([starts, probes]),
        np.zeros(demos.dim),
        GOAL_FRACTION,
        DEMO_TIME_FACTOR * np.concatenate([allowed, allowed[owner]]),
        float(durations.min()) / STEPS_PER_DURATION,
    )
    ok = np.isfinite(times)
    latest = latest_probe_arrivals(times[n:], owner, n)
    ratios = [np.inf if t is None else t / d for t, d in zip(latest, durations, strict=True)]
    return {
        "labels": list(demos.labels),
        "durations": [float(x) for x in durations],
        "arrival_times": [float(t) if np.isfinite(t) else None for t in times[:n]],
        "final_distances": [float(x) for x in final[:n] * scale],
        "tolerance": float(GOAL_FRACTION * scale),
        "rate": float(ok[:n].mean()),
        "worst_time_ratio": float(np.max(np.where(ok[:n], times[:n] / durations, np.inf))),
        "worst_distance": float(np.max(final[:n]) * scale),
        "probe_arrival_times": latest,
        "probe_rate": float(ok[n:].mean()) if probes.size else 1.0,
        "worst_probe_time_ratio": float(max(ratios, default=0.0)),
        "probe_radius": float(START_RADIUS * scale),
    }


def check_acceptance(
    model: Any,
    demonstrations: Any,
    *,
    seed: int = 0,
    vpeak: float | None = None,
    fidelity_threshold: float = FIDELITY_THRESHOLD,
) -> AcceptanceReport:
    """Check ``model`` against ``demonstrations`` (module docstring).

    Parameters
    ----------
    model : VectorField
        Anything with ``velocity_batch`` (and ``goal``; else the demonstrations' goal is used).
    demonstrations : Demonstrations or Trajectory
        The data as the user gave it to ``fit`` (before rest trimming: the starts are the user's).
    seed : int
        Seed of the random starts and speed samples.
    vpeak : float, optional
        ``dsmotion.learners._prepare.peak_speed(demonstrations)`` when the caller has computed it
        already (a learner that set its speed limit from it); computed here otherwise.
    fidelity_threshold : float
        Largest fidelity (DTW per point over the extent) of a faithful model.

    Returns
    -------
    AcceptanceReport

    Raises
    ------
    InvalidInputError
        ``model`` has no ``velocity_batch``, its dimension or goal does not match the data,
        ``seed`` is not an int, or ``vpeak`` or ``fidelity_threshold`` is not positive, finite.
    """
    t0 = time.perf_counter()
    demos = as_demonstrations(demonstrations)
    goal, threshold = _check_inputs(model, demos, seed), check_threshold(fidelity_threshold)
    with _progress.task("acceptance check", total=3) as task:
        rng = np.random.default_rng(int(seed))
        lo, hi = demos.bounding_box()
        scale = box_extent(lo, hi)
        vpeak = peak_speed(demos) if vpeak is None else check_threshold(vpeak, "vpeak")
        durations = motion_durations(demos)
        task.advance()
        # in units of the data (z = (x − x*)/L): goal 0, tolerance 0.01; a flat dimension (a
        # planar motion in 3-D) still gets a box of 1 % of the extent
        unit = _Unit(model, goal, scale)
        zdemos, boxed, sbox = _unit_sets(demos, lo, hi, goal, scale)
        run = _integrate(unit, boxed, durations, rng, sbox, allowed_durations(demos, durations))
        task.advance()
        bound = speed_bound(model, vpeak)
        vmax, vat = run.vmax, run.vmax_at
        if bound is None:
            vs, vsat = _sampled_speed(unit, zdemos, sbox, rng)
            if not run.vmax > vs:
                vmax, vat = vs, vsat
        task.advance()
    ratio, run.final = vmax / (vpeak / scale), run.final * scale
    n_demo = demos.n_demos
    failures = _failures(
        run, durations, demos.labels, goal, scale, vmax * scale, goal + scale * vat, ratio, vpeak
    )
    rt = run.random_times()
    return AcceptanceReport(
        accepted=not failures,
        arrival_times=tuple(float(x) if np.isfinite(x) else None for x in run.times[:n_demo]),
        demo_durations=tuple(float(x) for x in durations),
        final_distances=tuple(float(x) for x in run.final[:n_demo]),
        goal_tolerance=float(GOAL_FRACTION * scale),
        convergence_rate=float(np.isfinite(rt).mean()) if rt.size else 1.0,
        peak_speed_ratio=float(ratio),
        failures=tuple(failures),
        seconds=time.perf_counter() - t0,
        labels=tuple(demos.labels),
        peak_speed=float(vpeak),
        n_random_starts=int(rt.size),
        speed_bound=math.nan if bound is None else bound,
        **report_fields(unit, zdemos, run.times, run.horizons, threshold, GOAL_FRACTION),
        **run.allowance_fields(),
    )


def _check_inputs(model: Any, demos: Demonstrations, seed: Any) -> np.ndarray:
    """The model's goal, after checking the arguments of :func:`check_acceptance`."""
    if not callable(getattr(model, "velocity_batch", None)):
        raise InvalidInputError(
            f"invalid argument `model`: {type(model).__name__} has no velocity_batch method"
        )
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise InvalidInputError(f"invalid argument `seed`: expected an int, got {seed!r}")
    goal = np.asarray(getattr(model, "goal", demos.goal), dtype=np.float64).reshape(-1)
    if goal.shape != (demos.dim,) or not np.all(np.isfinite(goal)):
        raise InvalidInputError(
            f"invalid argument `model`: its goal {goal.tolist()} does not fit {demos.dim}-D data"
        )
    return goal


@dataclass
class _Run:
    """The integration of :func:`check_acceptance`: demonstration starts first, then the random
    ones, then the probes about the demonstration starts (``probe_owner``: whose)."""

    times: np.ndarray
    final: np.ndarray
    horizons: np.ndarray
    randoms: np.ndarray
    vmax: float
    vmax_at: Any
    #: Rows that used up :data:`STEP_BUDGET` before they arrived or ran out of time, and where
    #: each row ended (units of the data).
    exhausted: np.ndarray
    ends: np.ndarray
    n_demo: int
    probes: np.ndarray
    probe_owner: np.ndarray

    def random_slice(self) -> slice:
        return slice(self.n_demo, self.n_demo + self.randoms.shape[0])

    def random_times(self) -> np.ndarray:
        return self.times[self.random_slice()]

    def probe_rows(self, i: int) -> np.ndarray:
        """The rows of the probes about demonstration ``i``'s start."""
        return self.random_slice().stop + np.flatnonzero(self.probe_owner == i)

    def allowance_fields(self) -> dict[str, Any]:
        """The report's ``allowed_durations`` and ``probe_arrival_times``."""
        allowed = self.horizons[: self.n_demo] / DEMO_TIME_FACTOR
        return {
            "allowed_durations": tuple(float(x) for x in allowed),
            "probe_arrival_times": tuple(self.probe_worst()),
        }

    def probe_worst(self) -> list[float | None]:
        """Per demonstration, the latest probe arrival (None: a probe did not arrive)."""
        first = self.random_slice().stop
        return latest_probe_arrivals(self.times[first:], self.probe_owner, self.n_demo)


def _integrate(
    unit: _Unit, zdemos: Demonstrations, durations: np.ndarray, rng, sbox, allowed=None
) -> _Run:
    """Criteria 1 and 2 (in units of the data): the rollouts from the demonstrations' starts,
    from the random starts in the convergence box and from the probes about the demonstration
    starts (:func:`~._arrival.start_probes`), with the speed met on the way; criterion 1 allows
    ``DEMO_TIME_FACTOR`` × each ``allowed`` duration (:func:`~._arrival.allowed_durations`;
    None: ``durations``, no margin), from a start and from its probes alike."""
    allowed = durations if allowed is None else allowed
    randoms = box_starts(zdemos, N_BOX, rng, n_faces=N_FACES)
    randoms = randoms[np.linalg.norm(randoms, axis=1) > GOAL_FRACTION]
    probes, owner = start_probes(zdemos.starts(), START_RADIUS)
    horizons = np.concatenate(
        [
            DEMO_TIME_FACTOR * allowed,
            np.full(randoms.shape[0], CONVERGENCE_TIME_FACTOR * float(durations.max())),
            DEMO_TIME_FACTOR * allowed[owner],
        ]
    )
    dt = max(
        float(durations.min()) / STEPS_PER_DURATION,
        CONVERGENCE_TIME_FACTOR * float(durations.max()) / MAX_STEPS,
    )
    starts = np.vstack([zdemos.starts(), randoms, probes])
    zgoal = np.zeros(zdemos.dim)
    times, final, vmax, vat, _, exhausted, ends = arrivals(
        unit,
        starts,
        zgoal,
        GOAL_FRACTION,
        horizons,
        dt,
        speed_box=sbox,
        max_steps=STEP_BUDGET,
        return_steps=True,
    )
    n_demo = zdemos.n_demos
    return _Run(times, final, horizons, randoms, vmax, vat, exhausted, ends, n_demo, probes, owner)


def speed_bound(model: Any, vpeak: float) -> float | None:
    """The speed-limit certificate of criterion 3: ``max_speed / vpeak`` when ``model`` is a core
    :class:`~dsmotion.SpeedLimitedDS` whose limit is at most ``SPEED_FACTOR`` times the
    demonstrations' peak speed ``vpeak`` (with a margin of 1e-9 for rounding), else None.

    Such a model cannot fail the speed sample: where the core returns a velocity it is either its
    base's (when ``‖f‖ ≤ max_speed``) or ``max_speed · (f/m)/‖f/m‖`` (``saturation.rs``,
    ``limit_speed``), of norm ``max_speed`` to a few ulps, and a non-finite velocity is never
    returned (``velocity_batch`` raises instead), so the sample's largest speed is at most
    ``max_speed (1 + 1e-15)``: the criterion holds at every point of the box, the sampled ones
    included, and the sample (a chain inverse per point for a diffeomorphic model) is skipped
    when :data:`USE_SPEED_BOUND` is set.  The speeds met on the rollouts are still observed.
    A model without a limit, or with one above the allowed speed, is sampled as before.
    """
    if not USE_SPEED_BOUND or not isinstance(model, DynamicalSystem):
        return None
    if model.kind != "speed_limited":
        return None
    ratio = float(model.max_speed) / float(vpeak)
    return ratio if ratio <= SPEED_FACTOR * (1.0 - 1e-9) else None


def _sampled_speed(unit: _Unit, zdemos: Demonstrations, sbox, rng) -> tuple[float, np.ndarray]:
    """Criterion 3 at ``N_SPEED`` random points of the speed box and at the demonstration points:
    the largest speed met (units of the data; inf for a non-finite velocity) and where."""
    P = sbox[0] + (sbox[1] - sbox[0]) * rng.uniform(0.0, 1.0, size=(N_SPEED, zdemos.dim))
    demo_pts = [tr.positions[:: max(1, tr.n_points // 200)] for tr in zdemos]
    P = np.vstack([P, *demo_pts])
    sp = np.linalg.norm(unit.velocity_batch(P), axis=1)
    sp = np.where(np.isfinite(sp), sp, np.inf)
    j = int(np.argmax(sp))
    return float(sp[j]), P[j]


def _failures(run, durations, labels, goal, scale, vmax, vat, ratio, vpeak) -> list[str]:
    """One line per failed criterion, with the numbers (data units)."""
    tol = GOAL_FRACTION * scale
    failures = []
    for i, worst in enumerate(run.probe_worst()):
        if not np.isfinite(run.times[i]):
            failures.append(_demo_failure(run, i, labels[i], durations[i], tol, goal, scale))
        elif worst is None:
            failures.append(_probe_failure(run, i, labels[i], durations[i], tol, goal, scale))
    rs = run.random_slice()
    rt = run.times[rs]
    reached = np.isfinite(rt)
    if not reached.all():
        rate = float(reached.mean())
        worst = int(np.argmax(np.where(reached, -np.inf, run.final[rs])))
        failures.append(
            f"{int((~reached).sum())} of {rt.size} random starts in the {CONVERGENCE_BOX:g}x box "
            f"did not reach the goal within {CONVERGENCE_TIME_FACTOR * durations.max():.4g} s "
            f"(convergence rate {rate:.4f}; e.g. from "
            f"{_fmt_point(goal + scale * run.randoms[worst])}, still "
            f"{run.final[rs.start + worst]:.4g} away)" + _stiff_randoms(run, goal, scale)
        )
    if not ratio <= SPEED_FACTOR:
        failures.append(
            f"speed {vmax:.4g} at {_fmt_point(vat)} in the {SPEED_BOX:g}x box is {ratio:.3g}x the "
            f"demonstrations' peak speed {vpeak:.4g} (at most {SPEED_FACTOR:g}x allowed)"
        )
    return failures


def _demo_failure(run, i: int, label: str, duration: float, tol: float, goal, scale) -> str:
    """The failure of criterion 1 from the start of demonstration ``i`` (data units)."""
    if run.exhausted[i]:
        return (
            f"from the start of {label!r} the integration needed more than {STEP_BUDGET} steps "
            f"before reaching the goal: the field is stiff near "
            f"{_fmt_point(goal + scale * run.ends[i])} (the steps fell to the shortest; stopped "
            f"there, {run.final[i]:.4g} from the goal, tolerance {tol:.4g}, within the "
            f"{run.horizons[i]:.4g} s allowed)"
        )
    return (
        f"from the start of {label!r} the model is still {run.final[i]:.4g} from the goal "
        f"after {_allowed(run.horizons[i], duration)} (tolerance {tol:.4g}, 1 % of the extent "
        f"{scale:.4g})"
    )


def _allowed(horizon: float, duration: float) -> str:
    """The time criterion 1 allowed, with how it is made."""
    margin = 100.0 * (1.0 - horizon / (DEMO_TIME_FACTOR * duration))
    return (
        f"{horizon:.4g} s = {DEMO_TIME_FACTOR:g}x the demonstration's {duration:.4g} s less "
        f"{margin:.2g} % for the duration's uncertainty"
    )


def _probe_failure(run, i: int, label: str, duration: float, tol: float, goal, scale) -> str:
    """The failure of criterion 1 from a point about the start of demonstration ``i``."""
    rows = run.probe_rows(i)
    j = rows[int(np.argmax(np.where(np.isfinite(run.times[rows]), -np.inf, run.final[rows])))]
    k = j - run.random_slice().stop
    stiff = " (the integration ran out of steps there: the field is stiff)" * bool(run.exhausted[j])
    return (
        f"from {_fmt_point(goal + scale * run.probes[k])}, {100 * START_RADIUS:g} % of the "
        f"extent from the start of {label!r} (which arrives in {run.times[i]:.4g} s), the model "
        f"is still {run.final[j]:.4g} from the goal after {_allowed(run.horizons[j], duration)}"
        f"{stiff}: it is slow on that side of the start (tolerance {tol:.4g})"
    )


def _stiff_randoms(run, goal: np.ndarray, scale: float) -> str:
    """The part of criterion 2's failure about random starts that ran out of steps, or ""."""
    rs = run.random_slice()
    ex = np.flatnonzero(run.exhausted[rs])
    if ex.size == 0:
        return ""
    j = ex[0]
    return (
        f"; {ex.size} of them stopped after {STEP_BUDGET} integration steps, the field too "
        f"stiff to integrate (e.g. from {_fmt_point(goal + scale * run.randoms[j])}, stopped "
        f"near {_fmt_point(goal + scale * run.ends[rs.start + j])})"
    )


def finish_fit(
    learner: Any,
    model: Any,
    demonstrations: Any,
    report: AcceptanceReport | None = None,
    *,
    vpeak: float | None = None,
) -> AcceptanceReport | None:
    """Run :func:`check_acceptance` on the learner's final ``model`` and record it.

    Sets ``learner.result_.acceptance`` (the report) and ``learner.result_.accepted``, and warns
    :class:`~dsmotion.errors.FitWarning` with the failing numbers when the check fails, and
    :class:`~dsmotion.errors.ShapeWarning` when a reproduction does not follow its demonstration
    (the report's ``faithful``); the warnings point at the user's code that called ``fit``.

    A learner whose ``_skip_acceptance`` is true is not checked (returns None): LMDS sets it on
    the base learner it fits, because it checks its own final model instead.

    Parameters
    ----------
    learner : object
        Its ``result_`` (set by its ``fit``) receives the two attributes.
    model : VectorField
        The model ``fit`` returns.
    demonstrations : Demonstrations or Trajectory
        The data as given to ``fit``.
    report : AcceptanceReport, optional
        ``check_acceptance(model, demonstrations, seed=0)`` when the learner has computed it
        already (SEDS checks every candidate); computed here otherwise.
    vpeak : float, optional
        The demonstrations' peak speed, when the learner has computed it (for the check).

    Returns
    -------
    AcceptanceReport or None
    """
    if getattr(learner, "_skip_acceptance", False):
        return None
    if report is None:
        report = check_acceptance(model, demonstrations, seed=0, vpeak=vpeak)
    res = getattr(learner, "result_", None)
    if res is not None:
        res.acceptance = report
        res.accepted = report.accepted
    if not report.accepted:
        warnings.warn(
            FitWarning(
                f"{type(learner).__name__}: the fitted model failed the acceptance check: "
                + report.message()
            ),
            stacklevel=user_stacklevel(),
        )
    if not report.faithful:
        warnings.warn(shape_message(learner, report), stacklevel=user_stacklevel())
    return report
