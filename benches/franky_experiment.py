"""The thesis's robot experiment (Ahonen 2018, Ch. 5) through franky/libfranka on franky-sim's FR3.

    python benches/franky_experiment.py                          # seds, diffeo, lmds × patterns 1-3 × 5
    python benches/franky_experiment.py --methods seds --patterns 1 --n 2 --duration 6

For each pattern and method, the demonstrations and the model come from the in-process experiment
(``dsmotion.robot.experiment.run_experiment``, with one short in-process reproduction only to get
the model file); the 5 reproduction starts are those of the in-process version (the demonstrations'
starts plus the same seeded offsets).  Each start is reached on the FR3 with a franky
``CartesianMotion`` (hand orientation of the FR3's start pose), then
:func:`~dsmotion.robot.franky_backend.run_franky` reproduces the model.  Per run: arrival, final
distance, ``control_command_success_rate`` (min, mean), reflex / libfranka errors, commanded
against measured Cartesian speed and our code's time per cycle.  Writes ``<out>/franky.json`` and
prints a Markdown table (also ``<out>/franky_table.md``).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

import dsmotion as dm
from dsmotion.robot.demos import joint_recordings_to_demonstrations, load_joint_recordings
from dsmotion.robot.experiment import run_experiment
from dsmotion.robot.franky_backend import (
    FRANKY_COLUMNS,
    FrankyConfig,
    connect,
    import_franky,
    run_franky,
)
from dsmotion.robot.franky_sim import FrankySim
from dsmotion.robot.panda import build_panda


def _starts(out: Path, pattern: int, n: int, seed: int, spread: float) -> np.ndarray:
    """The in-process experiment's reproduction starts (same rule and seed)."""
    recs = load_joint_recordings(out / "demonstrations_joint.npz")
    cart = joint_recordings_to_demonstrations(recs, build_panda(), downsample=10)
    starts = cart.starts()
    rng = np.random.default_rng(10_000 + 100 * pattern + seed)
    return np.array([starts[i % len(starts)] + rng.uniform(-spread, spread, 3) for i in range(n)])


def _arguments() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--methods", nargs="+", default=["seds", "diffeo", "lmds"])
    ap.add_argument("--patterns", nargs="+", type=int, default=[1, 2, 3])
    ap.add_argument("--n", type=int, default=5, help="reproductions per method and pattern")
    ap.add_argument("--runs", nargs="+", type=int, default=None, help="only these run indices")
    ap.add_argument("--duration", type=float, default=10.0, help="[s] on the robot's clock")
    ap.add_argument("--out", default="franky_experiment")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--models",
        default=None,
        metavar="DIR",
        help="reuse the models and demonstrations of an earlier --out DIR (no training)",
    )
    ap.add_argument(
        "--merge",
        nargs="+",
        default=None,
        metavar="JSON",
        help="only print the tables of these franky.json files (runs made in pieces)",
    )
    ap.add_argument(
        "--in-process",
        action="store_true",
        help="instead of franky-sim: the same models and starts on the in-process FR3 "
        "(build_panda(robot_model='fr3'), the 1 kHz loop of dsmotion.robot.loop)",
    )
    ap.add_argument("--safety-factor", type=float, default=FrankyConfig.safety_factor)
    ap.add_argument("--dynamics-factor", type=float, default=FrankyConfig.dynamics_factor)
    return ap.parse_args()


def _models(a: argparse.Namespace, out: Path, rows: list[dict]) -> dict:
    """(method, pattern) -> (model, starts): trained by the in-process experiment, or loaded."""
    models: dict[tuple[str, int], tuple[object, np.ndarray]] = {}
    for p in a.patterns:
        for m in a.methods:
            d = out / f"p{p}_{m}"
            src = d if a.models is None else Path(a.models) / f"p{p}_{m}"
            t0 = time.perf_counter()
            try:
                if a.models is None:
                    run_experiment(
                        m,
                        p,
                        duration=0.2,
                        out_dir=str(d),
                        n_reproductions=1,
                        seed=a.seed,
                        record=False,
                        figure=False,
                    )
                    print(f"trained {m} pattern {p} in {time.perf_counter() - t0:.1f} s")
                d.mkdir(parents=True, exist_ok=True)
                models[(m, p)] = (
                    dm.load_model(str(src / "model.json")),
                    _starts(src, p, a.n, a.seed, 0.03),
                )
            except Exception as e:
                print(f"{m} pattern {p}: training failed: {type(e).__name__}: {e}", flush=True)
                rows.append(
                    {"method": m, "pattern": p, "run": -1, "error": f"{type(e).__name__}: {e}"}
                )
    return models


