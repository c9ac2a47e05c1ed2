"""Unit equivariance of every learner (issue 10): the model fitted to demonstrations in millimetres
is the model fitted in metres up to the unit, f_mm(1000 x) = 1000 f_m(x), to a relative 1e-6 at
the demonstration points.  Every tolerance and hyperparameter of a learner must be relative to the
data's scale for this to hold."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from dsmotion import FitWarning
from dsmotion.data import Demonstrations
from dsmotion.learners import make_learner

METHODS = ["linear", "seds", "diffeo", "diffeo_refined", "lmds", "lmds_diffeo"]
#: Cheaper settings where a method's defaults take long; they do not touch the scale.
OPTIONS = {"diffeo_refined": {"refine_maxiter": 20}}


def reach_demos(scale: float) -> Demonstrations:
    """Three 3-D minimum-jerk reaches with a via-point bump, 100 Hz, resting 0.3 s at both ends,
    in metres times ``scale``."""
    rng = np.random.default_rng(7)
    t = np.arange(0.0, 2.1 + 1e-9, 0.01)
    tau = np.clip((t - 0.3) / 1.5, 0.0, 1.0)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    goal = np.array([0.45, -0.05, 0.25])
    pos = []
    for _ in range(3):
        start = np.array([0.3, 0.25, 0.5]) + 0.03 * rng.standard_normal(3)
        bump = np.outer(np.sin(np.pi * s) ** 2, [0.0, 0.0, 0.06])
        pos.append((start + np.outer(s, goal - start) + bump) * scale)
    return Demonstrations.from_arrays(pos, times_list=[t] * 3, goal=goal * scale)


def fit(method: str, demos: Demonstrations):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FitWarning)  # the verdict is compared, not required here
        learner = make_learner(method, **OPTIONS.get(method, {}))
        return learner, learner.fit(demos)


@pytest.mark.parametrize("method", METHODS)
def test_millimetres_equal_metres(method):
    m = reach_demos(1.0)
    mm = reach_demos(1000.0)
    lm, model_m = fit(method, m)
    lmm, model_mm = fit(method, mm)
    X = np.vstack([tr.positions for tr in m])
    F_m = np.asarray(model_m.velocity_batch(X))
    F_mm = np.asarray(model_mm.velocity_batch(1000.0 * X)) / 1000.0
    rel = np.linalg.norm(F_mm - F_m, axis=1).max() / np.linalg.norm(F_m, axis=1).max()
    assert rel <= 1e-6, f"{method}: relative field difference {rel:.3g} between m and mm"
    np.testing.assert_allclose(
        np.asarray(model_mm.goal), 1000.0 * np.asarray(model_m.goal), rtol=1e-12
    )
    # the acceptance verdicts agree too
    am, amm = getattr(lm.result_, "accepted", None), getattr(lmm.result_, "accepted", None)
    assert am is not None and am == amm


#: The diffeomorphic learners on the suite's 5-demo 3-D reaches (``dsmotion.data.synthetic``):
#: before their normalised inputs were rounded to the 2⁻²⁰ grid, the refinement's L-BFGS run
#: amplified the few-ulp difference between (x − x*)/L in m and in mm into another chain
#: (diffeo_refined: relative difference 9.5e-5 at 1 kHz and 1.2e-5 at 100 Hz with the defaults;
#: 2.1e-3 / 1.5e-3 with the 40 translations used here to keep the test short).
DIFFEO_OPTIONS = {"diffeo_refined": {"n_translations": 40}}


@pytest.mark.parametrize("rate", ["1khz", "100hz"])
@pytest.mark.parametrize("method", ["diffeo", "diffeo_refined", "lmds_diffeo"])
def test_diffeo_millimetres_equal_metres_on_reaches(method, rate):
    from dsmotion.data.synthetic import make_case

    m = make_case(f"reach_{rate}_m_5")
    mm = make_case(f"reach_{rate}_mm_5")
    models = []
    for demos in (m, mm):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FitWarning)
            learner = make_learner(method, **DIFFEO_OPTIONS.get(method, {}))
            models.append((learner, learner.fit(demos)))
    (lm, model_m), (lmm, model_mm) = models
    X = np.vstack([tr.positions for tr in m])
    X_mm = np.vstack([tr.positions for tr in mm])
    F_m = np.asarray(model_m.velocity_batch(X))
    F_mm = np.asarray(model_mm.velocity_batch(X_mm)) / 1000.0
    rel = np.linalg.norm(F_mm - F_m, axis=1).max() / np.linalg.norm(F_m, axis=1).max()
    assert rel <= 1e-6, f"{method} {rate}: relative field difference {rel:.3g} between m and mm"
    assert lm.result_.accepted == lmm.result_.accepted
