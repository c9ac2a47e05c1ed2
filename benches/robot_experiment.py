"""The thesis's robot experiment (Ahonen 2018, Ch. 5) on the simulated arm: every method × pattern.

    python benches/robot_experiment.py                       # seds, lmds, diffeo × patterns 1-3
    python benches/robot_experiment.py --methods seds linear --patterns 1 --duration 6
    python benches/robot_experiment.py --render              # also an offscreen-rendered film strip
    python benches/robot_experiment.py --robot-model fr3     # on the FR3 (franky-sim's URDF)

For each pattern it records 5 joint-space demonstrations at 1 kHz on the simulated arm, converts
them to Cartesian with forward kinematics, trains each method, computes the thesis's Tables 5.1–5.3
against the demonstrations, and reproduces the motion 5 times on the arm with the 1 kHz loop.
Prints the Markdown tables (also written to ``<out>/tables.md``) and writes the 3-D figures
(demonstrations red, reproductions black dashed) to ``docs/figures/robot/``.  A method whose learner
is not available (not yet written, or failing) is listed as such and the others go on.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering, before mujoco is imported

import numpy as np

from dsmotion.learners import available_methods
from dsmotion.robot.experiment import run_all

ROOT = Path(__file__).resolve().parent.parent


def film_strip(frames, path, cols=6):
    """A small montage of rendered frames (PNG)."""
    from matplotlib.image import imread, imsave

    imgs = [imread(f) for f in frames]
    if not imgs:
        return None
    h, w = imgs[0].shape[:2]
    rows = int(np.ceil(len(imgs) / cols))
    sheet = np.ones((rows * h, cols * w, imgs[0].shape[2]), dtype=imgs[0].dtype)
    for i, im in enumerate(imgs):
        r, c = divmod(i, cols)
        sheet[r * h : (r + 1) * h, c * w : (c + 1) * w] = im
    imsave(path, sheet)
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--methods", nargs="+", default=["seds", "lmds", "diffeo"])
    ap.add_argument("--patterns", nargs="+", type=int, default=[1, 2, 3])
    ap.add_argument("--duration", type=float, default=10.0, help="longest reproduction [s]")
    ap.add_argument("--realtime", action="store_true", help="reproduce on the 1 kHz wall clock")
    ap.add_argument("--out", default="robot_experiment_out")
    ap.add_argument("--figures", default=str(ROOT / "docs" / "figures" / "robot"))
    ap.add_argument(
        "--render",
        action="store_true",
        help="render the first method's first reproduction offscreen",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--robot-model", choices=("fer", "fr3"), default="fer", help="the simulated arm"
    )
    args = ap.parse_args(argv)

    avail = set(available_methods())
    methods = [m for m in args.methods if m in avail]
    missing = [m for m in args.methods if m not in avail]
    arm = "Panda" if args.robot_model == "fer" else "FR3"
    print(f"# Robot experiment on the simulated {arm}\n")
    print(
        f"methods run: {', '.join(methods) or 'none'}"
        + (f"; not available: {', '.join(missing)}" if missing else "")
    )
    print(
        f"patterns: {args.patterns}; reproduction duration ≤ {args.duration:g} s; "
        f"{'real-time' if args.realtime else 'simulated'} clock\n"
    )
    if not methods:
        print("no learner available: nothing to do")
        return 1
    t0 = time.perf_counter()
    res = run_all(
        methods,
        args.patterns,
        args.out,
        duration=args.duration,
        realtime=args.realtime,
        figures_dir=args.figures,
        seed=args.seed,
        robot_model=args.robot_model,
    )
    print(res["tables"])
    if res["failed"]:
        print("**Failed:**\n")
        for k, v in res["failed"].items():
            print(f"- {k}: {v}")
        print()
    for s in res["summaries"]:
        print(
            f"- {s['method']} pattern {s['pattern']}: training {s['training_time_s']:.2f} s, "
            f"model {s['model_kind']}, {s['n_points']} training points at {s['sample_rate_hz']:.0f} Hz"
        )
    if args.render and res["summaries"]:
        from dsmotion.robot.experiment import render_run
        from dsmotion.robot.loop import load_recording
        from dsmotion.robot.panda import build_panda

        s = res["summaries"][0]
        rec_path = s["runs"][0].get("record")
        if rec_path:
            frames, msg = render_run(
                build_panda(robot_model=args.robot_model),
                load_recording(rec_path),
                Path(args.out) / "frames",
                every=250,
                max_frames=12,
            )
            print(f"\nrendering: {msg}")
            if frames:
                p = film_strip(
                    frames, Path(args.figures) / f"render_{s['method']}_pattern{s['pattern']}.png"
                )
                print(f"film strip: {p}")
    print(f"\ntotal wall time {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
