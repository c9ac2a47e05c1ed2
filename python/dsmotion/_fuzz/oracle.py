"""The oracle: what makes an accepted model or demonstration set a finding (see
:mod:`dsmotion._fuzz`)."""

from __future__ import annotations

import json
import zlib
from collections.abc import Callable
from typing import Any

import numpy as np

# ---------------------------------------------------------------------------------------- oracle
_EUCLIDEAN = {"linear", "seds"}


WRAPPERS = {"speed_modulated", "speed_limited"}


def _has_equilibrium(spec: Any) -> bool:
    """Whether the model tree claims its goal is an equilibrium: every tree does except one whose
    innermost base is a general GMR (which has no goal; LMDS and the speed layers over it then
    claim nothing about their ``goal`` field)."""
    while isinstance(spec, dict) and spec.get("type") in WRAPPERS | {"lmds"}:
        spec = spec.get("base")
    return isinstance(spec, dict) and spec.get("type") in _EUCLIDEAN | {"diffeomorphic"}


def _claim(spec: Any) -> str | None:
    """How a model tree proves global stability: 'euclidean' (V = ½‖x − x*‖²), 'lyapunov' (the
    core's lyapunov), or None (no claim: gmr, lmds)."""
    if not isinstance(spec, dict):
        return None
    t = spec.get("type")
    if t in _EUCLIDEAN:
        return "euclidean"
    if t == "diffeomorphic":
        return "lyapunov"
    if t in WRAPPERS:
        return _claim(spec.get("base"))
    return None


def model_length(spec: Any) -> float:
    """The length, in the model's own units, at which a model tree resolves its field: 1 for most
    trees, and ℓ = ‖S⁻¹‖₂ · L for a diffeomorphic node, where L = max_j(‖p_j‖ + 1/ρ_j) is the
    chain's latent extent. A diffeomorphic DS is defined through y = S(x − x*); a tiny ``scaling``
    (e.g. 1e-300·I) stretches every latent length by ‖S⁻¹‖, so its equilibrium offset
    S⁻¹Φ(0) ≤ ‖S⁻¹‖·1e-9·max‖v‖ is at rounding level of ℓ but can be astronomically large in
    absolute terms. Probing such a model at absolute radii (1e-7 … 1e3) asks it questions below
    its own floating-point resolution, so the probes are scaled by ℓ instead (this was the
    fuzzer's "C2"; docs/safety.md)."""
    if not isinstance(spec, dict):
        return 1.0
    t = spec.get("type")
    if t in WRAPPERS or t == "lmds":
        return model_length(spec.get("base"))
    if t != "diffeomorphic" or spec.get("scaling") is None:
        return 1.0
    try:
        s = np.asarray(spec["scaling"], dtype=np.float64)
        m = float(np.max(np.abs(s)))
        sig_min = float(np.linalg.svd(s / m, compute_uv=False)[-1]) * m
        chain = spec.get("chain") or {}
        ps = np.asarray(chain.get("centers") or np.zeros((0, s.shape[0])), dtype=np.float64)
        rhos = np.asarray(chain.get("rhos") or np.zeros(0), dtype=np.float64)
        with np.errstate(all="ignore"):
            lat = float(np.max(np.linalg.norm(ps, axis=1) + 1.0 / rhos)) if len(rhos) else 1.0
            length = max(1.0, lat) / sig_min
    except (TypeError, ValueError, KeyError, IndexError, np.linalg.LinAlgError):
        return 1.0
    # (the core rejects lengths above 1e300: docs/model-format.md)
    return float(min(length, 1e300)) if length > 1.0 else 1.0


def _stability_oracle() -> Callable[[dict], list[str]] | None:
    try:
        from dsmotion.reference.stability import stability_violations
    except ImportError:  # pragma: no cover - the oracle ships with the package
        return None
    return stability_violations


def model_problems(model: Any, data: bytes, n_points: int = 6) -> list[str]:
    """Why an accepted model file is a finding ([] when it passes the oracle).

    ``data`` is the file's bytes: the independent NumPy oracle reads it with :mod:`json` (a file
    that the core accepts but :mod:`json` cannot parse is itself reported)."""
    problems: list[str] = []
    try:
        doc = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        return [f"the core accepted a file json cannot parse ({type(exc).__name__}: {exc})"[:300]]
    oracle = _stability_oracle()
    if oracle is not None:
        try:
            problems += [f"oracle: {v}" for v in oracle(doc)]
        except Exception as exc:
            problems.append(f"stability_violations raised {type(exc).__name__}: {exc}"[:300])
    spec = doc.get("model") if isinstance(doc, dict) else None
    with np.errstate(all="ignore"):
        problems += dynamic_problems(
            model,
            _claim(spec),
            zlib.crc32(data),
            n_points,
            _has_equilibrium(spec),
            model_length(spec),
        )
    return problems


