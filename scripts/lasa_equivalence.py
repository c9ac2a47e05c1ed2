#!/usr/bin/env python3
"""The LASA benchmark's non-timing results of a baseline revision against the work tree.

The baseline revision is checked out into a git worktree and built once into its own virtual
environment (``python -m venv --system-site-packages`` + ``pip install --no-deps
--no-build-isolation``), cached by commit under ``--cache`` (default ``/tmp/dsmotion-baseline``);
then ``dsmotion bench lasa`` runs with the same arguments in both environments (at the same time,
one subprocess each) and the two ``results.json`` are compared field by field.

Ignored, because they are timings, dates or run bookkeeping rather than results:

* every entry's ``train_seconds`` and ``query_us``;
* the top-level ``created`` and ``run`` (wall and CPU seconds, jobs computed/reused, workers);
* ``config.dsmotion_version``.

With ``--models`` the saved model files are compared too: the model itself, and its metadata
except ``created``, ``dsmotion_version`` and, at any depth, every key that names a duration
(``seconds``, ``time_s`` or ending in ``_seconds`` or ``_time_s``, e.g. the learner's
``train_time_s``, ``acceptance.seconds``).

With ``--figures`` the figures are drawn on both sides and compared too: the same files, each
the same pixels (decoded; byte-identical files say so).

``--overlay FILES`` checks a Python-only change in isolation while the work tree holds other
changes (other people's, or Rust not yet rebuilt): the "work" side is then the baseline's own
environment with only the named work-tree files (paths under ``python/dsmotion``) laid over a copy
of its ``dsmotion`` package.

Exit status 0 and ``identical`` when nothing else differs; 1 and the list of differences otherwise;
2 for a failure to build or run either side.

Examples
--------
::

    python scripts/lasa_equivalence.py                      # default subset, baseline 27d176f
    python scripts/lasa_equivalence.py --methods seds --shapes Angle,CShape --starts 50
    python scripts/lasa_equivalence.py --baseline HEAD~3 --option seds.n_components=4 --models
    python scripts/lasa_equivalence.py --baseline e48103b --figures \
        --overlay python/dsmotion/plotting/fields.py,python/dsmotion/plotting/save.py
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
DEFAULT_BASELINE = "27d176f"
DEFAULT_CACHE = Path(tempfile.gettempdir()) / "dsmotion-baseline"

#: Keys of a results entry that are timings.
ENTRY_TIMING = ("train_seconds", "query_us")
#: Top-level keys of results.json that are dates or run bookkeeping.
TOP_IGNORED = ("created", "run")
#: Keys of results.json's config that name the build rather than the experiment.
CONFIG_IGNORED = ("dsmotion_version",)
#: Keys of a model file's metadata that are dates or the build (durations: see _is_duration).
MODEL_META_IGNORED = ("created", "dsmotion_version")


def _is_duration(key: str) -> bool:
    return key in ("seconds", "time_s") or key.endswith(("_seconds", "_time_s"))


def strip_durations(x: Any) -> Any:
    """A copy of a JSON value without the keys that name a duration, at any depth."""
    if isinstance(x, dict):
        return {k: strip_durations(v) for k, v in x.items() if not _is_duration(k)}
    if isinstance(x, list):
        return [strip_durations(v) for v in x]
    return x


class EquivalenceError(RuntimeError):
    """A side could not be built or run."""


# --------------------------------------------------------------------------
# building the baseline
# --------------------------------------------------------------------------
def _git(*args: str, cwd: Path = REPO) -> str:
    done = subprocess.run(
        ["git", *args], cwd=cwd, capture_output=True, text=True, check=False, timeout=600
    )
    if done.returncode != 0:
        raise EquivalenceError(f"git {' '.join(args)}: {done.stderr.strip()}")
    return done.stdout.strip()


def resolve_commit(revision: str) -> str:
    """The full hash of ``revision`` in this repository."""
    return _git("rev-parse", "--verify", f"{revision}^{{commit}}")


def venv_python(env: Path) -> Path:
    """The interpreter of a virtual environment."""
    return env / "bin" / "python"


def _log(msg: str) -> None:
    print(f"[lasa_equivalence] {msg}", file=sys.stderr, flush=True)


def build_baseline(commit: str, cache: Path, rebuild: bool = False) -> Path:
    """Check out ``commit`` into a git worktree and install it into its own environment (once).

    Returns
    -------
    Path
        The environment's folder (``<cache>/<commit>/venv``); its ``bin/python`` imports the
        baseline's ``dsmotion``.
    """
    root = cache / commit
    env, tree, stamp = root / "venv", root / "src", root / "built.ok"
    if stamp.is_file() and not rebuild and venv_python(env).is_file():
        return env
    root.mkdir(parents=True, exist_ok=True)
    if not (tree / "pyproject.toml").is_file():
        if tree.exists():
            shutil.rmtree(tree)
        _git("worktree", "prune")
        _log(f"checking out {commit[:10]} into {tree}")
        _git("worktree", "add", "--detach", str(tree), commit)
    if rebuild and env.exists():
        shutil.rmtree(env)
    if not venv_python(env).is_file():
        subprocess.run(
            [sys.executable, "-m", "venv", "--system-site-packages", str(env)], check=True
        )
    _log(f"building {commit[:10]} into {env} (release build of the Rust core: a few minutes)")
    t0 = time.perf_counter()
    cmd = [str(venv_python(env)), "-m", "pip", "install", "-q", "--no-deps"]
    cmd += ["--no-build-isolation", "--force-reinstall", str(tree)]
    target = cache / "cargo-target"  # shared by every cached commit: incremental dependency builds
    done = subprocess.run(
        cmd,
        env={**os.environ, "CARGO_TARGET_DIR": str(target)},
        capture_output=True,
        text=True,
        check=False,
    )
    if done.returncode != 0:
        raise EquivalenceError(f"building {commit[:10]} failed:\n{done.stdout}\n{done.stderr}")
    where = check_environment(env, tree)
    stamp.write_text(f"{commit}\n{where}\n", encoding="utf-8")
    _log(f"built in {time.perf_counter() - t0:.0f} s; dsmotion from {where}")
    return env


def check_environment(env: Path, tree: Path | None = None) -> str:
    """Where the environment's ``dsmotion`` comes from; it must not be the work tree's."""
    code = "import dsmotion, os; print(os.path.dirname(dsmotion.__file__))"
    done = subprocess.run(
        [str(venv_python(env)), "-c", code],
        capture_output=True,
        text=True,
        check=False,
        cwd=tempfile.gettempdir(),
        env=clean_env(),
    )
    where = done.stdout.strip()
    if done.returncode != 0 or not where.startswith(str(env)):
        raise EquivalenceError(
            f"the baseline environment {env} imports dsmotion from {where or done.stderr!r}, "
            "not from its own site-packages"
        )
    return where


def clean_env() -> dict[str, str]:
    """This process's environment without PYTHONPATH (so each interpreter sees its own dsmotion)."""
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}


