r"""The thesis's robot experiment (Ahonen 2018, Ch. 5), reproduced on the simulated arm.

For a method (``seds``, ``diffeo``, ``lmds``, or any registered name), a pattern (1, 2, 3) and a
robot model (``fer``: the Panda, ``fr3``: the FR3; :mod:`~dsmotion.robot.descriptions`):

1. record ``n_demos`` joint-space demonstrations at 1 kHz by driving the arm along the pattern's
   teacher paths (:mod:`dsmotion.robot.demos`), and convert them to Cartesian positions by forward
   kinematics (metres; down-sampled to 100 Hz for training);
2. train the method on them (``dsmotion.learners.make_learner(method).fit(demos)``), on the
   demonstrations without their resting segments (``trim_rest``: a model fitted to the
   near-zero velocities at rest creeps from starts near the demonstrations' starts — one SEDS
   reproduction of pattern 1 moved 29 mm in 5 s untrimmed) and without their acceleration phase
   (``trim_start``: the samples before the speed first reaches that fraction of its peak; fitted
   to them, SEDS was at 7 mm/s at the nominal start of pattern 2, and the loop's soft start does
   the accelerating instead);
3. compute the thesis's similarity measures of the model against the demonstrations:
   the cumulative error (Algorithm 1, summed over the demonstrations, Table 5.1), its
   transform 100/(1 + E) (Eq. 5.1, Table 5.2) and the normalised cosine similarity
   (Algorithm 2, Table 5.3);
4. reproduce the motion ``n_reproductions`` times on the simulated arm with the 1 kHz loop
   (:class:`~dsmotion.robot.loop.ControlLoop`, logistic soft start as in the thesis), from the
   demonstrations' starts moved by a random offset, each run up to ``duration`` seconds;
5. write ``summary.json`` (training, measures, per-run outcomes, per-tick timing and limit
   statistics), the model file (its metadata names the Cartesian demonstrations
   ``demonstrations.npz`` written beside ``demonstrations_joint.npz``, and their bounding box, so
   ``dsmotion plot/eval`` open it), the recordings and 3-D figures like Figs. 5.4–5.12.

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

from dsmotion import _progress, metrics
from dsmotion._json import json_default
from dsmotion.errors import ConvergenceError, DsmotionError, InvalidParameterError
from dsmotion.robot.demos import (
    HAND_DOWN,
    PATTERNS,
    joint_recordings_to_demonstrations,
    obtain_joint_recordings,
    save_joint_recordings,
    start_configuration,
)
from dsmotion.robot.experiment_figures import plot_demonstrations, plot_reproductions, render_run
from dsmotion.robot.experiment_tables import METHOD_TITLES, experiment_tables
from dsmotion.robot.loop import ControlLoop, FaultConfig, LoopConfig, timing_summary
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
_TIMING_COLUMNS = ("lateness_us", "controller_us", "smoothing_us", "physics_us", "flags")


def _write_json(path: Path, obj: Any) -> None:
    from dsmotion._files import atomic_write_text

    atomic_write_text(path, json.dumps(obj, indent=2, default=json_default))


def _save_model(model: Any, out: Path, cart: Any, meta: dict[str, Any]) -> None:
    """``out/demonstrations.npz`` (the Cartesian demonstrations the model learnt from) and
    ``out/model.json``, whose metadata names that file, its bounding box and the unit, so that
    ``dsmotion plot/eval out/model.json`` find the data (issue 15)."""
    from dsmotion.data import save_npz

    data = out / "demonstrations.npz"
    save_npz(cart, data)
    lo, hi = cart.bounding_box()
    meta = {
        **meta,
        "data": f"npz:{data.resolve()}",
        "n_demos": cart.n_demos,
        "bounds": [np.asarray(lo).tolist(), np.asarray(hi).tolist()],
        "units": "m",
    }
    try:
        model.save(out / "model.json", metadata=meta)
    except (AttributeError, TypeError, DsmotionError):
        pass


def _check_arguments(pattern: Any, duration: Any, n_reproductions: Any) -> int:
    """The pattern number; InvalidParameterError naming a bad argument."""
    try:
        p = int(pattern)
    except (TypeError, ValueError):
        p = None
    if p not in PATTERNS:
        raise InvalidParameterError(
            f"invalid parameter `pattern`: {pattern!r} (expected 1, 2 or 3)"
        )
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
        raise InvalidParameterError(
            f"invalid parameter `duration`: {duration!r} (need a positive number of seconds)"
        )
    if not (isinstance(n_reproductions, int) and n_reproductions >= 1):
        raise InvalidParameterError(f"invalid parameter `n_reproductions`: {n_reproductions!r}")
    return p


def _train(
    method: str, cart: Any, options: dict[str, Any] | None, trim: tuple[bool, float | None]
) -> tuple[Any, Any, float]:
    """(model, learner metadata, training time [s])."""
    from dsmotion.data.preprocess import trim_rest
    from dsmotion.learners import make_learner

    t0 = time.perf_counter()
    learner = make_learner(method, **(options or {}))
    data = trim_rest(cart, start_relative_threshold=trim[1]) if trim[0] else cart
    model = learner.fit(data)
    return model, getattr(learner, "metadata_", None), time.perf_counter() - t0


def _measures(model: Any, cart: Any) -> dict[str, Any]:
    """The thesis's similarity measures (the ODE-based evaluation against the demonstrations)."""
    ce = metrics.cumulative_error(model, cart)
    return {
        "cumulative_error": ce,
        "cumulative_similarity": metrics.similarity_from_error(ce),
        "cosine_similarity": metrics.cosine_similarity(model, cart),
        "cumulative_error_per_demo": metrics.cumulative_error_per_demo(model, cart).tolist(),
    }


