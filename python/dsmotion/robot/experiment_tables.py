"""Markdown tables of the robot experiment: the thesis's Tables 5.1–5.3 (similarity measures),
the reproductions' outcomes, the per-tick timing and the limit statistics."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["METHOD_TITLES", "experiment_tables"]

#: Display names of the methods.
METHOD_TITLES = {"seds": "SEDS", "lmds": "LMDS", "diffeo": "Diffeomorphic DS", "linear": "linear"}
_MEASURES = (
    (
        "Table 5.1 — cumulative error (Algorithm 1, summed over the demonstrations; metres; "
        "lower is more similar)",
        "cumulative_error",
    ),
    (
        "Table 5.2 — transformed cumulative similarity 100/(1 + E) (Eq. 5.1; higher is more "
        "similar)",
        "cumulative_similarity",
    ),
    (
        "Table 5.3 — normalised cosine similarity (Algorithm 2; higher is more similar)",
        "cosine_similarity",
    ),
)


def _fmt(v: Any, nd: int = 4) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{v:.{nd}g}"


def _title(m: str) -> str:
    return METHOD_TITLES.get(m, m)


@dataclass
class _Grid:
    """The summaries by (method, pattern), in first-seen method order and sorted patterns."""

    methods: list[str]
    patterns: list[int]
    by: dict[tuple[str, int], dict[str, Any]]

    @classmethod
    def of(cls, summaries: Sequence[dict[str, Any]]) -> _Grid:
        methods: list[str] = []
        for s in summaries:
            if s["method"] not in methods:
                methods.append(s["method"])
        patterns = sorted({s["pattern"] for s in summaries})
        return cls(methods, patterns, {(s["method"], s["pattern"]): s for s in summaries})

    def cells(self) -> Any:
        """(method, pattern, summary) for every summary, method-major."""
        for m in self.methods:
            for p in self.patterns:
                s = self.by.get((m, p))
                if s:
                    yield m, p, s


def _measure_table(g: _Grid, title: str, key: str, nd: int = 4) -> list[str]:
    """Patterns × methods with an average row."""
    lines = [f"**{title}**\n", "| | " + " | ".join(_title(m) for m in g.methods) + " |"]
    lines.append("|---|" + "---|" * len(g.methods))
    cols: dict[str, list[float]] = {m: [] for m in g.methods}
    for p in g.patterns:
        cells = []
        for m in g.methods:
            s = g.by.get((m, p))
            v = s["measures"][key] if s else None
            if v is not None:
                cols[m].append(float(v))
            cells.append(_fmt(v, nd))
        lines.append(f"| pattern {p} | " + " | ".join(cells) + " |")
    avg = [_fmt(float(np.mean(cols[m])) if cols[m] else None, nd) for m in g.methods]
    lines += ["| average | " + " | ".join(avg) + " |", ""]
    return lines


def _outcome_table(g: _Grid) -> list[str]:
    models = {s.get("robot_model", "fer") for s in g.by.values()}
    arm = "Panda" if models == {"fer"} else "FR3" if models == {"fr3"} else "arm"
    lines = [
        f"**Reproductions on the simulated {arm}** (reached the goal / safety stops / mean and "
        "max final distance)\n",
        "| method | pattern | reached | safety stops | stop reasons | final distance mean [mm] "
        "| max [mm] | training [s] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for m, p, s in g.cells():
        reasons: dict[str, int] = {}
        for r in s["runs"]:
            reasons[r["stop_reason"]] = reasons.get(r["stop_reason"], 0) + 1
        rs = ", ".join(f"{k} ×{v}" for k, v in sorted(reasons.items()))
        lines.append(
            f"| {_title(m)} | {p} | {s['reached_goal']}/{len(s['runs'])} | {s['safety_stops']} "
            f"| {rs} | {_fmt(1e3 * s['final_distance_mean'], 3)} | "
            f"{_fmt(1e3 * s['final_distance_max'], 3)} | {_fmt(s['training_time_s'], 3)} |"
        )
    return [*lines, ""]


def _timing_table(g: _Grid, summaries: Sequence[dict[str, Any]]) -> list[str]:
    rt = any(s.get("realtime") for s in summaries)
    miss = "deadline misses" if rt else "ticks over 1 ms"
    clock = (
        "real-time clock"
        if rt
        else "simulated clock, so a tick over 1 ms is a stall of the process, not a missed command"
    )
    lines = [
        "**Per-tick timing of the 1 kHz loop** (µs; compute = controller + smoothing; all ticks "
        f"of all runs; {clock})\n",
        "| method | ticks | compute median | compute p99 | compute max | controller median "
        f"| physics median | {miss} |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for m in g.methods:
        ts = [
            g.by[(m, p)]["timing"]
            for p in g.patterns
            if (m, p) in g.by and g.by[(m, p)]["timing"].get("n_ticks")
        ]
        if not ts:
            continue
        w = [t["n_ticks"] for t in ts]

        def avg(key: str, ts: list = ts, w: list = w) -> float:
            return float(np.average([t[key] for t in ts], weights=w))

        lines.append(
            f"| {_title(m)} | {sum(w)} | {avg('compute_median_us'):.1f} | "
            f"{max(t['compute_p99_us'] for t in ts):.1f} (worst pattern) | "
            f"{max(t['compute_max_us'] for t in ts):.0f} | {avg('controller_median_us'):.1f} | "
            f"{avg('physics_median_us'):.1f} | {sum(t['deadline_misses'] for t in ts)} |"
        )
    return [*lines, ""]


def _limits_table(g: _Grid) -> list[str]:
    lines = [
        "**Limit statistics of the executed joint-velocity command** (max over runs of "
        "|·|/limit; violations = ticks over a limit)\n",
        "| method | pattern | velocity | acceleration | jerk | violations (v/a/j) | torque "
        "| min joint margin [rad] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for m, p, s in g.cells():
        L = s["limits"]
        if not L:
            continue
        viol = "/".join(
            str(L.get(f"{k}_violations", 0)) for k in ("velocity", "acceleration", "jerk")
        )
        ratios = " | ".join(
            _fmt(L.get(f"{k}_ratio_max"), 3) for k in ("velocity", "acceleration", "jerk")
        )
        lines.append(
            f"| {_title(m)} | {p} | {ratios} | {viol} | {_fmt(L.get('torque_ratio_max'), 3)} | "
            f"{_fmt(L.get('min_joint_margin'), 3)} |"
        )
    return [*lines, ""]


def experiment_tables(summaries: Sequence[dict[str, Any]]) -> str:
    """Markdown tables from :func:`~dsmotion.robot.experiment.run_experiment` summaries: Tables
    5.1 (cumulative error), 5.2 (Eq. 5.1 transform) and 5.3 (cosine similarity) — patterns ×
    methods with an average row — then reproduction outcomes, per-method timing, and limit
    statistics."""
    g = _Grid.of(summaries)
    lines: list[str] = []
    for title, key in _MEASURES:
        lines += _measure_table(g, title, key)
    lines += _outcome_table(g)
    lines += _timing_table(g, summaries)
    lines += _limits_table(g)
    return "\n".join(lines)
