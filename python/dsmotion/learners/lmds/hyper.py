"""Kernel hyperparameters of the LMDS modulation GP: start, bounds, fit, and the overshoot guard.

The hyperparameters ``(ℓ, σ_f², σ_n²)`` given by the user are held fixed; the others are fitted by
maximising the log marginal likelihood of the shared-kernel, multi-output GP (Rasmussen &
Williams 2006, Eq. 2.30 and 5.9; :mod:`dsmotion.learners._gp`), with the length scales bounded
to ``[min_length_scale, max_length_scale]`` times the bounding-box diagonal and the
noise-to-signal ratio ``σ_n²/σ_f²`` to at most ``max_noise_ratio``.

The overshoot guard then raises the noise variance while the GP mean's rotation angle anywhere in
the box 1.5× the data exceeds ``max_overshoot`` times the largest target angle (a nearly
noise-free GP can extrapolate to huge angles next to steep data).
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np

from dsmotion import _progress
from dsmotion.core import GaussianProcess
from dsmotion.data.demonstrations import Demonstrations
from dsmotion.errors import InvalidParameterError
from dsmotion.learners._box import scaled_box
from dsmotion.learners._gp import Hyperparameters, fit_hyperparameters

from .targets import rotation_angle

__all__ = ["fit_kernel", "overshoot_guard"]


def _initial_length_scales(p: SimpleNamespace, d: int, diag: float, scale: float) -> np.ndarray:
    """The given length scales in normalised units, or the geometric mean of the bounds."""
    if p.length_scale is None:
        return np.full(d, math.sqrt(p.min_length_scale * p.max_length_scale) * diag)
    if p.length_scale.size not in (1, d):
        raise InvalidParameterError(
            f"invalid parameter `length_scale`: {p.length_scale.size} values for {d}-D data"
        )
    return np.array(np.broadcast_to(p.length_scale, (d,)), dtype=np.float64) / scale


def fit_kernel(
    p: SimpleNamespace, X: np.ndarray, Y: np.ndarray, diag: float, scale: float = 1.0
) -> tuple[Hyperparameters, dict[str, Any]]:
    """Kernel hyperparameters for inputs ``X`` in units where the data's extent is ``1/scale``
    of the data's (a given ``length_scale`` is divided by ``scale``); ``p`` holds the learner's
    normalised parameters.  Returns the hyperparameters and the fit's record."""
    d = X.shape[1]
    s2 = max(float(np.mean(Y * Y)), 1e-12)
    ls = _initial_length_scales(p, d, diag, scale)
    sf2 = p.signal_variance if p.signal_variance is not None else s2
    sn2 = p.noise_variance if p.noise_variance is not None else 0.5 * p.max_noise_ratio * sf2
    init = Hyperparameters(ls, float(sf2), float(sn2))
    free = np.array(
        [p.length_scale is None] * d + [p.signal_variance is None, p.noise_variance is None]
    )
    if not p.optimize:
        free[:] = False
    bounds = [(math.log(p.min_length_scale * diag), math.log(p.max_length_scale * diag))] * d
    bounds += [(math.log(1e-3 * s2), math.log(1e1 * s2)), (math.log(1e-6 * s2), math.log(s2))]
    ratio = (math.log(1e-4), math.log(p.max_noise_ratio))
    with _progress.task("LMDS: fitting the GP hyperparameters", total=None):
        return fit_hyperparameters(X, Y, init, bounds, free, noise_ratio_bounds=ratio)


def overshoot_guard(
    gp: GaussianProcess,
    hyper: Hyperparameters,
    kind: str,
    demos: Demonstrations,
    max_overshoot: float,
    n_raises: int = 8,
) -> tuple[GaussianProcess, Hyperparameters, dict[str, Any]]:
    """Raise the noise variance until the GP mean's rotation angle in the box 1.5× the data stays
    below ``max_overshoot`` × the largest target angle (+0.05 rad). Returns (gp, hyper, info).

    A GP with little noise that interpolates steep or conflicting neighbours can extrapolate to
    angles far beyond its targets just outside them (large alternating weights); a larger noise
    variance damps the weights.
    """
    c, h = scaled_box(demos)
    n = 4000 if demos.dim == 2 else 8000
    G = c + h * np.random.default_rng(12345).uniform(-1.0, 1.0, size=(n, demos.dim))
    G = np.vstack([G, gp.inputs])
    limit = max_overshoot * float(np.max(rotation_angle(kind, gp.outputs))) + 0.05
    peak0 = peak = float(np.max(rotation_angle(kind, gp.predict_batch(G))))
    raises = 0
    while peak > limit and raises < n_raises:
        raises += 1
        hyper = Hyperparameters(
            hyper.length_scales, hyper.signal_variance, 4.0 * hyper.noise_variance
        )
        gp = GaussianProcess(
            gp.inputs, gp.outputs, hyper.length_scales, hyper.signal_variance, hyper.noise_variance
        )
        peak = float(np.max(rotation_angle(kind, gp.predict_batch(G))))
    info = {
        "limit_rad": limit,
        "peak_rad_before": peak0,
        "peak_rad_after": peak,
        "noise_raises": raises,
    }
    return gp, hyper, info
