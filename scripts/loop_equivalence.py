"""Check that the robot loop behaves bit for bit as an earlier version of it did.

    python scripts/loop_equivalence.py                 # against the loop of REF_COMMIT
    python scripts/loop_equivalence.py --ref <commit>  # against another commit
    python scripts/loop_equivalence.py --keep DIR      # keep the recordings in DIR
    python scripts/loop_equivalence.py --mode kernel   # core tick vs Python path, tolerance
    python scripts/loop_equivalence.py --mode smoothing  # core vs Python robot side, exact

The reference is the single-file ``python/dsmotion/robot/loop.py`` of ``--ref`` (read with
``git show``, written to a temporary module outside the repository and imported under another
name; the work tree is not touched).  Both versions run the same scenarios on the simulated
clock — every stop reason, faults (drops, delays, sensor noise), both limiter sides, soft start
on and off, speed modulation, torque mode, a teacher reference, the start/step/finish API,
failures inside a tick and while braking — each recording to a ``.dsrec`` file.  Compared:

* every recorded row, every column but the three measured compute times (``controller_us``,
  ``smoothing_us``, ``physics_us``: wall-clock measurements), with ``np.array_equal``;
* the file header (JSON: columns, metadata with the flat config) and the events file, byte for
  byte;
* the run results: stop reason, detail, safety flag, distance, ticks, limit statistics and the
  deterministic timing counts (late, dropped, delayed commands).

Exit status 0 when everything is equal, 1 otherwise (the differences are printed).  In this
mode the new loop runs its Python path (``controller.CORE_TICK = False``): the one-call core
tick sums in another order, so it is not bit-identical.

``--mode kernel`` instead runs the current loop twice, the Python path against the one-call core
tick (``dsmotion._core.ControllerKernel`` and ``RobotSideKernel``, the default), and compares
with a tolerance: the same stop reason, safety flag and tick count, the same sequence of event
kinds, and every recorded row (all columns but the measured compute times) within ``--atol``
(1e-10) absolute.  ``--mode smoothing`` runs the controller kernel in both and the robot side
(guard, filter, limiter, reflex) in Python against the core (``core_tick.CORE_SMOOTHING``), with
``--atol 0`` by default: the two do the same float operations in the same order.  Both modes add
scenarios the reference loop cannot run (the FR3's position-dependent velocity law).  A scenario
that differs in a discrete outcome is printed with the first tick where the rows part by more
than the tolerance, the largest row difference before that tick and its column, so that it can
be told apart from a real divergence.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import itertools
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # the faulty models of the tests: tests/robot_faults.py
from tests.robot_faults import (  # noqa: E402
    CoreOverflowAfter,
    FailingIK,
    NaNAfter,
    RaiseAt,
    failing_stepper,
)

#: The last commit with the single-file loop (issue 11's fixes, before the issue-12 split).
REF_COMMIT = "040d150"
TIMED = ("controller_us", "smoothing_us", "physics_us")
TIMING_COUNTS = ("n_ticks", "late_commands", "dropped_commands", "delayed_ticks")


def load_reference(commit: str, where: Path):
    """The loop module of ``commit`` imported as ``_dsmotion_loop_ref``."""
    src = subprocess.run(
        ["git", "show", f"{commit}:python/dsmotion/robot/loop.py"],
        cwd=REPO,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    path = where / "_dsmotion_loop_ref.py"
    path.write_text(src, encoding="utf-8")
    spec = importlib.util.spec_from_file_location("_dsmotion_loop_ref", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["_dsmotion_loop_ref"] = mod
    spec.loader.exec_module(mod)
    return mod


def _seds(goal, offset):
    import dsmotion

    a1 = np.array([[-2.0, 1.0, 0.0], [-1.0, -2.0, 0.0], [0.0, 0.0, -2.0]])
    a2 = np.array([[-1.5, 0.0, 0.5], [0.0, -1.5, 0.0], [-0.5, 0.0, -1.5]])
    return dsmotion.SEDSModel(
        np.array([0.5, 0.5]),
        np.vstack([goal + offset, goal + 0.5 * offset]),
        np.stack([0.01 * np.eye(3), 0.01 * np.eye(3)]),
        np.stack([a1, a2]),
        goal,
    )


def scenarios(env):
    """(name, kwargs) of each run; kwargs: model, cfg, faults, duration, q0, panda, hook,
    reference, mode ("run" or "steps")."""
    import dsmotion
    from dsmotion.robot.limits import PANDA_LIMITS, PandaLimits
    from dsmotion.robot.panda import Q_HOME, build_panda

    x0 = env["x0"]
    lin = lambda g, gain=2.0: dsmotion.LinearDS(-gain * np.eye(3), g)
    d1 = x0 + np.array([0.1, 0.3, -0.1])
    fast = x0 + np.array([0.1, 0.25, -0.15])
    opened = {
        "soft_start": False,
        "workspace_lo": (-2.0, -2.0, -2.0),
        "workspace_hi": (2.0, 2.0, 2.0),
        "reach": 3.0,
    }
    q_max = PANDA_LIMITS.q_max.copy()
    q_max[0] = Q_HOME[0] + 0.15
    narrow = build_panda(limits=PandaLimits(q_max=q_max))
    v = np.array([0.06, 0.05, -0.04])

    def ref(t, x, out):
        out[:] = v * min(1.0, t)

    seds = _seds(x0 + np.array([0.1, 0.25, -0.1]), np.array([0.0, -0.1, 0.05]))
    F = dict
    yield "goal_soft_start", {"model": lin(x0 + np.array([0.12, 0.2, -0.12])), "duration": 4.0}
    yield (
        "torque_mode",
        {"model": lin(x0 + np.array([0.12, 0.2, -0.12])), "duration": 3.0, "panda": env["torque"]},
    )
    yield (
        "torque_no_ff",
        {
            "model": lin(d1),
            "cfg": {"inertia_feedforward": False, "soft_start": False},
            "duration": 1.5,
            "panda": env["torque"],
        },
    )
    yield "seds_soft_start", {"model": seds, "duration": 2.0}
    yield (
        "speed_modulation",
        {"model": seds, "cfg": {"speed": 0.08, "soft_start": False}, "duration": 2.0},
    )
    yield (
        "drops_robot_side",
        {
            "model": lin(fast, 6.0),
            "cfg": {"soft_start": False},
            "faults": F(drop_rate=0.1, seed=4),
            "duration": 3.0,
        },
    )
    yield (
        "drops_pc_side",
        {
            "model": lin(fast, 6.0),
            "cfg": {"soft_start": False, "limiter_side": "pc"},
            "faults": F(drop_rate=0.1, seed=4),
            "duration": 3.0,
        },
    )
    yield (
        "pc_side_no_losses",
        {
            "model": lin(fast, 6.0),
            "cfg": {"limiter_side": "pc", "lowpass_cutoff": None},
            "duration": 1.5,
        },
    )
    yield (
        "no_rate_limit",
        {"model": lin(d1), "cfg": {"rate_limit": False, "soft_start": False}, "duration": 1.0},
    )
    yield (
        "pc_no_rate_limit",
        {"model": lin(d1), "cfg": {"rate_limit": False, "limiter_side": "pc"}, "duration": 1.0},
    )
    yield (
        "reflex_robot_side",
        {
            "model": lin(d1),
            "cfg": {"reflex_check": True, "lowpass_cutoff": None},
            "faults": F(drop_rate=0.2, seed=1),
            "duration": 1.5,
        },
    )
    yield (
        "delays_ccv",
        {
            "model": lin(x0 + np.array([0.1, 0.1, 0.0])),
            "faults": F(delay_rate=0.9, delay=0.002, seed=0),
            "duration": 2.0,
        },
    )
    yield (
        "short_delays_noise",
        {
            "model": lin(x0 + np.array([0.05, 0.1, -0.05])),
            "cfg": {"stop_at_goal": False, "flush_every": 100},
            "faults": F(
                delay_rate=0.3,
                delay=0.0005,
                sensor_noise_q=1e-3,
                sensor_noise_qd=1e-2,
                drop_rate=0.05,
                seed=5,
            ),
            "duration": 4.5,
        },
    )
    yield "nan_python", {"model": NaNAfter(d1, 600), "cfg": {"soft_start": False}}
    yield "model_error", {"model": RaiseAt(d1, 800)}
    yield "core_overflow", {"model": CoreOverflowAfter(d1, 700)}
    yield (
        "command_too_large",
        {"model": dsmotion.LinearDS(np.diag([-1e308] * 3), [0.45, 0.15, 0.35]), "duration": 1.0},
    )
    yield (
        "max_model_speed",
        {
            "model": lin(x0 + np.array([0.0, 0.1, 0.0]), 50.0),
            "cfg": {"soft_start": False, "max_model_speed": 2.0},
            "duration": 1.0,
        },
    )
    yield "workspace_floor", {"model": lin([0.45, 0.15, -0.5])}
    yield (
        "workspace_side",
        {
            "model": lin([0.3, 2.0, 0.45], 4.0),
            "cfg": {"soft_start": False, "workspace_hi": (0.95, 0.3, 1.2)},
        },
    )
    yield (
        "reach_sphere",
        {"model": lin([2.0, 0.0, 0.45], 4.0), "cfg": {"soft_start": False, "reach": 0.7}},
    )
    yield (
        "joint_limit",
        {
            "model": lin(x0 + np.array([0.0, 0.35, 0.0]), 3.0),
            "panda": narrow,
            "cfg": {"soft_start": False, "limit_gain": 0.0},
        },
    )
    yield "collision_floor", {"model": lin([x0[0], x0[1], -0.2]), "cfg": opened, "duration": 4.0}
    yield (
        "collision_during_ramp",
        {"model": lin([x0[0], x0[1], -0.5], 4.0), "cfg": opened, "duration": 0.823},
    )  # the contact comes at tick 863
    yield (
        "self_contact",
        {
            "model": lin([0.4, 0.0, 0.4], 1.0),
            "cfg": {"soft_start": False},
            "q0": np.array([-0.283, 1.015, -1.534, -2.871, -0.544, 0.761, -2.33]),
            "duration": 1.0,
        },
    )
    yield (
        "duration_no_keep",
        {
            "model": lin(d1),
            "cfg": {"stop_at_goal": False, "keep_in_memory": False},
            "duration": 1.2,
        },
    )
    yield "ik_failure", {"model": lin(d1), "hook": "ik:900"}
    for at, keep in ((20, True), (250, True), (250, False)):
        yield (
            f"physics_failure_{at}_{keep}",
            {
                "model": lin(d1),
                "cfg": {"soft_start": False, "keep_in_memory": keep},
                "hook": f"physics:{at}",
            },
        )
    yield "abort_in_ramp", {"model": lin(d1), "hook": "limiter:500", "duration": 2.0}
    yield "step_api_model_error", {"model": RaiseAt(d1, 300), "mode": "steps", "duration": 2.0}
    yield "step_api_finish_early", {"model": lin(x0 + 0.05), "mode": "steps:120", "duration": 1.0}
    yield (
        "teacher_reference",
        {
            "reference": ref,
            "goal": x0 + v,
            "duration": 1.0,
            "cfg": {"soft_start": False, "stop_at_goal": False, "max_cartesian_speed": 1.5},
        },
    )


def current_only_scenarios(env):
    """Scenarios for ``--mode kernel``/``smoothing`` only (the reference loop has no FR3): the
    FR3's velocity law on the robot-side limiter with the reflex, without a limiter, PC side."""
    import dsmotion
    from dsmotion.robot.kinematics import PandaKinematics
    from dsmotion.robot.panda import Q_HOME

    fr3 = env["fr3"]
    q0 = Q_HOME.copy()
    q0[0] = 2.70  # joint 1 near its upper limit, the DS turns it towards the limit
    kin = PandaKinematics(fr3)
    kin.update(q0)
    p = np.array(kin.position)
    ds = dsmotion.LinearDS(
        -6.0 * np.eye(3), p + 0.3 * np.array([-p[1], p[0], 0.0]) / np.hypot(*p[:2])
    )
    wide = {"workspace_lo": (-1.0, -1.0, 0.05), "workspace_hi": (1.0, 1.0, 1.2), "reach": 1.5}
    base = {"model": ds, "panda": fr3, "q0": q0, "duration": 2.0}
    opts = {**wide, "limit_gain": 0.0, "posture_gain": 0.0}
    yield "fr3_robot_side_reflex", {**base, "cfg": {**opts, "reflex_check": True}}
    yield (
        "fr3_no_rate_limit",
        {
            **base,
            "cfg": {**opts, "rate_limit": False, "reflex_check": True, "lowpass_cutoff": 20.0},
        },
    )
    yield "fr3_pc_side", {**base, "cfg": {**opts, "limiter_side": "pc"}}
    yield (
        "fr3_pc_side_drops",
        {**base, "cfg": {**opts, "limiter_side": "pc"}, "faults": {"drop_rate": 0.1, "seed": 2}},
    )


