"""The benchmark's start-up: the driving process imports no SciPy module it does not use (signal,
interpolate, integrate are imported where first used), and the worker pool's server imports them
once, with the jobs' learner modules, for every worker."""

from __future__ import annotations

import multiprocessing
import subprocess
import sys

import pytest

from dsmotion.bench import runner

SLOW = ("scipy.signal", "scipy.interpolate", "scipy.integrate", "scipy.stats", "matplotlib")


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
def test_the_pool_server_preloads_scipy_signal_and_the_learners(monkeypatch):
    seen = []
    monkeypatch.setattr(
        multiprocessing.context.ForkServerContext,
        "set_forkserver_preload",
        lambda self, names: seen.append(list(names)),
    )
    runner.mp_context(["dsmotion.learners.seds", "dsmotion.bench.job"])
    assert seen == [[*runner.PRELOAD, "dsmotion.learners.seds"]]
    assert "scipy.signal" in runner.PRELOAD
