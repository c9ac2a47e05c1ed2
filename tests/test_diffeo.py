"""Diffeomorphic DS learner (dsmotion.learners.diffeo): fast diffeomorphic matching, the cosine
refinement, the Φ(0) = 0 correction, stability checks, speed profiles and option checking."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

import dsmotion
from dsmotion import INVERTIBILITY_BOUND, DiffeomorphicDS, SpeedModulatedDS
from dsmotion.data import Demonstrations, load_lasa
from dsmotion.errors import (
    DemonstrationError,
    InvalidInputError,
    InvalidParameterError,
    NotFittedError,
)
from dsmotion.learners import make_learner
from dsmotion.learners.diffeo import (
    SPEED_FLOOR_FRACTION,
    CurveWarning,
    Diffeomorphic,
    curves,
    fdm,
    objective,
)
from dsmotion.metrics import convergence_rate, cosine_similarity
from dsmotion.rollout import rollout

B = INVERTIBILITY_BOUND


def bare(**options):
    """The learner without rest trimming, speed profile and speed limit (the diffeomorphic DS itself),
    for the tests of the matching's structure; the defaults are tested below."""
    return Diffeomorphic(
        **{"speed": None, "speed_limit_factor": None, "trim_rest": False, **options}
    )


# --------------------------------------------------------------------------
# data
# --------------------------------------------------------------------------
def spiral_demos(
    n_demos: int = 1, n: int = 400, T: float = 4.0, noise: float = 0.0, seed: int = 0
) -> Demonstrations:
    """x(τ) = 30 (1 − τ) [cos(πτ/1.5), sin(πτ/1.5)] + offset: a smooth arc of 120° spiralling into the goal,
    sampled with a smooth (minimum-jerk-like) time law."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, T, n)
    u = t / T
    tau = 10 * u**3 - 15 * u**4 + 6 * u**5
    goal = np.array([5.0, -3.0])
    pos = []
    for i in range(n_demos):
        r0 = 30.0 * (1.0 + 0.05 * i)
        th = np.pi * tau / 1.5 + 0.05 * i
        P = np.column_stack([r0 * (1 - tau) * np.cos(th), r0 * (1 - tau) * np.sin(th)]) + goal
        if noise:
            P[1:-1] += noise * rng.normal(size=P[1:-1].shape)
        pos.append(P)
    return Demonstrations.from_arrays(pos, times_list=[t] * n_demos, goal=goal)


def helix_demos(n: int = 400, T: float = 3.0) -> Demonstrations:
    """A 3-D arc: a half turn of a shrinking helix that ends at the goal."""
    t = np.linspace(0.0, T, n)
    u = t / T
    tau = 3 * u**2 - 2 * u**3
    r = 0.4 * (1 - tau)
    P = np.column_stack([r * np.cos(np.pi * tau), r * np.sin(np.pi * tau), 0.3 * (1 - tau) ** 1.5])
    goal = np.array([0.5, 0.0, 0.2])
    return Demonstrations.from_arrays([P + goal], times_list=[t], goal=goal)


@pytest.fixture(scope="module")
def angle():
    return load_lasa("Angle")


@pytest.fixture(scope="module")
def angle_fit(angle):
    learner = bare()
    model = learner.fit(angle)
    return learner, model


def distance_to_polyline(points: np.ndarray, curve: np.ndarray) -> np.ndarray:
    """Distance of each point to the polyline through ``curve``."""
    A, Bq = curve[:-1], curve[1:]
    D = Bq - A
    L2 = np.maximum(np.einsum("ij,ij->i", D, D), 1e-300)
    out = np.empty(points.shape[0])
    for i, p in enumerate(points):
        s = np.clip(np.einsum("ij,ij->i", p - A, D) / L2, 0.0, 1.0)
        out[i] = np.min(np.linalg.norm(A + s[:, None] * D - p, axis=1))
    return out


def grid_around(demos: Demonstrations, n: int, scale: float = 1.5) -> np.ndarray:
    lo, hi = demos.bounding_box()
    c, h = 0.5 * (lo + hi), 0.5 * scale * (hi - lo)
    axes = [np.linspace(c[i] - h[i], c[i] + h[i], n) for i in range(demos.dim)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, demos.dim)


def scaled(model: DiffeomorphicDS, X: np.ndarray) -> np.ndarray:
    S = np.asarray(model.params["scaling"], dtype=float)
    return (X - np.asarray(model.goal)) @ S.T


def assert_stable_structure(model: DiffeomorphicDS, demos: Demonstrations, margin: float) -> None:
    """ρ‖v‖ ≤ margin·B, Φ(0) = 0, f(x*) = 0, det J_Φ > 0 on a grid (at z and at Φ⁻¹(z))."""
    chain = model.chain
    ratios = np.asarray(chain.rhos) * np.linalg.norm(np.asarray(chain.vectors), axis=1)
    assert np.all(ratios <= margin * B * (1 + 1e-12)), ratios.max() / B
    assert chain.max_bound_ratio() < B
    d = demos.dim
    assert np.linalg.norm(chain.forward(np.zeros(d))) <= 1e-12
    size = demos.bounding_box_diagonal()
    assert np.linalg.norm(model.velocity(np.asarray(model.goal))) <= 1e-9 * size
    Z = scaled(model, grid_around(demos, 45 if d == 2 else 14))
    assert np.all(np.asarray(chain.jacobian_determinant_batch(Z)) > 0)
    assert np.all(
        np.asarray(chain.jacobian_determinant_batch(np.asarray(chain.inverse_batch(Z)))) > 0
    )


# --------------------------------------------------------------------------
# the heuristic
# --------------------------------------------------------------------------
def test_heuristic_reproduces_a_known_curve():
    demos = spiral_demos()
    learner = bare()
    model = learner.fit(demos)
    assert isinstance(model, DiffeomorphicDS)
    res = learner.result_
    assert (
        res.max_error < 0.03
    )  # scaled units (the data are of unit size; ρ ≤ rho_max limits detail)
    assert res.max_error_history[0] > 0.3  # the straight line was far from the curve
    curve = demos[0].positions
    size = demos.bounding_box_diagonal()
    T = demos[0].duration
    r = rollout(model, curve[0], dt=T / 400, n_steps=1600, goal=demos.goal)
    assert r.reached_goal
    dist = distance_to_polyline(r.positions, curve)
    assert dist.max() < 0.01 * size, dist.max() / size
    assert cosine_similarity(model, demos) > 0.99
    assert_stable_structure(model, demos, margin=max(learner.safety))


def test_time_scaling_matches_the_duration():
    demos = spiral_demos(T=4.0)
    learner = bare()
    model = learner.fit(demos)
    curve = demos[0].positions
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(curve, axis=0), axis=1))])
    t99 = float(np.interp(0.99 * s[-1], s, demos[0].times))
    r = rollout(model, curve[0], dt=t99 / 2000, n_steps=4000)
    # progress along the demonstration: arc length of each rollout point's nearest curve point
    idx = (
        np.argmin(np.linalg.norm(r.positions[:, None, :] - curve[None, ::4, :], axis=2), axis=1) * 4
    )
    t_reach = r.times[np.argmax(s[np.minimum(idx, len(s) - 1)] >= 0.99 * s[-1])]
    assert abs(t_reach - t99) < 0.1 * t99, (t_reach, t99)
    assert np.allclose(model.params["base"], learner.result_.base_rate * np.eye(2))
    # without time scaling the base is the identity
    plain = bare(time_scaling=False).fit(demos)
    assert np.allclose(plain.params.get("base", np.eye(2)), np.eye(2))


def test_three_dimensional_curve():
    demos = helix_demos()
    learner = bare()
    model = learner.fit(demos)
    assert model.dim == 3
    assert learner.result_.max_error < 0.05
    assert cosine_similarity(model, demos) > 0.98
    assert_stable_structure(model, demos, margin=max(learner.safety))
    curve = demos[0].positions
    r = rollout(model, curve[0], dt=demos[0].duration / 300, n_steps=1200, goal=demos.goal)
    assert r.reached_goal
    assert distance_to_polyline(r.positions, curve).max() < 0.03 * demos.bounding_box_diagonal()
    assert convergence_rate(model, demos, n_starts=100, n_steps=1000) == 1.0


def test_three_dimensional_refinement():
    demos = helix_demos()
    learner = bare(n_translations=40, refine=True, refine_maxiter=8, refine_points=40)
    model = learner.fit(demos)
    assert learner.result_.refine_evaluations > 1
    assert (
        learner.result_.refine_cosine_after >= learner.result_.refine_cosine_before
        or not learner.result_.refined
    )
    assert_stable_structure(model, demos, margin=learner.refine_safety)


def test_greedy_match_vectorised_step_and_schedule():
    # one translation matches a target made by one translation of the source
    rng = np.random.default_rng(3)
    src = np.column_stack([np.linspace(1, 0, 200), np.zeros(200)])
    tgt = fdm.apply_translation(src, np.array([0.5, 0.0]), np.array([0.0, 0.2]), 2.0)
    m = fdm.greedy_match(tgt, src, 60, (0.9, 0.9), (0.9, 0.9), 1e-4)
    assert m.max_errors[-1] < 1e-3
    assert np.all(np.diff(m.rms_errors) <= 1e-12)  # every step reduces the curve error
    assert np.allclose(fdm.schedule((0.33, 0.9), 3), [0.33, 0.615, 0.9])
    ratios = m.rhos * np.linalg.norm(m.vectors, axis=1)
    assert np.all(ratios <= 0.9 * B * (1 + 1e-12))
    # the curve in the result is the chain applied to the source
    ch = fdm.chain_from_arrays(m.centers, m.vectors, m.rhos, 2)
    assert np.allclose(ch.forward_batch(src), m.curve, atol=1e-12)
    del rng


def test_phi0_correction_is_exact():
    rng = np.random.default_rng(7)
    C = rng.normal(size=(5, 2))
    V = 0.1 * rng.normal(size=(5, 2))
    R = np.full(5, 1.5)
    curve = rng.normal(size=(50, 2))
    C2, V2, R2, _, resid = fdm.zero_correction(C, V, R, curve, curve, 0.75)
    assert len(R2) == 6
    assert resid == 0.0
    ch = fdm.chain_from_arrays(C2, V2, R2, 2)
    assert np.linalg.norm(ch.forward(np.zeros(2))) <= 1e-12
    assert R2[-1] * np.linalg.norm(V2[-1]) <= 0.75 * B * (1 + 1e-12)


# --------------------------------------------------------------------------
# LASA
# --------------------------------------------------------------------------
def test_lasa_shape_heuristic(angle, angle_fit):
    learner, model = angle_fit
    assert_stable_structure(model, angle, margin=max(learner.safety))
    assert cosine_similarity(model, angle) > 0.97
    # fixed-step RK4 as in the benchmark (500 steps over 5x the longest demonstration)
    assert convergence_rate(model, angle, n_starts=300, n_steps=500) == 1.0
    md = learner.metadata_
    json.dumps(md)
    assert md["method"] == "diffeo" and md["n_translations"] == len(model.chain.rhos)
    back = dsmotion.model_from_json(model.to_json(metadata=md))
    X = angle.stacked()[0][::50]
    assert np.allclose(back.velocity_batch(X), model.velocity_batch(X), rtol=1e-12, atol=1e-12)


def test_refinement_respects_the_bound_and_raises_the_cosine():
    demos = load_lasa("GShape")[[0, 2, 4]]
    learner = make_learner(
        "diffeo_refined",
        speed=None,
        speed_limit_factor=None,
        trim_rest=False,
        safety=(0.6, 0.5),
        refine_safety=0.7,
        refine_maxiter=15,
        refine_points=25,
    )
    assert learner.refine
    model = learner.fit(demos)
    res = learner.result_
    assert res.refined and res.refine_cosine_after > res.refine_cosine_before
    # every translation, refined or not, is within the 0.7 margin (greedy ones were within 0.6)
    assert_stable_structure(model, demos, margin=0.7)
    heur = bare(safety=(0.6, 0.5)).fit(demos)
    assert cosine_similarity(model, demos) > cosine_similarity(heur, demos)
    # (this chain needs finer RK4 steps than the benchmark's 500 to be integrated faithfully)
    assert convergence_rate(model, demos, n_starts=100, n_steps=1000) == 1.0
    json.dumps(learner.metadata_)


def test_reparametrisation_cannot_break_the_bound():
    rng = np.random.default_rng(11)
    Z = rng.normal(size=(10, 2))
    E = rng.normal(size=(10, 2))
    E /= np.linalg.norm(E, axis=1)[:, None]
    obj = objective.CosineObjective(Z, E, np.ones(2), 20, 0.8)
    for scale in (1e-3, 1.0, 1e3, 1e8):
        theta = scale * rng.normal(size=20 * 5)
        _, V, R, _, _ = obj.unpack(theta)
        ok = np.isfinite(R) & (R > 0)
        ratio = R[ok] * np.linalg.norm(V[ok], axis=1)
        assert np.all(ratio <= 0.8 * B * (1 + 1e-12)) and np.all(ratio < B)
        # a chain the core accepts, whenever ρ is in the range the objective evaluates
        inside = ok & (R > 1e-8) & (R < 1e8)
        if inside.any():
            fdm.chain_from_arrays(np.zeros((inside.sum(), 2)), V[inside], R[inside], 2)


@pytest.mark.parametrize("d, corr", [(2, None), (2, 0.3), (3, 0.4)])
def test_refinement_gradient_matches_finite_differences(d, corr):
    rng = np.random.default_rng(d)
    K, N = 5, 30
    C = 0.5 * rng.normal(size=(K, d))
    V = 0.3 * rng.normal(size=(K, d))
    R = 0.5 * B / np.linalg.norm(V, axis=1) * rng.uniform(0.2, 0.9, K)
    Z = rng.normal(size=(N, d))
    E = rng.normal(size=(N, d))
    E /= np.linalg.norm(E, axis=1)[:, None]
    obj = objective.CosineObjective(
        Z,
        E,
        np.array([2.0, 0.5, 1.3][:d]),
        K,
        0.9,
        correction_rho=corr,
        correction_c0=0.1,
        penalty=0.5,
    )
    th = obj.pack(C, V, R)
    f0, g = obj.value_and_grad(th)
    assert obj.n_rejected == 0
    h = 1e-6
    gn = np.array(
        [
            (obj.value_and_grad(th + h * e)[0] - obj.value_and_grad(th - h * e)[0]) / (2 * h)
            for e in np.eye(th.size)
        ]
    )
    assert np.allclose(g, gn, atol=1e-7 * max(1.0, np.abs(gn).max()))
    # the value is the mean cosine of the corrected chain (plus the penalty)
    o = objective._walk_origin(*obj.unpack(th)[:3])[-1]
    assert math.isclose(f0, -np.mean(obj.cosines(th)) + 0.5 * float(o @ o), rel_tol=1e-12)


# --------------------------------------------------------------------------
# speed
# --------------------------------------------------------------------------
@pytest.mark.parametrize("speed", ["constant", "learned"])
def test_speed_profiles(angle, angle_fit, speed):
    learner, base = angle_fit
    model = learner.with_speed(angle, speed)
    assert isinstance(model, SpeedModulatedDS)
    X, V = angle.stacked()
    sp = np.linalg.norm(model.velocity_batch(X[::20]), axis=1)
    demo_sp = np.linalg.norm(V[::20], axis=1)
    floor = SPEED_FLOOR_FRACTION * np.mean([tr.arc_length() / tr.duration for tr in angle])
    far = np.linalg.norm(X[::20] - angle.goal, axis=1) > 0.1 * angle.bounding_box_diagonal()
    assert np.all(sp[far] >= floor * 0.999)
    if speed == "learned":
        assert np.corrcoef(sp, demo_sp)[0, 1] > 0.8
    # the direction is that of the diffeomorphic DS
    F = base.velocity_batch(X[::20])
    cos = np.einsum("ij,ij->i", F, model.velocity_batch(X[::20])) / (
        np.linalg.norm(F, axis=1) * sp + 1e-300
    )
    assert np.all(cos[sp > 0] > 1 - 1e-9)
    assert convergence_rate(model, angle, n_starts=200, n_steps=400) == 1.0


def test_speed_option_in_fit(angle):
    model = bare(speed="constant", brake_radius=2.0, speed_floor=1.0).fit(angle[[0, 1]])
    assert isinstance(model, SpeedModulatedDS)
    assert model.params["brake_radius"] == 2.0 and model.params["floor"] == 1.0


# --------------------------------------------------------------------------
# bad curves and bad options
# --------------------------------------------------------------------------
def doubling_back_demos() -> Demonstrations:
    t = np.linspace(0, 2, 300)
    u = t / 2
    x = np.where(u < 0.5, 1 + 2 * u, 2 - 4 * (u - 0.5))  # 1 → 2 → 0 along the x axis
    y = 0.02 * np.sin(np.pi * u)
    return Demonstrations.from_arrays([np.column_stack([x, y])], times_list=[t], goal=[0.0, 0.0])


def looping_demos() -> Demonstrations:
    """A prolate cycloid x = s − 2 sin s, y = 2 − 2 cos s, s ∈ [−2.5, 3]: one loop (crossing near s = ±1.9)."""
    t = np.linspace(0, 3, 400)
    s = -2.5 + 5.5 * t / 3
    P = np.column_stack([s - 2 * np.sin(s), 2 - 2 * np.cos(s)])
    P -= P[-1]
    return Demonstrations.from_arrays([P], times_list=[t], goal=[0.0, 0.0])


@pytest.mark.parametrize(
    "make, word", [(doubling_back_demos, "doubles back"), (looping_demos, "self-intersects")]
)
def test_bad_mean_curve_warns_and_still_gives_a_stable_model(make, word):
    demos = make()
    learner = bare(n_translations=60)
    with pytest.warns(CurveWarning, match=word):
        model = learner.fit(demos)
    assert learner.result_.curve_problems
    assert_stable_structure(model, demos, margin=max(learner.safety))
    assert convergence_rate(model, demos, n_starts=100, n_steps=1000) == 1.0
    with pytest.raises(DemonstrationError, match=word):
        bare(on_bad_curve="raise").fit(demos)


def test_good_curves_do_not_warn():
    with warnings.catch_warnings():
        warnings.simplefilter("error", CurveWarning)
        bare(n_translations=20).fit(spiral_demos(n_demos=3, noise=0.01))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n_translations": 0},
        {"n_translations": 2.5},
        {"beta": 0.0},
        {"beta": (0.3, 1.5)},
        {"beta": (0.3,)},
        {"beta": "big"},
        {"safety": 1.0},
        {"safety": (0.9, -0.1)},
        {"n_points": 3},
        {"tol": -1.0},
        {"tol": float("nan")},
        {"rho_min": 0.0},
        {"rho_max": 0.01},
        {"mean_mode": "space"},
        {"time_law": None},
        {"scaling": "log"},
        {"time_scaling": "yes"},
        {"refine": 1},
        {"refine_safety": 1.0},
        {"refine_maxiter": 0},
        {"refine_penalty": -1.0},
        {"speed": "fast"},
        {"speed": True},
        {"speed_floor": 0.0},
        {"brake_radius": -1.0},
        {"on_bad_curve": "ignore"},
    ],
)
def test_bad_options_are_rejected(kwargs):
    with pytest.raises(InvalidParameterError, match=next(iter(kwargs))):
        Diffeomorphic(**kwargs)


def test_bad_inputs_are_rejected(angle):
    with pytest.raises(InvalidInputError, match="demonstrations"):
        Diffeomorphic().fit("Angle")
    with pytest.raises(InvalidInputError, match="dt"):  # position arrays need their times
        Diffeomorphic().fit(np.zeros((10, 2)))
    learner = Diffeomorphic()
    with pytest.raises(NotFittedError):
        learner.with_speed(angle, "learned")
    still = Demonstrations.from_arrays([np.zeros((20, 2))], dt=0.1, goal=[0.0, 0.0])
    with pytest.raises(DemonstrationError):
        Diffeomorphic().fit(still)
    learner.fit(angle[[0]])
    with pytest.raises(InvalidParameterError, match="speed"):
        learner.with_speed(angle, "slow")


# --------------------------------------------------------------------------
# defaults (issue 10): learned speed, speed limit, acceptance, scale, resting starts
# --------------------------------------------------------------------------
def test_default_model_is_the_learned_speed_under_the_speed_limit(angle):
    from dsmotion.learners._prepare import peak_speed

    learner = Diffeomorphic()
    model = learner.fit(angle)
    assert isinstance(model, dsmotion.SpeedLimitedDS)
    assert isinstance(model.base, SpeedModulatedDS)
    assert learner.result_.speed == "learned"
    vmax = 1.25 * peak_speed(angle)
    assert model.max_speed == pytest.approx(vmax, rel=1e-12)
    assert learner.result_.accepted is True
    assert learner.result_.acceptance.peak_speed_ratio <= 1.25 + 1e-9
    json.dumps(learner.metadata_)  # the report is in the JSON-able summary
    assert learner.metadata_["acceptance"]["accepted"] is True


@pytest.mark.parametrize("scale", [1e200, 1e-200])
def test_extreme_units_fit_without_complaint(scale):
    """Regression: at 1e200 the arc-length resampling overflowed and the fit raised
    'times must be strictly increasing'; the fit now works on normalised data."""
    demos = spiral_demos()
    big = Demonstrations.from_arrays(
        [tr.positions * scale for tr in demos], times_list=[demos[0].times], goal=demos.goal * scale
    )
    ref = bare(trim_rest=True).fit(demos)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # scipy's Savitzky-Golay residuals at 1e200
        model = bare(trim_rest=True).fit(big)
    X = demos[0].positions[::10]
    F0 = ref.velocity_batch(X)
    F1 = model.velocity_batch(X * scale) / scale
    assert np.max(np.abs(F1 - F0)) <= 1e-9 * np.max(np.abs(F0))


def resting_reach_demos(
    jitter: float = 2e-4, loop: bool = False, n: int = 5, seed: int = 0
) -> Demonstrations:
    """3-D minimum-jerk reaches at 1 kHz (metres) that rest 0.5 s before and 0.3 s after moving,
    with ±``jitter`` of sensor jitter while at rest; with ``loop`` the path makes a loop of 10 cm."""
    rng = np.random.default_rng(seed)
    goal = np.array([0.5, 0.0, 0.3])
    pos, times = [], []
    for _ in range(n):
        start = np.array([0.3, 0.25, 0.5]) + 0.02 * rng.standard_normal(3)
        t = np.arange(0.0, 2.3, 1e-3)
        tau = np.clip((t - 0.5) / 1.5, 0.0, 1.0)
        s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
        x = start + s[:, None] * (goal - start)
        if (
            loop
        ):  # a prolate cycloid in a plane through the line: x = L s − r sin a, y = r (1 + cos a),
            # a = 2πs − π: one loop about s = 1/2 (2πr/L ≈ 1.7 > 1)
            b = (goal - start) / np.linalg.norm(goal - start)
            nrm = np.cross(b, [0.0, 0.0, 1.0])
            nrm /= np.linalg.norm(nrm)
            a = 2 * np.pi * s - np.pi
            x += 0.1 * (-np.sin(a)[:, None] * b + (1 + np.cos(a))[:, None] * nrm)
        rest = (t < 0.5) | (t > 2.0)
        x[rest] += jitter * rng.uniform(-1, 1, size=(int(rest.sum()), 3))
        pos.append(x)
        times.append(t)
    return Demonstrations.from_arrays(pos, times_list=times, goal=goal)


@pytest.mark.parametrize("trim", [True, False])
def test_resting_jitter_is_not_a_bad_curve(trim):
    """Regression (issue 10): the 0.2 mm jitter of a resting start made the mean curve 'double
    back and self-intersect' (at the old resolution of one resampling step)."""
    demos = resting_reach_demos()
    assert curves.curve_problems(np.array(resample_mean(demos))) == []
    with warnings.catch_warnings():
        warnings.simplefilter("error", CurveWarning)
        learner = Diffeomorphic(n_translations=40, trim_rest=trim)
        learner.fit(demos)
    assert learner.result_.curve_problems == []


