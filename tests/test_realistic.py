"""The realistic-data suite (issue 10): every learner on the synthetic recordings of
``dsmotion.data.synthetic`` must pass its acceptance check, or warn where the data cannot support
it.

The normal run fits a representative subset of the method × case grid (every method, every
family, every variant at least once; ~1 min on 2 cores); ``DSMOTION_REALISTIC_FULL=1`` runs the
full grid (also ``python benches/realistic_suite.py``, which writes the table of
docs/realistic-data.md).

The ``linear`` baseline ẋ = −k(x − x*) is in the grid: with k taken from the data's time scale it
can meet the arrival and speed criteria, although it fits no shape (the acceptance criteria do not
judge shape; the suite's DTW column in docs/realistic-data.md shows it).

Each cell checks, besides the learner's own verdict (``learner.result_.accepted``), the
independent measurement of :func:`dsmotion.bench.realistic.measure` (own rollouts, own box
samples, durations and peak speed of the noise-free data), so a lenient acceptance check would be
caught too.
"""

from __future__ import annotations

import os
import re

import numpy as np
import pytest

from dsmotion.bench.realistic import SUITE_METHODS, measure, run_cell
from dsmotion.data import load_csv, save_csv
from dsmotion.data.synthetic import (
    SYNTHETIC_CASES,
    case_info,
    data_extent,
    handwriting_demonstrations,
    make_case,
    minimum_jerk_via,
    panda_demonstrations,
    parse_dataset_name,
    reach_demonstrations,
    sim_available,
    synthetic_case_names,
    synthetic_cases,
)
from dsmotion.errors import InvalidInputError, InvalidParameterError

FULL = os.environ.get("DSMOTION_REALISTIC_FULL", "") not in ("", "0")

#: (method, case) cells where the data cannot support the acceptance criteria, with the reason:
#: the learner must then warn (FitWarning) and report ``accepted = False``.  Empty: every cell of
#: the grid is supportable (the issue's envelope: 50 Hz-1 kHz, m or mm, 1-20 demos, noise up to
#: 1 % of the extent, goals a little apart).
CANNOT_SUPPORT: dict[tuple[str, str], str] = {}

#: The normal run: every method on at least two families, every variant (rate, unit, 1 demo,
#: noise, goals, jitter, CSV) at least once.
FAST_CELLS: list[tuple[str, str]] = [
    ("linear", "reach_100hz_m_5_noise1"),
    ("linear", "panda1_100hz_m_1"),
    ("seds", "reach_100hz_m_5_noise1"),
    ("seds", "hand_s_100hz_m_3"),
    ("diffeo", "reach_1khz_mm_5"),
    ("diffeo", "panda2_1khz_m_5_jitter"),
    ("diffeo_refined", "panda1_100hz_m_1"),
    ("diffeo_refined", "hand_hook_100hz_m_3"),
    ("lmds", "reach_100hz_m_5_goals"),
    ("lmds", "hand_w_50hz_mm_3"),
    ("lmds_diffeo", "reach_100hz_mm_1"),
    ("lmds_diffeo", "hand_hook_100hz_m_3"),
]

_ALL_CELLS = [(m, c) for m in SUITE_METHODS for c in SYNTHETIC_CASES]
CELLS = _ALL_CELLS if FULL else FAST_CELLS


def _marks(method: str, case: str) -> list[pytest.MarkDecorator]:
    """A skip for a Panda case without the simulator; a non-strict xfail for a known gap."""
    marks = []
    if SYNTHETIC_CASES[case].needs_sim and not sim_available():
        marks.append(
            pytest.mark.skip(
                reason="Panda cases need mujoco and pinocchio (pip install 'dsmotion[sim]')"
            )
        )
    if (method, case) in KNOWN_GAPS:
        marks.append(pytest.mark.xfail(reason=KNOWN_GAPS[method, case], strict=False))
    return marks


#: Cells of the full grid whose judge and acceptance check disagree on some machines, with the
#: reason (docs/realistic-data.md §3, §7.2): a non-strict xfail, so the full grid reports them
#: and a machine where they pass shows XPASS.
KNOWN_GAPS: dict[tuple[str, str], str] = {
    ("seds", "reach_1khz_m_5_noise01"): "on an AMD EPYC the fit arrives from demo 0 within 2x the "
    "check's minimum-jerk duration (1.413 s) but not within 2x the judge's 1 %-speed duration "
    "(1.323 s); it passes on the Intel Xeon",
}