def run_one(mod, env, name, spec, out: Path):
    """Run one scenario with the loop module ``mod``; returns (result summary, record path)."""
    import mujoco

    path = out / f"{name}.dsrec"
    cfg = mod.LoopConfig(record=path, **spec.get("cfg", {}))
    panda = spec.get("panda", env["panda"])
    faults = None
    if "faults" in spec:
        faults = mod.FaultConfig(**spec["faults"])
    if "reference" in spec:
        loop = mod.ControlLoop(
            panda, config=cfg, faults=faults, reference=spec["reference"], goal=spec["goal"]
        )
    else:
        loop = mod.ControlLoop(panda, spec["model"], cfg, faults)
    hook = spec.get("hook", "")
    real_step = mujoco.mj_step
    if hook.startswith("ik:"):
        loop.ik = FailingIK(loop.ik, int(hook[3:]))
    elif hook.startswith("limiter:"):
        loop.limiter.stepper = failing_stepper(loop.limiter, int(hook[8:]))
    elif hook.startswith("physics:"):
        at, calls = int(hook[8:]), [0]

        def mj_step(m, d):
            calls[0] += 1
            if calls[0] == at + 1:
                raise RuntimeError("physics failed")
            real_step(m, d)

        mujoco.mj_step = mj_step
    try:
        mode = spec.get("mode", "run")
        if mode.startswith("steps"):
            loop.start(spec.get("duration", 3.0), spec.get("q0"))
            n_max = int(mode[6:]) if ":" in mode else None
            n = 0
            while (n_max is None or n < n_max) and loop.step():
                n += 1
            res = loop.finish()
        else:
            res = loop.run(spec.get("duration", 3.0), q0=spec.get("q0"))
    except Exception as e:
        res = getattr(e, "result", None)
        if res is None:
            raise
    finally:
        mujoco.mj_step = real_step
    s = res.summary()
    s["timing"] = {k: v for k, v in s["timing"].items() if k in TIMING_COUNTS}
    s.pop("wall_time")
    s["record_path"] = Path(s["record_path"]).name
    s["in_memory"] = None if res.recording is None else res.recording.data
    return s, path


