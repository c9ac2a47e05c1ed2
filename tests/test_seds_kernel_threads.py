"""The compiled SEDS objective on the core's persistent thread pool: the same J and ∇J bit for
bit on 1, 2 and 3 threads (LASA-sized and odd-sized problems, d = 1..5, every objective), from
several Python threads at once, the default number of threads, the bench workers' single
thread, and a whole LASA fit that gives the same model bytes on the default threads as on one."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import threading

import numpy as np
import pytest

from dsmotion import _core
from dsmotion.learners.seds import features
from dsmotion.learners.seds.objective import OBJECTIVES

pytestmark = pytest.mark.skipif(
    not hasattr(_core, "SedsObjectiveKernel"), reason="the core was built without the kernel"
)

#: (d, n, m, K): LASA's size (2 766 rows, 458 rate points, K = 16), fewer rows than blocks, a
#: block and one row, d = 1..4 (the blocked path) and 5 (the point-by-point one)
SIZES = [
    (2, 2766, 458, 16),
    (1, 40, 0, 3),
    (2, 129, 0, 2),
    (3, 100, 5, 4),
    (4, 300, 60, 5),
    (5, 260, 31, 3),
]


def _kernel(d, n, m, K, objective, threads, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, d))
    V = -0.5 * X + 0.2 * rng.normal(size=(n, d))
    kw = {"weights": rng.random(n) + 0.1}
    if m:
        kw.update(rate_points=2.0 * rng.normal(size=(m, d)), min_rate=1.5, rate_weight=0.6)
    return _core.SedsObjectiveKernel(X, V, K, objective, threads=threads, **kw)


def _bits(kernel, theta):
    grad = np.empty(kernel.size)
    J = kernel.value_and_grad(theta, grad)
    return np.float64(J).tobytes(), grad.tobytes()


@pytest.mark.parametrize("objective", OBJECTIVES)
@pytest.mark.parametrize("size", SIZES, ids=lambda s: "d{}-n{}-m{}-K{}".format(*s))
def test_the_same_bits_on_1_2_3_threads(objective, size):
    kernels = {t: _kernel(*size, objective, threads=t) for t in (1, 2, 3)}
    assert [k.threads for k in kernels.values()] == [1, 2, 3]
    rng = np.random.default_rng(1)
    for _ in range(3):
        theta = 0.4 * rng.normal(size=kernels[1].size)
        want = _bits(kernels[1], theta)
        for t in (2, 3, 2, 1):
            assert _bits(kernels[t], theta) == want, (objective, size, t)


def test_python_threads_calling_at_once_get_the_same_bits():
    """Four Python threads, each with its own kernel on two threads, call at the same time (the
    pool serves one call and runs the others on their own threads); every result is that of one
    thread."""
    rng = np.random.default_rng(2)
    size = (2, 1500, 200, 8)
    thetas = [0.4 * rng.normal(size=_kernel(*size, "seds_error", 1).size) for _ in range(4)]
    want = [_bits(_kernel(*size, "seds_error", 1), th) for th in thetas]
    errors = []

    def caller(i):
        ker = _kernel(*size, "seds_error", 2)
        for j in range(40):
            if _bits(ker, thetas[(i + j) % 4]) != want[(i + j) % 4]:
                errors.append((i, j))

    threads = [threading.Thread(target=caller, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one CPU")
def test_default_threads_both_cores_from_lasa_sizes_one_for_small_problems(monkeypatch):
    monkeypatch.delenv("DSMOTION_NUM_THREADS", raising=False)
    assert _kernel(2, 2766, 458, 16, "seds_error", None).threads >= 2
    assert _kernel(2, 100, 20, 3, "seds_error", None).threads == 1
    assert _kernel(2, 2766, 458, 16, "seds_error", 1).threads == 1


def test_the_environment_variable_and_the_bench_workers_set_the_threads(monkeypatch):
    from dsmotion.bench.job import limit_threads

    monkeypatch.setenv(features.KERNEL_THREADS_ENV, "3")
    assert features._kernel_threads() == 3
    limit_threads()  # a value the user set stands
    assert features._kernel_threads() == 3
    monkeypatch.delenv(features.KERNEL_THREADS_ENV)
    assert features._kernel_threads() is None
    limit_threads()  # what each bench worker process runs first
    assert os.environ[features.KERNEL_THREADS_ENV] == "1"
    assert features._kernel_threads() == 1


_FIT = """
import hashlib, os
from dsmotion import _core, make_learner
from dsmotion.data import load_lasa
seen = set()
Kernel = _core.SedsObjectiveKernel
def spy(*a, **kw):
    k = Kernel(*a, **kw)
    seen.add(k.threads)
    return k
_core.SedsObjectiveKernel = spy
model = make_learner("seds").fit(load_lasa("CShape"))
print(hashlib.sha256(model.to_json().encode()).hexdigest(), sorted(seen))
"""


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one CPU")
def test_a_lasa_fit_gives_the_same_model_bytes_on_the_default_threads_and_on_one():
    def fit(threads):
        env = {k: v for k, v in os.environ.items() if not k.startswith("DSMOTION_")}
        if threads is not None:
            env[features.KERNEL_THREADS_ENV] = threads
        out = subprocess.run(
            [sys.executable, "-c", _FIT], env=env, capture_output=True, text=True, check=True
        )
        digest, seen = out.stdout.strip().splitlines()[-1].split(" ", 1)
        return digest, seen

    one, default = fit("1"), fit(None)
    assert one[1] == "[1]"
    assert "2" in default[1]  # the default fit ran its large problems on two threads
    assert default[0] == one[0]


@pytest.mark.skipif(not hasattr(os, "fork"), reason="no fork")
def test_a_forked_child_computes_the_same_bits():
    """A child forked after the pool's workers exist has none of them: its calls run on its own
    thread (no hang) and give the same bits."""
    size = (2, 1200, 100, 6)
    ker = _kernel(*size, "mse", 2)
    theta = 0.3 * np.random.default_rng(3).normal(size=ker.size)
    want = _bits(ker, theta)  # the parent's workers exist now
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: report and leave at once
        try:
            ok = _bits(_kernel(*size, "mse", 2), theta) == want
            os.write(write, b"1" if ok else b"0")
        finally:
            os._exit(0)
    os.close(write)
    ready, _, _ = select.select([read], [], [], 120.0)
    if not ready:  # a hung child fails the test instead of hanging it
        os.kill(pid, signal.SIGKILL)
    with os.fdopen(read, "rb") as f:
        got = f.read() if ready else b""
    os.waitpid(pid, 0)
    assert got == b"1"
