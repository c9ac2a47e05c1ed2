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
    assert check["repaired"] is True and check["rounds"] >= 1
    # Its last repair round still fails (a point 1 % about Angle[0]'s start arrives 0.58 mm from
    # the goal, tolerance 0.49, since the probes of dsmotion.learners._arrival): the record is
    # then the acceptance check's, updated with the own check's rounds.  (Before the probes the
    # own check passed and its record counted its own box starts, n_check = 100.)
    assert check["source"] == "acceptance"
    assert check["n_starts"] == learner.result_.acceptance.n_random_starts


def test_base_check_uses_base_n_check_box_starts(angle):
    """A SEDS base runs its own check with BASE_N_CHECK box starts (SEDS's 500 and 250 on the
    faces: 100 was measured worse on LASA, docs/lmds.md §10.2); ``base_options`` still decide."""
    from dsmotion.learners.lmds.learner import BASE_N_CHECK

    assert BASE_N_CHECK == 500
    learner = LMDS(base_options={"n_components": 3, "n_candidates": 1, "n_check": 40})
    learner.fit(angle)
    base = learner.base_learner_
    assert base.n_check == 40
    assert base.result_.convergence_check["n_starts"] <= 60  # 40 inside + 20 on the faces
    default = LMDS()
    assert default._base_learner(default._validate_params()).n_check == BASE_N_CHECK


def test_base_candidates_are_judged_under_the_speed_limit(angle, monkeypatch):
    """LASA Angle over SEDS (K = 3): the base is fitted once per round of the check (once when nothing
    needs repair), its SEDS candidates are judged under the final model's speed limit, and a
    first candidate that is accepted without repairs ends the search.  Before, the base was
    fitted without a speed limit, so every candidate failed the acceptance check's speed
    criterion (3-14x the peak speed in the 2x box) and SEDS fitted all its seeds, to keep the
    first of them anyway."""
    from dsmotion.learners.seds import SEDS

    fits: list[list] = []
    fit, candidate = SEDS.fit, SEDS._candidate

    def counted_fit(self, *args, **kwargs):
        fits.append([])
        return fit(self, *args, **kwargs)

    def counted_candidate(self, *args, **kwargs):
        c = candidate(self, *args, **kwargs)
        fits[-1].append(c)
        return c

    monkeypatch.setattr(SEDS, "fit", counted_fit)
    monkeypatch.setattr(SEDS, "_candidate", counted_candidate)
    learner = LMDS(base_options={"n_components": 3})
    learner.fit(angle)
    assert len(fits) == 1 + learner.result_.convergence_check["rounds"]
    for cands in fits:
        assert all(c.report.peak_speed_ratio <= 1.25 * (1 + 1e-9) for c in cands)
        if cands[0].accepted and cands[0].rounds == 0:
            assert len(cands) == 1
    base = learner.base_learner_
    assert base.speed_limit_factor == learner.speed_limit_factor
    assert not isinstance(learner.base_model_, dsmotion.SpeedLimitedDS)  # the limit is LMDS's


def test_last_repair_round_is_measured_by_the_acceptance_check(angle, monkeypatch):
    """With no repair round left (here ``max_repairs=0``; in general after the last refit) the own
    check's rollouts could change nothing, so they are not run: the record is the acceptance
    check's, marked as repaired (the base could be refitted).  Before, the check integrated the
    model once more only to fill its record."""
    import dsmotion.learners.lmds.learner as lmds_learner

    calls = []
    real = lmds_learner._box_reach

    def counted(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(lmds_learner, "_box_reach", counted)
    learner = LMDS(base_options={"n_components": 3, "n_candidates": 1}, max_repairs=0)
    learner.fit(angle)
    assert calls == []
    check, rep = learner.result_.convergence_check, learner.result_.acceptance
    assert check["source"] == "acceptance" and check["repaired"] is True
    assert check["rounds"] == 0 and "pending" not in check
    assert check["reached"] == rep.convergence_rate and check["n_starts"] == rep.n_random_starts
    assert learner.metadata_["convergence_check"] == check


@pytest.mark.filterwarnings("ignore::dsmotion.errors.FitWarning")
def test_box_check_screened_by_the_adaptive_pair_gives_the_same_model(monkeypatch):
    """The box starts of LMDS's check are screened like SEDS's (``seds.repair._box_reach``):
    when the adaptive pair brings every start home well within the horizon, RK4 is skipped.
    The fit is the same with the screen off (LASA CShape: the demo starts fail, the base is
    refitted, the box check runs twice)."""
    import dsmotion.learners.lmds.learner as lmds_learner
    import dsmotion.learners.seds.repair as seds_repair

    demos = load_lasa("CShape")
    options = {"base_options": {"n_components": 5, "n_candidates": 1}, "max_repairs": 2}
    real_box, real_rk4 = lmds_learner._box_reach, seds_repair.reach_goal
    rk4, checks = [], []

    def rk4_counted(*args, **kwargs):
        rk4.append(1)
        return real_rk4(*args, **kwargs)

    def box_counted(*args, **kwargs):
        before = len(rk4)
        out = real_box(*args, **kwargs)
        checks.append((len(rk4) > before, bool(out[0].all())))
        return out

    monkeypatch.setattr(seds_repair, "reach_goal", rk4_counted)
    monkeypatch.setattr(lmds_learner, "_box_reach", box_counted)
    learner = LMDS(**options)
    screened = learner.fit(demos).to_json()
    assert learner.result_.convergence_check["rounds"] >= 1 and len(checks) >= 2
    # the screen skipped RK4 at least once, and only where every start arrived (where the pair
    # is not sure enough, RK4 decides: which checks those are depends on the last bits of the fit)
    assert any(arrived and not ran for ran, arrived in checks)
    assert all(arrived for ran, arrived in checks if not ran)
    with_screen = list(checks)
    monkeypatch.setattr(seds_repair, "DP_SCREEN", False)
    checks.clear()
    assert LMDS(**options).fit(demos).to_json() == screened
    assert [a for _, a in checks] == [a for _, a in with_screen]
    assert all(ran for ran, _ in checks)
