"""Recordings in which a coordinate hardly moves: a planar motion in 3-D whose out-of-plane
coordinate is exactly constant or carries only sensor noise, and noise on one axis only (a
camera's depth).

* The check boxes of the acceptance check and of SEDS's and LMDS's own checks
  (:func:`dsmotion.learners._convergence.box_starts`) give every dimension a half-width of at
  least :data:`~dsmotion.learners._convergence.FLAT_BOX_FRACTION` of the largest side, so the
  field off the plane is checked: SEDS on a planar reach whose third coordinate carried 1e-7 m of
  noise was accepted with a rate off the plane ten times slower than the motion (8 of 16 starts
  15 % of the extent off the plane did not arrive within 5× the duration).
* The position noise is measured per coordinate (:func:`dsmotion.data.motion.position_noise`):
  pooled over all coordinates its median was that of the quiet ones, and with 1 mm of noise
  across the plane every sample was taken for motion (durations 2.1-2.4 s for 1.5-1.8 s)."""

from __future__ import annotations

import numpy as np
import pytest

from dsmotion.data import Demonstrations
from dsmotion.data.lasa import load_lasa
from dsmotion.data.motion import position_noise
from dsmotion.data.synthetic.paths import minimum_jerk_via
from dsmotion.learners import make_learner
from dsmotion.learners._convergence import FLAT_BOX_FRACTION, box_starts, reach_goal
from dsmotion.learners._prepare import rest_start, rest_starts, with_rest_starts
from dsmotion.learners.acceptance import motion_durations

GOAL = np.array([0.5, 0.0, 0.3])
TS = (1.5, 1.8, 1.6)


def planar_reaches(z_noise: float, seed: int = 29, rate: float = 100.0) -> Demonstrations:
    """Three minimum-jerk reaches through a via point in the plane z = 0.3 m, resting 0.3 s at
    each end; ``z_noise`` (m) of white noise on z only."""
    rng = np.random.default_rng(seed)
    pos, times = [], []
    for T in TS:
        s = GOAL + np.r_[rng.uniform(-0.25, 0.25, 2) + [0.25, 0.0], 0.0]
        mid = 0.5 * (s + GOAL) + np.r_[rng.normal(0, 0.06, 2), 0.0]
        n = int(round((T + 0.6) * rate)) + 1
        t = np.arange(n) / rate
        x, _ = minimum_jerk_via((t - 0.3) / T, s, GOAL, [mid], [0.5])
        x[:, 2] = GOAL[2] + z_noise * rng.normal(size=n)
        pos.append(x)
        times.append(t)
    return Demonstrations.from_arrays(pos, times)


def test_box_starts_pad_a_flat_dimension() -> None:
    d = planar_reaches(0.0)
    lo, hi = d.bounding_box()
    ext = float(np.max(hi - lo))
    S = box_starts(d, 400, np.random.default_rng(0))
    # across the plane: ±1.5 × FLAT_BOX_FRACTION × the extent, nearly filled
    reach_z = np.max(np.abs(S[:, 2] - GOAL[2]))
    assert 0.9 * 1.5 * FLAT_BOX_FRACTION * ext < reach_z <= 1.5 * FLAT_BOX_FRACTION * ext * 1.0001
    # in the plane: the bounding box scaled 1.5× as before (the floor is below both sides)
    c, h = 0.5 * (lo + hi), 0.75 * (hi - lo)
    assert np.all(S[:, :2] >= c[:2] - h[:2] - 1e-12) and np.all(S[:, :2] <= c[:2] + h[:2] + 1e-12)
    assert np.max(S[:, 0]) > c[0] + 0.9 * h[0]


def test_position_noise_is_measured_per_coordinate() -> None:
    rng = np.random.default_rng(3)
    x = np.zeros((4000, 3))
    x[:, 2] = 1e-3 * rng.normal(size=4000)
    # √3 σ is the noise of the position's norm: 1 mm here
    assert np.sqrt(3) * position_noise(x) == pytest.approx(1e-3, rel=0.1)
    x[:, :2] = 1e-3 * rng.normal(size=(4000, 2))
    assert position_noise(x) == pytest.approx(1e-3, rel=0.1)