# --------------------------------------------------------------------------
# running the bench
# --------------------------------------------------------------------------
def bench_command(python: str | Path, out: Path, bench_args: list[str]) -> list[str]:
    """``dsmotion bench lasa`` through ``python`` (the console entry point, found by import)."""
    code = "import sys\nfrom dsmotion.cli import main\nsys.exit(main(sys.argv[1:]))"
    return [str(python), "-c", code, "bench", "lasa", "--out", str(out), *bench_args]


def run_both(
    commands: Mapping[str, list[str]], logs: Path, envs: Mapping[str, dict[str, str]] | None = None
) -> dict[str, float]:
    """Run each command in its own subprocess, all at once; seconds each took. ``envs``: the
    environment of a command (default :func:`clean_env`).

    Raises
    ------
    EquivalenceError
        A command exited with a non-zero status (its log is named).
    """
    seconds: dict[str, float] = {}
    codes: dict[str, int] = {}

    def one(name: str, cmd: list[str]) -> None:
        t0 = time.perf_counter()
        with open(logs / f"{name}.log", "w", encoding="utf-8") as log:
            codes[name] = subprocess.run(
                cmd,
                stdout=log,
                stderr=subprocess.STDOUT,
                cwd=tempfile.gettempdir(),
                env=(envs or {}).get(name) or clean_env(),
                check=False,
            ).returncode
        seconds[name] = time.perf_counter() - t0

    threads = [threading.Thread(target=one, args=item) for item in commands.items()]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    bad = {n: c for n, c in codes.items() if c != 0}
    if bad:
        tails = []
        for n in bad:
            text = (logs / f"{n}.log").read_text(encoding="utf-8", errors="replace")
            tails.append(f"--- {n} (exit {bad[n]}), {logs / f'{n}.log'}:\n{text[-3000:]}")
        raise EquivalenceError("\n".join(tails))
    return seconds


