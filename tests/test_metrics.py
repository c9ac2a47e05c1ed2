"""Tests of dsmotion.metrics on hand-computed cases, with tiny pure-NumPy models."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import dsmotion as dm
from dsmotion.data import Demonstrations, Trajectory, load_lasa
from dsmotion.errors import InvalidInputError
from dsmotion.metrics import (
    ARRIVAL_NAMES,
    METRIC_NAMES,
    convergence_rate,
    cosine_similarity,
    cumulative_error,
    cumulative_error_per_demo,
    demo_arrivals,
    disagreement,
    dtw_distance,
    dtw_to_demos,
    endpoint_error,
    evaluate,
    reproduce,
    seds_error,
    similarity_from_error,
    swept_area,
    swept_error_area,
    velocity_rmse,
)
from tests.fields import Constant, Linear


class Scaled:
    """f(x) = k · (−x): the exponential demo's velocity field times k."""

    def __init__(self, k):
        self.k = float(k)

    def velocity(self, x):
        return -self.k * x

    def velocity_batch(self, X):
        return -self.k * X


STABLE = Linear(-np.eye(2))
UNSTABLE = Linear(np.eye(2))


def line_demos(n_points=11, start=(4.0, 3.0)):
    """One straight-line demonstration from ``start`` to the origin, uniform steps."""
    a = np.asarray(start, dtype=float)
    s = np.linspace(0.0, 1.0, n_points)
    P = (1.0 - s)[:, None] * a[None, :]
    t = np.linspace(0.0, 1.0, n_points)
    V = np.tile(-a, (n_points, 1))
    return Demonstrations([Trajectory(t, P, V, "line")], goal=[0.0, 0.0])


def exp_demos(starts=((2.0, 1.0), (-1.0, 3.0)), T=2.0, n=201):
    """Exact solutions of ẋ = −x: x(t) = x0 e^{−t}, ẋ = −x."""
    t = np.linspace(0.0, T, n)
    trajs = []
    for i, x0 in enumerate(starts):
        P = np.asarray(x0)[None, :] * np.exp(-t)[:, None]
        trajs.append(Trajectory(t, P, -P, f"exp{i}"))
    return Demonstrations(trajs, goal=[0.0, 0.0], goal_tolerance=np.inf)


# ---------------------------------------------------------------- Algorithm 2
def test_cosine_similarity_straight_line_is_one():
    assert cosine_similarity(STABLE, line_demos()) == pytest.approx(1.0, abs=1e-14)


def test_cosine_similarity_backwards_is_zero():
    assert cosine_similarity(UNSTABLE, line_demos()) == pytest.approx(0.0, abs=1e-14)


def test_cosine_similarity_orthogonal_is_half():
    rot = Linear([[0.0, -1.0], [1.0, 0.0]])  # f(x) ⟂ x, and the steps are along −x
    assert cosine_similarity(rot, line_demos()) == pytest.approx(0.5, abs=1e-14)


def test_cosine_similarity_skips_zero_steps_and_zero_velocities():
    t = np.arange(4.0)
    P = np.array([[2.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 0.0]])  # step 1->2 has zero length
    demos = Demonstrations([Trajectory(t, P, np.zeros_like(P), "d")], goal=[0, 0])
    # f = −x: steps 0 and 2 are kept, both cos = 1; step 1 (zero length) skipped.
    assert cosine_similarity(STABLE, demos) == pytest.approx(1.0)
    # A model that is zero at (2, 0) leaves only step 2 (cos = −1 for f = +x there).

    class ZeroAtStart:
        def velocity(self, x):
            return self.velocity_batch(x[None])[0]

        def velocity_batch(self, X):
            F = X.copy()
            F[np.all(X == [2.0, 0.0], axis=1)] = 0.0
            return F

    assert cosine_similarity(ZeroAtStart(), demos) == pytest.approx(0.0)


def test_cosine_similarity_three_points_by_hand():
    # p1=(0,0), p2=(1,0), p3=(1,1); f ≡ (1,1): cos = 1/√2 at both steps.
    t = np.arange(3.0)
    P = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    demos = Demonstrations([Trajectory(t, P, np.zeros_like(P), "d")], goal=[1.0, 1.0])
    expected = (1.0 / math.sqrt(2.0) + 1.0) / 2.0
    assert cosine_similarity(Constant([1.0, 1.0]), demos) == pytest.approx(expected, rel=1e-14)


