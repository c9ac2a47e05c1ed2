r"""Fidelity: how well a fitted model's reproductions follow the demonstrations (issue 10's
promise that a model that fails on the user's data never fails silently, for the shape).

The acceptance check (:mod:`dsmotion.learners.acceptance`) tests arrival, convergence and
speed. A model can pass all three and still draw another path than the one demonstrated (the
heuristic diffeomorphic fit on a spiral cuts its turns short). This module measures that, for
every demonstration, in the check's units of the data (``z = (x − x*)/L``, ``L`` the data's
extent): the measure is unit- and offset-free by construction.

The measure
-----------
For demonstration ``i`` with start ``z_i(0)``:

1. **The reproduction**: the model's path from ``z_i(0)`` up to the time the check's
   Dormand–Prince rollout from that start came within the goal tolerance (``GOAL_FRACTION`` of
   the extent), or up to the check's horizon ``DEMO_TIME_FACTOR × duration`` when it did not
   (the check's rollout sets the span, so the reproduction is the whole approach whatever speed
   the model moves at), stopped within the goal tolerance. A chain model under scalar speed
   layers: its exact path ``x* + S⁻¹ Φ(exp(−B τ) y₀)`` (:func:`latent_paths`; in the core,
   ``_core.fidelity_latent_paths``). Another core model: the Dormand–Prince pair of the check
   with every accepted step recorded, at least ``N_STEPS`` steps over the span
   (``_core.fidelity_paths``). Any other model: ``N_STEPS`` RK4 steps over the span
   (:func:`dsmotion.learners._convergence.reach_goal`).
2. **The demonstration's path**: its samples up to the first one within the goal tolerance (the
   part the reproduction is compared with; the rest at the goal is not).
3. Both curves are **thinned** (a sample closer than ``MIN_SPACING`` of the extent to the last
   one kept is dropped, the last sample is always kept: a resting start and sensor noise below
   that spacing add no length) and **resampled** at ``N_CURVE`` points equally spaced in arc
   length (linear interpolation along the thinned polyline).
4. The fidelity is their **dynamic time warping distance** (Sakoe & Chiba 1978, *IEEE Trans.
   ASSP* 26(1), Euclidean cost; :mod:`dsmotion.metrics.dtw`) divided by ``N_CURVE``: the mean
   distance between matched points, as a fraction of the extent.

Why this measure. DTW per point over the extent is what the project's independent judges report
for the shape (``benches/unseen_suite.py``, ``benches/realistic_suite.py``; DTW is the usual
reproduction measure on LASA, e.g. Rana et al. 2020, *Euclideanizing flows*, L4DC), so the
threshold keeps its meaning. Taken on curves resampled in arc length, it compares the paths
only: it does not depend on the sampling rate (the judge's time-even samples would pile up at a
rest or where a model is slow and weigh those places more), nor on timing (the check's arrival
criterion already bounds the time, within ``DEMO_TIME_FACTOR``). The thinning keeps the arc
length of a noisy recording near that of its path (2.5 mm of noise at 100 Hz would otherwise
double it). DTW (unlike the discrete Fréchet distance, Eiter & Mannila 1994, a maximum) averages
over the path, so one noise spike of the recording does not decide the verdict, and it keeps the
order of the points (a nearest-point distance would accept a path travelled the wrong way).

Cost: per demonstration, one chain inverse and the chain's forward map at ``N_LATENT`` points
(and the midpoints of long chords) for a chain model, or an adaptive Dormand–Prince rollout
(seven field evaluations per step) for another core model; then a DTW of ``N_CURVE × N_CURVE``
cells. The thinning, resampling and DTW run in the core (``_core.fidelity_path_distances``) or,
with :data:`USE_CORE` False, in the NumPy reference here (:func:`path_distance`,
:func:`latent_paths`); the two agree to rounding.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from dsmotion import _core
from dsmotion._core import DynamicalSystem
from dsmotion.errors import InvalidInputError, ShapeWarning
from dsmotion.metrics.dtw import dtw_distances

from ._convergence import reach_goal

__all__ = [
    "FIDELITY_THRESHOLD",
    "MIN_SPACING",
    "N_CURVE",
    "N_STEPS",
    "check_threshold",
    "demo_paths",
    "fidelities",
    "path_distance",
    "report_fields",
    "resample_path",
    "shape_message",
]

#: Largest allowed fidelity (DTW per point over the extent) of a reproduction; above it the fit
#: gets a :class:`~dsmotion.errors.ShapeWarning` (calibration: docs/realistic-data.md §7).
FIDELITY_THRESHOLD = 0.175
#: Points of the arc-length resampled curves.
N_CURVE = 64
#: Fewest steps of a reproduction over its span (the check's arrival time from its start): the
#: core's Dormand–Prince paths take steps of at most span/N_STEPS; a model the core does not
#: evaluate is integrated by N_STEPS RK4 steps.
N_STEPS = 64
#: Local error of a Dormand–Prince step relative to the distance to the goal, and the most
#: attempts per row (the acceptance check's ``STEP_BUDGET``).
STEP_TOL, MAX_ATTEMPTS = 1e-4, 3200
#: Samples of a chain model's latent path (:func:`latent_paths`): first ``N_LATENT``, then
#: segments longer than ``LATENT_CHORD`` of the extent halved, ``LATENT_ROUNDS`` times at most.
N_LATENT, LATENT_CHORD, LATENT_ROUNDS = 33, 0.03, 4
#: Thinning of the curves before resampling, as a fraction of the extent.
MIN_SPACING = 0.005
#: Chain paths, thinning, resampling and DTW in the core (``_core.fidelity_latent_paths``,
#: ``_core.fidelity_path_distances``); False: the NumPy references :func:`latent_paths` and
#: :func:`path_distance` (for parity tests and side-by-side timings).
USE_CORE = True


def check_threshold(value: Any, name: str = "fidelity_threshold") -> float:
    """``value`` as a positive finite float, else an :class:`InvalidInputError` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidInputError(f"invalid argument `{name}`: expected a number, got {value!r}")
    v = float(value)
    if not (v > 0 and math.isfinite(v)):
        raise InvalidInputError(f"invalid argument `{name}`: {v!r} is not positive and finite")
    return v


