"""The learners on recordings the realistic suite does not cover (``benches/unseen_cases.py``),
judged independently of the package's acceptance check (``benches/unseen_suite.py``).

A cell passes when the fit is accepted and the independent judge passes (arrival from the true
starts within 2× the motion duration, 16 random starts of the padded 1.5× box arriving within
5×, finite speeds at most 1.5× the true peak, the goal an equilibrium, DTW per point at most
10 % of the extent), or when the learner says it cannot (a ``FitWarning`` or a typed error); it
fails on a silent failure: an accepted model the judge rejects or whose shape is off without a
``CurveWarning`` saying why, or an untyped exception, a panic, a timeout.  Inputs a learner must refuse (``expect == "error"``) fail when accepted.

The normal run fits the subset :data:`FAST` (20-30 s here); ``DSMOTION_UNSEEN_FULL=1``
fits every case with every learner.  Cells in :data:`SHAPE_WARNED` were silent bad shapes (accepted, no
warning, DTW per point 11-16 % of the extent) until the acceptance check measured fidelity: each
must now get the check's ``ShapeWarning`` (verdict ``poor-shape-warned``).  A ShapeWarning on a
shape the judge finds good (``shape-warned-ok``, a false alarm) fails.  The judge itself is
tested on fields whose verdict is known (:func:`test_judge_*`).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benches"))

import unseen_cases
import unseen_suite

from dsmotion.data import Demonstrations
from dsmotion.errors import DemonstrationError

FULL = os.environ.get("DSMOTION_UNSEEN_FULL") == "1"
LEARNERS = ["seds", "diffeo", "diffeo_refined", "lmds", "lmds_diffeo"]

#: The normal run: every case at least once, the cheap learners on most.
FAST = [
    ("pick_place_3d", "seds"),
    ("line_3d", "diffeo"),
    ("overshoot_2d", "diffeo"),
    ("spiral_2d", "seds"),
    ("spiral_2d", "diffeo"),
    ("spiral_2d", "diffeo_refined"),
    ("spike_5cm", "diffeo"),
    ("spike_5cm", "diffeo_refined"),
    ("epoch_timestamps", "diffeo"),
    ("long_60s", "diffeo"),
    ("mixed_durations", "lmds"),
    ("s_planar_3d", "diffeo"),
    ("short_0p2s_100hz", "diffeo_refined"),
    ("mixed_durations", "diffeo"),
    ("jitter_times", "diffeo"),
    ("duplicate_sample", "seds"),
    ("frozen_samples", "diffeo"),
    ("pause_middle", "diffeo"),
    ("goals_8mm", "diffeo"),
    ("offset_1e3m", "diffeo"),
    ("offset_1e6m_2d", "diffeo"),
    ("tiny_1e-3", "diffeo"),
    ("int_pixels", "diffeo"),
    ("ragged_list", "diffeo"),
    ("noise_tiny", "diffeo"),
    ("noise_heavy_spike", "diffeo"),
    ("spike_5cm", "lmds_diffeo"),
    ("noise_2p5mm", "seds"),
    ("epoch_timestamps", "diffeo_refined"),
    ("truncated_moving_end", "diffeo"),
    ("velocities_given", "diffeo"),
    ("d1_both_sides", "diffeo"),
    ("d4", "diffeo"),
    ("transposed", "diffeo"),
    # the second batch (session 8)
    ("helix_3d", "lmds_diffeo"),
    ("four_sides_2d", "diffeo"),
    ("gap_0p4s", "diffeo"),
    ("float32", "seds"),
    ("quantized_0p1mm_1khz", "diffeo"),
    ("nan_dropout", "diffeo"),
    ("many_12", "diffeo"),
    ("start_near_goal", "diffeo"),
    ("hesitant_start", "diffeo"),
    ("rate_10hz", "diffeo"),
    ("long_1khz_20s", "diffeo"),
    ("identical_x3", "diffeo"),
    ("near_planar_1e-7", "seds"),
    ("depth_noise_1mm", "diffeo"),
    ("rest_5s_start", "lmds_diffeo"),
    ("time_reversed", "diffeo"),
    ("fast_2mps", "diffeo"),
    ("one_demo_hook_2d", "diffeo"),
    ("opposite_3d", "diffeo"),
    ("tremor_6hz_2mm", "diffeo"),
    ("corner_2d", "diffeo"),
    ("one_reversed", "diffeo"),
    ("mm_units", "diffeo"),
    ("ms_times", "diffeo_refined"),
    ("rest_drift_4mm", "diffeo"),
    ("settle_tail", "diffeo"),
    ("occlusion_zeros", "seds"),
    ("occlusion_hold", "lmds_diffeo"),
    ("vel_in_mm", "seds"),
    ("vel_negated", "seds"),
    ("vel_per_ms", "lmds"),
    ("vel_lag_50ms", "diffeo"),
    ("double_reach", "seds"),
    ("mixed_units", "diffeo"),
    ("partial_demo", "diffeo_refined"),
    # the tenth session's
    ("ns_times", "seds"),
    ("ns_times", "lmds_diffeo"),
    ("joints_7d", "diffeo_refined"),
    ("closed_loop", "diffeo"),
    ("ringing_end", "diffeo_refined"),
    ("slow_insertion", "diffeo"),
    ("retreat_after_grasp", "diffeo"),
    ("many_40_2d", "diffeo"),
    ("home_pose_3d", "diffeo"),
    # the eleventh session's
    ("datetime64_times", "seds"),
    ("datetime64_times", "diffeo"),
    ("minutes_times", "diffeo_refined"),
    ("bursty_times", "diffeo"),
    ("quat_flip", "seds"),
    ("obstacle_sides", "diffeo"),
    ("arc_270_3d", "lmds_diffeo"),
    ("crossing_2d", "diffeo"),
    ("zigzag_2d", "diffeo_refined"),
    ("goal_given", "diffeo"),
    ("rates_30_1000", "lmds_diffeo"),
    ("six_samples", "diffeo"),
    ("pose_6d", "diffeo_refined"),
    ("fine_1cm", "diffeo"),
    ("noise_1mm_1khz", "seds"),
    ("many_100_3d", "diffeo"),
]

#: Cases with a stop on the way, or demonstrations that start together and part: fitted with a
#: DemonstrationWarning that names it.
DATA_WARNED = {
    "pause_middle",
    "slow_insertion",
    "retreat_after_grasp",
    "home_pose_3d",
    "obstacle_sides",
}

#: The silent bad shapes of the previous audit: the fidelity criterion must warn on each.
SHAPE_WARNED: dict[tuple[str, str], str] = {
    ("spiral_2d", "diffeo"): "accepted, no warning; cuts the 1.5 turns short (DTW/pt 14 % of "
    "the extent, arrival 0.5x the motion duration)",
    ("spiral_2d", "diffeo_refined"): "accepted, no warning; DTW/pt 14 % of the extent",
    ("long_60s", "diffeo"): "accepted, no warning; 60 s demos: DTW/pt 16 % of the extent",
    # (mixed_durations × lmds, 0.6/2/6 s demos at DTW/pt 12 %, is `good` since the demo-start
    # checks also integrate from the points 1 % about each start: dsmotion.learners._arrival)
    # Heuristic diffeo on 3-D reaches from starts in different directions (the same reaches
    # without the spike: 11.3 % / 13.6 %; the epoch timestamps give the result of times from 0).
    ("spike_5cm", "diffeo"): "accepted, no warning; DTW/pt 11.8 % of the extent",
    ("spike_5cm", "diffeo_refined"): "accepted, no warning; DTW/pt 13.1 % of the extent",
    ("epoch_timestamps", "diffeo"): "accepted, no warning; DTW/pt 11.2 % of the extent",
}

#: Verdicts that keep the promise: reproduced, or the user was told (FitWarning, a ShapeWarning
#: or a CurveWarning saying why the shape is not followed, a typed error).
OK = {
    "good",
    "warned",
    "warned-ok",
    "poor-shape-warned",
    "typed-error",
    "refused",
    "borderline-shape",
}


def _row(dtw: float, fidelity: float, warned: bool) -> dict:
    shape_ok = dtw <= unseen_suite.SHAPE_LIMIT
    return {
        "expect": "fit",
        "fit_warning": [],
        "judge": True,
        "shape_ok": shape_ok,
        "shape_warning": ["ShapeWarning"] if warned else [],
        "other_warnings": [],
        "fidelity": [0.01, fidelity],
        "dtw_per_pt": dtw,
    }


def test_borderline_band_is_narrow() -> None:
    """Only a silent shape just past the judge's limit with a fidelity just under the check's
    threshold (or a warning just over it on a shape just under the limit) is borderline; one
    clearly outside either limit keeps its verdict."""
    c = unseen_suite.classify
    assert c(_row(0.116, 0.163, False)) == "borderline-shape"  # pick_place_3d/seds on an EPYC
    assert c(_row(0.13, 0.163, False)) == "poor-shape"
    assert c(_row(0.116, 0.12, False)) == "poor-shape"
    assert c(_row(0.09, 0.19, True)) == "borderline-shape"
    assert c(_row(0.05, 0.19, True)) == "shape-warned-ok"
    assert c(_row(0.09, 0.25, True)) == "shape-warned-ok"
    assert c(_row(0.05, 0.10, False)) == "good"
    assert c(_row(0.15, 0.30, True)) == "poor-shape-warned"


#: Cells of the full grid with a silent shape just outside the borderline band, with the reason
#: (docs/realistic-data.md §7.2): a non-strict xfail, so the full grid reports them.
KNOWN_GAPS: dict[tuple[str, str], str] = {
    ("float32", "diffeo"): "the heuristic chain's shape at DTW/pt 10.8 % with fidelity 0.148 "
    "(the same in float64), just outside the borderline band",
    ("many_40_2d", "seds"): "from one true start it arrives at 2.0009x the motion duration "
    "(the limit 2x); its own check, from the recorded start with the measured duration, passed",
    # Moderate shapes (docs/realistic-data.md §7.5): the judge's DTW/pt 10.5-12.7 % of the
    # extent, the fidelity 0.13-0.16 under its threshold 0.175 (as on 23 LASA fits, §7.1).
    ("rates_30_1000", "diffeo"): "judge DTW/pt 12.7 %, fidelity 0.161",
    ("pose_6d", "diffeo"): "judge DTW/pt 10.5 %, fidelity 0.143",
    ("fine_1cm", "seds"): "judge DTW/pt 10.7 %, fidelity 0.127",
    ("fine_1cm", "lmds"): "judge DTW/pt 12.5 %, fidelity 0.150",
    ("fine_1cm", "lmds_diffeo"): "judge DTW/pt 10.9 %, fidelity 0.137",
    ("many_100_3d", "lmds_diffeo"): "from one true start it arrives at 2.008x the motion "
    "duration (the limit 2x; the durations measure 0.984-1.121 of the truth); its own check "
    "passed",
}


def _cells() -> list:
    cells = [(c, m) for c in unseen_cases.case_names() for m in LEARNERS] if FULL else list(FAST)
    return [
        pytest.param(
            c,
            m,
            id=f"{c}-{m}",
            marks=[pytest.mark.xfail(reason=KNOWN_GAPS[c, m], strict=False)]
            if (c, m) in KNOWN_GAPS
            else [],
        )
        for c, m in cells
    ]


@pytest.mark.timeout(240)
@pytest.mark.parametrize(("case", "method"), _cells())
def test_cell(case: str, method: str) -> None:
    row = unseen_suite.run_cell(method, unseen_cases.make(case), timeout=0)  # pytest-timeout
    note = row.get("error") or "; ".join(row.get("fails", []))
    assert row["verdict"] in OK, f"{case}/{method}: {row['verdict']}: {note} ({row})"
    if (case, method) in SHAPE_WARNED:
        assert row["verdict"] == "poor-shape-warned", (SHAPE_WARNED[case, method], row)
        msg = row["shape_warning"][0]
        assert "does not follow" in msg and "fidelity threshold" in msg, msg
    if row.get("shape_warning"):  # it names the figure, the threshold and what to try
        text = row["shape_warning"][0]
        assert any(ch.isdigit() for ch in text) and "try" in text, text
    if row["verdict"].startswith("warned"):
        # A FitWarning must state numbers.
        assert any(ch.isdigit() for ch in row["fit_warning"][0]), row["fit_warning"]
    if row["verdict"] in ("typed-error", "refused"):
        assert len(row["error"]) > 30, row["error"]
    stop = [w for w in row.get("other_warnings", []) if w.startswith("DemonstrationWarning")]
    assert bool(stop) == (case in DATA_WARNED and "error" not in row), row.get("other_warnings")


def test_fast_covers_every_case() -> None:
    assert {c for c, _ in FAST} == set(unseen_cases.case_names()) - {"loop_2d"}
    assert set(SHAPE_WARNED) <= set(FAST)
    assert set(SHAPE_WARNED) <= {(c, m) for c in unseen_cases.case_names() for m in LEARNERS}


# --- the judge on fields with a known verdict -------------------------------------------------


class _Field:
    """A Python field with the ``velocity_batch`` the judge uses."""

    def __init__(self, f):
        self.f = f

    def velocity_batch(self, X):
        return self.f(np.asarray(X, dtype=float))


def _capped(goal, k, vmax):
    def f(X):
        V = -k * (X - goal)
        s = np.linalg.norm(V, axis=1, keepdims=True)
        return V * np.minimum(1.0, vmax / np.maximum(s, 1e-300))

    return _Field(f)


def test_judge_passes_an_exact_field() -> None:
    case = unseen_cases.make("line_3d")  # straight lines: a capped linear field is exact
    r = unseen_suite.judge(_capped(case.goal, 5.0, 1.2 * case.peak), case)
    assert r["judge"] and r["shape_ok"], r
    assert r["dtw_per_pt"] < 0.02


def test_judge_fails_a_wrong_goal() -> None:
    case = unseen_cases.make("line_3d")
    r = unseen_suite.judge(_capped(case.goal + 0.05 * case.extent, 5.0, case.peak), case)
    assert not r["judge"]
    assert any("arrival" in f for f in r["fails"]), r["fails"]
    assert any("random starts" in f for f in r["fails"]), r["fails"]


def test_judge_fails_a_slow_field() -> None:
    case = unseen_cases.make("line_3d")
    r = unseen_suite.judge(_capped(case.goal, 0.5, case.peak), case)  # ln(100)/0.5 = 9 s
    assert not r["judge"] and any("arrival" in f for f in r["fails"]), r


def test_judge_fails_a_fast_field() -> None:
    case = unseen_cases.make("line_3d")
    r = unseen_suite.judge(_capped(case.goal, 5.0, 3.0 * case.peak), case)
    assert not r["judge"] and any("speed" in f for f in r["fails"]), r


def test_judge_fails_a_field_moving_at_the_goal() -> None:
    case = unseen_cases.make("line_3d")
    base = _capped(case.goal, 5.0, case.peak)
    drift = np.full(case.dim, 1e-3 * case.peak)
    r = unseen_suite.judge(_Field(lambda X: base.f(X) + drift), case)
    assert not r["judge"] and any("at the goal" in f for f in r["fails"]), r


def test_judge_fails_a_non_finite_field() -> None:
    case = unseen_cases.make("line_3d")
    base = _capped(case.goal, 5.0, case.peak)

    def f(X):
        V = base.f(X)
        V[X[:, 0] > case.goal[0] + 0.5 * case.extent] = np.nan
        return V

    r = unseen_suite.judge(_Field(f), case)
    assert not r["finite"] and not r["judge"], r


def test_judge_flags_a_shape_it_does_not_follow() -> None:
    case = unseen_cases.make("pick_place_3d")  # the lift: a straight line misses it
    r = unseen_suite.judge(_capped(case.goal, 5.0, case.peak), case)
    assert r["judge"] and not r["shape_ok"], r
    assert unseen_suite.classify({**r, "expect": "fit", "fit_warning": []}) == "poor-shape"


def test_classify() -> None:
    row = {"expect": "fit", "fit_warning": [], "judge": False, "shape_ok": True}
    assert unseen_suite.classify(row) == "SILENT"
    assert unseen_suite.classify({**row, "fit_warning": ["x 1.5"]}) == "warned"
    assert unseen_suite.classify({**row, "judge": True}) == "good"
    assert unseen_suite.classify({**row, "judge": True, "expect": "error"}) == "SILENT"
    poor = {**row, "judge": True, "shape_ok": False}
    assert unseen_suite.classify(poor) == "poor-shape"
    told = {**poor, "other_warnings": ["CurveWarning: the mean demonstration self-intersects"]}
    assert unseen_suite.classify(told) == "poor-shape-warned"
    shape = ["SEDS: the model does not follow the demonstrations' shape: ... 0.2 ..."]
    assert unseen_suite.classify({**poor, "shape_warning": shape}) == "poor-shape-warned"
    good = {**row, "judge": True}
    assert unseen_suite.classify({**good, "shape_warning": shape}) == "shape-warned-ok"
    # a ShapeWarning is not a FitWarning of the safety criteria: the judge's failure is SILENT
    assert unseen_suite.classify({**row, "shape_warning": shape}) == "SILENT"


# --- the generators ---------------------------------------------------------------------------


def test_generators_make_what_they_say() -> None:
    c = unseen_cases.make("int_pixels")
    assert all(a.dtype == np.int64 for a in c.data)
    c = unseen_cases.make("jitter_times")
    for t in c.fit_kwargs["t"]:
        dt = np.diff(t)
        assert dt.min() > 0 and dt.max() / dt.min() > 2  # non-uniform, nothing duplicated
    c = unseen_cases.make("duplicate_sample")
    assert np.any(np.diff(c.fit_kwargs["t"][1]) == 0)
    c = unseen_cases.make("s_planar_3d")
    z = np.concatenate([x[:, 2] for _, x in c.truth])
    assert np.ptp(z) == 0.0
    c = unseen_cases.make("line_3d")
    X = np.concatenate([x for _, x in c.truth]) - c.goal
    assert np.linalg.svd(X, compute_uv=False)[1] < 1e-9 * c.extent
    c = unseen_cases.make("overshoot_2d")
    for _, x in c.truth:
        dist = np.linalg.norm(x - c.goal, axis=1)
        k = int(np.argmin(dist[: len(dist) // 2 + 40]))
        assert dist[k] < 0.1 * c.extent and dist[k:].max() > 1.5 * dist[k]  # non-monotone
    c = unseen_cases.make("short_0p2s_100hz")
    assert all(len(t) == 21 for t, _ in c.truth)
    c = unseen_cases.make("long_60s")
    assert max(t[-1] for t, _ in c.truth) >= 60.0
    assert isinstance(unseen_cases.make("pause_middle").data, Demonstrations)


def test_duplicate_timestamp_is_refused_with_its_position() -> None:
    c = unseen_cases.make("duplicate_sample")
    with pytest.raises(DemonstrationError, match=r"strictly increasing.*t\[50\]"):
        Demonstrations.from_arrays(c.data, times_list=c.fit_kwargs["t"])


def test_transposed_positions_are_refused() -> None:
    x = unseen_cases.make("transposed").truth[0][1]  # (211, 3)
    with pytest.raises(DemonstrationError, match=r"fewer samples than dimensions.*positions\.T"):
        Demonstrations.from_arrays([x.T], dt=0.01)
    assert Demonstrations.from_arrays([x], dt=0.01).dim == 3
    assert Demonstrations.from_arrays([x[:3]], dt=0.01).dim == 3  # T == d is a valid set
