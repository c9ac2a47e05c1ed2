"""How much of the gap to the published LASA "split" figures comes from the evaluation protocol.

The published SEDS figures on LASA's split protocol (train on demonstrations 1-4, test on 5-7;
6.34 mm/s prediction RMSE and DTW 3954 on the test demonstrations, 3.58 / 2782 on the training
ones) come from the LPV-DS evaluation scripts (ds-opt, ``evaluation-scripts/evaluate_SEDS.m``).
Their conventions, read from those scripts (not copied; re-implemented here from the description):

* data: the stored positions and velocities (mm, mm/s) of each demonstration, every 2nd sample
  (``sample = 2``: 500 of the 1000 points); the model is trained on those;
* prediction RMSE: f evaluated at the test points, compared with the stored velocities, RMSE per
  *coordinate* over all test points pooled, then the mean over the coordinates
  (``mean(rmse_error(...))``), not the RMSE of the error vector's norm;
* DTW: the model is simulated with explicit Euler, dt = 0.01 s, from the 20th retained sample of
  each test demonstration (not its first), all starts together, until every velocity component of
  every start has been below 0.1 mm/s for 4 steps (or 3000 steps); the DTW distance (sum of
  Euclidean costs along the warping path, unnormalised) between that simulated path and the
  500-point demonstration; the mean over the 3 test demonstrations.

Ours (``dsmotion.metrics``, docs/seds.md §7): all 1000 points; vRMSE = sqrt(mean ‖ẋ − f(x)‖²);
DTW between the RK4 reproduction from the demonstration's *first* point, sampled at its own
times, and the 1000-point demonstration, averaged over the test demonstrations.

This script fits each method on each shape twice (on the full training demonstrations, as our
benchmark does, and on every 2nd sample, as theirs does) and evaluates every model with both
conventions, one change at a time, so each convention's share of the gap is measured. Also: the
prediction RMSE against velocities from finite differences of the subsampled positions instead of
the stored ones.

Run: ``python benches/split_protocol.py [--shapes Angle,Sine] [--methods seds,lmds] [--markdown]``
(26 single-pattern shapes by default; about 2 minutes per method on one core).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings

import numpy as np

from dsmotion.data import Demonstrations, load_lasa, single_pattern_shapes
from dsmotion.learners import make_learner
from dsmotion.metrics import dtw_distance, evaluate

#: The published SEDS figures (LPV-DS evaluation: train / test).
PUBLISHED = {
    "seds": {"vrmse_train": 3.58, "vrmse_test": 6.34, "dtw_train": 2782.0, "dtw_test": 3954.0}
}
SUBSAMPLE = 2
START_INDEX = 19  # the 20th retained sample (MATLAB data_(1:2,20))
EULER_DT, EULER_TOL, EULER_MAX = 0.01, 0.1, 3000
TRAIN, TEST = (0, 1, 2, 3), (4, 5, 6)


def subsampled(demos: Demonstrations, k: int = SUBSAMPLE) -> Demonstrations:
    """Every k-th sample of each demonstration, stored velocities kept."""
    return Demonstrations.from_arrays(
        [tr.positions[::k] for tr in demos],
        times_list=[tr.times[::k] for tr in demos],
        velocities_list=[tr.velocities[::k] for tr in demos],
        goal=demos.goal,
        labels=list(demos.labels),
    )


def fd_velocities(demos: Demonstrations) -> Demonstrations:
    """The same positions with velocities by finite differences (np.gradient over the times)."""
    return Demonstrations.from_arrays(
        [tr.positions for tr in demos],
        times_list=[tr.times for tr in demos],
        velocities_list=[np.gradient(tr.positions, tr.times, axis=0) for tr in demos],
        goal=demos.goal,
        labels=list(demos.labels),
    )


def rmse_per_coordinate(model, demos: Demonstrations) -> float:
    """Their prediction RMSE: per-coordinate RMSE over the pooled points, mean over coordinates."""
    X, V = demos.stacked()
    F = np.asarray(model.velocity_batch(X))
    return float(np.mean(np.sqrt(np.mean((F - V) ** 2, axis=0))))


def rmse_norm(model, demos: Demonstrations) -> float:
    """Our vRMSE: sqrt(mean ‖ẋ − f(x)‖²)."""
    X, V = demos.stacked()
    F = np.asarray(model.velocity_batch(X))
    return float(np.sqrt(np.mean(np.sum((F - V) ** 2, axis=1))))


def euler_simulation(model, starts: np.ndarray) -> list[np.ndarray]:
    """Explicit Euler from all starts together, dt = 0.01, until every velocity component of every
    start has been below 0.1 for the last 4 steps (or 3000 steps); one (T, d) path per start."""
    x = np.array(starts, dtype=np.float64)
    xs, vs = [x.copy()], []
    i = 1
    while True:
        v = np.asarray(model.velocity_batch(x))
        vs.append(v)
        x = x + v * EULER_DT
        xs.append(x.copy())
        if i > 3 and (np.all(np.abs(np.array(vs[-4:])) < EULER_TOL) or i > EULER_MAX - 2):
            break
        i += 1
    path = np.array(xs[:-1])  # the last state is dropped, as the published simulation does
    return [path[:, n, :] for n in range(path.shape[1])]


def dtw_published(model, demos: Demonstrations, start_index: int = START_INDEX) -> float:
    """Their DTW: Euler paths from the 20th (subsampled) sample vs the subsampled demonstrations."""
    starts = np.array([tr.positions[start_index] for tr in demos])
    paths = euler_simulation(model, starts)
    return float(np.mean([dtw_distance(p, tr.positions) for p, tr in zip(paths, demos)]))


def dtw_from_index(model, demos: Demonstrations, start_index: int) -> float:
    """Euler paths as theirs, from a chosen sample (0: the first) vs the given demonstrations."""
    return dtw_published(model, demos, start_index)


def fit(method: str, demos: Demonstrations, options: dict):
    learner = make_learner(method, **options)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        t0 = time.perf_counter()
        model = learner.fit(demos)
        seconds = time.perf_counter() - t0
    names = sorted({w.category.__name__ for w in caught})
    return model, seconds, names


def _takes_seed(method: str) -> bool:
    import inspect

    from dsmotion.learners import method_info

    return "seed" in inspect.signature(method_info(method).load()).parameters


def run_shapes_seeds(shape: str, method: str, options: dict, seeds: list[int] | None) -> dict:
    """:func:`run_shape` for each seed (the learner's ``seed`` option), numbers averaged."""
    if not seeds or not _takes_seed(method):
        return run_shape(shape, method, options)
    rows = [run_shape(shape, method, {**options, "seed": s}) for s in seeds]
    out = dict(rows[0])
    for k, v in out.items():
        if isinstance(v, float):
            out[k] = float(np.mean([r[k] for r in rows]))
    return out


def run_shape(shape: str, method: str, options: dict) -> dict:
    demos = load_lasa(shape)
    train, test = demos.split(list(TRAIN), list(TEST))
    train2, test2 = subsampled(train), subsampled(test)
    row: dict = {"shape": shape}
    for tag, data in (("full", train), ("sub2", train2)):
        model, seconds, warn = fit(method, data, options)
        row[f"{tag}_fit_s"] = seconds
        row[f"{tag}_warnings"] = warn
        ours = evaluate(model, test, ["vrmse", "dtw"])
        ours_train = evaluate(model, train, ["vrmse", "dtw"])
        row[f"{tag}_ours_vrmse"] = ours["vrmse"]
        row[f"{tag}_ours_dtw"] = ours["dtw"]
        row[f"{tag}_ours_vrmse_train"] = ours_train["vrmse"]
        row[f"{tag}_ours_dtw_train"] = ours_train["dtw"]
        # one convention at a time
        row[f"{tag}_vrmse_coord_1000"] = rmse_per_coordinate(model, test)
        row[f"{tag}_vrmse_norm_500"] = rmse_norm(model, test2)
        row[f"{tag}_vrmse_coord_500"] = rmse_per_coordinate(model, test2)  # = published convention
        row[f"{tag}_vrmse_coord_500_fd"] = rmse_per_coordinate(model, fd_velocities(test2))
        row[f"{tag}_vrmse_coord_500_train"] = rmse_per_coordinate(model, train2)
        row[f"{tag}_dtw_ours_500"] = float(
            np.mean(
                [
                    dtw_distance(r, tr.positions)
                    for r, tr in zip(_reproductions(model, test2), test2)
                ]
            )
        )
        row[f"{tag}_dtw_euler_first_500"] = dtw_from_index(model, test2, 0)
        row[f"{tag}_dtw_pub"] = dtw_published(model, test2)  # = published convention
        row[f"{tag}_dtw_pub_train"] = dtw_published(model, train2)
    return row


def _reproductions(model, demos: Demonstrations) -> list[np.ndarray]:
    from dsmotion.metrics import reproduce

    return reproduce(model, demos)


COLUMNS = [
    ("full_ours_vrmse", "A. ours: vRMSE ‖·‖, 1000 pts, model trained on 1000"),
    ("full_vrmse_coord_1000", "B. = A, RMSE per coordinate, mean over coordinates"),
    ("full_vrmse_norm_500", "C. = A, every 2nd test point"),
    ("full_vrmse_coord_500", "D. = B + C (their convention), model trained on 1000"),
    ("sub2_vrmse_coord_500", "E. their convention, model trained on every 2nd point"),
    ("sub2_vrmse_coord_500_fd", "F. = E, finite-difference test velocities"),
]
DTW_COLUMNS = [
    ("full_ours_dtw", "A. ours: RK4 at the demo's times from its 1st point vs 1000 pts"),
    ("full_dtw_ours_500", "B. = A vs every 2nd point (500)"),
    ("full_dtw_euler_first_500", "C. = B, Euler dt 0.01 until at rest, from the 1st point"),
    ("full_dtw_pub", "D. = C from the 20th retained point (their convention)"),
    ("sub2_dtw_pub", "E. their convention, model trained on every 2nd point"),
]


def _pub(pub: dict, key: str, fmt: str) -> str:
    return format(pub[key], fmt) if key in pub else "—"


def markdown(method: str, rows: list[dict], options: dict, seeds: str | None = None) -> str:
    def mean(key: str) -> float:
        return float(np.mean([r[key] for r in rows]))

    pub = PUBLISHED.get(method, {})
    seeds = f", each the mean of the fits with seeds {seeds}" if seeds else ""
    out = [
        f"### {method}"
        + (f" ({', '.join(f'{k}={v!r}' for k, v in options.items())})" if options else ""),
        "",
    ]
    out += [f"Means over {len(rows)} shapes{seeds} (test demonstrations 5–7 unless marked).", ""]
    out += ["| velocity RMSE, test (mm/s) | mean |", "|---|---:|"]
    out += [f"| {label} | {mean(key):.2f} |" for key, label in COLUMNS]
    if pub:
        out.append(f"| published (LPV-DS evaluation) | {pub['vrmse_test']:.2f} |")
    out += ["", "| DTW, test | mean |", "|---|---:|"]
    out += [f"| {label} | {mean(key):.0f} |" for key, label in DTW_COLUMNS]
    if pub:
        out.append(f"| published (LPV-DS evaluation) | {pub['dtw_test']:.0f} |")
    out += [
        "",
        "| training demonstrations 1–4 | ours (A) | their convention (E) | published |",
        "|---|---:|---:|---:|",
    ]
    out.append(
        f"| velocity RMSE (mm/s) | {mean('full_ours_vrmse_train'):.2f} | "
        f"{mean('sub2_vrmse_coord_500_train'):.2f} | {_pub(pub, 'vrmse_train', '.2f')} |"
    )
    out.append(
        f"| DTW | {mean('full_ours_dtw_train'):.0f} | {mean('sub2_dtw_pub_train'):.0f} | "
        f"{_pub(pub, 'dtw_train', '.0f')} |"
    )
    out += [
        "",
        "Per shape (test): ours A → their convention E.",
        "",
        "| shape | vRMSE A | vRMSE E | DTW A | DTW E | fit s (1000 / 500) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        out.append(
            f"| {r['shape']} | {r['full_ours_vrmse']:.2f} | {r['sub2_vrmse_coord_500']:.2f} | "
            f"{r['full_ours_dtw']:.0f} | {r['sub2_dtw_pub']:.0f} | "
            f"{r['full_fit_s']:.1f} / {r['sub2_fit_s']:.1f} |"
        )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--shapes", default=None, help="comma-separated (default: the 26 single-pattern shapes)"
    )
    ap.add_argument("--methods", default="seds")
    ap.add_argument("--option", action="append", default=[], metavar="METHOD.KEY=VALUE")
    ap.add_argument(
        "--seeds",
        default=None,
        help="comma-separated learner seeds to average over (default: one fit)",
    )
    args = ap.parse_args(argv)
    import ast

    shapes = args.shapes.split(",") if args.shapes else list(single_pattern_shapes())
    per_method: dict[str, dict] = {}
    for item in args.option:
        head, _, value = item.partition("=")
        m, _, key = head.partition(".")
        try:
            per_method.setdefault(m, {})[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            per_method.setdefault(m, {})[key] = value
    t0 = time.perf_counter()
    for method in args.methods.split(","):
        opts = per_method.get(method, {})
        rows = []
        for s in shapes:
            r = run_shapes_seeds(
                s, method, opts, [int(x) for x in args.seeds.split(",")] if args.seeds else None
            )
            rows.append(r)
            print(
                f"{method} {s}: ours {r['full_ours_vrmse']:.2f} mm/s / {r['full_ours_dtw']:.0f}, "
                f"theirs {r['sub2_vrmse_coord_500']:.2f} / {r['sub2_dtw_pub']:.0f}",
                file=sys.stderr,
                flush=True,
            )
        print(markdown(method, rows, opts, args.seeds if _takes_seed(method) else None))
        print()
    print(f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