def _header(path: Path) -> bytes:
    """The magic and the JSON header of a recording, its own path replaced by a placeholder."""
    raw = path.read_bytes()
    hl = int.from_bytes(raw[8:12], "little")
    return raw[:8] + raw[12 : 12 + hl].replace(str(path).encode(), b"<record>")


def compare(name, a, b) -> list[str]:
    """Differences between two runs' (summary, path) pairs."""
    from dsmotion.robot.loop import COLUMNS, load_recording

    (sa, pa), (sb, pb) = a, b
    diffs = []
    ma, mb = sa.pop("in_memory"), sb.pop("in_memory")
    if json.dumps(sa, sort_keys=True, default=str) != json.dumps(sb, sort_keys=True, default=str):
        for k in sa:
            if json.dumps(sa[k], default=str) != json.dumps(sb.get(k), default=str):
                diffs.append(f"{name}: result field {k!r}: {sa[k]!r} != {sb.get(k)!r}")
    keep = np.array([c not in TIMED for c in COLUMNS])
    if (ma is None) != (mb is None) or (
        ma is not None and not np.array_equal(ma[:, keep], mb[:, keep])
    ):
        diffs.append(f"{name}: the in-memory recordings differ")
    ra, rb = load_recording(pa), load_recording(pb)
    if ra.data.shape != rb.data.shape or not np.array_equal(ra.data[:, keep], rb.data[:, keep]):
        diffs.append(f"{name}: recorded rows differ ({ra.data.shape} vs {rb.data.shape})")
    if _header(pa) != _header(pb):
        diffs.append(f"{name}: file headers differ")
    ea = (pa.parent / (pa.name + ".events.jsonl")).read_bytes()
    eb = (pb.parent / (pb.name + ".events.jsonl")).read_bytes()
    if ea != eb:
        diffs.append(f"{name}: events files differ:\n{ea.decode()}\n---\n{eb.decode()}")
    return diffs


