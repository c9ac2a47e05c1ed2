"""Pieces of the SEDS objective: the quadratic features of a point set, Gaussian log-densities,
the factor of a clipped PSD matrix, the rate points, and the compiled twin of an objective."""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from dsmotion import _core

_LOG_2PI = float(np.log(2.0 * np.pi))

#: Whether this build of the core has the compiled objective (an extension built before it was
#: added does not; the NumPy code is used then).
HAVE_KERNEL = hasattr(_core, "SedsObjectiveKernel")

#: Environment variable: the most threads of every compiled objective call (a positive integer;
#: unset: the core's choice, both cores from LASA sizes up, one for small problems).  A call runs
#: on the core's persistent thread pool, and on its calling thread alone whenever another call is
#: in flight (e.g. the further candidate seeds on two Python threads); the workers of
#: ``dsmotion bench`` set it to 1.  The result does not depend on it, bit for bit.
KERNEL_THREADS_ENV = "DSMOTION_SEDS_KERNEL_THREADS"


def _kernel_threads() -> int | None:
    raw = os.environ.get(KERNEL_THREADS_ENV, "").strip()
    return int(raw) if raw.isdigit() and int(raw) >= 1 else None


@dataclass(frozen=True)
class RatePoints:
    """The rate points of the convergence regulariser (normalised units) and what they ask."""

    points: np.ndarray  #: (m, d) points u_j
    mask: np.ndarray  #: (m,) 0/1: the points that count
    scale: np.ndarray  #: (m,) factor of λ per point


def _make_kernel(obj: Any) -> Any:
    """The compiled objective (``dsmotion._core.SedsObjectiveKernel``) of the
    :class:`~dsmotion.learners.seds.objective.SEDSObjective` ``obj``: the same data, weights,
    margins and rate points, the same θ layout."""
    rate = obj.rate_points
    return _core.SedsObjectiveKernel(
        obj.X,
        obj.V,
        obj.K,
        obj.objective,
        weights=obj.weights,
        eps_a=obj.eps_a,
        eps_sigma=obj.eps_sigma,
        eps_s=obj.eps_s,
        tau=obj.tau,
        rate_points=None if rate is None else np.ascontiguousarray(rate.points),
        min_rate=obj.min_rate,
        rate_weight=obj.rate_weight,
        far=None if rate is None else np.ascontiguousarray(rate.mask, dtype=np.float64),
        rate_scale=None if rate is None else np.ascontiguousarray(rate.scale, dtype=np.float64),
        threads=_kernel_threads(),
    )


@dataclass(frozen=True)
class _Features:
    r"""Products z_i z_j (i <= j) of the points' coordinates z, their positions x, and 1, one row
    per feature (``Phi``, shape (n_features, n)), with the index maps from a symmetric (D, D)
    matrix to its upper-triangle coefficients and back."""

    nq: int  #: number of products z_i z_j
    quad_mult: np.ndarray  #: 1 on the diagonal, 2 off it
    iu_flat: np.ndarray  #: flat (D·D) indices of the upper triangle
    sym_idx: np.ndarray  #: (D, D) -> index of the product in the upper triangle
    Phi: np.ndarray
    PhiT: np.ndarray


def _triangle_maps(D: int) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    iu = np.triu_indices(D)
    nq = len(iu[0])
    sym = np.empty((D, D), dtype=np.intp)
    sym[iu] = np.arange(nq)
    sym[(iu[1], iu[0])] = np.arange(nq)
    return nq, np.where(iu[0] == iu[1], 1.0, 2.0), iu[0] * D + iu[1], sym


def _features(Z: np.ndarray, XT: np.ndarray) -> _Features:
    """The features of the points with coordinates ``Z`` (n, D) and positions ``XT`` (d, n)."""
    D = Z.shape[1]
    nq, mult, flat, sym = _triangle_maps(D)
    iu = np.triu_indices(D)
    Phi = np.ascontiguousarray(
        np.vstack([(Z[:, iu[0]] * Z[:, iu[1]]).T, XT, np.ones((1, Z.shape[0]))])
    )
    return _Features(nq, mult, flat, sym, Phi, np.ascontiguousarray(Phi.T))


def _log_gauss(X: np.ndarray, means: np.ndarray, covs: np.ndarray) -> np.ndarray:
    """log N(x_n; μ_k, Σ_k), shape (K, n) (straightforward Cholesky form)."""
    d = X.shape[1]
    ch = np.linalg.cholesky(covs)
    E = X[None, :, :] - means[:, None, :]
    Z = np.linalg.solve(ch, np.swapaxes(E, 1, 2))
    logdet = 2.0 * np.sum(np.log(np.diagonal(ch, axis1=1, axis2=2)), axis=1)
    return -0.5 * (d * _LOG_2PI + logdet[:, None] + np.sum(Z * Z, axis=1))


def _psd_factor(S: np.ndarray, floor: float) -> np.ndarray:
    """Lower-triangular F with F Fᵀ = S after clipping S's eigenvalues at ``floor`` (batched)."""
    S = 0.5 * (S + np.swapaxes(S, -1, -2))
    w, U = np.linalg.eigh(S)
    w = np.maximum(w, floor)
    P = (U * w[..., None, :]) @ np.swapaxes(U, -1, -2)
    P = 0.5 * (P + np.swapaxes(P, -1, -2))
    return np.linalg.cholesky(P)