def resample_path(points: np.ndarray, n: int = N_CURVE, spacing: float = MIN_SPACING) -> np.ndarray:
    """``points`` (m, d) thinned (a point closer than ``spacing`` to the last one kept is dropped;
    the last point is always kept) and resampled at ``n`` points equally spaced in arc length
    (linear interpolation); a curve of no length gives ``n`` copies of its first point."""
    P = np.asarray(points, dtype=np.float64)
    keep = [0]
    last = P[0]
    m = P.shape[0]
    for j in range(1, m):
        step = float(np.sqrt(np.sum((P[j] - last) ** 2)))
        if step > 0 and (step >= spacing or j == m - 1):
            keep.append(j)
            last = P[j]
    Q = P[keep]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(Q, axis=0), axis=1))])
    if not s[-1] > 0:
        return np.repeat(Q[:1], n, axis=0)
    u = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(u, s, Q[:, c]) for c in range(Q.shape[1])])


def path_distance(
    demo: np.ndarray, repro: np.ndarray, n: int = N_CURVE, spacing: float = MIN_SPACING
) -> float:
    """The fidelity of one reproduction (module docstring, steps 3–4): DTW between the two
    curves resampled by :func:`resample_path`, divided by ``n`` (units of its inputs)."""
    a, b = resample_path(demo, n, spacing), resample_path(repro, n, spacing)
    return dtw_distances([a], [b])[0] / n


def demo_paths(zdemos: Any, tol: float) -> list[np.ndarray]:
    """Each demonstration's samples (units of the data) up to the first within ``tol`` of the
    goal (the origin), that one included; the whole demonstration when none is."""
    return [_cut(tr.positions, tol) for tr in zdemos]


def _chain(model: Any) -> Any:
    """The diffeomorphic DS inside ``model`` when the reproduction can follow its latent path
    (a core chain model under scalar speed layers only, ``_core.latent_form``), else None."""
    if not isinstance(model, DynamicalSystem) or _core.latent_form(model) is None:
        return None
    while model.kind != "diffeomorphic":
        model = model.base
    return model