def _run_entry(res: Any, P: np.ndarray, dt: float) -> dict[str, Any]:
    """The per-run figures of a reproduction's result and TCP path."""
    steps = np.linalg.norm(np.diff(P, axis=0), axis=1) if len(P) > 1 else np.zeros(1)
    return {
        "stop_reason": res.stop_reason,
        "safety_stop": res.safety_stop,
        "stop_detail": res.stop_detail,
        "reached_goal": res.reached_goal,
        "final_distance": res.final_distance,
        "sim_time": res.sim_time,
        "wall_time": res.wall_time,
        "path_length": float(steps.sum()),
        "max_tcp_speed": float(steps.max() / dt),
        "timing": res.timing,
        "limits": res.limits,
        "record": res.record_path,
    }


def _reproduce(
    panda: Any, model: Any, cart: Any, p: int, opts: dict[str, Any], out: Path
) -> tuple[list[dict[str, Any]], list[np.ndarray], list[Any]]:
    """The reproductions on the arm: (run entries, TCP paths, recordings)."""
    rng = np.random.default_rng(10_000 + 100 * p + opts["seed"])
    starts = cart.starts()
    cfg_base, n = opts["config"], opts["n_reproductions"]
    runs, paths, recordings = [], [], []
    with _progress.task(f"reproductions of pattern {p}", total=n) as task:
        for i in range(n):
            x0 = starts[i % len(starts)] + rng.uniform(
                -opts["start_spread"], opts["start_spread"], 3
            )
            entry: dict[str, Any] = {"index": i, "start": x0.tolist()}
            runs.append(entry)
            task.advance()
            try:
                q0 = start_configuration(panda, x0, HAND_DOWN)
            except ConvergenceError as e:
                entry.update(stop_reason="unreachable_start", safety_stop=False, error=str(e))
                continue
            record = (out / f"run_{i}.dsrec") if opts["record"] else None
            cfg = LoopConfig(**{**cfg_base.__dict__, "record": record, "keep_in_memory": True})
            loop = ControlLoop(panda, model, cfg, opts["faults"])
            res = loop.run(opts["duration"], realtime=opts["realtime"], q0=q0)
            recordings.append(res.recording)
            paths.append(res.recording.tcp)
            entry.update(_run_entry(res, paths[-1], panda.dt))
    return runs, paths, recordings


