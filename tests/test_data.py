"""Tests of dsmotion.data: containers, LASA / CSV / NPZ loaders, preprocessing."""

from __future__ import annotations

import os

import numpy as np
import pytest
from scipy.io import loadmat, savemat

from dsmotion.data import (
    SPLIT_TEST,
    SPLIT_TRAIN,
    DemoIndexError,
    Demonstrations,
    Trajectory,
    estimate_velocities,
    estimate_velocity_array,
    lasa_folder,
    lasa_shapes,
    load_csv,
    load_lasa,
    load_npz,
    multi_pattern_shapes,
    resample,
    save_csv,
    save_npz,
    single_pattern_shapes,
    smooth_positions,
    train_test_split,
    trim_rest,
)
from dsmotion.data import io as dio
from dsmotion.errors import DemonstrationError, InvalidInputError


def make_demos(n=3, T=20, d=2, goal=None):
    """n straight-ish demos ending at the origin, uniform times."""
    t = np.linspace(0.0, 1.0, T)
    trajs = []
    for i in range(n):
        a = np.arange(1, d + 1, dtype=float) * (i + 1)
        P = (1.0 - t)[:, None] * a[None, :] + 0.1 * np.sin(np.pi * t)[:, None]
        V = np.gradient(P, t, axis=0)
        trajs.append(Trajectory(t, P, V, f"d{i}"))
    return Demonstrations(trajs, goal=goal)


# ======================================================================= LASA
def test_lasa_shape_lists():
    names = lasa_shapes()
    assert len(names) == 30 and len(set(names)) == 30
    assert len(single_pattern_shapes()) == 26
    assert multi_pattern_shapes() == tuple(f"Multi_Models_{i}" for i in range(1, 5))
    assert set(single_pattern_shapes()) | set(multi_pattern_shapes()) == set(names)
    assert not any(n.startswith("Multi") for n in single_pattern_shapes())


def test_lasa_folder_has_all_files():
    folder = lasa_folder()
    assert {p.stem for p in folder.glob("*.mat")} == set(lasa_shapes())


@pytest.mark.parametrize("name", lasa_shapes())
def test_load_lasa_every_shape(name):
    demos = load_lasa(name)
    assert demos.n_demos == len(demos) == 7
    assert demos.dim == 2
    assert all(tr.n_points == 1000 for tr in demos)
    np.testing.assert_array_equal(demos.goal, [0.0, 0.0])
    assert np.all(np.abs(demos.ends()) < 1e-9)
    assert demos.labels == tuple(f"{name}[{i}]" for i in range(7))
    for tr in demos:
        assert tr.times[0] == 0.0 and np.all(np.diff(tr.times) > 0)
    X, V = demos.stacked()
    assert X.shape == V.shape == (7000, 2)


def test_load_lasa_keeps_the_dataset_values():
    demos = load_lasa("Angle")
    raw = loadmat(str(lasa_folder() / "Angle.mat"), simplify_cells=True)["demos"]
    for tr, r in zip(demos, raw):
        np.testing.assert_array_equal(tr.positions, r["pos"].T)
        np.testing.assert_array_equal(tr.velocities, r["vel"].T)
        np.testing.assert_array_equal(tr.times, r["t"])
    # mm-scale data: starts tens of mm away from the goal
    assert 10.0 < np.linalg.norm(demos.starts(), axis=1).min()


def test_load_lasa_name_is_case_insensitive():
    assert load_lasa("angle").labels[0] == "Angle[0]"


def test_load_lasa_unknown_name():
    with pytest.raises(InvalidInputError, match=r"unknown LASA shape 'Circle'.*valid names: Angle"):
        load_lasa("Circle")
    with pytest.raises(InvalidInputError, match="must be a str"):
        load_lasa(3)


def _write_fake_mat(path, n_demos=3, T=5, end=0.0):
    demos = np.empty((1, n_demos), dtype=object)
    t = np.linspace(0.0, 1.0, T)
    for i in range(n_demos):
        pos = np.vstack([1.0 - t, 2.0 * (1.0 - t)]) * (i + 1) + end
        demos[0, i] = {
            "pos": pos,
            "t": t[None, :],
            "vel": np.gradient(pos, t, axis=1),
            "acc": np.zeros((2, T)),
            "dt": t[1],
        }
    savemat(str(path), {"dt": t[1], "demos": demos})


