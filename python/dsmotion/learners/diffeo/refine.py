r"""The cosine refinement of a matched chain (Ahonen 2018, Remark 3.51).

All translation parameters of the greedy chain are optimised by L-BFGS-B to maximise the mean
cosine between the DS's velocity and the demonstrated one over a subsample of all demonstrations
(:class:`.objective.CosineObjective`), in a trust box around the heuristic chain; the exact
Φ(0) = 0 correction (:func:`.fdm.zero_correction`) follows, and the refined chain is kept only if
it raises the subsample's mean cosine.
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.optimize import minimize
from threadpoolctl import threadpool_limits

from dsmotion import _progress
from dsmotion.core import DiffeomorphicDS
from dsmotion.data.demonstrations import Demonstrations

from .fdm import MatchResult, chain_from_arrays, zero_correction
from .objective import CosineObjective

if TYPE_CHECKING:
    from dsmotion.typing import FloatArray

    from .curves import MeanCurve
    from .result import DiffeoResult

__all__ = ["refine_chain", "subsample"]

#: L-BFGS-B memory (corrections kept; 20 before issue 14: 10 costs 0.0002 of the mean LASA cosine
#: and a tenth of the refinement time, docs/diffeo.md).
_MAXCOR = 10


def subsample(
    demos: Demonstrations, Sd: FloatArray, n_points: int
) -> tuple[FloatArray, FloatArray]:
    """``n_points`` points taken evenly from each demonstration: scaled positions Z and unit
    velocity directions E, without the points at rest or within 1e-2 of the goal."""
    Zs, Es = [], []
    for tr in demos:
        idx = np.unique(np.linspace(0, tr.n_points - 1, n_points).round().astype(int))
        Zs.append(tr.positions[idx] * Sd)
        Es.append(tr.velocities[idx])
    Z = np.concatenate(Zs)
    E = np.concatenate(Es)
    ne = np.linalg.norm(E, axis=1)
    keep = (ne > 1e-9 * max(float(ne.max()), 1e-300)) & (np.linalg.norm(Z, axis=1) > 1e-2)
    return Z[keep], E[keep] / ne[keep, None]


def _trust_box(
    rhos: FloatArray, d: int, step: float, rho_min: float, rho_max: float
) -> tuple[FloatArray, list[tuple[float, float]]]:
    """The diagonal preconditioner D (θ = θ0 + D δ) and the bounds of δ.

    Centres and vectors move in units of their kernel's width 1/ρ (capped at 1), log ρ in units
    of 1; the box keeps the refined chain as smooth as the heuristic's: centres and vectors move
    at most ``step`` kernel widths, and ρ stays in [rho_min, rho_max] and within a factor e^step.
    """
    Kg = len(rhos)
    width = np.minimum(1.0 / rhos, 1.0)
    Dg = np.ones((Kg, 2 * d + 1))
    Dg[:, : 2 * d] = width[:, None]
    lo = np.full((Kg, 2 * d + 1), -step)
    hi = np.full((Kg, 2 * d + 1), step)
    r0 = np.log(rhos)
    lo[:, -1] = np.maximum(-step, math.log(rho_min) - r0)
    hi[:, -1] = np.minimum(step, (math.log(rho_max) - r0) if math.isfinite(rho_max) else step)
    hi[:, -1] = np.maximum(hi[:, -1], 0.0)
    lo[:, -1] = np.minimum(lo[:, -1], 0.0)
    return Dg.ravel(), list(zip(lo.ravel(), hi.ravel()))


def _lbfgsb(fun: Any, x0: np.ndarray, bounds: list[tuple[float, float]], p: Any) -> Any:
    """L-BFGS-B on ``fun`` (value and gradient) with the refinement's budget, under one BLAS
    thread: it calls BLAS level-1 routines on vectors of a few hundred entries every iteration,
    and a multi-threaded OpenBLAS wakes its threads for each (as in the SEDS fit)."""
    with (
        threadpool_limits(limits=1, user_api="blas"),
        _progress.task("refining the chain", total=p.refine_maxiter) as progress,
    ):
        return minimize(
            fun,
            x0,
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            callback=lambda *_: progress.advance(),
            options={"maxiter": p.refine_maxiter, "maxcor": _MAXCOR, "ftol": p.refine_tol},
        )


def refine_chain(
    demos: Demonstrations,
    mc: MeanCurve,
    m: MatchResult,
    chain: tuple[FloatArray, FloatArray, FloatArray],
    res: DiffeoResult,
    p: SimpleNamespace | Any,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Remark 3.51 over a subsample of all (normalised) ``demos``; returns the chain arrays
    (C, V, R), the refined ones or ``chain`` (the heuristic's, with its Φ(0) correction) when the
    refinement does not raise the cosine.  ``res`` receives the refinement's diagnostics."""
    C, V, R = chain
    d = demos.dim
    scale = mc.scale
    Z, E = subsample(demos, 1.0 / scale, p.refine_points)
    Kg = len(m.rhos)
    if Kg == 0 or Z.shape[0] == 0:
        res.refine_message = "nothing to refine"
        return C, V, R
    # the heuristic's first Φ(0) correction fixes ρ_c; the objective includes that
    # correction exactly (p_c = Φ_K(0), v_c = −Φ_K(0)), so θ0 is the heuristic model itself
    rho_c = float(R[Kg]) if len(R) > Kg else None
    mu_c = p.refine_safety  # the heuristic's correction has ρ_c‖c‖ ≤ safety[-1]·B, below it
    c0 = float(np.linalg.norm(C[Kg])) if rho_c is not None else 0.0
    obj = CosineObjective(
        Z,
        E,
        scale,
        Kg,
        p.refine_safety,
        correction_rho=rho_c,
        correction_c0=c0,
        correction_mu=mu_c,
        penalty=p.refine_penalty,
    )
    theta0 = obj.pack(m.centers, m.vectors, m.rhos)
    Dg, bounds = _trust_box(m.rhos, d, p.refine_step, p.rho_min, p.rho_max)

    def fun(delta: np.ndarray) -> tuple[float, np.ndarray]:
        val, grad = obj.value_and_grad(theta0 + Dg * delta)
        return val, grad * Dg

    before = float(np.mean(cosines_of_chain(C, V, R, Z, E, scale)))
    opt = _lbfgsb(fun, np.zeros_like(theta0), bounds, p)
    Cr, Vr, Rr, _, _ = obj.unpack(theta0 + Dg * np.asarray(opt.x))
    chain_r = chain_from_arrays(Cr, Vr, Rr, d)
    curve = np.asarray(chain_r.forward_batch(mc.source))
    cn = float(np.linalg.norm(chain_r.forward(np.zeros(d))))
    Cr, Vr, Rr, _, _ = zero_correction(
        Cr.copy(),
        Vr.copy(),
        Rr.copy(),
        curve,
        mc.X,
        mu_c,
        p.rho_min,
        rho=obj.correction_rho_for(cn) if rho_c is not None else None,
    )
    after = float(np.mean(cosines_of_chain(Cr, Vr, Rr, Z, E, scale)))
    res.refine_cosine_before = before
    res.refine_cosine_after = after
    res.refine_iterations = int(opt.nit)
    res.refine_evaluations = int(obj.n_evals)
    res.refine_rejected = int(obj.n_rejected)
    res.refine_message = str(opt.message)
    if after > before:
        res.refined = True
        res.n_corrections = int(len(Rr) - Kg)
        return Cr, Vr, Rr
    return C, V, R


def cosines_of_chain(
    C: FloatArray, V: FloatArray, R: FloatArray, Z: FloatArray, E: FloatArray, scale: FloatArray
) -> FloatArray:
    """cos∠(f(x_i), e_i) of the DS with chain (C, V, R) at scaled points Z, unit directions E
    (core evaluation)."""
    d = Z.shape[1]
    ds = DiffeomorphicDS(chain_from_arrays(C, V, R, d), np.zeros(d), scaling=np.diag(1.0 / scale))
    F = np.asarray(ds.velocity_batch(Z * scale))
    nf = np.maximum(np.linalg.norm(F, axis=1), 1e-300)
    return np.einsum("ij,ij->i", F, E) / nf
