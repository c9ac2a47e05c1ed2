"""LMDS modulation targets: what rotation (and speed factor) turns the base velocity into the
demonstrated one, at every demonstration point.

At a point ``(x, ẋ)`` with base velocity ``f = f(x)`` (Kronander, Khansari & Billard 2015;
Ahonen 2018, Sec. 3.3, Remark 3.57):

* 2-D (kind ``"angle"``): the signed angle ``φ = atan2(f₁ẋ₂ − f₂ẋ₁, f·ẋ)`` from ``f`` to ``ẋ``,
  made continuous along each demonstration (``numpy.unwrap``) and shifted by a multiple of 2π so
  that its median lies within π of a reference (the current model; 0 for a fresh fit), stretch by
  stretch where the demonstration turns back at a cusp (:func:`_branch_segments`);
* 3-D: the axis ``v = f × ẋ/‖f × ẋ‖`` (Eq. 3.58) and the angle ``γ = atan2(‖f × ẋ‖, f·ẋ)``
  (= Eq. 3.59), as the compact axis-angle ``ω = γ v`` (``"axis_angle"``) or the thesis's four
  outputs ``[v, γ]`` (``"axis_gamma"``, Eq. 3.61–3.62);
* optionally the speed factor ``κ = ‖ẋ‖/‖f‖ − 1``, clipped to ``[κ_min, κ_max]``.

The rotations applied to vectors (:func:`modulated`) are the maps the core evaluates
(docs/math.md §6), vectorised over rows.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from numbers import Real
from typing import Any

import numpy as np

from dsmotion.data.demonstrations import Demonstrations, Trajectory
from dsmotion.errors import DemonstrationError, InvalidInputError, InvalidParameterError
from dsmotion.learners._validation import NONE, Interval, Options, validate_value

__all__ = ["KINDS", "ModulationData", "modulation_data"]

#: kind -> (state dimension, number of rotation outputs)
KINDS = {"angle": (2, 1), "axis_angle": (3, 3), "axis_gamma": (3, 4)}

_DEFAULT_KIND = {2: "angle", 3: "axis_angle"}

#: accepted forms of the κ clips and point filters (shared with the learner's table)
KAPPA_MIN = [Interval(Real, -1.0, 0.0, closed="right")]
KAPPA_MAX = [NONE, Interval(Real, 0.0, None)]
FRACTION = [Interval(Real, 0.0, 1.0, closed="left")]
NON_NEGATIVE = [Interval(Real, 0.0, None)]


def check_demos(demonstrations: Any, name: str = "demonstrations") -> Demonstrations:
    """``demonstrations`` as a 2-D or 3-D :class:`Demonstrations` (a Trajectory is one demo)."""
    if isinstance(demonstrations, Trajectory):
        demonstrations = Demonstrations([demonstrations], goal=demonstrations.end)
    if not isinstance(demonstrations, Demonstrations):
        raise InvalidInputError(
            f"invalid argument `{name}`: expected a dsmotion.data.Demonstrations, "
            f"got {type(demonstrations).__name__}"
        )
    if demonstrations.dim not in _DEFAULT_KIND:
        raise DemonstrationError(
            f"{name}: LMDS supports 2-D and 3-D demonstrations, got dimension {demonstrations.dim}"
        )
    return demonstrations


def kind_for(kind: str | None, dim: int) -> str:
    """``kind`` (default for ``dim`` when None), checked against the data's dimension."""
    kind = validate_value("kind", kind, [NONE, Options(*KINDS)]) or _DEFAULT_KIND[dim]
    if KINDS[kind][0] != dim:
        raise InvalidParameterError(
            f"invalid parameter `kind`: {kind!r} needs {KINDS[kind][0]}-D data, got {dim}-D"
        )
    return kind


# --------------------------------------------------------------------------------------------------
# rotations applied to vectors (vectorised; the core evaluates the same maps, docs/math.md §6)
# --------------------------------------------------------------------------------------------------
def _rotate_2d(phi: np.ndarray, F: np.ndarray) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    return np.stack([c * F[:, 0] - s * F[:, 1], s * F[:, 0] + c * F[:, 1]], axis=1)


def _rotate_3d(omega: np.ndarray, F: np.ndarray) -> np.ndarray:
    """``exp([ω]×) u`` row-wise by Rodrigues: ``u + a ω×u + b ω×(ω×u)``, a = sin θ/θ,
    b = (1 − cos θ)/θ²."""
    theta = np.linalg.norm(omega, axis=1)
    small = theta < 1e-4
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    a = np.where(small, 1.0 - t2 / 6.0, np.sin(t) / t)
    b = np.where(small, 0.5 - t2 / 24.0, 0.5 * (np.sin(0.5 * t) / (0.5 * t)) ** 2)
    wxu = np.cross(omega, F)
    return F + a[:, None] * wxu + b[:, None] * np.cross(omega, wxu)


