"""Rotation matrices (docs/math.md §6).

2-D: ``R(φ) = [[cos φ, −sin φ], [sin φ, cos φ]]``.

3-D: Rodrigues' closed form of the matrix exponential of a skew matrix
(used by LMDS: Ahonen (2018), Sec. 3.3; Kronander, Khansari & Billard,
IROS 2015), ``θ = ‖ω‖``,

    R = exp([ω]×) = I + a [ω]× + b [ω]×²,
    a = sin θ / θ,   b = (1 − cos θ)/θ² = ½ (sin(θ/2)/(θ/2))²,

with the series ``a = 1 − θ²/6 + θ⁴/120``, ``b = ½ − θ²/24 + θ⁴/720`` for
``θ < 1e-4``.  ``b`` is evaluated in the half-angle form, which has no
cancellation.
"""

from __future__ import annotations

import numpy as np

from dsmotion.errors import InvalidInputError

__all__ = [
    "SERIES_THRESHOLD",
    "matrix_from_angle",
    "matrix_from_angle_batch",
    "matrix_from_compact_axis_angle",
    "matrix_from_compact_axis_angle_batch",
    "skew",
]

#: Below this ``θ = ‖ω‖`` the Taylor series of ``a`` and ``b`` is used.
SERIES_THRESHOLD = 1e-4


def _finite(a, name, shape_ok, want):
    a = np.asarray(a, dtype=np.float64)
    if not shape_ok(a.shape):
        raise InvalidInputError(f"{name}: expected shape {want}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InvalidInputError(f"{name}: contains NaN or Inf")
    return a


def skew(omega) -> np.ndarray:
    """Cross-product matrix ``[ω]×`` with ``[ω]× u = ω × u``.

    Parameters
    ----------
    omega : array_like, shape (3,) or (n, 3)

    Returns
    -------
    ndarray, shape (3, 3) or (n, 3, 3)
    """
    w = np.asarray(omega, dtype=np.float64)
    if w.shape[-1] != 3:
        raise InvalidInputError(f"omega: last axis must have length 3, got shape {w.shape}")
    z = np.zeros(w.shape[:-1])
    w1, w2, w3 = w[..., 0], w[..., 1], w[..., 2]
    return np.stack(
        [
            np.stack([z, -w3, w2], axis=-1),
            np.stack([w3, z, -w1], axis=-1),
            np.stack([-w2, w1, z], axis=-1),
        ],
        axis=-2,
    )


def matrix_from_angle_batch(phi) -> np.ndarray:
    """``R(φ)`` for an array of angles, shape (n,) → (n, 2, 2)."""
    phi = _finite(phi, "phi", lambda s: len(s) == 1, "(n,)")
    c, s = np.cos(phi), np.sin(phi)
    return np.stack([np.stack([c, -s], axis=-1), np.stack([s, c], axis=-1)], axis=-2)


def matrix_from_angle(phi) -> np.ndarray:
    """Planar rotation ``R(φ) = [[cos φ, −sin φ], [sin φ, cos φ]]``.

    Parameters
    ----------
    phi : float

    Returns
    -------
    ndarray, shape (2, 2)
    """
    phi = _finite(phi, "phi", lambda s: s == (), "()")
    return matrix_from_angle_batch(phi[None])[0]


def _rodrigues_coefficients(theta):
    """``a(θ) = sin θ/θ`` and ``b(θ) = (1 − cos θ)/θ²``, element-wise."""
    theta = np.asarray(theta, dtype=np.float64)
    small = theta < SERIES_THRESHOLD
    t2 = theta * theta
    t4 = t2 * t2
    safe = np.where(small, 1.0, theta)  # avoid 0/0 on the branch not taken
    half = 0.5 * safe
    a = np.where(small, 1.0 - t2 / 6.0 + t4 / 120.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - t2 / 24.0 + t4 / 720.0, 0.5 * (np.sin(half) / half) ** 2)
    return a, b


def matrix_from_compact_axis_angle_batch(omega) -> np.ndarray:
    """``exp([ω]×)`` row-wise by Rodrigues' formula, shape (n, 3) → (n, 3, 3)."""
    omega = _finite(omega, "omega", lambda s: len(s) == 2 and s[1] == 3, "(n, 3)")
    theta = np.linalg.norm(omega, axis=1)
    a, b = _rodrigues_coefficients(theta)
    W = skew(omega)
    W2 = W @ W
    return np.eye(3)[None, :, :] + a[:, None, None] * W + b[:, None, None] * W2


def matrix_from_compact_axis_angle(omega) -> np.ndarray:
    """Rotation ``exp([ω]×)`` about ``ω/‖ω‖`` by the angle ``‖ω‖``.

    Parameters
    ----------
    omega : array_like, shape (3,)
        Compact axis-angle vector.

    Returns
    -------
    ndarray, shape (3, 3)
    """
    omega = _finite(omega, "omega", lambda s: s == (3,), "(3,)")
    return matrix_from_compact_axis_angle_batch(omega[None, :])[0]
