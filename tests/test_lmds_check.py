"""LMDS's convergence check (dsmotion.learners.lmds.check): the batched demo-start reproductions
equal the one-start-at-a-time rollouts they replace, and over a base that cannot be repaired the
record is the acceptance check's (the fit does not integrate the model twice)."""

from __future__ import annotations

import numpy as np
import pytest

import dsmotion
from dsmotion.data import load_lasa
from dsmotion.learners._convergence import reach_goal
from dsmotion.learners.lmds import LMDS
from dsmotion.learners.lmds.check import DEMO_STEPS, demo_reach


@pytest.fixture(scope="module")
def angle():
    return load_lasa("Angle")


@pytest.fixture(scope="module")
def fitted(angle):
    learner = LMDS(base="linear")
    model = learner.fit(angle)
    return learner, model


def test_batched_demo_reach_equals_one_start_at_a_time(angle, fitted):
    _, model = fitted
    slow = dsmotion.SpeedLimitedDS(model.base, 0.05 * model.max_speed)  # some starts fail
    goal = np.asarray(model.goal, dtype=np.float64)
    starts = angle.starts()
    dts = np.linspace(0.002, 0.006, starts.shape[0])
    tol = 0.01 * angle.bounding_box_diagonal()
    reached, samples = demo_reach(slow, starts, dts, goal, tol)
    one = [reach_goal(slow, x[None], goal, tol, float(h), DEMO_STEPS) for x, h in zip(starts, dts)]
    np.testing.assert_array_equal(reached, [bool(r[0][0]) for r in one])
    assert not reached.all()  # so the failed paths are compared too
    np.testing.assert_array_equal(samples, np.concatenate([r[1] for r in one], axis=0))


def test_unrepairable_base_reports_the_acceptance_check(angle, fitted):
    learner, _ = fitted
    check, rep = learner.result_.convergence_check, learner.result_.acceptance
    assert check["source"] == "acceptance" and check["repaired"] is False
    assert check["reached"] == rep.convergence_rate and check["n_starts"] == rep.n_random_starts
    arrived = np.mean([t is not None for t in rep.arrival_times])
    assert check["demo_starts_reached"] == arrived
    assert learner.metadata_["convergence_check"] == check
    off = LMDS(base="linear", check_convergence=False)
    off.fit(angle)
    assert off.result_.convergence_check == {"rounds": 0}


def test_repairable_base_runs_its_own_check(angle):
    learner = LMDS(base="seds", base_options={"n_components": 3, "n_candidates": 1})
    learner.fit(angle)
    check = learner.result_.convergence_check
    assert check["repaired"] is True and "source" not in check
    assert check["n_starts"] >= 150  # the own box starts (n_check=200 less those at the goal)


def test_base_fitted_once_with_one_candidate_when_nothing_needs_repair(monkeypatch):
    """LASA GShape over SEDS needs no repair: the base is fitted once, and its first SEDS
    candidate is kept without fitting the other seeds.  Before, the base was fitted without a
    speed limit, so every candidate failed the acceptance check's speed criterion (3–4.5× the
    peak speed in the 2× box) and SEDS fitted all three seeds, to keep the first anyway."""
    from dsmotion.learners.seds import SEDS

    calls = {"fit": 0, "candidate": 0}
    fit, candidate = SEDS.fit, SEDS._candidate

    def counted_fit(self, *args, **kwargs):
        calls["fit"] += 1
        return fit(self, *args, **kwargs)

    def counted_candidate(self, *args, **kwargs):
        calls["candidate"] += 1
        return candidate(self, *args, **kwargs)

    monkeypatch.setattr(SEDS, "fit", counted_fit)
    monkeypatch.setattr(SEDS, "_candidate", counted_candidate)
    learner = LMDS()
    learner.fit(load_lasa("GShape"))
    assert learner.result_.convergence_check["rounds"] == 0
    assert learner.result_.accepted
    assert calls == {"fit": 1, "candidate": 1}
    base = learner.base_learner_
    assert base.result_.n_candidates == 1
    assert base.speed_limit_factor == learner.speed_limit_factor
    assert not isinstance(learner.base_model_, dsmotion.SpeedLimitedDS)  # the limit is LMDS's


def test_repair_refits_the_kept_seed_only(angle):
    """A repair round refits the base with the seed of the fit it repairs and one candidate
    (the first fit chose among the seeds already), the failed paths as its rate points."""
    learner = LMDS(base="seds", base_options={"n_components": 3, "seed": 4, "n_candidates": 2})
    learner.fit(angle)
    p = learner._validate_params()
    points = angle.stacked()[0][::50]
    repair = learner._repair_learner(p, points).get_params()
    assert repair["seed"] == learner.base_learner_.result_.seed
    assert repair["n_candidates"] == 1 and repair["n_components"] == 3
    assert repair["trim_rest"] is False and repair["speed_limit_factor"] == 1.25
    np.testing.assert_array_equal(repair["extra_rate_points"], points)
    free = LMDS(base="seds", speed_limit_factor=None)._validate_params()
    assert free.speed_limit_factor is None  # an unlimited LMDS fits an unlimited base
