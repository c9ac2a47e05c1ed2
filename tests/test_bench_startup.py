"""The benchmark's start-up: the driving process imports no SciPy module it does not use (signal,
interpolate, integrate are imported where first used), and the worker pool's server imports them
once, with the jobs' learner modules, for every worker."""

from __future__ import annotations

import multiprocessing
import subprocess
import sys

import pytest

from dsmotion.bench import runner

SLOW = (
    "scipy.signal",
    "scipy.interpolate",
    "scipy.integrate",
    "scipy.stats",
    "scipy.io",
    "matplotlib",
)


def test_importing_the_benchmark_imports_no_slow_scipy_module():
    code = (
        "import sys, dsmotion.bench, dsmotion.cli, dsmotion.data, dsmotion.metrics\n"
        f"print(sorted(m for m in {SLOW!r} if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_the_lazy_imports_still_work():
    import numpy as np

    from dsmotion.data import load_lasa, resample, smooth_positions

    demos = load_lasa("Angle")[[0]]
    smooth = smooth_positions(demos, window_length=15, polyorder=3, velocity_method="savgol")
    assert np.all(np.isfinite(smooth[0].velocities))
    cubic = resample(demos, 50, mode="arc_length", kind="cubic")
    assert cubic[0].n_points == 50


@pytest.mark.skipif(
    "forkserver" not in multiprocessing.get_all_start_methods(), reason="no forkserver"
)
def test_the_pool_server_preloads_the_learners(monkeypatch):
    seen = []
    monkeypatch.setattr(
        multiprocessing.context.ForkServerContext,
        "set_forkserver_preload",
        lambda self, names: seen.append(list(names)),
    )
    runner.mp_context(["dsmotion.learners.seds", "dsmotion.bench.job"])
    assert seen == [[*runner.PRELOAD, "dsmotion.learners.seds"]]
    assert "dsmotion.learners" in runner.PRELOAD


def test_fitting_positions_imports_no_scipy_signal():
    # velocities by Savitzky-Golay, smoothing, the speed and the durations of a fit on positions
    # only, and its acceptance check: SciPy's signal module took 0.6-1.6 s of a process's first
    # fit (dsmotion.data.velocity.savgol_filter_array has its values without it)
    code = (
        "import sys, warnings, numpy as np\n"
        "from dsmotion.data import Demonstrations, smooth_positions\n"
        "from dsmotion.learners import make_learner\n"
        "t = np.linspace(0, 2, 201)\n"
        "s = 10 * (t / 2) ** 3 - 15 * (t / 2) ** 4 + 6 * (t / 2) ** 5\n"
        "x = [np.c_[(1 - s) * a, (1 - s) * b + 0.1 * np.sin(np.pi * s)] for a, b in ((0.3, 0.1), (0.28, 0.14))]\n"
        "d = Demonstrations.from_arrays(x, dt=0.01)\n"
        "smooth_positions(d, window_length=15, polyorder=3, velocity_method='savgol')\n"
        "warnings.simplefilter('ignore')\n"
        "make_learner('diffeo').fit(x, dt=0.01)\n"
        "print('scipy.signal' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", out.stderr