def _cell_params() -> list[pytest.param]:
    return [pytest.param(m, c, id=f"{m}-{c}", marks=_marks(m, c)) for m, c in CELLS]


# --------------------------------------------------------------------------
# the grid
# --------------------------------------------------------------------------
@pytest.mark.parametrize("method, case", _cell_params())
def test_method_passes_acceptance_or_warns(method: str, case: str) -> None:
    row = run_cell(method, case)
    assert row["error"] is None, (
        f"{method} on {case} raised: {row['error']}\n{row.get('traceback', '')}"
    )
    # a failed check is never silent, and a FitWarning always means a failed check
    assert row["accepted"] is not None, f"{method}: result_.accepted is missing (interfaces §3)"
    assert row["fit_warning"] == (not row["accepted"]), (
        f"{method} on {case}: accepted={row['accepted']} but "
        f"FitWarning issued={row['fit_warning']}; "
        f"warnings: {row['warnings']}"
    )
    if (method, case) in CANNOT_SUPPORT:
        assert not row["accepted"], f"expected a FitWarning ({CANNOT_SUPPORT[(method, case)]})"
        return
    assert row["accepted"], (
        f"{method} on {case} failed its acceptance check: {row['learner_failures']}; "
        f"independent measurement: {row['failures']}"
    )
    assert row["passed"], (
        f"{method} on {case} is accepted by its own check but fails the independent measurement: "
        f"{row['failures']} (arrival ratio {row['arrival_ratio']}, "
        f"final distance {row['final_distance']}, "
        f"peak speed ratio {row['peak_speed_ratio']:.3g})"
    )
    # the curve warning must not fire on clean, non-self-intersecting demonstrations (issue 10)
    assert not any(w.startswith("CurveWarning") for w in row["warnings"]), row["warnings"]


def test_fast_cells_cover_every_method_and_variant() -> None:
    methods = {m for m, _ in FAST_CELLS}
    assert methods == set(SUITE_METHODS)
    cases = [case_info(c) for _, c in FAST_CELLS]
    assert {c.family for c in cases} == {"reach", "panda", "hand"}
    assert {c.units for c in cases} == {"m", "mm"}
    assert {c.rate_hz for c in cases} >= {50.0, 100.0, 1000.0}
    assert {c.n_demos for c in cases} >= {1, 3, 5}
    assert any(c.params.get("noise") for c in cases)
    assert any(c.params.get("goal_spread") for c in cases)
    assert any(c.params.get("joint_noise") for c in cases)
    assert set(CANNOT_SUPPORT) <= set(_ALL_CELLS)


# --------------------------------------------------------------------------
# the judge itself can fail
# --------------------------------------------------------------------------
class _Scaled:
    """ẋ = −k (x − x*): arrives after ln(100)/k."""

    def __init__(self, goal: np.ndarray, k: float) -> None:
        self.goal, self.k, self.dim = np.asarray(goal, dtype=float), k, goal.shape[0]

    def velocity(self, x: np.ndarray) -> np.ndarray:
        return -self.k * (np.asarray(x) - self.goal)

    def velocity_batch(self, X: np.ndarray) -> np.ndarray:
        return -self.k * (np.asarray(X) - self.goal)


def test_measure_fails_slow_and_fast_models() -> None:
    demos = make_case("reach_100hz_m_5")
    slow = measure(_Scaled(demos.goal, 0.5), demos, case="reach_100hz_m_5")
    assert not slow["passed"] and slow["arrival_ratio"] is None and slow["final_distance"] > 0.01
    # fast enough to arrive, but far too fast in the box
    fast = measure(_Scaled(demos.goal, 20.0), demos, case="reach_100hz_m_5")
    assert fast["arrival_ratio"] is not None and fast["arrival_ratio"] < 0.2
    assert fast["peak_speed_ratio"] > 1.5 and not fast["passed"]
    assert any("peak speed" in f for f in fast["failures"])