def resample_mean(demos: Demonstrations) -> np.ndarray:
    from dsmotion.data.preprocess import resample

    rs = resample(demos, 300, mode="arc_length")
    return np.mean([tr.positions for tr in rs], axis=0)


def test_a_real_loop_with_a_resting_start_still_warns():
    demos = resting_reach_demos(loop=True)
    with pytest.warns(CurveWarning, match="self-intersects|doubles back"):
        Diffeomorphic(n_translations=40, trim_rest=False).fit(demos)
    with pytest.warns(CurveWarning, match="self-intersects|doubles back"):
        Diffeomorphic(n_translations=40).fit(demos)


def test_noisy_recordings_fit_without_a_false_curve_warning():
    """Regression: with white position noise of 1 % of the extent at 1 kHz the arc-length mean
    curve followed the noise ('doubles back ... self-intersects') and the learned speed was that of
    the noise; noisy demonstrations are now smoothed first (over 10 % of the duration)."""
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 2.5, 1e-3)
    tau = np.clip((t - 0.5) / 1.5, 0.0, 1.0)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    pos = []
    for i in range(3):
        start = np.array([0.4, 0.3]) + 0.03 * i
        P = np.outer(1 - s, start) + np.outer(np.sin(np.pi * s), [0.05, -0.05])
        pos.append(P + 0.01 * 0.45 * rng.standard_normal(P.shape))
    demos = Demonstrations.from_arrays(
        pos, times_list=[t] * 3, goal=[0.0, 0.0], goal_tolerance=np.inf
    )
    learner = Diffeomorphic()
    with warnings.catch_warnings():
        warnings.simplefilter("error", CurveWarning)
        warnings.simplefilter("error", dsmotion.FitWarning)
        learner.fit(demos)
    assert learner.result_.curve_problems == [] and learner.result_.accepted