# ---------------------------------------------------------------- Algorithm 1
def test_cumulative_error_straight_line_is_zero():
    # f = −x points along the line, so stepping the demo's step lengths lands on its points.
    assert cumulative_error(STABLE, line_demos()) == pytest.approx(0.0, abs=1e-12)


def test_cumulative_error_three_points_by_hand():
    # p1=(0,0), p2=(1,0), p3=(1,1); f ≡ (1,1), unit direction u = (1,1)/√2; both steps have length 1.
    #   x1 = u,      ‖x1 − p2‖ = √((1 − 1/√2)² + 1/2) = √(2 − √2)
    #   x2 = 2u,     ‖x2 − p3‖ = √2 (√2 − 1)         = 2 − √2
    t = np.arange(3.0)
    P = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    demos = Demonstrations([Trajectory(t, P, np.zeros_like(P), "d")], goal=[1.0, 1.0])
    expected = math.sqrt(2.0 - math.sqrt(2.0)) + 2.0 - math.sqrt(2.0)
    assert cumulative_error(Constant([1.0, 1.0]), demos) == pytest.approx(expected, rel=1e-14)
    # The step lengths, not the times, matter: the same path sampled at other times gives the same error.
    demos2 = Demonstrations(
        [Trajectory([0.0, 0.1, 5.0], P, np.zeros_like(P), "d")], goal=[1.0, 1.0]
    )
    assert cumulative_error(Constant([1.0, 1.0]), demos2) == pytest.approx(expected, rel=1e-14)


def test_cumulative_error_sums_demos_of_different_lengths():
    t3 = np.arange(3.0)
    P3 = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    P2 = np.array([[0.0, 1.0], [1.0, 1.0]])  # along (1,0); f ≡ (1,0) follows it exactly
    demos = Demonstrations(
        [
            Trajectory(t3, P3, np.zeros_like(P3), "a"),
            Trajectory(t3[:2], P2, np.zeros_like(P2), "b"),
        ],
        goal=[1.0, 1.0],
    )
    per = cumulative_error_per_demo(Constant([1.0, 0.0]), demos)
    # demo a: x1 = (1,0) → 0; x2 = (2,0) → ‖(1,−1)‖ = √2.  demo b: 0.
    np.testing.assert_allclose(per, [math.sqrt(2.0), 0.0], atol=1e-14)
    assert cumulative_error(Constant([1.0, 0.0]), demos) == pytest.approx(math.sqrt(2.0))


def test_similarity_from_error():
    assert similarity_from_error(0.0) == 100.0
    assert similarity_from_error(1.0) == 50.0
    assert similarity_from_error(74.59) == pytest.approx(1.32, abs=5e-3)  # thesis Tables 5.1 -> 5.2
    np.testing.assert_allclose(similarity_from_error([0.0, 3.0]), [100.0, 25.0])
    with pytest.raises(InvalidInputError, match="err must be >= 0"):
        similarity_from_error(-1.0)


# ---------------------------------------------------------------- SEDS error
def test_seds_error_perfect_model_is_zero():
    assert seds_error(STABLE, exp_demos()) == pytest.approx(0.0, abs=1e-10)


def test_seds_error_hand_computed_cases():
    demos = exp_demos()
    # f = 2ẋ: direction term 0, magnitude ‖ẋ‖²/‖ẋ‖² = 1 → √q
    assert seds_error(Scaled(2.0), demos) == pytest.approx(math.sqrt(0.4), rel=1e-9)
    # f = −ẋ: direction (1 − (−1))² = 4, magnitude ‖2ẋ‖²/‖ẋ‖² = 4 → √(0.6·4 + 0.4·4) = 2
    assert seds_error(Scaled(-1.0), demos) == pytest.approx(2.0, rel=1e-9)
    assert seds_error(Scaled(-1.0), demos, r=1.0, q=0.0) == pytest.approx(2.0, rel=1e-9)


def test_seds_error_skips_zero_demo_velocity():
    base = exp_demos(starts=((2.0, 1.0),))
    tr = base[0]
    V = np.array(tr.velocities)
    V[-1] = 0.0  # LASA-style final sample
    demos = Demonstrations(
        [Trajectory(tr.times, tr.positions, V, "z")], goal=[0, 0], goal_tolerance=np.inf
    )
    assert seds_error(STABLE, demos) == pytest.approx(0.0, abs=1e-10)