def _reproduce(a: argparse.Namespace, out: Path, models: dict, rows: list[dict]) -> None:
    """Each start: reach it with a franky CartesianMotion, then run_franky."""
    franky = import_franky()
    with FrankySim() as sim:
        robot = connect(sim.hostname)
        home = list(robot.state.q)
        quat = list(robot.state.O_T_EE.quaternion)
        for (m, p), (model, starts) in models.items():
            for i, x0 in enumerate(starts):
                if a.runs is not None and i not in a.runs:
                    continue
                robot.recover_from_errors()
                robot.move(franky.JointMotion(home, relative_dynamics_factor=0.3))
                target = franky.Affine(list(x0), quat)
                robot.move(franky.CartesianMotion(target, relative_dynamics_factor=0.3))
                config = FrankyConfig(
                    duration=a.duration,
                    record=out / f"p{p}_{m}" / f"franky_{i}.dsrec",
                    safety_factor=a.safety_factor,
                    dynamics_factor=a.dynamics_factor,
                )
                res = run_franky(model, robot, config)
                row = {"method": m, "pattern": p, "run": i, "start": x0.tolist(), **res.summary()}
                row["arrival_time"] = _arrival_time(res)
                rows.append(row)
                print(
                    f"{m} p{p} run {i}: {res.stop_reason}, final {1e3 * res.final_distance:.2f} mm"
                    f" at {res.timing.get('robot_time_s', float('nan')):.2f} s robot time "
                    f"(clock rate {res.timing.get('robot_clock_rate', float('nan')):.2f}), "
                    f"success rate min {res.success_rate_min:.3f}, errors {res.franka_errors!r}",
                    flush=True,
                )