def _aggregate(recordings: list[Any], runs: list[dict], budget: float) -> tuple[dict, dict]:
    """Timing and limit statistics over all ticks of all runs."""
    if not recordings:
        return {"n_ticks": 0}, {}
    D = np.concatenate([r.data for r in recordings], axis=0)
    cols = recordings[0].columns
    timing = timing_summary(*(D[:, cols.index(c)] for c in _TIMING_COLUMNS), budget_us=budget * 1e6)
    return timing, _merge_limits([r["limits"] for r in runs if "limits" in r])


def _summary(
    method: str, p: int, model: Any, cart: Any, opts: dict, runs: list, recs: list
) -> dict[str, Any]:
    """The JSON summary of an experiment."""
    done = [r["final_distance"] for r in runs if "final_distance" in r]
    timing, lims = _aggregate(recs, runs, opts["config"].budget)
    trim = opts["trim"]
    return {
        "method": method,
        "pattern": p,
        "pattern_description": PATTERNS[p].description,
        "robot_model": opts["robot_model"],
        "goal": cart.goal.tolist(),
        "n_demos": cart.n_demos,
        "n_points": int(sum(tr.n_points for tr in cart)),
        "sample_rate_hz": 1000.0 / opts["downsample"],
        "model_kind": getattr(model, "kind", type(model).__name__),
        "record_time_s": opts["t_record"],
        "training_time_s": opts["t_train"],
        "trim": {"rest": bool(trim[0]), "start_fraction": trim[1] if trim[0] else None},
        "learner": opts["learner"],
        "measures": _measures(model, cart),
        "runs": runs,
        "reached_goal": int(sum(bool(r.get("reached_goal")) for r in runs)),
        "safety_stops": int(sum(bool(r.get("safety_stop")) for r in runs)),
        "final_distance_mean": float(np.mean(done)) if done else float("nan"),
        "final_distance_max": float(np.max(done)) if done else float("nan"),
        "timing": timing,
        "limits": lims,
        "realtime": bool(opts["realtime"]),
        "duration": float(opts["duration"]),
        "config": opts["config"].to_dict(),
        "faults": opts["faults"].__dict__ if opts["faults"] is not None else None,
    }