@pytest.mark.parametrize("z_noise", [1e-3, 5e-4])
def test_durations_with_noise_on_one_axis(z_noise: float) -> None:
    """Within the module's stated bounds for noise up to 0.5 % of the extent (here 0.1-0.2 %
    of the norm, all on z), and far from the whole recordings (2.1-2.4 s)."""
    dur = motion_durations(planar_reaches(z_noise))
    assert np.all(dur > 0.95 * np.array(TS)) and np.all(dur < 1.2 * np.array(TS)), dur


@pytest.mark.parametrize("z_noise", [0.0, 1e-7])
def test_seds_converges_off_the_plane(z_noise: float) -> None:
    """Starts 15 % of the extent above and below the plane arrive within 5× the longest
    duration, as the acceptance check now asks."""
    d = planar_reaches(z_noise)
    learner = make_learner("seds")
    model = learner.fit(d)
    assert learner.result_.accepted
    lo, hi = d.bounding_box()
    ext = float(np.max(hi - lo))
    rng = np.random.default_rng(1)
    S = rng.uniform(lo, hi, (24, 3))
    S[:, 2] = GOAL[2] + rng.choice([-1.0, 1.0], 24) * 1.5 * FLAT_BOX_FRACTION * ext
    dt = 5.0 * max(TS) / 2000.0
    reached, _ = reach_goal(model, S, np.asarray(model.goal), 0.01 * ext, dt, 2000)
    assert np.all(reached), f"{np.sum(~reached)} of 24 off-plane starts did not arrive"


def test_rest_start_is_the_mean_of_a_noisy_rest() -> None:
    """A recording that rests 0.3 s before it moves, with 1 mm of noise: the check's start is the
    mean of the resting samples (about 30), 5x closer to the true start than the first sample."""
    rng = np.random.default_rng(7)
    errs_first, errs_rest = [], []
    for _ in range(20):
        d = planar_reaches(0.0, seed=int(rng.integers(1 << 30)))
        pos = [tr.positions + 1e-3 * rng.normal(size=tr.positions.shape) for tr in d]
        noisy = Demonstrations.from_arrays(pos, [tr.times for tr in d])
        starts = rest_starts(noisy)
        for tr, tr0, s in zip(noisy, d, starts, strict=True):
            errs_first.append(np.linalg.norm(tr.positions[0] - tr0.positions[0]))
            errs_rest.append(np.linalg.norm(s - tr0.positions[0]))
    assert np.median(errs_rest) < 0.3 * np.median(errs_first)
    # where the onset is found at the first sample (no rest: 1 of these 60) the first sample stays
    assert np.mean(np.array(errs_rest) < 1e-3) >= 0.95


def test_rest_start_keeps_exact_and_restless_starts() -> None:
    """An exact rest, a recording without a rest and the LASA shapes keep their first sample."""
    d = planar_reaches(0.0)
    np.testing.assert_array_equal(rest_starts(d), d.starts())
    assert with_rest_starts(d) is d
    for name in ("Angle", "CShape", "BendedLine", "Multi_Models_3"):
        demos = load_lasa(name)
        np.testing.assert_array_equal(rest_starts(demos), demos.starts())
        tr = demos[0]
        assert np.array_equal(rest_start(tr), tr.positions[0])


def test_depth_noise_seds_is_not_silent() -> None:
    """``depth_noise_1mm``: SEDS crawled from the true start of one reach and arrived from its
    noisy first sample; from the rest's mean the check sees the crawl, so the fit either arrives
    from the true starts or warns."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benches"))
    import unseen_cases
    import unseen_suite

    row = unseen_suite.run_cell("seds", unseen_cases.make("depth_noise_1mm"), timeout=0)
    assert row["verdict"] not in ("SILENT", "BUG"), row
