"""Criterion 1 of the acceptance check with what the data cannot resolve (dsmotion.learners._arrival):
the margin on a measured duration covers its error, the probes about each start find a model slow
on one side of it, and the check rejects both kinds of model while passing them without."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from dsmotion import LinearDS, SpeedLimitedDS
from dsmotion.data import Demonstrations
from dsmotion.data.lasa import lasa_shapes, load_lasa
from dsmotion.learners import _arrival
from dsmotion.learners._arrival import (
    MARGIN_CAP,
    MARGIN_FLOOR,
    NOISE_MARGIN,
    SAMPLE_MARGIN,
    START_RADIUS,
    allowed_durations,
    arrival_margins,
    start_probes,
)
from dsmotion.learners._prepare import data_scale, peak_speed, rest_starts
from dsmotion.learners.acceptance import GOAL_FRACTION, check_acceptance, motion_durations

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_acceptance import reach_demos
from test_durations import reach


def one(t, x) -> Demonstrations:
    return Demonstrations.from_arrays([x], times_list=[t])


# ------------------------------------------------------------------ the margin
def test_the_margin_is_a_floor_two_sample_periods_and_the_noise() -> None:
    t, x, _ = reach(rate=100.0, T=1.5, noise=0.0, d=2, seed=3)
    d = one(t, x)
    D = motion_durations(d)
    m = arrival_margins(d, D)[0]
    # noise-free: the relative noise is the motion's own second differences, tiny at 100 Hz
    assert MARGIN_FLOOR + SAMPLE_MARGIN * 0.01 / D[0] <= m < MARGIN_FLOOR + 0.03
    t30, x30, _ = reach(rate=30.0, T=1.5, noise=0.0, d=2, seed=3)
    d30 = one(t30, x30)
    m30 = arrival_margins(d30, motion_durations(d30))[0]
    assert m30 - m == pytest.approx(SAMPLE_MARGIN * (1 / 30 - 1 / 100) / 1.5, rel=0.2, abs=0.004)
    tn, xn, _ = reach(rate=100.0, T=1.5, noise=0.01, d=2, seed=3)
    dn = one(tn, xn)
    mn = arrival_margins(dn, motion_durations(dn))[0]
    assert mn - m == pytest.approx(NOISE_MARGIN * 0.01, rel=0.25)
    th, xh, _ = reach(rate=100.0, T=1.5, noise=0.06, d=2, seed=3)
    dh = one(th, xh)
    assert arrival_margins(dh, motion_durations(dh))[0] == MARGIN_CAP


def test_the_margin_covers_the_measured_durations_excess() -> None:
    """On minimum-jerk reaches through a via point (30 Hz-1 kHz, rests 0-2 s, noise 0-2 % of the
    extent), the allowed duration D (1 - m) is at most the true one on at least 90 % of them, and
    never more than 6 % above it (the measured D alone: 83 % and 15 %)."""
    ratios = []
    for rate in (30.0, 100.0, 1000.0):
        for rests in ((0.0, 0.0), (0.5, 0.5), (2.0, 0.0), (0.0, 2.0)):
            for noise in (0.0, 0.005, 0.01, 0.02):
                for seed in range(2):
                    t, x, truth = reach(
                        rate=rate, T=1.5, rest0=rests[0], rest1=rests[1], noise=noise, seed=seed
                    )
                    d = one(t, x)
                    D = motion_durations(d)
                    ratios.append(float(allowed_durations(d, D)[0]) / truth)
    r = np.array(ratios)
    assert np.mean(r <= 1.0) >= 0.9, np.sort(r)[-10:]
    assert r.max() <= 1.06, np.sort(r)[-5:]


def test_lasa_margins_are_below_one_percent() -> None:
    worst = 0.0
    for s in lasa_shapes():
        d = load_lasa(s)
        worst = max(worst, float(arrival_margins(d, motion_durations(d)).max()))
    assert MARGIN_FLOOR < worst <= 0.0075


# ------------------------------------------------------------------ the probes
def test_probes_are_two_per_axis_about_each_start() -> None:
    S = np.array([[1.0, 2.0, 3.0], [-1.0, 0.0, 0.5]])
    P, owner = start_probes(S, 0.01)
    assert P.shape == (12, 3) and owner.tolist() == [0] * 6 + [1] * 6
    off = P - S[owner]
    assert np.allclose(np.linalg.norm(off, axis=1), 0.01)
    assert np.allclose(off[:6], np.kron(np.eye(3), [[1.0], [-1.0]]) * 0.01)


class SlowPatch:
    """ẋ = −k x at most 0.9 fast, slowed 10⁴× inside a disc (``radius``) about ``centre``."""

    def __init__(self, k: float, centre, radius: float) -> None:
        self.k, self.centre, self.radius = k, np.asarray(centre, float), radius
        self.goal = np.zeros(2)

    def velocity_batch(self, X):
        X = np.asarray(X, float)
        inside = np.linalg.norm(X - self.centre, axis=1) < self.radius
        V = -self.k * X / np.maximum(1.0, self.k * np.linalg.norm(X, axis=1) / 0.9)[:, None]
        return V * np.where(inside, 1e-4, 1.0)[:, None]

    def velocity(self, x):
        return self.velocity_batch(np.asarray(x, float)[None, :])[0]


def test_a_model_slow_on_one_side_of_a_start_is_rejected() -> None:
    demos = reach_demos(n=2)
    L = data_scale(demos)
    s0 = rest_starts(demos)[0]
    # the disc holds the +y probe of demonstration 0 but neither its start nor its path (from
    # (0.4, 0.3) straight to the goal, away from the disc)
    model = SlowPatch(4.0, s0 + np.array([0.0, START_RADIUS * L]), 0.8 * START_RADIUS * L)
    rep = check_acceptance(model, demos)
    assert not rep.accepted, rep.message()
    assert all(t is not None for t in rep.arrival_times), rep.message()  # from the starts: in time
    assert rep.probe_arrival_times[0] is None and rep.probe_arrival_times[1] is not None
    msg = rep.failures[0]  # (a random start may also land in the disc)
    assert len(rep.failures) == 1 or "random starts" in rep.failures[1], rep.failures
    assert "1 % of the extent from the start of 'demo_0'" in msg and "slow on that side" in msg
    # the same field without the patch passes
    fine = check_acceptance(SlowPatch(4.0, s0, 0.0), demos)
    assert fine.accepted and all(t is not None for t in fine.probe_arrival_times)


def test_eval_integrates_the_probes_and_says_a_model_is_slow_beside_a_start() -> None:
    """``dsmotion.metrics.demo_arrivals`` (``dsmotion eval``) integrates the acceptance check's
    probes: the model that is slow at one probe of demonstration 0 arrives from both starts, and
    eval says so; without the patch every probe arrives, and at the check's times."""
    from dsmotion.metrics import demo_arrivals, disagreement, evaluate

    demos = reach_demos(n=2)
    L = data_scale(demos)
    s0 = rest_starts(demos)[0]
    slow = SlowPatch(4.0, s0 + np.array([0.0, START_RADIUS * L]), 0.8 * START_RADIUS * L)
    arr = demo_arrivals(slow, demos)
    assert arr["rate"] == 1.0 and all(t is not None for t in arr["arrival_times"])
    assert arr["probe_arrival_times"][0] is None and arr["probe_arrival_times"][1] is not None
    assert arr["probe_rate"] == pytest.approx(7 / 8)  # one of the 2 x 2d probes
    assert arr["worst_probe_time_ratio"] == np.inf
    assert arr["probe_radius"] == pytest.approx(START_RADIUS * L)
    res = evaluate(slow, demos, ["demo_arrival_rate", "probe_arrival_time"])
    assert res == {"demo_arrival_rate": 1.0, "probe_arrival_time": np.inf}
    msg = disagreement(res)
    assert msg is not None and "slow on that side of the start" in msg
    fine = SlowPatch(4.0, s0, 0.0)
    arr = demo_arrivals(fine, demos)
    rep = check_acceptance(fine, demos)
    assert arr["probe_rate"] == 1.0 and np.isfinite(arr["worst_probe_time_ratio"])
    # the check's latest probe arrivals, to the adaptive integrator's accuracy (its first step
    # differs: the check's rows share one with the random starts')
    assert arr["probe_arrival_times"] == pytest.approx(rep.probe_arrival_times, rel=1e-3)
    assert disagreement(evaluate(fine, demos, ["demo_arrival_rate", "probe_arrival_time"])) is None


