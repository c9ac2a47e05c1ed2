"""Tests of dsmotion.plotting: every figure kind renders to a PNG without a display, draws what it
claims (demonstrations, reproductions, streamlines, contours, the speed map's values), and rejects
bad input with dsmotion errors."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

import dsmotion as dm
from dsmotion import plotting
from dsmotion.data import Demonstrations, load_lasa
from dsmotion.errors import InvalidInputError

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def angle():
    return load_lasa("Angle")


@pytest.fixture(scope="module")
def spiral():
    # A stable linear system with rotation: f(x) = A x, A + A^T negative definite.
    return dm.LinearDS(np.array([[-1.0, 2.0], [-2.0, -1.0]]), [0.0, 0.0])


@pytest.fixture(scope="module")
def demos3():
    s = np.linspace(0.0, 1.0, 80)[:, None]
    a = np.hstack([1 - s, 0.5 * (1 - s) ** 2, 0.3 * np.sin(np.pi * s) * (1 - s)])
    b = a + np.array([0.05, -0.05, 0.02]) * (1 - s)
    return Demonstrations.from_arrays([a, b], dt=0.02, goal=[0.0, 0.0, 0.0])


def _png_ok(path):
    with open(path, "rb") as fh:
        head = fh.read(8)
    return head == PNG_MAGIC and os.path.getsize(path) > 2000


class NoLyapunov:
    """A plain vector field (no lyapunov_batch): f(x) = -x."""

    dim = 2
    goal = np.zeros(2)

    def velocity(self, x):
        return -np.asarray(x, float)

    def velocity_batch(self, X):
        return -np.asarray(X, float)


def test_vector_field_draws_demos_reproductions_and_streamlines(tmp_path, angle, spiral):
    fig = plotting.plot_vector_field(spiral, angle, "auto", title="spiral", units="mm")
    ax = fig.axes[0]
    red = [
        ln for ln in ax.lines if ln.get_color() == plotting.DEMO_COLOR and ln.get_linestyle() == "-"
    ]
    dashed = [ln for ln in ax.lines if ln.get_linestyle() == "--"]
    assert len(red) == angle.n_demos  # one solid red line per demonstration
    assert len(dashed) == angle.n_demos  # one reproduction per demonstration
    # The reproductions start at the demonstrations' first points.
    for ln, tr in zip(dashed, angle):
        x, y = ln.get_data()
        np.testing.assert_allclose([x[0], y[0]], tr.start)
    assert len(ax.collections) >= 1  # the streamlines (a LineCollection) and the goal marker
    assert ax.get_xlabel() == "x1 [mm]"
    out = plotting.save_figure(fig, tmp_path / "field.png")
    assert _png_ok(out)


def test_vector_field_reproductions_none_and_explicit(angle, spiral):
    fig = plotting.plot_vector_field(spiral, angle, None)
    assert not [ln for ln in fig.axes[0].lines if ln.get_linestyle() == "--"]
    mine = [np.array([[-40.0, 10.0], [-20.0, 5.0], [0.0, 0.0]])]
    fig = plotting.plot_vector_field(spiral, angle, mine)
    dashed = [ln for ln in fig.axes[0].lines if ln.get_linestyle() == "--"]
    assert len(dashed) == 1
    np.testing.assert_allclose(dashed[0].get_xydata(), mine[0])


def test_default_bounds_cover_the_demonstrations(angle, spiral):
    fig = plotting.plot_vector_field(spiral, angle, None)
    ax = fig.axes[0]
    lo, hi = angle.bounding_box()
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    assert x0 < lo[0] and x1 > hi[0] and y0 < lo[1] and y1 > hi[1]


def test_field_grid_matches_velocity_batch(spiral):
    g = plotting.field_grid(spiral, [-1.0, -2.0], [3.0, 2.0], resolution=7, lyapunov=True)
    X = np.array([[x, y] for y in g["ys"] for x in g["xs"]])
    F = spiral.velocity_batch(X)
    np.testing.assert_allclose(g["U"].ravel(), F[:, 0])
    np.testing.assert_allclose(g["V"].ravel(), F[:, 1])
    np.testing.assert_allclose(g["speed"].ravel(), np.linalg.norm(F, axis=1))
    np.testing.assert_allclose(g["lyap"].ravel(), spiral.lyapunov_batch(X))


def test_speed_map_shows_the_speed(tmp_path, angle, spiral):
    fig = plotting.plot_speed(spiral, angle, resolution=20, log=False)
    ax = fig.axes[0]
    mesh = ax.collections[0]
    vals = np.asarray(mesh.get_array()).reshape(20, 20)
    g = plotting.field_grid(spiral, *np.array([ax.get_xlim(), ax.get_ylim()]).T, resolution=20)
    np.testing.assert_allclose(vals, g["speed"])
    assert len(fig.axes) == 2  # the colour bar
    assert _png_ok(plotting.save_figure(fig, tmp_path / "speed.png"))


def test_lyapunov_contours_and_missing_lyapunov(tmp_path, angle, spiral):
    fig = plotting.plot_lyapunov(spiral, angle, resolution=40, levels=10)
    ax = fig.axes[0]
    assert (
        any(type(c).__name__ in ("QuadContourSet", "ContourSet") for c in ax.collections)
        or len(ax.collections) >= 2
    )
    assert _png_ok(plotting.save_figure(fig, tmp_path / "lyap.png"))
    with pytest.raises(InvalidInputError, match="no Lyapunov function"):
        plotting.plot_lyapunov(NoLyapunov(), angle)


def test_plot_methods_one_panel_per_method_with_failures(tmp_path, angle, spiral):
    models = {"spiral": spiral, "plain": NoLyapunov(), "broken": "ValueError: it did not converge"}
    fig = plotting.plot_methods(models, angle, suptitle="Angle", subtitles={"spiral": "cos 0.9"})
    panels = [a for a in fig.axes if a.get_title()]
    assert [a.get_title().split("\n")[0] for a in panels] == ["spiral", "plain", "broken"]
    assert "cos 0.9" in panels[0].get_title()
    assert any("failed" in t.get_text() for t in panels[2].texts)
    assert _png_ok(plotting.save_figure(fig, tmp_path / "grid.png"))
    fig = plotting.plot_methods(models, angle, kind="lyapunov", resolution=20)
    assert any("no Lyapunov function" in t.get_text() for a in fig.axes for t in a.texts)
    fast = dm.LinearDS(-10.0 * np.eye(2), [0.0, 0.0])
    fig = plotting.plot_methods(
        {"spiral": spiral, "fast": fast}, angle, kind="speed", resolution=20
    )
    meshes = [a.collections[0] for a in fig.axes if a.get_title()]
    assert len(meshes) == 2
    assert meshes[0].norm.vmax == meshes[1].norm.vmax > 0  # one colour scale, so the panels compare
    assert np.nanmax(meshes[1].get_array()) > 3 * np.nanmax(meshes[0].get_array())
    with pytest.raises(InvalidInputError):
        plotting.plot_methods({}, angle)
    with pytest.raises(InvalidInputError):
        plotting.plot_methods(models, angle, kind="contour")


def test_trajectories_3d(tmp_path, demos3):
    model = dm.LinearDS(
        np.array([[-1.0, 0.5, 0.0], [-0.5, -1.0, 0.0], [0.0, 0.0, -2.0]]), [0.0, 0.0, 0.0]
    )
    fig = plotting.plot_trajectories_3d(
        demos3, "auto", model=model, starts=[[0.8, -0.6, 0.5]], title="3-D"
    )
    ax = fig.axes[0]
    assert ax.name == "3d"
    solid = [ln for ln in ax.lines if ln.get_linestyle() == "-"]
    dashed = [ln for ln in ax.lines if ln.get_linestyle() == "--"]
    assert len(solid) == demos3.n_demos
    assert len(dashed) == demos3.n_demos + 1  # reproductions + the extra start
    xs, ys, zs = dashed[-1].get_data_3d()
    np.testing.assert_allclose([xs[0], ys[0], zs[0]], [0.8, -0.6, 0.5])
    assert np.linalg.norm([xs[-1], ys[-1], zs[-1]]) < 0.05  # the rollout reached the goal
    assert _png_ok(plotting.save_figure(fig, tmp_path / "traj3d.png"))
    with pytest.raises(InvalidInputError, match="dimension >= 3"):
        plotting.plot_trajectories_3d(load_lasa("Angle"))


def test_3d_model_field_is_a_slice(demos3):
    model = dm.LinearDS(-np.eye(3), [0.0, 0.0, 0.0])
    fig = plotting.plot_vector_field(
        model, demos3, None, dims=(0, 2), slice_at=[0.0, 0.3, 0.0], resolution=10
    )
    assert fig.axes[0].get_ylabel() == "x3"
    g = plotting.field_grid(
        model, [-1, -1], [1, 1], resolution=5, dims=(0, 2), slice_at=[0.0, 0.3, 0.0]
    )
    # f = -x: the speed includes the out-of-plane component 0.3
    assert g["speed"].min() == pytest.approx(0.3, rel=1e-6)


def test_trajectories_2d_into_a_given_ax(angle, spiral):
    fig0 = plotting.new_figure()
    ax = fig0.add_subplot(1, 2, 2)
    fig = plotting.plot_trajectories(angle, "auto", ax, model=spiral)
    assert fig is fig0
    assert len([ln for ln in ax.lines if ln.get_linestyle() == "--"]) == angle.n_demos


def test_non_finite_velocities_do_not_crash(angle):
    class Holey(NoLyapunov):
        def velocity_batch(self, X):
            F = -np.asarray(X, float)
            F[X[:, 0] < -30] = np.nan
            return F

    fig = plotting.plot_speed(Holey(), angle, resolution=16)
    vals = np.ma.masked_invalid(fig.axes[0].collections[0].get_array())
    assert vals.mask.any() and not vals.mask.all()
    plotting.plot_vector_field(Holey(), angle, None, resolution=16)


def test_bad_input(tmp_path, angle, spiral):
    with pytest.raises(InvalidInputError, match="velocity_batch"):
        plotting.plot_vector_field(object(), angle)
    with pytest.raises(InvalidInputError, match="bounds"):
        plotting.plot_vector_field(spiral, angle, bounds=((1, 0), (0, 1)))
    # Without data or bounds the plot is a box around the model's goal.
    fig = plotting.plot_vector_field(spiral, None, resolution=8)
    assert fig.axes[0].get_xlim()[0] < 0 < fig.axes[0].get_xlim()[1]

    class NoGoal:
        def velocity_batch(self, X):
            return -X

    with pytest.raises(InvalidInputError, match="dimension|bounds"):
        plotting.plot_vector_field(NoGoal(), None)
    with pytest.raises(InvalidInputError, match="resolution"):
        plotting.plot_vector_field(spiral, angle, resolution=2)
    with pytest.raises(InvalidInputError, match="dims"):
        plotting.plot_vector_field(spiral, angle, dims=(0, 0))
    with pytest.raises(InvalidInputError, match="dimension"):
        plotting.plot_vector_field(dm.LinearDS(-np.eye(3), [0, 0, 0]), angle)
    with pytest.raises(InvalidInputError, match="ax"):
        plotting.plot_vector_field(spiral, angle, ax="not an axes")
    fig = plotting.plot_trajectories(angle)
    with pytest.raises(InvalidInputError, match=r"\.png"):
        plotting.save_figure(fig, tmp_path / "x.jpg")
    with pytest.raises(InvalidInputError, match="Figure"):
        plotting.save_figure("fig", tmp_path / "x.png")


def test_save_figure_is_atomic_and_creates_folders(tmp_path, angle):
    fig = plotting.plot_trajectories(angle)
    target = tmp_path / "a" / "b" / "t.png"
    plotting.save_figure(fig, target)
    assert _png_ok(target)
    assert [p.name for p in target.parent.iterdir()] == ["t.png"]  # no temporary file left behind

    class Boom(Exception):
        pass

    def broken_savefig(*a, **k):
        raise Boom()

    fig.savefig = broken_savefig  # a failure while writing leaves the old file untouched
    before = target.read_bytes()
    with pytest.raises(Boom):
        plotting.save_figure(fig, target)
    assert target.read_bytes() == before
    assert [p.name for p in target.parent.iterdir()] == ["t.png"]


def test_save_figure_writes_pdf_and_svg_by_suffix(tmp_path, angle):
    fig = plotting.plot_trajectories(angle)
    pdf = plotting.save_figure(fig, tmp_path / "t.PDF")
    svg = plotting.save_figure(fig, tmp_path / "t.svg")
    assert pdf.read_bytes().startswith(b"%PDF")
    assert b"<svg" in svg.read_bytes()[:2000]
    assert set(plotting.FIGURE_FORMATS) == {".png", ".pdf", ".svg"}


def test_speed_profile_draws_demo_and_reproduction_speeds(angle, spiral):
    fig = plotting.plot_speed_profile(angle, spiral, units="mm", title="Angle")
    ax = fig.axes[0]
    n = angle.n_demos
    assert len(ax.lines) == 2 * n  # one speed curve per demonstration and per reproduction
    for k, tr in enumerate(angle):
        np.testing.assert_allclose(ax.lines[k].get_xdata(), tr.times)
        np.testing.assert_allclose(ax.lines[k].get_ydata(), np.linalg.norm(tr.velocities, axis=1))
    rep = ax.lines[n]
    assert rep.get_linestyle() == "--" and np.all(np.asarray(rep.get_ydata()) >= 0)
    assert ax.get_ylabel() == "speed [mm/s]" and ax.get_legend() is not None
    only_demos = plotting.plot_speed_profile(angle).axes[0]
    assert len(only_demos.lines) == n
    with pytest.raises(InvalidInputError, match="demonstrations"):
        plotting.plot_speed_profile(None)


def test_import_needs_no_display_and_keeps_the_backend():
    code = (
        "import matplotlib; matplotlib.use('svg'); import dsmotion.plotting as p; "
        "import numpy as np, dsmotion as dm; from dsmotion.data import load_lasa; "
        "f = p.plot_vector_field(dm.LinearDS(-np.eye(2), [0, 0]), load_lasa('Sine'), resolution=10); "
        "p.save_figure(f, 'x.png'); print(matplotlib.get_backend())"
    )
    env = {
        k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MPLBACKEND")
    }
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        out = subprocess.run(
            [sys.executable, "-c", code],
            cwd=d,
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert out.returncode == 0, out.stderr
        assert out.stdout.strip() == "svg"  # the module did not switch the caller's backend
        assert _png_ok(os.path.join(d, "x.png"))