def test_load_lasa_from_user_folder(tmp_path):
    _write_fake_mat(tmp_path / "Angle.mat")
    _write_fake_mat(tmp_path / "MyShape.mat", n_demos=2)
    demos = load_lasa("Angle", folder=tmp_path)
    assert demos.n_demos == 3 and demos[0].n_points == 5
    other = load_lasa("MyShape", folder=tmp_path)
    assert other.labels == ("MyShape[0]", "MyShape[1]")


def test_load_lasa_folder_errors(tmp_path):
    with pytest.raises(InvalidInputError, match="does not exist"):
        load_lasa("Angle", folder=tmp_path / "nope")
    with pytest.raises(DemonstrationError, match="Sine.mat not found"):
        load_lasa("Sine", folder=tmp_path)
    (tmp_path / "CShape.mat").write_bytes(b"")
    with pytest.raises(DemonstrationError, match="CShape.mat: not a readable MATLAB file"):
        load_lasa("CShape", folder=tmp_path)
    savemat(str(tmp_path / "GShape.mat"), {"x": np.zeros(3)})
    with pytest.raises(DemonstrationError, match="no 'demos' variable"):
        load_lasa("GShape", folder=tmp_path)
    _write_fake_mat(tmp_path / "Line.mat", end=5.0)  # ends at (5, 5), not the origin
    with pytest.raises(
        DemonstrationError, match=r"Line.mat: demonstration 0 \('Line\[0\]'\) ends at"
    ):
        load_lasa("Line", folder=tmp_path)


# ======================================================================= Trajectory
def test_trajectory_is_validated_and_read_only():
    tr = Trajectory([0.0, 1.0], [[1.0, 2.0], [0.0, 0.0]], [[-1.0, -2.0], [0.0, 0.0]], "a")
    assert tr.n_points == 2 and tr.dim == 2 and tr.duration == 1.0
    assert not tr.positions.flags.writeable
    with pytest.raises(ValueError):
        tr.positions[0, 0] = 5.0
    with pytest.raises(AttributeError):
        tr.label = "b"  # frozen
    np.testing.assert_allclose(tr.step_lengths(), [np.sqrt(5.0)])
    one_d = Trajectory([0.0, 1.0, 2.0], [3.0, 2.0, 1.0], [-1.0, -1.0, -1.0])
    assert one_d.positions.shape == (3, 1)


@pytest.mark.parametrize(
    "times, pos, vel, match",
    [
        ([0.0], [[1.0, 1.0]], [[0.0, 0.0]], "needs at least 2 points, got 1"),
        ([0.0, 1.0], [[1.0, np.nan], [0.0, 0.0]], [[0, 0], [0, 0]], "positions contain NaN or Inf"),
        ([0.0, np.inf], [[1.0, 1.0], [0.0, 0.0]], [[0, 0], [0, 0]], "times contain NaN or Inf"),
        ([0.0, 1.0], [[1.0, 1.0], [0.0, 0.0]], [[0, np.nan], [0, 0]], "velocities contain NaN"),
        (
            [0.0, 1.0, 1.0],
            [[1, 1], [0.5, 0.5], [0, 0]],
            [[0, 0]] * 3,
            r"times must be strictly increasing \(t\[1\] = 1.0, t\[2\] = 1.0\)",
        ),
        (
            [0.0, 2.0, 1.0],
            [[1, 1], [0.5, 0.5], [0, 0]],
            [[0, 0]] * 3,
            "times must be strictly increasing",
        ),
        (
            [0.0, 1.0, 2.0],
            [[1, 1], [0, 0]],
            [[0, 0], [0, 0]],
            "mismatched lengths: 3 times, 2 positions",
        ),
        ([0.0, 1.0], [[1, 1], [0, 0]], [[0, 0, 0], [0, 0, 0]], "velocities have dimension 3"),
        ([[0.0, 1.0]], [[1, 1], [0, 0]], [[0, 0], [0, 0]], "times must be 1-D"),
    ],
)
def test_trajectory_bad_inputs(times, pos, vel, match):
    with pytest.raises(DemonstrationError, match=r"demonstration 'bad': " + match):
        Trajectory(times, pos, vel, "bad")


