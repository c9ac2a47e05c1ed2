"""One SEDS fit for a given K: restarts from the initial guesses, screened, the best optimised
further by L-BFGS-B (Liu & Nocedal 1989) on the unconstrained parametrisation, and the BIC used to
choose K."""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

from dsmotion import _progress
from dsmotion.core import SEDSModel
from dsmotion.learners._validation import invalid
from dsmotion.learners.seds import lbfgsb
from dsmotion.learners.seds.init import iter_guesses
from dsmotion.learners.seds.objective import SEDSObjective
from dsmotion.learners.seds.schedule import (
    PROBE_ITER,
    Dropped,
    coarse_iterations,
    preconditioned,
    run_lazily,
    screen_threads,
    stop_requested,
)
from dsmotion.learners.seds.training import RateSpec, TrainingSet

__all__ = [
    "KFit",
    "bic",
    "choose_k",
    "coarse",
    "diagonal_scale",
    "fit_k",
    "make_problem",
    "minimize_lbfgs",
    "model_from",
    "slope_penalty",
]


@dataclass
class KFit:
    """The state of one K's fit (updated in place by the convergence repair)."""

    value: float  #: J of ``theta`` (regulariser included)
    theta: np.ndarray
    n_iter: int  #: L-BFGS iterations spent on ``theta``
    best: int  #: index of the restart that was kept
    converged: bool  #: L-BFGS-B reported success on its last run
    message: str
    values: list[float]  #: J of every restart after screening
    inits: list[str]  #: names of the initial guesses
    n_eval: int  #: objective evaluations over all restarts and repairs
    params: dict[str, np.ndarray]  #: model parameters of ``theta`` (normalised units)
    problem: SEDSObjective  #: the objective ``theta`` minimises
    #: the cap on every ‖A_k‖_F (normalised units) of :func:`slope_penalty`; None: no cap
    max_slope: float | None = None

    def update(self, problem: SEDSObjective, theta: np.ndarray, value: float, res) -> None:
        """Continue from a further optimisation run ``res`` on ``problem``."""
        self.theta, self.value, self.problem = theta, value, problem
        self.params = problem.parameters(theta)
        self.converged, self.message = bool(res.success), str(res.message)
        self.n_eval += int(res.nfev)
        self.n_iter += int(res.nit)


def model_from(params: dict[str, np.ndarray], sx: float, sv: float, goal: np.ndarray) -> SEDSModel:
    """The core model in data units: μ = s_x μ' + x*, Σ = s_x² Σ', A = (s_v/s_x) A'."""
    return SEDSModel(
        params["priors"],
        sx * params["means"] + goal,
        sx * sx * params["covariances"],
        (sv / sx) * params["a"],
        goal,
    )


def make_problem(
    data: TrainingSet, K: int, p: SimpleNamespace, rate: RateSpec | None = None
) -> SEDSObjective:
    """The objective of ``data`` with K components and the regulariser ``rate`` (default the
    training set's)."""
    rate = data.rate if rate is None else rate
    return SEDSObjective(
        data.X,
        data.V,
        K,
        p.objective,
        weights=data.w,
        eps_a=p.eps_a,
        eps_sigma=p.eps_sigma,
        eps_s=p.eps_s,
        rate_points=rate.points,
        min_rate=rate.min_rate,
        rate_weight=p.rate_weight,
        far=rate.far,
    )


