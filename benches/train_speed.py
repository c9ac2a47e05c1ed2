"""Training speed: mean fit time per LASA shape, before (a baseline revision) and after (the work
tree), measured side by side in one run; optionally the full ``dsmotion bench lasa``.

Each figure is the mean over the shapes of the median over ``--repeats`` fits of
``dsmotion.learners.make_learner(method).fit(demos)`` on the shape's 7 demonstrations, the
learner's defaults, so the acceptance check that fit runs is inside the time. Two long-lived worker
processes, one per side (the baseline in the environment that ``scripts/lasa_equivalence.py``
builds, cached by commit; the work tree in this interpreter), fit on request, alternately
(before-after, then after-before for the next repeat), after one untimed warm-up fit per method.
The load average is printed with the table: on a loaded machine the times are inflated and only
the ratios mean something.

``--full-bench`` also times the whole LASA benchmark the way a user runs it
(``dsmotion bench lasa --methods seds,diffeo,lmds --workers 2``: 30 shapes × both protocols, 1000
convergence starts, figures), in the work tree; ``--full-bench-before`` in the baseline too (one
after the other, each with both cores).

Run::

    python benches/train_speed.py [--baseline 27d176f] [--shapes Angle,...] [--repeats 3]
        [--methods seds,lmds,diffeo_refined,lmds_diffeo,diffeo] [--no-before] [--json out.json]
        [--full-bench [--full-bench-before] [--full-shapes ...]]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
#: Default shapes: six single-pattern LASA shapes of different kinds.
SHAPES = ("Angle", "BendedLine", "CShape", "GShape", "JShape", "Sshape")
#: (method, row label, target in seconds) of the issue's table, in its order.
ROWS = (
    ("seds", "SEDS fit, mean per LASA shape", 0.3),
    ("lmds", "LMDS over SEDS fit", 0.4),
    ("diffeo_refined", "diffeo_refined fit", 0.3),
    ("lmds_diffeo", "lmds_diffeo fit", 0.3),
    ("diffeo", "diffeo (heuristic) fit", 0.02),
)
FULL_TARGET_S = 180.0

# --------------------------------------------------------------------------
# the worker (runs in each environment; imports only dsmotion's public API)
# --------------------------------------------------------------------------
_WORKER = r"""
import json, os, sys, time
out = os.fdopen(os.dup(1), "w")
os.dup2(2, 1)  # anything the learners print goes to stderr, replies stay clean
from dsmotion.data import load_lasa
from dsmotion.learners import make_learner
demos = {}
for line in sys.stdin:
    req = json.loads(line)
    try:
        if req["shape"] not in demos:
            demos[req["shape"]] = load_lasa(req["shape"])
        d = demos[req["shape"]]
        learner = make_learner(req["method"], **req.get("options", {}))
        t0, c0 = time.perf_counter(), time.process_time()
        learner.fit(d)
        reply = {"seconds": time.perf_counter() - t0, "cpu": time.process_time() - c0}
    except Exception as exc:
        reply = {"error": f"{type(exc).__name__}: {exc}"}
    out.write(json.dumps(reply) + "\n")
    out.flush()
