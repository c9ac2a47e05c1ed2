r"""The thesis's robot experiment (Ahonen 2018, Ch. 5), reproduced on the simulated Panda.

For a method (``seds``, ``diffeo``, ``lmds``, or any registered name) and a pattern (1, 2, 3):

1. record ``n_demos`` joint-space demonstrations at 1 kHz by driving the arm along the pattern's
   teacher paths (:mod:`dsmotion.robot.demos`), and convert them to Cartesian positions by forward
   kinematics (metres; down-sampled to 100 Hz for training);
2. train the method on them (``dsmotion.learners.make_learner(method).fit(demos)``);
3. compute the thesis's similarity measures of the model against the demonstrations:
   the cumulative error (Algorithm 1, summed over the demonstrations, Table 5.1), its
   transform 100/(1 + E) (Eq. 5.1, Table 5.2) and the normalised cosine similarity
   (Algorithm 2, Table 5.3);
4. reproduce the motion ``n_reproductions`` times on the simulated arm with the 1 kHz loop
   (:class:`~dsmotion.robot.loop.ControlLoop`, logistic soft start as in the thesis), from the
   demonstrations' starts moved by a random offset, each run up to ``duration`` seconds;
5. write ``summary.json`` (training, measures, per-run outcomes, per-tick timing and limit
   statistics), the model file, the recordings and a 3-D figure like Figs. 5.4–5.12 (demonstrations
   red, reproductions black dashed).

:func:`run_all` does every method × pattern and :func:`experiment_tables` turns the summaries into
the Markdown Tables 5.1–5.3 plus timing and limit tables.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dsmotion import metrics
from dsmotion.errors import ConvergenceError, DsmotionError, InvalidParameterError
from dsmotion.robot.demos import (
    HAND_DOWN,
    PATTERNS,
    JointRecording,
    joint_recordings_to_demonstrations,
    load_joint_recordings,
    record_demonstrations,
    save_joint_recordings,
    start_configuration,
)
from dsmotion.robot.loop import ControlLoop, FaultConfig, LoopConfig, Recording, timing_summary
from dsmotion.robot.panda import build_panda

__all__ = [
    "THESIS_TABLES",
    "experiment_tables",
    "plot_demonstrations",
    "plot_reproductions",
    "render_run",
    "run_all",
    "run_experiment",
]

#: The thesis's Tables 5.1 and 5.3 (real Panda, its own demonstrations), for reference.
THESIS_TABLES = {
    "cumulative_error": {
        "seds": [74.59, 94.76, 207.0],
        "lmds": [35.11, 63.49, 40.63],
        "diffeo": [78.61, 37.26, 46.25],
    },
    "cosine_similarity": {
        "seds": [0.9124, 0.8636, 0.8833],
        "lmds": [0.9655, 0.9588, 0.9715],
        "diffeo": [0.9612, 0.9855, 0.9753],
    },
}
_METHOD_TITLES = {"seds": "SEDS", "lmds": "LMDS", "diffeo": "Diffeomorphic DS", "linear": "linear"}


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o).__name__)


def _write_json(path: Path, obj: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, default=_json_default))
    tmp.replace(path)


def _pattern_number(pattern: Any) -> int:
    try:
        p = int(pattern)
    except (TypeError, ValueError):
        raise InvalidParameterError(
            f"invalid parameter `pattern`: {pattern!r} (expected 1, 2 or 3)"
        ) from None
    if p not in PATTERNS:
        raise InvalidParameterError(
            f"invalid parameter `pattern`: {pattern!r} (expected 1, 2 or 3)"
        )
    return p


def run_experiment(
    method: str,
    pattern: Any,
    duration: float = 10.0,
    realtime: bool = False,
    out_dir: Any = "robot_experiment",
    *,
    n_reproductions: int = 5,
    n_demos: int = 5,
    seed: int = 0,
    start_spread: float = 0.03,
    downsample: int = 10,
    trim_rest: bool = True,
    trim_start: float | None = 0.2,
    learner_options: dict[str, Any] | None = None,
    demos: Any = None,
    model: Any = None,
    panda: Any = None,
    config: LoopConfig | None = None,
    faults: FaultConfig | None = None,
    record: bool = True,
    figure: bool = True,
    render: bool = False,
) -> dict[str, Any]:
    """Train ``method`` on pattern ``pattern`` and reproduce it on the simulated Panda.

    Parameters
    ----------
    method : str
        A registered learner (``seds``, ``diffeo``, ``lmds``, ``linear``, …).
    pattern : int
        1, 2 or 3 (:data:`dsmotion.robot.demos.PATTERNS`).
    duration : float
        Longest reproduction [s] (a run ends earlier at the goal or on a safety stop).
    realtime : bool
        Run the reproductions on the 1 kHz wall clock (else as fast as possible).
    out_dir : path
        Output folder (created).
    n_reproductions : int
        Runs on the arm (the thesis: 5).
    n_demos : int
        Demonstrations recorded (ignored when ``demos`` is given).
    seed : int
        Seed of the demonstrations and of the reproductions' start offsets.
    start_spread : float
        Reproduction starts: demonstration starts + a uniform offset in ±``start_spread`` [m] per axis.
    downsample : int
        1 kHz → 1000/``downsample`` Hz for training and the similarity measures.
    trim_rest : bool
        Train on the demonstrations with their resting segments at start and end removed
        (``dsmotion.data.preprocess.trim_rest``). The teacher paths start and stop at rest, and a
        model fitted to those near-zero velocities creeps from starts near the demonstrations' starts
        (measured: one SEDS reproduction of pattern 1 moved 29 mm in 5 s untrimmed; with trimming all 5
        arrive within 3 mm). Reproduction starts and the similarity measures still use the full
        demonstrations.
    trim_start : float or None
        With ``trim_rest``: also drop each demonstration's acceleration phase, the samples before
        its speed first reaches this fraction of its peak (``start_relative_threshold`` of
        ``trim_rest``; 0.2 drops the first 1.7 % of a minimum-jerk path).  Fitted to those slow
        samples, SEDS was at 7 mm/s at the nominal start of pattern 2 (demonstrations at up to
        0.2 m/s), and one LMDS reproduction from there was still 0.58 m from the goal after 10 s;
        the soft start of the loop does the accelerating instead.  None keeps them.
    learner_options : dict, optional
        Options of ``make_learner(method, **options)``.
    demos : list of JointRecording or path, optional
        Joint recordings to use instead of recording new ones (a ``.npz``/``.csv`` file is loaded
        with :func:`~dsmotion.robot.demos.load_joint_recordings`).
    model : DynamicalSystem, optional
        A trained model to use instead of training (``method`` is then only a label).
    panda : PandaModel, optional
    config : LoopConfig, optional
        Loop options of the reproductions (default: thesis-like, soft start on; with ``realtime``
        the loop busy-waits each period, ``LoopConfig(rt_priority=50)`` asks for SCHED_FIFO).
    faults : FaultConfig, optional
    record : bool
        Write ``run_<i>.dsrec`` for each reproduction.
    figure : bool
        Write ``reproductions.png`` (and ``demonstrations.png``).
    render : bool
        Render the first reproduction offscreen to ``frames/`` (skipped with a message where
        MuJoCo cannot render).

    Returns
    -------
    dict
        The summary (also written to ``out_dir/summary.json``).
    """
    from dsmotion.data.preprocess import trim_rest as _trim_rest
    from dsmotion.learners import make_learner

    p = _pattern_number(pattern)
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
        raise InvalidParameterError(
            f"invalid parameter `duration`: {duration!r} (need a positive number of seconds)"
        )
    if not (isinstance(n_reproductions, int) and n_reproductions >= 1):
        raise InvalidParameterError(f"invalid parameter `n_reproductions`: {n_reproductions!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    panda = panda if panda is not None else build_panda()
    t_all = time.perf_counter()

    # 1. demonstrations
    if demos is None:
        t0 = time.perf_counter()
        recs = record_demonstrations(panda, p, n_demos, seed)
        t_record = time.perf_counter() - t0
    elif isinstance(demos, (str, Path)):
        recs, t_record = load_joint_recordings(demos), 0.0
    else:
        recs, t_record = list(demos), 0.0
    if not all(isinstance(r, JointRecording) for r in recs):
        raise InvalidParameterError(
            "invalid parameter `demos`: expected JointRecording objects or a recording file"
        )
    save_joint_recordings(recs, out / "demonstrations_joint.npz")
    cart = joint_recordings_to_demonstrations(recs, panda, downsample=downsample)

    # 2. training
    t0 = time.perf_counter()
    learner = None
    if model is None:
        learner = make_learner(method, **(learner_options or {}))
        model = learner.fit(
            _trim_rest(cart, start_relative_threshold=trim_start) if trim_rest else cart
        )
    t_train = time.perf_counter() - t0
    learner_info = getattr(learner, "metadata_", None) if learner is not None else None
    try:
        model.save(
            out / "model.json", metadata={"method": method, "pattern": p, "learner": learner_info}
        )
    except (AttributeError, TypeError, DsmotionError):
        pass

    # 3. similarity measures against the demonstrations (the thesis's ODE-based evaluation)
    ce = metrics.cumulative_error(model, cart)
    measures = {
        "cumulative_error": ce,
        "cumulative_similarity": metrics.similarity_from_error(ce),
        "cosine_similarity": metrics.cosine_similarity(model, cart),
        "cumulative_error_per_demo": metrics.cumulative_error_per_demo(model, cart).tolist(),
    }

    # 4. reproductions on the arm
    rng = np.random.default_rng(10_000 + 100 * p + seed)
    starts = cart.starts()
    # real time: the default loop busy-waits each period (SCHED_FIFO is opt-in through `config`, see loop.py)
    cfg_base = config if config is not None else LoopConfig()
    runs, tcp_paths, recordings = [], [], []
    for i in range(n_reproductions):
        x0 = starts[i % len(starts)] + rng.uniform(-start_spread, start_spread, 3)
        entry: dict[str, Any] = {"index": i, "start": x0.tolist()}
        try:
            q0 = start_configuration(panda, x0, HAND_DOWN)
        except ConvergenceError as e:
            entry.update(stop_reason="unreachable_start", safety_stop=False, error=str(e))
            runs.append(entry)
            continue
        cfg = LoopConfig(
            **{
                **cfg_base.__dict__,
                "record": (out / f"run_{i}.dsrec") if record else None,
                "keep_in_memory": True,
            }
        )
        res = ControlLoop(panda, model, cfg, faults).run(duration, realtime=realtime, q0=q0)
        rec = res.recording
        recordings.append(rec)
        P = rec.tcp
        tcp_paths.append(P)
        entry.update(
            stop_reason=res.stop_reason,
            safety_stop=res.safety_stop,
            stop_detail=res.stop_detail,
            reached_goal=res.reached_goal,
            final_distance=res.final_distance,
            sim_time=res.sim_time,
            wall_time=res.wall_time,
            path_length=float(np.linalg.norm(np.diff(P, axis=0), axis=1).sum())
            if len(P) > 1
            else 0.0,
            max_tcp_speed=float(np.linalg.norm(np.diff(P, axis=0), axis=1).max() / panda.dt)
            if len(P) > 1
            else 0.0,
            timing=res.timing,
            limits=res.limits,
            record=res.record_path,
        )
        runs.append(entry)

    # aggregate timing and limits over the runs
    if recordings:
        D = np.concatenate([r.data for r in recordings], axis=0)
        cols = recordings[0].columns
        ix = {
            c: cols.index(c)
            for c in ("lateness_us", "controller_us", "smoothing_us", "physics_us", "flags")
        }
        timing = timing_summary(
            D[:, ix["lateness_us"]],
            D[:, ix["controller_us"]],
            D[:, ix["smoothing_us"]],
            D[:, ix["physics_us"]],
            D[:, ix["flags"]],
            budget_us=cfg_base.budget * 1e6,
        )
        lims = _merge_limits([r["limits"] for r in runs if "limits" in r])
    else:
        timing, lims = {"n_ticks": 0}, {}
    done = [r for r in runs if "final_distance" in r]
    summary = {
        "method": method,
        "pattern": p,
        "pattern_description": PATTERNS[p].description,
        "goal": cart.goal.tolist(),
        "n_demos": cart.n_demos,
        "n_points": int(sum(tr.n_points for tr in cart)),
        "sample_rate_hz": 1000.0 / downsample,
        "model_kind": getattr(model, "kind", type(model).__name__),
        "record_time_s": t_record,
        "training_time_s": t_train,
        "trim": {"rest": bool(trim_rest), "start_fraction": trim_start if trim_rest else None},
        "learner": learner_info,
        "measures": measures,
        "runs": runs,
        "reached_goal": int(sum(bool(r.get("reached_goal")) for r in runs)),
        "safety_stops": int(sum(bool(r.get("safety_stop")) for r in runs)),
        "final_distance_mean": float(np.mean([r["final_distance"] for r in done]))
        if done
        else float("nan"),
        "final_distance_max": float(np.max([r["final_distance"] for r in done]))
        if done
        else float("nan"),
        "timing": timing,
        "limits": lims,
        "realtime": bool(realtime),
        "duration": float(duration),
        "config": cfg_base.to_dict(),
        "faults": faults.__dict__ if faults is not None else None,
    }

    # 5. figures and rendering
    if figure:
        summary["figure"] = str(
            plot_reproductions(
                cart,
                tcp_paths,
                out / "reproductions.png",
                title=f"{_METHOD_TITLES.get(method, method)}, pattern {p}",
            )
        )
        summary["demo_figure"] = str(
            plot_demonstrations(
                cart, out / "demonstrations.png", title=f"Demonstration pattern {p}"
            )
        )
    if render:
        if recordings:
            frames, msg = render_run(panda, recordings[0], out / "frames")
            summary["render"] = {
                "frames": len(frames),
                "message": msg,
                "folder": str(out / "frames"),
            }
        else:
            summary["render"] = {"frames": 0, "message": "no reproduction to render"}
    summary["wall_time_s"] = time.perf_counter() - t_all
    _write_json(out / "summary.json", summary)
    return summary


def _merge_limits(items: Sequence[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if not items:
        return out
    for key in ("velocity", "acceleration", "jerk"):
        per = [it[f"max_{key}_ratio"] for it in items if f"max_{key}_ratio" in it]
        if per:
            out[f"max_{key}_ratio"] = np.max(np.array(per), axis=0).tolist()
            out[f"{key}_ratio_max"] = float(np.max(per))
            out[f"{key}_violations"] = int(sum(it.get(f"{key}_violations", 0) for it in items))
    tr = [it["torque_ratio_max"] for it in items if "torque_ratio_max" in it]
    if tr:
        out["torque_ratio_max"] = float(max(tr))
    mm = [it["min_joint_margin"] for it in items if "min_joint_margin" in it]
    if mm:
        out["min_joint_margin"] = float(min(mm))
    out["n_ticks"] = int(sum(it.get("n_ticks", 0) for it in items))
    return out


def run_all(
    methods: Sequence[str] = ("seds", "lmds", "diffeo"),
    patterns: Sequence[int] = (1, 2, 3),
    out_dir: Any = "robot_experiment",
    duration: float = 10.0,
    realtime: bool = False,
    figures_dir: Any = None,
    seed: int = 0,
    **options: Any,
) -> dict[str, Any]:
    """Every method × pattern (demonstrations recorded once per pattern and shared).

    Methods that fail to import or to train are reported under ``"failed"`` with the error, and the
    others go on.  Writes ``out_dir/<method>_pattern<p>/...``, ``out_dir/all_summaries.json`` and
    ``out_dir/tables.md``; with ``figures_dir`` also copies the figures there as
    ``<method>_pattern<p>.png`` and ``demos_pattern<p>.png``.

    Returns
    -------
    dict
        ``{"summaries": [...], "failed": {...}, "tables": markdown}``.
    """
    import shutil

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    panda = build_panda()
    summaries, failed = [], {}
    figs = Path(figures_dir) if figures_dir is not None else None
    if figs is not None:
        figs.mkdir(parents=True, exist_ok=True)
    for p in patterns:
        recs = record_demonstrations(panda, p, options.get("n_demos", 5), seed)
        for m in methods:
            d = out / f"{m}_pattern{p}"
            try:
                s = run_experiment(
                    m, p, duration, realtime, d, demos=recs, panda=panda, seed=seed, **options
                )
            except (
                DsmotionError,
                ImportError,
                ValueError,
                RuntimeError,
                np.linalg.LinAlgError,
            ) as e:
                failed[f"{m}/pattern{p}"] = f"{type(e).__name__}: {e}"
                continue
            summaries.append(s)
            if figs is not None and "figure" in s:
                shutil.copyfile(s["figure"], figs / f"{m}_pattern{p}.png")
                shutil.copyfile(s["demo_figure"], figs / f"demos_pattern{p}.png")
    tables = experiment_tables(summaries)
    (out / "tables.md").write_text(tables)
    _write_json(out / "all_summaries.json", {"summaries": summaries, "failed": failed})
    return {"summaries": summaries, "failed": failed, "tables": tables}


def _fmt(v: Any, nd: int = 4) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{v:.{nd}g}"


def experiment_tables(summaries: Sequence[dict[str, Any]]) -> str:
    """Markdown tables from :func:`run_experiment` summaries: Tables 5.1 (cumulative error), 5.2
    (Eq. 5.1 transform) and 5.3 (cosine similarity) — patterns × methods with an average row —
    then reproduction outcomes, per-method timing, and limit statistics."""
    methods = []
    for s in summaries:
        if s["method"] not in methods:
            methods.append(s["method"])
    patterns = sorted({s["pattern"] for s in summaries})
    by = {(s["method"], s["pattern"]): s for s in summaries}
    lines: list[str] = []

    def measure_table(title: str, key: str, nd: int, transform_avg: bool = False) -> None:
        lines.append(f"**{title}**\n")
        lines.append("| | " + " | ".join(_METHOD_TITLES.get(m, m) for m in methods) + " |")
        lines.append("|---|" + "---|" * len(methods))
        cols: dict[str, list[float]] = {m: [] for m in methods}
        for p in patterns:
            cells = []
            for m in methods:
                s = by.get((m, p))
                v = s["measures"][key] if s else None
                if v is not None:
                    cols[m].append(float(v))
                cells.append(_fmt(v, nd))
            lines.append(f"| pattern {p} | " + " | ".join(cells) + " |")
        lines.append(
            "| average | "
            + " | ".join(_fmt(float(np.mean(cols[m])) if cols[m] else None, nd) for m in methods)
            + " |"
        )
        lines.append("")

    measure_table(
        "Table 5.1 — cumulative error (Algorithm 1, summed over the demonstrations; metres; lower is more similar)",
        "cumulative_error",
        4,
    )
    measure_table(
        "Table 5.2 — transformed cumulative similarity 100/(1 + E) (Eq. 5.1; higher is more similar)",
        "cumulative_similarity",
        4,
    )
    measure_table(
        "Table 5.3 — normalised cosine similarity (Algorithm 2; higher is more similar)",
        "cosine_similarity",
        4,
    )

    lines.append(
        "**Reproductions on the simulated Panda** (reached the goal / safety stops / mean and max final distance)\n"
    )
    lines.append(
        "| method | pattern | reached | safety stops | stop reasons | final distance mean [mm] | max [mm] | training [s] |"
    )
    lines.append("|---|---|---|---|---|---|---|---|")
    for m in methods:
        for p in patterns:
            s = by.get((m, p))
            if not s:
                continue
            reasons: dict[str, int] = {}
            for r in s["runs"]:
                reasons[r["stop_reason"]] = reasons.get(r["stop_reason"], 0) + 1
            rs = ", ".join(f"{k} ×{v}" for k, v in sorted(reasons.items()))
            lines.append(
                f"| {_METHOD_TITLES.get(m, m)} | {p} | {s['reached_goal']}/{len(s['runs'])} | {s['safety_stops']} | {rs} | "
                f"{_fmt(1e3 * s['final_distance_mean'], 3)} | {_fmt(1e3 * s['final_distance_max'], 3)} | {_fmt(s['training_time_s'], 3)} |"
            )
    lines.append("")

    rt = any(s.get("realtime") for s in summaries)
    miss = "deadline misses" if rt else "ticks over 1 ms"
    lines.append(
        "**Per-tick timing of the 1 kHz loop** (µs; compute = controller + smoothing; all ticks of all runs; "
        + (
            "real-time clock"
            if rt
            else "simulated clock, so a tick over 1 ms is a stall of the process, not a missed command"
        )
        + ")\n"
    )
    lines.append(
        f"| method | ticks | compute median | compute p99 | compute max | controller median | physics median | {miss} |"
    )
    lines.append("|---|---|---|---|---|---|---|---|")
    for m in methods:
        ss = [by[(m, p)] for p in patterns if (m, p) in by and by[(m, p)]["timing"].get("n_ticks")]
        if not ss:
            continue
        n = sum(s["timing"]["n_ticks"] for s in ss)
        med = float(
            np.average(
                [s["timing"]["compute_median_us"] for s in ss],
                weights=[s["timing"]["n_ticks"] for s in ss],
            )
        )
        p99 = max(s["timing"]["compute_p99_us"] for s in ss)
        mx = max(s["timing"]["compute_max_us"] for s in ss)
        cm = float(
            np.average(
                [s["timing"]["controller_median_us"] for s in ss],
                weights=[s["timing"]["n_ticks"] for s in ss],
            )
        )
        ph = float(
            np.average(
                [s["timing"]["physics_median_us"] for s in ss],
                weights=[s["timing"]["n_ticks"] for s in ss],
            )
        )
        miss = sum(s["timing"]["deadline_misses"] for s in ss)
        lines.append(
            f"| {_METHOD_TITLES.get(m, m)} | {n} | {med:.1f} | {p99:.1f} (worst pattern) | {mx:.0f} | {cm:.1f} | {ph:.1f} | {miss} |"
        )
    lines.append("")

    lines.append(
        "**Limit statistics of the executed joint-velocity command** (max over runs of |·|/limit; violations = ticks over a limit)\n"
    )
    lines.append(
        "| method | pattern | velocity | acceleration | jerk | violations (v/a/j) | torque | min joint margin [rad] |"
    )
    lines.append("|---|---|---|---|---|---|---|---|")
    for m in methods:
        for p in patterns:
            s = by.get((m, p))
            if not s or not s["limits"]:
                continue
            L = s["limits"]
            lines.append(
                f"| {_METHOD_TITLES.get(m, m)} | {p} | {_fmt(L.get('velocity_ratio_max'), 3)} | {_fmt(L.get('acceleration_ratio_max'), 3)} | "
                f"{_fmt(L.get('jerk_ratio_max'), 3)} | {L.get('velocity_violations', 0)}/{L.get('acceleration_violations', 0)}/"
                f"{L.get('jerk_violations', 0)} | {_fmt(L.get('torque_ratio_max'), 3)} | {_fmt(L.get('min_joint_margin'), 3)} |"
            )
    lines.append("")
    return "\n".join(lines)


def _figure(figsize: tuple[float, float] = (4.2, 3.6)) -> tuple[Any, Any]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    return fig, ax


def _style(ax: Any, title: str, points: Sequence[np.ndarray] = ()) -> None:
    pts = [np.asarray(P) for P in points if len(P)]
    if pts:  # equal scale on the three axes, so the shapes are not distorted
        allp = np.concatenate(pts, axis=0)
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        span = max(float(np.max(hi - lo)), 1e-3)
        mid = (lo + hi) / 2
        ax.set_xlim(mid[0] - span / 2, mid[0] + span / 2)
        ax.set_ylim(mid[1] - span / 2, mid[1] + span / 2)
        ax.set_zlim(mid[2] - span / 2, mid[2] + span / 2)
        ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x [m]", fontsize=7, labelpad=-2)
    ax.set_ylabel("y [m]", fontsize=7, labelpad=-2)
    ax.set_zlabel("z [m]", fontsize=7, labelpad=-2)
    ax.tick_params(labelsize=6, pad=-1)
    ax.set_title(title, fontsize=8)
    ax.view_init(elev=20, azim=15)  # from in front of the robot: negative y (its right) on the left


def plot_demonstrations(demos: Any, path: Any, title: str = "") -> Path:
    """3-D plot of Cartesian demonstrations (red), like the thesis's Figs. 5.1–5.3."""
    fig, ax = _figure()
    for tr in demos:
        P = tr.positions
        ax.plot(P[:, 0], P[:, 1], P[:, 2], "r-", lw=1.2)
        ax.scatter(*P[0], color="r", s=8)
    g = demos.goal
    ax.scatter(*g, color="k", marker="*", s=40)
    _style(ax, title, [tr.positions for tr in demos])
    fig.tight_layout()
    p = Path(path)
    fig.savefig(p, dpi=110)
    return p


