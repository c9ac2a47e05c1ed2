"""The learners on recordings the realistic suite does not cover, judged independently.

For every case of ``benches/unseen_cases.py`` and every method of
:func:`dsmotion.learners.make_learner`, the data is fitted with default options exactly as a user
hands it over, and the model is judged **without** the package's acceptance check, against the
case's ground truth (the noise-free paths, motion durations and true peak speed):

* *arrival*: (to the goal the data give, the mean of the final samples as recorded, which
  differs from the true one by the noise) from every true demonstration start, integrated with SciPy's adaptive RK45
  (``solve_ivp``, rtol 1e-6, all starts as one system), the time to come within ``GOAL_FRAC``
  (1 %) of the extent of the true goal must be at most ``ARRIVAL_FACTOR`` (2×) the
  demonstration's motion duration;
* *convergence*: ``N_RANDOM`` random starts in the truth's bounding box scaled 1.5× about its
  centre — each side padded to at least ``PAD_FRAC`` of the extent, so a planar or linear data
  set is also probed off its plane/line — must arrive within ``CONV_FACTOR`` (5×) the longest
  motion duration;
* *speed*: every velocity evaluated (integration stages and ``N_SPEED`` points of the box scaled
  2×) finite, at most ``SPEED_FACTOR`` (1.5×) the true peak speed, and at most
  ``GOAL_SPEED`` (1e-6) of it at the true goal (the goal is the equilibrium);
* *shape* (reported, separately classified): the DTW (Sakoe & Chiba 1978, Euclidean cost)
  between each true path (≤ 200 samples) and the reproduction from its start over its duration
  plus its motion duration (as many samples, even in time), divided by the number of samples and
  the extent; above ``SHAPE_LIMIT`` (10 %) the fit is *poor*.

Verdicts: ``good`` (no FitWarning, judge and shape pass), ``poor-shape`` (no FitWarning, judge
passes, shape does not, and nothing said so: a silent bad shape), ``poor-shape-warned`` (the
same, but the acceptance check's fidelity criterion warned, a ``ShapeWarning``, or a
``CurveWarning`` said why, or a ``DemonstrationWarning`` named a stop on the way), ``shape-warned-ok`` (a ShapeWarning although the judge finds the
shape good: a false alarm), ``borderline-shape`` (either of the last two within the band of
:data:`BORDER_JUDGE` and :data:`BORDER_FIDELITY` about both limits), ``SILENT`` (no FitWarning but the judge fails: the silent failure
the project promises never to give), ``warned`` / ``warned-ok`` (a FitWarning other than a
ShapeWarning; the judge fails / passes), ``typed-error`` (a DsmotionError/ValueError/TypeError),
``BUG`` (any other exception, a Rust panic, a timeout), and for cases a learner must refuse
(``expect == "error"``): ``refused`` or ``SILENT`` when the fit went through.

Run: ``python benches/unseen_suite.py --out unseen-results`` (``--cases a,b``,
``--methods seds,diffeo``); it writes ``results.json`` and ``table.md``.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parent))

import unseen_cases

from dsmotion.errors import DsmotionError, FitWarning, ShapeWarning
from dsmotion.learners import available_methods, make_learner
from dsmotion.learners.fidelity import FIDELITY_THRESHOLD

GOAL_FRAC = 0.01
ARRIVAL_FACTOR = 2.0
CONV_FACTOR = 5.0
SPEED_FACTOR = 1.5
SHAPE_LIMIT = 0.10
#: The band where the judge's shape figure and the check's fidelity cannot be told apart: a
#: ``poor-shape`` with DTW per point at most ``BORDER_JUDGE`` × SHAPE_LIMIT and a worst fidelity of
#: at least ``BORDER_FIDELITY`` × the threshold, or a ``shape-warned-ok`` with DTW per point of at
#: least SHAPE_LIMIT / BORDER_JUDGE and a worst fidelity of at most the threshold / BORDER_FIDELITY,
#: is ``borderline-shape``.  The two measure different things (time-even samples against arc
#: length: docs/realistic-data.md §7.1) and a fit's last bits move with the CPU's BLAS and SIMD
#: exp: on an AMD EPYC, SEDS on ``pick_place_3d`` gives DTW/pt 11.6 % with fidelity 0.163, on the
#: Intel Xeon it was calibrated on a fit under 10 %.
BORDER_JUDGE = 1.2
BORDER_FIDELITY = 0.85
PAD_FRAC = 0.2
GOAL_SPEED = 1e-6
N_RANDOM = 16
N_SPEED = 2000
MAX_EVALS = 20000
TYPED = (DsmotionError, ValueError, TypeError)


class _Timeout(Exception):
    pass


def _row(
    model: Any,
    x0: np.ndarray,
    horizon: float,
    goal: np.ndarray,
    tol: float,
    t_eval: np.ndarray | None,
    atol: float,
) -> dict[str, Any]:
    """RK45 of one start until it comes within ``tol`` of ``goal`` (terminal) or ``horizon``,
    in coordinates relative to the goal (a relative tolerance on positions around 1e3 m would
    be a millimetre)."""
    st = {"evals": 0, "vmax": 0.0, "finite": True}

    def f(_t: float, y: np.ndarray) -> np.ndarray:
        st["evals"] += 1
        if st["evals"] > MAX_EVALS:
            raise _Timeout(f"integration needs more than {MAX_EVALS} evaluations")
        if not np.all(np.isfinite(y)):
            st["finite"] = False
            raise FloatingPointError("the integrated state became non-finite")
        v = np.asarray(model.velocity_batch((y + goal)[None, :]))[0]
        if not np.all(np.isfinite(v)):
            st["finite"] = False
            raise FloatingPointError("non-finite velocity")
        st["vmax"] = max(st["vmax"], float(np.linalg.norm(v)))
        return v

    def hit(_t: float, y: np.ndarray) -> float:
        return float(np.linalg.norm(y) - tol)

    hit.terminal = True  # type: ignore[attr-defined]
    if np.linalg.norm(x0 - goal) <= tol:
        return {
            **st,
            "error": None,
            "arrive": 0.0,
            "y": None if t_eval is None else np.repeat(x0[None], len(t_eval), 0),
            "final": float(np.linalg.norm(x0 - goal)),
        }
    sol = None
    for method in ("RK45", "LSODA"):  # LSODA when the field is too stiff for RK45's budget
        st["evals"] = 0
        try:
            sol = solve_ivp(
                f,
                (0.0, horizon),
                x0 - goal,
                method=method,
                rtol=1e-6,
                atol=atol,
                events=hit,
                t_eval=t_eval,
            )
            break
        except _Timeout as e:
            st["error"] = str(e)
        except FloatingPointError as e:
            return {**st, "error": str(e), "arrive": np.inf, "y": None, "final": np.inf}
    if sol is None:
        return {**st, "arrive": np.inf, "y": None, "final": np.inf}
    st["stiff"] = method == "LSODA"
    st.pop("error", None)
    arrive = float(sol.t_events[0][0]) if len(sol.t_events[0]) else np.inf
    y = None
    if t_eval is not None:  # after arrival the reproduction stays within tol: keep its last state
        y = np.concatenate([sol.y.T, np.repeat(sol.y[:, -1:].T, len(t_eval) - sol.y.shape[1], 0)])
        y = y + goal
    return {
        **st,
        "error": None,
        "arrive": arrive,
        "y": y,
        "final": float(np.linalg.norm(sol.y[:, -1])),
    }


def _integrate(
    model: Any,
    starts: np.ndarray,
    horizon: float,
    goal: np.ndarray,
    tol: float,
    t_eval: np.ndarray | None = None,
    scale: float | None = None,
) -> dict[str, Any]:
    """:func:`_row` for every start: arrival times, max speed, finiteness, first error."""
    rows = [_row(model, x0, horizon, goal, tol, t_eval, 1e-9 * (scale or tol)) for x0 in starts]
    errs = [r["error"] for r in rows if r["error"]]
    return {
        "evals": sum(r["evals"] for r in rows),
        "vmax": max(r["vmax"] for r in rows),
        "finite": all(r["finite"] for r in rows),
        "error": errs[0] if errs else None,
        "stiff": sum(bool(r.get("stiff")) for r in rows),
        "arrive": np.array([r["arrive"] for r in rows]),
        "final": np.array([r["final"] for r in rows]),
        "y": None
        if t_eval is None or any(r["y"] is None for r in rows)
        else np.stack([r["y"] for r in rows], axis=1),
    }


def _dtw(a: np.ndarray, b: np.ndarray) -> float:
    """DTW distance, Euclidean cost (Sakoe & Chiba 1978)."""
    C = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    D = np.full((len(a) + 1, len(b) + 1), np.inf)
    D[0, 0] = 0.0
    for i in range(1, len(a) + 1):
        row, prev = D[i], D[i - 1]
        for j in range(1, len(b) + 1):
            row[j] = C[i - 1, j - 1] + min(prev[j], row[j - 1], prev[j - 1])
    return float(D[-1, -1])


def _box(case: Any, factor: float) -> tuple[np.ndarray, np.ndarray]:
    allx = np.concatenate([x for _, x in case.truth])
    lo, hi = allx.min(axis=0), allx.max(axis=0)
    half = np.maximum(0.5 * (hi - lo), 0.5 * PAD_FRAC * case.extent) * factor
    c = 0.5 * (lo + hi)
    return c - half, c + half


def judge(model: Any, case: Any, seed: int = 0) -> dict[str, Any]:
    """The independent measurement of ``model`` on ``case`` (module docstring)."""
    rng = np.random.default_rng(seed)
    goal, ext = case.data_goal, case.extent
    tol = GOAL_FRAC * ext
    starts = np.array([x[0] for _, x in case.truth])
    demo = _integrate(model, starts, ARRIVAL_FACTOR * float(case.motion.max()) * 1.5, goal, tol)
    ratio = demo["arrive"] / case.motion
    lo, hi = _box(case, 1.5)
    rs = rng.uniform(lo, hi, (N_RANDOM, case.dim))
    conv = _integrate(model, rs, CONV_FACTOR * float(case.motion.max()), goal, tol)
    lo2, hi2 = _box(case, 2.0)
    P = rng.uniform(lo2, hi2, (N_SPEED, case.dim))
    V = np.asarray(model.velocity_batch(P))
    finite = bool(np.all(np.isfinite(V))) and demo["finite"] and conv["finite"]
    vmax = max(
        float(np.max(np.linalg.norm(V, axis=1))) if finite else np.inf, demo["vmax"], conv["vmax"]
    )
    shape = _shape(model, case) if finite and demo["error"] is None else np.inf
    v_goal = float(np.linalg.norm(np.asarray(model.velocity_batch(goal[None, :]))[0]))
    out = {
        "arrival_ratio": float(np.max(ratio)),
        "random_arrived": int(np.sum(np.isfinite(conv["arrive"]))),
        "random_total": N_RANDOM,
        "speed_ratio": vmax / case.peak,
        "finite": finite,
        "dtw_per_pt": shape,
        "integration_error": demo["error"] or conv["error"],
        "goal_speed_ratio": v_goal / case.peak,
        "stiff_rows": demo["stiff"] + conv["stiff"],
    }
    fails = []
    if not finite:
        fails.append("non-finite velocity")
    if out["integration_error"]:
        fails.append(out["integration_error"])
    if not out["arrival_ratio"] <= ARRIVAL_FACTOR:
        fails.append(f"arrival {out['arrival_ratio']:.2f}x the motion duration")
    if out["random_arrived"] < N_RANDOM:
        fails.append(f"{N_RANDOM - out['random_arrived']}/{N_RANDOM} random starts do not arrive")
    if not out["goal_speed_ratio"] <= GOAL_SPEED:
        fails.append(f"speed at the goal {out['goal_speed_ratio']:.2g}x the peak")
    if not out["speed_ratio"] <= SPEED_FACTOR:
        fails.append(f"speed {out['speed_ratio']:.2f}x the peak")
    out["fails"] = fails
    out["judge"] = not fails
    out["shape_ok"] = bool(shape <= SHAPE_LIMIT)
    return out


def _shape(model: Any, case: Any) -> float:
    """The largest over demonstrations of DTW(true path, reproduction) / samples / extent; the
    reproduction runs from the true start for the demonstration's duration plus its motion
    duration (so a slower model is compared on its whole path, not cut short)."""
    worst = 0.0
    for (t, x), T in zip(case.truth, case.motion, strict=True):
        idx = np.unique(np.linspace(0, len(t) - 1, min(200, len(t))).round().astype(int))
        ts = np.linspace(0.0, float(t[-1] - t[0]) + float(T), len(idx))
        r = _integrate(
            model,
            x[:1],
            float(ts[-1]),
            case.data_goal,
            1e-3 * case.extent,
            t_eval=ts,
            scale=case.extent,
        )
        if r["y"] is None or r["y"].shape[0] != len(ts):
            return np.inf
        worst = max(worst, _dtw(x[idx], r["y"][:, 0, :]) / len(idx) / case.extent)
    return worst


def run_cell(method: str, case: Any, timeout: float = 300.0) -> dict[str, Any]:
    """Fit ``method`` on ``case`` and classify (module docstring)."""
    row: dict[str, Any] = {"case": case.name, "method": method, "expect": case.expect}
    # SIGALRM is pytest-timeout's timer too: the tests pass timeout=0 (no alarm of ours).
    old = signal.signal(signal.SIGALRM, _alarm) if timeout else None
    if timeout:
        signal.alarm(max(1, int(timeout)))
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            learner = make_learner(method)
            model = learner.fit(case.data, **case.fit_kwargs)
    except _Timeout:
        row.update(verdict="BUG", error=f"timeout after {timeout:.0f} s")
        return row
    except TYPED as e:
        row.update(
            verdict="refused" if case.expect == "error" else "typed-error",
            error=f"{type(e).__name__}: {e}",
        )
        return row
    except BaseException as e:  # a PyO3 PanicException is a BaseException
        if isinstance(e, KeyboardInterrupt):
            raise
        row.update(verdict="BUG", error=f"{type(e).__module__}.{type(e).__name__}: {e}")
        return row
    finally:
        if timeout:
            signal.alarm(0)
            signal.signal(signal.SIGALRM, old)
        row["fit_s"] = time.perf_counter() - t0
    fw = [
        str(w.message)
        for w in caught
        if issubclass(w.category, FitWarning) and not issubclass(w.category, ShapeWarning)
    ]
    row["fit_warning"] = fw
    row["shape_warning"] = [str(w.message) for w in caught if issubclass(w.category, ShapeWarning)]
    row["other_warnings"] = sorted(
        {
            f"{w.category.__name__}: {str(w.message)[:120]}"
            for w in caught
            if not issubclass(w.category, FitWarning)
        }
    )
    res = getattr(learner, "result_", None)
    row["accepted"] = getattr(res, "accepted", None)
    report = getattr(res, "acceptance", None)
    row["fidelity"] = None if report is None else list(report.to_dict()["fidelity"])
    row.update(judge(model, case))
    row["verdict"] = classify(row)
    return row


def _alarm(_sig: int, _frame: Any) -> None:
    raise _Timeout


def classify(row: dict[str, Any]) -> str:
    """The verdict of a fitted cell (module docstring)."""
    if row["expect"] == "error":
        return "SILENT"
    if row["fit_warning"]:
        return "warned-ok" if row["judge"] else "warned"
    if not row["judge"]:
        return "SILENT"
    shape_warned = bool(row.get("shape_warning"))
    if row["shape_ok"]:
        if not shape_warned:
            return "good"
        return "borderline-shape" if _borderline(row, poor=False) else "shape-warned-ok"
    # a CurveWarning says why the curve was cut, a DemonstrationWarning names a stop on the way
    told = any(
        w.startswith(("CurveWarning", "DemonstrationWarning"))
        for w in row.get("other_warnings", [])
    )
    if told or shape_warned:
        return "poor-shape-warned"
    return "borderline-shape" if _borderline(row, poor=True) else "poor-shape"


def _borderline(row: dict[str, Any], poor: bool) -> bool:
    """Whether a ``poor-shape`` (``poor``) or ``shape-warned-ok`` cell lies in the band of
    :data:`BORDER_JUDGE` and :data:`BORDER_FIDELITY`."""
    worst = _worst(row.get("fidelity"))
    dtw = row.get("dtw_per_pt")
    if worst is None or dtw is None:
        return False
    if poor:
        return dtw <= BORDER_JUDGE * SHAPE_LIMIT and worst >= BORDER_FIDELITY * FIDELITY_THRESHOLD
    return dtw >= SHAPE_LIMIT / BORDER_JUDGE and worst <= FIDELITY_THRESHOLD / BORDER_FIDELITY


def _fmt(v: Any, f: str) -> str:
    return "—" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, f)


def table(rows: list[dict[str, Any]]) -> str:
    """Markdown: one line per cell and a verdict matrix case × method."""
    methods = list(dict.fromkeys(r["method"] for r in rows))
    cases = list(dict.fromkeys(r["case"] for r in rows))
    by = {(r["case"], r["method"]): r for r in rows}
    out = ["| case | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]
    for c in cases:
        out.append(
            f"| {c} | "
            + " | ".join(by[c, m]["verdict"] if (c, m) in by else "" for m in methods)
            + " |"
        )
    out += [
        "",
        "| case | method | verdict | arrival / T | random arrived | speed ratio | "
        "DTW / pt / extent | fidelity | fit s | note |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        note = r.get("error") or "; ".join(r.get("fails", []))
        if r.get("fit_warning"):
            note = (note + "; " if note else "") + "FitWarning: " + r["fit_warning"][0][:160]
        if r.get("shape_warning"):
            note = (note + "; " if note else "") + "ShapeWarning: " + r["shape_warning"][0][:120]
        note = note.replace("|", "/").replace("\n", " ")
        arr = f"{r['random_arrived']}/{r['random_total']}" if "random_arrived" in r else "—"
        out.append(
            f"| {r['case']} | {r['method']} | {r['verdict']} | {_fmt(r.get('arrival_ratio'), '.2f')}"
            f" | {arr} | {_fmt(r.get('speed_ratio'), '.2f')} | {_fmt(r.get('dtw_per_pt'), '.3f')}"
            f" | {_fmt(_worst(r.get('fidelity')), '.3f')}"
            f" | {_fmt(r.get('fit_s'), '.1f')} | {note[:240]} |"
        )
    return "\n".join(out) + "\n"


def _worst(fid: list[float | None] | None) -> float | None:
    """The largest fidelity of a row (None: not recorded; a None entry is not finite)."""
    if not fid:
        return None
    return max(np.inf if v is None else v for v in fid)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="unseen-results")
    p.add_argument("--cases", default=",".join(unseen_cases.case_names()))
    p.add_argument("--methods", default=",".join(available_methods()))
    p.add_argument("--timeout", type=float, default=300.0)
    p.add_argument(
        "--retable",
        action="store_true",
        help="only classify OUT/results.json again and rewrite OUT/table.md",
    )
    a = p.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    if a.retable:
        rows = json.loads((out / "results.json").read_text())
        for r in rows:
            if "judge" in r:
                r["verdict"] = classify(r)
        (out / "results.json").write_text(json.dumps(rows, indent=1, default=_json))
        (out / "table.md").write_text(table(rows))
        return 0
    rows = []
    for name in a.cases.split(","):
        case = unseen_cases.make(name)
        for m in a.methods.split(","):
            r = run_cell(m, case, a.timeout)
            rows.append(r)
            print(
                f"{name:20s} {m:15s} {r['verdict']:12s} {_fmt(r.get('fit_s'), '.1f')} s "
                f"{(r.get('error') or '; '.join(r.get('fails', [])))[:150]}",
                flush=True,
            )
            (out / "results.json").write_text(json.dumps(rows, indent=1, default=_json))
    (out / "table.md").write_text(table(rows))
    return 0


def _json(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


if __name__ == "__main__":
    raise SystemExit(main())