def slope_penalty(prob: SEDSObjective, theta: np.ndarray, cap: float) -> tuple[float, np.ndarray]:
    """R(θ) = Σ_k max(0, ‖A_k‖_F²/cap² − 1)² and its gradient over θ: a soft cap on the slopes.

    Without it the regression objectives have a descent direction that never ends: a component
    whose posterior h_k tails off over the data (its mean moving away, its prior or the other
    components' taking over) while ‖A_k‖ grows, so that h_k A_k (x − x*) stays what the data ask
    and its profile sharpens.  On three 60-sample arrays (tests/test_estimator_api.py) L-BFGS-B
    took one ‖A_k‖ to 2250 / T (T the longest duration) in 400 iterations; the check's RK4 step
    T/400 is unstable beyond h‖A‖ ≈ 2.8, and without a speed limit (LMDS's base) the first
    check's integration overflowed.  The cap keeps h‖A_k‖_F ≤ 2 at the default; LASA's fits
    stay below it (docs/seds.md §10).  A_k = (C_k − C_kᵀ) − B_kB_kᵀ − ε_A I, so with
    G = ∂R/∂A_k: ∂R/∂B_k = −(G + Gᵀ)B_k and ∂R/∂C_k = G − Gᵀ (lower triangles).

    R is 0 without building A when the bound ‖A_k‖_F ≤ ‖B_k‖²_F + ε_A√d + √2‖C_k‖_F is within
    the cap for every k (the usual case: it costs two sums over θ), first tried with the sums
    over all k (two dot products; on LASA it holds at every call of a fit).
    """
    K = prob.K
    tb, tc = theta[prob.slices["B"]], theta[prob.slices["C"]]
    if (
        float(np.dot(tb, tb)) + np.sqrt(2.0 * float(np.dot(tc, tc))) + prob.eps_a * np.sqrt(prob.d)
        <= cap
    ):  # ≥ max_k of the per-component bound below
        return 0.0, np.zeros_like(theta)
    b2 = np.sum(theta[prob.slices["B"]].reshape(K, -1) ** 2, axis=1)
    c2 = np.sum(theta[prob.slices["C"]].reshape(K, -1) ** 2, axis=1)
    if np.max(b2 + np.sqrt(2.0 * c2)) + prob.eps_a * np.sqrt(prob.d) <= cap:
        return 0.0, np.zeros_like(theta)
    b = prob.unpack(theta)
    B, C = b["B"], b["C"]
    A = (C - np.swapaxes(C, 1, 2)) - B @ np.swapaxes(B, 1, 2) - prob.eps_a * np.eye(prob.d)
    excess = np.maximum(0.0, np.sum(A * A, axis=(1, 2)) / (cap * cap) - 1.0)
    if not np.any(excess > 0):
        return 0.0, np.zeros_like(theta)
    G = (4.0 * excess / (cap * cap))[:, None, None] * A
    grads = {name: np.zeros_like(block) for name, block in b.items()}
    grads["B"] = -(G + np.swapaxes(G, 1, 2)) @ B
    grads["C"] = G - np.swapaxes(G, 1, 2)
    return float(np.sum(excess * excess)), prob.pack(grads)


def minimize_lbfgs(
    prob: SEDSObjective,
    theta0: np.ndarray,
    max_iter: int,
    tol: float,
    max_slope: float | None = None,
    scale: np.ndarray | None = None,
    callback: Callable[[int, np.ndarray], None] | None = None,
):
    """L-BFGS-B on θ, with :func:`slope_penalty` added when ``max_slope`` is given; a non-finite
    evaluation is reported as a huge value so the line search backs off.  With ``scale`` (a
    positive vector D, :func:`diagonal_scale`) it runs on φ = θ / D: a diagonal preconditioner,
    the same minimiser.  The loop is :func:`~dsmotion.learners.seds.lbfgsb.minimize` (SciPy's
    L-BFGS-B without its wrapper, the same iterates); ``callback(nit, θ)`` sees every iterate,
    and a fit on a thread whose :func:`~.schedule.stop_requested` is set stops with
    :class:`~.schedule.Dropped` at its next one.
    Returns (θ, J, the result: ``x`` (θ), ``fun``, ``nit``, ``nfev``, ``success``,
    ``message``)."""
    D = np.ones_like(theta0) if scale is None else scale

    def fun(phi: np.ndarray) -> tuple[float, np.ndarray]:
        th = phi * D
        J, g = prob.value_and_grad(th)
        if not (np.isfinite(J) and np.all(np.isfinite(g))):
            return 1e30, np.zeros_like(th)
        if max_slope is not None:
            r, gr = slope_penalty(prob, th, max_slope)
            J, g = J + r, g + gr
        return J, g * D

    stop = stop_requested()  # a further seed's fit that may be dropped (schedule.Dropped)

    def each(nit: int, phi: np.ndarray) -> None:
        if stop is not None and stop.is_set():
            raise Dropped("the first fit does not want this seed")
        if callback is not None:
            callback(nit, phi * D)

    watched = callback is not None or stop is not None
    res = lbfgsb.minimize(fun, theta0 / D, max_iter, tol, 1e-7, 20, each if watched else None)
    res.x = res.x * D
    theta, val = res.x, float(res.fun)
    if not (val < 1e30 and np.all(np.isfinite(theta))):
        theta, val = theta0, float(fun(theta0 / D)[0])
    return theta, val, res