def plot_reproductions(demos: Any, paths: Sequence[np.ndarray], path: Any, title: str = "") -> Path:
    """3-D plot: demonstrations red continuous, reproductions on the arm black dashed (Figs. 5.4–5.12)."""
    fig, ax = _figure()
    for tr in demos:
        P = tr.positions
        ax.plot(P[:, 0], P[:, 1], P[:, 2], "r-", lw=1.1)
    for P in paths:
        if len(P):
            ax.plot(P[:, 0], P[:, 1], P[:, 2], "k--", lw=1.0)
            ax.scatter(*P[0], color="k", s=8)
    ax.scatter(*demos.goal, color="k", marker="*", s=40)
    _style(ax, title, [tr.positions for tr in demos] + list(paths))
    fig.tight_layout()
    p = Path(path)
    fig.savefig(p, dpi=110)
    return p


def render_run(
    panda: Any,
    recording: Recording,
    out_dir: Any,
    every: int = 40,
    width: int = 320,
    height: int = 240,
    camera: str = "overview",
    max_frames: int = 200,
) -> tuple[list[Path], str]:
    """Render a recorded run offscreen to ``out_dir/frame_XXXX.png`` (one frame every ``every`` ticks).

    Needs an offscreen OpenGL context: set ``MUJOCO_GL=egl`` before MuJoCo is first imported.
    Where the machine cannot render, nothing is written and the message says why.

    Returns
    -------
    (paths, message)
    """
    import os

    import mujoco

    try:
        from matplotlib.image import imsave
    except ImportError:  # pragma: no cover
        return [], "skipped: matplotlib is not installed"
    import warnings

    backend = os.environ.get("MUJOCO_GL", "")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # GLFW warns before it fails without a display
            renderer = mujoco.Renderer(panda.mj_model, height, width)
    except Exception as e:
        return [], (
            f"skipped: MuJoCo cannot render offscreen here (MUJOCO_GL={backend or 'unset'}; "
            f"{type(e).__name__}: {e}). Set MUJOCO_GL=egl before importing mujoco on a machine with EGL."
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    d = mujoco.MjData(panda.mj_model)
    paths = []
    Q = recording.q
    idx = list(range(0, len(Q), max(1, every)))[:max_frames]
    try:
        for n, k in enumerate(idx):
            d.qpos[panda.qpos_adr : panda.qpos_adr + 7] = Q[k]
            mujoco.mj_forward(panda.mj_model, d)
            renderer.update_scene(d, camera=camera)
            img = renderer.render()
            p = out / f"frame_{n:04d}.png"
            imsave(p, img)
            paths.append(p)
    except Exception as e:
        return paths, f"stopped after {len(paths)} frames: {type(e).__name__}: {e}"
    finally:
        renderer.close()
    return paths, f"rendered {len(paths)} frames with MUJOCO_GL={backend or 'default'}"