@contextlib.contextmanager
def core_tick(flag: bool, smoothing: bool = True):
    """The loops built inside take the core tick (True) or the Python path (False); with
    ``smoothing=False`` the robot side stays in Python (``core_tick.CORE_SMOOTHING``)."""
    from dsmotion.robot.loop import controller
    from dsmotion.robot.loop import core_tick as ct

    saved = controller.CORE_TICK, ct.CORE_SMOOTHING
    env = {k: os.environ.pop(k, None) for k in ("DSMOTION_CORE_TICK", "DSMOTION_CORE_SMOOTHING")}
    controller.CORE_TICK, ct.CORE_SMOOTHING = flag, smoothing
    try:
        yield
    finally:
        controller.CORE_TICK, ct.CORE_SMOOTHING = saved
        for k, v in env.items():
            if v is not None:
                os.environ[k] = v


def _event_kinds(path: Path) -> list[str]:
    lines = (path.parent / (path.name + ".events.jsonl")).read_text(encoding="utf-8").splitlines()
    return [json.loads(line)["event"] for line in lines if line.strip()]


def _parting(a: np.ndarray, b: np.ndarray, cols: list[str], atol: float) -> str:
    """Where two recordings of different length part: the first tick whose rows differ by more
    than ``atol``, and the largest difference before it."""
    n = min(len(a), len(b))
    diff = np.abs(a[:n] - b[:n])
    big = np.flatnonzero(np.max(diff, axis=1, initial=0.0) > atol)
    upto = int(big[0]) if big.size else n
    worst = float(np.max(diff[:upto], initial=0.0))
    col = cols[int(np.argmax(np.max(diff[:upto], axis=0)))] if upto else "-"
    where = f"row {upto}" if big.size else "no row"
    return (
        f"{len(a)} vs {len(b)} rows; {where} of the common {n} differs by more than {atol:g}; "
        f"before that the largest difference is {worst:.2e} (column {col!r})"
    )


