"""LMDS on the LASA handwriting data set, shape by shape, against its base (the "all" protocol).

For every shape the base (``--base``: ``seds``, ``diffeo``, ``linear``, …) is trained on all 7
demonstrations, LMDS (:class:`dsmotion.learners.lmds.LMDS`) is trained over it on the same
demonstrations, and both are evaluated on them:

* cosine similarity (Ahonen 2018, Algorithm 2) and cumulative error (Algorithm 1, summed over the
  demos), base → LMDS;
* convergence from ``--n-starts`` random starts (default 1000) drawn uniformly in the demonstrations'
  bounding box scaled 1.5× about its centre (the sampling of :func:`dsmotion.metrics.convergence_rate`:
  same seed, goal tolerance 1 % of the box diagonal, horizon 5× the longest demonstration, 2000 RK4
  steps). Every start that does not converge is re-run for 10× the horizon and classified as *slow*
  (reaches the goal then), *stalled* (stops far from the goal: ‖ẋ‖ < 1e-3 of the median demo speed)
  or *trapped* (still moving, e.g. on a cycle);
* training time of LMDS (modulation data, hyperparameter fit, data selection, GP) and of the base;
* evaluation time of one LMDS velocity inside the Rust core (``_time_velocity_ns``, no Python).

Prints a Markdown table and a summary. Use ``OPENBLAS_NUM_THREADS=1`` on a shared machine.

Run: ``python benches/lmds_lasa.py [--shapes Angle,Sshape] [--base seds] [--selection sparse]
[--n-starts 1000] [--speed] [--no-base-convergence] [--option key=value ...]``.

``--fit-speed REV`` instead times whole fits (base, LMDS's own check and the acceptance check
included) of the work tree against the LMDS of git revision ``REV`` (its ``lmds`` package or
module and ``_gp`` loaded from git into a temporary directory; the base learners are the work
tree's), alternating old and new ``--reps`` times in one process, and says whether the two model
files are identical, how many SEDS candidates the base fitted, the repair rounds, the acceptance
and the cosine similarity of both, and with ``--quality-starts N`` the N-start convergence rate
of both where the models differ.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import math
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from dsmotion import metrics
from dsmotion.data import lasa_shapes, load_lasa
from dsmotion.learners.lmds import LMDS
from dsmotion.rollout import rollout_batch


def random_starts(demos, n_starts: int, box_scale: float = 1.5, seed: int = 0):
    """The starts of :func:`dsmotion.metrics.convergence_rate` (same draw, same redraw rule)."""
    lo, hi = demos.bounding_box()
    diag = float(np.linalg.norm(hi - lo))
    tol = 0.01 * diag
    centre = 0.5 * (lo + hi)
    half = 0.5 * box_scale * (hi - lo)
    rng = np.random.default_rng(seed)
    starts = np.empty((0, demos.dim))
    while starts.shape[0] < n_starts:
        need = n_starts - starts.shape[0]
        cand = centre + half * rng.uniform(-1.0, 1.0, size=(need, demos.dim))
        cand = cand[np.linalg.norm(cand - demos.goal, axis=1) > tol]
        starts = np.vstack([starts, cand])
    return starts, tol


def convergence(model, demos, n_starts: int, n_steps: int = 2000):
    """(rate, {"slow": n, "stalled": n, "trapped": n}) of the random-start test."""
    X0, tol = random_starts(demos, n_starts)
    t_max = 5.0 * float(demos.durations().max())
    _, reached = rollout_batch(
        model, X0, dt=t_max / n_steps, n_steps=n_steps, method="rk4", goal=demos.goal, tol=tol
    )
    why = {"slow": 0, "stalled": 0, "trapped": 0}
    bad = np.flatnonzero(~reached)
    if bad.size:
        P, r2 = rollout_batch(
            model,
            X0[bad],
            dt=t_max / n_steps,
            n_steps=10 * n_steps,
            method="rk4",
            goal=demos.goal,
            tol=tol,
        )
        vref = float(
            np.median(np.linalg.norm(np.concatenate([tr.velocities for tr in demos]), axis=1))
        )
        for k in range(bad.size):
            if r2[k]:
                why["slow"] += 1
            elif np.linalg.norm(model.velocity(P[k, -1])) < 1e-3 * vref:
                why["stalled"] += 1
            else:
                why["trapped"] += 1
    return float(np.mean(reached)), why


def parse_options(items):
    out = {}
    for item in items or []:
        key, _, value = item.partition("=")
        try:
            out[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[key] = value
    return out


def old_lmds(revision: str):
    """The ``LMDS`` class of git revision ``revision``, loaded from git into a temporary
    directory: the package ``learners/lmds/`` (as ``lmds_old``) with that revision's ``_gp``, or
    the single module ``learners/lmds.py`` of revisions before the package.  Everything else
    (the base learners, the core) is the work tree's, so old and new differ by LMDS alone."""
    root = Path(__file__).resolve().parents[1]

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", *args], cwd=root, check=True, capture_output=True, text=True
        ).stdout

    folder = Path(tempfile.mkdtemp(prefix="lmds-old-"))
    (folder / "_gp_old.py").write_text(
        git("show", f"{revision}:python/dsmotion/learners/_gp.py"), encoding="utf-8"
    )
    pkg = "python/dsmotion/learners/lmds/"
    files = [Path(f).name for f in git("ls-tree", "--name-only", revision, pkg).split()]
    if not files:  # before the package
        src = git("show", f"{revision}:python/dsmotion/learners/lmds.py")
        (folder / "lmds_old.py").write_text(
            src.replace("from ._gp import", "from _gp_old import"), encoding="utf-8"
        )
    else:
        (folder / "lmds_old").mkdir()
        for f in files:
            src = git("show", f"{revision}:{pkg}{f}").replace(
                "from dsmotion.learners._gp import", "from _gp_old import"
            )
            (folder / "lmds_old" / f).write_text(src, encoding="utf-8")
    sys.path.insert(0, str(folder))
    return importlib.import_module("lmds_old").LMDS


