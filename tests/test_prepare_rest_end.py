"""Rest trimming keeps the approach to the rest on noisy, low-rate recordings
(:func:`dsmotion.data.preprocess._keep_approach`), and leaves every clean set as it was."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benches"))

import unseen_cases

import dsmotion as dm
from dsmotion.data import Demonstrations
from dsmotion.data import preprocess as pp
from dsmotion.data.synthetic import make_case
from dsmotion.errors import DemonstrationError
from dsmotion.learners._prepare import TRIM_DEFAULTS, prepare


def _noisy(sigma: float) -> Demonstrations:
    case = unseen_cases.noisy("n", "n", sigma, 0.0, 13)()
    return Demonstrations.from_arrays(case.data, times_list=case.fit_kwargs["t"])


@pytest.mark.parametrize("sigma", [2.5e-3, 5e-3])
def test_noisy_end_keeps_the_approach(sigma: float) -> None:
    # 0.45 m reaches at 100 Hz with 0.6 % / 1.1 % position noise: the speed threshold above the
    # noise cut 10-23 % of the extent before the rest (and prepare then raised on the goal
    # tolerance); now every kept end is within 4 % of the extent of its rest (a single noisy
    # sample: 2.5 % measured).
    demos = _noisy(sigma)
    ext = float(np.max(np.ptp(demos.stacked()[0], axis=0)))
    trimmed = pp.trim_rest(demos, **TRIM_DEFAULTS)
    for raw, kept in zip(demos, trimmed, strict=True):
        rest = np.median(raw.positions[-20:], axis=0)
        assert np.linalg.norm(kept.positions[-1] - rest) < 0.04 * ext, raw.label
    assert prepare(demos).n_demos == 3


def _same(a: Demonstrations, b: Demonstrations) -> bool:
    return all(
        np.array_equal(x.positions, y.positions) and np.array_equal(x.times, y.times)
        for x, y in zip(a, b, strict=True)
    )


@pytest.mark.parametrize(
    "demos",
    [
        pytest.param(lambda: dm.load_lasa("Sshape"), id="lasa-Sshape"),
        pytest.param(lambda: dm.load_lasa("WShape"), id="lasa-WShape"),
        pytest.param(lambda: make_case("hand_s_100hz_m_3"), id="hand_s"),
        pytest.param(lambda: make_case("reach_100hz_m_5_noise1"), id="reach_noise1"),
    ],
)
def test_clean_and_realistic_sets_unchanged(demos, monkeypatch) -> None:
    # Sets whose end cut falls before their last sample, at most 4.8 % of the extent (averaged)
    # from the rest: below the 5 % trigger, so trimming gives the same samples with or without.
    d = demos()
    with_fix = pp.trim_rest(d, **TRIM_DEFAULTS)
    monkeypatch.setattr(pp, "_keep_approach", lambda tr, hi, s: hi)
    without = pp.trim_rest(d, **TRIM_DEFAULTS)
    assert _same(with_fix, without)
    assert any(a.n_points < b.n_points for a, b in zip(without, d, strict=True))  # it does trim


def test_a_trimming_error_says_it_is_after_trimming() -> None:
    # One demonstration never moves: the error names it and says how to keep every sample.
    t = np.linspace(0.0, 1.0, 101)
    moving = np.stack([1.0 - t**2 * (3 - 2 * t), 0.8 * t * (1 - t)], axis=1)  # ends at (0, 0)
    still = np.zeros((101, 2))
    demos = Demonstrations.from_arrays([moving, still], dt=0.01)
    with pytest.raises(DemonstrationError, match=r"rest trimming \(trim_rest=False.*demo_1"):
        prepare(demos)
    assert prepare(demos, trim_rest=False).n_demos == 2