#: Probes of :func:`diagonal_scale` (each one gradient evaluation per parameter of a component).
SCALE_PROBES = 4

#: :func:`diagonal_scale` raises every curvature estimate to at least this fraction of their
#: median (a flat or negative direction gets a bounded step).
SCALE_FLOOR = 1e-2

#: Relative finite-difference step of :func:`diagonal_scale`.
SCALE_STEP = 1e-4


def diagonal_scale(
    prob: SEDSObjective, theta: np.ndarray, probes: int = SCALE_PROBES
) -> tuple[np.ndarray | None, int]:
    """A diagonal preconditioner D for :func:`minimize_lbfgs`: D_i = 1/√|H_ii| from an
    estimate of the Hessian's diagonal at ``theta``, normalised to median 1 (None when a
    gradient is not finite there), and the objective evaluations it took.

    The curvatures of θ span five to six orders of magnitude (a narrow component's mean
    against a wide one's prior), and L-BFGS-B's first steps and the scalar γ of its initial
    matrix treat them alike, so the optimiser crawls (docs/seds.md §11).  The estimate is the
    one of Bekas, Kokiopoulou & Saad ("An estimator for the diagonal of a matrix", *Appl.
    Numer. Math.* 57, 2007) on a colouring: a probe perturbs parameter j of every component at
    once, each component with its own random sign, so diag(H)_i ≈ (v ⊙ Hv)_i / v_i² up to
    the couplings between components, which the signs average out; Hv is a forward difference
    of gradients.  ``probes`` × (parameters per component) gradient evaluations; the signs are
    drawn from a fixed generator, so a fit stays deterministic."""
    J0, g0 = prob.value_and_grad(theta)
    if not (np.isfinite(J0) and np.all(np.isfinite(g0))):
        return None, 1
    K = prob.K
    group = np.empty(theta.size, dtype=np.intp)
    comp = np.empty(theta.size, dtype=np.intp)
    offset = 0
    for sl in prob.slices.values():
        m = (sl.stop - sl.start) // K
        group[sl] = offset + np.tile(np.arange(m), K)
        comp[sl] = np.repeat(np.arange(K), m)
        offset += m
    h = SCALE_STEP * np.maximum(1.0, np.abs(theta))
    rng = np.random.default_rng(0x5EED5)
    acc = np.zeros_like(theta)
    n_eval = 1 + probes * offset
    for _ in range(probes):
        sign = rng.choice([-1.0, 1.0], size=K)[comp]
        for j in range(offset):
            on = group == j
            v = np.where(on, h * sign, 0.0)
            g = prob.value_and_grad(theta + v)[1]
            if not np.all(np.isfinite(g)):
                return None, n_eval
            acc[on] += (g[on] - g0[on]) / v[on]
    curv = np.abs(acc) / probes
    med = float(np.median(curv))
    if not med > 0:
        return None, n_eval
    D = 1.0 / np.sqrt(np.maximum(curv, SCALE_FLOOR * med))
    return D / np.median(D), n_eval