def _timed_fit(cls, base: str, demos):
    """One fit: (seconds, base seconds, model, accepted, base candidates, repair rounds)."""
    learner = cls(base=base)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = learner.fit(demos)
    seconds = time.perf_counter() - t0
    r = learner.result_
    cands = getattr(
        getattr(getattr(learner, "base_learner_", None), "result_", None), "n_candidates", 0
    )
    rounds = int(r.convergence_check.get("rounds", 0))
    return seconds, r.base_fit_time_s, model, bool(r.accepted), cands, rounds


def _quality(model, demos, n_starts: int) -> tuple[float, float]:
    """(cosine similarity, convergence rate of ``n_starts`` box starts; nan for 0)."""
    cos = metrics.cosine_similarity(model, demos)
    conv = convergence(model, demos, n_starts)[0] if n_starts > 0 else math.nan
    return cos, conv


def fit_speed(shapes, base: str, revision: str, reps: int, n_starts: int = 0) -> None:
    """Old vs new fit times side by side (module docstring), one Markdown row per shape; with
    ``n_starts`` > 0 also each side's cosine similarity and convergence rate where the models
    differ."""
    old_cls = old_lmds(revision)
    load = open("/proc/loadavg").read().split()[:3]
    print(f"LMDS over `{base}`: fit time, {revision} vs work tree (best of {reps}); load {load}\n")
    print(
        "| shape | old (s) | new (s) | old / new | base old / new (s) | identical model "
        "| base candidates old / new | repair rounds old / new | accepted old / new "
        "| cos old / new | conv old / new | load |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    tot_old = tot_new = 0.0
    quality = []
    for s in shapes:
        demos = load_lasa(s)
        runs: dict[str, list] = {"old": [], "new": []}
        for _ in range(reps):
            for key, cls in (("old", old_cls), ("new", LMDS)):
                runs[key].append(_timed_fit(cls, base, demos))
        o, n = (min(runs[k], key=lambda r: r[0]) for k in ("old", "new"))
        tot_old, tot_new = tot_old + o[0], tot_new + n[0]
        same = o[2].to_json() == n[2].to_json()
        qo = _quality(o[2], demos, 0 if same else n_starts)
        qn = qo if same else _quality(n[2], demos, n_starts)
        quality.append((qo, qn))
        print(
            f"| {s} | {o[0]:.3f} | {n[0]:.3f} | {o[0] / n[0]:.2f} | {o[1]:.3f} / {n[1]:.3f} | "
            f"{same} | {o[4]} / {n[4]} | {o[5]} / {n[5]} | {o[3]} / {n[3]} | "
            f"{qo[0]:.4f} / {qn[0]:.4f} | {qo[1]:.3f} / {qn[1]:.3f} | "
            f"{open('/proc/loadavg').read().split()[0]} |",
            flush=True,
        )
    k = len(shapes)
    load = open("/proc/loadavg").read().split()[:3]
    cos = np.array([[q[0][0], q[1][0]] for q in quality])
    print(
        f"\nmean old {tot_old / k:.3f} s, new {tot_new / k:.3f} s, ratio {tot_old / tot_new:.2f}x; "
        f"mean cosine old {cos[:, 0].mean():.4f}, new {cos[:, 1].mean():.4f}; load {load}"
    )


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--shapes", default="all", help="comma-separated LASA shape names, or 'all' (30)"
    )
    ap.add_argument("--base", default="seds", help="base method name (make_learner)")
    ap.add_argument(
        "--selection", default=None, help="sparse | average | all (default: the learner's)"
    )
    ap.add_argument("--n-starts", type=int, default=1000)
    ap.add_argument(
        "--speed", action="store_true", help="learn_speed=True (also learn the speed factor κ)"
    )
    ap.add_argument(
        "--no-base-convergence",
        action="store_true",
        help="skip the random-start test of the base (slow bases such as diffeo)",
    )
    ap.add_argument("--option", action="append", help="extra LMDS option key=value (repeatable)")
    ap.add_argument(
        "--base-option", action="append", help="option of the base learner key=value (repeatable)"
    )
    ap.add_argument("--fit-speed", metavar="REV", help="time fits against git revision REV")
    ap.add_argument("--reps", type=int, default=2, help="--fit-speed: fits per shape and side")
    ap.add_argument(
        "--quality-starts",
        type=int,
        default=0,
        help="--fit-speed: convergence starts of each side where the models differ (0: none)",
    )
    return ap


