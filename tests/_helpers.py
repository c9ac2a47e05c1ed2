"""Helpers shared by test modules (instead of one test module importing another's).

The random model parameters of the parity and property tests (``tests/test_parity.py``,
``tests/test_properties.py``): valid parameter sets of every model type the core and the NumPy
reference (``dsmotion.reference``) both build.
"""

from __future__ import annotations

import numpy as np

import dsmotion.reference as ref


def spd(rng, d, scale=1.0):
    m = rng.normal(size=(d, d))
    return scale * (m @ m.T + 0.1 * np.eye(d))


def stable(rng, d):
    c = rng.normal(size=(d, d))
    return -spd(rng, d) + (c - c.T)


def seds_params(rng, k, d):
    return dict(
        priors=rng.uniform(0.1, 1.0, k),
        means=rng.normal(scale=2.0, size=(k, d)),
        covariances=np.stack([spd(rng, d) for _ in range(k)]),
        a=np.stack([stable(rng, d) for _ in range(k)]),
        goal=rng.normal(scale=0.5, size=d),
    )


def chain_params(rng, k, d, frac=(0.2, 0.95)):
    vectors = rng.normal(scale=0.5, size=(k, d))
    rhos = rng.uniform(*frac, size=k) * ref.INVERTIBILITY_BOUND / np.linalg.norm(vectors, axis=1)
    return dict(centers=rng.normal(size=(k, d)), vectors=vectors, rhos=rhos)


def zero_corrected(p):
    """``p`` plus a last translation centred at ``c = Φ(0)`` with vector ``−c``: then
    ``Φ(0) = 0`` (Ahonen 2018, Eq. 3.54), which a diffeomorphic DS requires."""
    d = p["centers"].shape[1]
    if len(p["rhos"]) == 0:
        return p
    c = ref.TranslationChain(**p).forward(np.zeros(d))
    nc = np.linalg.norm(c)
    if nc == 0.0:
        return p
    return dict(
        centers=np.vstack([p["centers"], c]),
        vectors=np.vstack([p["vectors"], -c]),
        rhos=np.append(p["rhos"], 0.5 * ref.INVERTIBILITY_BOUND / nc),
    )


def gp_params(rng, n, d, m):
    return dict(
        inputs=rng.normal(size=(n, d)),
        outputs=rng.normal(scale=0.4, size=(n, m)),
        length_scales=rng.uniform(0.4, 1.5, d),
        signal_variance=float(rng.uniform(0.5, 2.0)),
        noise_variance=float(rng.uniform(1e-4, 1e-2)),
    )
