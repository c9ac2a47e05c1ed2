"""Independent NumPy check of the stability conditions a model file claims.

:func:`stability_violations` takes a parsed model file (the whole document, as
``json.loads`` returns it) and lists every stability condition its model tree
claims but does not satisfy.  It is the oracle of the fuzzers (a mutated file
must either be rejected with a typed error or load into a model for which this
returns ``[]``) and shares no code with ``dsmotion._core``: it re-derives each
condition from ``docs/model-format.md`` and the papers, with NumPy.

Equilibria are exact only to the model's own scale: a diffeomorphic DS with
``scaling`` S has its equilibrium within about ``1e-15·‖S⁻¹‖`` of the goal (the
Newton inverse ``Φ⁻¹(0)`` is accurate to ~1e-15 in latent units), so a probe of the
field near the goal must use a radius relative to ``‖S⁻¹‖``, not an absolute one.

Every matrix test runs on a rescaled matrix, never on the raw entries: a matrix
is divided by a power of two near its largest ``|entry|`` (exact in floating
point), so ``A + Aᵀ`` cannot overflow and an eigenvalue test cannot be fooled by
``inf``/``NaN`` intermediates; any non-finite intermediate is itself a violation.

Conditions, per model type (``d`` the dimension; "ND" negative definite):

``linear`` (Ahonen 2018, Theorem 3.7 with one component)
    ``a`` is a finite d×d matrix, ``goal`` finite of length d, and
    ``a + aᵀ`` is ND: the largest eigenvalue of the symmetric part, divided by
    the symmetric part's largest ``|entry|``, is below ``-EIG_RTOL``.
``gmr``
    No stability claim (a general GMR is an unconstrained regressor).  Checked:
    the mixture is well posed (priors finite and > 0, covariances finite,
    symmetric and positive definite after rescaling), so the responsibilities
    are a convex combination.
``seds`` (Khansari-Zadeh & Billard 2011, Theorem 1; Ahonen 2018, Theorem 3.7)
    The mixture as for ``gmr``, ``goal`` finite of length d, and every
    ``a[k] + a[k]ᵀ`` ND (as for ``linear``), so ``V = ½‖x − x*‖²`` decreases
    along ``f = Σ h_k A_k (x − x*)``.
``diffeomorphic`` (Ahonen 2018, Theorem 3.30, Eq. 3.43 and 3.54)
    The base ``ẏ = −B y`` is stable (``B + Bᵀ`` positive definite, tested as
    ``−B`` ND; identity when absent); every translation has ``ρ > 0`` finite
    and ``ρ‖v‖ < e^{1/2}/√2`` (the norm computed overflow-safely) and finite
    ``ρ²``; ``scaling`` (identity when absent) is invertible with condition
    number below ``1 / COND_RTOL`` and a finite inverse; and ``Φ(0) = 0``:
    ``‖Φ(0)‖ ≤ PHI0_RTOL · max_j ‖v_j‖`` (the largest displacement of any
    translation), so the equilibrium ``x* + S⁻¹Φ(0)`` is the goal to rounding.
``lmds`` (Ahonen 2018, Sec. 3.3; docs/lmds.md §4)
    The base satisfies its own conditions; ``goal`` equals the base's goal
    (relative ``GOAL_RTOL`` of their size) when the base has one; the base's
    dimension matches ``kind`` (2 for ``angle``, 3 otherwise) and the GP's
    input dimension, and the GP has the kind's number of outputs (+1 for κ);
    ``-1 < kappa_min ≤ 0`` (so ``M`` is full rank and ``M f = 0`` only where
    ``f = 0``); ``kappa_max`` finite and ≥ 0 when given; ``goal_radius`` and
    ``blend_width`` finite and ≥ 0.  LMDS claims no global stability, and local
    asymptotic stability of the goal only inside ``goal_radius > 0`` (where
    ``M = I`` and the field is the base's); with ``goal_radius = 0`` the rotation
    acts up to the goal and only "no new equilibria" is claimed.
``speed_modulated`` (Ahonen 2018, Def. 2.18, Theorem 2.21)
    The base satisfies its conditions; ``goal`` equals the base's goal as for
    ``lmds``; ``floor`` and ``epsilon`` finite and > 0, ``floor`` a normal float; ``brake_radius``
    finite and ≥ 0; a constant speed finite and > 0, a GP/GMR speed with the
    base's input dimension and a well-posed mixture.  Then ``μ > 0`` away from
    the goal and the base's Lyapunov function still decreases.
``speed_limited`` (docs/model-format.md)
    The base satisfies its conditions; ``max_speed`` finite and > 0, so the
    field is a positive multiple of the base's.

The base of ``lmds`` and ``speed_modulated`` must be a stable DS with a goal: a
general GMR base (directly or under ``speed_limited``) is a violation.  A
``speed_limited`` over a GMR claims nothing, like the GMR itself.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "COND_RTOL",
    "EIG_RTOL",
    "GOAL_RTOL",
    "INVERTIBILITY_BOUND",
    "PHI0_RTOL",
    "stability_violations",
]

#: An ND test passes when the rescaled symmetric part's largest eigenvalue is below ``-EIG_RTOL``.
#: (The core demands ``-1e-12``; the oracle is ten times looser so that rounding differences
#: between LAPACK and nalgebra cannot report a core-accepted model.)
EIG_RTOL = 1e-13
#: ``scaling`` must have ``σ_min / σ_max > COND_RTOL`` (the core demands 1e-12).
COND_RTOL = 1e-13
#: ``‖Φ(0)‖`` allowed, relative to the chain's largest ``‖v_j‖`` (core: 1e-9).
PHI0_RTOL = 1e-8
#: A composite's goal may differ from its base's by this much relative to their size (core: 1e-12).
GOAL_RTOL = 1e-11
#: ``e^{1/2}/√2`` of Eq. 3.43.
INVERTIBILITY_BOUND = math.exp(0.5) / math.sqrt(2.0)

_TINY = 2.2250738585072014e-308  # smallest normal float64
_ROT_OUTPUTS = {"angle": 1, "axis_angle": 3, "axis_gamma": 4}


class _Malformed(Exception):
    """A field is missing or has the wrong shape (the model cannot be checked further)."""


def _array(value, name, ndim):
    """``value`` as a float64 array with ``ndim`` dimensions; raises :class:`_Malformed`."""
    if isinstance(value, bool) or value is None:
        raise _Malformed(f"{name}: not a numeric array")
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise _Malformed(f"{name}: not a numeric array of consistent shape") from None
    if arr.ndim != ndim:
        raise _Malformed(f"{name}: expected {ndim} dimensions, got shape {arr.shape}")
    return arr


def _scalar(value, name):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _Malformed(f"{name}: not a number")
    try:
        return float(value)
    except OverflowError:
        return math.inf if value > 0 else -math.inf


def _pow2_scale(arr):
    """The power of two at or just below ``max |entry|`` (1.0 for an all-zero array)."""
    m = float(np.max(np.abs(arr))) if arr.size else 0.0
    if m == 0.0:
        return 1.0
    _, e = math.frexp(m)  # m = f * 2**e, 0.5 <= f < 1
    return math.ldexp(1.0, e - 1)


def _rescaled(arr):
    """``arr`` divided by a power of two, so that its largest |entry| is in [1, 2)."""
    return arr / _pow2_scale(arr)


def _sym_max_eig(a):
    """Largest eigenvalue of the symmetric part of ``a``, relative to that part's largest entry.

    ``None`` when it cannot be computed finitely (the caller reports that).
    """
    a1 = _rescaled(a)
    s = 0.5 * (a1 + a1.T)
    if not np.all(np.isfinite(s)):
        return None
    if not np.any(s):
        return 0.0
    s = _rescaled(s)
    w = np.linalg.eigvalsh(s)
    if not np.all(np.isfinite(w)):
        return None
    return float(np.max(w))


def _negative_definite(a, name, out, what="A + Aᵀ"):
    lam = _sym_max_eig(a)
    if lam is None:
        out.append(f"{name}: the eigenvalues of {what} are not finite")
    elif not lam < -EIG_RTOL:
        out.append(
            f"{name}: {what} is not negative definite (largest eigenvalue of the rescaled symmetric "
            f"part is {lam:.3e}, must be < {-EIG_RTOL:.0e})"
        )


def _finite(arr, name, out):
    if not np.all(np.isfinite(arr)):
        out.append(f"{name}: contains a non-finite value")
        return False
    return True


def _safe_norm(v):
    """Euclidean norm without overflow or underflow."""
    m = float(np.max(np.abs(v))) if v.size else 0.0
    if m == 0.0 or not math.isfinite(m):
        return m
    return m * float(np.sqrt(np.sum((v / m) ** 2)))


def _vector(value, name, d, out):
    v = _array(value, name, 1)
    if v.shape != (d,):
        raise _Malformed(f"{name}: expected length {d}, got {v.shape[0]}")
    _finite(v, name, out)
    return v


def _square(value, name, d):
    a = _array(value, name, 2)
    if a.shape != (d, d):
        raise _Malformed(f"{name}: expected shape ({d}, {d}), got {a.shape}")
    return a


def _mixture(spec, prefix, slopes_key, out):
    """Check the mixture part of ``gmr``/``seds``; return ``(d, slopes)``."""
    priors = _array(spec.get("priors"), f"{prefix}priors", 1)
    means = _array(spec.get("means"), f"{prefix}means", 2)
    covs = _array(spec.get("covariances"), f"{prefix}covariances", 3)
    slopes = _array(spec.get(slopes_key), f"{prefix}{slopes_key}", 3)
    k = priors.shape[0]
    if k == 0:
        raise _Malformed(f"{prefix}priors: empty")
    d = means.shape[1]
    if (
        means.shape[0] != k
        or covs.shape != (k, d, d)
        or slopes.shape[0] != k
        or slopes.shape[2] != d
    ):
        raise _Malformed(
            f"{prefix}: inconsistent shapes of priors, means, covariances, {slopes_key}"
        )
    if _finite(priors, f"{prefix}priors", out) and not np.all(priors > 0):
        out.append(f"{prefix}priors: not all positive")
    if _finite(priors, f"{prefix}priors", []) and not math.isfinite(float(np.sum(priors))):
        out.append(f"{prefix}priors: their sum overflows")
    _finite(means, f"{prefix}means", out)
    _finite(slopes, f"{prefix}{slopes_key}", out)
    for c in range(k):
        name = f"{prefix}covariances[{c}]"
        if not _finite(covs[c], name, out):
            continue
        s = _rescaled(covs[c])
        if np.max(np.abs(s - s.T)) > 1e-8:
            out.append(f"{name}: not symmetric")
            continue
        w = np.linalg.eigvalsh(0.5 * (s + s.T))
        if not np.all(np.isfinite(w)) or not np.any(s) or np.min(w) <= -1e-12:
            out.append(
                f"{name}: not positive definite (smallest rescaled eigenvalue {np.min(w):.3e})"
            )
    return d, slopes


def _chain_phi0(centers, vectors, rhos):
    """``Φ(0) = ψ_K ∘ … ∘ ψ_1 (0)`` (Eq. 3.34)."""
    d = centers.shape[1]
    y = np.zeros(d)
    for p, v, r in zip(centers, vectors, rhos):
        n = _safe_norm(y - p)
        q = n * n  # inf, not OverflowError, when it overflows
        e = r * r * q
        k = 0.0 if e > 746.0 else math.exp(-e)
        y = y + k * v
    return y


def _check(spec, prefix, out):
    """Append the violations of ``spec`` to ``out``; return ``(dim, goal or None)``."""
    if not isinstance(spec, dict):
        raise _Malformed(f"{prefix or 'model'}: not a JSON object")
    typ = spec.get("type")
    p = prefix
    if typ == "linear":
        goal = _array(spec.get("goal"), f"{p}goal", 1)
        d = goal.shape[0]
        if d == 0:
            raise _Malformed(f"{p}goal: empty")
        _finite(goal, f"{p}goal", out)
        a = _square(spec.get("a"), f"{p}a", d)
        if _finite(a, f"{p}a", out):
            _negative_definite(a, f"{p}a", out)
        return d, goal
    if typ == "gmr":
        d, slopes = _mixture(spec, p, "slopes", out)
        offsets = _array(spec.get("offsets"), f"{p}offsets", 2)
        if offsets.shape != (slopes.shape[0], slopes.shape[1]):
            raise _Malformed(f"{p}offsets: wrong shape {offsets.shape}")
        _finite(offsets, f"{p}offsets", out)
        return d, None
    if typ == "seds":
        d, a = _mixture(spec, p, "a", out)
        if a.shape[1] != d:
            raise _Malformed(f"{p}a: matrices are not square")
        goal = _vector(spec.get("goal"), f"{p}goal", d, out)
        for c in range(a.shape[0]):
            if _finite(a[c], f"{p}a[{c}]", []):
                _negative_definite(a[c], f"{p}a[{c}]", out)
        return d, goal
    if typ == "diffeomorphic":
        goal = _array(spec.get("goal"), f"{p}goal", 1)
        d = goal.shape[0]
        if d == 0:
            raise _Malformed(f"{p}goal: empty")
        _finite(goal, f"{p}goal", out)
        _check_diffeo(spec, p, d, out)
        return d, goal
    if typ in ("lmds", "speed_modulated", "speed_limited"):
        if "base" not in spec:
            raise _Malformed(f"{p}base: missing")
        d, base_goal = _check(spec["base"], f"{p}base.", out)
        if typ == "speed_limited":
            vmax = _scalar(spec.get("max_speed"), f"{p}max_speed")
            if not (math.isfinite(vmax) and vmax >= 2.0**-1022):
                out.append(f"{p}max_speed: {vmax} (must be finite and a normal float > 0)")
            return d, base_goal
        goal = _vector(spec.get("goal"), f"{p}goal", d, out)
        if base_goal is None:
            out.append(
                f"{p}base: has no goal (a general GMR claims no stability); the base of "
                f"{typ} must be a stable DS"
            )
        elif np.all(np.isfinite(goal)) and np.all(np.isfinite(base_goal)):
            size = max(float(np.max(np.abs(goal))), float(np.max(np.abs(base_goal))))
            with np.errstate(over="ignore", invalid="ignore"):
                gap = float(np.max(np.abs(goal - base_goal)))
            if not gap <= GOAL_RTOL * size:
                out.append(
                    f"{p}goal: differs from the base's goal by {gap:.3e} (size {size:.3e}); the base's "
                    "equilibrium is not the declared goal"
                )
        if typ == "lmds":
            _check_lmds(spec, p, d, out)
        else:
            _check_speed(spec, p, d, out)
        return d, goal
    raise _Malformed(f"{p}type: unknown model type {typ!r}")


def _check_diffeo(spec, p, d, out):
    chain = spec.get("chain")
    if not isinstance(chain, dict):
        raise _Malformed(f"{p}chain: not a JSON object")
    rhos = _array(chain.get("rhos"), f"{p}chain.rhos", 1)
    k = rhos.shape[0]
    centers = _array(chain.get("centers"), f"{p}chain.centers", 2) if k else np.zeros((0, d))
    vectors = _array(chain.get("vectors"), f"{p}chain.vectors", 2) if k else np.zeros((0, d))
    if centers.shape != (k, d) or vectors.shape != (k, d):
        raise _Malformed(f"{p}chain: centers/vectors must be ({k}, {d})")
    ok = _finite(centers, f"{p}chain.centers", out) & _finite(vectors, f"{p}chain.vectors", out)
    ok &= _finite(rhos, f"{p}chain.rhos", out)
    for j in range(k):
        r = float(rhos[j])
        if not (math.isfinite(r) and r > 0 and math.isfinite(r * r) and r * r > 0):
            out.append(f"{p}chain translation {j}: rho = {r!r} (must be positive with finite rho²)")
            ok = False
            continue
        prod = r * _safe_norm(vectors[j])
        if not prod < INVERTIBILITY_BOUND:
            out.append(
                f"{p}chain translation {j}: rho*|v| = {prod:.6g} violates the invertibility bound "
                f"{INVERTIBILITY_BOUND:.6f} (Eq. 3.43)"
            )
            ok = False
    if ok and k:
        phi0 = _chain_phi0(centers, vectors, rhos)
        err = _safe_norm(phi0)
        vmax = max(_safe_norm(v) for v in vectors)
        if not np.all(np.isfinite(phi0)) or not err <= PHI0_RTOL * vmax:
            out.append(
                f"{p}chain: Φ(0) = {phi0.tolist()} is not 0 (|Φ(0)| = {err:.3e}, largest |v| "
                f"{vmax:.3e}); the equilibrium is not the goal (Eq. 3.54)"
            )
    if spec.get("scaling") is not None:
        s = _square(spec["scaling"], f"{p}scaling", d)
        if _finite(s, f"{p}scaling", out):
            scale = _pow2_scale(s)
            sv = np.linalg.svd(s / scale, compute_uv=False)
            if not np.all(np.isfinite(sv)) or not sv.min() > COND_RTOL * sv.max():
                out.append(
                    f"{p}scaling: singular or ill-conditioned (rescaled singular values "
                    f"{sv.min():.3e} .. {sv.max():.3e})"
                )
            elif not math.isfinite(1.0 / (sv.min() * scale)):
                out.append(f"{p}scaling: its inverse overflows")
            elif ok and k:
                # the model's own length ‖S⁻¹‖·max_j(‖p_j‖ + 1/ρ_j) must stay well inside the
                # float range (the core demands <= MAX_MODEL_LENGTH = 1e300)
                with np.errstate(all="ignore"):
                    lat = max(_safe_norm(c) + 1.0 / r for c, r in zip(centers, rhos))
                    length = max(1.0, lat) / (sv.min() * scale)
                if not length <= 1e300:
                    out.append(
                        f"{p}scaling: the model's length ‖S⁻¹‖·L = {length:.3e} exceeds "
                        f"1e300, so its field cannot be resolved in floating point"
                    )
    if spec.get("base") is not None:
        b = _square(spec["base"], f"{p}base", d)
        if _finite(b, f"{p}base", out):
            _negative_definite(
                -b, f"{p}base", out, what="-B - Bᵀ (B + Bᵀ must be positive definite)"
            )


def _gp_dims(gp, name):
    if not isinstance(gp, dict):
        raise _Malformed(f"{name}: not a JSON object")
    x = _array(gp.get("inputs"), f"{name}.inputs", 2)
    y = _array(gp.get("outputs"), f"{name}.outputs", 2)
    return x, y


def _check_gp(gp, name, out):
    x, y = _gp_dims(gp, name)
    ell = _array(gp.get("length_scales"), f"{name}.length_scales", 1)
    sf2 = _scalar(gp.get("signal_variance"), f"{name}.signal_variance")
    sn2 = _scalar(gp.get("noise_variance"), f"{name}.noise_variance")
    _finite(x, f"{name}.inputs", out)
    _finite(y, f"{name}.outputs", out)
    if _finite(ell, f"{name}.length_scales", out) and not np.all(ell > 0):
        out.append(f"{name}.length_scales: not all positive")
    if not (math.isfinite(sf2) and sf2 > 0):
        out.append(f"{name}.signal_variance: {sf2} (must be finite and > 0)")
    if not (math.isfinite(sn2) and sn2 >= 0):
        out.append(f"{name}.noise_variance: {sn2} (must be finite and >= 0)")
    return x.shape[1], y.shape[1]


def _check_lmds(spec, p, d, out):
    kind = spec.get("kind")
    if kind not in _ROT_OUTPUTS:
        raise _Malformed(f"{p}kind: {kind!r}")
    want_d = 2 if kind == "angle" else 3
    if d != want_d:
        out.append(f"{p}base: dimension {d}, kind {kind!r} needs {want_d}")
    din, m = _check_gp(spec.get("gp"), f"{p}gp", out)
    if din != d:
        out.append(f"{p}gp: input dimension {din}, expected {d}")
    nr = _ROT_OUTPUTS[kind]
    if m not in (nr, nr + 1):
        out.append(f"{p}gp: {m} outputs, kind {kind!r} needs {nr} or {nr + 1}")
    kmin = _scalar(spec.get("kappa_min", -0.9), f"{p}kappa_min")
    if not (-1.0 < kmin <= 0.0):
        out.append(f"{p}kappa_min: {kmin} (must be in (-1, 0] so that M stays full rank)")
    kmax = spec.get("kappa_max")
    if kmax is not None:
        kmax = _scalar(kmax, f"{p}kappa_max")
        if not (math.isfinite(kmax) and kmax >= 0):
            out.append(f"{p}kappa_max: {kmax} (must be finite and >= 0)")
    for key in ("goal_radius", "blend_width"):
        v = _scalar(spec.get(key, 0.0), f"{p}{key}")
        if not (math.isfinite(v) and v >= 0):
            out.append(f"{p}{key}: {v} (must be finite and >= 0)")


def _check_speed(spec, p, d, out):
    for key, default in (("floor", 1e-3), ("epsilon", 1e-6)):
        v = _scalar(spec.get(key, default), f"{p}{key}")
        if not (math.isfinite(v) and v > 0):
            out.append(f"{p}{key}: {v} (must be finite and > 0)")
        elif key == "floor" and v < _TINY:
            out.append(f"{p}floor: {v!r} is not a normal float (μ·f/‖f‖ underflows to 0)")
    br = _scalar(spec.get("brake_radius", 0.0), f"{p}brake_radius")
    if not (math.isfinite(br) and br >= 0):
        out.append(f"{p}brake_radius: {br} (must be finite and >= 0)")
    speed = spec.get("speed")
    if not isinstance(speed, dict):
        raise _Malformed(f"{p}speed: not a JSON object")
    st = speed.get("type")
    if st == "constant":
        v = _scalar(speed.get("value"), f"{p}speed.value")
        if not (math.isfinite(v) and v > 0):
            out.append(f"{p}speed.value: {v} (must be finite and > 0)")
    elif st == "gp":
        din, _ = _check_gp(speed.get("gp"), f"{p}speed.gp", out)
        if din != d:
            out.append(f"{p}speed.gp: input dimension {din}, expected {d}")
    elif st == "gmr":
        gmr = speed.get("gmr")
        if not isinstance(gmr, dict):
            raise _Malformed(f"{p}speed.gmr: not a JSON object")
        din, _ = _mixture(gmr, f"{p}speed.gmr.", "slopes", out)
        if din != d:
            out.append(f"{p}speed.gmr: input dimension {din}, expected {d}")
    else:
        raise _Malformed(f"{p}speed.type: {st!r}")


def stability_violations(doc: dict) -> list[str]:
    """List the stability conditions a model file claims but violates.

    Parameters
    ----------
    doc : dict
        A parsed model file: ``{"format": ..., "schema_version": 1, "model": {...}, ...}``
        as ``json.loads`` returns it (a bare model tree, a dict with a ``"type"`` key, is
        accepted too).

    Returns
    -------
    list of str
        ``[]`` when every condition of the model tree holds (module docstring), else one
        line per violated condition, naming the parameter.  A tree that cannot be checked
        (a missing field, a wrong shape, an unknown type) gives one line starting with
        ``"malformed:"``.  Never raises on a dict.
    """
    out: list[str] = []
    if isinstance(doc, dict) and "model" in doc and "type" not in doc:
        model = doc["model"]
    else:
        model = doc
    try:
        _check(model, "", out)
    except _Malformed as exc:
        out.append(f"malformed: {exc}")
    except (TypeError, ValueError, AttributeError, np.linalg.LinAlgError, OverflowError) as exc:
        out.append(f"malformed: {type(exc).__name__}: {exc}")
    return out