# ---------------------------------------------------------------- swept error area
def test_swept_area_parallel_lines_is_rectangle():
    s = np.linspace(0.0, 3.0, 7)
    A = np.column_stack([s, np.zeros_like(s)])
    B = np.column_stack([s, np.full_like(s, 2.0)])
    assert swept_area(A, B) == pytest.approx(6.0, rel=1e-14)  # 3 × 2
    assert swept_area(B, A) == pytest.approx(6.0, rel=1e-14)
    # The same rectangle in 3-D (two triangles per quadrilateral), tilted out of the axes.
    A3 = np.column_stack([s, np.zeros_like(s), s])
    B3 = np.column_stack([s, np.full_like(s, 2.0), s])
    assert swept_area(A3, B3) == pytest.approx(3.0 * math.sqrt(2.0) * 2.0, rel=1e-14)


def test_swept_error_area_through_a_model():
    # Demo along the x-axis at unit speed; model f ≡ (1, c) drifts up linearly:
    # reproduction (t, c t), so the swept area is the triangle ½ · 1 · c.
    c = 0.5
    t = np.linspace(0.0, 1.0, 21)
    P = np.column_stack([t, np.zeros_like(t)])
    demos = Demonstrations([Trajectory(t, P, np.tile([1.0, 0.0], (21, 1)), "x")], goal=[1.0, 0.0])
    assert swept_error_area(Constant([1.0, c]), demos) == pytest.approx(0.5 * c, rel=1e-12)
    assert swept_error_area(Constant([1.0, 0.0]), demos) == pytest.approx(0.0, abs=1e-14)


def test_swept_error_area_of_exact_model_is_small():
    # RK4 at the demo's own steps reproduces x0 e^{−t} to ~1e-9.
    assert swept_error_area(STABLE, exp_demos()) < 1e-7


# ---------------------------------------------------------------- vRMSE
def test_velocity_rmse():
    demos = exp_demos()
    assert velocity_rmse(STABLE, demos) == pytest.approx(0.0, abs=1e-14)

    class Offset:
        def velocity(self, x):
            return -x + np.array([3.0, 4.0])

        def velocity_batch(self, X):
            return -X + np.array([3.0, 4.0])

    assert velocity_rmse(Offset(), demos) == pytest.approx(5.0, rel=1e-12)


# ---------------------------------------------------------------- DTW
def test_dtw_hand_computed():
    # a = (0, 1, 2), b = (0, 2): cost |a_i − b_j| = [[0, 2], [1, 1], [2, 0]];
    # D = [[0, 2], [1, 1], [3, 1]] → 1.
    assert dtw_distance([0.0, 1.0, 2.0], [0.0, 2.0]) == pytest.approx(1.0)
    assert dtw_distance([0.0, 0.0, 0.0], [1.0]) == pytest.approx(3.0)
    assert dtw_distance([[0.0, 0.0]], [[3.0, 4.0]]) == pytest.approx(5.0)
    a = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    assert dtw_distance(a, a) == 0.0
    # b repeats a's middle point: warping absorbs it at no cost.
    assert dtw_distance(a, a[[0, 1, 1, 2]]) == 0.0


def _dtw_loops(a, b):
    n, m = len(a), len(b)
    D = np.full((n + 1, m + 1), np.inf)
    D[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            D[i, j] = np.linalg.norm(a[i - 1] - b[j - 1]) + min(
                D[i - 1, j], D[i, j - 1], D[i - 1, j - 1]
            )
    return D[n, m]


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 9), st.integers(1, 9), st.integers(0, 2**31 - 1))
def test_dtw_matches_plain_loops(n, m, seed):
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=(n, 2)), rng.normal(size=(m, 2))
    assert dtw_distance(a, b) == pytest.approx(_dtw_loops(a, b), rel=1e-12)
    assert dtw_distance(a, b) == pytest.approx(dtw_distance(b, a), rel=1e-12)


def test_dtw_1000_by_1000_under_one_second():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(1000, 2)), rng.normal(size=(1000, 2))
    t0 = time.perf_counter()
    dtw_distance(a, b)
    assert time.perf_counter() - t0 < 1.0


def test_dtw_to_demos_exact_model_is_small():
    assert dtw_to_demos(STABLE, exp_demos()) < 1e-6
    assert dtw_to_demos(UNSTABLE, exp_demos()) > 1.0