@pytest.mark.parametrize("hz", [30.0, 100.0])
def test_an_arrival_inside_the_margin_is_rejected(hz: float, monkeypatch) -> None:
    """ẋ = −k x arriving at 1.99× the measured duration from the farthest start: accepted without
    the margin, rejected with it (its margin at 30 Hz is 5 %, at 100 Hz 1.8 %)."""
    demos = reach_demos(hz=hz, n=2)
    D = motion_durations(demos)
    L = data_scale(demos)
    r0 = np.linalg.norm(rest_starts(demos), axis=1)
    # arrival from r0 at ln(r0/tol)/k; the probes are at most 1 % of L farther
    k = float(np.max(np.log((r0 + START_RADIUS * L) / (GOAL_FRACTION * L)) / (1.99 * D)))
    model = SpeedLimitedDS(LinearDS(-k * np.eye(2), np.zeros(2)), 1.25 * peak_speed(demos))
    rep = check_acceptance(model, demos)
    assert not rep.accepted and "for the duration's uncertainty" in rep.message()
    monkeypatch.setattr(_arrival, "MARGIN_FLOOR", 0.0)
    monkeypatch.setattr(_arrival, "SAMPLE_MARGIN", 0.0)
    monkeypatch.setattr(_arrival, "NOISE_MARGIN", 0.0)
    rep0 = check_acceptance(model, demos)
    assert rep0.accepted, rep0.message()


#: Cells of benches/random_recordings.py that were SILENT at 7051d58 (accepted without a word, the
#: judge's arrival from a true start 2.00-2.37x the motion duration): the margin and the probes
#: make them keep the promise, a FitWarning naming the allowed time or a model the judge passes.
FORMERLY_SILENT = [
    (1002, "lmds"),  # slow on one side of a start: the probes
    (2003, "seds"),
    (3003, "diffeo"),
    (3007, "diffeo"),
    (3007, "diffeo_refined"),
    (4004, "diffeo"),
    (4009, "seds"),
    (4009, "diffeo"),
    (4011, "seds"),
    (3009, "seds"),  # good at 7051d58; SILENT (2.73x) under the margin without the probes
]


@pytest.mark.timeout(300)
@pytest.mark.parametrize(("seed", "method"), FORMERLY_SILENT)
def test_random_sets_that_were_silent_keep_the_promise(seed: int, method: str) -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benches"))
    import random_recordings
    import unseen_suite

    case, _ = random_recordings.make_set(seed)
    row = unseen_suite.run_cell(method, case, timeout=0)
    assert row["verdict"] != "SILENT", row  # (a shape verdict is the fidelity criterion's)
    if not row["judge"]:
        assert any("for the duration's uncertainty" in w for w in row["fit_warning"]), row
