"""The seed inputs of the fuzzer: model files of every type (constructed, and fitted on a LASA
shape) and small CSV / NPZ demonstration files (see :mod:`dsmotion._fuzz`)."""

from __future__ import annotations

import json
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from dsmotion._fuzz.oracle import WRAPPERS


# ---------------------------------------------------------------------------------------- seeds
def _spd(rng: np.random.Generator, d: int, scale: float = 1.0) -> np.ndarray:
    q = rng.normal(size=(d, d))
    return scale * (q @ q.T / d + 0.2 * np.eye(d))


def _stable(rng: np.random.Generator, d: int) -> np.ndarray:
    s = rng.normal(size=(d, d))
    return -_spd(rng, d) + 0.7 * (s - s.T)


def _constructed_models(dm: Any) -> list[Any]:
    """Hand-made models of every type (2-D and 3-D), valid by construction."""
    rng = np.random.default_rng(20261216)
    out: list[Any] = []
    for d in (2, 3):
        g = rng.normal(size=d)
        lin = dm.LinearDS(_stable(rng, d), g)
        out.append(lin)
        k = 3
        means = rng.normal(size=(k, d)) * 3 + g
        covs = np.stack([_spd(rng, d) for _ in range(k)])
        priors = rng.random(k) + 0.1
        priors /= priors.sum()
        seds = dm.SEDSModel(priors, means, covs, np.stack([_stable(rng, d) for _ in range(k)]), g)
        out.append(seds)
        gmr = dm.GMRModel(priors, means, covs, rng.normal(size=(k, d, d)), rng.normal(size=(k, d)))
        out.append(gmr)
        diffeo = _diffeo(dm, rng, d, g)
        out.append(diffeo)
        gp_in = rng.normal(size=(6, d)) * 2 + g
        if d == 2:
            gp = dm.GaussianProcess(gp_in, rng.normal(size=(6, 1)) * 0.3, [1.0, 1.5], 0.5, 1e-3)
            lmds = dm.LMDSModel(lin, gp, "angle")
        else:
            gp = dm.GaussianProcess(
                gp_in, rng.normal(size=(6, 3)) * 0.2, [1.0, 1.5, 2.0], 0.5, 1e-3
            )
            lmds = dm.LMDSModel(seds, gp, "axis_angle", kappa_min=-0.5)
        out.append(lmds)
        out.append(dm.SpeedModulatedDS(seds, 2.0, brake_radius=0.1))
        gp_s = dm.GaussianProcess(gp_in, rng.random(size=(6, 1)) + 0.5, [1.0] * d, 0.3, 1e-3)
        out.append(dm.SpeedModulatedDS(lin, gp_s))
        out.append(dm.SpeedModulatedDS(diffeo, 1.0))
        out.append(dm.SpeedLimitedDS(seds, 3.0))
        out.append(dm.SpeedLimitedDS(lmds, 1.5))
        out.append(dm.SpeedLimitedDS(diffeo, 1.5))
    return out


def _diffeo(dm: Any, rng: np.random.Generator, d: int, g: np.ndarray) -> Any:
    """A diffeomorphic DS whose translations leave the latent origin (the goal) in place."""
    n = 3
    vec = rng.normal(size=(n, d))
    rho = 0.5 / np.linalg.norm(vec, axis=1)
    centers = rng.normal(size=(n, d)) * 2
    centers[:, 0] += 50.0  # far from the origin, so Φ(0) = 0 to rounding
    chain = dm.TranslationChain(centers, vec, rho)
    return dm.DiffeomorphicDS(chain, g, scaling=np.diag(rng.random(d) + 0.5), base=_spd(rng, d))


def _fitted_models() -> list[Any]:
    """Models fitted by the learners on a small LASA set (three demonstrations, 60 points)."""
    from dsmotion.data import load_lasa
    from dsmotion.learners import available_methods, make_learner

    demos = load_lasa("Angle")[:3]
    if hasattr(demos, "resample"):
        demos = demos.resample(60)
    out = []
    for method, opts in (
        ("linear", {}),
        ("seds", {"n_components": 3}),
        ("diffeo", {"n_translations": 15}),
        ("lmds", {"base": "linear", "max_points": 15}),
    ):
        if method not in available_methods():
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                learner = make_learner(method, **opts)
            except TypeError:  # an option this version does not take (small seeds are faster)
                learner = make_learner(method)
            out.append(learner.fit(demos))
    return out


def model_seeds(fitted: bool = True) -> list[tuple[str, str]]:
    """``(model type, JSON text)`` of every seed model file."""
    import dsmotion as dm

    seeds = []
    for m in _constructed_models(dm):
        text = m.to_json(metadata={"seed": True})
        seeds.append((json.loads(text)["model"]["type"], text))
    for m in _fitted_models() if fitted else []:
        # the fitted file, and the model trees it wraps (a fitted SEDS under its speed limit, ...)
        doc = json.loads(m.to_json(metadata={"seed": "fitted"}))
        spec = doc["model"]
        while isinstance(spec, dict):
            seeds.append((spec["type"], json.dumps({**doc, "model": spec})))
            spec = spec.get("base") if spec.get("type") in WRAPPERS | {"lmds"} else None
    return seeds


def _demo_arrays(rng: np.random.Generator, n: int, d: int, t_len: int) -> list[np.ndarray]:
    out = []
    for _ in range(n):
        start = rng.normal(size=d) * 5
        s = np.linspace(0.0, 1.0, t_len)[:, None]
        out.append(start * (1 - s) ** 2 + rng.normal(size=(t_len, d)) * 0.01 * (1 - s))
    return out


def loader_seeds() -> tuple[list[bytes], list[dict[str, Any]]]:
    """CSV files (bytes) and NPZ array dicts in the layouts the loaders accept."""
    from dsmotion.data import Demonstrations, Trajectory, save_csv

    rng = np.random.default_rng(7)
    csvs: list[bytes] = []
    npzs: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for d, n, t_len in ((2, 2, 8), (3, 1, 6), (1, 3, 5)):
            pos = _demo_arrays(rng, n, d, t_len)
            trajs = []
            for i, x in enumerate(pos):
                t = np.linspace(0.0, 1.0, t_len)
                trajs.append(Trajectory(t, x, np.gradient(x, t, axis=0), f"d{i}"))
            demos = Demonstrations(trajs)
            for kw in (
                {},
                {"include_velocity": False},
                {"include_time": False},
                {"include_goal": False},
            ):
                p = Path(tmp) / "s.csv"
                save_csv(demos, p, **kw)
                csvs.append(p.read_bytes())
            arrays: dict[str, Any] = {f"positions_{i}": x for i, x in enumerate(pos)}
            npzs.append({**arrays, "dt": np.float64(0.1)})
            npzs.append(
                {
                    **arrays,
                    **{f"times_{i}": np.linspace(0, 1, t_len) for i in range(n)},
                    "goal": np.zeros(d),
                    "labels": np.array([f"L{i}" for i in range(n)]),
                }
            )
            npzs.append(
                {
                    **arrays,
                    **{f"velocities_{i}": np.zeros_like(x) for i, x in enumerate(pos)},
                    "dt": np.float64(0.05),
                }
            )
    return csvs, npzs