def _outputs(
    summary: dict,
    cart: Any,
    paths: list,
    recordings: list,
    panda: Any,
    out: Path,
    figure: bool,
    render: bool,
) -> None:
    """The figures and the offscreen render, named in ``summary``."""
    method, p = summary["method"], summary["pattern"]
    if figure:
        title = f"{METHOD_TITLES.get(method, method)}, pattern {p}"
        summary["figure"] = str(plot_reproductions(cart, paths, out / "reproductions.png", title))
        summary["demo_figure"] = str(
            plot_demonstrations(cart, out / "demonstrations.png", f"Demonstration pattern {p}")
        )
    if not render:
        return
    if recordings:
        frames, msg = render_run(panda, recordings[0], out / "frames")
        summary["render"] = {"frames": len(frames), "message": msg, "folder": str(out / "frames")}
    else:
        summary["render"] = {"frames": 0, "message": "no reproduction to render"}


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
    robot_model: str = "fer",
) -> dict[str, Any]:
    """Train ``method`` on pattern ``pattern`` and reproduce it on the simulated arm (the steps
    of the module docstring).

    Parameters
    ----------
    method : str
        A registered learner (``seds``, ``diffeo``, ``lmds``, …); a label when ``model`` is given.
    pattern, duration, realtime, out_dir
        1, 2 or 3 (:data:`~dsmotion.robot.demos.PATTERNS`); longest reproduction [s]; on the
        1 kHz wall clock (else as fast as possible); output folder (created).
    n_reproductions, n_demos, seed, start_spread
        Runs on the arm (thesis: 5), demonstrations recorded, their seed; reproduction starts
        are demonstration starts + a uniform offset in ± ``start_spread`` [m] per axis.
    downsample, trim_rest, trim_start, learner_options
        1 kHz → 1000/``downsample`` Hz for training and measures; the trimming (module
        docstring); ``make_learner(method, **learner_options)``.
    demos, model, panda
        Joint recordings (or their ``.npz``/``.csv`` file), a trained model, a built arm to use
        instead of recording, training, building (``build_panda(robot_model=robot_model)``).
    config, faults, record, figure, render
        Loop options (default: thesis-like, soft start on); faults; write ``run_<i>.dsrec``, the
        figures, an offscreen render of the first run (``frames/``).
    robot_model : {"fer", "fr3"}

    Returns
    -------
    dict
        The summary (also written to ``out_dir/summary.json``).
    """
    p = _check_arguments(pattern, duration, n_reproductions)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    panda = panda if panda is not None else build_panda(robot_model=robot_model)
    t_all = time.perf_counter()
    recs, t_record = obtain_joint_recordings(panda, demos, p, n_demos, seed)
    save_joint_recordings(recs, out / "demonstrations_joint.npz")
    cart = joint_recordings_to_demonstrations(recs, panda, downsample=downsample)
    learner, t_train, trim = None, 0.0, (trim_rest, trim_start)
    if model is None:
        with _progress.task(f"training {method} on pattern {p}"):
            model, learner, t_train = _train(method, cart, learner_options, trim)
    _save_model(model, out, cart, {"method": method, "pattern": p, "learner": learner})
    opts = dict(seed=seed, start_spread=start_spread, n_reproductions=n_reproductions,
                config=config or LoopConfig(), faults=faults, record=record, duration=duration,
                realtime=realtime, downsample=downsample, trim=trim, learner=learner,
                t_record=t_record, t_train=t_train,
                robot_model=getattr(panda, "robot_model", robot_model))  # fmt: skip
    runs, paths, recs = _reproduce(panda, model, cart, p, opts, out)
    summary = _summary(method, p, model, cart, opts, runs, recs)
    _outputs(summary, cart, paths, recs, panda, out, figure, render)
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
    panda = build_panda(robot_model=options.pop("robot_model", "fer"))
    summaries, failed = [], {}
    figs = Path(figures_dir) if figures_dir is not None else None
    if figs is not None:
        figs.mkdir(parents=True, exist_ok=True)
    task = _progress.task("robot experiment", total=len(patterns) * len(methods))
    with task as t:
        for p in patterns:
            recs, _ = obtain_joint_recordings(panda, None, p, options.get("n_demos", 5), seed)
            for m in methods:
                t.describe(f"robot experiment: {m}, pattern {p}")
                s = _run_one(m, p, duration, realtime, out, recs, panda, seed, options, failed)
                t.advance()
                if s is None:
                    continue
                summaries.append(s)
                if figs is not None and "figure" in s:
                    shutil.copyfile(s["figure"], figs / f"{m}_pattern{p}.png")
                    shutil.copyfile(s["demo_figure"], figs / f"demos_pattern{p}.png")
    tables = experiment_tables(summaries)
    (out / "tables.md").write_text(tables)
    _write_json(out / "all_summaries.json", {"summaries": summaries, "failed": failed})
    return {"summaries": summaries, "failed": failed, "tables": tables}


def _run_one(
    m: str,
    p: int,
    duration: float,
    realtime: bool,
    out: Path,
    recs: list,
    panda: Any,
    seed: int,
    options: dict,
    failed: dict,
) -> dict[str, Any] | None:
    """One cell of :func:`run_all`; a failure is recorded in ``failed`` (None returned)."""
    d = out / f"{m}_pattern{p}"
    try:
        return run_experiment(
            m, p, duration, realtime, d, demos=recs, panda=panda, seed=seed, **options
        )
    except (DsmotionError, ImportError, ValueError, RuntimeError, np.linalg.LinAlgError) as e:
        failed[f"{m}/pattern{p}"] = f"{type(e).__name__}: {e}"
        return None
