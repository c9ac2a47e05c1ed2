"""Per-tick cost of the 1 kHz Panda loop: the Rust core vs the NumPy reference evaluator.

    python benches/robot_loop.py            # 10 s simulated runs + 10 s of real-time 1 kHz
    python benches/robot_loop.py --quick    # 2 s each

For a SEDS model (K = 6, 3-D, built from fixed random parameters) and a linear DS, the same loop
(state → Pinocchio FK/Jacobian → DS → DLS IK → low-pass → rate limiter → safety checks → servo →
mj_step) runs with the model evaluated by the Rust core (``velocity_into``, no allocation) and by its
NumPy twin (``dsmotion.reference.SEDSModel`` with the same parameters, ``velocity(x)``).  Printed in
µs per tick, median / p99 / max:

* compute  = controller (state, FK, DS, IK, checks) + smoothing (filter, limiter, joint-limit check,
  servo command) — what runs in the control process;
* physics  = ``mj_step`` (the simulated robot, not part of a real controller);
* DS only  = one model evaluation, timed in isolation.

Before/after (issue 14): the SEDS row on the Rust core runs twice, alternating, with the whole
tick in Python/NumPy (before: ``CORE_TICK = False``) and with the core calls (after, the
default: the DS command and the IK in ``dsmotion._core.ControllerKernel``, the robot side in
``RobotSideKernel``; the first table's "Rust core" rows run them); the largest joint-trajectory
difference between the two is printed (they agree to rounding, not bit for bit;
``scripts/loop_equivalence.py --mode kernel`` compares them scenario by scenario).
``DSMOTION_CORE_TICK=0``/``1`` in the environment overrides the flag for every row.

Then (issue 14, fourth session) the robot-side smoothing — joint-limit guard, low-pass, rate
limiter, reflex, the executed state — in Python (before) and as one core call
(``dsmotion._core.RobotSideKernel``, ``robot.loop.core_tick.CORE_SMOOTHING``; after, the default),
alternating in one process with the controller kernel on in both, and whether their recordings
are equal bit for bit; then the medians of the tick's steps (perf_counter_ns around each step).

Then a real-time run (1 kHz wall clock, hybrid sleep/busy wait, gc off) counts deadline misses.
Timings depend on the machine and on its load (printed beside the table): run it on an idle machine.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np

import dsmotion
import dsmotion.reference as ref
from dsmotion.robot.kinematics import PandaKinematics
from dsmotion.robot.loop import ControlLoop, LoopConfig
from dsmotion.robot.loop import controller as _controller
from dsmotion.robot.loop import core_tick as _core_tick
from dsmotion.robot.panda import Q_HOME, build_panda


def seds_parameters(goal, k=6, seed=0):
    """Fixed random SEDS parameters: A_k = −(B Bᵀ + 0.5 I) + (C − Cᵀ) (stable by construction)."""
    rng = np.random.default_rng(seed)
    d = 3
    priors = rng.uniform(0.5, 1.5, k)
    means = goal + rng.normal(0, 0.1, (k, d))
    covs = []
    for _ in range(k):
        L = rng.normal(0, 0.05, (d, d)) + 0.05 * np.eye(d)
        covs.append(L @ L.T + 1e-3 * np.eye(d))
    a = []
    for _ in range(k):
        B = rng.normal(0, 0.7, (d, d))
        C = rng.normal(0, 0.7, (d, d))
        a.append(-(B @ B.T + 0.5 * np.eye(d)) + (C - C.T))
    return priors, means, np.array(covs), np.array(a), goal


def ds_call_time(model, x, n=20000):
    out = np.zeros(3)
    if hasattr(model, "velocity_into"):
        f = lambda: model.velocity_into(x, out)
    else:
        f = lambda: model.velocity(x)
    for _ in range(1000):
        f()
    best = []
    for _ in range(5):
        t0 = time.perf_counter_ns()
        for _ in range(n):
            f()
        best.append((time.perf_counter_ns() - t0) / n / 1e3)
    return min(best)


def loop_timing(panda, model, duration, realtime=False, rt_priority=None, cpu=None, core_tick=None):
    cfg = LoopConfig(stop_at_goal=False, keep_in_memory=True, rt_priority=rt_priority, cpu=cpu)
    saved = _controller.CORE_TICK
    if core_tick is not None:
        _controller.CORE_TICK = core_tick
    try:
        ControlLoop(panda, model, cfg).run(0.5)  # warm-up
        return ControlLoop(panda, model, cfg).run(duration, realtime=realtime)
    finally:
        _controller.CORE_TICK = saved


def smoothing_before_after(panda, model, duration, rounds=3):
    """The SEDS loop (controller kernel on) with the robot-side smoothing in Python (before) and
    as one core call (``RobotSideKernel``, ``robot.loop.core_tick.CORE_SMOOTHING``; after),
    alternating in ``rounds`` runs; returns the last result of each and the medians of their
    compute median / p99, smoothing and controller medians over the rounds."""
    out = {False: [], True: []}
    saved = _core_tick.CORE_SMOOTHING
    try:
        for _ in range(rounds):
            for flag in (False, True):
                _core_tick.CORE_SMOOTHING = flag
                out[flag].append(loop_timing(panda, model, duration / rounds))
    finally:
        _core_tick.CORE_SMOOTHING = saved
    keys = ("compute_median_us", "compute_p99_us", "smoothing_median_us", "controller_median_us")
    med = {
        f: [float(np.median([r.timing[k] for r in runs])) for k in keys] for f, runs in out.items()
    }
    return out[False][-1], out[True][-1], med


def profile_tick(panda, model, duration):
    """Per-part medians [µs] of the tick's steps over a ``duration`` run (perf_counter_ns around
    each step closure, the timer's own cost subtracted), and the run's result."""
    import dsmotion.robot.loop.loop as L

    samples, pc = {}, time.perf_counter_ns

    def timed(name, f):
        acc = samples.setdefault(name, [])

        def w(*a):
            t = pc()
            r = f(*a)
            acc.append(pc() - t)
            return r

        w.__dict__.update(f.__dict__)  # e.g. the core step's `orient`
        if hasattr(f, "core") and callable(getattr(f, "core", (None,))[0]):
            w.core = (timed(name, f.core[0]), *f.core[1:])  # the kinematics of the core tick
        return w

    def wrap(mod, name, label, pair=False):
        orig = getattr(mod, name)
        if pair:
            setattr(mod, name, lambda *a: (lambda s, k: (timed(label, s), k))(*orig(*a)))
        else:
            setattr(mod, name, lambda *a: timed(label, orig(*a)))
        return mod, name, orig

    parts = [
        (L, "make_sensor_read", "1 sensors", False),
        (L, "make_kinematics", "2 kinematics (one Pinocchio call)", False),
        (_controller, "make_core_step", "2-4 orientation error, DS, IK (ControllerKernel)", False),
        (L, "make_checks", "5 checks (workspace, stop prediction, goal)", False),
        (L, "make_core_robot_side", "6-8 robot side (RobotSideKernel)", True),
        (L, "make_servo", "9 servo + mj_step (not compute)", False),
    ]
    saved = [wrap(*p) for p in parts]
    try:
        ControlLoop(panda, model, LoopConfig(stop_at_goal=False)).run(0.3)
        samples.clear()
        res = ControlLoop(panda, model, LoopConfig(stop_at_goal=False)).run(duration)
    finally:
        for mod, name, orig in saved:
            setattr(mod, name, orig)
    empty = timed("empty", lambda: None)
    for _ in range(20000):
        empty()
    over = float(np.median(samples.pop("empty")))
    return {k: (float(np.median(v)) - over) * 1e-3 for k, v in samples.items() if v}, res


def before_after(panda, model, duration, rounds=3):
    """The SEDS loop with the Python command + IK (before) and the one-call core step (after),
    alternating in ``rounds`` runs of ``duration / rounds`` each; returns the last result of each
    and the medians of their compute median / p99 over the rounds."""
    out = {False: [], True: []}
    for _ in range(rounds):
        for flag in (False, True):
            out[flag].append(loop_timing(panda, model, duration / rounds, core_tick=flag))
    med = {
        flag: tuple(
            float(np.median([r.timing[key] for r in runs]))
            for key in ("compute_median_us", "compute_p99_us", "controller_median_us")
        )
        for flag, runs in out.items()
    }
    return out[False][-1], out[True][-1], med


def load_average():
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def row(name, res, ds_us):
    t = res.timing
    return (
        f"| {name} | {t['compute_median_us']:.1f} | {t['compute_p99_us']:.1f} | {t['compute_max_us']:.0f} | "
        f"{t['controller_median_us']:.1f} | {t['smoothing_median_us']:.1f} | {t['physics_median_us']:.1f} | "
        f"{t['total_median_us']:.1f} | {ds_us:.2f} |"
    )


def print_smoothing_and_profile(panda, core_seds, duration, rounds):
    """The robot-side before/after table (:func:`smoothing_before_after`) and the per-step
    profile (:func:`profile_tick`), with the load."""
    before_s, after_s, ms = smoothing_before_after(panda, core_seds, duration, rounds)
    print("## before / after: the robot-side smoothing as one core call per tick (SEDS K=6)\n")
    print(
        "| path | compute median | compute p99 | smoothing median | controller median |\n"
        "|---|---|---|---|---|\n"
        f"| before: guard, low-pass, rate limiter, reflex in Python | {ms[False][0]:.1f} | "
        f"{ms[False][1]:.1f} | {ms[False][2]:.1f} | {ms[False][3]:.1f} |\n"
        f"| after: one core call (RobotSideKernel) | {ms[True][0]:.1f} | {ms[True][1]:.1f} | "
        f"{ms[True][2]:.1f} | {ms[True][3]:.1f} |\n"
        f"| ratio before/after | {ms[False][0] / ms[True][0]:.2f}× | "
        f"{ms[False][1] / ms[True][1]:.2f}× | {ms[False][2] / ms[True][2]:.2f}× | "
        f"{ms[False][3] / ms[True][3]:.2f}× |\n"
    )
    qa, qb = before_s.recording.data, after_s.recording.data
    timed_cols = [i for i, c in enumerate(before_s.recording.columns) if c.endswith("_us")]
    same = qa.shape == qb.shape and np.array_equal(
        np.delete(qa, timed_cols, axis=1), np.delete(qb, timed_cols, axis=1)
    )
    print(
        f"recordings before vs after bit for bit equal (all but the timing columns): {same}; "
        f"rounds {rounds} × {duration / rounds:g} s each, alternating; load average "
        f"now: {load_average()}\n"
    )
    prof, pres = profile_tick(panda, core_seds, duration)
    print(f"## where a tick's time goes (SEDS K=6, core tick, {duration:g} s, medians)\n")
    print("| step | median µs |\n|---|---|")
    for name in sorted(prof):
        print(f"| {name} | {prof[name]:.2f} |")
    t = pres.timing
    print(
        f"| (the run's compute median / p99, the timers included) | "
        f"{t['compute_median_us']:.1f} / {t['compute_p99_us']:.1f} |\n\nload average: "
        f"{load_average()}\n"
    )


def print_realtime(panda, core_seds, duration, args):
    """The real-time run (1 kHz wall clock) and its deadline misses."""
    res = loop_timing(
        panda,
        core_seds,
        duration,
        realtime=True,
        rt_priority=args.rt_priority or None,
        cpu=args.cpu,
    )
    t = res.timing
    sched = [e["detail"] for e in res.events if e["event"] == "scheduler"]
    print(f"## real time, 1 kHz wall clock, SEDS K=6 on the Rust core, {duration:g} s\n")
    print(
        "| ticks | deadline misses | miss fraction | late commands | lateness median | lateness p99 | lateness max | compute median | compute p99 | compute max |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    print(
        f"| {t['n_ticks']} | {t['deadline_misses']} | {100 * t['deadline_miss_fraction']:.3f} % | {t['late_commands']} | "
        f"{t['lateness_median_us']:.1f} | {t['lateness_p99_us']:.1f} | {t['lateness_max_us']:.0f} | "
        f"{t['compute_median_us']:.1f} | {t['compute_p99_us']:.1f} | {t['compute_max_us']:.0f} |"
    )
    print(
        f"\nwall time {res.wall_time:.3f} s for {res.sim_time:.3f} s simulated; stop: {res.stop_reason}; "
        f"scheduler: {'; '.join(sched) or 'default (SCHED_OTHER)'}"
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2 s runs instead of 10 s")
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--no-realtime", action="store_true")
    ap.add_argument(
        "--rt-priority",
        type=int,
        default=0,
        help="SCHED_FIFO priority of the real-time run (0: none, the default)",
    )
    ap.add_argument("--cpu", type=int, default=None, help="pin the real-time run to this CPU")
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds of the before/after")
    args = ap.parse_args(argv)
    duration = args.duration or (2.0 if args.quick else 10.0)

    panda = build_panda()
    kin = PandaKinematics(panda)
    x0 = kin.fk(Q_HOME)[0]
    goal = x0 + np.array([0.12, 0.22, -0.12])
    params = seds_parameters(goal)
    core_seds = dsmotion.SEDSModel(*params)
    ref_seds = ref.SEDSModel(*params)
    core_lin = dsmotion.LinearDS(-2.0 * np.eye(3), goal)
    ref_lin = ref.LinearDS(-2.0 * np.eye(3), goal)
    xq = x0.copy()

    print(
        f"# robot loop benchmark ({platform.processor() or platform.machine()}, Python {sys.version.split()[0]}, "
        f"{duration:g} s simulated runs)\n"
    )
    print(
        "Per-tick times in µs. compute = controller + smoothing; total adds the physics (mj_step).\n"
    )
    print(
        "| model | compute median | compute p99 | compute max | controller median | smoothing median | physics median | total median | DS call |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    load0 = load_average()
    results = {}
    for name, model in (
        ("SEDS K=6, Rust core", core_seds),
        ("SEDS K=6, NumPy reference", ref_seds),
        ("linear, Rust core", core_lin),
        ("linear, NumPy reference", ref_lin),
    ):
        res = loop_timing(panda, model, duration)
        results[name] = res
        print(row(name, res, ds_call_time(model, xq)), flush=True)
    print()
    before, after, med = before_after(panda, core_seds, duration)
    print("## before / after: the whole tick in Python vs the core calls (SEDS K=6)\n")
    print(
        "| path | compute median | compute p99 | controller median |\n|---|---|---|---|\n"
        f"| before: Python/NumPy command + IK (and smoothing) | {med[False][0]:.1f} | {med[False][1]:.1f} | "
        f"{med[False][2]:.1f} |\n"
        f"| after: core calls (ControllerKernel, RobotSideKernel) | {med[True][0]:.1f} | {med[True][1]:.1f} | "
        f"{med[True][2]:.1f} |\n"
        f"| ratio before/after | {med[False][0] / med[True][0]:.2f}× | "
        f"{med[False][1] / med[True][1]:.2f}× | {med[False][2] / med[True][2]:.2f}× |\n"
    )
    qa, qb = before.recording.q, after.recording.q
    n = min(len(qa), len(qb))
    print(
        f"targets: compute median ≤ 15 µs, p99 ≤ 50 µs; max joint-trajectory difference "
        f"before vs after: {np.max(np.abs(qa[:n] - qb[:n])):.2e} rad; load average before: "
        f"{load0}, now: {load_average()}\n"
    )
    print_smoothing_and_profile(panda, core_seds, duration, args.rounds)
    # parity: the two evaluators drive the arm identically
    a = results["SEDS K=6, Rust core"].recording.q
    b = results["SEDS K=6, NumPy reference"].recording.q
    n = min(len(a), len(b))
    print(
        f"Max joint-trajectory difference core vs reference: {np.max(np.abs(a[:n] - b[:n])):.2e} rad\n"
    )

    if not args.no_realtime:
        print_realtime(panda, core_seds, duration, args)


if __name__ == "__main__":
    main()