"""


class Worker:
    """A fitting process in one environment, driven through its stdin and stdout."""

    def __init__(self, name: str, python: str | Path) -> None:
        self.name = name
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
        self.proc = subprocess.Popen(
            [str(python), "-c", _WORKER],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            cwd=tempfile.gettempdir(),
            env=env,
        )

    def fit(self, method: str, shape: str) -> dict[str, Any]:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(json.dumps({"method": method, "shape": shape}) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"the {self.name} worker exited (code {self.proc.wait()})")
        return json.loads(line)

    def close(self) -> None:
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        self.proc.wait(timeout=60)


# --------------------------------------------------------------------------
# measuring
# --------------------------------------------------------------------------
def _equivalence_module() -> Any:
    path = REPO / "scripts" / "lasa_equivalence.py"
    spec = importlib.util.spec_from_file_location("lasa_equivalence", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def baseline_python(revision: str) -> Path:
    """The interpreter of the baseline environment (built once, cached by commit)."""
    eq = _equivalence_module()
    commit = eq.resolve_commit(revision)
    return eq.venv_python(eq.build_baseline(commit, eq.DEFAULT_CACHE))


def _log(msg: str) -> None:
    print(f"[train_speed] {msg}", file=sys.stderr, flush=True)


def measure_fits(
    workers: list[Worker], methods: list[str], shapes: list[str], repeats: int
) -> dict[str, dict[str, dict[str, list[float] | str]]]:
    """``{side: {method: {shape: [seconds...] or error text}}}``, alternating the sides."""
    times: dict[str, dict[str, dict[str, Any]]] = {
        w.name: {m: {} for m in methods} for w in workers
    }
    for m in methods:  # warm-up: imports and first-call costs are not training time
        for w in workers:
            w.fit(m, shapes[0])
    total, done = len(methods) * len(shapes) * repeats, 0
    for m in methods:
        for s in shapes:
            for _ in range(repeats):
                order = workers if done % 2 == 0 else workers[::-1]
                for w in order:
                    got = w.fit(m, s)
                    cell = times[w.name][m].setdefault(s, [])
                    if "error" in got:
                        times[w.name][m][s] = got["error"]
                    elif isinstance(cell, list):
                        cell.append(got["seconds"])
                done += 1
                _log(f"{done}/{total} {m} {s}")
    return times


def mean_of_medians(per_shape: dict[str, list[float] | str]) -> float | None:
    """Mean over shapes of the median fit time (None when a shape failed)."""
    if not per_shape or any(isinstance(v, str) or not v for v in per_shape.values()):
        return None
    medians = [statistics.median(v) for v in per_shape.values() if not isinstance(v, str)]
    return statistics.fmean(medians)


def full_bench_seconds(python: str | Path, shapes: str | None, out: Path) -> float:
    """Wall time of ``dsmotion bench lasa`` (seds, diffeo, lmds; both protocols; 2 workers)."""
    code = "import sys\nfrom dsmotion.cli import main\nsys.exit(main(sys.argv[1:]))"
    cmd = [str(python), "-c", code, "bench", "lasa", "--out", str(out), "--workers", "2"]
    cmd += ["--methods", "seds,diffeo,lmds", "--no-progress"]
    cmd += ["--shapes", shapes] if shapes else []
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    t0 = time.perf_counter()
    done = subprocess.run(
        cmd, cwd=tempfile.gettempdir(), env=env, capture_output=True, text=True, check=False
    )
    seconds = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(
            f"dsmotion bench lasa failed:\n{done.stdout[-2000:]}{done.stderr[-2000:]}"
        )
    return seconds


# --------------------------------------------------------------------------
# the table
# --------------------------------------------------------------------------
def _fmt_s(v: float | None) -> str:
    if v is None:
        return "failed"
    if v >= 60:
        return f"{v / 60:.1f} min ({v:.0f} s)"
    return f"{v * 1000:.0f} ms" if v < 0.1 else f"{v:.2f} s"


def fit_rows(times: dict[str, Any], methods: list[str]) -> list[list[str]]:
    """One row per method: label, before, after, before/after, target, met."""
    rows = []
    for method, label, target in ROWS:
        if method not in methods:
            continue
        before = mean_of_medians(times["before"][method]) if "before" in times else None
        after = mean_of_medians(times["after"][method])
        ratio = f"{before / after:.2f}×" if before and after else "—"
        met = "—" if after is None else ("yes" if after <= target else "no")
        before_text = _fmt_s(before) if "before" in times else "not run"
        rows.append([label, before_text, _fmt_s(after), ratio, f"≤ {_fmt_s(target)}", met])
    return rows


def machine_line(load_start: tuple[float, ...], load_end: tuple[float, ...]) -> str:
    """Machine, Python and the load averages at the start and the end of the run."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    la = lambda v: " ".join(f"{x:.2f}" for x in v)
    return (
        f"{os.cpu_count()} CPUs ({model}), Python {platform.python_version()}; load average "
        f"(1/5/15 min) {la(load_start)} at the start, {la(load_end)} at the end"
    )


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--baseline", default="27d176f", help="the 'before' revision (default 27d176f)")
    p.add_argument("--no-before", action="store_true", help="measure the work tree only")
    p.add_argument("--methods", default=",".join(m for m, _, _ in ROWS))
    p.add_argument("--shapes", default=",".join(SHAPES), help="default: " + ",".join(SHAPES))
    p.add_argument("--repeats", type=int, default=3, help="fits per shape and side (default 3)")
    p.add_argument("--json", default=None, metavar="PATH", help="also write the numbers here")
    p.add_argument("--full-bench", action="store_true", help="time the full bench lasa too")
    p.add_argument("--full-bench-before", action="store_true", help="... in the baseline too")
    p.add_argument("--full-shapes", default=None, help="shapes of the full bench (default all)")
    args = p.parse_args(argv)
    if args.repeats < 1:
        p.error("--repeats must be at least 1")
    return args


def _full_bench(args: argparse.Namespace, before_python: Path | None) -> dict[str, float]:
    sides = {"after": Path(sys.executable)}
    if args.full_bench_before and before_python is not None:
        sides = {"before": before_python, **sides}
    out: dict[str, float] = {}
    for name, python in sides.items():
        with tempfile.TemporaryDirectory(prefix=f"train-speed-{name}-") as tmp:
            _log(f"full bench lasa, {name}")
            out[name] = full_bench_seconds(python, args.full_shapes, Path(tmp))
    return out


def main(argv: list[str] | None = None) -> int:
    from dsmotion._markdown import md_table

    args = parse_args(argv)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    shapes = [s.strip() for s in args.shapes.split(",") if s.strip()]
    before_python = None if args.no_before else baseline_python(args.baseline)
    load_start = os.getloadavg()
    workers = [Worker("after", sys.executable)]
    if before_python is not None:
        workers.insert(0, Worker("before", before_python))
    try:
        times = measure_fits(workers, methods, shapes, args.repeats)
    finally:
        for w in workers:
            w.close()
    full = _full_bench(args, before_python) if args.full_bench else {}
    load_end = os.getloadavg()
    header = ["figure", f"before ({args.baseline})", "after (work tree)", "before/after"]
    rows = fit_rows(times, methods)
    if full:
        b = full.get("before")
        label = (
            f"full `dsmotion bench lasa` ({args.full_shapes or '30 shapes'}, 3 methods, 2 workers)"
        )
        ratio = f"{b / full['after']:.2f}×" if b else "—"
        met = "yes" if full["after"] <= FULL_TARGET_S else "no"
        rows.append(
            [label, _fmt_s(b) if b else "not run", _fmt_s(full["after"]), ratio, "≤ 3 min", met]
        )
    where = machine_line(load_start, load_end)
    print(f"Training speed, {len(shapes)} shapes × {args.repeats} repeats; {where}\n")
    print(md_table([*header, "target", "met"], rows))
    if args.json:
        record = {"times": times, "full_bench": full, "shapes": shapes, "repeats": args.repeats}
        record.update(baseline=args.baseline, load_start=load_start, load_end=load_end)
        Path(args.json).write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