# --------------------------------------------------------------------------
# the generators
# --------------------------------------------------------------------------
def test_minimum_jerk_via_boundary_conditions_and_via_point() -> None:
    x0, g = np.array([0.0, 1.0, 2.0]), np.array([1.0, -1.0, 0.5])
    via, tv = np.array([[0.7, 0.8, 2.5], [0.9, -0.2, 1.0]]), np.array([0.35, 0.7])
    tau = np.linspace(0, 1, 20001)
    p, dp = minimum_jerk_via(tau, x0, g, via, tv)
    np.testing.assert_allclose(p[0], x0, atol=1e-12)
    np.testing.assert_allclose(p[-1], g, atol=1e-12)
    np.testing.assert_allclose(dp[0], 0, atol=1e-12)
    np.testing.assert_allclose(dp[-1], 0, atol=1e-9)
    for v, t in zip(via, tv):
        np.testing.assert_allclose(minimum_jerk_via([t], x0, g, via, tv)[0][0], v, atol=1e-12)
    # the derivative is the derivative, and the acceleration vanishes at the ends
    np.testing.assert_allclose(np.gradient(p, tau, axis=0)[1:-1], dp[1:-1], atol=1e-6)
    acc = np.gradient(dp, tau, axis=0)
    peak = np.max(np.abs(acc))
    assert np.max(np.abs(acc[:2])) < 2e-3 * peak and np.max(np.abs(acc[-2:])) < 2e-3 * peak
    # without via points: the classic 10τ³ − 15τ⁴ + 6τ⁵
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    np.testing.assert_allclose(
        minimum_jerk_via(tau, x0, g)[0], x0 + s[:, None] * (g - x0), atol=1e-12
    )
    # the jerk integral through the via points is smaller than that of a perturbed path through them
    jerk = np.gradient(acc, tau, axis=0)
    bump = (np.sin(np.pi * tau / tv[0]) ** 4 * (tau < tv[0]))[:, None] * 0.05
    pj = np.gradient(np.gradient(np.gradient(p + bump, tau, axis=0), tau, axis=0), tau, axis=0)
    assert np.sum(jerk[5:-5] ** 2) < np.sum(pj[5:-5] ** 2)


def test_minimum_jerk_via_rejects_bad_via_times() -> None:
    with pytest.raises(InvalidParameterError, match="via_times"):
        minimum_jerk_via([0.5], [0, 0], [1, 1], [[0.5, 0.5]], [1.2])
    with pytest.raises(InvalidParameterError, match="via_points"):
        minimum_jerk_via([0.5], [0, 0], [1, 1], [[0.5, 0.5, 0.5]], [0.5])


@pytest.mark.parametrize("rate", [100.0, 1000.0])
def test_reaches_rest_at_both_ends_at_the_rate(rate: float) -> None:
    d = reach_demonstrations(5, rate_hz=rate, seed=7)
    assert d.n_demos == 5 and d.dim == 3
    for tr in d:
        np.testing.assert_allclose(np.diff(tr.times), 1 / rate, rtol=1e-9)
        speed = np.linalg.norm(tr.velocities, axis=1)
        n_rest = int(0.3 * rate)
        assert np.all(speed[:n_rest] == 0) and np.all(speed[-n_rest:] == 0)
        assert 0.3 < speed.max() < 1.0  # m/s
        np.testing.assert_allclose(tr.positions[-1], [0.55, 0.20, 0.45], atol=1e-12)
        # the via-point bump: the path leaves the straight line by 5-13 cm
        line = tr.positions[-1] - tr.positions[0]
        rel = tr.positions - tr.positions[0]
        off = np.linalg.norm(rel - np.outer(rel @ line / (line @ line), line), axis=1)
        assert 0.05 < off.max() < 0.13


def test_millimetre_cases_are_the_metre_cases_times_1000() -> None:
    for m, mm in (("reach_1khz_m_5", "reach_1khz_mm_5"), ("reach_100hz_m_5", "reach_100hz_mm_5")):
        a, b = make_case(m), make_case(mm)
        for ta, tb in zip(a, b):
            np.testing.assert_array_equal(ta.times, tb.times)
            np.testing.assert_allclose(tb.positions, 1000 * ta.positions, rtol=1e-15)
            np.testing.assert_allclose(tb.velocities, 1000 * ta.velocities, rtol=1e-15)


