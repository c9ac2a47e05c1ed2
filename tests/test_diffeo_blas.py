"""The cosine refinement runs L-BFGS-B with one BLAS thread (issue 14).

SciPy's L-BFGS-B calls BLAS level-1 routines on vectors of a few hundred entries every
iteration; a multi-threaded OpenBLAS wakes its threads for each call, which made the
`diffeo_refined` fit 1.9x slower on this 2-core machine under load (the models are
bit-identical either way).  The test records the BLAS thread counts seen inside the optimiser
and checks that they are restored afterwards.
"""

from __future__ import annotations

import warnings

import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from dsmotion.data import load_lasa
from dsmotion.learners import make_learner
from dsmotion.learners.diffeo import refine


def _blas_threads() -> list[int]:
    return [p["num_threads"] for p in threadpool_info() if p.get("user_api") == "blas"]


def test_refinement_optimiser_runs_on_one_blas_thread(monkeypatch):
    if not _blas_threads():
        pytest.skip("no BLAS library visible to threadpoolctl")
    seen: list[list[int]] = []
    real = refine.minimize

    def spy(*args, **kwargs):
        seen.append(_blas_threads())
        return real(*args, **kwargs)

    monkeypatch.setattr(refine, "minimize", spy)
    demos = load_lasa("Angle")
    # start from two BLAS threads, so the test would fail without the limit on any machine
    with threadpool_limits(limits=2, user_api="blas"):
        before = _blas_threads()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            make_learner("diffeo_refined", refine_maxiter=2).fit(demos)
        after = _blas_threads()
    assert seen, "the refinement did not run"
    assert all(n == 1 for n in seen[0]), f"BLAS threads inside the refinement: {seen[0]}"
    assert after == before, "the BLAS thread limit was not restored"