def _shape_row(name: str, args, opts: dict, base_opts: dict) -> dict:
    """Fit one shape, print its table row, return its numbers."""
    demos = load_lasa(name)
    # the base by name, so that LMDS's convergence check may refit it (its time includes the refits)
    learner = LMDS(base=args.base, base_options=base_opts, **opts)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = learner.fit(demos)
    base = learner.base_model_
    r = learner.result_
    t_base = r.base_fit_time_s
    repairs = int(r.convergence_check.get("rounds", 0))
    cos_b, cos_l = (
        metrics.cosine_similarity(base, demos),
        metrics.cosine_similarity(model, demos),
    )
    ce_b, ce_l = metrics.cumulative_error(base, demos), metrics.cumulative_error(model, demos)
    if args.n_starts > 0:
        conv_b = (
            math.nan if args.no_base_convergence else convergence(base, demos, args.n_starts)[0]
        )
        conv_l, why = convergence(model, demos, args.n_starts)
    else:
        conv_b = conv_l = math.nan
        why = {"slow": 0, "stalled": 0, "trapped": 0}
    X, _ = demos.stacked()
    timed = (
        model if hasattr(model, "_time_velocity_ns") else learner.lmds_model_
    )  # inside the limit
    eval_us = timed._time_velocity_ns(X[:: max(1, X.shape[0] // 500)], calls=20000) * 1e-3
    ell = np.asarray(r.hyperparameters["length_scales"]) / demos.bounding_box_diagonal()
    n_bad = sum(why.values())
    why_s = "—" if n_bad == 0 else f"{n_bad} ({why['slow']}/{why['stalled']}/{why['trapped']})"
    row = dict(
        shape=name,
        cos_b=cos_b,
        cos_l=cos_l,
        ce_b=ce_b,
        ce_l=ce_l,
        conv_b=conv_b,
        conv_l=conv_l,
        why=why,
        n=r.n_points,
        fit=r.fit_time_s,
        base_fit=t_base,
        check=r.convergence_check.get("time_s", 0.0),
        eval_us=eval_us,
        repairs=repairs,
    )
    conv_b_s = "n/a" if math.isnan(conv_b) else f"{conv_b:.3f}"
    print(
        f"| {name} | {cos_b:.4f} | {cos_l:.4f} | {ce_b:.4g} | {ce_l:.4g} | {conv_b_s} | {conv_l:.3f} | {why_s} "
        f"| {r.n_points} | {', '.join(f'{v:.3f}' for v in ell)} | {r.fit_time_s:.2f} | {t_base:.2f} | {repairs} | {eval_us:.2f} |",
        flush=True,
    )
    return row


def _summary(rows: list, args) -> None:
    """The bullet list under the table."""
    n = len(rows)
    a = {
        k: np.array([row[k] for row in rows])
        for k in (
            "cos_b",
            "cos_l",
            "ce_b",
            "ce_l",
            "conv_b",
            "conv_l",
            "fit",
            "base_fit",
            "eval_us",
        )
    }
    print()
    print(
        f"- shapes: {n}; mean cosine similarity base {a['cos_b'].mean():.4f} → LMDS {a['cos_l'].mean():.4f}; "
        f"LMDS raises it on {int(np.sum(a['cos_l'] > a['cos_b']))}/{n} shapes"
    )
    print(
        f"- cumulative error lowered on {int(np.sum(a['ce_l'] < a['ce_b']))}/{n} shapes; "
        f"median ratio LMDS/base {np.median(a['ce_l'] / a['ce_b']):.3f}"
    )
    if args.n_starts > 0:
        tot = {k: sum(row["why"][k] for row in rows) for k in ("slow", "stalled", "trapped")}
        base_s = "n/a (not run)" if np.all(np.isnan(a["conv_b"])) else f"{np.mean(a['conv_b']):.4f}"
        print(
            f"- convergence: mean base {base_s}, LMDS {a['conv_l'].mean():.4f}; "
            f"min LMDS {a['conv_l'].min():.3f}; LMDS shapes ≥ 0.999: {int(np.sum(a['conv_l'] >= 0.999))}/{n}; "
            f"not converged in all: {sum(tot.values())} of {n * args.n_starts} "
            f"(slow {tot['slow']}, stalled {tot['stalled']}, trapped {tot['trapped']})"
        )
    print(
        f"- base refitted by LMDS's convergence check on {sum(row['repairs'] > 0 for row in rows)}/{n} shapes "
        f"({sum(row['repairs'] for row in rows)} rounds)"
    )
    chk = np.array([row["check"] for row in rows])
    print(
        f"- LMDS's convergence check (integration and refits): mean {chk.mean():.2f} s, max {chk.max():.2f} s"
    )
    print(
        f"- LMDS training: mean {a['fit'].mean():.2f} s, max {a['fit'].max():.2f} s (base training: mean "
        f"{a['base_fit'].mean():.2f} s, max {a['base_fit'].max():.2f} s)"
    )
    print(
        f"- LMDS evaluation in the core: mean {a['eval_us'].mean():.2f} µs, max {a['eval_us'].max():.2f} µs per point"
    )


def main(argv=None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)
    shapes = (
        list(lasa_shapes())
        if args.shapes == "all"
        else [s.strip() for s in args.shapes.split(",") if s.strip()]
    )
    if args.fit_speed:
        fit_speed(shapes, args.base, args.fit_speed, args.reps, args.quality_starts)
        return 0
    opts = parse_options(args.option)
    base_opts = parse_options(args.base_option)
    if args.selection:
        opts["selection"] = args.selection
    if args.speed:
        opts["learn_speed"] = True

    print(
        f'LMDS over `{args.base}` (options {base_opts or "default"}), LASA "all" protocol, options {opts or "default"}; '
        f"{args.n_starts} random starts per shape\n"
    )
    print(
        "| shape | cos base | cos LMDS | CE base | CE LMDS | conv base | conv LMDS | not converged (slow/stalled/trapped) "
        "| N | ℓ / diag | LMDS fit (s) | base fit (s) | base refits | eval (µs) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    rows = [_shape_row(name, args, opts, base_opts) for name in shapes]
    _summary(rows, args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
