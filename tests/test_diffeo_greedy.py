"""The core's greedy matching (``dsmotion._core.chain_greedy_match``,
rust/core/src/train_greedy.rs) against the NumPy code it replaced
(``fdm.greedy_match(..., core=False)``): the same chain to rounding on random curves (d = 1, 2, 3),
with and without the cap, the finer pass and an early stop, and on the mean curves of LASA
shapes; bad arguments are typed errors naming the argument."""

from __future__ import annotations

import numpy as np
import pytest

from dsmotion import INVERTIBILITY_BOUND, _core
from dsmotion.data import load_lasa
from dsmotion.errors import InvalidInputError
from dsmotion.learners.diffeo import Diffeomorphic, fdm

FIELDS = ("centers", "vectors", "rhos", "curve", "max_errors", "rms_errors", "safeties")


def assert_same_chain(a: fdm.MatchResult, b: fdm.MatchResult, rtol: float = 1e-10) -> None:
    """The two matchings took the same steps: equal lengths, values equal to rounding."""
    assert a.stopped_early == b.stopped_early
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, name
        scale = max(float(np.max(np.abs(y), initial=0.0)), 1.0)
        np.testing.assert_allclose(x, y, rtol=0, atol=rtol * scale, err_msg=name)


def random_curves(rng: np.random.Generator, n: int, d: int) -> tuple[np.ndarray, np.ndarray]:
    """A smooth random target from a start to 0 and the straight source line."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    start = rng.normal(size=d)
    bend = rng.normal(size=(3, d)) * 0.3
    target = (1 - t) * start + t * (1 - t) * (bend[0] + np.sin(3 * t) * bend[1] + t * bend[2])
    return target, (1 - t) * start


@pytest.mark.parametrize("d", [1, 2, 3])
@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"rho_cap": 3.0},
        {"n_refine": 0},
        {"n_grid": 7, "n_refine": 5, "rho_min": 0.5},
        {"tol": 5e-2},
    ],
)
def test_core_matches_numpy_on_random_curves(d, kw):
    rng = np.random.default_rng(10 * d + len(kw))
    X, S = random_curves(rng, 120, d)
    opts = {"tol": 1e-4, **kw}
    tol = opts.pop("tol")
    a = fdm.greedy_match(X, S, 60, (0.33, 0.9), (0.9, 0.75), tol, **opts, core=True)
    b = fdm.greedy_match(X, S, 60, (0.33, 0.9), (0.9, 0.75), tol, **opts, core=False)
    assert_same_chain(a, b)
    if a.stopped_early:
        assert len(a.rhos) < 60 and a.max_errors[-1] <= tol
    if "tol" in kw and d > 1:  # (a bent 1-D target need not be a diffeomorphic image)
        assert a.stopped_early
    # the bound with its safety factor holds for every translation
    ratios = a.rhos * np.linalg.norm(a.vectors, axis=1)
    assert np.all(ratios <= a.safeties * INVERTIBILITY_BOUND * (1 + 1e-12))
    # the curve is the chain applied to the source
    ch = fdm.chain_from_arrays(a.centers, a.vectors, a.rhos, d)
    np.testing.assert_allclose(ch.forward_batch(S), a.curve, rtol=0, atol=1e-12)


@pytest.mark.parametrize("shape", ["Angle", "CShape", "GShape", "Sshape"])
def test_core_matches_numpy_on_lasa_mean_curves(shape, monkeypatch):
    calls = []
    real = fdm.greedy_match

    def spy(*args, **kwargs):
        calls.append((args, kwargs))
        return real(*args, **kwargs)

    monkeypatch.setattr(fdm, "greedy_match", spy)
    Diffeomorphic(speed=None).fit(load_lasa(shape))
    (args, kwargs) = calls[0]
    core = real(*args, **kwargs, core=True)
    assert_same_chain(core, real(*args, **kwargs, core=False))
    # the fit's matching was the core's
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(core, name), getattr(real(*args, **kwargs), name))


def test_the_switch_selects_the_numpy_code(monkeypatch):
    X, S = random_curves(np.random.default_rng(5), 50, 2)
    monkeypatch.setattr(fdm, "USE_CORE", False)
    a = fdm.greedy_match(X, S, 20, (0.5, 0.5), (0.8, 0.8), 1e-6)
    b = fdm.greedy_match(X, S, 20, (0.5, 0.5), (0.8, 0.8), 1e-6, core=False)
    c = fdm.greedy_match(X, S, 20, (0.5, 0.5), (0.8, 0.8), 1e-6, core=True)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert not all(np.array_equal(getattr(a, n), getattr(c, n)) for n in FIELDS)


def _call(**over):
    X, S = random_curves(np.random.default_rng(1), 30, 2)
    args = {
        "target": X,
        "source": S,
        "betas": np.full(5, 0.5),
        "mus": np.full(5, 0.8),
        "tol": 1e-3,
        "rho_min": 0.1,
        "rho_cap": 3.0,
    }
    args.update(over)
    return _core.chain_greedy_match(**args)


@pytest.mark.parametrize(
    ("over", "name"),
    [
        ({"source": np.zeros((29, 2))}, "source"),
        ({"source": np.zeros((30, 3))}, "source"),
        ({"target": np.zeros((30, 2), dtype=np.float32)}, "target"),
        ({"target": np.zeros(60)}, "target"),
        ({"target": np.asfortranarray(np.zeros((30, 2)))}, "target"),
        ({"target": np.zeros((0, 2)), "source": np.zeros((0, 2))}, "target"),
        ({"source": np.full((30, 2), np.nan)}, "source"),
        ({"target": np.full((30, 2), np.inf)}, "target"),
        ({"betas": np.full(5, -0.5)}, "betas"),
        ({"betas": np.full(5, np.nan)}, "betas"),
        ({"mus": np.full(5, 1.0)}, "mus"),
        ({"mus": np.full(4, 0.8)}, "mus"),
        ({"tol": -1.0}, "tol"),
        ({"tol": np.nan}, "tol"),
        ({"rho_min": 0.0}, "rho_min"),
        ({"rho_cap": -1.0}, "rho_cap"),
        ({"rho_cap": np.nan}, "rho_cap"),
        ({"n_grid": 0}, "n_grid"),
    ],
)
def test_bad_arguments_are_typed_errors(over, name):
    with pytest.raises(InvalidInputError, match=f"`{name}`") as info:
        _call(**over)
    assert isinstance(info.value, ValueError)


def test_no_translation_when_already_matched():
    X, _ = random_curves(np.random.default_rng(2), 40, 2)
    C, V, R, curve, max_err, rms_err, stopped = _call(source=X.copy(), target=X)
    assert stopped and C.shape == (0, 2) and V.shape == (0, 2) and R.shape == (0,)
    np.testing.assert_array_equal(curve, X)
    assert list(max_err) == [0.0, 0.0] and list(rms_err) == [0.0, 0.0]