def clipped_kappa(k: np.ndarray, kmin: float, kmax: float | None) -> np.ndarray:
    """``κ`` clipped to ``[kmin, kmax]`` (no upper clip for ``kmax=None``)."""
    k = np.maximum(k, kmin)
    return k if kmax is None else np.minimum(k, kmax)


def modulated(
    kind: str, xi: np.ndarray, F: np.ndarray, has_kappa: bool, kmin: float, kmax: float | None
) -> np.ndarray:
    """``(1 + κ̃) R(ξ) f`` row-wise for GP outputs ``xi`` (n, m) at points with base velocity
    ``F``."""
    n_rot = KINDS[kind][1]
    if kind == "angle":
        G = _rotate_2d(xi[:, 0], F)
    elif kind == "axis_angle":
        G = _rotate_3d(xi[:, :3], F)
    else:
        G = _rotate_3d(xi[:, 3:4] * xi[:, :3], F)
    if has_kappa:
        G = (1.0 + clipped_kappa(xi[:, n_rot], kmin, kmax))[:, None] * G
    return G


def rotation_angle(kind: str, xi: np.ndarray) -> np.ndarray:
    """Rotation angle of GP outputs row-wise: |φ|, ‖ω‖ or |γ|‖v‖."""
    if kind == "angle":
        return np.abs(xi[:, 0])
    if kind == "axis_angle":
        return np.linalg.norm(xi[:, :3], axis=1)
    return np.abs(xi[:, 3]) * np.linalg.norm(xi[:, :3], axis=1)


