"""Initial guesses of a SEDS fit: the arc-length split (thesis Sec. 3.1.2), its jittered variants
and EM seeds, each turned into feasible parameters by weighted moments and a projected
least-squares slope (:func:`_parameters_from_responsibilities`)."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from dsmotion.learners._gmm import fit_gmm

__all__ = ["initial_guesses", "iter_guesses"]


def _parameters_from_responsibilities(
    X: np.ndarray, V: np.ndarray, resp: np.ndarray, reg: float, margin: float
) -> dict[str, np.ndarray]:
    """Feasible SEDS parameters from a soft or hard assignment of the points to components.

    Per component: the weighted mean and covariance of x (ridge ``reg``), the weighted
    least-squares slope through the goal A = (Σ r ẋ xᵀ)(Σ r x xᵀ + reg·I)⁻¹ projected onto
    {A : sym(A) ≼ −margin·I} (eigenvalues of the symmetric part clipped, the skew part kept:
    the nearest such matrix in the Frobenius norm), and the weighted covariance of the
    residuals ẋ − A x (ridge ``reg``).

    Parameters
    ----------
    X, V : ndarray, shape (n, d)
    resp : ndarray, shape (K, n)
    reg, margin : float

    Returns
    -------
    dict with priors (K,), means (K,d), covariances, a, s (K,d,d)
    """
    n, d = X.shape
    eye = np.eye(d)
    nk = resp.sum(axis=1)
    safe = np.maximum(nk, 1e-12)
    priors = np.maximum(nk, 1e-3 * n / len(nk)) / n
    priors = priors / priors.sum()
    means = (resp @ X) / safe[:, None]
    E = X[None, :, :] - means[:, None, :]
    covs = np.matmul(np.swapaxes(E * resp[:, :, None], 1, 2), E) / safe[:, None, None] + reg * eye
    Xw = X[None, :, :] * resp[:, :, None]
    Sxx = np.matmul(np.swapaxes(Xw, 1, 2), X[None, :, :]) / safe[:, None, None] + reg * eye
    Svx = (
        np.matmul(np.swapaxes(V[None, :, :] * resp[:, :, None], 1, 2), X[None, :, :])
        / safe[:, None, None]
    )
    A = np.swapaxes(np.linalg.solve(Sxx, np.swapaxes(Svx, 1, 2)), 1, 2)  # Svx Sxx⁻¹ (Sxx sym.)
    sym = 0.5 * (A + np.swapaxes(A, 1, 2))
    w, U = np.linalg.eigh(sym)
    sym = (U * np.minimum(w, -margin)[:, None, :]) @ np.swapaxes(U, 1, 2)
    A = sym + 0.5 * (A - np.swapaxes(A, 1, 2))
    R = V[None, :, :] - np.matmul(X[None, :, :], np.swapaxes(A, 1, 2))
    s = np.matmul(np.swapaxes(R * resp[:, :, None], 1, 2), R) / safe[:, None, None] + reg * eye
    return {"priors": priors, "means": means, "covariances": covs, "a": A, "s": s}


def _split_responsibilities(
    fractions: list[np.ndarray], K: int, cuts: list[np.ndarray] | None = None
) -> np.ndarray:
    """One-hot (K, n): point i of demo j goes to the part of [0, 1] that holds its arc-length
    fraction.

    ``cuts[j]`` are the K − 1 interior cut points of demo j (default k/K)."""
    parts = []
    for j, s in enumerate(fractions):
        c = np.arange(1, K) / K if cuts is None else cuts[j]
        parts.append(np.searchsorted(c, s, side="right"))
    lab = np.concatenate(parts)
    resp = np.zeros((K, lab.size))
    resp[lab, np.arange(lab.size)] = 1.0
    return resp


def _arc_fractions(segments: list[np.ndarray]) -> list[np.ndarray]:
    """Arc-length fraction in [0, 1] of every point of every demonstration (index fraction if it
    has no length)."""
    out = []
    for P in segments:
        if P.shape[0] == 1:
            out.append(np.zeros(1))
            continue
        step = np.linalg.norm(np.diff(P, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(step)])
        out.append(cum / cum[-1] if cum[-1] > 0 else np.linspace(0.0, 1.0, P.shape[0]))
    return out


def _split_guess(fr: list[np.ndarray], K: int, r: int, rng: np.random.Generator):
    """Restart ``r``'s arc-length split: equal parts for r = 0, jittered cuts after."""
    if r == 0:
        resp, name = _split_responsibilities(fr, K), "split"
    else:
        base = np.arange(1, K) / K
        cuts = [np.sort(np.clip(base + rng.uniform(-0.4, 0.4, K - 1) / K, 0.0, 1.0)) for _ in fr]
        resp, name = _split_responsibilities(fr, K, cuts), f"split-jitter{r}"
    # a part left empty (very short demonstrations) takes a point from the largest one
    for k in np.flatnonzero(resp.sum(axis=1) == 0):
        big = int(np.argmax(resp.sum(axis=1)))
        i = int(np.flatnonzero(resp[big])[0])
        resp[:, i] = 0.0
        resp[k, i] = 1.0
    return resp, name


def initial_guesses(
    data, K: int, ss: np.random.SeedSequence, n_restarts: int, init: str, reg: float, eps_a: float
) -> list[tuple[str, dict[str, np.ndarray]]]:
    """``n_restarts`` named initial guesses for K components on the training set ``data``
    (:class:`~dsmotion.learners.seds.training.TrainingSet`), following ``init``
    (:class:`~dsmotion.learners.seds.SEDS`)."""
    return list(iter_guesses(data, K, ss, n_restarts, init, reg, eps_a))


def iter_guesses(
    data, K: int, ss: np.random.SeedSequence, n_restarts: int, init: str, reg: float, eps_a: float
) -> Iterator[tuple[str, dict[str, np.ndarray]]]:
    """The guesses of :func:`initial_guesses`, one at a time (the same ones, in the same order:
    each guess draws from one generator after the guesses before it)."""
    Xn, Vn, w = data.X, data.V, data.w
    margin = 2.0 * eps_a
    fr = _arc_fractions(data.segments)
    rng = np.random.default_rng(ss)
    Z = np.hstack([Xn, Vn])
    wn = w * len(w)  # mean 1
    for r in range(n_restarts):
        if init == "split" or (init == "mixed" and r == 0):
            resp, name = _split_guess(fr, K, r, rng)
        else:
            resp = fit_gmm(Z, K, rng, reg=reg, max_iter=100, tol=1e-5).responsibilities
            name = f"em{r}"
        yield name, _parameters_from_responsibilities(Xn, Vn, resp * wn, reg, margin)
