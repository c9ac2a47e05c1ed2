"""Where one ``dsmotion bench lasa`` job's time goes, part by part, before and after side by side.

For each (shape, method, protocol) the job of :func:`dsmotion.bench.job.run_job` is done in its
parts, each timed (CPU seconds of this process, all its threads; and wall seconds): loading the
shape, the fit, the reproductions from the demonstrations' starts, every metric of
:data:`dsmotion.metrics.METRIC_NAMES`, ``measure_query_us`` and writing the model file. The parts
whose code changed are timed twice on the same fitted model, alternately: "before" with the metric
modules of a baseline revision (their source read from git and run against this package), "after"
with the work tree's; the two must give the same numbers (checked, exactly). The changed part now
is ``field``: the three field metrics (cosine similarity, ē, vRMSE), before each evaluating the
model at the demonstration points, after one evaluation (:func:`dsmotion.metrics.field_velocities`)
shared by the three.

Run::

    python benches/bench_job_parts.py [--shapes Angle,CShape] [--methods seds,diffeo,lmds]
        [--protocols all,split] [--baseline e48103b] [--starts 1000] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from dsmotion.metrics import METRIC_NAMES

REPO = Path(__file__).resolve().parent.parent
#: Metric modules compared before/after (the others did not change).
CHANGED = ("dsmotion.metrics.field",)
#: The field metrics, one part ("field") timed before/after.
FIELD = ("cosine_similarity", "seds_error", "vrmse")
OTHER_METRICS = tuple(m for m in METRIC_NAMES if m not in FIELD)
PARTS = ("load", "fit", "reproduce", "field", *OTHER_METRICS, "query_us", "model_file")


def old_module(name: str, revision: str) -> types.ModuleType:
    """Module ``name`` as it was at ``revision`` (its source from git, run against this
    package)."""
    rel = "python/" + name.replace(".", "/") + ".py"
    src = subprocess.run(
        ["git", "show", f"{revision}:{rel}"], cwd=REPO, capture_output=True, text=True, check=True
    ).stdout
    mod = types.ModuleType(f"_before_{name.replace('.', '_')}")
    mod.__file__ = rel
    exec(compile(src, rel, "exec"), mod.__dict__)
    return mod


def timed(fn: Callable[[], Any]) -> tuple[Any, float, float]:
    c0, w0 = time.process_time(), time.perf_counter()
    out = fn()
    return out, time.process_time() - c0, time.perf_counter() - w0


def field_before(field: Any, model: Any, test: Any) -> tuple[float, float, float]:
    """The three field metrics as the baseline computes them (each evaluates the model)."""
    return (
        field.cosine_similarity(model, test),
        field.seds_error(model, test),
        field.velocity_rmse(model, test),
    )


def field_after(model: Any, test: Any) -> tuple[float, float, float]:
    """The three field metrics as :func:`dsmotion.metrics.evaluate` computes them now."""
    from dsmotion import metrics as M

    F = M.field_velocities(model, test)
    return (
        M.cosine_similarity(model, test, velocities=F),
        M.seds_error(model, test, velocities=F),
        M.velocity_rmse(model, test, velocities=F),
    )


def metric_calls(model: Any, test: Any, reps: Any, n_starts: int) -> dict[str, Any]:
    """The bench's other metric calls (as :func:`dsmotion.metrics.evaluate` makes them)."""
    from dsmotion import metrics as M

    return {
        "cumulative_error": lambda: M.cumulative_error(model, test),
        "swept_error_area": lambda: M.swept_error_area(model, test, reproductions=reps),
        "dtw": lambda: M.dtw_to_demos(model, test, reproductions=reps),
        "endpoint_error": lambda: float(M.endpoint_error(model, test, reproductions=reps)),
        "convergence_rate": lambda: M.convergence_rate(model, test, n_starts=n_starts, seed=0),
    }


