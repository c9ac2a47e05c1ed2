"""Linear-algebra pieces of the SEDS objective: the quadratic features of a point set, Gaussian
log-densities, and the factor of a clipped PSD matrix."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_LOG_2PI = float(np.log(2.0 * np.pi))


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
