"""The training set of a SEDS fit: subsampled, weighted points (:func:`training_data`) and the
points of the convergence regulariser (:func:`rate_spec`), in normalised coordinates."""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from dsmotion.data.demonstrations import Demonstrations
from dsmotion.errors import DemonstrationError
from dsmotion.learners._box import scaled_box

__all__ = ["JITTER_TAPER", "RateSpec", "TrainingSet", "jittered", "rate_spec", "training_data"]


@dataclass(frozen=True)
class RateSpec:
    """The convergence regulariser of a fit: points (None: no regulariser), λ and the mask, and
    the cap on the slopes ‖A_k‖_F (:func:`~dsmotion.learners.seds.fitting.slope_penalty`; None:
    no cap)."""

    points: np.ndarray | None
    min_rate: float
    far: np.ndarray | None
    max_slope: float | None = None


@dataclass(frozen=True)
class TrainingSet:
    """What every K's fit of one SEDS training run shares (positions over s_x, velocities over
    s_v, goal at 0)."""

    X: np.ndarray  #: (n, d) positions
    V: np.ndarray  #: (n, d) velocities
    w: np.ndarray  #: (n,) weights summing to 1
    segments: list[np.ndarray]  #: each demonstration's kept positions, in order
    rate: RateSpec
    #: the points before :func:`jittered` added copies (None: these are they); the initial
    #: guesses and the count of distinct points use them
    original: TrainingSet | None = None

    @property
    def base(self) -> TrainingSet:
        """The training set without jittered copies."""
        return self if self.original is None else self.original


def training_data(demos: Demonstrations, goal: np.ndarray, p: SimpleNamespace):
    """Goal-centred training points with weights that make weighted means estimate the
    means over all the demonstrations' samples.

    Each demonstration is cut into blocks of ``step`` consecutive samples (``p.subsample``, or
    for ``"auto"`` the smallest step that leaves about ``p.max_points`` blocks).  A block holding
    a *slow* sample (speed below ``p.slow_fraction`` × the demonstration's median speed: the
    start from rest, the arrival) is kept whole, each sample with weight 1; any other block
    is represented by its middle sample with weight equal to the block's length (a
    demonstration that would keep more than :data:`SLOW_CAP` × its share of ``max_points`` has
    its slow blocks thinned).  The
    relative error of ē varies fastest at the slow samples, which is where a plain
    every-``step``-th subsample estimates the full-data objective worst.

    Returns
    -------
    X, V : ndarray, shape (n, d)
    w : ndarray, shape (n,)
        Weights summing to 1.
    segments : list of ndarray
        The kept points of each demonstration, in order (for the split initialisation).
    step : int
    """
    total = sum(tr.n_points for tr in demos)
    auto = p.subsample == "auto"
    step = max(1, -(-total // p.max_points)) if auto else int(p.subsample)
    xs, vs, ws = [], [], []
    for tr in demos:
        P = np.asarray(tr.positions, dtype=np.float64) - goal
        Vt = np.asarray(tr.velocities, dtype=np.float64)
        cap = max(1, int(SLOW_CAP * p.max_points * tr.n_points / total)) if auto else None
        ii, wts = _blocks(np.linalg.norm(Vt, axis=1), step, p.slow_fraction, cap)
        xs.append(P[ii])
        vs.append(Vt[ii])
        ws.append(wts)
    X, V, w = np.concatenate(xs), np.concatenate(vs), np.concatenate(ws)
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(V))):
        raise DemonstrationError("the demonstrations contain NaN or Inf positions or velocities")
    return X, V, w / w.sum(), list(xs), step


#: With ``subsample="auto"`` a demonstration keeps at most this many times its share of
#: ``max_points`` (its samples over all the samples): past it, its slow blocks are thinned to
#: every ``s``-th sample (weight ``s``), ``s`` the smallest that brings it under.  Two 100 s
#: recordings at 1 kHz kept 121 157 points whole (the slow start and arrival of a minimum-jerk
#: reach last seconds there), and each objective evaluation took 62 ms instead of 0.7 ms.  The
#: most any LASA, realistic or unseen set keeps is 5.2× its share (``long_1khz_20s``), so they
#: are unchanged.
SLOW_CAP = 8.0