def profile_job(shape: str, method: str, protocol: str, before: dict[str, Any], starts: int):
    """{part: {"cpu", "wall"[, "cpu_before", "wall_before"]}} of one job."""
    from dsmotion.bench import job as bj
    from dsmotion.bench.lasa import _job, make_plan
    from dsmotion.learners import make_learner
    from dsmotion.metrics import paths

    with tempfile.TemporaryDirectory() as tmp:
        plan = make_plan(
            {method: (method, {})}, [shape], tmp, [protocol], 1, n_starts=starts,
            metrics=None, seed=0, train_points=None, query_calls=2000, lasa_folder=None,
            figures=False,
        )  # fmt: skip
        job = _job(plan, shape, method, protocol)
        out: dict[str, dict[str, float]] = {}

        def put(part: str, fn: Callable[[], Any], side: str = "") -> Any:
            value, cpu, wall = timed(fn)
            out.setdefault(part, {})[f"cpu{side}"] = cpu
            out[part][f"wall{side}"] = wall
            return value

        demos, train, test = put("load", lambda: bj._train_test(job))
        learner = make_learner(job.registered)
        model = put("fit", lambda: learner.fit(train))
        with np.errstate(all="ignore"):
            reps = put("reproduce", lambda: paths.reproduce(model, test))
            old = before[CHANGED[0]]
            a = put("field", lambda: field_before(old, model, test), "_before")  # alternate
            b = put("field", lambda: field_after(model, test))
            if a != b:
                raise AssertionError(f"{shape} {method} {protocol} field metrics: {a} != {b}")
            for part, call in metric_calls(model, test, reps, starts).items():
                put(part, call)
        X, _ = test.stacked()
        put("query_us", lambda: bj.measure_query_us(model, X, calls=2000))
        entry = {"train_seconds": out["fit"]["wall"], "_learner_meta": None}
        put("model_file", lambda: bj._model_file(job, model, demos, entry, []))
    return out


def table(rows: list[tuple[str, str, str, dict[str, dict[str, float]]]]) -> str:
    from dsmotion._markdown import md_table

    head = ["job", "fit", "field metrics before → after", "reproduce", "convergence"]
    head += ["other parts", "non-fit before → after"]
    body = []
    for shape, method, protocol, parts in rows:
        apart = ("fit", "field", "reproduce", "convergence_rate")
        other = sum(v["cpu"] for p, v in parts.items() if p not in apart)
        f, r, c = parts["field"], parts["reproduce"]["cpu"], parts["convergence_rate"]["cpu"]
        before = other + r + c + f["cpu_before"]
        after = other + r + c + f["cpu"]
        body.append(
            [
                f"{shape} · {method} · {protocol}",
                f"{parts['fit']['cpu']:.2f}",
                f"{f['cpu_before']:.3f} → {f['cpu']:.3f} ({f['cpu_before'] / f['cpu']:.1f}×)",
                f"{r:.3f}",
                f"{c:.2f}",
                f"{other:.2f}",
                f"{before:.2f} → {after:.2f} ({before / after:.2f}×)",
            ]
        )
    return md_table(head, body)


def parts_table(rows: list[tuple[str, str, str, dict[str, dict[str, float]]]]) -> str:
    from dsmotion._markdown import md_table

    body = []
    for shape, method, protocol, parts in rows:
        body.append(
            [f"{shape} · {method} · {protocol}"] + [f"{parts[p]['cpu']:.3f}" for p in PARTS]
        )
    return md_table(["job (CPU s, after)", *PARTS], body)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--shapes", default="Angle,CShape")
    ap.add_argument("--methods", default="seds,diffeo,lmds")
    ap.add_argument("--protocols", default="all,split")
    ap.add_argument("--baseline", default="e48103b", help="revision of the 'before' metrics")
    ap.add_argument("--starts", type=int, default=1000)
    ap.add_argument("--json", default=None)
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    before = {name: old_module(name, args.baseline) for name in CHANGED}
    load0 = os.getloadavg()
    rows = []
    for shape in args.shapes.split(","):
        for method in args.methods.split(","):
            for protocol in args.protocols.split(","):
                parts = profile_job(shape, method, protocol, before, args.starts)
                rows.append((shape, method, protocol, parts))
                print(f"[bench_job_parts] {shape} {method} {protocol} done", file=sys.stderr)
    load1 = os.getloadavg()
    print(
        f"load average (1/5/15 min): {' '.join(f'{v:.2f}' for v in load0)} at the start, ", end=""
    )
    print(f"{' '.join(f'{v:.2f}' for v in load1)} at the end; CPU seconds of this process\n")
    print(table(rows))
    print()
    print(parts_table(rows))
    if args.json:
        Path(args.json).write_text(json.dumps({"load": [load0, load1], "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