def coarse(data: TrainingSet) -> TrainingSet:
    """Every other training point of ``data`` (jittered copies included; the blocks of
    :func:`~dsmotion.learners.seds.training.training_data` follow each demonstration, so this is
    every other block along it), weights renormalised: the same weighted means to sampling
    error, at about half the objective's cost.  The rate points and the base set (the initial
    guesses) are the full set's."""
    w = data.w[::2]
    return TrainingSet(
        data.X[::2], data.V[::2], w / w.sum(), data.segments, data.rate, original=data.base
    )


def fit_k(
    data: TrainingSet,
    K: int,
    ss: np.random.SeedSequence,
    p: SimpleNamespace,
    probe: Callable[[SEDSObjective, np.ndarray], None] | None = None,
) -> KFit:
    """Every initial guess optimised for ``p.screen_iter`` iterations, the best continued up to
    ``p.max_iter`` in all (one guess: ``p.max_iter`` at once).

    ``probe(problem, θ)`` is shown the iterate of the full set's run at iteration
    :data:`~dsmotion.learners.seds.schedule.PROBE_ITER` (screening included), when the run gets
    there; it sees the run without changing it (:func:`~.repair.failure_probe`).

    The first :func:`~dsmotion.learners.seds.schedule.coarse_iterations` of them (screening
    included) minimise the objective of :func:`coarse`, the rest polish on the full set, so the
    value returned is the full objective's (docs/seds.md §11)."""
    prob = make_problem(data, K, p)
    n_coarse = coarse_iterations(data.X.shape[0], p.max_iter)
    first_data = coarse(data) if n_coarse else data
    first = make_problem(first_data, K, p) if n_coarse else prob
    cap = data.rate.max_slope
    screen = p.max_iter if p.n_restarts == 1 else min(p.screen_iter, p.max_iter)
    screen = min(screen, n_coarse) if n_coarse else screen

    def screened(guess: tuple[str, dict[str, np.ndarray]]):
        name, p0 = guess
        own = make_problem(first_data, K, p)  # its own kernel: one call at a time per kernel
        theta0 = own.blocks_from_parameters(
            p0["priors"], p0["means"], p0["covariances"], p0["a"], p0["s"]
        )
        return (*minimize_lbfgs(own, theta0, screen, p.tol, cap), name)

    with _progress.task(f"SEDS K={K}: initial guesses and their screening"):
        guesses = iter_guesses(data.base, K, ss, p.n_restarts, p.init, p.reg, p.eps_a)
        runs = [
            (val, th, res, name)
            for th, val, res, name in run_lazily(guesses, screened, screen_threads())
        ]
    n_eval = sum(int(r[2].nfev) for r in runs)
    values = [r[0] for r in runs]
    ib = int(np.argmin(values))
    val, theta, res, _ = runs[ib]
    n_iter = int(res.nit)
    if n_coarse:  # the coarse stage to n_coarse iterations, then the polish on the full set
        stages = [(first, n_coarse - screen, res.success), (prob, p.max_iter - n_coarse, False)]
    else:
        stages = [(prob, p.max_iter - screen, res.success)]
    with _progress.task(f"SEDS K={K}: optimising the best guess"):
        for stage, budget, done in stages:
            if budget > 0 and not done:
                D, k = diagonal_scale(stage, theta) if preconditioned() else (None, 0)
                each = _at_iteration(probe, stage, PROBE_ITER - n_iter) if stage is prob else None
                theta, val, res = minimize_lbfgs(stage, theta, budget, p.tol, cap, D, each)
                n_eval += int(res.nfev) + k
                n_iter += int(res.nit)
    return KFit(
        value=val,
        theta=theta,
        n_iter=n_iter,
        best=ib,
        converged=bool(res.success),
        message=str(res.message),
        values=values,
        inits=[r[3] for r in runs],
        n_eval=n_eval,
        params=prob.parameters(theta),
        problem=prob,
        max_slope=cap,
    )


def _at_iteration(
    probe: Callable[[SEDSObjective, np.ndarray], None] | None, prob: SEDSObjective, at: int
) -> Callable[[int, np.ndarray], None] | None:
    """A callback of :func:`minimize_lbfgs` that shows ``probe`` the iterate ``at`` of its run
    (None when there is no probe or ``at`` is not a later iterate)."""
    if probe is None or at < 1:
        return None

    def each(nit: int, theta: np.ndarray) -> None:
        if nit == at:
            probe(prob, theta)

    return each


