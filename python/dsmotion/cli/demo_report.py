"""The Markdown report of ``dsmotion demo`` (``report.md``): what was run, the metric tables exactly
as printed, the figures, the simulated Panda's outcome and what to run next."""

from __future__ import annotations

import os
import platform
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dsmotion._markdown import md_table

__all__ = ["DemoRun", "SimOutcome", "report_markdown", "write_report"]


@dataclass
class SimOutcome:
    """The simulated reproduction: a status line, its summary items, the method, the figure path
    relative to the output folder."""

    status: str
    items: list[tuple[str, str]] | None = None
    method: str = ""
    figure: str | None = None


@dataclass
class DemoRun:
    """Everything the report states, gathered while the demo runs."""

    quick: bool
    shapes: list[str]
    methods: list[str]
    missing: list[str]
    starts: int = 0
    train_points: int | None = None
    obj: Mapping[str, Any] = field(default_factory=dict)
    headers: list[str] = field(default_factory=list)
    mean_labels: list[str] = field(default_factory=list)
    mean_cells: list[list[str]] = field(default_factory=list)
    shape_labels: list[str] = field(default_factory=list)
    shape_cells: list[list[str]] = field(default_factory=list)
    failures: list[tuple[str, str, str]] = field(default_factory=list)
    warnings: list[tuple[str, str, str]] = field(default_factory=list)
    extra_figures: list[tuple[str, str]] = field(default_factory=list)
    sim: SimOutcome = field(default_factory=lambda: SimOutcome("not run"))
    wall: float = 0.0


def _header(r: DemoRun) -> list[str]:
    import numpy as np

    from dsmotion import __version__

    run = r.obj["run"]
    return [
        "# dsmotion demo",
        "",
        f"Produced by `dsmotion demo{' --quick' if r.quick else ''}` on {r.obj['created']} with "
        f"dsmotion {__version__} (Python {platform.python_version()}, NumPy {np.__version__}, "
        f"{os.cpu_count()} CPU cores, {run['workers']} worker process(es)); {r.wall:.1f} s wall "
        f"clock. The {len(r.shapes) * len(r.methods)} learn-and-evaluate jobs took "
        f"{run.get('jobs_cpu_seconds', 0.0):.1f} s of CPU time in all "
        f"({run.get('jobs_wall_seconds', 0.0):.1f} s of wall time summed over the jobs).",
        "",
    ]


def _what_was_run(r: DemoRun) -> list[str]:
    missing = f" Not available in this installation: {', '.join(r.missing)}." if r.missing else ""
    training = (
        f"- Training data: every demonstration resampled to {r.train_points} points (equal time "
        "steps); evaluation on the full demonstrations."
        if r.train_points
        else "- Training data: the demonstrations as recorded; evaluation on the same data."
    )
    return [
        "## What was run",
        "",
        f"- LASA handwriting shapes: {', '.join(r.shapes)} (7 demonstrations of 1000 points each; "
        "mm, mm/s).",
        f"- Methods: {', '.join(r.methods)}.{missing}",
        "- Protocol `all`: every method is trained on the 7 demonstrations of a shape and "
        "evaluated on the same 7.",
        f"- Convergence rate from **{r.starts} random starts** per shape (the full benchmark, "
        "`dsmotion bench lasa`, uses 1000) drawn in 1.5 × the demonstrations' bounding box.",
        training,
        "- Files: `results.json` (schema `dsmotion-lasa-results` v1, see "
        "docs/benchmark-schema.md), `summary.md`, trained models in `models/`, figures in "
        "`figures/`.",
        "",
    ]


def _metrics(r: DemoRun) -> list[str]:
    lines = [
        "## Metrics",
        "",
        "Cosine similarity (Ahonen 2018, Alg. 2, in [0, 1]), cumulative error (Alg. 1), SEDS "
        "error ē (Khansari-Zadeh & Billard 2011), swept error area (2014), velocity RMSE, DTW "
        "distance, endpoint error, convergence rate; training wall-clock time and the median "
        "latency of one `model.velocity(x)` call. ↑ higher is better, ↓ lower is better, — not "
        "available.",
        "",
        f"### Mean over the {len(r.shapes)} shape(s)",
        "",
        md_table(
            ["method", *r.headers], [[lab, *row] for lab, row in zip(r.mean_labels, r.mean_cells)]
        ),
        "",
        "### Per shape",
        "",
        md_table(
            ["shape · method", *r.headers],
            [[lab, *row] for lab, row in zip(r.shape_labels, r.shape_cells)],
        ),
        "",
    ]
    if r.failures:
        lines += ["### Failures", ""] + [f"- {s} · {m}: {err}" for s, m, err in r.failures] + [""]
    if r.warnings:
        lines += [
            "### Warnings of the fits",
            "",
            "What each learner's acceptance check said about its fit (`result_.acceptance`): a "
            "`FitWarning` when the model fails arrival, convergence or speed, a `ShapeWarning` "
            "when its reproductions do not follow the demonstrations' shape.",
            "",
        ]
        lines += [f"- {s} · {m}: {text}" for s, m, text in r.warnings] + [""]
    return lines


def _figures(r: DemoRun) -> list[str]:
    lines = [
        "## Figures",
        "",
        "Demonstrations in red, reproductions from the demonstrations' starts in black (dashed), "
        "streamlines of the learnt vector field in grey; one panel per method.",
        "",
    ]
    for s in r.shapes:
        rel = (r.obj.get("figures") or {}).get(s)
        body = f"![{s}: vector fields of every method]({rel})" if rel else "(figure not drawn)"
        lines += [f"### {s}", "", body, ""]
    for rel, caption in r.extra_figures:
        lines += [f"![{caption}]({rel})", "", f"*{caption}.*", ""]
    return lines


def _simulation(sim: SimOutcome) -> list[str]:
    lines = ["## Simulated Panda reproduction", "", sim.status, ""]
    if sim.items:
        lines += [md_table(["quantity", "value"], [[k, v] for k, v in sim.items]), ""]
    if sim.figure:
        caption = "simulated Panda: demonstrations (red) and reproductions (black)"
        lines += [f"![{caption}]({sim.figure})", ""]
    return lines


_NEXT = [
    "## Next",
    "",
    "- `dsmotion bench lasa --out lasa-bench` runs all 30 shapes under both protocols (`all`, "
    "`split`).",
    "- `dsmotion fit Angle --method seds --out angle.json`, then `dsmotion eval angle.json Angle` "
    "and `dsmotion plot angle.json Angle --out angle.png` (or `.pdf`, `.svg`).",
    "- `dsmotion sim --method seds --pattern 1 --duration 6 --out sim/`, then "
    "`dsmotion plot sim/model.json` and `dsmotion eval sim/model.json sim/demonstrations.npz`.",
    "",
]


def report_markdown(r: DemoRun) -> str:
    """The report's text."""
    lines = _header(r) + _what_was_run(r) + _metrics(r) + _figures(r) + _simulation(r.sim)
    return "\n".join(lines + _NEXT)


def write_report(out: Path, r: DemoRun) -> Path:
    """Write ``out/report.md`` atomically (honouring the umask); returns its path."""
    from dsmotion._files import atomic_write_text

    path = out / "report.md"
    atomic_write_text(path, report_markdown(r))
    return path
