"""Calibration of the acceptance check's fidelity criterion (:mod:`dsmotion.learners.fidelity`).

Fits every learner with default options on LASA (30 shapes), on the realistic suite's cases
(``dsmotion.data.synthetic``) or on the unseen cases (``benches/unseen_cases.py``) and records,
per fit, the fidelity of the reproduction from every demonstration's start as the check
measures it (``result_.acceptance.fidelity``, or recomputed from the report when the check in the
tree does not record it) beside a judge's time-based DTW per point over the extent: the
reproduction from the demonstration's start sampled evenly in time over the demonstration's
duration plus its motion duration (as ``benches/unseen_suite.py`` samples it; RK4 of 4 steps per
sample), against the demonstration subsampled to at most 200 samples (Sakoe & Chiba 1978).

Usage::

    python benches/fidelity_calibration.py --suite lasa --out /tmp/fid-lasa.json
        [--methods seds,diffeo] [--cases Angle,Sshape]

``--summary FILE...`` prints the distribution of the worst fidelity per learner instead.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

METHODS = ("linear", "seds", "diffeo", "diffeo_refined", "lmds", "lmds_diffeo")


def _cases(suite: str, names: list[str] | None) -> list[tuple[str, Any, dict[str, Any]]]:
    """``(name, data, fit kwargs)`` of the suite's cases."""
    if suite == "lasa":
        from dsmotion.data.lasa import lasa_shapes, load_lasa

        return [(n, load_lasa(n), {}) for n in (names or lasa_shapes())]
    if suite == "realistic":
        from dsmotion.data.synthetic import SYNTHETIC_CASES, make_case

        return [(n, make_case(n), {}) for n in (names or list(SYNTHETIC_CASES))]
    import unseen_cases

    out = []
    for n in names or unseen_cases.case_names():
        c = unseen_cases.make(n)
        if c.expect != "error":
            out.append((n, c.data, c.fit_kwargs))
    return out


def _judge_dtw(unit: Any, zdemos: Any, durations: np.ndarray) -> list[float]:
    """Time-based DTW per point of each demonstration (units of the data; module docstring)."""
    from dsmotion.learners._convergence import reach_goal
    from dsmotion.metrics.dtw import dtw_distances

    out = []
    for tr, T in zip(zdemos, durations):
        idx = np.unique(np.linspace(0, tr.n_points - 1, min(200, tr.n_points)).round().astype(int))
        span = tr.duration + float(T)
        n = idx.size - 1
        x0 = tr.positions[:1]
        _, S = reach_goal(unit, x0, np.zeros(tr.dim), 0.0, span / (4 * n), 4 * n, n)
        S = np.asarray(S).reshape(-1, n, tr.dim)
        rep = np.vstack([x0, S[0]]) if S.shape[0] else np.repeat(x0, n + 1, axis=0)
        out.append(dtw_distances([tr.positions[idx]], [rep])[0] / idx.size)
    return out


def run_fit(method: str, name: str, data: Any, kwargs: dict[str, Any]) -> dict[str, Any]:
    """Fit ``method`` on ``data`` and measure (module docstring)."""
    from dsmotion.errors import FitWarning
    from dsmotion.learners import acceptance as acc
    from dsmotion.learners import fidelity as fid
    from dsmotion.learners import make_learner
    from dsmotion.learners._base import to_demonstrations
    from dsmotion.learners._prepare import data_scale

    row: dict[str, Any] = {"case": name, "method": method}
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            learner = make_learner(method)
            model = learner.fit(data, **kwargs)
    except Exception as e:
        row["error"] = f"{type(e).__name__}: {e}"
        return row
    row["fit_s"] = time.perf_counter() - t0
    row["warnings"] = sorted({f"{w.category.__name__}: {str(w.message)[:200]}" for w in caught})
    row["fit_warning"] = any(issubclass(w.category, FitWarning) for w in caught)
    rep = learner.result_.acceptance
    row["accepted"] = rep.accepted
    demos = to_demonstrations(data, **kwargs)
    goal = np.asarray(model.goal, dtype=np.float64)
    scale = data_scale(demos)
    unit = acc._Unit(model, goal, scale)
    zd = acc._unit_demos(demos, goal, scale)
    times = np.array([np.nan if t is None else t for t in rep.arrival_times])
    horizons = acc.DEMO_TIME_FACTOR * np.array(rep.demo_durations)
    if getattr(rep, "fidelity", None):
        row["fidelity"] = list(rep.fidelity)
    else:
        t1 = time.perf_counter()
        row["fidelity"] = fid.fidelities(unit, zd, times, horizons, acc.GOAL_FRACTION).tolist()
        row["fidelity_s"] = time.perf_counter() - t1
    row["judge_dtw"] = _judge_dtw(unit, zd, np.array(rep.demo_durations))
    row["check_s"] = rep.seconds
    return row


def summary(rows: list[dict[str, Any]], threshold: float) -> str:
    """Markdown: per learner, quantiles of the worst fidelity per fit, the judge's DTW, and how
    many fits exceed ``threshold`` (would warn) against how many the judge's 10 % calls poor."""
    out = [
        "| learner | fits | worst fidelity: min / median / p90 / max | judge DTW worst: median / "
        f"max | fidelity > {threshold:g} | judge > 0.10 | both |",
        "|---|---|---|---|---|---|---|",
    ]
    for m in METHODS:
        rs = [r for r in rows if r["method"] == m and "fidelity" in r]
        if not rs:
            continue
        w = np.array([max(r["fidelity"]) for r in rs])
        j = np.array([max(r["judge_dtw"]) for r in rs])
        q = np.quantile(w, [0, 0.5, 0.9, 1])
        out.append(
            f"| {m} | {len(rs)} | {q[0]:.3f} / {q[1]:.3f} / {q[2]:.3f} / {q[3]:.3f} | "
            f"{np.median(j):.3f} / {j.max():.3f} | {(w > threshold).sum()} | {(j > 0.1).sum()} | "
            f"{((w > threshold) & (j > 0.1)).sum()} |"
        )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--suite", choices=("lasa", "realistic", "unseen"), default="lasa")
    p.add_argument("--out", default=None)
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--cases", default=None)
    p.add_argument("--summary", nargs="*", default=None)
    a = p.parse_args(argv)
    if a.summary is not None:
        rows = [r for f in a.summary for r in json.loads(Path(f).read_text())]
        from dsmotion.learners.fidelity import FIDELITY_THRESHOLD

        print(summary(rows, FIDELITY_THRESHOLD))
        return 0
    rows = []
    cases = _cases(a.suite, a.cases.split(",") if a.cases else None)
    for name, data, kwargs in cases:
        for m in a.methods.split(","):
            r = run_fit(m, name, data, kwargs)
            rows.append(r)
            f = r.get("fidelity")
            print(
                f"{name:24s} {m:15s} "
                + (f"fid {max(f):.3f} judge {max(r['judge_dtw']):.3f}" if f else r.get("error", ""))
                + f" {r.get('fit_s', 0):.2f} s",
                flush=True,
            )
            if a.out:
                Path(a.out).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