def bic(fit: KFit, n: int, d: int, K: int, objective: str) -> float:
    """The Bayesian information criterion of ``fit`` (:class:`~dsmotion.learners.seds.SEDS`,
    ``n_components="bic"``)."""
    prob = fit.problem
    if objective == "likelihood":
        k = K * (1 + 2 * d + 2 * d * d) - 1
        nll = -float(np.dot(prob.weights, prob.log_likelihoods(fit.theta)))
        return float(2.0 * n * nll + k * np.log(n))
    k = K * (1 + 2 * d + d * (d + 1) // 2) - 1
    F = prob.velocities(fit.theta)
    mse = float(np.dot(prob.weights, np.sum((F - prob.V) ** 2, axis=1))) / d
    return float(n * d * np.log(max(mse, 1e-300)) + k * np.log(n))


#: SEDS's default K.  On data too small for it (2 distinct training points per component: a few
#: samples per demonstration) :func:`choose_k` uses the largest K the data support instead.
DEFAULT_K = 16


def choose_k(
    data: TrainingSet,
    n: int,
    d: int,
    step: int,
    ss: np.random.SeedSequence,
    p: SimpleNamespace,
    given: dict[str, Any],
    probe: Callable[[SEDSObjective, np.ndarray], None] | None = None,
) -> tuple[int, KFit, dict[int, float] | None]:
    """The fit for ``p.n_components``, or the BIC's choice in ``p.k_range`` (``given``: the
    parameters as given, for the messages; ``probe``: :func:`fit_k`'s, for a given K only).
    The default K (:data:`DEFAULT_K`) is capped at what the data support, 2 distinct training
    points per component; another K is refused there."""
    base = data.base
    n_distinct = int(np.unique(np.round(np.hstack([base.X, base.V]), 12), axis=0).shape[0])
    k_max_data = n_distinct // 2
    if p.n_components != "bic":
        K = int(p.n_components)
        if K > k_max_data and K == DEFAULT_K:  # the default, tuned on LASA's 1000-sample demos
            K = max(k_max_data, 1)
        if K > k_max_data:
            raise invalid(
                "n_components",
                given["n_components"],
                f"at most {k_max_data}: {K} components need at least {2 * K} distinct "
                f"training points, the demonstrations give {n_distinct} (subsample step "
                f"{step}); lower n_components or subsample",
            )
        return K, fit_k(data, K, ss, p, probe), None
    lo, hi = p.k_range
    if lo > k_max_data:
        raise invalid(
            "k_range",
            given["k_range"],
            f"within [1, {k_max_data}]: the data support at most {k_max_data} components "
            f"({n_distinct} distinct training points, 2 per component needed)",
        )
    hi = min(hi, k_max_data)
    bics: dict[int, float] = {}
    best: tuple[int, KFit] | None = None
    with _progress.task("SEDS: choosing K by BIC", total=hi - lo + 1) as task:
        for K, ssk in zip(range(lo, hi + 1), ss.spawn(hi - lo + 1)):
            fit = fit_k(data, K, ssk, p)
            bics[K] = bic(fit, n, d, K, p.objective)
            if best is None or bics[K] < bics[best[0]]:
                best = (K, fit)
            task.advance()
    assert best is not None
    return best[0], best[1], bics


def _blas_single_thread() -> contextlib.AbstractContextManager[Any]:
    """Limit BLAS to one thread while training, when ``threadpoolctl`` is installed.

    SciPy >= 1.15's L-BFGS-B calls BLAS level-1 routines on short vectors every iteration;
    with a multi-threaded OpenBLAS each call pays a thread wake-up, which made a fit ~10×
    slower here (scipy/scipy#22438, #23191).  The objective's own arrays are too small to
    gain from threads either.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - optional
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")