def latent_paths(dm: Any, starts: np.ndarray, goal: np.ndarray, L: float) -> list[np.ndarray]:
    """The paths of the chain model ``dm`` from ``starts`` (units of the data: ``x = goal + L z``),
    one (m_i, d) array per start in units of the data, each ending at the image of the latent
    origin.

    For ``f(x) = −S⁻¹ J_Φ(y) B y``, ``y = Φ⁻¹(S(x − x*))`` (Ahonen 2018, Eq. 3.32) under positive
    scalar speed layers ``c(x)``, a solution's latent state obeys ``ẏ = −c B y``: the path of
    ``ẏ = −B y`` travelled at another speed, ``y(τ) = exp(−B τ) y₀`` (``rust/core/src/latent.rs``).
    Its image ``x* + S⁻¹ Φ(y(τ))`` is the reproduction's path, exactly. It is sampled at
    ``τ = −ln(s)/λ`` (``λ`` the slowest rate of ``B``; for ``B = b I``, ``y = s y₀``, on the
    latent ray) for ``N_LATENT`` values of ``s`` evenly spaced in [0, 1], and every segment
    longer than ``LATENT_CHORD`` of the extent is halved, ``LATENT_ROUNDS`` times at most (a chain
    that winds tightly near the goal gets its samples there).
    """
    p = dm.params
    S, B = np.asarray(p["scaling"], np.float64), np.asarray(p["base"], np.float64)
    xg = np.asarray(dm.goal, np.float64)
    d = starts.shape[1]
    Y0 = np.array([dm.latent(goal + L * z) for z in starts])
    iso = bool(np.all(B == B[0, 0] * np.eye(d)))
    lam, V = (None, None) if iso else np.linalg.eig(B)

    def image(s_rows: list[np.ndarray]) -> list[np.ndarray]:
        Y = np.vstack([_latent_at(s, y0, iso, lam, V) for s, y0 in zip(s_rows, Y0)])
        X = (np.linalg.solve(S, dm.chain.forward_batch(Y).T).T + xg - goal) / L
        return np.split(X, np.cumsum([s.size for s in s_rows])[:-1])

    s_rows = [np.linspace(1.0, 0.0, N_LATENT)] * len(Y0)
    paths = image(s_rows)
    for _ in range(LATENT_ROUNDS):
        mids = []
        for s, Z in zip(s_rows, paths):
            long = np.flatnonzero(np.linalg.norm(np.diff(Z, axis=0), axis=1) > LATENT_CHORD)
            mids.append(0.5 * (s[long] + s[long + 1]))
        if not any(m.size for m in mids):
            break
        new = image(mids)
        for i, (m, Zm) in enumerate(zip(mids, new)):
            order = np.argsort(-np.concatenate([s_rows[i], m]), kind="stable")
            s_rows[i] = np.concatenate([s_rows[i], m])[order]
            paths[i] = np.vstack([paths[i], Zm])[order]
    return paths


def _latent_at(s: np.ndarray, y0: np.ndarray, iso: bool, lam: Any, V: Any) -> np.ndarray:
    """``exp(−B τ) y₀`` at ``τ = −ln(s)/λ_min`` (:func:`latent_paths`), s = 0 at the origin."""
    if iso:
        return s[:, None] * y0[None, :]
    tau = -np.log(np.maximum(s, 1e-300)) / float(np.min(lam.real))
    c = np.linalg.solve(V, y0.astype(complex))
    Y = ((V[None, :, :] * np.exp(-np.outer(tau, lam))[:, None, :]) @ c).real
    Y[s <= 0.0] = 0.0
    return Y


def reproductions(unit: Any, starts: np.ndarray, spans: np.ndarray, tol: float) -> list[np.ndarray]:
    """The model's paths from ``starts`` (units of the data), start first, one (m_i, d) array
    each: a chain model's exact path (:func:`latent_paths`); another core model's Dormand–Prince
    path up to ``spans`` (one per row) or within ``tol`` of the goal (``_core.fidelity_paths``: every
    accepted step, at least ``N_STEPS`` of them, local error ``STEP_TOL`` of the distance to
    the goal); any other model's RK4 solution of ``N_STEPS`` steps over ``spans``."""
    frame = unit.core_frame() if hasattr(unit, "core_frame") else None
    d = starts.shape[1]
    if frame is not None:
        core, goal, L = frame
        if USE_CORE:
            got = _core.fidelity_latent_paths(
                core, starts, goal, L, N_LATENT, LATENT_CHORD, LATENT_ROUNDS
            )
            if got is not None:
                return np.split(got[0], got[1][1:-1])
        else:
            dm = _chain(core)
            if dm is not None:
                return latent_paths(dm, starts, goal, L)
        P, offsets = _core.fidelity_paths(
            core, starts, np.zeros(d), tol, spans, goal, L, STEP_TOL, MAX_ATTEMPTS, N_STEPS
        )
        return np.split(P, offsets[1:-1])
    n = starts.shape[0]
    _, samples = reach_goal(unit, starts, np.zeros(d), 0.0, spans / N_STEPS, N_STEPS, N_STEPS)
    samples = np.asarray(samples, dtype=np.float64).reshape(-1, N_STEPS, d)
    if samples.shape[0] != n:  # a row starting exactly at the goal: no reproduction to compare
        full = np.repeat(starts[:, None, :], N_STEPS, axis=1)
        moving = np.flatnonzero(np.linalg.norm(starts, axis=1) > 0.0)
        full[moving] = samples
        samples = full
    return list(np.concatenate([starts[:, None, :], samples], axis=1))


