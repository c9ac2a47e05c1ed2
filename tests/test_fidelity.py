"""The acceptance check's fidelity criterion (``dsmotion.learners.fidelity``): DTW per point,
over the extent, between each demonstration's path and the reproduction from its start, both
resampled in arc length; a :class:`~dsmotion.errors.ShapeWarning` above the threshold."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

from dsmotion import LinearDS
from dsmotion._core import fidelity_path_distances
from dsmotion.data import Demonstrations
from dsmotion.errors import FitWarning, InvalidInputError, ShapeWarning
from dsmotion.learners import acceptance, fidelity, make_learner
from dsmotion.learners.acceptance import check_acceptance


def _min_jerk(n: int) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def _spiral(rate: float = 100.0, scale: float = 1.0, offset: float = 0.0) -> Demonstrations:
    """Two 1.5-turn spirals into the goal, 3 s each, at ``rate`` Hz (units: ``scale`` m)."""
    n = int(3.0 * rate) + 1
    s = _min_jerk(n)
    out = []
    for th0 in (0.0, 0.5):
        r, th = 0.3 * (1.0 - s), th0 + 3.0 * math.pi * s
        out.append(scale * np.column_stack([r * np.cos(th), r * np.sin(th)]) + offset)
    return Demonstrations.from_arrays(out, dt=1.0 / rate)


def _lines(rate: float = 100.0) -> Demonstrations:
    n = int(2.0 * rate) + 1
    s = _min_jerk(n)[:, None]
    starts = [np.array([0.3, 0.1]), np.array([-0.2, 0.25]), np.array([0.1, -0.3])]
    return Demonstrations.from_arrays([x0 * (1.0 - s) for x0 in starts], dt=1.0 / rate)


def _fit(method: str, demos: Demonstrations):
    learner = make_learner(method)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = learner.fit(demos)
    shape = [w for w in caught if issubclass(w.category, ShapeWarning)]
    return learner, model, shape


def test_a_linear_ds_on_a_spiral_warns_with_the_figures() -> None:
    learner, _, shape = _fit("linear", _spiral())
    rep = learner.result_.acceptance
    assert not rep.faithful and rep.worst_fidelity > 0.2, rep.fidelity
    assert rep.fidelity_threshold == fidelity.FIDELITY_THRESHOLD
    assert len(shape) == 1
    msg = str(shape[0].message)
    i = int(np.argmax(rep.fidelity))
    assert repr(rep.labels[i]) in msg
    assert f"{rep.worst_fidelity:.3g}" in msg and f"{rep.fidelity_threshold:.3g}" in msg
    assert "2 of 2 demonstrations" in msg and "'seds'" in msg  # what to try
    assert shape[0].filename == __file__  # points at the caller of fit


def test_a_good_fit_does_not_warn() -> None:
    learner, _, shape = _fit("linear", _lines())  # a linear DS is exact on straight reaches
    rep = learner.result_.acceptance
    assert rep.accepted and rep.faithful and not shape
    assert rep.worst_fidelity < 0.02, rep.fidelity


def test_shape_warning_is_a_fit_warning() -> None:
    demos = _spiral()
    with warnings.catch_warnings():
        warnings.simplefilter("error", FitWarning)
        with pytest.raises(ShapeWarning, match="does not follow"):
            make_learner("linear").fit(demos)


def test_the_threshold_keyword_decides() -> None:
    demos = _spiral()
    model = LinearDS(-np.eye(2), np.zeros(2))
    worst = check_acceptance(model, demos).worst_fidelity
    assert not check_acceptance(model, demos, fidelity_threshold=0.9 * worst).faithful
    assert check_acceptance(model, demos, fidelity_threshold=1.1 * worst).faithful


@pytest.mark.parametrize("bad", [0, -0.1, math.nan, math.inf, "0.1", True, None])
def test_bad_thresholds_raise(bad) -> None:
    model = LinearDS(-np.eye(2), np.zeros(2))
    with pytest.raises(InvalidInputError, match="fidelity_threshold"):
        check_acceptance(model, _lines(), fidelity_threshold=bad)


def test_the_measure_does_not_depend_on_units_offsets_or_rate() -> None:
    a = -np.array([[1.0, -2.0], [2.0, 1.0]])  # a rotating sink: half a turn, not 1.5
    base = check_acceptance(LinearDS(a, np.zeros(2)), _spiral()).fidelity
    mm = check_acceptance(LinearDS(a, np.full(2, 5e3)), _spiral(scale=1e3, offset=5e3)).fidelity
    fast = check_acceptance(LinearDS(a, np.zeros(2)), _spiral(rate=1000.0)).fidelity
    assert min(base) > 0.05  # far enough from the spiral for the comparison to mean something
    np.testing.assert_allclose(mm, base, rtol=1e-9)
    np.testing.assert_allclose(fast, base, atol=2e-3)


def test_the_core_and_the_numpy_reference_agree(monkeypatch) -> None:
    model = LinearDS(-np.array([[1.0, -2.0], [2.0, 1.0]]), np.zeros(2))
    demos = _spiral()
    core = check_acceptance(model, demos).fidelity
    monkeypatch.setattr(fidelity, "USE_CORE", False)
    numpy = check_acceptance(model, demos).fidelity
    np.testing.assert_allclose(core, numpy, rtol=1e-12, atol=1e-15)


def test_a_chain_models_exact_path_is_its_integrated_path(monkeypatch) -> None:
    learner, model, _ = _fit("diffeo", _spiral())
    rep = learner.result_.acceptance
    with monkeypatch.context() as m:  # the NumPy reference of the core's latent paths
        m.setattr(fidelity, "USE_CORE", False)
        np.testing.assert_allclose(check_acceptance(model, _spiral()).fidelity, rep.fidelity, 1e-12)
    monkeypatch.setattr(fidelity, "USE_CORE", False)
    monkeypatch.setattr(fidelity, "_chain", lambda m: None)  # integrate it in x-space instead
    monkeypatch.setattr(fidelity, "N_STEPS", 2000)
    integrated = check_acceptance(model, _spiral()).fidelity
    np.testing.assert_allclose(rep.fidelity, integrated, atol=3e-3)


def test_the_report_dict_round_trips() -> None:
    learner, _, _ = _fit("linear", _spiral())
    rep = learner.result_.acceptance
    d = json.loads(json.dumps(rep.to_dict()))
    assert d["fidelity"] == list(rep.fidelity)
    assert d["worst_fidelity"] == rep.worst_fidelity and d["faithful"] is False
    assert d["fidelity_threshold"] == rep.fidelity_threshold
    back = acceptance.AcceptanceReport(
        **{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
    )
    assert back.to_dict() == d
    inf = acceptance.AcceptanceReport(**{**d, "fidelity": (math.inf,), "failures": ()})
    assert inf.to_dict()["fidelity"] == [None]  # JSON has no inf


def test_the_kernel_names_bad_arguments() -> None:
    P = np.array([[0.0, 0.0], [1.0, 0.0]])
    R = P[None]
    with pytest.raises(InvalidInputError, match="offsets"):
        fidelity_path_distances(P, [0, 3], R, 0.0, 8)
    with pytest.raises(InvalidInputError, match="repros"):
        fidelity_path_distances(P, [0, 2], np.zeros((1, 2, 3)), 0.0, 8)
    with pytest.raises(InvalidInputError, match="spacing"):
        fidelity_path_distances(P, [0, 2], R, -1.0, 8)
    with pytest.raises(InvalidInputError, match="n_curve"):
        fidelity_path_distances(P, [0, 2], R, 0.0, 1)
    assert fidelity_path_distances(P, [0, 2], R + [0.0, 0.5], 0.0, 8)[0] == pytest.approx(0.5)


def test_the_cli_names_the_shape_warning_and_strict_exits_3(capsys, tmp_path) -> None:
    from dsmotion.cli import main
    from dsmotion.data import save_csv

    csv, out = tmp_path / "spiral.csv", tmp_path / "m.json"
    save_csv(_spiral(), csv)
    code = main(["fit", str(csv), "--method", "linear", "--out", str(out), "--strict"])
    err = capsys.readouterr().err
    assert "warning: ShapeWarning: LinearBaseline: the model does not follow" in err, err
    assert "the model does not follow the demonstrations' shape (the acceptance" in err, err
    assert "failed the acceptance check" not in err, err  # it is accepted: only the shape is poor
    assert code == 3 and out.exists()