def _units(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row-wise x / ‖x‖ and ‖x‖, without overflow (a norm may be inf for a finite row)."""
    m = np.max(np.abs(x), axis=1)
    ok = (m > 0) & np.isfinite(m)
    w = np.where(ok[:, None], x / np.where(ok, m, 1.0)[:, None], 0.0)
    n = np.linalg.norm(w, axis=1)
    u = np.where(ok[:, None], w / np.where(ok, n, 1.0)[:, None], 0.0)
    return u, np.where(ok, m * n, m)


def _velocities(model: Any, xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Velocities of the rows of ``xs`` and a mask of the rows that answered (a typed refusal,
    e.g. "velocity overflows", is an answer that excludes the row)."""
    from dsmotion.errors import DsmotionError

    try:
        return np.asarray(model.velocity_batch(xs), dtype=np.float64), np.ones(len(xs), bool)
    except DsmotionError:
        pass
    vs = np.zeros_like(xs)
    ok = np.ones(len(xs), bool)
    for i, x in enumerate(xs):
        try:
            vs[i] = model.velocity(x)
        except DsmotionError:
            ok[i] = False
    return vs, ok


def dynamic_problems(
    model: Any,
    claim: str | None,
    seed: int,
    n_points: int,
    equilibrium: bool = True,
    length: float = 1.0,
) -> list[str]:
    """Velocities at points around the goal: finite, and downhill where stability is claimed.
    ``length`` is the model's own length scale (:func:`model_length`)."""
    goal = model.goal
    d = int(model.dim)
    g = np.zeros(d) if goal is None else np.asarray(goal, dtype=np.float64)
    scale = max(1.0 + float(np.max(np.abs(g))), length)
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n_points + 2, d))
    u /= np.linalg.norm(u, axis=1)[:, None]
    # Four points very near the goal (inward there: the equilibrium is the goal to 1e-7 of the
    # scale), then a spread of distances.
    radii = np.array(
        [1e-7, -1e-7, 1e-7, -1e-7]
        + [(0.01, 0.3, 1.0, 3.0, 30.0, 1e3)[k % 6] for k in range(n_points)]
    )
    dirs = np.vstack([u[0], u[0], u[1], u[1], u[2:]])
    xs = g + dirs * (radii * scale)[:, None]
    keep = np.all(np.isfinite(xs), axis=1) & np.any(xs != g, axis=1)
    xs = xs[keep]
    vs, ok = _velocities(model, xs)
    if vs.shape != xs.shape:
        return [f"velocity_batch returned shape {vs.shape} for {xs.shape} points"]
    bad = ok & ~np.all(np.isfinite(vs), axis=1)
    problems = [
        f"non-finite velocity {vs[i].tolist()} at {xs[i].tolist()}" for i in np.flatnonzero(bad)[:2]
    ]
    ok &= ~bad
    xs, vs = xs[ok], vs[ok]
    speeds = np.max(np.abs(vs), axis=1) if len(vs) else np.zeros(0)
    if goal is not None and claim is not None and len(xs):
        problems += _claim_problems(model, claim, xs, vs, g, scale)
    if goal is not None and equilibrium:
        problems += _equilibrium_problems(model, g, u, scale)
    if goal is not None and equilibrium and claim is None:  # (a claim tests it near the goal)
        v0, ok0 = _velocities(model, g[None, :])
        top = max(1.0, float(np.max(speeds)) if len(speeds) else 1.0)
        if ok0[0] and not np.all(np.isfinite(v0)):
            problems.append(f"non-finite velocity {v0[0].tolist()} at the goal")
        elif ok0[0] and float(np.max(np.abs(v0))) > 1e-9 * top:
            problems.append(f"velocity at the goal is {v0[0].tolist()}, not zero")
    return problems