# --------------------------------------------------------------------------------------------------
# modulation data
# --------------------------------------------------------------------------------------------------
@dataclass
class ModulationData:
    """Modulation data of a set of demonstrations, one entry per demonstration.

    Attributes
    ----------
    kind : str
    learn_speed : bool
    positions : list of ndarray, shape (T_n, d)
        The usable points (non-degenerate, outside the drop radius), in demonstration order.
    targets : list of ndarray, shape (T_n, m)
        GP targets: ``[φ]``, ``[ω]`` or ``[v, γ]``, then ``κ`` when ``learn_speed``.
    base_velocities, velocities : list of ndarray, shape (T_n, d)
        ``f(x)`` and the demonstrated ``ẋ`` at those points.
    phases : list of ndarray, shape (T_n,)
        ``(t − t_0)/(t_end − t_0)`` of those points in their demonstration.
    n_dropped_goal, n_dropped_degenerate, n_dropped_slow : int
        Points dropped inside the goal ball, where ``‖ẋ‖`` or ``‖f(x)‖`` vanish, and near rest.
    """

    kind: str
    learn_speed: bool
    positions: list = field(default_factory=list)
    targets: list = field(default_factory=list)
    base_velocities: list = field(default_factory=list)
    velocities: list = field(default_factory=list)
    phases: list = field(default_factory=list)
    n_dropped_goal: int = 0
    n_dropped_degenerate: int = 0
    n_dropped_slow: int = 0

    @property
    def n_points(self) -> int:
        return int(sum(p.shape[0] for p in self.positions))

    def stacked(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(X, Y, F, V)`` of all demonstrations, concatenated in order."""
        d = self.positions[0].shape[1] if self.positions else 0
        m = self.targets[0].shape[1] if self.targets else 0
        if self.n_points == 0:
            return np.empty((0, d)), np.empty((0, m)), np.empty((0, d)), np.empty((0, d))
        return (
            np.concatenate(self.positions),
            np.concatenate(self.targets),
            np.concatenate(self.base_velocities),
            np.concatenate(self.velocities),
        )


def n_outputs(kind: str, learn_speed: bool) -> int:
    return KINDS[kind][1] + (1 if learn_speed else 0)


def modulation_data(
    base: Any,
    demonstrations: Demonstrations,
    kind: str | None = None,
    learn_speed: bool = False,
    drop_radius: float = 0.0,
    kappa_min: float = -0.9,
    kappa_max: float | None = None,
    reference: Callable[[np.ndarray], np.ndarray] | None = None,
    min_speed: float = 0.0,
) -> ModulationData:
    """Modulation targets of every demonstration point with respect to a base system.

    Parameters
    ----------
    base : DynamicalSystem
        The base ``f``; anything with ``velocity_batch`` (n, d) → (n, d).
    demonstrations : Demonstrations
        2-D or 3-D.
    kind : {"angle", "axis_angle", "axis_gamma"}, optional
        Default ``"angle"`` in 2-D, ``"axis_angle"`` in 3-D.
    learn_speed : bool
        Append ``κ = ‖ẋ‖/‖f‖ − 1`` (clipped to ``[kappa_min, kappa_max]``).
    drop_radius : float
        Points with ``‖x − x*‖ < drop_radius`` are dropped (x* = the demonstrations' goal).
    kappa_min, kappa_max : float
        Clip of the ``κ`` targets.
    reference : callable, optional
        2-D only: ``X (n, 2) -> φ̂ (n,)``, the current model's angle; each demonstration's
        unwrapped angle is shifted by the multiple of 2π that brings its median closest to ``φ̂``
        there (default ``φ̂ = 0``, the zero-mean prior).
    min_speed : float
        Points slower than this fraction of their demonstration's top speed are dropped (the
        direction of a velocity estimated near rest is noise).

    Returns
    -------
    ModulationData
        2-D: ``φ = atan2(f × ẋ, f · ẋ)`` (the signed angle from ``f`` to ``ẋ``), unwrapped along
        each demonstration. 3-D: Remark 3.57 of Ahonen (2018): ``v = f × ẋ/‖f × ẋ‖`` (3.58),
        ``γ = atan2(‖f × ẋ‖, f · ẋ)`` (= 3.59), as ``ω = γ v`` or ``[v, γ]``; where ``f × ẋ``
        vanishes ``ω = 0`` resp. ``v`` is carried over from the neighbouring point.
    """
    demos = check_demos(demonstrations)
    kind = kind_for(kind, demos.dim)
    kmin = validate_value("kappa_min", kappa_min, KAPPA_MIN)
    kmax = validate_value("kappa_max", kappa_max, KAPPA_MAX)
    r_drop = validate_value("drop_radius", drop_radius, NON_NEGATIVE)
    min_speed = validate_value("min_speed", min_speed, FRACTION)
    out = ModulationData(kind=kind, learn_speed=bool(learn_speed))
    vmax = max(float(np.max(np.linalg.norm(tr.velocities, axis=1))) for tr in demos)
    for tr in demos:
        pts = _usable_points(base, tr, vmax, min_speed, out)
        if pts is None:
            continue
        X, V, F, nf, nv, ph = pts
        cols = [_rotation_targets(kind, F, V, nf, nv)]
        if learn_speed:
            cols.append(clipped_kappa(nv / nf - 1.0, kmin, kmax)[:, None])
        Y = np.concatenate(cols, axis=1)
        far = np.linalg.norm(X - demos.goal, axis=1) >= r_drop
        out.n_dropped_goal += int(np.count_nonzero(~far))
        X, Y, F, V, ph, nv = X[far], Y[far], F[far], V[far], ph[far], nv[far]
        if X.shape[0] == 0:
            continue
        if kind == "angle":
            for part in _branch_segments(Y[:, 0], nv):
                _shift_to_reference(X[part], Y[part], reference)
        out.positions.append(X)
        out.targets.append(Y)
        out.base_velocities.append(F)
        out.velocities.append(V)
        out.phases.append(ph)
    return out


def _usable_points(base: Any, tr: Trajectory, vmax: float, min_speed: float, out: ModulationData):
    """``(X, V, F, ‖F‖, ‖V‖, phase)`` of the points of ``tr`` where both velocities are finite
    and non-degenerate (and not slow); None when none is.  Counts the drops in ``out``."""
    X = tr.positions
    V = tr.velocities
    ph = (tr.times - tr.times[0]) / max(float(tr.times[-1] - tr.times[0]), 1e-300)
    F = np.asarray(base.velocity_batch(X), dtype=np.float64)
    if F.shape != X.shape:
        raise InvalidParameterError(
            f"invalid parameter `base`: velocity_batch returned shape {F.shape} for {X.shape}"
        )
    nf = np.linalg.norm(F, axis=1)
    nv = np.linalg.norm(V, axis=1)
    fmax = float(nf.max()) if nf.size else 0.0
    ok = np.isfinite(nf) & np.isfinite(nv) & (nv > 1e-9 * vmax) & (nf > 1e-12 * max(fmax, 1e-300))
    out.n_dropped_degenerate += int(np.count_nonzero(~ok))
    if min_speed > 0 and nv.size:
        slow = ok & (nv < min_speed * float(np.max(nv[np.isfinite(nv)], initial=0.0)))
        out.n_dropped_slow += int(np.count_nonzero(slow))
        ok &= ~slow
    X, V, F, nf, nv, ph = X[ok], V[ok], F[ok], nf[ok], nv[ok], ph[ok]
    return None if X.shape[0] == 0 else (X, V, F, nf, nv, ph)


def _rotation_targets(
    kind: str, F: np.ndarray, V: np.ndarray, nf: np.ndarray, nv: np.ndarray
) -> np.ndarray:
    """The rotation columns of the targets (module docstring)."""
    dot = np.einsum("ij,ij->i", F, V)
    if kind == "angle":
        cross = F[:, 0] * V[:, 1] - F[:, 1] * V[:, 0]
        return np.unwrap(np.arctan2(cross, dot))[:, None]
    C = np.cross(F, V)
    nc = np.linalg.norm(C, axis=1)
    gamma = np.arctan2(nc, dot)
    degenerate = nc <= 1e-12 * nf * nv
    axis = np.zeros_like(C)
    axis[~degenerate] = C[~degenerate] / nc[~degenerate, None]
    if kind == "axis_angle":
        rot = gamma[:, None] * axis
        rot[degenerate] = 0.0  # γ ≈ 0 there (γ ≈ π with an undefined axis is not representable)
        return rot
    good = np.flatnonzero(~degenerate)
    if good.size:  # carry the nearest defined axis into undefined stretches
        nearest = good[np.clip(np.searchsorted(good, np.arange(axis.shape[0])), 0, good.size - 1)]
        axis[degenerate] = axis[nearest[degenerate]]
    return np.concatenate([axis, gamma[:, None]], axis=1)


#: A demonstration's unwrapped angles are cut between two samples where the angle moves by more
#: than :data:`BRANCH_JUMP` and one of the two is slower than :data:`BRANCH_SLOW` × its top speed
BRANCH_JUMP = 0.5 * math.pi
BRANCH_SLOW = 0.1
#: ... unless one of the two stretches would hold fewer than this fraction of its points
BRANCH_MIN = 0.05


def _branch_segments(phi: np.ndarray, speed: np.ndarray) -> list[slice]:
    """The stretches of one demonstration's unwrapped angle ``phi`` that lie on one branch.

    Where the demonstrated velocity reverses (a cusp: the pen stops and goes back), its
    direction turns by about π between two slow samples, and whether ``numpy.unwrap`` counts
    that as +π or −π is decided by the last digits of the two velocities: by the rounding of
    integer pixels, or by noise.  Two neighbouring demonstrations of the same cusp then get
    targets 2π apart after it, and the GP mean between them (about π from both) folds the flow
    (unseen suite, ``int_pixels``: 2 of 48 random starts arrived).  So the angle is cut there
    (a jump above :data:`BRANCH_JUMP` next to a sample below :data:`BRANCH_SLOW` of the top
    speed) and every stretch gets its own multiple of 2π (:func:`_shift_to_reference`).  A
    continuous turn, however large, is not cut: its steps are small.  A stretch shorter than
    :data:`BRANCH_MIN` of the demonstration stays on the branch of the rest of it, as before
    the cut existed: the LASA demonstrations begin with a hook of 7–17 samples where the pen
    turns back from rest, and giving those their own branch changed GShape and WShape (WShape
    then failed the acceptance check); on all 30 shapes the targets are those without the cut."""
    n = phi.shape[0]
    if n < 2:
        return [slice(0, n)]
    slow = speed < BRANCH_SLOW * float(np.max(speed))
    cut = (np.abs(np.diff(phi)) > BRANCH_JUMP) & (slow[:-1] | slow[1:])
    shortest = max(1, math.ceil(BRANCH_MIN * n))
    edges = [0]
    for e in (np.flatnonzero(cut) + 1).tolist():
        if e - edges[-1] >= shortest and n - e >= shortest:
            edges.append(e)
    edges.append(n)
    return [slice(a, b) for a, b in itertools.pairwise(edges)]


def _shift_to_reference(
    X: np.ndarray, Y: np.ndarray, reference: Callable[[np.ndarray], np.ndarray] | None
) -> None:
    """Shift the unwrapped angles ``Y[:, 0]`` in place by the multiple of 2π that brings their
    median closest to the reference's angle at ``X``."""
    ref = np.zeros(X.shape[0]) if reference is None else np.asarray(reference(X), dtype=np.float64)
    shift = 2.0 * math.pi * round(float(np.median(Y[:, 0] - ref)) / (2.0 * math.pi))
    Y[:, 0] -= shift
