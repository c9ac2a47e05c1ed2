r"""The realistic-data suite: every learner on every synthetic recording, judged independently.

For each (method, case) — cases from :mod:`dsmotion.data.synthetic` — the learner
``make_learner(method)`` is fitted with its **default** options on the case as recorded (rests,
noise, units and all), the warnings it issues are recorded, and the fitted model is measured by
:func:`measure`, which does not use the learners' own acceptance check
(:mod:`dsmotion.learners.acceptance`); the two are compared by the test suite
(``tests/test_realistic.py``).

What is measured (issue 10, the acceptance criteria):

``arrival_ratio``
    max over demonstrations of (time until the reproduction from the demonstration's first
    sample is within ``goal_tolerance`` of the goal) / (that demonstration's *motion* duration);
    ``None`` when some reproduction does not arrive within twice that duration.  The motion
    duration is the time between the first and the last sample faster than 1 % of the
    demonstration's peak speed, measured on the noise-free twin of the case (same seed, noise
    0), so a resting start or end does not lengthen the allowance.
``final_distance``
    max over demonstrations of ‖x̂(2 T_n) − x*‖ / extent, x* the data's goal (the mean of the
    final samples), extent the largest side of the data's bounding box.
``peak_speed_ratio``
    max of ‖f(x)‖ over 20 000 points drawn uniformly (seeded) in the box twice the data's
    bounding box (same centre), and over the data's own samples, divided by the demonstrations'
    peak speed (of the noise-free twin: noise does not raise the allowance).
``dtw``
    mean over demonstrations of the DTW distance (Sakoe & Chiba 1978, Euclidean cost,
    :func:`dsmotion.metrics.dtw_distance`) between the demonstration and the reproduction sampled at
    its times, both taken at ≤ 400 samples evenly spaced in time, divided by the number of
    demonstration samples and by the extent: the mean distance per point, as a fraction of the
    extent.
``passed``
    arrival_ratio ≤ 2, final_distance ≤ 0.01 and peak_speed_ratio ≤ 1.5.

:func:`run_suite` runs cells in worker processes (one cell per job), :func:`suite_markdown` writes
the table (docs/realistic-data.md).
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import time
import traceback
import warnings
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

from dsmotion.errors import InvalidInputError

__all__ = [
    "ARRIVAL_LIMIT",
    "GOAL_TOLERANCE",
    "PEAK_SPEED_LIMIT",
    "REFERENCE_METHODS",
    "SUITE_METHODS",
    "cases_markdown",
    "measure",
    "run_cell",
    "run_suite",
    "suite_markdown",
]

#: Methods judged by the suite.  ``linear`` (ẋ = −k(x − x*), k from the data's time scale) is
#: judged too: it can meet the arrival and speed criteria, though it fits no shape (its DTW column
#: shows it).
SUITE_METHODS: tuple[str, ...] = (
    "linear",
    "seds",
    "diffeo",
    "diffeo_refined",
    "lmds",
    "lmds_diffeo",
)
#: Methods run for reference only (none at present).
REFERENCE_METHODS: tuple[str, ...] = ()

GOAL_TOLERANCE = 0.01  #: fraction of the extent
ARRIVAL_LIMIT = 2.0  #: times the demonstration's motion duration
PEAK_SPEED_LIMIT = 1.5  #: times the demonstrations' peak speed
_BOX_POINTS = 20000
_DTW_POINTS = 400
_ROLLOUT_STEPS = 1000


def _extent(demos: Any) -> float:
    lo, hi = demos.bounding_box()
    return float(np.max(np.asarray(hi) - np.asarray(lo)))


def _motion_durations(demos: Any) -> np.ndarray:
    out = []
    for tr in demos:
        speed = np.linalg.norm(tr.velocities, axis=1)
        moving = np.flatnonzero(speed >= 0.01 * float(speed.max()))
        out.append(
            float(tr.times[moving[-1]] - tr.times[moving[0]]) if moving.size > 1 else tr.duration
        )
    return np.array(out)


def _clean_twin(case: str | None, demos: Any) -> Any:
    if case is None:
        return demos
    from dsmotion.data.synthetic import SYNTHETIC_CASES, CaseSpec

    spec = SYNTHETIC_CASES[case]
    if not (spec.params.get("noise") or spec.params.get("joint_noise")):
        return demos
    params = {k: v for k, v in spec.params.items() if k not in ("noise", "joint_noise")}
    return CaseSpec(spec.name + "_clean", spec.family, params).build()


def _peak_speed(demos: Any) -> float:
    return float(max(np.linalg.norm(tr.velocities, axis=1).max() for tr in demos))


def measure(model: Any, demos: Any, *, case: str | None = None, seed: int = 0) -> dict[str, Any]:
    """The suite's numbers for one fitted model (see the module docstring).

    Parameters
    ----------
    model : DynamicalSystem
        Anything with ``velocity_batch``.
    demos : Demonstrations
        The data the model was fitted on, as recorded.
    case : str, optional
        The synthetic case's name: durations and peak speed then come from its noise-free twin.
    seed : int
        Of the box samples.

    Returns
    -------
    dict
        ``arrival_ratio``, ``arrival_times``, ``motion_durations``, ``final_distance``,
        ``final_distances``, ``peak_speed_ratio``, ``dtw``, ``passed``, ``failures``, ``seconds``.
    """
    t0 = time.perf_counter()
    clean = _clean_twin(case, demos)
    extent = _extent(demos)
    T = _motion_durations(clean)
    arrivals, finals = _arrivals(model, demos, T, extent)
    ratios = [a / Tn if a is not None else None for a, Tn in zip(arrivals, T)]
    reached = [r for r in ratios if r is not None]
    arrival_ratio = float(max(reached)) if len(reached) == len(ratios) else None
    peak_ratio = _box_peak_speed(model, demos, extent, seed) / _peak_speed(clean)
    fd = float(max(finals))
    failures = _failures(arrival_ratio, ratios, fd, peak_ratio)
    return {
        "arrival_ratio": arrival_ratio,
        "arrival_times": arrivals,
        "motion_durations": T.tolist(),
        "final_distance": fd,
        "final_distances": finals,
        "peak_speed_ratio": peak_ratio,
        "dtw": _relative_dtw(model, demos, T, extent),
        "passed": not failures,
        "failures": failures,
        "seconds": time.perf_counter() - t0,
    }


def _arrivals(
    model: Any, demos: Any, T: np.ndarray, extent: float
) -> tuple[list[float | None], list[float]]:
    """Arrival time (or None) and final distance / extent of the rollout from each demo start."""
    from dsmotion.rollout import rollout_at_times_batch

    goal = np.asarray(demos.goal, dtype=np.float64)
    tol = GOAL_TOLERANCE * extent
    starts = np.array([tr.positions[0] for tr in demos])
    grids = [np.linspace(0.0, ARRIVAL_LIMIT * Tn, _ROLLOUT_STEPS + 1) for Tn in T]
    with np.errstate(all="ignore"):
        reps = rollout_at_times_batch(model, starts, grids)
    arrivals: list[float | None] = []
    finals = []
    for g, r in zip(grids, reps):
        dist = np.linalg.norm(r - goal, axis=1)
        inside = np.flatnonzero(dist <= tol)
        arrivals.append(float(g[inside[0]]) if inside.size else None)
        d_end = float(dist[-1])
        finals.append(d_end / extent if math.isfinite(d_end) else math.inf)
    return arrivals, finals


def _box_peak_speed(model: Any, demos: Any, extent: float, seed: int) -> float:
    """The model's largest speed over random points of the doubled box and the demo points."""
    lo, hi = (np.asarray(a, dtype=np.float64) for a in demos.bounding_box())
    c, half = (lo + hi) / 2, (hi - lo) / 2
    half = np.maximum(half, 1e-3 * extent)
    rng = np.random.default_rng(seed)
    P = c + rng.uniform(-2.0, 2.0, (_BOX_POINTS, demos.dim)) * half
    X, _ = demos.stacked()
    with np.errstate(all="ignore"):
        V = np.asarray(model.velocity_batch(np.vstack([P, X])))
    speeds = np.linalg.norm(V, axis=1)
    return float(np.max(speeds)) if np.all(np.isfinite(speeds)) else math.inf