def _cut(P: np.ndarray, tol: float) -> np.ndarray:
    """``P`` up to its first point within ``tol`` of the origin, that one included."""
    near = np.flatnonzero(np.linalg.norm(P, axis=1) <= tol)
    return P[: near[0] + 1] if near.size else P


def fidelities(
    unit: Any, zdemos: Any, arrival_times: np.ndarray, horizons: np.ndarray, tol: float
) -> np.ndarray:
    """The fidelity of the reproduction from each demonstration's start (module docstring), in
    units of the data: one float per demonstration (inf when the reproduction is not finite)."""
    times = np.asarray(arrival_times, dtype=np.float64)
    spans = np.where(np.isfinite(times) & (times > 0), times, np.asarray(horizons, np.float64))
    starts = np.vstack([tr.positions[:1] for tr in zdemos])
    R = reproductions(unit, starts, spans, tol)
    demos = demo_paths(zdemos, tol)
    repros = [_cut(Q, tol) for Q in R]
    if USE_CORE:
        out = _core_distances(demos, repros)
    else:
        out = np.array([path_distance(P, Q) for P, Q in zip(demos, repros)])
    return np.where(np.isfinite(out), out, np.inf)


def _core_distances(demos: list[np.ndarray], repros: list[np.ndarray]) -> np.ndarray:
    """:func:`path_distance` of every pair by the core (``_core.fidelity_path_distances``): the
    reproductions, cut to different lengths, padded with their last point (no length added)."""
    m = max(Q.shape[0] for Q in repros)
    R = np.stack([np.vstack([Q, np.repeat(Q[-1:], m - Q.shape[0], axis=0)]) for Q in repros])
    offsets = np.concatenate([[0], np.cumsum([P.shape[0] for P in demos])]).tolist()
    return np.asarray(
        _core.fidelity_path_distances(np.vstack(demos), offsets, R, MIN_SPACING, N_CURVE)
    )


def report_fields(
    unit: Any,
    zdemos: Any,
    times: np.ndarray,
    horizons: np.ndarray,
    threshold: float,
    tol: float,
) -> dict[str, Any]:
    """The fidelity fields of an acceptance report: :func:`fidelities` from the demonstrations'
    starts over the check's arrival times ``times`` (its ``horizons`` where a start did not
    arrive; the first ``len(zdemos)`` entries are the demonstrations'), their worst, the
    threshold and the verdict."""
    n = zdemos.n_demos
    fid = fidelities(unit, zdemos, times[:n], horizons[:n], tol).tolist()
    worst = max(fid)
    return {
        "fidelity": tuple(fid),
        "worst_fidelity": worst,
        "fidelity_threshold": threshold,
        "faithful": worst <= threshold,
    }


#: What to try, by learner class (the message's last sentence).
_ADVICE = {
    "LinearBaseline": "method 'seds', 'diffeo_refined' or 'lmds' (a linear DS follows straight "
    "paths only)",
    "Diffeomorphic": "method 'diffeo_refined' (the cosine refinement of the chain) or 'lmds'",
    "SEDS": "more components (n_components), or method 'lmds' over SEDS",
    "LMDS": "method 'lmds_diffeo', or more GP points",
}


def shape_message(learner: Any, report: Any) -> ShapeWarning:
    """The :class:`ShapeWarning` of a report that is not ``faithful``: the demonstration whose
    reproduction is worst, its figure, the threshold, how many others exceed it and what to try.
    """
    fid = np.asarray(report.fidelity, dtype=np.float64)
    i = int(np.argmax(np.where(np.isnan(fid), np.inf, fid)))
    labels = report.labels or tuple(f"demonstration {k}" for k in range(fid.size))
    over = int(np.sum(~(fid <= report.fidelity_threshold)))
    name = type(learner).__name__
    figure = (
        "is not finite"
        if not np.isfinite(fid[i])
        else f"is {fid[i]:.3g} of the data's extent away from it (DTW per point)"
    )
    advice = _ADVICE.get(name, "another method")
    if name == "Diffeomorphic" and getattr(learner, "refine", None):
        advice = "method 'lmds' or 'lmds_diffeo'"
    return ShapeWarning(
        f"{name}: the model does not follow the demonstrations' shape: the reproduction from the "
        f"start of {labels[i]!r} {figure}, above the fidelity threshold "
        f"{report.fidelity_threshold:.3g} ({over} of {fid.size} demonstrations above it; "
        f"`fidelity_threshold` of check_acceptance). The model is still "
        f"{'accepted' if report.accepted else 'not accepted'} on arrival, convergence and "
        f"speed. To follow the shape more closely, try {advice}; demonstrations that disagree with "
        "each other (different paths from nearby starts) cannot all be followed."
    )