def _in_process(a: argparse.Namespace, out: Path, models: dict) -> None:
    """The same models and starts (``run_experiment``'s rule and seed) on the in-process FR3."""
    fr3 = build_panda(robot_model="fr3")
    lines = [
        "| pattern | method | reached | final distance [mm] mean / max | arrival [s] mean / max "
        "| stop reasons |",
        "|---|---|---|---|---|---|",
    ]
    n_ok = n = 0
    for (m, p), (model, _) in sorted(models.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        src = Path(a.models) / f"p{p}_{m}" if a.models is not None else out / f"p{p}_{m}"
        s = run_experiment(
            m,
            p,
            duration=a.duration,
            out_dir=str(out / f"p{p}_{m}_inprocess"),
            n_reproductions=a.n,
            seed=a.seed,
            demos=str(src / "demonstrations_joint.npz"),
            model=model,
            panda=fr3,
            record=False,
            figure=False,
        )
        fd = np.array([r["final_distance"] for r in s["runs"] if "final_distance" in r]) * 1e3
        reasons = sorted({r["stop_reason"] for r in s["runs"]})
        at = [r["sim_time"] for r in s["runs"] if r.get("stop_reason") == "goal_reached"]
        arrival = f"{np.mean(at):.2f} / {np.max(at):.2f}" if at else "–"
        lines.append(
            f"| {p} | {m} | {s['reached_goal']}/{len(s['runs'])} | {fd.mean():.1f} / "
            f"{fd.max():.1f} | {arrival} | {', '.join(reasons)} |"
        )
        n_ok, n = n_ok + s["reached_goal"], n + len(s["runs"])
        print(lines[-1], flush=True)
    lines += ["", f"{n_ok}/{n} reached the goal (in-process FR3)"]
    table = "\n".join(lines) + "\n"
    (out / "inprocess_table.md").write_text(table, encoding="utf-8")
    print(table)


def _arrival_time(res) -> float:
    """Robot-clock time [s] of the ``goal_reached`` stop (NaN if it did not arrive)."""
    if res.stop_reason != "goal_reached" or res.data is None or not len(res.data):
        return float("nan")
    return float(res.data[-1, FRANKY_COLUMNS.index("t")])


def main() -> None:
    a = _arguments()
    if a.merge:
        rows = [r for f in a.merge for r in json.loads(Path(f).read_text(encoding="utf-8"))]
        print(_table(rows))
        print(_run_table(rows))
        return
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    models = _models(a, out, rows)  # training first (the in-process experiment writes them)
    if a.in_process:
        _in_process(a, out, models)
        return
    _reproduce(a, out, models, rows)
    (out / "franky.json").write_text(json.dumps(rows, indent=1, default=str), encoding="utf-8")
    table = _table(rows) + "\n" + _run_table(rows)
    (out / "franky_table.md").write_text(table, encoding="utf-8")
    print(table)


def _run_table(rows: list[dict]) -> str:
    """One line per run."""
    head = (
        "| pattern | method | run | stop | final distance [mm] | arrival [s, robot clock] "
        "| success rate min / mean | errors | peak speed ours / libfranka / measured [m/s] "
        "| mean speed libfranka / measured [m/s] | our code per cycle median / p99 [µs] "
        "| robot clock / wall clock |"
    )
    lines = [head, "|" + "---|" * 12]
    for r in sorted(
        (r for r in rows if r["run"] >= 0), key=lambda r: (r["pattern"], r["method"], r["run"])
    ):
        sp, tm = r["speed"], r["timing"]
        lines.append(
            f"| {r['pattern']} | {r['method']} | {r['run']} | {r['stop_reason']} | "
            f"{1e3 * r['final_distance']:.2f} | {r.get('arrival_time', float('nan')):.2f} | "
            f"{r['success_rate_min']:.3f} / {r['success_rate_mean']:.3f} | "
            f"{r['franka_errors'] or 0} | {sp['ours_max']:.3f} / {sp['commanded_max']:.3f} / "
            f"{sp['measured_max']:.3f} | {sp['commanded_mean']:.3f} / {sp['measured_mean']:.3f} "
            f"| {tm['controller_median_us']:.0f} / {tm['controller_p99_us']:.0f} | "
            f"{tm.get('robot_clock_rate', float('nan')):.2f} |"
        )
    return "\n".join(lines) + "\n"


def _table(rows: list[dict]) -> str:
    head = (
        "| pattern | method | reached | final distance [mm] mean / max | success rate min / mean "
        "| reflex or libfranka errors | peak speed ours / libfranka / measured [m/s] "
        "| our code per cycle median / p99 [µs] |"
    )
    lines = [head, "|" + "---|" * 8]
    keys = sorted({(r["pattern"], r["method"]) for r in rows})
    for p, m in keys:
        rs = [r for r in rows if r["pattern"] == p and r["method"] == m and r["run"] >= 0]
        bad = [r for r in rows if r["pattern"] == p and r["method"] == m and r["run"] < 0]
        if not rs:
            lines.append(f"| {p} | {m} | – | {bad[0]['error'] if bad else ''} | | | | |")
            continue
        fd = np.array([r["final_distance"] for r in rs]) * 1e3
        errs = [r["franka_errors"] for r in rs if r["franka_errors"]]

        def sp(k, rs=rs):
            return max(r["speed"].get(k, float("nan")) for r in rs)

        lines.append(
            f"| {p} | {m} | {sum(r['reached_goal'] for r in rs)}/{len(rs)} | {fd.mean():.1f} / "
            f"{fd.max():.1f} | {min(r['success_rate_min'] for r in rs):.3f} / "
            f"{np.mean([r['success_rate_mean'] for r in rs]):.3f} | "
            f"{len(errs)}{': ' + errs[0] if errs else ''} | {sp('ours_max'):.3f} / "
            f"{sp('commanded_max'):.3f} / {sp('measured_max'):.3f} | "
            f"{np.median([r['timing']['controller_median_us'] for r in rs]):.0f} / "
            f"{max(r['timing']['controller_p99_us'] for r in rs):.0f} |"
        )
    n_ok = sum(r.get("reached_goal", False) for r in rows if r["run"] >= 0)
    n = sum(1 for r in rows if r["run"] >= 0)
    lines.append("")
    lines.append(
        f"{n_ok}/{n} reached the goal; runs with a safety stop: "
        f"{sum(r.get('safety_stop', False) for r in rows if r['run'] >= 0)}"
    )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    tempfile.tempdir = None
    main()