# --------------------------------------------------------------------------
# comparison
# --------------------------------------------------------------------------
def _same_number(a: float, b: float, rtol: float, atol: float) -> bool:
    if a == b:
        return True
    if isinstance(a, bool) or isinstance(b, bool):
        return False
    return math.isfinite(a) and math.isfinite(b) and abs(a - b) <= atol + rtol * abs(b)


def diff_values(
    a: Any, b: Any, path: str = "", *, rtol: float = 0.0, atol: float = 0.0
) -> Iterator[str]:
    """Every difference between two JSON values, as ``"<path>: <baseline> != <work tree>"``."""
    numbers = (int, float)
    if isinstance(a, numbers) and isinstance(b, numbers) and not isinstance(a, bool):
        if not _same_number(float(a), float(b), rtol, atol):
            yield f"{path or '(root)'}: {a!r} != {b!r}"
        return
    if type(a) is not type(b):
        yield f"{path or '(root)'}: {_short(a)} != {_short(b)}"
        return
    if isinstance(a, dict):
        for k in a.keys() - b.keys():
            yield f"{path}/{k}: only in the baseline"
        for k in b.keys() - a.keys():
            yield f"{path}/{k}: only in the work tree"
        for k in a.keys() & b.keys():
            yield from diff_values(a[k], b[k], f"{path}/{k}", rtol=rtol, atol=atol)
        return
    if isinstance(a, list):
        if len(a) != len(b):
            yield f"{path}: {len(a)} items != {len(b)} items"
            return
        for i, (x, y) in enumerate(zip(a, b)):
            yield from diff_values(x, y, f"{path}/{i}", rtol=rtol, atol=atol)
        return
    if a != b:
        yield f"{path or '(root)'}: {_short(a)} != {_short(b)}"


def _short(x: Any) -> str:
    text = json.dumps(x) if not isinstance(x, str) else repr(x)
    return text if len(text) <= 120 else text[:117] + "..."