def compare_tolerant(name, a, b, atol: float) -> tuple[list[str], list[str]]:
    """(discrete differences, numerical differences) between the Python-path run ``a`` and the
    core-tick run ``b``: stop reason, safety flag, ticks and event kinds must be equal, rows
    within ``atol``."""
    from dsmotion.robot.loop import COLUMNS, load_recording

    (sa, pa), (sb, pb) = a, b
    discrete, numeric = [], []
    for key in ("stop_reason", "safety_stop", "n_ticks"):
        if key in sa and sa.get(key) != sb.get(key):
            discrete.append(f"{name}: {key} {sa.get(key)!r} (Python) != {sb.get(key)!r} (kernel)")
    ka, kb = _event_kinds(pa), _event_kinds(pb)
    if ka != kb:
        discrete.append(f"{name}: event kinds {ka} (Python) != {kb} (kernel)")
    keep = np.array([c not in TIMED for c in COLUMNS])
    cols = [c for c in COLUMNS if c not in TIMED]
    ra, rb = load_recording(pa).data[:, keep], load_recording(pb).data[:, keep]
    if ra.shape != rb.shape:
        discrete.append(f"{name}: {_parting(ra, rb, cols, atol)}")
    else:
        same_nan = np.isnan(ra) == np.isnan(rb)
        err = np.where(np.isnan(ra) & np.isnan(rb), 0.0, np.abs(ra - rb))
        if not same_nan.all() or not np.all(err <= atol):
            worst = float(np.nanmax(err, initial=0.0))
            numeric.append(f"{name}: rows differ by up to {worst:.2e} (> {atol:g})")
    return discrete, numeric