def _blocks(speed: np.ndarray, step: int, slow_fraction: float, cap: int | None = None):
    """Indices and weights of one demonstration's kept samples (:func:`training_data`), at most
    about ``cap`` of them (None: no cap)."""
    T = speed.shape[0]
    if slow_fraction > 0 and step > 1:
        slow = speed < slow_fraction * float(np.median(speed))
    else:
        slow = np.zeros(T, dtype=bool)
    starts = np.arange(0, T, step)
    ends = np.minimum(starts + step, T)
    has_slow = np.add.reduceat(slow.astype(np.int64), starts) > 0
    n_slow, n_fast = int(np.sum((ends - starts)[has_slow])), int(np.sum(~has_slow))
    thin = 1  # a slow block keeps every thin-th sample, each weighing the samples it stands for
    if cap is not None and n_slow + n_fast > cap:
        thin = -(-n_slow // max(1, cap - n_fast))
    idx: list[np.ndarray] = []
    wts: list[np.ndarray] = []
    for b0, b1, sl in zip(starts, ends, has_slow):
        if sl:
            sub = np.arange(b0, b1, thin)
            idx.append(sub)
            wts.append(np.minimum(thin, b1 - sub).astype(np.float64))
        else:
            idx.append(np.array([(b0 + b1 - 1) // 2]))
            wts.append(np.array([float(b1 - b0)]))
    return np.concatenate(idx), np.concatenate(wts)


def rate_spec(
    demos: Demonstrations,
    goal: np.ndarray,
    Xn: np.ndarray,
    sx: float,
    sv: float,
    p: SimpleNamespace,
    seed: int,
    E: np.ndarray | None = None,
) -> RateSpec:
    """Rate points of the regulariser (normalised units), λ' (normalised rate) and the mask.

    Uniform in the demonstrations' bounding box scaled 1.5× about its centre; a point counts
    (mask 1) when it is farther than ``p.rate_exclusion`` × diagonal from every training point;
    points that close to the goal are dropped.  Then ``p.n_goal_rate_points`` about the goal and
    the extra points ``E`` (data units about ``goal``), which always count.  The slope cap is
    ``p.max_slope`` / (longest duration), normalised."""
    duration = float(np.mean(demos.durations()))
    lam = p.min_rate / duration * sx / sv if duration > 0 else 0.0
    longest = float(np.max(demos.durations()))
    cap = None if p.max_slope is None or not longest > 0 else p.max_slope / longest * sx / sv
    if (
        (p.n_rate_points == 0 and p.n_goal_rate_points == 0 and E is None)
        or p.rate_weight == 0
        or lam == 0
    ):
        return RateSpec(None, lam, None, cap)
    from scipy.spatial import cKDTree

    centre, half = scaled_box(demos)  # the 1.5x evaluation box
    diag = demos.bounding_box_diagonal()
    half = np.maximum(half, 0.05 * diag)  # a flat box (collinear data) still gets a volume
    rng = np.random.default_rng(np.random.SeedSequence([seed, 7]))
    U = (centre - goal + half * rng.uniform(-1.0, 1.0, size=(p.n_rate_points, Xn.shape[1]))) / sx
    excl = max(p.rate_exclusion * diag / sx, 1e-12)
    U = U[np.linalg.norm(U, axis=1) > excl]
    far = (cKDTree(Xn).query(U)[0] > excl).astype(np.float64) if U.shape[0] else np.zeros(0)
    if p.n_goal_rate_points:
        S = rng.standard_normal((p.n_goal_rate_points, Xn.shape[1]))
        r = p.goal_rate_radius * diag / sx * np.exp(rng.uniform(np.log(0.05), 0.0, S.shape[0]))
        S *= (r / np.maximum(np.linalg.norm(S, axis=1), 1e-300))[:, None]
        U, far = np.vstack([U, S]), np.concatenate([far, np.ones(S.shape[0])])
    if E is not None:
        En = (E - goal) / sx
        En = En[np.linalg.norm(En, axis=1) > 1e-12]
        U, far = np.vstack([U, En]), np.concatenate([far, np.ones(En.shape[0])])
    if U.shape[0] == 0:
        return RateSpec(None, lam, None, cap)
    return RateSpec(U, lam, far, cap)


#: A jittered copy is displaced by at most this fraction of its point's distance to the goal
#: (:func:`jittered`).
JITTER_TAPER = 0.1


def jittered(
    data: TrainingSet, sigma: float, copies: int, weight: float, rng: np.random.Generator
) -> TrainingSet:
    """``data`` with ``copies`` noisy copies of every point added, each displaced by Gaussian
    noise *across* its velocity (the component along ẋ removed) and carrying its velocity and
    ``weight`` × its weight.  The noise's standard deviation is ``sigma`` (normalised units), or
    :data:`JITTER_TAPER` × the point's distance to the goal where that is smaller.

    Training with input noise is a smoothness prior (C. M. Bishop, "Training with noise is
    equivalent to Tikhonov regularization", *Neural Computation* 7(1), 1995): the field a few
    millimetres beside a demonstration is asked to move like the demonstration.  The copies
    stay on the demonstration's own arc, so they do not blur the fit along it.  Near the goal
    a sideways step of σ turns the right direction by about σ/‖x‖, so there the copy's
    velocity would be wrong: the taper keeps that angle below 0.1 rad.  Measured on LASA's
    split protocol (docs/seds.md §10)."""
    X, V, w = data.X, data.V, data.w
    vh = V / np.maximum(np.linalg.norm(V, axis=1, keepdims=True), 1e-300)
    spread = np.minimum(sigma, JITTER_TAPER * np.linalg.norm(X, axis=1))[:, None]
    xs, vs, ws = [X], [V], [w]
    for _ in range(copies):
        z = rng.standard_normal(X.shape)
        z -= np.sum(z * vh, axis=1, keepdims=True) * vh
        xs.append(X + spread * z)
        vs.append(V)
        ws.append(w * weight)
    W = np.concatenate(ws)
    return TrainingSet(
        np.vstack(xs), np.vstack(vs), W / W.sum(), data.segments, data.rate, original=data
    )
