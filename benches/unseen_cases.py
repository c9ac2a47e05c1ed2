"""Recordings the realistic suite does not cover: the generators of ``benches/unseen_suite.py``.

Every generator returns a :class:`Case`: the data exactly as a user would hand it to
``learner.fit`` (a :class:`~dsmotion.data.Demonstrations`, or a list of position arrays with
``dt``/``t``), together with the *ground truth* the judge uses and the package never sees: the
noise-free paths (:attr:`Case.truth`, each with its times), each demonstration's motion duration
(rests excluded; a pause in the middle counted) and the true peak speed.  Seeded, deterministic.

Paths are minimum-jerk (Flash & Hogan 1985) through via points
(:func:`dsmotion.data.synthetic.paths.minimum_jerk_via`), or a parametric curve s ↦ c(s) run
under the minimum-jerk time law s(τ) = 10τ³ − 15τ⁴ + 6τ⁵.  Units are metres unless the case says
otherwise; 3-D cases live in a Franka Panda's workspace (base frame, x 0.3–0.75 m, |y| ≤ 0.35 m,
z 0.05–0.6 m).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dsmotion.data import Demonstrations, Trajectory
from dsmotion.data.synthetic.paths import minimum_jerk_via

__all__ = ["CASES", "Case", "case_names", "make"]


@dataclass
class Case:
    """One unseen recording set (module docstring).

    ``data`` and ``fit_kwargs`` are what ``fit`` gets; ``truth`` is a list of (times, positions)
    of the noise-free paths, ``motion`` the motion durations (s), ``peak`` the true peak speed;
    ``expect`` is ``"fit"`` or ``"error"`` (input a learner must refuse with a typed error)."""

    name: str
    description: str
    data: Any
    truth: list[tuple[np.ndarray, np.ndarray]]
    motion: np.ndarray
    peak: float
    fit_kwargs: dict[str, Any] = field(default_factory=dict)
    expect: str = "fit"

    @property
    def dim(self) -> int:
        return int(self.truth[0][1].shape[1])

    @property
    def goal(self) -> np.ndarray:
        return np.mean([x[-1] for _, x in self.truth], axis=0)

    @property
    def data_goal(self) -> np.ndarray:
        """The goal the data give: a Demonstrations' own (the user's, or the mean of its final
        samples), else the mean of the final samples as recorded (noise included)."""
        if isinstance(self.data, Demonstrations):
            return np.array(self.data.goal)
        return np.mean([np.asarray(a, dtype=float)[-1] for a in self.data], axis=0)

    @property
    def extent(self) -> float:
        allx = np.concatenate([x for _, x in self.truth])
        return float(np.max(allx.max(axis=0) - allx.min(axis=0)))


def _mj_time(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    tau = np.clip(tau, 0.0, 1.0)
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5, 30 * tau**2 - 60 * tau**3 + 30 * tau**4


def _segment(start, goal, via=None, via_t=None, *, T, rate, rest0=0.0, rest1=0.0, t0=0.0):
    """A minimum-jerk segment with rests: (times, positions, velocities)."""
    n = int(round((rest0 + T + rest1) * rate)) + 1
    t = np.arange(n) / rate
    x, dx = minimum_jerk_via((t - rest0) / T, start, goal, via, via_t)
    return t + t0, x, dx / T


def _curve(c: Callable, dc: Callable, *, T, rate, rest0=0.0, rest1=0.0):
    """The parametric curve c(s), s in [0, 1], under the minimum-jerk time law."""
    n = int(round((rest0 + T + rest1) * rate)) + 1
    t = np.arange(n) / rate
    s, ds = _mj_time((t - rest0) / T)
    ds = np.where((t >= rest0) & (t <= rest0 + T), ds, 0.0)
    return t, c(s), dc(s) * (ds / T)[:, None]


def _peak(paths) -> float:
    return float(max(np.max(np.linalg.norm(v, axis=1)) for _, _, v in paths))


def _demos(paths, **kw) -> Demonstrations:
    return Demonstrations([Trajectory(t, x, v) for t, x, v in paths], **kw)


def _case(name, desc, paths, motion, *, data=None, kw=None, expect="fit", truth=None) -> Case:
    return Case(
        name,
        desc,
        _demos(paths) if data is None else data,
        [(t, x) for t, x, _ in (truth if truth is not None else paths)],
        np.asarray(motion, dtype=float),
        _peak(truth if truth is not None else paths),
        kw or {},
        expect,
    )


def _resampled_case(name, desc, truth, motion, times) -> Case:
    """A case handed over as positions of the noise-free ``truth`` interpolated at ``times`` (one
    array per demonstration), with those times."""
    pos = [
        np.stack([np.interp(tn, t, x[:, j]) for j in range(x.shape[1])], axis=1)
        for tn, (t, x, _) in zip(times, truth, strict=True)
    ]
    return _case(name, desc, truth, motion, data=pos, kw={"t": list(times)})


def _positions_case(name, desc, paths, motion, **kw) -> Case:
    """A case handed over as a plain list of position arrays with ``kw`` (``dt`` or ``t``)."""
    return _case(name, desc, paths, motion, data=[x for _, x, _ in paths], kw=kw)


GOAL3 = np.array([0.5, 0.0, 0.12])


def pick_place() -> Case:
    """Lift 20 cm, transport, descend onto the goal; the picks lie on three sides of it."""
    paths, motion = [], []
    for k, (ang, T) in enumerate([(0.2, 2.4), (2.3, 2.8), (4.2, 2.6)]):
        p = GOAL3 + np.array([0.22 * np.cos(ang), 0.25 * np.sin(ang), -0.05])
        lift = p + [0.0, 0.0, 0.12]
        mid = 0.5 * (p + GOAL3) + [0.0, 0.0, 0.2]
        above = GOAL3 + [0.0, 0.0, 0.1 + 0.01 * k]
        paths.append(
            _segment(
                p, GOAL3, [lift, mid, above], [0.2, 0.5, 0.8], T=T, rate=100, rest0=0.4, rest1=0.5
            )
        )
        motion.append(T)
    return _case("pick_place_3d", "pick-and-place, 3 sides, lift/transport/descent", paths, motion)


def straight_line() -> Case:
    """Two straight reaches along one line (every sample on a 1-D line in 3-D)."""
    u = np.array([-0.6, 0.5, 0.62]) / np.linalg.norm([-0.6, 0.5, 0.62])
    paths = [
        _segment(GOAL3 + 0.4 * u, GOAL3, T=1.6, rate=100, rest0=0.3, rest1=0.3),
        _segment(GOAL3 + 0.28 * u, GOAL3, T=1.3, rate=100, rest0=0.3, rest1=0.3),
    ]
    return _case("line_3d", "pure straight line, 2 demos on one line", paths, [1.6, 1.3])


def overshoot() -> Case:
    """Passes 2 cm from the goal, goes 8 cm beyond it and comes back (non-monotone distance)."""
    paths = []
    for k in range(2):
        s = np.array([-0.25, 0.06 + 0.02 * k])
        via = [[-0.05, 0.02], [0.0, -0.02], [0.08, -0.01], [0.05, 0.03]]
        paths.append(_segment(s, [0.0, 0.0], via, [0.3, 0.45, 0.65, 0.82], T=2.2, rate=100))
    return _case(
        "overshoot_2d", "passes the goal at 2 cm, overshoots 8 cm, returns", paths, [2.2, 2.2]
    )


def loop() -> Case:
    """A prolate-cycloid stroke with a loop (the path crosses itself)."""
    paths = []
    for k, r in enumerate([0.04, 0.045]):

        def c(s, r=r, k=k):
            return np.stack(
                [
                    -0.15 + 0.15 * s + r * np.sin(2 * np.pi * s),
                    -(r + 0.005 * k) * (1 - np.cos(2 * np.pi * s)),
                ],
                axis=1,
            )

        def dc(s, r=r, k=k):
            w = 2 * np.pi
            return np.stack(
                [0.15 + r * w * np.cos(w * s), -(r + 0.005 * k) * w * np.sin(w * s)], axis=1
            )

        paths.append(_curve(c, dc, T=2.0, rate=100, rest0=0.2, rest1=0.2))
    return _case("loop_2d", "a curl: the stroke loops and crosses itself", paths, [2.0, 2.0])


def spiral() -> Case:
    """1.5 turns spiralling into the goal (distance decreasing, direction rotating)."""
    paths = []
    for k, (r0, ph) in enumerate([(0.15, 0.0), (0.12, 0.5)]):

        def c(s, r0=r0, ph=ph):
            r, a = r0 * (1 - s), 3 * np.pi * s + ph
            return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)

        def dc(s, r0=r0, ph=ph):
            r, a = r0 * (1 - s), 3 * np.pi * s + ph
            w = 3 * np.pi
            return np.stack(
                [-r0 * np.cos(a) - r * w * np.sin(a), -r0 * np.sin(a) + r * w * np.cos(a)], axis=1
            )

        paths.append(_curve(c, dc, T=2.5 + 0.3 * k, rate=100, rest0=0.2, rest1=0.2))
    return _case("spiral_2d", "spiral into the goal, 1.5 turns", paths, [2.5, 2.8])


def planar_s() -> Case:
    """An 'S' in the plane z = 0.3 m of 3-D data (the third coordinate exactly constant)."""
    paths = []
    for k in range(3):
        s = np.array([0.65, 0.15 + 0.01 * k, 0.3])
        g = np.array([0.45, -0.15, 0.3])
        via = [[0.55 + 0.01 * k, 0.14, 0.3], [0.55, 0.0, 0.3], [0.55 - 0.01 * k, -0.14, 0.3]]
        paths.append(
            _segment(s, g, via, [0.3, 0.5, 0.7], T=2.0 + 0.2 * k, rate=100, rest0=0.3, rest1=0.3)
        )
    return _case("s_planar_3d", "'S' in 3-D, z exactly constant", paths, [2.0, 2.2, 2.4])


def reach_paths(scale=1.0, offset=0.0, rate=100, Ts=(1.5, 1.8, 1.6), rest=0.3, d=3, seed=0):
    rng = np.random.default_rng(seed)
    paths = []
    for T in Ts:
        s = GOAL3[:d] + rng.uniform(-0.25, 0.25, d) + np.r_[0.25, np.zeros(d - 1)]
        mid = 0.5 * (s + GOAL3[:d]) + rng.normal(0, 0.06, d)
        t, x, v = _segment(s, GOAL3[:d], [mid], [0.5], T=T, rate=rate, rest0=rest, rest1=rest)
        paths.append((t, scale * x + offset, scale * v))
    return paths


def short() -> Case:
    """Three 0.2 s reaches of 8-10 cm at 100 Hz (21 samples each, no rest)."""
    paths = []
    for k in range(3):
        s = GOAL3 + [0.08, 0.02 * (k - 1), 0.03]
        paths.append(_segment(s, GOAL3, [0.5 * (s + GOAL3) + [0, 0, 0.01]], [0.5], T=0.2, rate=100))
    return _case("short_0p2s_100hz", "0.2 s reaches, 21 samples each", paths, [0.2] * 3)


def long() -> Case:
    """Two 60 s slow reaches (a few mm/s) at 100 Hz, 6000 samples each."""
    paths = reach_paths(Ts=(60.0, 55.0), rest=1.0, seed=3)
    return _case("long_60s", "60 s slow reaches, 6000 samples", paths, [60.0, 55.0])


def mixed_durations() -> Case:
    """The same kind of reach at 0.6 s, 2 s and 6 s in one set (speeds 10x apart)."""
    paths = reach_paths(Ts=(0.6, 2.0, 6.0), seed=4)
    return _case("mixed_durations", "durations 0.6/2/6 s in one set", paths, [0.6, 2.0, 6.0])


def jitter_times() -> Case:
    """Timestamps jittered by 30 % of the period, 10 % of samples dropped, 60/100/250 Hz."""
    rng = np.random.default_rng(5)
    truth = reach_paths(seed=5, rate=1000)
    times = []
    for (t, _, _), rate in zip(truth, (60, 100, 250), strict=True):
        tn = np.arange(0, t[-1], 1 / rate)
        tn = tn + rng.uniform(-0.3, 0.3, tn.size) / rate
        tn = np.sort(tn[(tn >= 0) & (tn <= t[-1])])
        tn = tn[rng.uniform(size=tn.size) > 0.1]
        times.append(np.unique(np.r_[0.0, tn, t[-1]]))
    desc = "jittered/dropped timestamps, 60/100/250 Hz"
    return _resampled_case("jitter_times", desc, truth, [1.5, 1.8, 1.6], times)


def duplicate_sample() -> Case:
    """A recorder that wrote one sample twice (same time, same position): must be refused."""
    paths = reach_paths(seed=6)
    t, x, _ = paths[1]
    t2, x2 = np.insert(t, 50, t[50]), np.insert(x, 50, x[50], axis=0)
    pos = [paths[0][1], x2, paths[2][1]]
    return _case(
        "duplicate_sample",
        "one sample recorded twice (same timestamp)",
        paths,
        [1.5, 1.8, 1.6],
        data=pos,
        kw={"t": [paths[0][0], t2, paths[2][0]]},
        expect="error",
    )


def frozen_sample() -> Case:
    """A position repeated at the next timestamp (a stalled sensor for one sample)."""
    paths = reach_paths(seed=7)
    pos = [x.copy() for _, x, _ in paths]
    pos[0][60] = pos[0][59]
    pos[2][80:83] = pos[2][79]
    return _case(
        "frozen_samples",
        "a sensor stalled for 1 and 3 samples",
        paths,
        [1.5, 1.8, 1.6],
        data=pos,
        kw={"dt": 0.01},
    )


def pause() -> Case:
    """A reach that stops for 1 s half-way (at the via point) and then goes on."""
    paths = []
    for k in range(2):
        s = GOAL3 + [0.3, 0.1 * (k - 0.5), 0.15]
        via = 0.5 * (s + GOAL3) + [0.0, 0.05, 0.05]
        t1, x1, v1 = _segment(s, via, T=1.0, rate=100, rest0=0.3, rest1=1.0)
        t2, x2, v2 = _segment(via, GOAL3, T=1.0, rate=100, rest1=0.3, t0=t1[-1] + 0.01)
        paths.append((np.r_[t1, t2], np.r_[x1, x2], np.r_[v1, v2]))
    return _case("pause_middle", "a 1 s stop half-way", paths, [3.0, 3.0])


def goals_apart() -> Case:
    """Five reaches whose final points are up to 8 mm apart (1.6 % of the extent)."""
    rng = np.random.default_rng(8)
    paths = []
    for t, x, v in reach_paths(Ts=(1.5, 1.8, 1.6, 1.4, 1.7), seed=8):
        d = rng.normal(0, 1, 3)
        d *= 0.004 / np.linalg.norm(d)
        w = np.clip((t - 0.3) / (t[-1] - 0.6), 0, 1)[:, None]
        paths.append((t, x + w * d, v))
    return _case("goals_8mm", "goals up to 8 mm apart", paths, [1.5, 1.8, 1.6, 1.4, 1.7])


def scaled(name, desc, scale, offset, d=3) -> Callable[[], Case]:
    def build() -> Case:
        paths = reach_paths(scale=scale, offset=offset, d=d, seed=9)
        return _case(name, desc, paths, [1.5, 1.8, 1.6])

    return build


def integer_pixels() -> Case:
    """Tablet handwriting in integer pixels (int64 arrays, 1 px = 0.1 mm), 2-D, with dt."""
    paths = []
    for k in range(3):
        s = np.array([-0.12, 0.08 + 0.01 * k])
        via = [[-0.06, 0.1], [0.0, 0.02], [0.04, -0.05]]
        t, x, v = _segment(
            s, [0.0, 0.0], via, [0.25, 0.5, 0.75], T=1.6, rate=100, rest0=0.2, rest1=0.2
        )
        paths.append((t, x * 1e4 + 5000, v * 1e4))
    data = [np.round(x).astype(np.int64) for _, x, _ in paths]
    return _case(
        "int_pixels",
        "int64 pixel coordinates, dt=0.01",
        paths,
        [1.6] * 3,
        data=data,
        kw={"dt": 0.01},
    )


def ragged() -> Case:
    """A plain list of 2-D arrays of 120, 240 and 480 samples (dt given)."""
    paths = []
    for k, T in enumerate((1.0, 2.2, 4.6)):
        s = np.array([-0.2, 0.1 - 0.05 * k])
        paths.append(
            _segment(s, [0.0, 0.0], [[-0.1, 0.12]], [0.5], T=T, rate=100, rest0=0.1, rest1=0.1)
        )
    return _positions_case(
        "ragged_list", "list of arrays of different lengths", paths, [1.0, 2.2, 4.6], dt=0.01
    )


def noisy(name, desc, sigma, spike, seed) -> Callable[[], Case]:
    def build() -> Case:
        rng = np.random.default_rng(seed)
        paths = reach_paths(seed=seed)
        pos = [x + rng.normal(0, sigma, x.shape) for _, x, _ in paths]
        if spike:
            pos[1][90] += np.array([0.03, -0.03, 0.028]) * spike / 0.05
        times = [t for t, _, _ in paths]
        return _case(name, desc, paths, [1.5, 1.8, 1.6], data=pos, kw={"t": times})

    return build


def velocities_given() -> Case:
    """A 2-D stroke with its exact velocities given (nothing estimated)."""
    paths = []
    for k in range(3):
        s = np.array([-0.2, -0.1 + 0.03 * k])
        paths.append(
            _segment(
                s,
                [0.0, 0.0],
                [[-0.12, 0.05], [-0.03, 0.06]],
                [0.4, 0.7],
                T=1.8,
                rate=100,
                rest0=0.2,
                rest1=0.2,
            )
        )
    return _case("velocities_given", "2-D stroke, exact velocities given", paths, [1.8] * 3)


def one_d() -> Case:
    """1-D reaches to 0 from both sides (a slider)."""
    paths = [
        _segment([s], [0.0], T=T, rate=100, rest0=0.2, rest1=0.2)
        for s, T in ((0.3, 1.2), (-0.25, 1.0), (0.2, 0.9))
    ]
    return _case("d1_both_sides", "1-D, starts on both sides of the goal", paths, [1.2, 1.0, 0.9])


def four_d() -> Case:
    """4-D reaches (e.g. position and gripper opening)."""
    rng = np.random.default_rng(10)
    paths = []
    for T in (1.5, 1.7):
        s = rng.uniform(-0.3, 0.3, 4)
        paths.append(
            _segment(
                s,
                np.zeros(4),
                [0.5 * s + rng.normal(0, 0.05, 4)],
                [0.5],
                T=T,
                rate=100,
                rest0=0.2,
                rest1=0.2,
            )
        )
    return _case("d4", "4-D reaches", paths, [1.5, 1.7])


def transposed() -> Case:
    """A (3, T) array instead of (T, 3): must be refused, not read as 3 points in 200-D."""
    paths = reach_paths(seed=11, Ts=(1.5,))
    return _case(
        "transposed",
        "one demo given as (d, T)",
        paths,
        [1.5],
        data=[x.T.copy() for _, x, _ in paths],
        kw={"dt": 0.01},
        expect="error",
    )


def epoch_times() -> Case:
    """Timestamps as a logger writes them: Unix time around 1.7e9 s (float64 resolution 0.2 µs)."""
    paths = reach_paths(seed=15)
    times = [t + 1.7e9 + 7.3 * k for k, (t, _, _) in enumerate(paths)]
    return _positions_case(
        "epoch_timestamps", "times around 1.7e9 s (Unix epoch)", paths, [1.5, 1.8, 1.6], t=times
    )


def truncated() -> Case:
    """Recordings stopped before the arm came to rest: each ends at 96 % of its motion, moving."""
    paths = []
    for t, x, v in reach_paths(seed=16, rest=0.3):
        keep = t <= 0.3 + 0.96 * (t[-1] - 0.6)
        paths.append((t[keep], x[keep], v[keep]))
    return _positions_case(
        "truncated_moving_end",
        "recording stopped while still moving (end speed ~4 % of peak)",
        paths,
        [1.5 * 0.96, 1.8 * 0.96, 1.6 * 0.96],
        dt=0.01,
    )


# --- the second batch (session 8): shapes, rates, sensors and mistakes not covered above --------


def helix() -> Case:
    """A helix descending 20 cm onto the goal in 1.5 turns of shrinking radius (3-D, 100 Hz)."""
    paths = []
    for r0, ph, T in ((0.08, 0.0, 3.0), (0.07, 1.0, 3.3), (0.09, 2.0, 2.8)):

        def c(s, r0=r0, ph=ph):
            r, a = r0 * (1 - s), 3 * np.pi * s + ph
            return GOAL3 + np.stack([r * np.cos(a), r * np.sin(a), 0.2 * (1 - s)], axis=1)

        def dc(s, r0=r0, ph=ph):
            r, a = r0 * (1 - s), 3 * np.pi * s + ph
            w = 3 * np.pi
            return np.stack(
                [
                    -r0 * np.cos(a) - r * w * np.sin(a),
                    -r0 * np.sin(a) + r * w * np.cos(a),
                    -0.2 * np.ones_like(s),
                ],
                axis=1,
            )

        paths.append(_curve(c, dc, T=T, rate=100, rest0=0.3, rest1=0.3))
    return _case("helix_3d", "descending helix, 1.5 turns", paths, [3.0, 3.3, 2.8])


def four_sides() -> Case:
    """Four curved strokes into the goal from north, east, south and west (a pinwheel)."""
    paths = []
    for k in range(4):
        a = k * np.pi / 2
        R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        paths.append(
            _segment(
                R @ [0.2, 0.0],
                [0.0, 0.0],
                [R @ [0.12, 0.08]],
                [0.5],
                T=1.5 + 0.1 * k,
                rate=100,
                rest0=0.2,
                rest1=0.2,
            )
        )
    return _case("four_sides_2d", "4 curved strokes from 4 sides", paths, [1.5, 1.6, 1.7, 1.8])


def gap() -> Case:
    """A 0.4 s dropout of the recorder in the middle of every motion (samples missing)."""
    truth = reach_paths(seed=20)
    pos, times = [], []
    for t, x, _ in truth:
        keep = ~((t > 0.9) & (t < 1.3))
        pos.append(x[keep])
        times.append(t[keep])
    return _case(
        "gap_0p4s", "0.4 s dropout mid-motion", truth, [1.5, 1.8, 1.6], data=pos, kw={"t": times}
    )


def float32() -> Case:
    """Positions and times as float32 arrays (a logger's single precision)."""
    paths = reach_paths(seed=21)
    return _case(
        "float32",
        "float32 positions and times",
        paths,
        [1.5, 1.8, 1.6],
        data=[x.astype(np.float32) for _, x, _ in paths],
        kw={"t": [t.astype(np.float32) for t, _, _ in paths]},
    )


def quantized() -> Case:
    """1 kHz recordings rounded to 0.1 mm (an encoder's or a tracker's resolution)."""
    paths = reach_paths(seed=22, rate=1000)
    return _case(
        "quantized_0p1mm_1khz",
        "1 kHz, positions rounded to 0.1 mm",
        paths,
        [1.5, 1.8, 1.6],
        data=[np.round(x / 1e-4) * 1e-4 for _, x, _ in paths],
        kw={"dt": 0.001},
    )


def nan_rows() -> Case:
    """A motion-capture dropout written as NaN rows: must be refused, naming the sample."""
    paths = reach_paths(seed=23)
    pos = [x.copy() for _, x, _ in paths]
    pos[1][70:73] = np.nan
    return _case(
        "nan_dropout",
        "3 NaN rows (marker lost)",
        paths,
        [1.5, 1.8, 1.6],
        data=pos,
        kw={"dt": 0.01},
        expect="error",
    )


def many() -> Case:
    """Twelve reaches from scattered starts."""
    Ts = tuple(1.3 + 0.05 * k for k in range(12))
    return _case("many_12", "12 reaches, scattered starts", reach_paths(seed=24, Ts=Ts), list(Ts))


def start_near_goal() -> Case:
    """Two reaches and one that starts 1.8 cm from the goal (4 % of the extent)."""
    paths = reach_paths(seed=25, Ts=(1.5, 1.6))
    s = GOAL3 + [0.015, 0.01, 0.0]
    paths.append(_segment(s, GOAL3, T=0.6, rate=100, rest0=0.3, rest1=0.3))
    return _case("start_near_goal", "one demo starts 1.8 cm from the goal", paths, [1.5, 1.6, 0.6])


def hesitant() -> Case:
    """The arm backs up 2 cm (away from the goal) before it reaches: the distance rises first."""
    paths = []
    for k, T in enumerate((1.8, 2.0, 1.9)):
        s = GOAL3 + [0.3, 0.05 * (k - 1), 0.1]
        back = s + [0.02, 0.0, 0.005]
        t1, x1, v1 = _segment(s, back, T=0.4, rate=100, rest0=0.3)
        via = 0.5 * (back + GOAL3) + [0.0, 0.05, 0.03]
        t2, x2, v2 = _segment(back, GOAL3, [via], [0.5], T=T, rate=100, rest1=0.3, t0=t1[-1] + 0.01)
        paths.append((np.r_[t1, t2], np.r_[x1, x2], np.r_[v1, v2]))
    return _case("hesitant_start", "backs up 2 cm before reaching", paths, [2.2, 2.4, 2.3])


def rate_10hz() -> Case:
    """10 Hz tracking (a webcam): 16-19 samples per motion."""
    paths = reach_paths(seed=26, rate=10)
    return _positions_case("rate_10hz", "10 Hz tracking", paths, [1.5, 1.8, 1.6], dt=0.1)


def long_1khz() -> Case:
    """Three 18-22 s reaches at 1 kHz (61 000 samples)."""
    paths = reach_paths(seed=27, rate=1000, Ts=(20.0, 18.0, 22.0), rest=0.5)
    return _positions_case(
        "long_1khz_20s", "1 kHz, 18-22 s, 61k samples", paths, [20.0, 18.0, 22.0], dt=0.001
    )


def identical() -> Case:
    """One demonstration passed three times (the same array)."""
    paths = reach_paths(seed=28, Ts=(1.5,))
    return _case(
        "identical_x3",
        "the same demo three times",
        paths,
        [1.5],
        data=[paths[0][1]] * 3,
        kw={"dt": 0.01},
    )


def near_planar() -> Case:
    """Reaches in the plane z = 0.3 m whose z carries 1e-7 m of sensor noise: the field off the
    plane is unconstrained by the data and must still converge."""
    rng = np.random.default_rng(29)
    paths = []
    for t, x, v in reach_paths(seed=29):
        x, v = x.copy(), v.copy()
        x[:, 2] = 0.3 + 1e-7 * rng.normal(size=len(x))
        v[:, 2] = 0.0
        paths.append((t, x, v))
    return _positions_case(
        "near_planar_1e-7", "planar, z noise 1e-7 m", paths, [1.5, 1.8, 1.6], dt=0.01
    )


def depth_noise() -> Case:
    """Planar reaches whose out-of-plane coordinate carries 1 mm of noise (a camera's depth)
    while the other two are exact."""
    rng = np.random.default_rng(33)
    truth, pos = [], []
    for t, x, v in reach_paths(seed=33):
        x, v = x.copy(), v.copy()
        x[:, 2], v[:, 2] = 0.3, 0.0
        truth.append((t, x, v))
        p = x.copy()
        p[:, 2] += 1e-3 * rng.normal(size=len(x))
        pos.append(p)
    return _case(
        "depth_noise_1mm", "1 mm noise on z only", truth, [1.5, 1.8, 1.6], data=pos, kw={"dt": 0.01}
    )


def long_rest() -> Case:
    """5 s at rest before each motion."""
    out = []
    for t, x, v in reach_paths(seed=30):
        n = 500
        out.append(
            (
                np.r_[np.arange(n) * 0.01, t + n * 0.01],
                np.r_[np.repeat(x[:1], n, 0), x],
                np.r_[np.zeros((n, 3)), v],
            )
        )
    return _positions_case("rest_5s_start", "5 s rest first", out, [1.5, 1.8, 1.6], dt=0.01)


def time_reversed() -> Case:
    """Timestamps in decreasing order (a log read backwards): must be refused."""
    paths = reach_paths(seed=31)
    return _case(
        "time_reversed",
        "timestamps decreasing",
        paths,
        [1.5, 1.8, 1.6],
        data=[x for _, x, _ in paths],
        kw={"t": [t[::-1].copy() for t, _, _ in paths]},
        expect="error",
    )


def fast() -> Case:
    """Fast 0.35-0.4 s reaches (about 2 m/s) at 1 kHz."""
    paths = reach_paths(seed=32, Ts=(0.35, 0.4, 0.38), rate=1000, rest=0.2)
    return _positions_case(
        "fast_2mps", "0.35-0.4 s reaches, 1 kHz", paths, [0.35, 0.4, 0.38], dt=0.001
    )


def one_hook() -> Case:
    """A single 2-D hook-shaped stroke."""
    p = [
        _segment(
            [-0.2, 0.05],
            [0.0, 0.0],
            [[-0.15, 0.15], [-0.02, 0.1]],
            [0.35, 0.7],
            T=2.0,
            rate=100,
            rest0=0.2,
            rest1=0.2,
        )
    ]
    return _positions_case("one_demo_hook_2d", "one 2-D hook", p, [2.0], dt=0.01)


def opposite() -> Case:
    """Two reaches arriving from opposite sides of the goal, curving the other way each."""
    paths = []
    for sgn in (1, -1):
        s = GOAL3 + [0.25 * sgn, 0.0, 0.05]
        via = GOAL3 + [0.12 * sgn, 0.1 * sgn, 0.1]
        paths.append(_segment(s, GOAL3, [via], [0.5], T=1.6, rate=100, rest0=0.3, rest1=0.3))
    return _case("opposite_3d", "reaches from opposite sides", paths, [1.6, 1.6])


def tremor() -> Case:
    """Three reaches with a 6 Hz, 2 mm hand tremor on every coordinate, the rests included."""
    rng = np.random.default_rng(40)
    truth = reach_paths(seed=40)
    pos = [
        x + 0.002 * np.sin(2 * np.pi * 6 * t[:, None] + rng.uniform(0, 2 * np.pi, 3))
        for t, x, _ in truth
    ]
    return _case(
        "tremor_6hz_2mm", "6 Hz 2 mm tremor", truth, [1.5, 1.8, 1.6], data=pos, kw={"dt": 0.01}
    )


def corner() -> Case:
    """2-D L-shaped strokes that stop at the corner (0.8 s in, 0.8 s out)."""
    paths = []
    for k in range(3):
        s, c = np.array([-0.2, 0.2 + 0.01 * k]), np.array([-0.2 + 0.005 * k, 0.0])
        t1, x1, v1 = _segment(s, c, T=0.8, rate=100, rest0=0.2)
        t2, x2, v2 = _segment(c, [0.0, 0.0], T=0.8, rate=100, rest1=0.2, t0=t1[-1] + 0.01)
        paths.append((np.r_[t1, t2], np.r_[x1, x2], np.r_[v1, v2]))
    return _case("corner_2d", "an L with a stop at the corner", paths, [1.6] * 3)


def _edited(name: str, desc: str, seed: int, edit: Callable, expect: str = "fit") -> Case:
    """The three reaches of ``reach_paths(seed=seed)`` handed over as positions at 100 Hz after
    ``edit(positions)`` changed them in place (the truth stays the unedited paths)."""
    truth = reach_paths(seed=seed)
    pos = [x.copy() for _, x, _ in truth]
    edit(pos)
    return _case(name, desc, truth, [1.5, 1.8, 1.6], data=pos, kw={"dt": 0.01}, expect=expect)


def one_reversed() -> Case:
    """One of three reaches recorded backwards (goal to start): it must be refused."""

    def edit(pos):
        pos[1] = pos[1][::-1].copy()

    return _edited("one_reversed", "one demo recorded backwards", 50, edit, "error")


def mm_units() -> Case:
    """The reaches in millimetres (extent ~450)."""
    truth = reach_paths(seed=51, scale=1000.0)
    return _positions_case("mm_units", "positions in mm", truth, [1.5, 1.8, 1.6], dt=0.01)


def ms_times() -> Case:
    """Times in milliseconds (speeds 1000x smaller in those units)."""
    truth = [(1000.0 * t, x, v / 1000.0) for t, x, v in reach_paths(seed=52)]
    return _case(
        "ms_times",
        "times in ms",
        truth,
        [1500.0, 1800.0, 1600.0],
        data=[x for _, x, _ in truth],
        kw={"t": [t for t, _, _ in truth]},
    )


def rest_drift() -> Case:
    """The hand creeps 4 mm during the 0.6 s start rest, then reaches from where it crept to."""
    rng = np.random.default_rng(53)
    paths = []
    for t, x, v in reach_paths(seed=53, rest=0.6):
        d = rng.normal(0, 1, 3)
        d *= 0.004 / np.linalg.norm(d)
        tau = np.clip((t - 0.6) / (t[-1] - 1.2), 0, 1)
        fade = 1 - (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
        paths.append((t, x + (np.clip(t / 0.6, 0, 1) * fade)[:, None] * d, v))
    # the creep is a motion (about 7 mm/s), so the motion lasts from the first sample
    return _case("rest_drift_4mm", "4 mm creep in the start rest", paths, [2.1, 2.4, 2.2])


def settle_tail() -> Case:
    """Stops 1 cm short of the goal, waits 0.5 s, then a 0.3 s correction onto it."""
    paths = []
    for k, T in enumerate((1.5, 1.7)):
        s, near = GOAL3 + [0.3, 0.1 * (k - 0.5), 0.1], GOAL3 + [0.01, 0.0, 0.0]
        t1, x1, v1 = _segment(s, near, T=T, rate=100, rest0=0.3, rest1=0.5)
        t2, x2, v2 = _segment(near, GOAL3, T=0.3, rate=100, rest1=0.3, t0=t1[-1] + 0.01)
        paths.append((np.r_[t1, t2], np.r_[x1, x2], np.r_[v1, v2]))
    return _case("settle_tail", "stops 1 cm short, then a correction", paths, [2.3, 2.5])


def occlusion_zeros() -> Case:
    """A motion-capture marker lost for 5 samples mid-reach, written as (0, 0, 0): refused."""

    def edit(pos):
        pos[1][90:95] = 0.0

    return _edited("occlusion_zeros", "5 samples of (0, 0, 0) mid-reach", 54, edit, "error")


def occlusion_hold() -> Case:
    """The tracker held the last pose for 0.2 s mid-reach, then jumped to the true one: refused."""

    def edit(pos):
        pos[1][80:100] = pos[1][79]

    return _edited("occlusion_hold", "0.2 s frozen, then a jump", 55, edit, "error")


def _given_velocities(name: str, desc: str, f: Callable, expect: str) -> Case:
    """Reaches handed over with velocities ``f(t, x, v)`` of the true ones."""
    truth = reach_paths(seed=60)
    demos = Demonstrations.from_arrays(
        [x for _, x, _ in truth],
        times_list=[t for t, _, _ in truth],
        velocities_list=[f(t, x, v) for t, x, v in truth],
    )
    return _case(name, desc, truth, [1.5, 1.8, 1.6], data=demos, expect=expect)


def vel_mm() -> Case:
    """Velocities in mm/s with positions in m: refused."""
    return _given_velocities("vel_in_mm", "velocities in mm/s", lambda t, x, v: 1000 * v, "error")


def vel_negated() -> Case:
    """Velocities of the wrong sign: refused."""
    return _given_velocities(
        "vel_negated", "velocities of the wrong sign", lambda t, x, v: -v, "error"
    )


def vel_per_ms() -> Case:
    """Velocities per millisecond: refused."""
    return _given_velocities("vel_per_ms", "velocities per ms", lambda t, x, v: v / 1000, "error")


def vel_lag() -> Case:
    """Velocities 50 ms late (a filter's delay): fitted."""
    return _given_velocities(
        "vel_lag_50ms",
        "velocities 50 ms late",
        lambda t, x, v: np.r_[np.zeros((5, v.shape[1])), v[:-5]],
        "fit",
    )


def double_reach() -> Case:
    """Two reaches in one recording, start-goal-start-goal: refused (a DS cannot leave its goal)."""
    paths = []
    for k, T in enumerate((1.4, 1.6)):
        s = GOAL3 + [0.3, 0.1 * (k - 0.5), 0.1]
        t1, x1, v1 = _segment(s, GOAL3, T=T, rate=100, rest0=0.3, rest1=0.3)
        t2, x2, v2 = _segment(GOAL3, s, T=T, rate=100, rest1=0.3, t0=t1[-1] + 0.01)
        t3, x3, v3 = _segment(s, GOAL3, T=T, rate=100, rest1=0.3, t0=t2[-1] + 0.01)
        paths.append((np.r_[t1, t2, t3], np.r_[x1, x2, x3], np.r_[v1, v2, v3]))
    motion = [3 * 1.4 + 0.6, 3 * 1.6 + 0.6]
    return _case("double_reach", "start-goal-start-goal", paths, motion, expect="error")


def mixed_units() -> Case:
    """One demonstration in mm, two in m: refused (the ends disagree)."""

    def edit(pos):
        pos[2] = pos[2] * 1000.0

    return _edited("mixed_units", "one demo in mm, two in m", 61, edit, "error")


def partial() -> Case:
    """One demonstration starts half-way along its reach, moving at its first sample."""
    truth = reach_paths(seed=62)
    t, x, v = truth[1]
    k = int(np.searchsorted(t, 1.2))
    truth[1] = (t[k:] - t[k], x[k:], v[k:])
    return _case("partial_demo", "one demo starts half-way, moving", truth, [1.5, 0.9, 1.6])


def ns_times() -> Case:
    """int64 nanosecond timestamps since the epoch (a ROS bag's header stamps)."""
    base = 1_700_000_000_000_000_000
    truth = reach_paths(seed=70)
    stamps = [base + np.round(t * 1e9).astype(np.int64) for t, _, _ in truth]
    in_ns = [(t * 1e9, x, v / 1e9) for t, x, v in truth]
    motion = [1.5e9, 1.8e9, 1.6e9]
    data = [x for _, x, _ in truth]
    return _case("ns_times", "int64 ns epoch stamps", in_ns, motion, data=data, kw={"t": stamps})


def joints_7d() -> Case:
    """Panda joint-space reaches (7-D, rad) from three configurations to one."""
    q_goal = np.array([0.0, 0.3, 0.0, -1.8, 0.0, 2.1, 0.8])
    rng = np.random.default_rng(71)
    paths = []
    for T in (2.0, 2.2, 2.4):
        q0 = q_goal + rng.uniform(-0.6, 0.6, 7)
        via = 0.5 * (q0 + q_goal) + rng.normal(0, 0.15, 7)
        paths.append(_segment(q0, q_goal, [via], [0.5], T=T, rate=100, rest0=0.3, rest1=0.3))
    return _case("joints_7d", "7-D joint space", paths, [2.0, 2.2, 2.4])


def closed_loop() -> Case:
    """A wiping circle that ends where it started (every start is the goal): refused."""
    paths = []
    for k in range(3):
        T, r = 2.0 + 0.1 * k, 0.1 + 0.005 * k
        t = np.arange(int(round(T * 100)) + 1) / 100
        s, ds = _mj_time(t / T)
        th = np.pi + 2 * np.pi * s
        c = GOAL3 + [r, 0.0, 0.0]
        x = c + r * np.column_stack([np.cos(th), np.sin(th), 0 * s])
        v = r * np.column_stack([-np.sin(th), np.cos(th), 0 * s]) * (2 * np.pi * ds / T)[:, None]
        paths.append((t, x, v))
    return _case("closed_loop", "start = goal (a circle)", paths, [2.0, 2.1, 2.2], expect="error")


def ringing_end() -> Case:
    """Reaches that end in a decaying 4 Hz ringing of 1.5 cm about the goal (a springy tool)."""
    paths, motion = [], []
    for (t, x, _), T in zip(reach_paths(seed=72), (1.5, 1.8, 1.6)):
        t = np.r_[t, t[-1] + 0.01 * np.arange(1, 101)]
        x = np.r_[x, np.repeat(x[-1:], 100, axis=0)]
        te = np.clip(t - (0.3 + T), 0.0, None)
        ring = 0.015 * np.exp(-te / 0.25) * np.sin(2 * np.pi * 4 * te)
        x = x + ring[:, None] * (np.array([1.0, 0.3, -0.2]) / np.sqrt(1.13))
        paths.append((t, x, np.gradient(x, t, axis=0)))
        motion.append(T + 0.25 * np.log(0.015 / 0.00045))  # until under 0.1 % of the extent
    return _case("ringing_end", "decaying 4 Hz ringing at the goal", paths, motion)


def slow_insertion() -> Case:
    """A fast transport to 5 cm above the goal, a stop, then a 3 s, 5 cm vertical insertion."""
    paths, Ts = [], (1.0, 1.1, 1.2)
    for k, T in enumerate(Ts):
        s, above = GOAL3 + [0.3, 0.15 * (k - 1), 0.25], GOAL3 + [0.0, 0.0, 0.05]
        t1, x1, v1 = _segment(s, above, T=T, rate=100, rest0=0.3)
        t2, x2, v2 = _segment(above, GOAL3, T=3.0, rate=100, rest1=0.3, t0=t1[-1] + 0.01)
        paths.append((np.r_[t1, t2], np.r_[x1, x2], np.r_[v1, v2]))
    return _case("slow_insertion", "transport, stop, slow insertion", paths, [T + 3.0 for T in Ts])


def retreat_after_grasp() -> Case:
    """A reach to a grasp, 0.5 s still, then 10 cm up: fitted (the goal is the retreat's end)
    with a DemonstrationWarning naming the stop."""
    paths, Ts = [], (1.5, 1.7)
    for k, T in enumerate(Ts):
        s = GOAL3 + [0.3, 0.1 * (k - 0.5), 0.1]
        t1, x1, v1 = _segment(s, GOAL3, T=T, rate=100, rest0=0.3, rest1=0.5)
        up = GOAL3 + [0.0, 0.0, 0.1]
        t2, x2, v2 = _segment(GOAL3, up, T=0.8, rate=100, rest1=0.2, t0=t1[-1] + 0.01)
        paths.append((np.r_[t1, t2], np.r_[x1, x2], np.r_[v1, v2]))
    return _case("retreat_after_grasp", "reach, grasp, retreat", paths, [T + 1.3 for T in Ts])


def many_40() -> Case:
    """Forty 2-D reaches with 1 mm of white noise; some are 5 cm reaches that pass near the goal
    at speed and overshoot it (no arrival: a dynamical system can follow them)."""
    rng = np.random.default_rng(74)
    Ts = tuple(1.2 + 0.02 * k for k in range(40))
    paths = reach_paths(seed=74, Ts=Ts, d=2)
    data = [x + rng.normal(0, 1e-3, x.shape) for _, x, _ in paths]
    return _case("many_40_2d", "40 noisy 2-D reaches", paths, list(Ts), data=data, kw={"dt": 0.01})


def home_pose() -> Case:
    """Three reaches from one home pose (a 0.5 s rest there), 10 cm to either side of each other
    on the way: no dynamical system follows all three from that one start."""
    home, paths = np.array([0.35, 0.0, 0.45]), []
    rng = np.random.default_rng(75)
    for k, side in enumerate((-1.0, 0.0, 1.0)):
        via = 0.5 * (home + GOAL3) + [0.0, 0.1 * side, 0.05]
        t, x, v = _segment(
            home, GOAL3, [via], [0.5], T=1.8 + 0.1 * k, rate=100, rest0=0.5, rest1=0.3
        )
        paths.append((t, x, v))
    data = [x + rng.normal(0, 3e-4, x.shape) for _, x, _ in paths]
    return _case(
        "home_pose_3d",
        "3 reaches from one home pose",
        paths,
        [1.8, 1.9, 2.0],
        data=data,
        kw={"dt": 0.01},
    )


def datetime_stamps() -> Case:
    """numpy datetime64[ns] stamps (a pandas frame's or a ROS bag's, converted): read as seconds."""
    truth = reach_paths(seed=82)
    base = np.datetime64("2026-12-17T08:00:00", "ns")
    stamps = [base + np.round(t * 1e9).astype("timedelta64[ns]") for t, _, _ in truth]
    data = [x for _, x, _ in truth]
    return _case(
        "datetime64_times",
        "datetime64[ns] stamps",
        truth,
        [1.5, 1.8, 1.6],
        data=data,
        kw={"t": stamps},
    )


def minutes_times() -> Case:
    """Times in minutes (velocities 60x those per second): a fit that does not depend on the unit."""
    truth = reach_paths(seed=83)
    in_min = [(t / 60, x, v * 60) for t, x, v in truth]
    data, times = [x for _, x, _ in truth], [t / 60 for t, _, _ in truth]
    return _case(
        "minutes_times",
        "times in minutes",
        in_min,
        [1.5 / 60, 1.8 / 60, 1.6 / 60],
        data=data,
        kw={"t": times},
    )


def bursty_stamps() -> Case:
    """Receive-time stamps that come in bursts of four equal values: refused by position."""
    truth = reach_paths(seed=84)
    stamps = [np.floor(np.round(t / 0.01)[:] / 4) * 0.04 for t, _, _ in truth]
    return _case(
        "bursty_times",
        "stamps in bursts of 4",
        truth,
        [1.5, 1.8, 1.6],
        data=[x for _, x, _ in truth],
        kw={"t": stamps},
        expect="error",
    )


def quaternion_flip() -> Case:
    """Position + orientation quaternion, one demonstration's quaternion flipping sign (q and -q
    are one rotation) half-way: refused (its end is 2 away from the others' in those coordinates)."""
    truth = []
    for t, x, _ in reach_paths(seed=88):
        ang = 0.3 * (1 - np.clip((t - 0.3) / (t[-1] - 0.6), 0, 1))
        quat = np.column_stack([np.sin(ang / 2), np.cos(ang / 2), 0 * ang, 0 * ang])
        pose = np.column_stack([x, quat])
        truth.append((t, pose, np.gradient(pose, t, axis=0)))
    data = [p.copy() for _, p, _ in truth]
    data[1][90:, 3:] *= -1
    return _case(
        "quat_flip",
        "pose with a quaternion sign flip",
        truth,
        [1.5, 1.8, 1.6],
        data=data,
        kw={"dt": 0.01},
        expect="error",
    )


def obstacle_sides() -> Case:
    """Four reaches from one start around an obstacle, alternately left and right of it: no
    dynamical system follows both sides from one start (a DemonstrationWarning says so)."""
    paths, s = [], GOAL3 + [0.3, 0.0, 0.1]
    for k, side in enumerate((-1, 1, -1, 1)):
        via = 0.5 * (s + GOAL3) + [0.0, 0.12 * side, 0.0]
        start = s + [0.0, 0.005 * k, 0.0]
        paths.append(
            _segment(start, GOAL3, [via], [0.5], T=1.6 + 0.1 * k, rate=100, rest0=0.3, rest1=0.3)
        )
    return _case("obstacle_sides", "around an obstacle, either side", paths, [1.6, 1.7, 1.8, 1.9])


def arc_270() -> Case:
    """Three inward arcs of 270 degrees about the goal in a tilted plane (3-D)."""
    n = np.array([0.3, 0.2, 1.0]) / np.sqrt(1.13)
    e1 = np.cross(n, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    paths = []
    for k, T in enumerate((2.5, 2.7, 2.9)):
        t = np.arange(int(round((T + 0.6) * 100)) + 1) / 100
        s, _ = _mj_time((t - 0.3) / T)
        th, r = 1.5 * np.pi * s, (0.15 + 0.02 * k) * (1 - s)
        x = GOAL3 + (r * np.cos(th))[:, None] * e1 + (r * np.sin(th))[:, None] * e2
        paths.append((t, x, np.gradient(x, t, axis=0)))
    return _case("arc_270_3d", "3-D 270-degree inward arcs", paths, [2.5, 2.7, 2.9])


def crossing() -> Case:
    """Two 2-D paths that cross each other on the way (at one point, two directions)."""
    paths = []
    for k, (s, via) in enumerate([((-0.4, 0.2), (-0.2, -0.1)), ((-0.4, -0.2), (-0.2, 0.1))]):
        paths.append(
            _segment(
                np.array(s),
                np.zeros(2),
                [np.array(via)],
                [0.5],
                T=1.6 + 0.1 * k,
                rate=100,
                rest0=0.2,
                rest1=0.2,
            )
        )
    return _case("crossing_2d", "two paths that cross", paths, [1.6, 1.7])


def zigzag() -> Case:
    """Three 2-D reaches through three sharp corners."""
    paths = []
    vias = [np.array([-0.3, 0.0]), np.array([-0.2, 0.25]), np.array([-0.1, 0.0])]
    for k, T in enumerate((2.0, 2.2, 2.4)):
        s = np.array([-0.4, 0.3 + 0.02 * k])
        paths.append(
            _segment(s, np.zeros(2), vias, [0.25, 0.5, 0.75], T=T, rate=100, rest0=0.2, rest1=0.2)
        )
    return _case("zigzag_2d", "three corners", paths, [2.0, 2.2, 2.4])


def goal_given() -> Case:
    """Ends up to 2 mm off the goal, the goal given (``Demonstrations(..., goal=...)``): the model's
    equilibrium is the given goal, not the mean of the ends."""
    rng = np.random.default_rng(97)
    paths = []
    for t, x, _ in reach_paths(seed=97):
        w = np.clip((t - 0.3) / (t[-1] - 0.6), 0, 1)[:, None]
        y = x + w * rng.normal(0, 0.002, 3)
        paths.append((t, y, np.gradient(y, t, axis=0)))
    data = _demos(paths, goal=GOAL3)
    return _case("goal_given", "ends 2 mm off, goal given", paths, [1.5, 1.8, 1.6], data=data)


def rates_30_1000() -> Case:
    """Three demonstrations of one set at 30 Hz, 1 kHz and 120 Hz (three recorders)."""
    truth = reach_paths(seed=91, rate=1000)
    times = [
        np.arange(0, t[-1] + 1e-9, 1 / rate)
        for (t, _, _), rate in zip(truth, (30, 1000, 120), strict=True)
    ]
    return _resampled_case(
        "rates_30_1000", "30 Hz, 1 kHz and 120 Hz", truth, [1.5, 1.8, 1.6], times
    )


def six_samples() -> Case:
    """Six samples per reach (key frames of a teach-in, a slow logger), no rests."""
    truth = reach_paths(seed=92, rest=0.0)
    times = [np.linspace(0, t[-1], 6) for t, _, _ in truth]
    return _resampled_case("six_samples", "6 samples per demo", truth, [1.5, 1.8, 1.6], times)


def pose_6d() -> Case:
    """Position (m) and a rotation vector (rad) together: 6-D reaches, units mixed."""
    rng = np.random.default_rng(93)
    g, paths = np.r_[GOAL3, 3.0, 0.1, -0.2], []
    for T in (1.6, 1.8, 2.0):
        s = g + np.r_[rng.uniform(-0.2, 0.2, 3) + [0.25, 0, 0], rng.uniform(-0.5, 0.5, 3)]
        via = 0.5 * (s + g) + np.r_[rng.normal(0, 0.05, 3), rng.normal(0, 0.1, 3)]
        paths.append(_segment(s, g, [via], [0.5], T=T, rate=100, rest0=0.3, rest1=0.3))
    return _case("pose_6d", "position + rotation vector, 6-D", paths, [1.6, 1.8, 2.0])


def fine_positioning() -> Case:
    """A 1 cm fine-positioning motion over 4-5 s with 0.2 mm of noise (2 % of the extent)."""
    rng = np.random.default_rng(96)
    paths = []
    for k, T in enumerate((4.0, 5.0, 4.5)):
        s = GOAL3 + np.array([0.01, 0.004 * (k - 1), 0.005])
        via = 0.5 * (s + GOAL3) + [0, 0.002, 0.002]
        paths.append(_segment(s, GOAL3, [via], [0.5], T=T, rate=100, rest0=0.5, rest1=0.5))
    data = [x + rng.normal(0, 2e-4, x.shape) for _, x, _ in paths]
    return _case(
        "fine_1cm", "1 cm, 0.2 mm noise", paths, [4.0, 5.0, 4.5], data=data, kw={"dt": 0.01}
    )


def noise_1khz() -> Case:
    """1 mm of white noise at 1 kHz: the noise is 4x the step between samples."""
    rng = np.random.default_rng(95)
    truth = reach_paths(seed=95, rate=1000)
    data = [x + rng.normal(0, 1e-3, x.shape) for _, x, _ in truth]
    return _case(
        "noise_1mm_1khz", "1 mm noise at 1 kHz", truth, [1.5, 1.8, 1.6], data=data, kw={"dt": 0.001}
    )


def many_100() -> Case:
    """A hundred 3-D reaches from scattered starts with 0.5 mm of noise (a data-collection
    campaign): more than the diffeo speed GP's 2048 points at 30 each."""
    rng = np.random.default_rng(5)
    Ts = tuple(1.2 + 0.01 * k for k in range(100))
    paths = reach_paths(seed=99, Ts=Ts, d=3)
    data = [x + rng.normal(0, 5e-4, x.shape) for _, x, _ in paths]
    return _case(
        "many_100_3d", "100 noisy 3-D reaches", paths, list(Ts), data=data, kw={"dt": 0.01}
    )


CASES: dict[str, Callable[[], Case]] = {
    "pick_place_3d": pick_place,
    "line_3d": straight_line,
    "overshoot_2d": overshoot,
    "loop_2d": loop,
    "spiral_2d": spiral,
    "s_planar_3d": planar_s,
    "short_0p2s_100hz": short,
    "long_60s": long,
    "mixed_durations": mixed_durations,
    "jitter_times": jitter_times,
    "duplicate_sample": duplicate_sample,
    "frozen_samples": frozen_sample,
    "pause_middle": pause,
    "goals_8mm": goals_apart,
    "offset_1e3m": scaled("offset_1e3m", "reaches around (1000, 1000, 1000) m", 1.0, 1000.0),
    "offset_1e6m_2d": scaled("offset_1e6m_2d", "2-D, UTM-like 1e6 m offset", 1.0, 1e6, d=2),
    "tiny_1e-3": scaled("tiny_1e-3", "reaches in units of 1e-3 (extent ~5e-4)", 1e-3, 0.0),
    "int_pixels": integer_pixels,
    "ragged_list": ragged,
    "noise_tiny": noisy("noise_tiny", "white noise 1e-7 m", 1e-7, 0.0, 12),
    "noise_heavy_spike": noisy("noise_heavy_spike", "noise 5 mm + one 5 cm spike", 5e-3, 0.05, 13),
    "noise_2p5mm": noisy(
        "noise_2p5mm", "white noise 2.5 mm (0.6 % of the extent), 100 Hz", 2.5e-3, 0.0, 13
    ),
    "spike_5cm": noisy("spike_5cm", "one 5 cm outlier sample, no other noise", 0.0, 0.05, 14),
    "velocities_given": velocities_given,
    "d1_both_sides": one_d,
    "d4": four_d,
    "transposed": transposed,
    "epoch_timestamps": epoch_times,
    "truncated_moving_end": truncated,
    "helix_3d": helix,
    "four_sides_2d": four_sides,
    "gap_0p4s": gap,
    "float32": float32,
    "quantized_0p1mm_1khz": quantized,
    "nan_dropout": nan_rows,
    "many_12": many,
    "start_near_goal": start_near_goal,
    "hesitant_start": hesitant,
    "rate_10hz": rate_10hz,
    "long_1khz_20s": long_1khz,
    "identical_x3": identical,
    "near_planar_1e-7": near_planar,
    "depth_noise_1mm": depth_noise,
    "rest_5s_start": long_rest,
    "time_reversed": time_reversed,
    "fast_2mps": fast,
    "one_demo_hook_2d": one_hook,
    "opposite_3d": opposite,
    "tremor_6hz_2mm": tremor,
    "corner_2d": corner,
    "one_reversed": one_reversed,
    "mm_units": mm_units,
    "ms_times": ms_times,
    "rest_drift_4mm": rest_drift,
    "settle_tail": settle_tail,
    "occlusion_zeros": occlusion_zeros,
    "occlusion_hold": occlusion_hold,
    "vel_in_mm": vel_mm,
    "vel_negated": vel_negated,
    "vel_per_ms": vel_per_ms,
    "vel_lag_50ms": vel_lag,
    "double_reach": double_reach,
    "mixed_units": mixed_units,
    "partial_demo": partial,
    "ns_times": ns_times,
    "joints_7d": joints_7d,
    "closed_loop": closed_loop,
    "ringing_end": ringing_end,
    "slow_insertion": slow_insertion,
    "retreat_after_grasp": retreat_after_grasp,
    "many_40_2d": many_40,
    "home_pose_3d": home_pose,
    "datetime64_times": datetime_stamps,
    "minutes_times": minutes_times,
    "bursty_times": bursty_stamps,
    "quat_flip": quaternion_flip,
    "obstacle_sides": obstacle_sides,
    "arc_270_3d": arc_270,
    "crossing_2d": crossing,
    "zigzag_2d": zigzag,
    "goal_given": goal_given,
    "rates_30_1000": rates_30_1000,
    "six_samples": six_samples,
    "pose_6d": pose_6d,
    "fine_1cm": fine_positioning,
    "noise_1mm_1khz": noise_1khz,
    "many_100_3d": many_100,
}


def case_names() -> list[str]:
    return list(CASES)


def make(name: str) -> Case:
    return CASES[name]()