def _max_row_difference(a, b) -> float:
    from dsmotion.robot.loop import COLUMNS, load_recording

    keep = np.array([c not in TIMED for c in COLUMNS])
    ra, rb = load_recording(a[1]).data[:, keep], load_recording(b[1]).data[:, keep]
    if ra.shape != rb.shape:
        return float("nan")
    return float(np.max(np.abs(ra - rb), initial=0.0))


def _environment():
    from dsmotion.robot.kinematics import PandaKinematics
    from dsmotion.robot.panda import Q_HOME, build_panda

    panda = build_panda()
    kin = PandaKinematics(panda)
    return {
        "panda": panda,
        "torque": build_panda(actuation="torque"),
        "fr3": build_panda(robot_model="fr3"),
        "kin": kin,
        "x0": kin.fk(Q_HOME)[0],
    }


def _run_pair(pair, env, name, spec, root: Path):
    """Run one scenario with each (tag, module, core_tick flag) of ``pair``."""
    outs = []
    for tag, mod, flag, smoothing in pair:
        d = root / tag
        d.mkdir(parents=True, exist_ok=True)
        if hasattr(spec.get("model"), "calls"):
            spec["model"].calls = 0
        with core_tick(flag, smoothing):
            outs.append(run_one(mod, env, name, spec, d))
    return outs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ref", default=REF_COMMIT, help="commit of the reference loop.py")
    ap.add_argument("--keep", default=None, help="keep the recordings in this folder")
    ap.add_argument("--only", default=None, help="run the scenarios whose name contains this")
    ap.add_argument(
        "--mode",
        choices=("reference", "kernel", "smoothing"),
        default="reference",
        help="reference: the Python path bit for bit against --ref; kernel: the core tick "
        "against the Python path, with a tolerance; smoothing: the core robot side against "
        "the Python one (controller kernel in both)",
    )
    ap.add_argument(
        "--atol", type=float, default=None, help="row tolerance (kernel: 1e-10, smoothing: 0)"
    )
    args = ap.parse_args(argv)
    import dsmotion.robot.loop as new

    kernel = args.mode != "reference"
    atol = args.atol if args.atol is not None else (1e-10 if args.mode == "kernel" else 0.0)
    with tempfile.TemporaryDirectory(prefix="loop_equivalence_") as tmp:
        root = Path(args.keep) if args.keep else Path(tmp)
        if args.mode == "kernel":
            pair = (("python", new, False, False), ("kernel", new, True, True))
        elif args.mode == "smoothing":
            pair = (("python", new, True, False), ("kernel", new, True, True))
        else:
            ref = load_reference(args.ref, Path(tmp))
            pair = (("ref", ref, False, False), ("new", new, False, False))
        env = _environment()
        failures, discrete, n = [], [], 0
        extra_scenarios = current_only_scenarios(env) if kernel else ()
        for name, spec in itertools.chain(scenarios(env), extra_scenarios):
            if args.only and args.only not in name:
                continue
            outs = _run_pair(pair, env, name, spec, root)
            if kernel:
                disc, diffs = compare_tolerant(name, *outs, atol)
                discrete += disc
                diffs = disc + diffs
                extra = f"  max |Δrow| {_max_row_difference(*outs):.1e}"
            else:
                diffs, extra = compare(name, *outs), ""
            n += 1
            status = "ok" if not diffs else "DIFFERENT"
            print(
                f"{name:28s} {outs[1][0]['stop_reason']:36s} {outs[1][0]['n_ticks']:6d} ticks  "
                f"{status}{extra}",
                flush=True,
            )
            failures += diffs
    for d in failures:
        print(d)
    what = {
        "kernel": f"Python path vs core tick, atol {atol:g}",
        "smoothing": f"Python vs core robot side, atol {atol:g}",
    }.get(args.mode, f"reference: {args.ref}")
    print(f"{n} scenarios, {len(failures)} differences ({what})")
    if discrete:
        print(f"{len(discrete)} of them in a discrete outcome (stop reason, ticks or events)")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