def comparable_results(obj: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of a results object without its timing fields (see the module notes)."""
    out = {k: v for k, v in obj.items() if k not in TOP_IGNORED}
    out["config"] = {k: v for k, v in obj["config"].items() if k not in CONFIG_IGNORED}
    out["results"] = {
        shape: {
            m: {p: {k: v for k, v in e.items() if k not in ENTRY_TIMING} for p, e in pp.items()}
            for m, pp in per.items()
        }
        for shape, per in obj["results"].items()
    }
    return out


def compare_results(
    base: Mapping[str, Any], work: Mapping[str, Any], *, rtol: float = 0.0, atol: float = 0.0
) -> list[str]:
    """The differences between two results objects, timing fields ignored."""
    a, b = comparable_results(base), comparable_results(work)
    return sorted(diff_values(a, b, rtol=rtol, atol=atol))


def compare_models(base_dir: Path, work_dir: Path, *, rtol: float, atol: float) -> list[str]:
    """The differences between the model files of two runs (metadata timings ignored)."""
    problems: list[str] = []
    a = {p.name for p in (base_dir / "models").glob("*.json")}
    b = {p.name for p in (work_dir / "models").glob("*.json")}
    problems += [f"models/{n}: only in the baseline" for n in sorted(a - b)]
    problems += [f"models/{n}: only in the work tree" for n in sorted(b - a)]
    for name in sorted(a & b):
        x = json.loads((base_dir / "models" / name).read_text(encoding="utf-8"))
        y = json.loads((work_dir / "models" / name).read_text(encoding="utf-8"))
        for obj in (x, y):
            if isinstance(obj, dict) and isinstance(obj.get("metadata"), dict):
                meta = strip_durations(obj["metadata"])
                obj["metadata"] = {k: v for k, v in meta.items() if k not in MODEL_META_IGNORED}
        problems += sorted(diff_values(x, y, f"models/{name}", rtol=rtol, atol=atol))
    return problems


def compare_figures(base_dir: Path, work_dir: Path) -> list[str]:
    """The differences between the figures of two runs: missing files, and pixels that differ."""
    from matplotlib.image import imread

    a = {p.name for p in (base_dir / "figures").glob("*.png")}
    b = {p.name for p in (work_dir / "figures").glob("*.png")}
    problems = [f"figures/{n}: only in the baseline" for n in sorted(a - b)]
    problems += [f"figures/{n}: only in the work tree" for n in sorted(b - a)]
    for name in sorted(a & b):
        x, y = (d / "figures" / name for d in (base_dir, work_dir))
        if x.read_bytes() == y.read_bytes():
            continue
        px, py = imread(x), imread(y)
        if px.shape != py.shape:
            problems.append(
                f"figures/{name}: {px.shape[1]}x{px.shape[0]} vs {py.shape[1]}x{py.shape[0]}"
            )
        elif not (px == py).all():
            n = int((px != py).any(axis=-1).sum()) if px.ndim == 3 else int((px != py).sum())
            problems.append(f"figures/{name}: {n} of {px.shape[0] * px.shape[1]} pixels differ")
    return problems


def overlay_package(env: Path, files: list[str], into: Path) -> Path:
    """A copy of the baseline environment's ``dsmotion`` package in ``into`` with the given
    work-tree files (``python/dsmotion/...``) over it; the folder to put on ``PYTHONPATH``."""
    src = Path(check_environment(env))
    shutil.copytree(src, into / "dsmotion", ignore=shutil.ignore_patterns("__pycache__"))
    for rel in files:
        path = REPO / rel
        parts = Path(rel).parts
        if parts[:2] != ("python", "dsmotion") or not path.is_file():
            raise EquivalenceError(f"--overlay: {rel!r} is not a file under python/dsmotion")
        target = into.joinpath(*parts[1:])
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(path, target)
    return into


# --------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------
def parse_args(argv: list[str] | None) -> tuple[argparse.Namespace, list[str]]:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog="Any other argument is passed to `dsmotion bench lasa` on both sides "
        "(e.g. --option seds.n_components=4 --train-points 200 --metrics cosine_similarity).",
    )
    p.add_argument("--baseline", default=DEFAULT_BASELINE, help="git revision (default 27d176f)")
    p.add_argument(
        "--against",
        default=None,
        metavar="REVISION",
        help="compare with this revision (built like the baseline) instead of the work tree",
    )
    p.add_argument("--methods", default="seds,diffeo,lmds", help="default seds,diffeo,lmds")
    p.add_argument("--shapes", default="Angle,CShape,Sshape", help="default Angle,CShape,Sshape")
    p.add_argument("--protocols", default="all,split", help="default all,split")
    p.add_argument("--starts", type=int, default=100, help="convergence starts (default 100)")
    p.add_argument("--workers", type=int, default=1, help="workers of each side (default 1)")
    p.add_argument(
        "--figures", action="store_true", help="draw and compare figures too (default: none)"
    )
    p.add_argument(
        "--overlay",
        default=None,
        metavar="FILES",
        help="comma-separated work-tree files (python/dsmotion/...): the work side is the "
        "baseline environment with only these laid over its package",
    )
    p.add_argument("--models", action="store_true", help="compare the saved model files too")
    p.add_argument("--rtol", type=float, default=0.0, help="relative tolerance (default 0)")
    p.add_argument("--atol", type=float, default=0.0, help="absolute tolerance (default 0)")
    p.add_argument("--cache", type=Path, default=DEFAULT_CACHE, help=f"default {DEFAULT_CACHE}")
    p.add_argument("--rebuild", action="store_true", help="rebuild the baseline environment")
    p.add_argument("--keep", action="store_true", help="keep the two output folders")
    p.add_argument(
        "--build-only", action="store_true", help="build the baseline environment and stop"
    )
    return p.parse_known_args(argv)


def main(argv: list[str] | None = None) -> int:
    args, passthrough = parse_args(argv)
    try:
        commit = resolve_commit(args.baseline)
        env = build_baseline(commit, args.cache, rebuild=args.rebuild)
        if args.build_only:
            print(venv_python(env))
            return 0
        bench_args = ["--methods", args.methods, "--shapes", args.shapes]
        bench_args += ["--protocols", args.protocols, "--starts", str(args.starts)]
        bench_args += ["--workers", str(args.workers), "--no-progress"]
        bench_args += [] if args.figures else ["--no-figures"]
        bench_args += passthrough
        work_python: str | Path = sys.executable
        if args.against is not None:
            work_python = venv_python(build_baseline(resolve_commit(args.against), args.cache))
        runs = Path(tempfile.mkdtemp(prefix=f"run-{commit[:10]}-", dir=args.cache))
        envs = {}
        if args.overlay:
            files = [f.strip() for f in args.overlay.split(",") if f.strip()]
            tree = overlay_package(env, files, runs / "overlay")
            work_python, envs["work"] = venv_python(env), {**clean_env(), "PYTHONPATH": str(tree)}
        outs = {"baseline": runs / "baseline", "work": runs / "work"}
        commands = {
            "baseline": bench_command(venv_python(env), outs["baseline"], bench_args),
            "work": bench_command(work_python, outs["work"], bench_args),
        }
        _log(f"running `dsmotion bench lasa {' '.join(bench_args)}` on both sides")
        seconds = run_both(commands, runs, envs)
    except (EquivalenceError, subprocess.SubprocessError, OSError) as exc:
        print(f"lasa_equivalence: {exc}", file=sys.stderr)
        return 2
    base, work = (json.loads((o / "results.json").read_text("utf-8")) for o in outs.values())
    problems = compare_results(base, work, rtol=args.rtol, atol=args.atol)
    if args.models:
        problems += compare_models(outs["baseline"], outs["work"], rtol=args.rtol, atol=args.atol)
    if args.figures:
        problems += compare_figures(outs["baseline"], outs["work"])
    n_entries = sum(len(pp) for per in work["results"].values() for pp in per.values())
    _log(
        f"baseline {seconds['baseline']:.0f} s, work tree {seconds['work']:.0f} s "
        f"(run at the same time), {n_entries} entries compared"
    )
    if not args.keep:
        shutil.rmtree(runs, ignore_errors=True)
    else:
        _log(f"outputs kept in {runs}")
    if problems:
        other = "the work tree" if args.against is None else args.against
        print(f"{len(problems)} difference(s) between {commit[:10]} and {other}:")
        for line in problems:
            print(f"  {line}")
        return 1
    other = "the work tree" if args.against is None else args.against
    print(f"identical ({n_entries} entries; {commit[:10]} vs {other})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