def _relative_dtw(model: Any, demos: Any, T: np.ndarray, extent: float) -> float:
    """Mean over demos of the DTW distance per point of demo and rollout, relative to the extent."""
    from dsmotion.metrics import dtw_distance
    from dsmotion.rollout import rollout_at_times_batch

    dtws = []
    for tr in demos:
        idx = np.unique(
            np.linspace(0, tr.n_points - 1, min(tr.n_points, _DTW_POINTS)).round().astype(int)
        )
        times = tr.times[idx] - tr.times[idx[0]]
        with np.errstate(all="ignore"):
            rep = rollout_at_times_batch(
                model, tr.positions[:1], [times], max_step=float(T.min()) / 200
            )[0]
        if not np.all(np.isfinite(rep)):
            dtws.append(math.inf)
            continue
        dtws.append(dtw_distance(tr.positions[idx], rep) / idx.size / extent)
    return float(np.mean(dtws))


def _failures(
    arrival_ratio: float | None, ratios: list[float | None], fd: float, peak_ratio: float
) -> list[str]:
    failures = []
    if arrival_ratio is None:
        late = [i for i, r in enumerate(ratios) if r is None]
        failures.append(
            f"no arrival within {ARRIVAL_LIMIT:g}x the motion duration from demo start(s) {late}"
        )
    elif arrival_ratio > ARRIVAL_LIMIT:
        failures.append(f"arrival ratio {arrival_ratio:.3g} > {ARRIVAL_LIMIT:g}")
    if not fd <= GOAL_TOLERANCE:
        failures.append(f"final distance {fd:.3g} of the extent > {GOAL_TOLERANCE:g}")
    if not peak_ratio <= PEAK_SPEED_LIMIT:
        failures.append(f"peak speed ratio {peak_ratio:.3g} > {PEAK_SPEED_LIMIT:g}")
    return failures