def _claim_problems(
    model: Any, claim: str, xs: np.ndarray, vs: np.ndarray, g: np.ndarray, scale: float
) -> list[str]:
    """Where f does not point downhill: (x − x*)·f < 0 for ``"euclidean"``, V(x + h f) < V(x)
    with the core's ``lyapunov`` otherwise."""
    from dsmotion.errors import DsmotionError

    problems: list[str] = []
    e_u, e_n = _units(xs - g)
    v_u, v_n = _units(vs)
    if claim == "euclidean":
        cos = np.sum(e_u * v_u, axis=1)
        for i in np.flatnonzero((v_n == 0.0) & (e_n > 0))[:2]:
            problems.append(f"second equilibrium: f = 0 at {xs[i].tolist()} away from the goal")
        for i in np.flatnonzero((v_n > 0.0) & (cos > 1e-9))[:2]:
            problems.append(
                f"moves away from the goal at {xs[i].tolist()}: cos(x-x*, f) = "
                f"{cos[i]:.3g}, f = {vs[i].tolist()}"
            )
        return problems
    # V a step ahead along f vs a step behind: the curvature terms cancel, so a
    # difference beyond rounding means f goes uphill. (Not at the points next to the
    # goal, where V is as small as its own rounding error.)
    sel = (v_n > 0.0) & np.isfinite(e_n) & (e_n > 1e-3 * scale)
    step = (1e-4 * e_n[sel])[:, None] * v_u[sel]
    try:
        ahead = model.lyapunov_batch(xs[sel] + step)
        behind = model.lyapunov_batch(xs[sel] - step)
    except DsmotionError:
        return problems
    a, b = np.asarray(ahead), np.asarray(behind)
    up = np.isfinite(a) & np.isfinite(b) & (a > b * (1 + 1e-9)) & (a - b > 1e-300)
    for i in np.flatnonzero(up)[:2]:
        problems.append(
            f"V increases along f at {xs[sel][i].tolist()}: "
            f"{b[i]:.9g} (behind) -> {a[i]:.9g} (ahead)"
        )
    return problems


def _equilibrium_problems(model: Any, g: np.ndarray, u: np.ndarray, scale: float) -> list[str]:
    """The goal is the equilibrium: f(x*) is small against f at x* ± r·u (r = 1e-7 of the
    scale).  An equilibrium offset from the goal makes f nearly constant there, f(x*) included
    (a field that vanishes at x* passes, however it turns nearby)."""
    near = g + np.vstack([u[0], -u[0], u[1], -u[1]]) * (1e-7 * scale)
    pts = np.vstack([g[None, :], near])
    if not np.all(np.isfinite(pts)):
        return []
    fv, fok = _velocities(model, pts)
    good = fok & np.all(np.isfinite(fv), axis=1)
    if not (good[0] and np.any(good[1:])):
        return []
    dirs_f, n = _units(fv)
    top = float(np.max(n[1:][good[1:]]))
    # ... and points the same way on both sides (a field saturated by a speed limit
    # has |f| ≈ the limit everywhere, but still reverses across x*)
    same = any(
        good[j] and good[j + 1] and float(np.linalg.norm(dirs_f[j] + dirs_f[j + 1])) > 1.0
        for j in (1, 3)
    )
    if n[0] > 0.5 * top and n[0] > 1e-300 and same:
        return [
            f"the goal is not the equilibrium: f(x*) = {fv[0].tolist()}, and at most "
            f"|f| = {top:.3g} at distance {1e-7 * scale:.3g} from it"
        ]
    return []


def demo_problems(demos: Any) -> list[str]:
    """Why accepted demonstrations are invalid ([] when they are fine)."""
    problems = []
    if demos.n_demos < 1:
        problems.append("no demonstrations")
    d = demos.dim
    for i, tr in enumerate(demos):
        t, x, v = (np.asarray(a) for a in (tr.times, tr.positions, tr.velocities))
        if x.ndim != 2 or x.shape[1] != d or x.shape[0] < 2:
            problems.append(f"demo {i}: positions shape {x.shape}")
            continue
        if t.shape != (x.shape[0],) or v.shape != x.shape:
            problems.append(f"demo {i}: shapes t {t.shape} x {x.shape} v {v.shape}")
            continue
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(x)) and np.all(np.isfinite(v))):
            problems.append(f"demo {i}: non-finite values")
        if not np.all(np.diff(t) > 0):
            problems.append(f"demo {i}: times not increasing")
    if not np.all(np.isfinite(np.asarray(demos.goal))):
        problems.append("non-finite goal")
    return problems
