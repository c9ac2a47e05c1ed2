"""The batched, blocked DTW of dsmotion.metrics.dtw gives bit for bit the numbers of the
cell-by-cell anti-diagonal recursion it replaced (results.json must not change), for every
dimension, shape, grouping of pairs and block size."""

from __future__ import annotations

import numpy as np
import pytest

from dsmotion.errors import InvalidInputError
from dsmotion.metrics import dtw as dtw_module
from dsmotion.metrics import dtw_distance, dtw_to_demos
from dsmotion.metrics.dtw import dtw_distances
from tests.fields import Linear


def _reference(a, b):
    """The recursion as the metric defined it before (one anti-diagonal at a time, the costs of
    each diagonal computed with one row sum, D[0, 0] with np.linalg.norm)."""
    A, B = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    A = A[:, None] if A.ndim == 1 else A
    B = B[:, None] if B.ndim == 1 else B
    n, m = A.shape[0], B.shape[0]
    prev2 = np.full(n + 1, np.inf)
    prev1 = np.full(n + 1, np.inf)
    prev1[1] = float(np.linalg.norm(A[0] - B[0]))
    for k in range(1, n + m - 1):
        i = np.arange(max(0, k - m + 1), min(n - 1, k) + 1)
        cost = np.sqrt(np.sum((A[i] - B[k - i]) ** 2, axis=1))
        best = np.minimum(np.minimum(prev1[i], prev1[i + 1]), prev2[i])
        cur = np.full(n + 1, np.inf)
        cur[i + 1] = cost + best
        prev2, prev1 = prev1, cur
    return float(prev1[n])


@pytest.mark.parametrize("block", [1, 5, 64, 1 << 18])
def test_bit_identical_to_the_cell_by_cell_recursion(monkeypatch, block):
    monkeypatch.setattr(dtw_module, "BLOCK_CELLS", block)
    rng = np.random.default_rng(block)
    for _ in range(150):
        n, m = (int(v) for v in rng.integers(1, 25, size=2))
        d = int(rng.integers(1, 12))  # d >= 8: NumPy's row sum is no longer sequential
        scale = 10.0 ** rng.uniform(-3, 3)
        a, b = rng.normal(size=(n, d)) * scale, rng.normal(size=(m, d)) * scale + 0.1
        assert dtw_distance(a, b) == _reference(a, b), (n, m, d)


def test_one_dimensional_paths_and_single_points():
    assert dtw_distance([0.0, 1.0, 2.0], [0.0, 2.0]) == 1.0
    assert dtw_distance([[0.0, 0.0]], [[3.0, 4.0]]) == 5.0
    a = np.linspace(0, 1, 7)
    assert dtw_distance(a, a[::-1]) == _reference(a, a[::-1])


def test_pairs_computed_together_equal_one_call_each(monkeypatch):
    monkeypatch.setattr(dtw_module, "BLOCK_CELLS", 300)
    rng = np.random.default_rng(3)
    shapes = [(30, 30), (30, 30), (12, 40), (30, 30), (40, 12), (1, 9)]
    a_list = [rng.normal(size=(n, 2)) for n, _ in shapes]
    b_list = [rng.normal(size=(m, 2)) for _, m in shapes]
    got = dtw_distances(a_list, b_list)
    assert got == [_reference(a, b) for a, b in zip(a_list, b_list)]
    assert all(isinstance(v, float) for v in got)


def test_lasa_sized_paths_equal_the_reference():
    t = np.linspace(0.0, 1.0, 1000)
    a = np.column_stack([np.cos(3 * t), np.sin(5 * t)]) * 40.0
    b = np.column_stack([np.cos(3 * t + 0.2), np.sin(5 * t) * 0.9]) * 40.0
    assert dtw_distance(a, b) == _reference(a, b)


def test_dtw_to_demos_is_the_mean_over_pairs():
    from dsmotion.data import Demonstrations, Trajectory
    from dsmotion.metrics import reproduce

    t = np.linspace(0.0, 2.0, 50)
    trs = []
    for s in (1.0, 2.0, 3.0):
        P = np.column_stack([np.exp(-t) * s, np.exp(-2 * t) * s])
        trs.append(Trajectory(t, P, np.gradient(P, t, axis=0), f"d{s}"))
    demos = Demonstrations(trs, goal=[0.0, 0.0], goal_tolerance=np.inf)
    model = Linear(-0.8 * np.eye(2))

    reps = reproduce(model, demos)
    want = float(np.mean([_reference(r, tr.positions) for r, tr in zip(reps, demos)]))
    assert dtw_to_demos(model, demos) == want


def test_bad_input_is_a_typed_error():
    with pytest.raises(InvalidInputError, match="at least one point"):
        dtw_distance(np.zeros((0, 2)), np.zeros((3, 2)))
    with pytest.raises(InvalidInputError, match=r"\(n, d\) and \(m, d\)"):
        dtw_distance(np.zeros((3, 2)), np.zeros((3, 3)))
    with pytest.raises(InvalidInputError, match="finite"):
        dtw_distance([[0.0, np.nan]], [[0.0, 0.0]])
    with pytest.raises(InvalidInputError, match="same length"):
        dtw_distances([np.zeros((2, 2))], [])
    with pytest.raises(InvalidInputError, match=r"\(n, d\) array"):
        dtw_distance(np.zeros((2, 2, 2)), np.zeros((2, 2)))