# ======================================================================= Demonstrations
def test_demonstrations_basic_api():
    demos = make_demos(n=3, T=20)
    assert demos.dim == 2 and demos.n_demos == 3 and len(demos) == 3
    assert demos.labels == ("d0", "d1", "d2")
    assert isinstance(demos[0], Trajectory) and demos[-1].label == "d2"
    assert [tr.label for tr in demos] == ["d0", "d1", "d2"]
    sub = demos[1:]
    assert isinstance(sub, Demonstrations) and sub.labels == ("d1", "d2")
    assert demos[[2, 0]].labels == ("d2", "d0")
    assert demos[np.array([1])].labels == ("d1",)
    np.testing.assert_array_equal(sub.goal, demos.goal)
    X, V = demos.stacked()
    assert X.shape == (60, 2) and V.shape == (60, 2)
    np.testing.assert_array_equal(X[20:40], demos[1].positions)
    np.testing.assert_array_equal(demos.starts(), [tr.positions[0] for tr in demos])
    lo, hi = demos.bounding_box()
    np.testing.assert_allclose(lo, X.min(axis=0))
    np.testing.assert_allclose(hi, X.max(axis=0))
    assert "n_demos=3" in repr(demos)


def test_demonstrations_index_errors():
    demos = make_demos(n=3)
    with pytest.raises(DemoIndexError, match="index 3 out of range for 3"):
        demos[3]
    with pytest.raises(IndexError):
        demos[-4]
    with pytest.raises(InvalidInputError):
        demos[[0, 5]]
    with pytest.raises(InvalidInputError, match="not a bool"):
        demos[True]
    with pytest.raises(DemonstrationError, match="selects no demonstrations"):
        demos[5:]
    with pytest.raises(InvalidInputError, match="must contain ints"):
        demos[[0.5]]


def test_demonstrations_goal_default_and_check():
    demos = make_demos(n=3)
    np.testing.assert_allclose(demos.goal, demos.ends().mean(axis=0))
    assert demos.goal_tolerance == pytest.approx(0.05 * demos.bounding_box_diagonal())
    t = np.linspace(0, 1, 5)
    good = Trajectory(t, np.column_stack([10 * (1 - t), 10 * (1 - t)]), np.zeros((5, 2)), "good")
    far = Trajectory(
        t, np.column_stack([10 * (1 - t), 10 * (1 - t) + 3.0]), np.zeros((5, 2)), "stray"
    )
    with pytest.raises(
        DemonstrationError, match=r"demonstration 1 \('stray'\) ends at \[0.0, 3.0\]"
    ):
        Demonstrations([good, far], goal=[0.0, 0.0])
    ok = Demonstrations([good, far], goal=[0.0, 0.0], goal_tolerance=3.5)
    assert ok.goal_tolerance == 3.5
    with pytest.raises(InvalidInputError, match=r"goal must have shape \(2,\)"):
        Demonstrations([good], goal=[0.0, 0.0, 0.0])
    with pytest.raises(InvalidInputError, match="goal contains NaN"):
        Demonstrations([good], goal=[np.nan, 0.0])
    with pytest.raises(InvalidInputError, match="goal_tolerance must be >= 0"):
        Demonstrations([good], goal_tolerance=-1.0)


def test_demonstrations_structural_errors():
    t = np.linspace(0, 1, 4)
    a = Trajectory(t, np.zeros((4, 2)), np.zeros((4, 2)), "a")
    b = Trajectory(t, np.zeros((4, 3)), np.zeros((4, 3)), "b")
    with pytest.raises(DemonstrationError, match="at least one demonstration"):
        Demonstrations([])
    with pytest.raises(DemonstrationError, match=r"demonstration 1 \('b'\) has dimension 3"):
        Demonstrations([a, b])
    with pytest.raises(DemonstrationError, match="demonstration 1: expected a Trajectory"):
        Demonstrations([a, np.zeros((4, 2))])
    unnamed = Demonstrations([Trajectory(t, np.zeros((4, 2)), np.zeros((4, 2)))] * 2)
    assert unnamed.labels == ("demo_0", "demo_1")


def test_demonstrations_are_immutable():
    demos = make_demos()
    with pytest.raises(AttributeError):
        demos.goal = np.zeros(2)
    with pytest.raises(ValueError):
        demos.goal[0] = 1.0