def _warning_text(w: warnings.WarningMessage) -> str:
    return f"{w.category.__name__}: {' '.join(str(w.message).split())}"


def run_cell(
    method: str, case: str, options: Mapping[str, Any] | None = None, seed: int = 0
) -> dict[str, Any]:
    """Fit ``method`` (default options, updated by ``options``) on ``case`` and measure it.

    Never raises for a failure of the method: ``error`` is set instead.

    Returns
    -------
    dict
        ``method``, ``case``, ``fit_seconds``, ``warnings`` (text, once each), ``fit_warning``
        (a :class:`dsmotion.errors.FitWarning` was issued), ``accepted`` (the learner's
        ``result_.accepted``, None where absent), ``learner_failures`` (its report's failures),
        ``error``, and the numbers of :func:`measure`.
    """
    from dsmotion.data.synthetic import make_case
    from dsmotion.learners import make_learner

    row: dict[str, Any] = {
        "method": method,
        "case": case,
        "error": None,
        "warnings": [],
        "fit_warning": False,
        "accepted": None,
        "learner_failures": [],
        "fit_seconds": None,
    }
    try:
        demos = make_case(case)
        learner = make_learner(method, **dict(options or {}))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            t0 = time.perf_counter()
            model = learner.fit(demos)
            row["fit_seconds"] = time.perf_counter() - t0
        seen: list[str] = []
        for w in caught:
            text = _warning_text(w)
            if text not in seen:
                seen.append(text)
            if w.category.__name__ == "FitWarning":
                row["fit_warning"] = True
        row["warnings"] = seen
        try:
            res = learner.result_
        except Exception:
            res = None
        acc = getattr(res, "accepted", None)
        row["accepted"] = None if acc is None else bool(acc)
        report = getattr(res, "acceptance", None)
        if report is not None:
            row["learner_failures"] = list(getattr(report, "failures", ()))
        row.update(measure(model, demos, case=case, seed=seed))
    except Exception as exc:
        msg = str(exc).strip().splitlines()
        row["error"] = f"{type(exc).__name__}: {msg[0] if msg else ''}"
        row["traceback"] = traceback.format_exc(limit=8)
    return row


