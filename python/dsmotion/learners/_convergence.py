"""Finite-time convergence checks shared by the learners (SEDS's repair, LMDS's base repair)."""

from __future__ import annotations

import numpy as np

from ._box import EVALUATION_SCALE, rk4_step, scaled_box

__all__ = ["arrivals", "box_starts", "reach_goal"]


def box_starts(demos, n: int, rng: np.random.Generator, n_faces: int = 0) -> np.ndarray:
    """``n`` starts uniform in the demonstrations' bounding box scaled 1.5× about its centre (the
    box of :func:`dsmotion.metrics.convergence_rate`), then ``n_faces`` uniform on that box's
    faces, both drawn from ``rng``; those within 1 % of the diagonal of the goal are dropped.

    The far field of a learned DS is often slowest at the box's rim, where a small slow region is
    easy for interior samples to miss (SEDS on LASA LShape: one start of the metric's 1000, 0.7 mm
    inside the top edge, crept at 0.8 mm/s): the face starts are for that."""
    lo, hi = demos.bounding_box()
    diag = float(np.linalg.norm(hi - lo))
    centre, half = scaled_box(demos, EVALUATION_SCALE)
    S = centre + half * rng.uniform(-1.0, 1.0, size=(n, demos.dim))
    if n_faces:
        U = rng.uniform(-1.0, 1.0, size=(n_faces, demos.dim))
        U[np.arange(n_faces), rng.integers(0, demos.dim, n_faces)] = rng.choice(
            [-1.0, 1.0], n_faces
        )
        S = np.vstack([S, centre + half * U])
    return S[np.linalg.norm(S - demos.goal, axis=1) > 0.01 * diag]


def reach_goal(model, starts, goal, tol, dt, n_steps, n_samples=8):
    """RK4 from every start (rows frozen once within ``tol`` of ``goal``).

    Returns
    -------
    reached : ndarray of bool, shape (n,)
    samples : ndarray, shape (n_failed, n_samples, d)
        Positions of the failed rows at ``n_samples`` evenly spaced times (the last is the end).
    """
    X = np.array(starts, dtype=np.float64, copy=True)
    reached = np.linalg.norm(X - goal, axis=1) <= tol
    active = np.flatnonzero(~reached)
    at = set(np.linspace(0, n_steps, n_samples + 1).astype(int)[1:].tolist())
    rec = []
    f = model.velocity_batch
    for k in range(1, n_steps + 1):
        if active.size == 0:
            break
        Y = rk4_step(f, X[active], dt)
        X[active] = Y
        hit = np.linalg.norm(Y - goal, axis=1) <= tol
        reached[active[hit]] = True
        active = active[~hit]
        if k in at:
            rec.append(X.copy())
    failed = ~reached
    if not failed.any():
        return reached, np.empty((0, n_samples, X.shape[1]))
    while len(rec) < n_samples:
        rec.append(X.copy())
    samples = np.stack([r[failed] for r in rec], axis=1)
    return reached, samples


def arrivals(model, starts, goal, tol, horizons, dt, speed_box=None):
    """RK4 from every start, each row up to its own horizon, frozen once within ``tol`` of ``goal``.

    All rows advance together through ``model.velocity_batch`` (4 core calls per step for the
    rows still moving), so the cost is that of the slowest row's steps, not of the rows' number.
    Each row's step is ``dt``, shortened where one step would cover more than a quarter of the
    remaining distance to the goal (h = min(dt, ‖x − x*‖ / (4‖f(x)‖)), at least dt/64): a field
    that approaches the goal steeply (a rate of 1/dt or more, e.g. a learned speed that stays high
    into a small braking radius) is then integrated stably instead of oscillating about the goal,
    which the flow itself never does.

    Parameters
    ----------
    model : VectorField
    starts : ndarray, shape (n, d)
    goal : ndarray, shape (d,)
    tol : float
    horizons : ndarray, shape (n,)
        Time allowed to each row (s).
    dt : float
        Step (s).
    speed_box : (lo, hi) or None
        Also return the largest ‖f‖ met at the stage points inside this box, and where.

    Returns
    -------
    times : ndarray, shape (n,)
        Arrival time of each row (the step's end time; NaN: not within its horizon).
    final : ndarray, shape (n,)
        Distance to the goal at arrival, or at the horizon (at the last finite state if the
        row went non-finite: such a row never arrives).
    max_speed : float, max_at : ndarray (d,) or None
        Only with ``speed_box``.
    """
    X = np.array(starts, dtype=np.float64, copy=True)
    goal = np.asarray(goal, dtype=np.float64)
    n = X.shape[0]
    horizons = np.asarray(horizons, dtype=np.float64)
    limit = np.maximum(np.ceil(horizons / dt - 1e-9).astype(int), 0)
    times = np.full(n, np.nan)
    dist = np.linalg.norm(X - goal, axis=1)
    times[dist <= tol] = 0.0
    active = np.flatnonzero(dist > tol)
    f = model.velocity_batch
    vmax, vat = 0.0, None

    def speed_seen(P, F):
        nonlocal vmax, vat
        if speed_box is None or P.shape[0] == 0:
            return
        inside = np.all((P >= speed_box[0]) & (P <= speed_box[1]), axis=1)
        if not inside.any():
            return
        s = np.linalg.norm(F[inside], axis=1)
        s = np.where(np.isfinite(s), s, np.inf)
        j = int(np.argmax(s))
        if s[j] > vmax:
            vmax, vat = float(s[j]), P[inside][j].copy()

    t = np.zeros(n)
    max_iter = 64 * (int(limit.max()) if n else 0) + 1
    k = 0
    while active.size and k < max_iter:
        k += 1
        Y = X[active]
        k1 = np.asarray(f(Y))
        speed_seen(Y, k1)
        r = np.linalg.norm(Y - goal, axis=1)
        v = np.linalg.norm(k1, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            h = np.where(v * dt > 0.25 * r, 0.25 * r / v, dt)
        h = np.clip(np.nan_to_num(h, nan=dt), dt / 64.0, dt)[:, None]
        Yn = rk4_step(f, Y, h, k1)
        ok = np.all(np.isfinite(Yn), axis=1)
        X[active[ok]] = Yn[ok]
        t[active] += h[:, 0]
        dn = np.linalg.norm(X[active] - goal, axis=1)
        hit = ok & (dn <= tol)
        times[active[hit]] = t[active[hit]]
        done = hit | ~ok | (t[active] >= horizons[active] - 1e-9 * dt)
        active = active[~done]
    final = np.linalg.norm(X - goal, axis=1)
    if speed_box is None:
        return times, final
    return times, final, vmax, vat