def test_noise_and_goal_spread_have_the_stated_size() -> None:
    clean = reach_demonstrations(5, rate_hz=100.0, seed=3)
    noisy = reach_demonstrations(5, rate_hz=100.0, seed=3, noise=0.01)
    res = np.vstack([a.positions - b.positions for a, b in zip(noisy, clean)])
    np.testing.assert_allclose(res.std(), 0.01 * data_extent(clean), rtol=0.05)
    spread = reach_demonstrations(5, rate_hz=100.0, seed=4, goal_spread=0.005)
    ends = spread.ends()
    off = np.linalg.norm(ends - np.array([0.55, 0.20, 0.45]), axis=1)
    assert np.all(off <= 0.005 * 0.7 + 1e-12) and np.all(off >= 0.0025 * 0.7 - 1e-12)


def test_cases_are_deterministic_and_named() -> None:
    for name in ("reach_100hz_m_5_noise1", "hand_w_50hz_mm_3"):
        a = SYNTHETIC_CASES[name].build()
        b = SYNTHETIC_CASES[name].build()
        for ta, tb in zip(a, b):
            np.testing.assert_array_equal(ta.positions, tb.positions)
            np.testing.assert_array_equal(ta.velocities, tb.velocities)
    names = synthetic_case_names(include_sim=True)
    assert names == list(SYNTHETIC_CASES) and len(names) == len(set(names))
    for n in names:
        spec = case_info(n)
        assert f"_{spec.units}_" in n and spec.n_demos == int(
            re.search(r"_(\d+)(?:_|$)", n).group(1)
        )
        assert ("1khz" in n) == (spec.rate_hz == 1000.0)
    assert parse_dataset_name("synthetic:reach_1khz_m_5") == "reach_1khz_m_5"
    assert parse_dataset_name("Angle") is None
    with pytest.raises(InvalidInputError, match="unknown synthetic case"):
        make_case("synthetic:nope")
    got = synthetic_cases("reach_100hz_m_5, synthetic:hand_s_100hz_m_3")
    assert list(got) == ["reach_100hz_m_5", "hand_s_100hz_m_3"]


def test_handwriting_goes_through_the_csv_format(tmp_path) -> None:
    d = handwriting_demonstrations("s", csv_folder=tmp_path)
    path = tmp_path / "hand_s.csv"
    text = path.read_text().splitlines()
    assert text[0].startswith("# goal:") and text[1] == "demo,t,x1,x2"
    again = load_csv(path)
    for a, b in zip(d, again):
        np.testing.assert_array_equal(a.positions, b.positions)
    # at rest at both ends (estimated velocities), and the goal of the file
    for tr in d:
        speed = np.linalg.norm(tr.velocities, axis=1)
        assert speed[:20].max() < 1e-6 * speed.max() and speed[-20:].max() < 1e-6 * speed.max()
    np.testing.assert_allclose(d.goal, [0.0, 0.0])
    save_csv(d, tmp_path / "again.csv")  # a user's save of the loaded set works too
    assert load_csv(tmp_path / "again.csv").n_demos == 3


@pytest.mark.skipif(not sim_available(), reason="needs mujoco and pinocchio")
def test_panda_cases_are_recorded_joint_angles_through_forward_kinematics() -> None:
    from dsmotion.robot.demos import PATTERNS

    d1k = make_case("panda1_1khz_m_5")
    d100 = make_case("panda1_100hz_m_1")
    for tr in d1k:
        np.testing.assert_allclose(np.diff(tr.times), 1e-3, rtol=1e-6)
        speed = np.linalg.norm(tr.velocities, axis=1)
        assert np.all(speed[50:350] < 1e-6)  # the 0.4 s rest before the teacher starts is kept
        assert np.all(speed[-200:] < 5e-3)  # the hold at the goal is kept
        np.testing.assert_allclose(tr.positions[-1], PATTERNS[1].goal, atol=2e-3)
    np.testing.assert_allclose(np.diff(d100[0].times), 1e-2, rtol=1e-6)
    np.testing.assert_allclose(d100[0].positions, d1k[0].positions[::10], atol=1e-12)
    jit = make_case("panda2_1khz_m_5_jitter")
    clean = panda_demonstrations(2, 5, rate_hz=1000.0)
    dev = np.abs(jit[0].positions - clean[0].positions).max()
    assert 5e-6 < dev < 2e-4  # 2e-5 rad of encoder noise: tens of micrometres at the TCP
    mm = make_case("panda3_100hz_mm_5")
    m = panda_demonstrations(3, 5, rate_hz=100.0)
    np.testing.assert_allclose(mm[0].positions, 1000 * m[0].positions, rtol=1e-14)