def test_centered_and_shifted():
    demos = make_demos(goal=None).shifted([5.0, -2.0])
    np.testing.assert_allclose(demos.goal, make_demos().goal + [5.0, -2.0])
    c = demos.centered()
    np.testing.assert_allclose(c.goal, [0.0, 0.0], atol=1e-15)
    back = c.shifted(demos.goal)
    for a, b in zip(back, demos):
        np.testing.assert_allclose(a.positions, b.positions)
        np.testing.assert_array_equal(a.velocities, b.velocities)
    with pytest.raises(InvalidInputError, match=r"offset must have shape \(2,\)"):
        demos.shifted([1.0])


def test_split_and_train_test_split():
    demos = load_lasa("Sine")
    train, test = train_test_split(demos)
    assert SPLIT_TRAIN == (0, 1, 2, 3) and SPLIT_TEST == (4, 5, 6)
    assert train.labels == tuple(f"Sine[{i}]" for i in range(4))
    assert test.labels == tuple(f"Sine[{i}]" for i in range(4, 7))
    a, b = demos.split(range(7), range(7))  # the "all" protocol: overlap allowed
    assert len(a) == len(b) == 7
    with pytest.raises(DemonstrationError, match="train_idx selects no demonstrations"):
        demos.split([], [1])
    with pytest.raises(DemoIndexError, match="index 9 out of range"):
        train_test_split(demos, train=[0, 9], test=[1])


# ======================================================================= from_arrays
def test_from_arrays_defaults_and_estimation():
    t = np.linspace(0.0, 1.0, 41)
    P = np.column_stack([(1 - t) ** 2, 1 - t])  # quadratic: both estimators exact
    V_true = np.column_stack([-2 * (1 - t), -np.ones_like(t)])
    for method in ("savgol", "gradient"):
        demos = Demonstrations.from_arrays(
            [P, P[:30]], dt=0.025, velocity_method=method, goal_tolerance=np.inf
        )
        assert demos.labels == ("demo_0", "demo_1")
        np.testing.assert_allclose(demos[0].times, t)
        np.testing.assert_allclose(demos[0].velocities, V_true, atol=1e-10)
        assert demos[1].n_points == 30
    given = Demonstrations.from_arrays(
        [P], times_list=[t], velocities_list=[np.zeros_like(P)], labels=["x"]
    )
    assert given.labels == ("x",) and np.all(given[0].velocities == 0)


def test_from_arrays_non_uniform_times_savgol():
    t = np.linspace(0.0, 1.0, 101) ** 1.5
    P = np.column_stack([np.sin(t), np.cos(t)])
    V = estimate_velocity_array(t, P, "savgol")
    np.testing.assert_allclose(V, np.column_stack([np.cos(t), -np.sin(t)]), atol=2e-3)


def test_from_arrays_errors():
    P = np.zeros((5, 2))
    with pytest.raises(InvalidInputError, match="dt is required"):
        Demonstrations.from_arrays([P])
    with pytest.raises(InvalidInputError, match="dt must be a positive"):
        Demonstrations.from_arrays([P], dt=0.0)
    with pytest.raises(InvalidInputError, match="labels has 2 entries but positions_list has 1"):
        Demonstrations.from_arrays([P], dt=0.1, labels=["a", "b"])
    with pytest.raises(InvalidInputError, match="velocity method must be one of"):
        Demonstrations.from_arrays([P], dt=0.1, velocity_method="spline")
    with pytest.raises(DemonstrationError, match="'demo_1': needs at least 2 points, got 1"):
        Demonstrations.from_arrays([P, P[:1]], dt=0.1)
    with pytest.raises(DemonstrationError, match="at least one demonstration"):
        Demonstrations.from_arrays([], dt=0.1)