# ---------------------------------------------------------------- endpoint / convergence
def test_endpoint_error():
    demos = exp_demos(T=2.0)
    # Reproduction at the demo's times ends at x0 e^{−2}.
    expected = np.mean([np.hypot(2.0, 1.0), np.hypot(-1.0, 3.0)]) * math.exp(-2.0)
    assert endpoint_error(STABLE, demos) == pytest.approx(expected, rel=1e-8)
    per = endpoint_error(STABLE, demos, reduction="none")
    assert per.shape == (2,)
    assert endpoint_error(STABLE, demos, horizon=3.0) == pytest.approx(
        expected * math.exp(-4.0), rel=1e-6
    )
    with pytest.raises(InvalidInputError, match="reduction must be"):
        endpoint_error(STABLE, demos, reduction="sum")


def test_convergence_rate_stable_and_unstable():
    demos = line_demos()
    assert convergence_rate(STABLE, demos, n_starts=200) == 1.0
    assert convergence_rate(UNSTABLE, demos, n_starts=200) == 0.0
    # A saddle: converges along x only; starts with y ≠ 0 escape.
    saddle = Linear([[-1.0, 0.0], [0.0, 1.0]])
    assert convergence_rate(saddle, demos, n_starts=200) == 0.0


def test_convergence_rate_is_reproducible():
    demos = line_demos()
    half = Linear([[-1.0, 0.0], [0.0, -1.0]])
    a = convergence_rate(half, demos, n_starts=50, seed=3)
    b = convergence_rate(half, demos, n_starts=50, seed=3)
    assert a == b == 1.0


# ---------------------------------------------------------------- evaluate / inputs
def test_evaluate_names_and_values():
    demos = exp_demos()
    res = evaluate(STABLE, demos, n_starts=100)
    assert tuple(res) == METRIC_NAMES + ARRIVAL_NAMES
    assert all(isinstance(v, float) for v in res.values())
    assert res["cosine_similarity"] == pytest.approx(1.0, abs=1e-12)
    assert res["seds_error"] == pytest.approx(0.0, abs=1e-10)
    assert res["vrmse"] == pytest.approx(0.0, abs=1e-12)
    assert res["convergence_rate"] == 1.0
    assert res["swept_error_area"] == pytest.approx(swept_error_area(STABLE, demos))
    assert res["dtw"] == pytest.approx(dtw_to_demos(STABLE, demos))
    sub = evaluate(STABLE, demos, metrics=["vrmse", "cosine_similarity"])
    assert tuple(sub) == ("cosine_similarity", "vrmse")
    with pytest.raises(InvalidInputError, match="unknown metric"):
        evaluate(STABLE, demos, metrics=["accuracy"])


def test_evaluate_on_lasa_runs():
    demos = load_lasa("Angle")
    res = evaluate(STABLE, demos, metrics=[m for m in METRIC_NAMES if m != "convergence_rate"])
    assert all(np.isfinite(v) for v in res.values())
    reps = reproduce(STABLE, demos)
    assert len(reps) == 7 and reps[0].shape == (1000, 2)


def test_metrics_reject_bad_inputs():
    with pytest.raises(InvalidInputError, match="model must have velocity"):
        cosine_similarity(object(), line_demos())
    with pytest.raises(InvalidInputError, match="demos must be a Demonstrations"):
        cosine_similarity(STABLE, np.zeros((3, 2)))

    class WrongShape:
        def velocity(self, x):
            return x

        def velocity_batch(self, X):
            return X[:, :1]

    with pytest.raises(InvalidInputError, match="returned shape"):
        velocity_rmse(WrongShape(), line_demos())
    with pytest.raises(InvalidInputError, match="r must be"):
        seds_error(STABLE, line_demos(), r=-1.0)
    with pytest.raises(InvalidInputError, match="same shape"):
        swept_area(np.zeros((3, 2)), np.zeros((4, 2)))
    with pytest.raises(InvalidInputError, match="at least one point"):
        dtw_distance(np.zeros((0, 2)), np.zeros((3, 2)))
    with pytest.raises(InvalidInputError, match="n_starts must be"):
        convergence_rate(STABLE, line_demos(), n_starts=0)


def test_metrics_accept_a_single_trajectory():
    tr = line_demos()[0]
    assert cosine_similarity(STABLE, tr) == pytest.approx(1.0)


# ---------------------------------------------------------------- arrival from the demo starts
def resting_line_demos(hz=100.0):
    """Minimum-jerk motions from (1, 0) and (0, 1) to the origin in 1.5 s, at rest 0.3 s before."""
    t = np.arange(0.0, 1.8 + 1e-9, 1.0 / hz)
    tau = np.clip((t - 0.3) / 1.5, 0.0, 1.0)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    pos = [np.outer(1 - s, x0) for x0 in ((1.0, 0.0), (0.0, 1.0))]
    return Demonstrations.from_arrays(pos, times_list=[t, t], goal=[0.0, 0.0])