def run_suite(
    methods: Sequence[str] | None = None,
    cases: Sequence[str] | None = None,
    *,
    workers: int = 1,
    out_dir: str | os.PathLike[str] | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Every (method, case) cell; results in method-major order.

    Parameters
    ----------
    methods : sequence of str, optional
        Default :data:`SUITE_METHODS` + :data:`REFERENCE_METHODS`.
    cases : sequence of str, optional
        Default every case whose dependencies are installed.
    workers : int
        Worker processes (1: in this process).
    out_dir : path-like, optional
        Write ``results.json`` and ``table.md`` there (atomically).
    progress : bool
        Show the progress (the command line's display when active, else a rich bar on stderr).

    Returns
    -------
    dict
        ``{"created", "methods", "cases", "rows": [...]}``.
    """
    from dsmotion.data.synthetic import case_info, synthetic_case_names
    from dsmotion.learners import method_info

    methods = list(methods) if methods is not None else list(SUITE_METHODS + REFERENCE_METHODS)
    for m in methods:
        method_info(m)  # unknown -> InvalidParameterError naming the known ones
    cases = list(cases) if cases is not None else synthetic_case_names()
    cases = [case_info(c).name for c in cases]
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InvalidInputError(f"invalid `workers`: must be an int >= 1, got {workers!r}")
    cells = [(m, c) for m in methods for c in cases]
    t0 = time.perf_counter()
    rows = _run_cells(cells, workers, progress)
    obj = {
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "methods": methods,
        "cases": cases,
        "wall_seconds": time.perf_counter() - t0,
        "rows": [rows[cell] for cell in cells],
    }
    if out_dir is not None:
        from dsmotion.bench.common import atomic_write_json, atomic_write_text

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_json(out / "results.json", obj)
        atomic_write_text(out / "table.md", suite_markdown(obj) + "\n")
    return obj


def _run_cells(
    cells: list[tuple[str, str]], workers: int, progress: bool
) -> dict[tuple[str, str], dict[str, Any]]:
    """Every cell's row (a process pool when ``workers`` > 1), with progress."""
    from dsmotion.bench.job import limit_threads
    from dsmotion.bench.progress import BenchProgress
    from dsmotion.bench.runner import mp_context

    rows: dict[tuple[str, str], dict[str, Any]] = {}
    with BenchProgress(progress, len(cells), label="realistic") as bar:

        def done(row: dict[str, Any]) -> None:
            rows[(row["method"], row["case"])] = row
            state = row["error"] or ("pass" if row.get("passed") else "[red]FAIL[/red]")
            bar.advance(f"{row['method']} × {row['case']}: {state}")

        if workers == 1:
            for m, c in cells:
                done(run_cell(m, c))
            return rows
        with ProcessPoolExecutor(
            max_workers=workers, mp_context=mp_context(), initializer=limit_threads
        ) as ex:
            futs = [ex.submit(run_cell, m, c) for m, c in cells]
            for f in as_completed(futs):
                done(f.result())
    return rows


def _num(v: Any, fmt: str) -> str:
    if v is None:
        return "—"
    f = float(v)
    if not math.isfinite(f):
        return "∞"
    return format(f, fmt)


def _short_warnings(row: Mapping[str, Any]) -> str:
    names: dict[str, int] = {}
    for w in row.get("warnings") or []:
        k = w.split(":", 1)[0]
        names[k] = names.get(k, 0) + 1
    return ", ".join(f"{k}×{n}" if n > 1 else k for k, n in names.items()) or "—"


def suite_markdown(obj: Mapping[str, Any]) -> str:
    """The method × case table (one row per cell, grouped by case) and a per-method summary."""
    head = [
        "case",
        "method",
        "arrival / T",
        "final dist / extent",
        "peak speed ratio",
        "DTW / pt / extent",
        "accepted",
        "judge",
        "warnings",
        "fit s",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    by_case: dict[str, list[Mapping[str, Any]]] = {}
    for r in obj["rows"]:
        by_case.setdefault(r["case"], []).append(r)
    for case, rows in by_case.items():
        for r in rows:
            if r.get("error"):
                cells = [case, r["method"], "error: " + r["error"].replace("|", "/")[:80]] + [
                    ""
                ] * (len(head) - 3)
            else:
                cells = [
                    case,
                    r["method"],
                    _num(r["arrival_ratio"], ".2f"),
                    _num(r["final_distance"], ".2e"),
                    _num(r["peak_speed_ratio"], ".2f"),
                    _num(r["dtw"], ".2e"),
                    {None: "—", True: "yes", False: "**no**"}[r["accepted"]],
                    "pass" if r["passed"] else "**fail**",
                    _short_warnings(r),
                    _num(r["fit_seconds"], ".1f"),
                ]
            lines.append("| " + " | ".join(cells) + " |")
    summary = [
        "| method | cells | judge pass | accepted | FitWarning | errors | median fit s |",
        "|---|---|---|---|---|---|---|",
    ]
    for m in obj["methods"]:
        rs = [r for r in obj["rows"] if r["method"] == m]
        ok = [r for r in rs if not r.get("error")]
        fits = sorted(r["fit_seconds"] for r in ok if r.get("fit_seconds") is not None)
        med = fits[len(fits) // 2] if fits else None
        n_pass = sum(1 for r in ok if r["passed"])
        n_acc = sum(1 for r in ok if r["accepted"])
        n_warn = sum(1 for r in ok if r["fit_warning"])
        summary.append(
            f"| {m} | {len(rs)} | {n_pass} | {n_acc} | {n_warn} | {len(rs) - len(ok)} | "
            f"{_num(med, '.1f')} |"
        )
    return "\n".join(summary) + "\n\n" + "\n".join(lines)


def cases_markdown(names: Sequence[str] | None = None) -> str:
    """A table of the cases: family, demonstrations, rate, units, noise, goal spread, points,
    extent, peak speed (of the noise-free twin) and motion durations."""
    from dsmotion.data.synthetic import SYNTHETIC_CASES, make_case, synthetic_case_names

    names = list(names) if names is not None else synthetic_case_names()
    lines = [
        "| case | family | demos | rate | units | noise / extent | goal spread / extent | points "
        "| extent | peak speed | motion s | description |",
        "|" + "---|" * 12,
    ]
    for n in names:
        spec = SYNTHETIC_CASES[n]
        d = make_case(n)
        clean = _clean_twin(n, d)
        T = _motion_durations(clean)
        noise = spec.params.get("noise", 0.0)
        jn = spec.params.get("joint_noise", 0.0)
        noise_txt = f"{noise:.1%}" if noise else (f"{jn:g} rad (joints)" if jn else "0")
        gs = spec.params.get("goal_spread", 0.0)
        u = spec.units
        cells = [
            f"`{n}`",
            spec.family,
            str(d.n_demos),
            f"{spec.rate_hz:g} Hz",
            u,
            noise_txt,
            f"{gs:.1%}" if gs else "0",
            str(d.n_points),
            f"{_extent(d):.4g} {u}",
            f"{_peak_speed(clean):.4g} {u}/s",
            f"{T.min():.2f}–{T.max():.2f}",
            spec.description,
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
