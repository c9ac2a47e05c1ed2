r"""Dynamic time warping distance (Sakoe & Chiba 1978), one pair or many at once.

The recursion, with the Euclidean cost c_{i,j} = ‖a_i − b_j‖,

.. math::

    D_{i,j} = c_{i,j} + \min(D_{i-1,j},\ D_{i,j-1},\ D_{i-1,j-1}), \qquad D_{0,0} = c_{0,0},

is evaluated one anti-diagonal i + j = k at a time (its cells depend only on diagonals k − 1 and
k − 2), vectorised over the cells of the diagonal and over every pair of the same shape
(:func:`dtw_distances`): N pairs of n × m points cost n + m − 1 NumPy steps, not N (n + m − 1).
The costs are computed in blocks of diagonals, each laid out diagonal after diagonal so that a
diagonal is one contiguous slice; memory stays O(block + n) however long the paths. Every cell is
computed with the same floating-point operations in the same order as the cell-by-cell
definition, so the result does not depend on how the pairs are grouped or the diagonals blocked.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from dsmotion.errors import InvalidInputError

if TYPE_CHECKING:
    from dsmotion.typing import FloatArray

__all__ = ["dtw_distance", "dtw_distances"]

#: Cost cells (over the pairs of a group) computed at once: a few MB, whatever the paths' lengths.
BLOCK_CELLS = 1 << 18


def _as_path(x: Any, name: str) -> FloatArray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2:
        raise InvalidInputError(f"{name} must be an (n, d) array, got shape {np.shape(x)}")
    if a.shape[0] == 0:
        raise InvalidInputError(f"{name} needs at least one point")
    if not np.all(np.isfinite(a)):
        raise InvalidInputError(f"{name} must be finite")
    return a


def dtw_distance(a: Any, b: Any) -> float:
    r"""Dynamic time warping distance (Sakoe & Chiba 1978), Euclidean cost.

    .. math::

        D_{i,j} = \|a_i - b_j\| + \min(D_{i-1,j},\ D_{i,j-1},\ D_{i-1,j-1}),
        \qquad D_{0,0} = \|a_0 - b_0\|

    and the result is D_{n−1,m−1}: the smallest sum of point distances along a
    monotone warping path from (0, 0) to (n−1, m−1) (not normalised).  The
    recursion is evaluated one anti-diagonal i + j = k at a time (cells on it
    depend only on diagonals k − 1 and k − 2), vectorised, in O(nm) time and
    O(n + m) memory (plus a bounded block of costs).

    Parameters
    ----------
    a : array_like, shape (n, d) (or (n,) for d = 1)
    b : array_like, shape (m, d)

    Returns
    -------
    float
    """
    return dtw_distances([a], [b])[0]


def dtw_distances(a_list: Sequence[Any], b_list: Sequence[Any]) -> list[float]:
    """:func:`dtw_distance` of every pair ``(a_list[p], b_list[p])``, pairs of equal shapes
    computed together; the same numbers as one call per pair.

    Parameters
    ----------
    a_list, b_list : sequences of array_like, shapes (n_p, d_p) and (m_p, d_p)

    Returns
    -------
    list of float
        One distance per pair, in order.
    """
    if len(a_list) != len(b_list):
        raise InvalidInputError(
            f"a_list and b_list must have the same length, got {len(a_list)} and {len(b_list)}"
        )
    pairs = []
    for a, b in zip(a_list, b_list):
        A, B = _as_path(a, "a"), _as_path(b, "b")
        if A.shape[1] != B.shape[1]:
            raise InvalidInputError(
                f"a and b must be (n, d) and (m, d) arrays, got {np.shape(a)} and {np.shape(b)}"
            )
        pairs.append((A, B))
    groups: dict[tuple[int, int, int], list[int]] = {}
    for p, (A, B) in enumerate(pairs):
        groups.setdefault((A.shape[0], B.shape[0], A.shape[1]), []).append(p)
    out = [0.0] * len(pairs)
    for idx in groups.values():
        got = _dtw_group(np.stack([pairs[p][0] for p in idx]), np.stack([pairs[p][1] for p in idx]))
        for p, v in zip(idx, got):
            out[p] = float(v)
    return out


def _shifted(X: FloatArray, pad: int) -> FloatArray:
    """X (P, m, d) as (d, P, m + 2 pad) component planes, ``pad`` zeros either side."""
    P, m, d = X.shape
    out = np.zeros((d, P, m + 2 * pad))
    out[:, :, pad : pad + m] = np.moveaxis(X, 2, 0)
    return out


def _block_costs(Ar: FloatArray, Bp: FloatArray, k0: int, k1: int, ra: int, rb: int) -> FloatArray:
    """Costs of diagonals k0..k1−1 on rows r = n − 1 − i in [ra, rb), as (k1 − k0, P, rb − ra):
    ``[k − k0, p, r − ra]`` is ‖A[p, i] − B[p, k − i]‖ where 0 <= k − i < m (other entries are
    not costs).

    ``Ar`` (d, P, n) holds A's components with i reversed, ``Bp`` (d, P, m + 2n) B's with n zeros
    either side (:func:`_shifted`); along r both advance, so the block reads B through a strided
    view with unit steps (no gather). The squares are added component after component, the order
    of NumPy's sum over a row of fewer than 8 values; for d >= 8 the row sum itself is used, as in
    the cell-by-cell definition.
    """
    d, P, _ = Ar.shape
    width = Bp.shape[2]
    item = Bp.itemsize
    planes = []
    for c in range(d):
        # view[kk, p, r] = Bp[c, p, n + (k0 + kk) - (n - 1 - r)] = B[p, k0 + kk - i, c]
        view = np.lib.stride_tricks.as_strided(
            Bp[c, :, k0 + 1 + ra :],
            shape=(k1 - k0, P, rb - ra),
            strides=(item, width * item, item),
            writeable=False,
        )
        planes.append(Ar[c][None, :, ra:rb] - view)
    if d < 8:
        acc = planes[0]
        acc *= acc
        for x in planes[1:]:
            x *= x
            acc += x
        return np.sqrt(acc, out=acc)
    diff = np.stack(planes, axis=-1)
    return np.sqrt(np.sum(diff.reshape(-1, d) ** 2, axis=1)).reshape(k1 - k0, P, rb - ra)


def _dtw_group(A: FloatArray, B: FloatArray) -> FloatArray:
    """D_{n−1,m−1} of P pairs of equal shapes, A (P, n, d), B (P, m, d).

    The rows of the table are indexed by r = n − 1 − i: diagonal k holds r in [n − 1 − hi,
    n − 1 − lo] (lo, hi: its smallest and largest i); D[i − 1, j] and D[i, j − 1] are at r + 1
    and r on diagonal k − 1, D[i − 1, j − 1] at r + 1 on diagonal k − 2. Index n of a buffer is
    the border i = −1 (always inf).
    """
    P, n, _ = A.shape
    m = B.shape[1]
    inf = np.inf
    Ar = np.ascontiguousarray(np.moveaxis(A[:, ::-1], 2, 0))
    Bp = _shifted(B, n)
    prev2, prev1, cur = (np.full((P, n + 1), inf) for _ in range(3))
    prev1[:, n - 1] = [np.linalg.norm(A[p, 0] - B[p, 0]) for p in range(P)]
    per_block = max(1, BLOCK_CELLS // (P * n))
    k_end = n + m - 1
    for k0 in range(1, k_end, per_block):
        k1 = min(k_end, k0 + per_block)
        ra, rb = n - 1 - min(n - 1, k1 - 1), n - max(0, k0 - m + 1)  # the block's rows
        costs = _block_costs(Ar, Bp, k0, k1, ra, rb)
        for k in range(k0, k1):
            r0, r1 = n - 1 - min(n - 1, k), n - max(0, k - m + 1)  # diagonal k: r in [r0, r1)
            best = np.minimum(prev1[:, r0:r1], prev1[:, r0 + 1 : r1 + 1])
            np.minimum(best, prev2[:, r0 + 1 : r1 + 1], out=best)
            np.add(costs[k - k0, :, r0 - ra : r1 - ra], best, out=cur[:, r0:r1])
            if r0 > 0:  # the cells next to the diagonal are outside the table
                cur[:, r0 - 1] = inf
            cur[:, r1] = inf
            prev2, prev1, cur = prev1, cur, prev2
    return prev1[:, 0].copy()