# ======================================================================= CSV
def _csv(tmp_path, text, name="demos.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_csv_round_trip(tmp_path):
    demos = make_demos(n=3, T=15, d=3)
    path = tmp_path / "out.csv"
    save_csv(demos, path)
    back = load_csv(path)
    assert back.labels == demos.labels
    np.testing.assert_array_equal(back.goal, demos.goal)
    for a, b in zip(back, demos):
        np.testing.assert_array_equal(a.times, b.times)
        np.testing.assert_array_equal(a.positions, b.positions)
        np.testing.assert_array_equal(a.velocities, b.velocities)
    assert [p.name for p in tmp_path.iterdir()] == ["out.csv"]  # no temp files left


def test_csv_layouts(tmp_path):
    p = _csv(tmp_path, "demo,t,x1,x2\na,0,2,2\na,0.5,1,1\na,1,0,0\nb,0,4,0\nb,1,0,0\n")
    demos = load_csv(p, velocity_method="gradient")
    assert demos.labels == ("a", "b") and demos.dim == 2
    np.testing.assert_allclose(demos[0].velocities, [[-2, -2]] * 3)
    p = _csv(tmp_path, "demo,x1\n0,3\n0,2\n0,1\n0,0\n", "not.csv")
    demos = load_csv(p, dt=0.5, velocity_method="gradient")
    np.testing.assert_allclose(demos[0].times, [0, 0.5, 1.0, 1.5])
    np.testing.assert_allclose(demos[0].velocities[:, 0], [-2, -2, -2, -2])
    p = _csv(
        tmp_path,
        "# recorded by hand\n# goal: 0,0\n x1 , x2 ,demo,v1,v2\n1,1,q,-1,-1\n0,0,q,0,0\n",
        "c.csv",
    )
    demos = load_csv(p, dt=1.0)
    np.testing.assert_array_equal(demos[0].velocities, [[-1, -1], [0, 0]])
    np.testing.assert_array_equal(demos.goal, [0, 0])


def test_csv_without_time_column_round_trip(tmp_path):
    demos = make_demos(n=2, T=10)
    save_csv(demos, tmp_path / "a.csv", include_time=False, include_velocity=False)
    back = load_csv(tmp_path / "a.csv", dt=float(demos[0].times[1]))
    np.testing.assert_allclose(back[1].times, demos[1].times)
    np.testing.assert_array_equal(back[1].positions, demos[1].positions)


@pytest.mark.parametrize(
    "text, match",
    [
        ("", "file is empty"),
        ("\n\n", "file is empty"),
        ("# only a comment\n", "no header row"),
        ("demo,t,x1\n", "no data rows after the header"),
        ("t,x1,x2\n0,1,1\n1,0,0\n", "missing column 'demo'"),
        ("demo,t\na,0\na,1\n", r"missing position columns x1\.\.xd"),
        ("demo,t,x1,x3\na,0,1,1\na,1,0,0\n", r"without gaps; missing \['x2'\]"),
        ("demo,t,x1,speed\na,0,1,1\na,1,0,0\n", "unknown column 'speed'"),
        ("demo,t,x1,x1\na,0,1,1\na,1,0,0\n", "column 'x1' appears twice"),
        (
            "demo,t,x1,x2,v1\na,0,1,1,0\na,1,0,0,0\n",
            r"velocity columns must be v1\.\.v2.*missing \['v2'\]",
        ),
        ("demo,t,x1\na,0,1\na,1,nan\n", r"line 3, column 'x1' \(demo 'a'\): value is nan"),
        ("demo,t,x1\na,0,1\na,1,abc\n", r"line 3, column 'x1' \(demo 'a'\): not a number: 'abc'"),
        ("demo,t,x1\na,0,1\na,1,\n", r"line 3, column 'x1' \(demo 'a'\): not a number: ''"),
        ("demo;t;x1\na;0;1\na;1;0,5\n", r"not a number: '0,5' \(a decimal comma\?"),
        ("demo,time,x1\na,0,1\na,1,0\n", r"unknown column 'time' \(.*; name it 't'\)"),
        ("demo,t,x,y\na,0,1,1\na,1,0,0\n", r"unknown column 'x' \(.*; name it 'x1'\)"),
        ("trial,t,x1\na,0,1\na,1,0\n", r"unknown column 'trial' \(.*; name it 'demo'\)"),
        ("demo,t,x1\na,0,1\na,yesterday,0\n", r"column 't' \(demo 'a'\): not a number: 'yes"),
        (
            "demo,t,x1\na,0,1\na,1,0\nb,0,1\n",
            r"demonstration 'b' \(line 4\) has 1 sample; at least 2 needed",
        ),
        ("demo,t,x1\na,0,1\na,1\n", "line 3: expected 3 fields, got 2"),
        ("demo,t,x1\na,0,1\na,0,0\n", "demonstration 'a': times must be strictly increasing"),
        ("demo,x1\na,1\na,0\n", "no 't' column, so dt must be given"),
        ("# goal: 0,0\ndemo,t,x1\na,0,1\na,1,0\n", "goal:' comment has 2 values, expected 1"),
    ],
)
def test_csv_bad_files(tmp_path, text, match):
    p = _csv(tmp_path, text, "bad.csv")
    with pytest.raises(DemonstrationError, match=match) as info:
        load_csv(p)
    assert "bad.csv" in str(info.value)


@pytest.mark.parametrize("sep", [",", "\t", ";"])
def test_csv_tab_and_semicolon_separated(tmp_path, sep):
    demos = make_demos(n=2, T=10)
    save_csv(demos, tmp_path / "a.csv")
    text = (tmp_path / "a.csv").read_text().replace(",", sep)
    back = load_csv(_csv(tmp_path, text, "b.csv"))
    np.testing.assert_array_equal(back[1].positions, demos[1].positions)
    np.testing.assert_array_equal(back[1].times, demos[1].times)


def test_csv_iso_times_are_seconds(tmp_path):
    rows = ["demo,t,x1"]
    for k in range(5):
        rows.append(f"a,2026-12-17T08:00:00.{10 * k:03d},{1.0 - 0.2 * k}")
        rows.append(f"b,2026-12-17T09:00:{k:02d}+01:00,{2.0 - 0.5 * k}")  # 08:00 UTC
    d = load_csv(_csv(tmp_path, "\n".join(rows) + "\n", "iso.csv"))
    np.testing.assert_allclose(d[0].times - d[0].times[0], 0.01 * np.arange(5), atol=1e-6)
    np.testing.assert_allclose(d[1].times - d[1].times[0], np.arange(5.0), atol=1e-6)
    assert d[1].times[0] == 1797494400.0  # 2026-12-17T08:00:00Z
    assert d[0].times[0] == 1797494400.0  # written without an offset: as written


def test_csv_missing_file_and_bad_args(tmp_path):
    with pytest.raises(DemonstrationError, match="nope.csv: file not found"):
        load_csv(tmp_path / "nope.csv")
    with pytest.raises(InvalidInputError, match="path must be a str"):
        load_csv(42)
    with pytest.raises(InvalidInputError, match="folder .* does not exist"):
        save_csv(make_demos(), tmp_path / "no" / "x.csv")
    t = np.linspace(0, 1, 3)
    dup = Demonstrations([Trajectory(t, np.zeros((3, 1)), np.zeros((3, 1)), "same")] * 2)
    with pytest.raises(DemonstrationError, match=r"labels must be distinct, repeated: \['same'\]"):
        save_csv(dup, tmp_path / "dup.csv")


# ======================================================================= NPZ
def test_npz_round_trip(tmp_path):
    demos = make_demos(n=4, T=12, d=2)
    path = tmp_path / "demos.npz"
    save_npz(demos, path)
    back = load_npz(path)
    assert back.labels == demos.labels
    np.testing.assert_array_equal(back.goal, demos.goal)
    for a, b in zip(back, demos):
        np.testing.assert_array_equal(a.times, b.times)
        np.testing.assert_array_equal(a.positions, b.positions)
        np.testing.assert_array_equal(a.velocities, b.velocities)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demos.npz"]
    # exact path, no suffix added
    save_npz(demos, tmp_path / "raw.data", compressed=False)
    assert load_npz(tmp_path / "raw.data").n_demos == 4


def test_npz_minimal_layouts(tmp_path):
    P0 = np.array([[2.0, 2.0], [1.0, 1.0], [0.0, 0.0]])
    P1 = np.array([[0.0, 3.0], [0.0, 0.0]])
    np.savez(tmp_path / "m.npz", positions_0=P0, positions_1=P1, dt=0.5)
    demos = load_npz(tmp_path / "m.npz", velocity_method="gradient")
    assert demos.labels == ("demo_0", "demo_1")
    np.testing.assert_allclose(demos[0].times, [0, 0.5, 1.0])
    np.testing.assert_allclose(demos[0].velocities, [[-2, -2]] * 3)
    np.savez(tmp_path / "n.npz", positions_0=P0)
    demos = load_npz(tmp_path / "n.npz", dt=1.0)
    assert demos[0].times[-1] == 2.0


def _npz(tmp_path, **arrays):
    p = tmp_path / "bad.npz"
    np.savez(p, **arrays)
    return p


P3 = np.array([[1.0, 1.0], [0.5, 0.5], [0.0, 0.0]])


@pytest.mark.parametrize(
    "arrays, match",
    [
        (dict(times_0=np.arange(3.0)), "no positions_0 array"),
        (dict(positions_0=P3, positions_2=P3, dt=1.0), "missing positions_1"),
        (
            dict(positions_0=P3, times_0=np.arange(2.0)),
            r"demonstration 0 \('demo_0'\): times_0 has 2 entries but positions_0 has 3",
        ),
        (
            dict(positions_0=P3, positions_1=P3, times_0=np.arange(3.0)),
            "times given for some demonstrations only; missing times_1",
        ),
        (
            dict(positions_0=P3, times_1=np.arange(3.0), dt=1.0),
            "times_1 has no matching positions_1",
        ),
        (
            dict(positions_0=P3, velocities_0=np.zeros((3, 3)), dt=1.0),
            r"velocities_0 has shape \(3, 3\) but positions_0 has \(3, 2\)",
        ),
        (
            dict(positions_0=np.array([[1.0, np.nan], [0.0, 0.0]]), dt=1.0),
            "'demo_0': positions contain NaN",
        ),
        (
            dict(positions_0=P3, positions_1=P3[:1], dt=1.0),
            "'demo_1': needs at least 2 points, got 1",
        ),
        (dict(positions_0=P3, position_1=P3, dt=1.0), "unknown key 'position_1'"),
        (dict(positions_0=P3), "no times_i arrays and no 'dt'"),
        (
            dict(positions_0=P3, dt=1.0, labels=np.array(["a", "b"])),
            "'labels' must be a 1-D array of 1 strings",
        ),
        (
            dict(positions_0=P3, dt=1.0, goal=np.zeros(3)),
            r"'goal' has shape \(3,\), expected \(2,\)",
        ),
        (
            dict(positions_0=P3, times_0=np.array([0.0, 2.0, 1.0])),
            "'demo_0': times must be strictly increasing",
        ),
    ],
)
def test_npz_bad_files(tmp_path, arrays, match):
    p = _npz(tmp_path, **arrays)
    with pytest.raises(DemonstrationError, match=match) as info:
        load_npz(p)
    assert "bad.npz" in str(info.value)


def test_npz_unreadable_files(tmp_path):
    (tmp_path / "empty.npz").write_bytes(b"")
    with pytest.raises(DemonstrationError, match="empty.npz: file is empty"):
        load_npz(tmp_path / "empty.npz")
    (tmp_path / "junk.npz").write_bytes(b"this is not a zip archive")
    with pytest.raises(DemonstrationError, match="junk.npz: not a readable .npz archive"):
        load_npz(tmp_path / "junk.npz")
    with pytest.raises(DemonstrationError, match="missing.npz: file not found"):
        load_npz(tmp_path / "missing.npz")


def test_save_is_atomic_on_failure(tmp_path, monkeypatch):
    path = tmp_path / "keep.npz"
    save_npz(make_demos(n=2), path)
    before = path.read_bytes()

    def boom(fh, **arrays):
        fh.write(b"partial")
        raise RuntimeError("disk full")

    monkeypatch.setattr(dio.np, "savez_compressed", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        save_npz(make_demos(n=3), path)
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["keep.npz"]


# ======================================================================= preprocessing
def test_estimate_velocities_methods():
    demos = load_lasa("Angle")[:2]
    for method in ("savgol", "gradient"):
        est = estimate_velocities(demos, method=method)
        # LASA stores its own velocities (and zeroes the last one); away from the ends they agree closely.
        for a, b in zip(est, demos):
            scale = np.abs(b.velocities).max()
            assert np.median(np.linalg.norm(a.velocities - b.velocities, axis=1)) < 0.01 * scale
        np.testing.assert_array_equal(est[0].positions, demos[0].positions)
    with pytest.raises(InvalidInputError, match="window_length must be an odd int"):
        estimate_velocities(demos, window_length=4)
    with pytest.raises(InvalidInputError, match="polyorder must satisfy"):
        estimate_velocities(demos, window_length=5, polyorder=5)


def test_smooth_positions():
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 1.0, 200)
    clean = np.column_stack([np.cos(t), np.sin(t)]) - [np.cos(1.0), np.sin(1.0)]
    noisy = clean + 1e-3 * rng.normal(size=clean.shape)
    noisy[-1] = 0.0
    demos = Demonstrations.from_arrays([noisy], times_list=[t], goal=[0.0, 0.0])
    sm = smooth_positions(demos, window_length=21)
    err_before = np.abs(noisy - clean)[1:-1].mean()
    err_after = np.abs(sm[0].positions - clean)[1:-1].mean()
    assert err_after < 0.5 * err_before
    np.testing.assert_array_equal(sm[0].positions[[0, -1]], noisy[[0, -1]])
    kept = smooth_positions(demos, velocity_method=None)
    np.testing.assert_array_equal(kept[0].velocities, demos[0].velocities)


def test_resample_time_and_arc_length():
    t = np.array([0.0, 0.1, 0.5, 1.0])
    P = np.array([[3.0, 0.0], [2.9, 0.0], [1.0, 0.0], [0.0, 0.0]])
    V = np.tile([-3.0, 0.0], (4, 1))
    demos = Demonstrations([Trajectory(t, P, V, "r")], goal=[0.0, 0.0])
    rt = resample(demos, 11)
    np.testing.assert_allclose(rt[0].times, np.linspace(0, 1, 11))
    np.testing.assert_allclose(rt[0].velocities, np.tile([-3.0, 0.0], (11, 1)))
    ra = resample(demos, 7, mode="arc_length")
    np.testing.assert_allclose(ra[0].step_lengths(), np.full(6, 0.5))
    assert np.all(np.diff(ra[0].times) > 0)
    np.testing.assert_array_equal(ra[0].positions[[0, -1]], P[[0, -1]])
    rc = resample(load_lasa("Angle")[:1], 100, kind="cubic", velocity_method="savgol")
    assert rc[0].n_points == 100
    with pytest.raises(InvalidInputError, match="n_points must be an int >= 2"):
        resample(demos, 1)
    with pytest.raises(InvalidInputError, match="mode must be"):
        resample(demos, 5, mode="space")
    still = Demonstrations(
        [Trajectory([0.0, 1.0], [[0.0, 0.0], [0.0, 0.0]], [[0, 0], [0, 0]], "still")]
    )
    with pytest.raises(DemonstrationError, match="'still': cannot resample by arc length"):
        resample(still, 5, mode="arc_length")


def test_trim_rest():
    t = np.arange(10.0)
    x = np.array([5, 5, 5, 4, 3, 2, 1, 0, 0, 0], dtype=float)
    P = np.column_stack([x, np.zeros(10)])
    V = np.column_stack([np.gradient(x), np.zeros(10)])  # speeds 0,0,.5,1,1,1,1,.5,0,0
    demos = Demonstrations([Trajectory(t + 3.0, P, V, "rest")], goal=[0.0, 0.0])
    tr = trim_rest(demos, speed_threshold=0.75)[0]
    # moving samples 3..6; one resting sample kept on each side: 2..7
    np.testing.assert_array_equal(tr.positions[:, 0], [5, 4, 3, 2, 1, 0])
    np.testing.assert_array_equal(tr.times, np.arange(6.0))
    tr = trim_rest(demos, speed_threshold=0.75, reset_time=False)[0]
    assert tr.times[0] == 5.0
    assert trim_rest(demos)[0].n_points == 8  # relative 1 % of max speed: samples 1..8
    # the start's own threshold drops the acceleration phase (0, 0, .5) but keeps the end (1 %)
    tr = trim_rest(demos, start_relative_threshold=0.75)[0]
    np.testing.assert_array_equal(tr.positions[:, 0], [4, 3, 2, 1, 0, 0])
    with pytest.raises(InvalidInputError, match="start_relative_threshold must be"):
        trim_rest(demos, start_relative_threshold=float("nan"))
    with pytest.raises(InvalidInputError, match="start_relative_threshold must be at most 1"):
        trim_rest(demos, start_relative_threshold=1.5)
    with pytest.raises(DemonstrationError, match="'rest': no sample moves faster"):
        trim_rest(demos, speed_threshold=10.0)
    with pytest.raises(InvalidInputError, match="speed_threshold must be"):
        trim_rest(demos, speed_threshold=-1.0)


def test_preprocess_rejects_non_demonstrations():
    with pytest.raises(InvalidInputError, match="expected a Demonstrations"):
        resample(np.zeros((3, 2)), 5)