class StuckAtStart:
    """f(x) = −x · min(1, ‖x − x0‖ / r): converges from almost every start, but x0 (a demo's
    start) is an equilibrium: the reproduction from there never leaves."""

    def __init__(self, x0, r=0.2, k=4.0):
        self.x0, self.r, self.k = np.asarray(x0, float), float(r), float(k)

    def velocity(self, x):
        return self.velocity_batch(np.asarray(x)[None])[0]

    def velocity_batch(self, X):
        X = np.asarray(X, float)
        s = np.minimum(1.0, np.linalg.norm(X - self.x0, axis=1) / self.r)
        return -self.k * X * s[:, None]


def test_demo_arrivals_of_a_good_model():
    demos = resting_line_demos()
    arr = demo_arrivals(Linear(-4.0 * np.eye(2)), demos)
    assert arr["rate"] == 1.0
    assert arr["durations"] == pytest.approx([1.5, 1.5], abs=0.1)  # the rest is not counted
    # e^{-4t} reaches 1 % of the unit extent at t = ln(100)/4 = 1.15 s (one RK4 step of 15 ms)
    assert arr["arrival_times"] == pytest.approx([math.log(100) / 4] * 2, abs=0.02)
    assert max(arr["final_distances"]) <= arr["tolerance"] == pytest.approx(0.01)
    res = evaluate(Linear(-4.0 * np.eye(2)), demos, n_starts=100)
    assert res["demo_arrival_rate"] == 1.0 and res["convergence_rate"] == 1.0
    assert disagreement(res) is None


def test_evaluate_says_when_convergence_and_arrival_disagree():
    """The issue-10 situation: convergence_rate 1.0, but the reproduction from a demo start
    does not arrive."""
    demos = resting_line_demos()
    model = StuckAtStart(demos[0].start)
    res = evaluate(model, demos, n_starts=200)
    assert res["convergence_rate"] == 1.0
    assert res["demo_arrival_rate"] == 0.5
    assert res["demo_arrival_time"] == math.inf
    assert res["demo_final_distance"] == pytest.approx(1.0)
    msg = disagreement(res)
    assert msg and "1.0000" in msg and "50%" in msg
    arr = demo_arrivals(model, demos)
    assert arr["arrival_times"][0] is None and arr["arrival_times"][1] is not None


def test_evaluate_warns_when_the_data_are_in_another_unit_than_the_model():
    import warnings

    from dsmotion.errors import DemonstrationWarning
    from dsmotion.metrics import goal_mismatch

    goal = np.array([0.5, 0.0, 0.12])
    model = dm.LinearDS(-np.eye(3), goal)
    t = np.linspace(0.0, 2.0, 80)
    s = (1 - t / 2.0)[:, None]
    trs = [
        Trajectory(t, goal + s * off, -off / 2.0 + 0 * s)
        for off in (np.array([0.3, 0.1, 0.2]), np.array([0.25, -0.1, 0.3]))
    ]
    metres = Demonstrations(trs)
    assert goal_mismatch(model, metres) is None
    with warnings.catch_warnings():
        warnings.simplefilter("error", DemonstrationWarning)
        evaluate(model, metres, ["vrmse"])  # no warning on data in the model's frame
    mm = Demonstrations(
        [Trajectory(tr.times, 1000 * tr.positions, 1000 * tr.velocities) for tr in trs]
    )
    msg = goal_mismatch(model, mm)
    assert msg is not None and "1000x the model's" in msg and "another frame or unit" in msg
    with pytest.warns(DemonstrationWarning, match="1000x the model's") as rec:
        evaluate(model, mm, ["vrmse"])
    assert rec[0].filename == __file__  # attributed to the caller
    # a goal a little off (within 5 % of the extent) is no mismatch; a shifted frame is one
    near = Demonstrations(trs, goal=goal + [0.01, 0.0, 0.0], goal_tolerance=np.inf)
    assert goal_mismatch(model, near) is None
    far = Demonstrations(trs, goal=goal + [0.2, 0.0, 0.0], goal_tolerance=np.inf)
    text = goal_mismatch(model, far)
    assert text is not None and "x the model's" not in text
